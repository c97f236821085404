"""How the learned planner is deployed: the HLSD-style safety check and the recoveries.

Before a command is sent, it is rolled forward with the plant's own dynamics
(:func:`lflh_drake.dynamics.held_command_rollout`) and the padded footprint is tested
against the scan's hit points (and, optionally, remembered obstacles behind the LiDAR,
:func:`blind_points_body`) at poses spaced so that the robot neither travels nor turns
far between two of them. :func:`decide` wraps f_theta in a small state machine: slow
down, track the global path, turn to face the local goal (in place or on a short arc)
or back up. Every control step ends in one :class:`Branch`, which the closed loop logs.

:data:`DEPLOYMENT_PRESETS` names three deployments (``lflh evaluate --deployment``):
``network`` (f_theta alone), ``authors`` (the authors' code, field notes sec. 3) and
``full`` (this module's defaults); any :class:`SafetyConfig` field can be overridden from
a file (:func:`deployment_config`). What each part buys is measured by
``benchmarks/bench_deployment_ablation.py``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

from lflh_drake.dynamics import held_command_rollout
from lflh_drake.footprint import contains_points, points_inside, to_body_frame
from lflh_drake.planner.local_goal import LOCAL_GOAL_DISTANCE
from lflh_drake.robots import JACKAL, JackalConfig

_MAX_HORIZON = 10.0  # s, bounds the rollout of a near-zero speed
_MAX_CHECKED_POSES = 256  # bounds the check's cost for slow, fast-turning commands


class Branch(IntEnum):
    """What the deployed planner sent in one control step."""

    NETWORK = 0  # f_theta's command as is
    SLOWED = 1  # f_theta's command scaled down, v and omega alike: the same arc, slower
    SLOWED_TIGHTER = 2  # f_theta's turn rate at a fraction of its speed: a tighter arc
    PATH_TRACKING = 3  # pure pursuit of the global path
    TURN = 4  # turning in place toward the local goal
    ARC_TURN = 5  # turning toward the local goal on a short arc, backward or forward
    BACK_UP = 6
    ESCAPE = 7  # a recovery that is safe only for the true collision footprint
    STOP = 8  # nothing was safe
    NO_PATH = 9  # no global path yet

    @property
    def label(self) -> str:
        """The branch's name in results columns (``share_steps_<label>``)."""
        return self.name.lower()


BRANCH_SHARE_COLUMNS = tuple(
    f"share_{kind}_{branch.label}" for kind in ("steps", "distance") for branch in Branch
)
"""Results columns: the fraction of control steps, then of distance, in each branch."""


class Mode(IntEnum):
    """What the state machine is committed to between control steps."""

    DRIVE = 0
    FACE_GOAL = 1
    BACK_UP = 2


@dataclass(frozen=True)
class DeploymentState:
    """The planner's memory between control steps.

    ``backup_origin``: (x, y) in W where the current back-up began; ``turn_sign``: +1 to
    turn left, -1 right, kept while a recovery turn lasts so that a goal straight behind
    does not flip the turn back and forth.
    """

    mode: Mode = Mode.DRIVE
    backup_origin: tuple[float, float] = (math.nan, math.nan)
    turn_sign: float = 1.0


