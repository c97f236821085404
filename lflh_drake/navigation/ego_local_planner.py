"""One Ego-Planner replan (Zhou et al. 2020) on a local voxel map, as its code does it.

``plan_rebound`` is Ego-Planner's ``reboundReplan``:

1. **Initial trajectory** toward the local target: from rest or after a failure, a
   quintic from the start state to the target state sampled every knot span; while
   flying, the rest of the current trajectory plus a quintic to the new target,
   resampled every ``control_point_distance`` of arc length; after failures (not Ego-
   Planner's), an A* path given as ``guide``. Then a cubic B-spline whose first and last
   three control points are pinned by the start and end position, velocity and
   acceleration, its interior fitted to the samples.
2. **{p, v} pairs**: the control polygon is checked against the inflated map; around each
   colliding segment A* finds a free path, and each control point inside it gets a pair:
   v = unit direction from the point to where the plane through it, normal to the
   polygon, cuts the A* path; p = the obstacle's surface along v.
3. **Solve** (:class:`lflh_drake.ego_planner.EgoPairSolver`: the decoder's J_s + J_d with
   the pair term as J_c; convex with the pairs fixed).
4. **Rebound**: control points in the first two thirds that are newly in an obstacle (no
   pair already holds them off) get pairs from another A*, and the problem is solved again
   (up to ``max_rebounds``). If the result still collides (checked along the curve over
   its first two thirds, as Ego-Planner), pairs are added for every colliding segment, lc
   doubles and it is solved again (up to ``max_restarts``).
5. **Time re-allocation**: where a velocity or acceleration control point exceeds its
   limit by more than ``feasibility_tolerance``, the knot span is stretched by
   Ego-Planner's ratio max(v / v_max, sqrt(a / a_max)), the ends are re-pinned and the
   pair problem is solved again from the stretched curve; Ego-Planner refits the stretched
   curve with a fitness term instead. Repeated up to ``max_reallocations`` times, each
   result checked against the map like the first.

Collisions are inflated voxels, except that a curve starting inside the inflation may
leave it within ``escape_time`` without touching an obstacle (:func:`first_collision`;
not Ego-Planner's, whose one-voxel inflation rarely puts the body inside it).
Feasibility is per axis as Ego-Planner's code, or on the norms (``feasibility_norm``).

A plan that cannot be made collision-free and feasible is a failure (``LocalPlan.success``
False with a reason), never an exception; :func:`stopping_control_points` gives the
emergency stop. Units: m, s; frame W (z up).
"""

from __future__ import annotations

import functools
import time as _time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from pydrake.math import BsplineBasis
from pydrake.trajectories import BsplineTrajectory

from lflh_drake import bspline
from lflh_drake.ego_planner import EgoPairSolver, EgoPlannerConfig
from lflh_drake.navigation.astar3d import astar_path
from lflh_drake.navigation.voxel_map import VoxelMap, VoxelMapConfig

# Ego-Planner refuses plans from start states this close to the target.
_MIN_SAMPLES = 7


