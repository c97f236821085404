"""The Dynamic Window Approach (Fox, Burgard, Thrun 1997), as ROS's DWA runs it on BARN.

Each control step samples commands (v, omega) in the dynamic window (those reachable
within one control period under the acceleration limits), rolls each one forward for
``sim_time`` with the robot's own dynamics (:func:`lflh_drake.dynamics.rollout`, all
samples at once), drops the arcs whose footprint comes within ``footprint_padding`` of an
obstacle and scores the rest like ROS's ``dwa_local_planner``::

    cost = path_distance_weight * (distance of the arc's forward point to the path)
         + goal_distance_weight * (distance of that point to the local goal)
         + obstacle_weight      * exp(-(clearance - padding) / clearance_scale)
         + speed_weight         * (v_max - v) / v_max

The forward point lies ``forward_point_distance`` ahead of the arc's end pose, so the
heading counts too; the local goal is ``local_goal_distance`` m along the global path.
When standing still is the best admissible arc the robot brakes, then recovers: it turns
in place toward the path, then backs up; a
stuck detector (less than ``stuck_distance`` m moved in ``stuck_time`` s) triggers the
same recovery.

Obstacles are points in W (the scan's echoes, and the costmap's occupied cells, which
remember what the 270 deg scan no longer sees); clearances come from a local distance
field around the robot, as conservative lower bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.dynamics import STATE_SIZE, rollout
from lflh_drake.footprint import covering_circles
from lflh_drake.navigation.costmap import OccupancyGrid, distance_transform, scan_endpoints
from lflh_drake.navigation.global_planner import path_ahead
from lflh_drake.robots import JACKAL, JackalConfig, LidarConfig

# Clearances the field does not resolve beyond this many clearance scales.
_COST_RANGE_SCALES = 3.0
# Speeds (m/s, rad/s) below which the robot counts as standing still, for recovery.
_STANDSTILL_LINEAR = 0.05
_STANDSTILL_ANGULAR = 0.1


@dataclass(frozen=True)
class DwaConfig:
    """DWA settings; the defaults are BARN's ROS DWA on the Jackal (``"barn"``).

    The limits, sample counts, horizon, rate and the path / goal weights are BARN's
    (ROS parameter names in the comments); velocity and acceleration limits are further
    capped by the robot's (see :meth:`limits`). The obstacle and speed terms are this
    implementation's: ROS scores the costmap's inflation cost along the arc (zero past
    the 0.30 m inflation radius); here the cost decays smoothly with the clearance.

    ``footprint_padding`` is kept around the robot's footprint box
    (``JackalConfig.footprint``, 0.508 x 0.430 m, already ~4 cm per side larger than the
    0.42 x 0.33 m that BARN's config pads by 0.1 m, so 0.05 m here gives about the same
    padded box). Clearances are lower bounds, short of the truth by up to the disc bulge
    (:func:`lflh_drake.footprint.covering_circles`) plus ``2 sqrt(2) grid_resolution``,
    so the real margin is a few cm larger still. Lengths in m, times in s, angles in rad.
    """

    max_linear_velocity: float = 0.5  # m/s (max_vel_x)
    min_linear_velocity: float = 0.0  # m/s (min_vel_x: no reversing outside recovery)
    max_angular_velocity: float = 1.57  # rad/s (max_vel_theta)
    max_linear_acceleration: float = 10.0  # m/s^2 (acc_lim_x)
    max_angular_acceleration: float = 20.0  # rad/s^2 (acc_lim_theta)
    num_linear_samples: int = 6  # vx_samples
    num_angular_samples: int = 20  # vth_samples
    sim_time: float = 2.0  # s, arc horizon
    sim_step: float = 0.1  # s between rolled-out poses
    control_rate_hz: float = 20.0  # controller_frequency
    path_distance_weight: float = 0.75  # pdist_scale
    goal_distance_weight: float = 1.0  # gdist_scale
    obstacle_weight: float = 0.5
    speed_weight: float = 0.2
    clearance_scale: float = 0.1  # m, decay length of the obstacle cost
    footprint_padding: float = 0.05  # m around the robot's footprint box
    forward_point_distance: float = 0.325  # m
    local_goal_distance: float = 3.0  # m along the global path
    grid_resolution: float = 0.025  # m, local distance field
    footprint_discs: tuple[int, int] = (4, 3)  # discs covering the footprint (x, y)
    goal_tolerance: float = 0.25  # m: within this of the path's end the robot stops
    rotate_velocity: float = 1.0  # rad/s, turning in place during recovery
    rotate_tolerance: float = math.radians(10.0)  # rad: heading error that ends turning
    rotate_time: float = 4.0  # s, longest turn in place
    escape_velocity: float = 0.2  # m/s, backing up during recovery
    backup_time: float = 1.0  # s
    stuck_time: float = 5.0  # s
    stuck_distance: float = 0.1  # m

    def __post_init__(self) -> None:
        positive = (
            "max_linear_velocity",
            "max_angular_velocity",
            "max_linear_acceleration",
            "max_angular_acceleration",
            "sim_time",
            "sim_step",
            "control_rate_hz",
            "clearance_scale",
            "grid_resolution",
            "rotate_velocity",
            "rotate_tolerance",
            "rotate_time",
            "escape_velocity",
            "backup_time",
            "stuck_time",
            "stuck_distance",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"DwaConfig.{name} must be > 0, got {getattr(self, name)}")
        non_negative = (
            "path_distance_weight",
            "goal_distance_weight",
            "obstacle_weight",
            "speed_weight",
            "footprint_padding",
            "forward_point_distance",
            "local_goal_distance",
            "goal_tolerance",
        )
        for name in non_negative:
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"DwaConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not -self.max_linear_velocity <= self.min_linear_velocity <= self.max_linear_velocity:
            raise ValueError(
                "DwaConfig needs -max_linear_velocity <= min_linear_velocity <= "
                f"max_linear_velocity, got {self.min_linear_velocity}"
            )
        if self.num_linear_samples < 1 or self.num_angular_samples < 1:
            raise ValueError("DwaConfig needs at least one linear and one angular sample")
        if self.footprint_discs[0] < 1 or self.footprint_discs[1] < 1:
            raise ValueError(f"DwaConfig.footprint_discs must be >= 1, got {self.footprint_discs}")
        if self.escape_velocity > self.max_linear_velocity:
            raise ValueError("DwaConfig needs escape_velocity <= max_linear_velocity")
        if self.sim_step > self.sim_time:
            raise ValueError("DwaConfig needs sim_step <= sim_time")

    @property
    def control_period(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def num_sim_steps(self) -> int:
        return int(round(self.sim_time / self.sim_step))

    def limits(self, robot: JackalConfig = JACKAL) -> tuple[np.ndarray, np.ndarray, float]:
        """(v_max, omega_max), (a_max, alpha_max) and v_min, capped by the robot's limits."""
        velocity = np.minimum(
            [self.max_linear_velocity, self.max_angular_velocity], robot.velocity_limits
        )
        acceleration = np.minimum(
            [self.max_linear_acceleration, self.max_angular_acceleration],
            robot.acceleration_limits,
        )
        return velocity, acceleration, max(self.min_linear_velocity, -velocity[0])