@dataclass(frozen=True)
class SafetyConfig:
    """Every number of the deployment around f_theta (m, s, rad). Defaults: ``full``."""

    # False: f_theta's command is sent as is, every step (no check, no recovery).
    check: bool = True
    horizon: float = 0.5  # s of rolled-out motion checked
    # ... or longer, so that a slow command is checked over at least this much travel (m):
    # otherwise creeping at a few cm/s always looks safe and the robot wedges itself
    # against an obstacle.
    min_travel: float = 0.3
    step: float = 0.05  # s between checked poses, at most
    # ... and closer still, so that between two checked poses the robot travels at most
    # ``max_pose_travel`` (m) and turns at most ``max_pose_rotation`` (rad).
    max_pose_travel: float = 0.02
    max_pose_rotation: float = float(np.deg2rad(3.0))
    # m added to each side of the (already conservative) footprint; BARN's narrowest
    # gaps leave ~0.45 m, so more padding would stop the robot at every one of them.
    padding: float = 0.0
    # Before recovering, the proposed command is tried at these fractions of its speed ...
    slow_down_factors: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1)
    # ... keeping its turn rate (a tighter arc, Branch.SLOWED_TIGHTER) or scaling it too
    # (the same arc, Branch.SLOWED). Measured on the tuning worlds (shipped jackal-2.0):
    # the same arc stopped the robot wedged between cylinders in 7 of 96 worlds; turning
    # harder while slowing steers clear of the cylinder that made the command unsafe.
    slow_down_keeps_turn_rate: bool = True
    recovery_turn_rate: float = 1.5  # rad/s when turning in place
    backup_speed: float = -0.2  # m/s
    backup_distance: float = 0.25  # m reversed before the robot turns to the goal again
    # True: a recovery lasts until done (facing the goal, ``backup_distance`` reversed);
    # False: one control step, then f_theta is asked again (the authors' code).
    commit_recoveries: bool = True
    # Where turning in place sweeps a corner into an obstacle, the turn toward the goal
    # is tried on arcs backward, then forward, at this speed (m/s): a three-point turn.
    # 0: no arcs.
    recovery_arc_speed: float = 0.3
    # When no slowed-down f_theta command is safe, track the global path itself at these
    # speeds (m/s; pure pursuit of the path point ``tracking_lookahead`` m ahead) before
    # recovering. The path keeps to the middle of gaps that f_theta's command, a few cm
    # off, cannot thread with the footprint's few cm of margin. Empty: never.
    tracking_speeds: tuple[float, ...] = (0.5, 0.25)
    tracking_lookahead: float = 0.5  # m
    # f_theta's command counts as standing still below both (m/s, rad/s): then the robot
    # tracks the path instead. Behaviour cloning can learn "keep the current velocity",
    # and from rest a planner may answer (0, 0) forever. 0, 0: never.
    standstill_speed: float = 0.05
    standstill_turn_rate: float = 0.1
    turn_in_place_above: float = float(np.deg2rad(60.0))  # rad heading error to the goal
    turn_in_place_until: float = float(np.deg2rad(10.0))  # rad
    local_goal_distance: float = LOCAL_GOAL_DISTANCE  # m (what f_theta was trained with)
    # The local goal is pulled back along the path until the straight line to it clears
    # the scan's hit points by this much (m); None keeps the first point past lookahead.
    goal_sight_half_width: float | None = 0.1
    # Check turns and back-ups also against costmap cells behind the LiDAR's view.
    costmap_behind_lidar: bool = True
    # When no recovery keeps the planning footprint clear, try them with the robot's true
    # collision footprint before stopping. Costmap cells are cell centres, up to half a
    # cell off the surface, and a robot braked to rest a few cm from a cylinder could
    # otherwise never move again (tuning worlds 4 and 85 with the shipped jackal-2.0).
    escape_with_collision_footprint: bool = True
    # s from the scan to the command reaching the wheels. The check rolls the robot on at
    # its current velocity for this long (the commands already sent act until this one
    # arrives) and tests each command from there. 0: commands act at once (``ideal``);
    # a ROS Jackal and ``--realism jackal`` show about 0.1 s.
    command_latency: float = 0.0
    # m/s^2: the linear acceleration (and braking) limit of the check's rollouts. None:
    # the robot's own (JackalConfig, 20 m/s^2, the kinematic plant's). The multibody Jackal
    # of ``--realism jackal`` brakes from 2 m/s in 0.44 m, about 4.5 m/s^2
    # (benchmarks/bench_jackal_fidelity.py); a check that assumes 20 m/s^2 finds a stop
    # "safe" 0.3 m too late.
    check_linear_acceleration: float | None = None
    # s: also require that the robot, after holding the command this long, can still
    # brake to rest (command (0, 0)) clear. The check tests each command only over its
    # horizon, so at speed a command can pass while the next step finds nothing safe and
    # braking comes too late; one control period (0.04 s) makes "stop at the next step"
    # always available. None: no braking tail (the paper's check).
    brake_after: float | None = None
    # Also check each command with its turn rate scaled by 1 + this: a command is safe
    # only if both arcs are. The multibody Jackal of ``--realism jackal`` turns tighter
    # than commanded at speed (1 m/s at 1 rad/s: a 0.815 m arc, 23 % tighter;
    # benchmarks/bench_jackal_fidelity.py), and the check's nominal arc then misses the
    # inside corner. 0: the nominal arc only.
    turn_rate_margin: float = 0.0

    def __post_init__(self) -> None:
        positive = ("horizon", "step", "max_pose_travel", "max_pose_rotation")
        non_negative = (
            "min_travel",
            "padding",
            "recovery_turn_rate",
            "backup_distance",
            "recovery_arc_speed",
            "tracking_lookahead",
            "standstill_speed",
            "standstill_turn_rate",
            "turn_in_place_until",
            "local_goal_distance",
            "command_latency",
            "turn_rate_margin",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"SafetyConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in non_negative:
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"SafetyConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.backup_speed < 0.0:
            raise ValueError(f"SafetyConfig.backup_speed must be < 0, got {self.backup_speed}")
        if not self.slow_down_factors or not all(0.0 < f <= 1.0 for f in self.slow_down_factors):
            raise ValueError(
                "SafetyConfig.slow_down_factors must be a non-empty list of fractions in "
                f"(0, 1], got {self.slow_down_factors}"
            )
        if any(not s > 0.0 for s in self.tracking_speeds):
            raise ValueError(
                f"SafetyConfig.tracking_speeds must be > 0, got {self.tracking_speeds}"
            )
        if not self.turn_in_place_above >= self.turn_in_place_until:
            raise ValueError("SafetyConfig needs turn_in_place_above >= turn_in_place_until")
        if self.goal_sight_half_width is not None and not self.goal_sight_half_width > 0.0:
            raise ValueError("SafetyConfig.goal_sight_half_width must be > 0 or null")
        nullable = (("check_linear_acceleration", "> 0", "m/s^2"), ("brake_after", ">= 0", "s"))
        for name, bound, unit in nullable:
            value = getattr(self, name)
            if value is not None and not (
                math.isfinite(value) and (value > 0.0 if bound == "> 0" else value >= 0.0)
            ):
                raise ValueError(
                    f"SafetyConfig.{name} must be a finite number {bound} ({unit}) or null, "
                    f"got {value}"
                )

    def rollout_robot(self, robot: JackalConfig) -> JackalConfig:
        """The robot model the check rolls commands out with: ``robot``, with
        ``check_linear_acceleration`` as its linear acceleration limit if set."""
        if self.check_linear_acceleration is None:
            return robot
        return dataclasses.replace(robot, max_linear_acceleration=self.check_linear_acceleration)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


DEPLOYMENT_PRESETS: dict[str, SafetyConfig] = {
    "network": SafetyConfig(check=False, goal_sight_half_width=None),
    # Field notes sec. 3: local goal 1.5 m ahead on the path, turn in place above 60 deg
    # until under 10 deg, the command rolled forward 0.2 s and tested against the scan;
    # when unsafe turn in place, then back up at -0.2 m/s, one step at a time.
    "authors": SafetyConfig(
        horizon=0.2,
        min_travel=0.0,
        slow_down_factors=(1.0,),
        commit_recoveries=False,
        recovery_arc_speed=0.0,
        tracking_speeds=(),
        standstill_speed=0.0,
        standstill_turn_rate=0.0,
        goal_sight_half_width=None,
        costmap_behind_lidar=False,
        escape_with_collision_footprint=False,
    ),
    "full": SafetyConfig(),
}
DEFAULT_DEPLOYMENT = "full"


class DeploymentConfigError(ValueError):
    """A bad ``--deployment`` preset or ``--deployment-config`` file: a one-line message."""


def read_deployment_overrides(path: str | Path, config_type: type | None = None) -> dict:
    """The deployment config field overrides in a ``.json`` or ``.toml`` file (a flat
    table of field = value), checked and coerced by :func:`coerce_overrides` against the
    fields of ``config_type`` (a frozen dataclass; default :class:`SafetyConfig`, the
    Jackal's)."""
    path = Path(path)
    config_type = config_type or SafetyConfig
    try:
        text = path.read_text()
    except OSError as error:
        raise DeploymentConfigError(f"{path}: cannot read ({error.strerror})") from None
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            overrides = tomllib.loads(text)
        else:
            overrides = json.loads(text)
    except ValueError as error:
        raise DeploymentConfigError(
            f"{path}: not valid {path.suffix or 'JSON'} ({error})"
        ) from None
    if not isinstance(overrides, dict):
        raise DeploymentConfigError(f"{path}: expected a table of {config_type.__name__} fields")
    return coerce_overrides(overrides, str(path), config_type)


def coerce_overrides(overrides: Mapping, source: str, config_type: type | None = None) -> dict:
    """``overrides`` checked against ``config_type``'s fields (by each field's declared
    type: bool, int, a number, a tuple of numbers, or any of those or null)."""
    config_type = config_type or SafetyConfig
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    coerced = {}
    for name, value in overrides.items():
        if name not in fields:
            raise DeploymentConfigError(
                f"{source}: unknown {config_type.__name__} field {name!r}; expected one of "
                f"{', '.join(sorted(fields))}"
            )
        declared = str(fields[name].type)
        nullable = "None" in declared
        if value is None and nullable:
            coerced[name] = None
            continue
        if declared.startswith("bool"):
            ok, expected = isinstance(value, bool), "true or false"
        elif declared.startswith("tuple"):
            ok = isinstance(value, list | tuple) and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value
            )
            value = tuple(float(v) for v in value) if ok else value
            expected = "a list of numbers"
        elif declared.startswith("int"):
            ok, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
        else:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            expected = "a number"
            value = float(value) if ok else value
        if not ok:
            expected += " or null" if nullable else ""
            raise DeploymentConfigError(
                f"{source}: field {name!r} must be {expected}, got {value!r}"
            )
        coerced[name] = value
    return coerced