@dataclass(frozen=True)
class EgoLocalPlannerConfig:
    """Every number of the online Ego-Planner; Ego-Planner's simulator defaults (m, s)."""

    max_velocity: float = 2.0  # m/s, max_vel
    max_acceleration: float = 3.0  # m/s^2, max_acc
    smoothness_weight: float = 1.0  # lambda_smooth
    collision_weight: float = 0.5  # lambda_collision
    feasibility_weight: float = 0.1  # lambda_feasibility
    clearance: float = 0.5  # dist0: the {p, v} pairs' safety distance
    control_point_distance: float = 0.4  # ctrl_pt_dist; knot span = it / v_max * 1.2
    planning_horizon: float = 7.5  # planning_horizon: the local target's distance
    feasibility_tolerance: float = 0.05  # limits may be exceeded by this fraction
    # "axis": each coordinate of velocity and acceleration within its limit, as Ego-
    # Planner's code (a diagonal then flies up to sqrt(3) v_max); "speed": their norms.
    feasibility_norm: str = "axis"
    checked_fraction: float = 2.0 / 3.0  # of a plan's duration checked against the map
    max_rebounds: int = 20
    max_restarts: int = 3
    max_reallocations: int = 3
    pair_slots: int = 4  # pairs kept per control point (the newest)
    astar_max_expansions: int = 5000  # ~35 ms; a 1.5-3 m detour takes < 1000
    emergency_time: float = 1.0  # s: a collision this close with no new plan stops
    # s: a curve that starts inside the inflation may take this long to leave it (not
    # Ego-Planner's: see first_collision)
    escape_time: float = 0.5
    no_replan_distance: float = 1.0  # thresh_no_replan: no replans this close to the goal
    replan_period: float = 0.1  # s, 10 Hz
    stop_speed: float = 0.1  # m/s: below it an emergency stop is over
    # The pair solver stops at this gradient (largest entry): 1e-6 moves the solution by
    # ~1e-5 m at most from 1e-8's, for 6% fewer Newton steps (Ego-Planner's L-BFGS stops
    # at a relative gradient of 0.01).
    solver_tolerance: float = 1e-6
    voxel_map: VoxelMapConfig = field(default_factory=VoxelMapConfig)

    def __post_init__(self) -> None:
        for name in (
            "max_velocity",
            "max_acceleration",
            "smoothness_weight",
            "clearance",
            "control_point_distance",
            "planning_horizon",
            "emergency_time",
            "escape_time",
            "replan_period",
            "stop_speed",
            "solver_tolerance",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(
                    f"EgoLocalPlannerConfig.{name} must be > 0, got {getattr(self, name)}"
                )
        for name in ("collision_weight", "feasibility_weight", "feasibility_tolerance"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"EgoLocalPlannerConfig.{name} must be >= 0")
        if self.feasibility_norm not in ("axis", "speed"):
            raise ValueError(
                "EgoLocalPlannerConfig.feasibility_norm must be 'axis' or 'speed', got "
                f"{self.feasibility_norm!r}"
            )
        if not 0.0 < self.checked_fraction <= 1.0:
            raise ValueError("EgoLocalPlannerConfig.checked_fraction must be in (0, 1]")
        for name in ("max_rebounds", "max_restarts", "max_reallocations", "no_replan_distance"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"EgoLocalPlannerConfig.{name} must be >= 0")
        if self.pair_slots < 1 or self.astar_max_expansions < 1:
            raise ValueError("EgoLocalPlannerConfig.pair_slots and astar_max_expansions >= 1")
        if not isinstance(self.voxel_map, VoxelMapConfig):
            raise ValueError("EgoLocalPlannerConfig.voxel_map must be a VoxelMapConfig")

    @property
    def knot_span(self) -> float:
        """Ego-Planner's ts = ctrl_pt_dist / max_vel * 1.2 (0.24 s)."""
        return self.control_point_distance / self.max_velocity * 1.2

    @property
    def braking_distance(self) -> float:
        """v_max^2 / (2 a_max): the local target is at rest when the goal is this close."""
        return self.max_velocity**2 / (2.0 * self.max_acceleration)

    def problem_config(self) -> EgoPlannerConfig:
        """The decoder's problem settings with this planner's weights and limits (3D)."""
        return EgoPlannerConfig(
            dim=3,
            smoothness_weight=self.smoothness_weight,
            collision_weight=self.collision_weight,
            feasibility_weight=self.feasibility_weight,
            clearance=self.clearance,
            max_velocity=self.max_velocity,
            max_acceleration=self.max_acceleration,
            feasibility_norm=self.feasibility_norm,
            tolerance=self.solver_tolerance,
            num_threads=1,
        )


@dataclass(frozen=True)
class PlanStats:
    """Counts and CPU times (s, this thread: a shared machine's load does not count) of
    one replan."""

    solves: int = 0
    rebounds: int = 0
    restarts: int = 0
    reallocations: int = 0
    astar_calls: int = 0
    astar_failures: int = 0
    astar_time: float = 0.0
    solve_time: float = 0.0
    total_time: float = 0.0


@dataclass(frozen=True, eq=False)
class LocalPlan:
    """A uniform cubic B-spline in absolute time: t in [start_time, start_time + (n - 3) dt].

    Attributes:
        control_points: (n, 3) in W (m).
        knot_span: dt (s).
        start_time: s (simulation time).
        success: collision-free over the checked part and within the limits (or a
            stopping trajectory, which is what it is).
        reason: "ok", or why the plan failed; "stop" for an emergency stop.
        stats: the replan's counters and timings.
    """

    control_points: np.ndarray
    knot_span: float
    start_time: float
    success: bool
    reason: str = "ok"
    stats: PlanStats = PlanStats()

    @property
    def duration(self) -> float:
        return (self.control_points.shape[0] - 3) * self.knot_span

    @property
    def end_time(self) -> float:
        return self.start_time + self.duration

    def sample(self, times: ArrayLike, derivative: int = 0) -> np.ndarray:
        """(T, 3) position (or derivative) at absolute ``times``; before the start and
        after the end the end points are held at rest."""
        times = np.asarray(times, dtype=np.float64)
        values = _evaluate_spline(
            self.control_points, self.knot_span, times - self.start_time, derivative
        )
        if derivative:
            values[(times < self.start_time) | (times > self.end_time)] = 0.0
        return values

    def state(self, t: float) -> np.ndarray:
        """(3, 3) rows position, velocity, acceleration at absolute time t."""
        return np.concatenate([self.sample([t], k) for k in range(3)])

    @functools.cached_property
    def trajectory(self) -> BsplineTrajectory:
        """:meth:`to_bspline_trajectory`, built once (an output port hands it out)."""
        return self.to_bspline_trajectory()

    def to_bspline_trajectory(self) -> BsplineTrajectory:
        """The same curve as a Drake BsplineTrajectory (3 rows) in absolute time."""
        n = self.control_points.shape[0]
        knots = self.start_time + (np.arange(n + 4) - 3.0) * self.knot_span
        return BsplineTrajectory(
            BsplineBasis(4, knots.tolist()), [q.reshape(3, 1) for q in self.control_points]
        )


def _evaluate_spline(
    control: np.ndarray, knot_span: float, local_times: np.ndarray, derivative: int
) -> np.ndarray:
    """A uniform cubic B-spline's ``derivative`` at times (T,) from its start, clipped to
    its span: ``bspline.sample_matrix`` without the (T, n) matrix (the checks call this
    at 30 Hz)."""
    segments = control.shape[0] - 3
    scaled = np.clip(local_times / knot_span, 0.0, segments)
    segment = np.minimum(scaled.astype(np.int64), segments - 1)
    s = scaled - segment
    ones, zeros = np.ones_like(s), np.zeros_like(s)
    monomials = {
        0: (ones, s, s**2, s**3),
        1: (zeros, ones, 2.0 * s, 3.0 * s**2),
        2: (zeros, zeros, 2.0 * ones, 6.0 * s),
    }[derivative]
    weights = np.stack(monomials, axis=1) @ bspline.BASIS / knot_span**derivative
    neighbours = control[segment[:, None] + np.arange(4)]  # (T, 4, 3)
    return np.einsum("tk,tkd->td", weights, neighbours)


# -- pieces of a replan ------------------------------------------------------------------


def local_target(
    position: ArrayLike,
    global_start: ArrayLike,
    goal: ArrayLike,
    config: EgoLocalPlannerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Ego-Planner's local target and its velocity on the straight global path.

    The point of the segment ``global_start`` -> ``goal`` past the one closest to
    ``position`` that lies ``planning_horizon`` from it (the goal when that is nearer);
    its velocity is v_max along the path, or zero when the goal is within braking
    distance of it.
    """
    position, start, goal = (
        np.asarray(a, dtype=np.float64).reshape(3) for a in (position, global_start, goal)
    )
    chord = goal - start
    length = float(np.linalg.norm(chord))
    if length < 1e-9:
        return goal.copy(), np.zeros(3)
    direction = chord / length
    offset = start - position
    along = float(offset @ direction)
    closest = float(np.clip(-along, 0.0, length))
    discriminant = along**2 - offset @ offset + config.planning_horizon**2
    reach = -along + np.sqrt(discriminant) if discriminant >= 0.0 else closest
    s = min(max(reach, closest), length)
    target = start + s * direction
    if np.linalg.norm(goal - target) < config.braking_distance:
        return target, np.zeros(3)
    return target, config.max_velocity * direction


def quintic(
    start_state: np.ndarray, end_state: np.ndarray, duration: float, times: np.ndarray
) -> np.ndarray:
    """Positions (T, 3) of the quintic meeting both (3, 3) states [p, v, a] at 0 and T."""
    (p0, v0, a0), (p1, v1, a1), T = start_state, end_state, duration
    c3 = (20.0 * (p1 - p0) - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T**2) / (2.0 * T**3)
    c4 = (30.0 * (p0 - p1) + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T**2) / (
        2.0 * T**4
    )
    c5 = (12.0 * (p1 - p0) - 6.0 * (v1 + v0) * T + (a1 - a0) * T**2) / (2.0 * T**5)
    t = np.asarray(times, dtype=np.float64)[:, None]
    return p0 + v0 * t + 0.5 * a0 * t**2 + c3 * t**3 + c4 * t**4 + c5 * t**5


def transfer_time(distance: float, config: EgoLocalPlannerConfig) -> float:
    """Ego-Planner's time for the first quintic: a trapezoid at v_max, a_max."""
    v, a = config.max_velocity, config.max_acceleration
    if v**2 / a > distance:
        return float(np.sqrt(max(distance, 1e-6) / a))
    return (distance - v**2 / a) / v + 2.0 * v / a


def pinned_control_points(state: np.ndarray, knot_span: float) -> np.ndarray:
    """Three control points (3, 3) that give a spline end the state [p, v, a] (3, 3)."""
    return bspline.start_matrix(knot_span) @ state


def fit_pinned_bspline(
    points: np.ndarray, knot_span: float, start_state: np.ndarray, end_state: np.ndarray
) -> np.ndarray:
    """Control points (K + 2, 3) through samples (K, 3) one knot span apart.

    The first and last three are pinned by the start and end states [p, v, a]; the rest
    minimise the squared distance of the spline at the inner knots to the samples
    (Ego-Planner's parameterizeToBspline, with the ends exact).
    """
    count = points.shape[0]
    if count < _MIN_SAMPLES:
        raise ValueError(f"need at least {_MIN_SAMPLES} samples, got {count}")
    n = count + 2
    control = np.zeros((n, 3))
    control[:3] = pinned_control_points(start_state, knot_span)
    control[n - 3 :] = pinned_control_points(end_state, knot_span)
    pinned_design, solve_free = _fit_matrices(count)
    rhs = points[1:-1] - pinned_design @ np.concatenate([control[:3], control[n - 3 :]])
    control[3 : n - 3] = solve_free @ rhs
    return control


@functools.lru_cache(maxsize=64)
def _fit_matrices(count: int) -> tuple[np.ndarray, np.ndarray]:
    """For ``count`` samples: the design's columns of the six pinned control points, and
    the least-squares solution operator (pseudo-inverse) of its free columns. The spline
    at knot i is (Q_i + 4 Q_{i+1} + Q_{i+2}) / 6, for the inner samples 1..K-2."""
    n = count + 2
    design = np.zeros((count - 2, n))
    for row, i in enumerate(range(1, count - 1)):
        design[row, i : i + 3] = np.array([1.0, 4.0, 1.0]) / 6.0
    pinned = np.delete(design, np.s_[3 : n - 3], axis=1)
    solve_free = np.linalg.pinv(design[:, 3 : n - 3])
    for array in (pinned, solve_free):
        array.setflags(write=False)
    return pinned, solve_free


def resample_by_arc_length(polyline: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` of arc length along ``polyline`` (M, 3), then its end."""
    steps = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    stations = np.arange(0.0, arc[-1], spacing)
    if arc[-1] - stations[-1] < 1e-6 and stations.size > 1:
        stations = stations[:-1]
    resampled = np.stack([np.interp(stations, arc, polyline[:, k]) for k in range(3)], axis=1)
    return np.vstack([resampled, polyline[-1]])


def feasibility_ratio(
    control_points: np.ndarray, knot_span: float, config: EgoLocalPlannerConfig
) -> float:
    """Ego-Planner's checkFeasibility: max(|v| / v_max, sqrt(|a| / a_max)) over the
    velocity and acceleration control points (each axis, or their norms with
    ``feasibility_norm`` "speed"), when either exceeds its limit by more than
    ``feasibility_tolerance``; 1.0 (feasible) otherwise."""
    velocity = np.diff(control_points, axis=0) / knot_span
    acceleration = np.diff(control_points, n=2, axis=0) / knot_span**2
    if config.feasibility_norm == "speed":
        v = float(np.linalg.norm(velocity, axis=1).max())
        a = float(np.linalg.norm(acceleration, axis=1).max())
    else:
        v = float(np.abs(velocity).max())
        a = float(np.abs(acceleration).max())
    slack = 1.0 + config.feasibility_tolerance
    if v <= config.max_velocity * slack + 1e-4 and a <= config.max_acceleration * slack + 1e-4:
        return 1.0
    return max(v / config.max_velocity, np.sqrt(a / config.max_acceleration), 1.0 + 1e-3)


def stopping_control_points(
    position: ArrayLike, velocity: ArrayLike, config: EgoLocalPlannerConfig, knot_span: float = 0.1
) -> np.ndarray:
    """An emergency stop: braking at a_max along -v to rest, then holding (n, 3).

    The first three control points give the start (p, v, -a_max v/|v|), the last three
    rest at the stopping point p + v |v| / (2 a_max); the ones between follow the braking
    parabola in least squares.
    """
    position = np.asarray(position, dtype=np.float64).reshape(3)
    velocity = np.asarray(velocity, dtype=np.float64).reshape(3)
    speed = float(np.linalg.norm(velocity))
    a = config.max_acceleration
    braking = -velocity / speed * a if speed > 1e-6 else np.zeros(3)
    stop_time = speed / a
    stop = position + velocity * stop_time / 2.0
    count = max(_MIN_SAMPLES, int(np.ceil(stop_time / knot_span)) + 4)
    times = np.arange(count) * knot_span
    t = np.minimum(times, stop_time)[:, None]
    samples = position + velocity * t + 0.5 * braking * t**2
    start = np.stack([position, velocity, braking])
    end = np.stack([stop, np.zeros(3), np.zeros(3)])
    return fit_pinned_bspline(samples, knot_span, start, end)


def first_collision(
    voxel_map: VoxelMap, points: np.ndarray, times: np.ndarray, escape_time: float
) -> float | None:
    """Time of the first sample of a curve (points (T, 3) at ascending times (T,)) that
    counts as a collision on the inflated map, or None.

    A curve that starts inside the inflation may leave it: its leading inflated samples
    do not count while none lies in an obstacle itself (raw occupancy) and they end
    within ``escape_time`` of the start. The map grows around a body that flew close to
    an obstacle it saw late, and without this every plan from there is refused (Ego-
    Planner's small inflation rarely puts the body inside it; a body-sized one does).
    """
    inflated = voxel_map.is_occupied(points)
    if not inflated.any():
        return None
    if inflated[0]:
        outside = np.flatnonzero(~inflated)
        lead = int(outside[0]) if outside.size else len(inflated)
        raw = np.flatnonzero(voxel_map.is_occupied(points[:lead], inflated=False))
        late = np.flatnonzero(times[:lead] - times[0] > escape_time)
        blocked = [int(a[0]) for a in (raw, late) if a.size]
        if blocked:
            return float(times[min(blocked)])
        inflated = inflated[lead:]
        times = times[lead:]
    hit = np.flatnonzero(inflated)
    return None if hit.size == 0 else float(times[hit[0]])


def _surface_pairs(
    voxel_map: VoxelMap, control: np.ndarray, indices: list[int], path: np.ndarray
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Ego-Planner's {p, v} pair of each control point Q_j (j in ``indices``) from an A*
    path (L, 3) around its obstacle: v is the unit direction from Q_j to the nearest point
    where the plane through Q_j normal to the polygon (Q_{j+1} - Q_{j-1}) cuts the path, p
    the first inflated voxel met walking from there back toward Q_j (the obstacle's
    surface), or Q_j itself if there is none. Control points whose plane misses the path
    get none. All control points at once (one map query for all their samples)."""
    j = np.asarray(indices)
    points = control[j]  # (J, 3)
    tangent = control[j + 1] - control[j - 1]
    side = np.einsum("jld,jd->jl", path[None, :, :] - points[:, None, :], tangent)
    before, after = side[:, :-1], side[:, 1:]
    crossing = (before * after <= 0.0) & ((before != 0.0) | (after != 0.0))
    # Where the path does not cross, weight is not finite: masked out by ``crossing``.
    with np.errstate(divide="ignore", invalid="ignore"):
        weight = before / (before - after)
        candidates = path[None, :-1] + weight[..., None] * (path[None, 1:] - path[None, :-1])
        to_candidates = np.linalg.norm(candidates - points[:, None], axis=2)
        nearest = np.argmin(np.where(crossing, to_candidates, np.inf), axis=1)
        offset = candidates[np.arange(len(j)), nearest] - points
        length = np.linalg.norm(offset, axis=1)
    valid = crossing.any(axis=1) & (length >= 1e-5)
    if not valid.any():
        return {}
    j, points, offset, length = j[valid], points[valid], offset[valid], length[valid]
    # From the path back toward Q_j every resolution (np.arange(length, -1e-12, -res)).
    res = voxel_map.resolution
    counts = np.ceil((length + 1e-12) / res).astype(np.int64)
    a = length[:, None] - res * np.arange(counts.max())[None, :]
    inside = np.arange(counts.max())[None, :] < counts[:, None]
    samples = points[:, None, :] + (a / length[:, None])[..., None] * offset[:, None, :]
    occupied = np.zeros(a.shape, dtype=bool)
    occupied[inside] = voxel_map.is_occupied(samples[inside])
    hit = occupied.any(axis=1)
    first = np.argmax(occupied, axis=1)
    rows = np.arange(len(j))
    base = np.where(hit, np.minimum(a[rows, first] + res, length), a[rows, counts - 1])
    surface = points + (base / length)[:, None] * offset
    direction = offset / length[:, None]
    return {int(k): (surface[i], direction[i]) for i, k in enumerate(j)}


# -- the planner -------------------------------------------------------------------------


@dataclass
class _Pairs:
    """Pair slots per control point, newest last."""

    points: np.ndarray  # (n, K, 3)
    directions: np.ndarray  # (n, K, 3)
    mask: np.ndarray  # (n, K)

    @classmethod
    def empty(cls, n: int, slots: int) -> _Pairs:
        return cls(np.zeros((n, slots, 3)), np.zeros((n, slots, 3)), np.zeros((n, slots)))

    def add(self, index: int, point: np.ndarray, direction: np.ndarray) -> None:
        # Keep the newest: shift the slots down when they are full.
        used = int(self.mask[index].sum())
        if used == self.mask.shape[1]:
            self.points[index, :-1] = self.points[index, 1:]
            self.directions[index, :-1] = self.directions[index, 1:]
            used -= 1
        self.points[index, used] = point
        self.directions[index, used] = direction
        self.mask[index, used] = 1.0

    def last(self, index: int) -> tuple[np.ndarray, np.ndarray] | None:
        used = int(self.mask[index].sum())
        return (
            None if used == 0 else (self.points[index, used - 1], self.directions[index, used - 1])
        )

    def holds_off(self, index: int, control_point: np.ndarray, resolution: float) -> bool:
        """Whether an existing pair already covers this control point (Ego-Planner:
        (Q - p).v < resolution for some pair: the obstacle is known)."""
        used = self.mask[index] > 0.0
        if not used.any():
            return False
        distance = np.einsum(
            "kd,kd->k", control_point - self.points[index][used], self.directions[index][used]
        )
        return bool(np.any(distance < resolution))


class EgoLocalPlanner:
    """Ego-Planner's replan (see the module docstring) on a :class:`VoxelMap`.

    Holds the pair solver, whose CasADi Functions are built once per number of control
    points and cached, so keep one planner per flight (or share it: that does not change
    a plan).
    """

    def __init__(self, config: EgoLocalPlannerConfig | None = None) -> None:
        config = EgoLocalPlannerConfig() if config is None else config
        if not isinstance(config, EgoLocalPlannerConfig):
            raise ValueError(
                f"config must be an EgoLocalPlannerConfig, got {type(config).__name__}"
            )
        self._config = config
        self._solver = EgoPairSolver(config.problem_config(), pair_slots=config.pair_slots)

    @property
    def config(self) -> EgoLocalPlannerConfig:
        return self._config

    @property
    def solver(self) -> EgoPairSolver:
        """The pair solver (``solver.prepare(range(9, 33))`` builds its Functions ahead)."""
        return self._solver

    # -- initial trajectory --------------------------------------------------------------

    def initial_control_points(
        self,
        start_state: np.ndarray,
        target: np.ndarray,
        target_velocity: np.ndarray,
        previous: LocalPlan | None = None,
        time: float = 0.0,
        waypoint: np.ndarray | None = None,
        guide: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float]:
        """Initial control points (n, 3) and knot span (s).

        Without ``previous``: a quintic from ``start_state`` to the target (through
        ``waypoint`` if given, Ego-Planner's random detour after failures) over
        Ego-Planner's transfer time, sampled every knot span (shortened so that a sample
        falls on the end). With ``previous``: its rest from ``time`` plus a quintic to
        the target, resampled by arc length. With ``guide`` (a free polyline (M, 3)
        from near the start to near the target, an A* path) instead: that polyline,
        resampled every half control point distance, so that the curve keeps to it
        around corners (and flies it slowly until the optimiser straightens it).
        """
        config = self._config
        ts = config.knot_span
        end_state = np.stack([target, target_velocity, np.zeros(3)])
        if guide is not None:
            polyline = np.vstack([start_state[0], guide, target])
            spacing = 0.5 * config.control_point_distance
            return self._fit_polyline(polyline, start_state, end_state, spacing), ts
        if previous is None:
            distance = float(np.linalg.norm(target - start_state[0]))
            duration = max(transfer_time(distance, config), ts)
            count = max(_MIN_SAMPLES, int(np.ceil(duration / ts - 1e-9)) + 1)
            times = np.linspace(0.0, duration, count)
            if waypoint is None:
                samples = quintic(start_state, end_state, duration, times)
            else:
                middle_velocity = (target - start_state[0]) / duration
                middle = np.stack([waypoint, middle_velocity, np.zeros(3)])
                half = duration / 2.0
                first = times <= half
                samples = np.vstack(
                    [
                        quintic(start_state, middle, half, times[first]),
                        quintic(middle, end_state, half, times[~first] - half),
                    ]
                )
            return fit_pinned_bspline(samples, duration / (count - 1), start_state, end_state), (
                duration / (count - 1)
            )
        times = np.arange(time, previous.end_time + 1e-9, ts)
        remainder = previous.sample(times)
        last_state = previous.state(times[-1])
        bridge_time = float(np.linalg.norm(target - last_state[0])) / config.max_velocity * 2.0
        pieces = [remainder]
        if bridge_time > ts:
            bridge_times = np.arange(ts, bridge_time, ts)
            pieces.append(quintic(last_state, end_state, bridge_time, bridge_times))
        polyline = np.vstack([*pieces, target[None, :]])
        spacing = config.control_point_distance
        return self._fit_polyline(polyline, start_state, end_state, spacing), ts

    def _fit_polyline(
        self,
        polyline: np.ndarray,
        start_state: np.ndarray,
        end_state: np.ndarray,
        spacing: float,
    ) -> np.ndarray:
        """Control points through ``polyline`` resampled every ``spacing`` (m; less where
        that gives too few samples), one knot span apart."""
        spacing *= 1.5
        samples = polyline[:1]
        while samples.shape[0] < _MIN_SAMPLES and spacing > 1e-3:
            spacing /= 1.5
            samples = resample_by_arc_length(polyline, spacing)
        if samples.shape[0] < _MIN_SAMPLES:
            raise _PlanFailure("start at the target")
        return fit_pinned_bspline(samples, self._config.knot_span, start_state, end_state)

    # -- collisions and pairs ------------------------------------------------------------

    def _curve_collision_time(
        self, voxel_map: VoxelMap, control: np.ndarray, ts: float
    ) -> float | None:
        """Local time (s) of the first colliding point over the checked fraction
        (:func:`first_collision`)."""
        n = control.shape[0]
        duration = (n - 3) * ts
        length = float(np.linalg.norm(np.diff(control, axis=0), axis=1).sum())
        count = max(int(np.ceil(length / (0.5 * voxel_map.resolution))), 2)
        times = np.linspace(0.0, duration * self._config.checked_fraction, count)
        points = bspline.sample_matrix(times, n, ts) @ control
        return first_collision(voxel_map, points, times, self._config.escape_time)

    def _colliding_segments(
        self, voxel_map: VoxelMap, control: np.ndarray
    ) -> list[tuple[int, int]]:
        """(in, out) control point indices around each colliding stretch of the polygon
        from Q_2 to Q_{n-3}: Q_in the last before it, Q_out the first after it."""
        n = control.shape[0]
        fractions = np.linspace(0.0, 1.0, 11)[:-1]
        first, last = 2, n - 3
        starts = control[first:last]
        ends = control[first + 1 : last + 1]
        points = starts[:, None, :] + fractions[None, :, None] * (ends - starts)[:, None, :]
        occupied = voxel_map.is_occupied(points.reshape(-1, 3)).reshape(points.shape[:2])
        occupied = np.append(occupied.ravel(), voxel_map.is_occupied(control[last][None])[0])
        segments = []
        inside = False
        for sample, occ in enumerate(occupied):
            edge = first + sample // fractions.size  # the edge starts at this control point
            if occ and not inside:
                # The last control point before: the edge's start, unless it is the
                # occupied sample itself.
                inside, in_id = True, edge if sample % fractions.size else edge - 1
            elif not occ and inside:
                inside = False
                segments.append((in_id, edge + 1 if sample % fractions.size else edge))
        return segments  # a stretch that runs into the end is left alone, as Ego-Planner

    def _add_segment_pairs(
        self,
        voxel_map: VoxelMap,
        control: np.ndarray,
        segment: tuple[int, int],
        pairs: _Pairs,
        stats: dict,
    ) -> bool:
        """A* around one segment and pairs for its control points; False if A* failed."""
        in_id, out_id = segment
        # A search that failed between the same voxels in this replan fails again: a
        # failing search costs the whole expansion cap.
        ends = tuple(voxel_map.voxel_indices(control[[in_id, out_id]]).ravel())
        if ends in stats["failed_searches"]:
            stats["astar_failures"] += 1
            return False
        t0 = _time.thread_time()
        path = astar_path(
            voxel_map,
            control[in_id],
            control[out_id],
            self._config.astar_max_expansions,
        )
        stats["astar_time"] += _time.thread_time() - t0
        stats["astar_calls"] += 1
        if path is None or path.shape[0] < 2:
            stats["astar_failures"] += 1
            stats["failed_searches"].add(ends)
            return False
        n = control.shape[0]
        indices = [j for j in range(in_id + 1, out_id) if 3 <= j <= n - 4]
        if not indices:  # an obstacle between two control points: push both
            indices = [j for j in (in_id, out_id) if 3 <= j <= n - 4]
        got = _surface_pairs(voxel_map, control, indices, path)
        if not got:
            return True
        for j, (point, direction) in got.items():
            pairs.add(j, point, direction)
        # Control points without their own intersection borrow a neighbour's pair.
        for j in indices:
            if j in got:
                continue
            nearest = min(got, key=lambda k: abs(k - j))
            pairs.add(j, *got[nearest])
        return True

    def _rebound_segments(
        self, voxel_map: VoxelMap, control: np.ndarray, pairs: _Pairs
    ) -> list[tuple[int, int]] | None:
        """Ego-Planner's check_collision_and_rebound: segments around control points of the
        first two thirds that are in an obstacle no pair holds them off; None when the
        end of the curve is in an obstacle."""
        n = control.shape[0]
        end = n - 3
        last = end - (end - 3) // 3
        occupied = voxel_map.is_occupied(control)
        segments = []
        i = 2
        res = voxel_map.resolution
        while i <= last:
            if occupied[i] and not pairs.holds_off(i, control[i], res):
                before = np.flatnonzero(~occupied[:i])
                after = np.flatnonzero(~occupied[i + 1 :])
                if after.size == 0:
                    return None
                in_id = int(before[-1]) if before.size else 0
                out_id = i + 1 + int(after[0])
                segments.append((in_id, out_id))
                i = out_id + 1
            else:
                i += 1
        return segments

    # -- solving -------------------------------------------------------------------------

    def _optimise(
        self, voxel_map: VoxelMap, control: np.ndarray, ts: float, pairs: _Pairs, stats: dict
    ) -> tuple[np.ndarray, str]:
        """Rebound optimisation; returns the control points and "ok" or why it failed."""
        config = self._config
        lc = config.collision_weight
        rebounds = restarts = 0
        while True:
            t0 = _time.thread_time()
            solution = self._solver.solve(
                control, ts, pairs.points, pairs.directions, pairs.mask, lc
            )
            stats["solve_time"] += _time.thread_time() - t0
            stats["solves"] += 1
            control = solution.control_points
            segments = self._rebound_segments(voxel_map, control, pairs)
            if segments is None:
                return control, "end in an obstacle"
            if segments and rebounds < config.max_rebounds:
                added = [
                    self._add_segment_pairs(voxel_map, control, s, pairs, stats) for s in segments
                ]
                if any(added):
                    rebounds += 1
                    stats["rebounds"] += 1
                    continue
            hit = self._curve_collision_time(voxel_map, control, ts)
            if hit is None:
                return control, "ok"
            if hit <= ts:
                return control, "start in an obstacle"
            if restarts >= config.max_restarts:
                return control, "collides"
            restarts += 1
            stats["restarts"] += 1
            for segment in self._colliding_segments(voxel_map, control):
                self._add_segment_pairs(voxel_map, control, segment, pairs, stats)
            lc *= 2.0

    def plan(
        self,
        voxel_map: VoxelMap,
        start_state: ArrayLike,
        target: ArrayLike,
        target_velocity: ArrayLike,
        time: float,
        previous: LocalPlan | None = None,
        waypoint: ArrayLike | None = None,
        guide: ArrayLike | None = None,
    ) -> LocalPlan:
        """One replan from ``start_state`` (3, 3) [p, v, a] at absolute ``time`` to the
        local target; see the module docstring (and :meth:`initial_control_points` for
        ``previous``, ``waypoint`` and ``guide``). Never raises for a failed plan: the
        result has ``success`` False and a ``reason`` (its curve is the last attempt)."""
        started = _time.thread_time()
        config = self._config
        start_state = np.asarray(start_state, dtype=np.float64).reshape(3, 3)
        target = np.asarray(target, dtype=np.float64).reshape(3)
        target_velocity = np.asarray(target_velocity, dtype=np.float64).reshape(3)
        waypoint = None if waypoint is None else np.asarray(waypoint, dtype=np.float64).reshape(3)
        guide = None if guide is None else np.asarray(guide, dtype=np.float64).reshape(-1, 3)
        stats = dict.fromkeys(
            ("solves", "rebounds", "restarts", "reallocations", "astar_calls", "astar_failures"), 0
        )
        stats.update(astar_time=0.0, solve_time=0.0, failed_searches=set())

        def result(control: np.ndarray, ts: float, reason: str) -> LocalPlan:
            stats["total_time"] = _time.thread_time() - started
            del stats["failed_searches"]
            return LocalPlan(control, ts, float(time), reason == "ok", reason, PlanStats(**stats))

        try:
            control, ts = self.initial_control_points(
                start_state, target, target_velocity, previous, time, waypoint, guide
            )
        except _PlanFailure as failure:
            control = stopping_control_points(start_state[0], start_state[1], config)
            return result(control, 0.1, str(failure))
        try:
            control, ts, reason = self._solve_and_reallocate(
                voxel_map, control, ts, start_state, target, target_velocity, stats
            )
        except (RuntimeError, np.linalg.LinAlgError) as error:
            # A breakdown inside CasADi or numpy is a failed plan (the caller stops).
            return result(control, ts, f"solver error: {error}".splitlines()[0])
        return result(control, ts, reason)

    def _solve_and_reallocate(
        self,
        voxel_map: VoxelMap,
        control: np.ndarray,
        ts: float,
        start_state: np.ndarray,
        target: np.ndarray,
        target_velocity: np.ndarray,
        stats: dict,
    ) -> tuple[np.ndarray, float, str]:
        """Steps 2-5 of the module docstring from the initial control points."""
        config = self._config
        pairs = _Pairs.empty(control.shape[0], config.pair_slots)
        for segment in self._colliding_segments(voxel_map, control):
            self._add_segment_pairs(voxel_map, control, segment, pairs, stats)
        control, reason = self._optimise(voxel_map, control, ts, pairs, stats)
        if reason != "ok":
            return control, ts, reason
        end_state = np.stack([target, target_velocity, np.zeros(3)])
        for _ in range(config.max_reallocations):
            ratio = feasibility_ratio(control, ts, config)
            if ratio <= 1.0:
                break
            stats["reallocations"] += 1
            ts *= ratio
            control = control.copy()
            control[:3] = pinned_control_points(start_state, ts)
            control[-3:] = pinned_control_points(end_state, ts)
            control, reason = self._optimise(voxel_map, control, ts, pairs, stats)
            if reason != "ok":
                return control, ts, reason
        if feasibility_ratio(control, ts, config) > 1.0:
            return control, ts, "infeasible"
        return control, ts, "ok"


class _PlanFailure(Exception):
    """A replan that cannot start (internal: ``plan`` turns it into a failed LocalPlan)."""