DWA_PRESETS: dict[str, DwaConfig] = {
    # BARN's ROS move_base DWA: 0.5 m/s, 6 x 20 samples, 2 s arcs, 20 Hz.
    "barn": DwaConfig(),
    # The LfLH paper's "DWA 2.0": top speed 2 m/s, samples quadrupled (24 x 80); a longer
    # local goal so that 2 s arcs at 2 m/s do not overshoot it.
    "fast": DwaConfig(
        max_linear_velocity=2.0,
        num_linear_samples=24,
        num_angular_samples=80,
        local_goal_distance=5.0,
    ),
}


def dwa_preset(name: str) -> DwaConfig:
    """One of :data:`DWA_PRESETS` by name (``"barn"`` or ``"fast"``)."""
    if name not in DWA_PRESETS:
        raise ValueError(f"unknown DWA preset {name!r}; choose from {sorted(DWA_PRESETS)}")
    return DWA_PRESETS[name]


# --------------------------------------------------------------------------- geometry


class ObstacleField:
    """Distance to the nearest obstacle point around a centre, as a local grid.

    Points are rasterised into a square, world-aligned grid of half-size ``half_size``
    around ``centre`` and distance-transformed (exact between cell centres). A query
    reads its cell, less a cell diagonal: half for the query's offset from the cell
    centre, half for each point's offset from its cell's centre, so the result is a lower
    bound on the true distance, short of it by at most two cell diagonals
    (``2 sqrt(2) resolution``), and never above the cap ``max_distance``. Points outside
    the window are dropped, and queries outside it read the cap: size the window to hold
    every query plus ``max_distance`` (:func:`field_half_size` does for DWA's arcs).
    """

    def __init__(
        self,
        points: ArrayLike,
        centre: ArrayLike,
        half_size: float,
        resolution: float,
        max_distance: float,
    ) -> None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        centre = np.asarray(centre, dtype=np.float64)
        if centre.shape != (2,):
            raise ValueError(f"centre must have shape (2,), got {centre.shape}")
        if not (half_size > 0.0 and resolution > 0.0 and max_distance > 0.0):
            raise ValueError("half_size, resolution and max_distance must be > 0")
        self._num_cells = max(1, int(np.ceil(2.0 * half_size / resolution)))
        self._origin = centre - 0.5 * self._num_cells * resolution
        self._resolution = resolution
        cells = np.floor((points - self._origin) / resolution).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < self._num_cells), axis=1)
        occupied = np.zeros((self._num_cells, self._num_cells), dtype=bool)
        occupied[cells[inside, 0], cells[inside, 1]] = True
        bound = distance_transform(occupied, resolution, max_distance) - math.sqrt(2.0) * resolution
        # One extra cell, read by every query outside the window: nothing is there.
        self._bound = np.append(bound.ravel(), max_distance)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) points in W -> (...) lower bound (m) on the distance to the nearest
        obstacle point (at most ``max_distance``)."""
        return self.distance_xy(points[..., 0], points[..., 1])

    def distance_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`distance` with the coordinates as separate arrays (saves a stack)."""
        n = self._num_cells
        ix = np.floor((x - self._origin[0]) / self._resolution).astype(np.int64)
        iy = np.floor((y - self._origin[1]) / self._resolution).astype(np.int64)
        inside = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
        return self._bound[np.where(inside, ix * n + iy, n * n)]