def deployment_config(
    preset: str = DEFAULT_DEPLOYMENT, overrides: Mapping | None = None, source: str = "overrides"
) -> SafetyConfig:
    """The :class:`SafetyConfig` of a preset with ``overrides`` (field -> value) applied."""
    if preset not in DEPLOYMENT_PRESETS:
        raise DeploymentConfigError(
            f"unknown deployment {preset!r}; expected one of {', '.join(DEPLOYMENT_PRESETS)}"
        )
    coerced = coerce_overrides(dict(overrides or {}), source)
    try:
        return dataclasses.replace(DEPLOYMENT_PRESETS[preset], **coerced)
    except ValueError as error:
        raise DeploymentConfigError(f"{source}: {error}") from None


def scan_points_body(scan: np.ndarray, robot: JackalConfig = JACKAL) -> np.ndarray:
    """(M, 2) hit points of a scan in the body frame B (beams at max range dropped)."""
    lidar = robot.lidar
    scan = np.nan_to_num(np.asarray(scan, dtype=float), nan=np.inf)
    hit = scan < lidar.range_max - 1e-6
    angles = lidar.beam_angles[hit]
    ranges = scan[hit]
    p_BS = np.asarray(lidar.p_BS)
    return p_BS + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def blind_points_body(
    points_W: np.ndarray, X_WB: np.ndarray, robot: JackalConfig = JACKAL
) -> np.ndarray:
    """(K, 2) of ``points_W`` (e.g. a costmap's occupied cells) in the body frame B,
    keeping only those the LiDAR cannot see: behind its field of view. A back-up or a
    turn in place sweeps the rear corners through that sector, and what the robot saw
    there on its way in is all it knows of it."""
    points_B = to_body_frame(points_W, X_WB)
    from_sensor = points_B - np.asarray(robot.lidar.p_BS)
    angles = np.arctan2(from_sensor[:, 1], from_sensor[:, 0])
    blind = (angles < robot.lidar.angle_min) | (angles > robot.lidar.angle_max)
    return points_B[blind]