def footprint_clearance(
    poses: np.ndarray, field: ObstacleField, circles: tuple[np.ndarray, np.ndarray]
) -> np.ndarray:
    """(..., 3) poses X_WB -> (...) lower bound (m) on the gap between the footprint at
    each pose and the nearest obstacle. Negative values flag a possible overlap; an
    overlap always reads negative, though not as deep as it is."""
    centres, radii = circles
    x, y, yaw = poses[..., 0, None], poses[..., 1, None], poses[..., 2, None]
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    discs = field.distance_xy(
        x + cos_yaw * centres[:, 0] - sin_yaw * centres[:, 1],
        y + sin_yaw * centres[:, 0] + cos_yaw * centres[:, 1],
    )
    return np.min(discs - radii, axis=-1)


def gather_obstacle_points(
    X_WB: ArrayLike,
    ranges: ArrayLike,
    lidar: LidarConfig,
    costmap: OccupancyGrid | None,
    half_size: float,
) -> np.ndarray:
    """(M, 2) obstacle points in W within ``half_size`` (m, a square) of the robot: the
    scan's echoes, plus the costmap's occupied cell centres if a costmap is given."""
    p_WE, hit = scan_endpoints(X_WB, ranges, lidar)
    centre = np.asarray(X_WB, dtype=np.float64)[:2]
    points = p_WE[hit]
    points = points[np.all(np.abs(points - centre) <= half_size, axis=1)]
    if costmap is None:
        return points
    return np.vstack([points, costmap.occupied_points(centre - half_size, centre + half_size)])