def check_horizons(commands: np.ndarray, config: SafetyConfig = SafetyConfig()) -> np.ndarray:  # noqa: B008
    """(K,) rollout length of each command (s): ``horizon``, or long enough to cover
    ``min_travel`` at the command's speed (at most ``_MAX_HORIZON``)."""
    speed = np.abs(np.asarray(commands, dtype=float)[:, 0])
    stretched = np.minimum(config.min_travel / np.maximum(speed, 1e-3), _MAX_HORIZON)
    return np.where(speed > 1e-3, np.maximum(config.horizon, stretched), config.horizon)


def checked_pose_count(
    commands: np.ndarray,
    velocity: np.ndarray,
    horizons: np.ndarray,
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
) -> int:
    """Poses per rollout so that, for every command, consecutive poses are at most
    ``step`` apart in time, ``max_pose_travel`` in distance and ``max_pose_rotation`` in
    yaw. Speeds move between the current and the commanded one, so these bound them."""
    commands = np.atleast_2d(np.asarray(commands, dtype=float))
    speed = np.maximum(np.abs(commands[:, 0]), abs(float(velocity[0])))
    rate = np.maximum(np.abs(commands[:, 1]), abs(float(velocity[1])))
    needed = np.max(
        np.maximum.reduce(
            [
                horizons / config.step,
                speed * horizons / config.max_pose_travel,
                rate * horizons / config.max_pose_rotation,
            ]
        )
    )
    return int(min(max(math.ceil(needed - 1e-9), 1), _MAX_CHECKED_POSES))


def commands_are_safe(
    commands: np.ndarray,
    velocity: np.ndarray,
    scan_points_B: np.ndarray,
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
    robot: JackalConfig = JACKAL,
    footprint: tuple[float, float] | None = None,
) -> np.ndarray:
    """(K,) whether each held command, rolled forward from the current (v, omega) over
    its :func:`check_horizons`, keeps the padded footprint (default the robot's planning
    footprint) clear of every scan point at :func:`checked_pose_count` poses. With a
    ``command_latency`` the rollouts start where the current velocity, held that long,
    takes the robot. The rollouts use :meth:`SafetyConfig.rollout_robot`; with a
    ``turn_rate_margin`` each command is also rolled out turning that much faster."""
    footprint = robot.footprint if footprint is None else footprint
    commands = np.atleast_2d(np.asarray(commands, dtype=float))
    count = len(commands)
    if config.turn_rate_margin > 0.0:  # the tighter arcs ride in the same batch
        commands = np.concatenate([commands, commands * [1.0, 1.0 + config.turn_rate_margin]])
    horizons = check_horizons(commands, config)
    num_poses = checked_pose_count(commands, velocity, horizons, config)
    start = np.array([0.0, 0.0, 0.0, velocity[0], velocity[1]])
    model = config.rollout_robot(robot)
    if config.command_latency > 0.0:
        start = held_command_rollout(
            start, start[None, 3:], np.array([config.command_latency]), 1, model
        )[0, -1]
    states = held_command_rollout(start, commands, horizons, num_poses, model)
    if config.brake_after is not None:
        states = np.concatenate([states, _braking_tails(start, commands, config, model)], axis=1)
    poses = states[..., :3].reshape(-1, 3)
    # Only points the footprint can reach matter; the rest cost time at every pose.
    reach = np.max(np.hypot(poses[:, 0], poses[:, 1])) + np.hypot(*footprint) / 2.0
    points = scan_points_B[
        np.hypot(scan_points_B[:, 0], scan_points_B[:, 1]) <= reach + config.padding
    ]
    # A point already inside the checked box is either in its margin (checked against the
    # true collision box instead) or inside that too: a costmap cell centre, up to half a
    # cell off a cylinder the robot does not touch (else the run had ended), which would
    # otherwise make every command unsafe and the robot stand still for good.
    inside_now = points_inside(points, footprint, config.padding)
    margin_points = points[inside_now & ~points_inside(points, robot.collision_footprint)]
    hits = contains_points(points[~inside_now], poses, footprint, config.padding)
    if len(margin_points):
        hits |= contains_points(margin_points, poses, robot.collision_footprint)
    safe = ~hits.reshape(len(commands), -1).any(axis=1)
    return safe.reshape(-1, count).all(axis=0)  # nominal and tighter arc alike