# --------------------------------------------------------------------------- sampling


def dynamic_window(
    velocity: ArrayLike,
    config: DwaConfig,
    robot: JackalConfig = JACKAL,
    allow_reverse: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper (v, omega) commands reachable from ``velocity`` in one period.

    The window is the current (v, omega) plus or minus acceleration times the control
    period, intersected with the velocity limits: v from v_min (or -v_max with
    ``allow_reverse``, for recovery) to v_max. When the robot moves outside the limits
    by more than one step (e.g. still backing up), the window shrinks to the reachable
    command nearest to them.
    """
    velocity = np.asarray(velocity, dtype=np.float64)
    if velocity.shape != (2,):
        raise ValueError(f"velocity must have shape (2,), got {velocity.shape}")
    velocity_limits, acceleration_limits, min_linear = config.limits(robot)
    if allow_reverse:
        min_linear = -velocity_limits[0]
    step = acceleration_limits * config.control_period
    # Clipping each limit into the reachable interval intersects the two intervals, or,
    # if they are disjoint, picks the reachable point nearest the limits.
    lower = np.clip([min_linear, -velocity_limits[1]], velocity - step, velocity + step)
    upper = np.clip(velocity_limits, velocity - step, velocity + step)
    return lower, upper


def sample_commands(lower: np.ndarray, upper: np.ndarray, config: DwaConfig) -> np.ndarray:
    """(num_linear_samples * num_angular_samples, 2) commands on a grid over the window.

    Each axis is sampled evenly from lower to upper; the sample nearest zero is moved to
    exactly zero when the window contains it, so driving straight and turning in place
    are always candidates.
    """
    axes = []
    for k, count in enumerate((config.num_linear_samples, config.num_angular_samples)):
        samples = np.linspace(lower[k], upper[k], count)
        if lower[k] <= 0.0 <= upper[k]:
            samples[np.argmin(np.abs(samples))] = 0.0
        axes.append(samples)
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)


# --------------------------------------------------------------------------- scoring


def _distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """(S, 2) points, (K, 2) polyline -> (S,) distance to the nearest point on it."""
    if polyline.shape[0] == 1:
        return np.linalg.norm(points - polyline[0], axis=1)
    start, direction = polyline[:-1], np.diff(polyline, axis=0)
    squared_length = np.maximum(np.sum(direction**2, axis=1), 1e-18)
    dx = points[:, 0, None] - start[:, 0]  # (S, K - 1)
    dy = points[:, 1, None] - start[:, 1]
    t = np.clip((dx * direction[:, 0] + dy * direction[:, 1]) / squared_length, 0.0, 1.0)
    squared = (dx - t * direction[:, 0]) ** 2 + (dy - t * direction[:, 1]) ** 2
    return np.sqrt(np.min(squared, axis=1))


@dataclass(frozen=True)
class ArcEvaluation:
    """Every sampled arc of one DWA step.

    Attributes:
        commands: (S, 2) the sampled (v, omega).
        states: (H + 1, S, 5) the rolled-out states, the current state first.
        clearance: (S,) the smallest footprint clearance (m) along each arc (for an
            inadmissible arc, up to its first pose that comes too close).
        admissible: (S,) arcs that keep the footprint clear (see :func:`evaluate_arcs`).
        cost: (S,) the DWA cost; +inf for inadmissible arcs.
        current_clearance: footprint clearance (m) at the current pose.
    """

    commands: np.ndarray
    states: np.ndarray
    clearance: np.ndarray
    admissible: np.ndarray
    cost: np.ndarray
    current_clearance: float


def evaluate_arcs(
    state: np.ndarray,
    commands: np.ndarray,
    field: ObstacleField,
    path: np.ndarray,
    config: DwaConfig,
    robot: JackalConfig = JACKAL,
    duration: float | None = None,
) -> ArcEvaluation:
    """Rolls out and scores each command held for ``duration`` (default ``sim_time``).

    An arc is admissible if its footprint clearance (a lower bound) stays at or above
    ``footprint_padding`` or, when the robot is already closer than that, at or above
    the current clearance: it may move away, never closer. Either way it stays at or
    above zero, so an admissible arc never risks contact.

    Args:
        state: (5,) current state (x, y, yaw, v, omega).
        commands: (S, 2) candidate commands.
        field: obstacles around the robot.
        path: (K, 2) the stretch of the global path ahead, ending at the local goal.
    """
    duration = config.sim_time if duration is None else duration
    num_steps = max(1, int(round(duration / config.sim_step)))
    circles = covering_circles(robot.footprint, config.footprint_discs)
    current_clearance = float(footprint_clearance(state[:3], field, circles))
    states = rollout(
        np.broadcast_to(state, (commands.shape[0], STATE_SIZE)),
        np.broadcast_to(commands, (num_steps, *commands.shape)),
        config.sim_step,
        robot,
        substeps=2,
    )
    threshold = min(config.footprint_padding, max(current_clearance, 0.0))
    # First a bound from the circumscribed disc alone, for every pose at once; only where
    # it leaves less than a few clearance scales past the padding (beyond that the
    # obstacle cost is negligible) do the footprint's discs matter.
    poses = states[1:, :, :3]
    centres, radii = circles
    circumradius = float(np.max(np.hypot(centres[:, 0], centres[:, 1]) + radii))
    coarse = field.distance_xy(poses[..., 0], poses[..., 1]) - circumradius
    enough = config.footprint_padding + _COST_RANGE_SCALES * config.clearance_scale
    # Step by step, refining only the arcs still clear: in clutter most stop early.
    clearance = np.full(commands.shape[0], np.inf)
    alive = np.ones(commands.shape[0], dtype=bool)
    for step_poses, gap in zip(poses, coarse, strict=True):
        refine = np.flatnonzero(alive & (gap < enough))
        if refine.size:
            gap = gap.copy()
            gap[refine] = footprint_clearance(step_poses[refine], field, circles)
        clearance = np.where(alive, np.minimum(clearance, gap), clearance)
        alive &= gap >= threshold
        if not alive.any():
            break
    admissible = clearance >= threshold

    end = states[-1, admissible]
    forward = end[:, :2] + config.forward_point_distance * np.stack(
        [np.cos(end[:, 2]), np.sin(end[:, 2])], axis=1
    )
    velocity_limits, _, _ = config.limits(robot)
    excess = np.maximum(clearance[admissible] - config.footprint_padding, 0.0)
    cost = np.full(commands.shape[0], np.inf)
    cost[admissible] = (
        config.path_distance_weight * _distance_to_polyline(forward, path)
        + config.goal_distance_weight * np.linalg.norm(forward - path[-1], axis=1)
        + config.obstacle_weight * np.exp(-excess / config.clearance_scale)
        + config.speed_weight * (velocity_limits[0] - commands[admissible, 0]) / velocity_limits[0]
    )
    return ArcEvaluation(commands, states, clearance, admissible, cost, current_clearance)


# --------------------------------------------------------------------------- control


class RecoveryMode(IntEnum):
    NONE = 0  # normal DWA
    ROTATE = 1  # turning in place toward the path
    BACKUP = 2  # backing up straight


@dataclass(frozen=True)
class DwaMemory:
    """What DWA carries from one control step to the next.

    Attributes:
        mode: the recovery behaviour in progress.
        mode_time_left: s left of it (turning: the longest it may still turn).
        rotate_sign: +1 turns left, -1 right (while turning).
        anchor_xy: where the stuck detector last saw the robot (W, m); NaN at first.
        anchor_time: s spent within ``stuck_distance`` of the anchor.
    """

    mode: RecoveryMode = RecoveryMode.NONE
    mode_time_left: float = 0.0
    rotate_sign: float = 0.0
    anchor_xy: tuple[float, float] = (math.nan, math.nan)
    anchor_time: float = 0.0

    SIZE: ClassVar[int] = 6  # entries of the vector form

    def to_vector(self) -> np.ndarray:
        return np.array(
            [
                float(self.mode),
                self.mode_time_left,
                self.rotate_sign,
                *self.anchor_xy,
                self.anchor_time,
            ]
        )

    @classmethod
    def from_vector(cls, vector: ArrayLike) -> DwaMemory:
        vector = np.asarray(vector, dtype=np.float64)
        if vector.shape != (cls.SIZE,):
            raise ValueError(f"a DwaMemory vector has shape ({cls.SIZE},), got {vector.shape}")
        return cls(
            RecoveryMode(int(round(vector[0]))),
            float(vector[1]),
            float(vector[2]),
            (float(vector[3]), float(vector[4])),
            float(vector[5]),
        )


@dataclass(frozen=True)
class DwaDecision:
    """The outcome of one control step.

    Attributes:
        command: (2,) (v [m/s], omega [rad/s]), inside the dynamic window.
        memory: the memory for the next step.
        evaluation: the scored arcs (None when the robot is at the goal).
    """

    command: np.ndarray
    memory: DwaMemory
    evaluation: ArcEvaluation | None


def field_half_size(config: DwaConfig, robot: JackalConfig = JACKAL) -> float:
    """Half-size (m) of the square obstacle window that every arc's footprint (and the
    clearances that still cost something) fits in."""
    velocity_limits, _, _ = config.limits(robot)
    reach = max(velocity_limits[0], config.escape_velocity) * config.sim_time
    return reach + 0.5 * math.hypot(*robot.footprint) + _field_range(config, robot)


def _field_range(config: DwaConfig, robot: JackalConfig) -> float:
    # Distances are resolved as far as the footprint's circumscribed disc plus the padding
    # plus the scales over which the obstacle cost still matters, plus the field's own
    # error: poses beyond that from every obstacle skip the disc-by-disc test.
    return (
        0.5 * math.hypot(*robot.footprint)
        + config.footprint_padding
        + _COST_RANGE_SCALES * config.clearance_scale
        + 2.0 * math.sqrt(2.0) * config.grid_resolution
        + config.grid_resolution
    )


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def dwa_step(
    state: ArrayLike,
    obstacle_points: ArrayLike,
    path: ArrayLike,
    memory: DwaMemory,
    config: DwaConfig,
    robot: JackalConfig = JACKAL,
) -> DwaDecision:
    """One DWA control step: the command to hold for the next control period.

    Args:
        state: (5,) (x, y, yaw, v, omega) of the robot in W.
        obstacle_points: (M, 2) obstacle points in W (m), e.g. from
            :func:`gather_obstacle_points`.
        path: (N, 2) global path in W (m), N >= 1, its last point the goal.
        memory: the previous step's memory (``DwaMemory()`` at the start).
    """
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
        raise ValueError(f"state must be a finite ({STATE_SIZE},) vector, got {state}")
    if not isinstance(memory, DwaMemory):
        raise ValueError(f"memory must be a DwaMemory, got {type(memory).__name__}")
    position, yaw, velocity = state[:2], float(state[2]), state[3:5]
    lower, upper = dynamic_window(velocity, config, robot)
    # Recovery may back up: every command is held to the window widened to reversing.
    reach_lower, reach_upper = dynamic_window(velocity, config, robot, allow_reverse=True)
    path = np.asarray(path, dtype=np.float64)
    ahead = path_ahead(path, position, config.local_goal_distance)
    dt = config.control_period

    def decide(
        command: np.ndarray, new_memory: DwaMemory, evaluation: ArcEvaluation | None
    ) -> DwaDecision:
        return DwaDecision(np.clip(command, reach_lower, reach_upper), new_memory, evaluation)

    if np.linalg.norm(position - path[-1]) < config.goal_tolerance:
        return decide(np.zeros(2), DwaMemory(), None)

    field = ObstacleField(
        obstacle_points,
        position,
        field_half_size(config, robot),
        config.grid_resolution,
        _field_range(config, robot),
    )
    evaluation = evaluate_arcs(
        state, sample_commands(lower, upper, config), field, ahead, config, robot
    )

    # Stuck detector: time spent within stuck_distance of an anchor point.
    anchor = np.asarray(memory.anchor_xy)
    if not np.all(np.isfinite(anchor)) or np.linalg.norm(position - anchor) > config.stuck_distance:
        memory = replace(
            memory, anchor_xy=(float(position[0]), float(position[1])), anchor_time=0.0
        )
    else:
        memory = replace(memory, anchor_time=memory.anchor_time + dt)

    goal_direction = ahead[-1] - position
    heading_error = _wrap(math.atan2(goal_direction[1], goal_direction[0]) - yaw)
    moving = abs(velocity[0]) > _STANDSTILL_LINEAR or abs(velocity[1]) > _STANDSTILL_ANGULAR
    aligned = abs(heading_error) <= config.rotate_tolerance
    # Blocked: standing still is all that is left, or the best there is. Nothing in BARN
    # moves, so waiting never helps.
    best = int(np.argmin(evaluation.cost))
    blocked = not evaluation.admissible[best] or not np.any(evaluation.commands[best] != 0.0)

    def best_arc(new_memory: DwaMemory) -> DwaDecision:
        return decide(evaluation.commands[best], new_memory, evaluation)

    if memory.mode == RecoveryMode.NONE:
        stuck = memory.anchor_time > config.stuck_time
        if not (blocked or stuck):
            return best_arc(memory)
        if blocked and moving and not stuck:
            # Nothing admissible at speed: brake as hard as the window allows first.
            return decide(np.zeros(2), memory, evaluation)
        # Recover: turn toward the path (unless already facing it), then back up.
        memory = replace(
            memory,
            mode=RecoveryMode.BACKUP if stuck and aligned else RecoveryMode.ROTATE,
            mode_time_left=config.backup_time if stuck and aligned else config.rotate_time,
            rotate_sign=math.copysign(1.0, heading_error),
            anchor_time=0.0,
        )

    if memory.mode == RecoveryMode.ROTATE:
        if aligned and not blocked:
            return best_arc(DwaMemory(anchor_xy=memory.anchor_xy))
        turn = np.array([0.0, memory.rotate_sign * config.rotate_velocity])
        turn_time = min(abs(heading_error) / config.rotate_velocity, memory.mode_time_left)
        # No turning the long way round: past ~100 deg a box's corners sweep every point
        # within its circumradius, so if the short way is blocked, so is that.
        if (
            not aligned
            and memory.mode_time_left > 0.0
            and _is_clear(state, turn, turn_time, field, ahead, config, robot)
        ):
            new_memory = replace(memory, mode_time_left=memory.mode_time_left - dt)
            return decide(turn, new_memory, evaluation)
        memory = replace(memory, mode=RecoveryMode.BACKUP, mode_time_left=config.backup_time)

    # RecoveryMode.BACKUP
    back = np.array([-config.escape_velocity, 0.0])
    if memory.mode_time_left > 0.0 and _is_clear(
        state, back, memory.mode_time_left, field, ahead, config, robot
    ):
        return decide(back, replace(memory, mode_time_left=memory.mode_time_left - dt), evaluation)
    # Backing up is blocked too (or done): stop, and let normal DWA try again.
    return decide(
        np.zeros(2), replace(memory, mode=RecoveryMode.NONE, mode_time_left=0.0), evaluation
    )


def _is_clear(
    state: np.ndarray,
    command: np.ndarray,
    duration: float,
    field: ObstacleField,
    path: np.ndarray,
    config: DwaConfig,
    robot: JackalConfig,
) -> bool:
    # Recovery moves may come closer than the padding, never risk contact.
    horizon = max(duration, config.sim_step)
    arc = evaluate_arcs(state, command[None, :], field, path, config, robot, duration=horizon)
    return bool(arc.clearance[0] >= 0.0)