def _braking_tails(
    start: np.ndarray, commands: np.ndarray, config: SafetyConfig, model: JackalConfig
) -> np.ndarray:
    """(K, P, 5) states of braking to rest after holding each command ``brake_after`` s."""
    if config.brake_after > 0.0:
        hold = np.full(len(commands), config.brake_after)
        handover = held_command_rollout(start, commands, hold, 1, model)[:, -1]
    else:
        handover = np.broadcast_to(start, (len(commands), len(start)))
    # to rest within the ramp at the limits plus the lag's tail (5 time constants)
    ramp = np.max(np.abs(handover[:, 3:5]) / model.acceleration_limits)
    horizons = np.full(len(commands), ramp + 5.0 * model.tracking_time_constant)
    stop = np.zeros_like(commands)
    peak = np.max(np.abs(handover[:, 3:5]), axis=0)
    num_poses = checked_pose_count(stop, peak, horizons, config)
    return held_command_rollout(handover, stop, horizons, num_poses, model)


def command_is_safe(
    command: np.ndarray,
    velocity: np.ndarray,
    scan_points_B: np.ndarray,
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
    robot: JackalConfig = JACKAL,
) -> bool:
    """Roll ``command`` forward from the current (v, omega) and test the footprint."""
    return bool(commands_are_safe(command, velocity, scan_points_B, config, robot)[0])


def pure_pursuit(goal_B: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """(S, 2) commands driving at ``speeds`` on the circular arc through the body origin,
    tangent to the heading, that reaches ``goal_B``: curvature 2 y / d^2."""
    distance_squared = max(float(goal_B @ goal_B), 1e-6)
    curvature = 2.0 * float(goal_B[1]) / distance_squared
    speeds = np.asarray(speeds, dtype=float)
    return np.stack([speeds, speeds * curvature], axis=1)


@dataclass(frozen=True)
class Decision:
    """One control step of the deployed planner: the command sent, its branch, and the
    memory for the next step."""

    command: np.ndarray
    branch: Branch
    state: DeploymentState = field(default_factory=DeploymentState)


def _sign(value: float) -> float:
    return 1.0 if value >= 0.0 else -1.0


def decide(
    state: DeploymentState,
    X_WB: np.ndarray,
    velocity: np.ndarray,
    scan_points_B: np.ndarray,
    goal_B: np.ndarray,
    propose: Callable[[], np.ndarray],
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
    robot: JackalConfig = JACKAL,
    tracking_goal_B: np.ndarray | None = None,
) -> Decision:
    """The deployment logic around f_theta, as a small state machine.

    - ``check`` off: f_theta's command (``propose()``), always.
    - ``DRIVE``: f_theta's command, tried at ``slow_down_factors`` of its speed (and turn
      rate, unless ``slow_down_keeps_turn_rate``); the first that passes the safety check
      is sent (a command that stands still counts as none). If none does, pure pursuit of
      ``tracking_goal_B`` (a path point close ahead) at ``tracking_speeds``; if that is not
      safe either, the robot turns to face the local goal or, already facing it, backs up.
    - ``FACE_GOAL`` (also entered when the goal's bearing exceeds ``turn_in_place_above``
      and left below ``turn_in_place_until``): turn in place toward the goal, or where
      that is unsafe on a short arc backward or forward; if none is safe, back up.
    - ``BACK_UP``: reverse at ``backup_speed`` until ``backup_distance`` from where it
      began, then face the goal. If reversing is unsafe, turn if that is safe, else stop.
    - Before stopping (``escape_with_collision_footprint``): the recoveries again, checked
      against the true collision footprint only.

    With ``commit_recoveries`` a recovery lasts until done: a one-step back-up or turn
    frees nothing, and f_theta, asked again at once, steers straight back into the
    obstacle it was stopped at. The turn's direction is chosen when a turn begins and
    kept until it ends.
    """
    if not config.check:
        return Decision(np.asarray(propose(), dtype=float), Branch.NETWORK, state)
    X_WB = np.asarray(X_WB, dtype=float)
    bearing = float(np.arctan2(goal_B[1], goal_B[0]))
    facing = abs(bearing) <= config.turn_in_place_until
    mode, origin, sign = state.mode, tuple(state.backup_origin), state.turn_sign
    here = (float(X_WB[0]), float(X_WB[1]))

    def safe(commands: np.ndarray) -> np.ndarray:
        return commands_are_safe(commands, velocity, scan_points_B, config, robot)

    if mode == Mode.DRIVE and abs(bearing) > config.turn_in_place_above:
        mode, sign = Mode.FACE_GOAL, _sign(bearing)
    if mode == Mode.FACE_GOAL and facing:
        mode = Mode.DRIVE
    if mode == Mode.BACK_UP and math.dist(here, origin) >= config.backup_distance:
        mode, sign = (Mode.DRIVE, sign) if facing else (Mode.FACE_GOAL, _sign(bearing))
    # Without committed recoveries, a recovery that f_theta's unsafe command started
    # lasts one step; turning toward a goal far off the heading still lasts until done.
    persistent = Mode.FACE_GOAL if mode == Mode.FACE_GOAL else Mode.DRIVE
    if mode == Mode.DRIVE:
        proposed = np.asarray(propose(), dtype=float)
        factors = np.asarray(config.slow_down_factors, dtype=float)
        if abs(proposed[0]) < config.standstill_speed and (
            abs(proposed[1]) < config.standstill_turn_rate
        ):
            factors = factors[:0]
        turn_factors = np.ones_like(factors) if config.slow_down_keeps_turn_rate else factors
        candidates = np.stack([proposed[0] * factors, proposed[1] * turn_factors], axis=1)
        slowed = Branch.SLOWED_TIGHTER if config.slow_down_keeps_turn_rate else Branch.SLOWED
        branches = [Branch.NETWORK if f == 1.0 else slowed for f in factors]
        if tracking_goal_B is not None and config.tracking_speeds:
            speeds = np.asarray(config.tracking_speeds, dtype=float)
            candidates = np.vstack([candidates, pure_pursuit(tracking_goal_B, speeds)])
            branches += [Branch.PATH_TRACKING] * len(speeds)
        passing = np.flatnonzero(safe(candidates)) if len(candidates) else []
        if len(passing):
            return Decision(candidates[passing[0]], branches[passing[0]], DeploymentState())
        mode, origin = (Mode.BACK_UP, here) if facing else (Mode.FACE_GOAL, origin)
        sign = _sign(bearing)

    def after(next_mode: Mode) -> DeploymentState:
        if not config.commit_recoveries:
            next_mode = persistent
        return DeploymentState(next_mode, origin, sign)

    turn = np.array([0.0, sign * config.recovery_turn_rate])
    turns, turn_branches = [turn], [Branch.TURN]
    if config.recovery_arc_speed > 0.0:
        for speed in (-config.recovery_arc_speed, config.recovery_arc_speed):
            turns.append(np.array([speed, sign * config.recovery_turn_rate]))
            turn_branches.append(Branch.ARC_TURN)
    backup = np.array([config.backup_speed, 0.0])
    *turns_safe, backup_safe = safe(np.vstack([*turns, backup]))
    if mode == Mode.FACE_GOAL:
        for command, branch, ok in zip(turns, turn_branches, turns_safe, strict=True):
            if ok:
                return Decision(command, branch, after(Mode.FACE_GOAL))
        mode, origin = Mode.BACK_UP, here
    if backup_safe:
        return Decision(backup, Branch.BACK_UP, after(Mode.BACK_UP))
    if turns_safe[0] and not facing:
        return Decision(turn, Branch.TURN, after(Mode.FACE_GOAL))
    if config.escape_with_collision_footprint:
        # Facing the goal, backing up frees the way ahead; otherwise turn toward it.
        escapes = [backup, *turns] if facing else [*turns, backup]
        modes = [Mode.BACK_UP, *[Mode.FACE_GOAL] * len(turns)]
        modes = modes if facing else [*modes[1:], Mode.BACK_UP]
        ok = commands_are_safe(
            np.vstack(escapes), velocity, scan_points_B, config, robot, robot.collision_footprint
        )
        for command, next_mode, passing in zip(escapes, modes, ok, strict=True):
            if passing:
                return Decision(command, Branch.ESCAPE, after(next_mode))
    return Decision(np.zeros(2), Branch.STOP, after(Mode.DRIVE))
