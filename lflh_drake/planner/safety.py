"""Deployment logic of the learned planner: HLSD-style safety check and recoveries.

Before a command is sent, it is rolled forward over ``horizon`` seconds with the plant's
own dynamics (:func:`lflh_drake.dynamics.held_command_rollout`) and the Jackal's padded
footprint is tested against the scan's hit points (and remembered obstacles behind the
LiDAR, :func:`blind_points_body`) at every rolled-out pose. :func:`decide` wraps f_theta
in a small state machine: slow down, track the global path, turn to face the local goal
(in place or on a short arc) or back up. :func:`local_goal_on_path` keeps the local goal
in sight.

Measured on BARN (challenge protocol, shipped ``jackal-2.0``, one trial per world), each
part added to the authors' deployment (turn in place / back up for one step):

=====================================  =============================  ==================
change                                 29 worlds where it timed out   worlds 0:300:5
=====================================  =============================  ==================
none (one-step recoveries)             success 0.03                   (0.70 on 0:300:30)
local goal kept in sight               0.48                           -
+ committed recoveries                 0.66                           0.87, 2 collisions
+ costmap cells behind the LiDAR        -                              0.87, 0 collisions
+ arcs toward the goal, path tracking   14 of the 16 still failing     0.97, score 0.412
arcs at 0.3 m/s instead of 0.15        -                              0.98, score 0.423
a standstill hands over to tracking    -                              (all 300: 0.997,
                                                                      score 0.438, from
                                                                      0.973, 0.418)
=====================================  =============================  ==================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lflh_drake.dynamics import held_command_rollout
from lflh_drake.robots import JACKAL, JackalConfig

_MAX_HORIZON = 10.0  # s, bounds the rollout of a near-zero speed


@dataclass(frozen=True)
class SafetyConfig:
    horizon: float = 0.5  # s of rolled-out motion checked
    # ... or longer, so that a slow command is checked over at least this much travel (m):
    # otherwise creeping at a few cm/s always looks safe and the robot wedges itself
    # against an obstacle.
    min_travel: float = 0.3
    step: float = 0.05  # s between checked poses
    # m added to each side of the (already conservative) footprint; BARN's narrowest
    # gaps leave ~0.45 m, so more padding would stop the robot at every one of them.
    padding: float = 0.0
    # Before recovering, the proposed command is tried at these fractions of its speed.
    slow_down_factors: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1)
    recovery_turn_rate: float = 1.5  # rad/s when turning in place
    backup_speed: float = -0.2  # m/s
    backup_distance: float = 0.25  # m reversed before the robot turns to the goal again
    # Where turning in place sweeps a corner into an obstacle, the turn toward the goal
    # is tried on arcs backward, then forward, at this speed (m/s): a three-point turn.
    recovery_arc_speed: float = 0.3
    # When no slowed-down f_theta command is safe, track the global path itself at these
    # speeds (m/s; pure pursuit of the path point ``tracking_lookahead`` m ahead) before
    # recovering. The path keeps to the middle of gaps that f_theta's command, a few cm
    # off, cannot thread with the footprint's few cm of margin. Empty: never.
    tracking_speeds: tuple[float, ...] = (0.5, 0.25)
    tracking_lookahead: float = 0.5  # m
    # f_theta's command counts as standing still below both (m/s, rad/s): then the robot
    # tracks the path instead. Behaviour cloning can learn "keep the current velocity",
    # and from rest the jackal-1.0 planner answers (0, 0) forever.
    standstill_speed: float = 0.05
    standstill_turn_rate: float = 0.1
    turn_in_place_above: float = np.deg2rad(60.0)  # rad heading error to the local goal
    turn_in_place_until: float = np.deg2rad(10.0)  # rad
    # The local goal is pulled back along the path until the straight line to it clears
    # the scan's hit points by this much (m); None keeps the first point past lookahead.
    goal_sight_half_width: float | None = 0.1


def scan_points_body(scan: np.ndarray, robot: JackalConfig = JACKAL) -> np.ndarray:
    """(M, 2) hit points of a scan in the body frame B (beams at max range dropped)."""
    lidar = robot.lidar
    scan = np.nan_to_num(np.asarray(scan, dtype=float), nan=np.inf)
    hit = scan < lidar.range_max - 1e-6
    angles = lidar.beam_angles[hit]
    ranges = scan[hit]
    p_BS = np.asarray(lidar.p_BS)
    return p_BS + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def _in_body_frame(points_W: np.ndarray, X_WB: np.ndarray) -> np.ndarray:
    """(K, 2) world-frame points expressed in the body frame B: R_WB^T (p_W - p_WB)."""
    offsets = np.asarray(points_W, dtype=float).reshape(-1, 2) - X_WB[:2]
    cos_yaw, sin_yaw = np.cos(X_WB[2]), np.sin(X_WB[2])
    return np.stack(
        [
            cos_yaw * offsets[:, 0] + sin_yaw * offsets[:, 1],
            -sin_yaw * offsets[:, 0] + cos_yaw * offsets[:, 1],
        ],
        axis=1,
    )


def blind_points_body(
    points_W: np.ndarray, X_WB: np.ndarray, robot: JackalConfig = JACKAL
) -> np.ndarray:
    """(K, 2) of ``points_W`` (e.g. a costmap's occupied cells) in the body frame B,
    keeping only those the LiDAR cannot see: behind its field of view. A back-up or a
    turn in place sweeps the rear corners through that sector, and what the robot saw
    there on its way in is all it knows of it."""
    points_B = _in_body_frame(points_W, X_WB)
    from_sensor = points_B - np.asarray(robot.lidar.p_BS)
    angles = np.arctan2(from_sensor[:, 1], from_sensor[:, 0])
    blind = (angles < robot.lidar.angle_min) | (angles > robot.lidar.angle_max)
    return points_B[blind]


def local_goal_on_path(
    path_W: np.ndarray,
    X_WB: np.ndarray,
    lookahead: float,
    scan_points_B: np.ndarray | None = None,
    sight_half_width: float | None = 0.1,
) -> np.ndarray:
    """The local goal in the body frame B: the first path point more than ``lookahead``
    (m) from the robot (the path's last point if none is that far).

    With ``scan_points_B``, a goal hidden behind obstacles is pulled back along the path
    to the farthest point up to it that the robot sees in a straight line, i.e. no hit
    point lies within ``sight_half_width`` of the segment to it (None: no pulling back).
    Where the path bends around a cylinder, the first point past ``lookahead`` is often
    behind it.
    """
    path_W = np.asarray(path_W, dtype=float)[:, :2]
    distances = np.linalg.norm(path_W - X_WB[:2], axis=1)
    # Start from the path point nearest the robot so points behind it are skipped.
    nearest = int(np.argmin(distances))
    beyond = np.nonzero(distances[nearest:] > lookahead)[0]
    last = nearest + beyond[0] if beyond.size else len(path_W) - 1
    goals_B = _in_body_frame(path_W[nearest : last + 1], X_WB)
    if scan_points_B is None or sight_half_width is None or len(scan_points_B) == 0:
        return goals_B[-1]
    lengths = np.linalg.norm(goals_B, axis=1)
    directions = goals_B / np.maximum(lengths, 1e-9)[:, None]
    along = scan_points_B @ directions.T  # (M, C)
    across = np.abs(scan_points_B @ np.stack([-directions[:, 1], directions[:, 0]], axis=1).T)
    blocked = ((along > 0.0) & (along < lengths) & (across < sight_half_width)).any(axis=0)
    visible = np.flatnonzero(~blocked & (lengths > 1e-6))
    return goals_B[visible[-1]] if visible.size else goals_B[-1]


def footprint_hits(
    points_B0: np.ndarray, poses_B0: np.ndarray, robot: JackalConfig, padding: float
) -> np.ndarray:
    """(P,) whether the padded footprint at each pose (x, y, yaw in the start frame B0)
    contains any of the points (M, 2) given in B0."""
    if points_B0.shape[0] == 0:
        return np.zeros(poses_B0.shape[0], dtype=bool)
    half_length = robot.footprint[0] / 2.0 + padding
    half_width = robot.footprint[1] / 2.0 + padding
    offsets = points_B0[None, :, :] - poses_B0[:, None, :2]
    cos_yaw = np.cos(poses_B0[:, 2])[:, None]
    sin_yaw = np.sin(poses_B0[:, 2])[:, None]
    along = cos_yaw * offsets[..., 0] + sin_yaw * offsets[..., 1]
    across = -sin_yaw * offsets[..., 0] + cos_yaw * offsets[..., 1]
    inside = (np.abs(along) <= half_length) & (np.abs(across) <= half_width)
    return inside.any(axis=1)


def check_horizons(commands: np.ndarray, config: SafetyConfig = SafetyConfig()) -> np.ndarray:  # noqa: B008
    """(K,) rollout length of each command (s): ``horizon``, or long enough to cover
    ``min_travel`` at the command's speed (at most ``_MAX_HORIZON``)."""
    speed = np.abs(np.asarray(commands, dtype=float)[:, 0])
    stretched = np.minimum(config.min_travel / np.maximum(speed, 1e-3), _MAX_HORIZON)
    return np.where(speed > 1e-3, np.maximum(config.horizon, stretched), config.horizon)


def commands_are_safe(
    commands: np.ndarray,
    velocity: np.ndarray,
    scan_points_B: np.ndarray,
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
    robot: JackalConfig = JACKAL,
) -> np.ndarray:
    """(K,) whether each held command, rolled forward from the current (v, omega) over
    its :func:`check_horizons`, keeps the padded footprint clear of every scan point.

    Every command is checked at the same number of poses (``horizon / step``), so a slow
    command's longer horizon is checked with proportionally wider spacing in time but
    no wider in distance.
    """
    commands = np.atleast_2d(np.asarray(commands, dtype=float))
    num_poses = max(1, int(round(config.horizon / config.step)))
    start = np.array([0.0, 0.0, 0.0, velocity[0], velocity[1]])
    states = held_command_rollout(
        start, commands, check_horizons(commands, config), num_poses, robot
    )
    poses = states[..., :3].reshape(-1, 3)
    # Only points the footprint can reach matter; the rest cost time at every pose.
    reach = np.max(np.hypot(poses[:, 0], poses[:, 1])) + np.hypot(*robot.footprint) / 2.0
    points = scan_points_B[
        np.hypot(scan_points_B[:, 0], scan_points_B[:, 1]) <= reach + config.padding
    ]
    hits = footprint_hits(points, poses, robot, config.padding).reshape(len(commands), num_poses)
    return ~hits.any(axis=1)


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


DRIVE, FACE_GOAL, BACK_UP = 0, 1, 2  # deployment modes, kept in the planner's state


@dataclass(frozen=True)
class Decision:
    """One control step of the deployed planner.

    ``reason``: ``"planner"`` (f_theta's command), ``"slow"`` (f_theta's, slowed down),
    ``"track"`` (following the global path),
    ``"turn"`` (turning in place toward the local goal), ``"backup"`` or ``"stop"``.
    """

    command: np.ndarray
    mode: int
    reason: str
    backup_origin: np.ndarray  # (x, y) in W where the current back-up began


def decide(
    mode: int,
    backup_origin: np.ndarray,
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

    - ``DRIVE``: f_theta's command (``propose()``), tried at ``slow_down_factors`` of its
      speed; the first that passes the safety check is sent (a command that stands
      still counts as none). If none does, pure pursuit
      of ``tracking_goal_B`` (a path point close ahead) at ``tracking_speeds``; if that
      is not safe either, the robot turns to face the local goal or, already facing
      it, backs up.
    - ``FACE_GOAL`` (also entered when the goal's bearing exceeds ``turn_in_place_above``
      and left below ``turn_in_place_until``): turn in place toward the goal, or where
      that is unsafe on a short arc backward or forward; if none is safe, back up.
    - ``BACK_UP``: reverse at ``backup_speed`` until ``backup_distance`` from where it
      began, then face the goal. If reversing is unsafe, turn if that is safe, else stop.

    A recovery is committed to: a one-step back-up or turn frees nothing, and f_theta,
    asked again at once, steers straight back into the obstacle it was stopped at.
    """
    bearing = float(np.arctan2(goal_B[1], goal_B[0]))
    facing = abs(bearing) <= config.turn_in_place_until
    turn_rate = np.copysign(config.recovery_turn_rate, bearing)
    turn = np.array([0.0, turn_rate])
    reverse_arc = np.array([-config.recovery_arc_speed, turn_rate])
    forward_arc = np.array([config.recovery_arc_speed, turn_rate])
    backup = np.array([config.backup_speed, 0.0])
    origin = np.asarray(backup_origin, dtype=float)

    def safe(commands: np.ndarray) -> np.ndarray:
        return commands_are_safe(commands, velocity, scan_points_B, config, robot)

    if mode == DRIVE and abs(bearing) > config.turn_in_place_above:
        mode = FACE_GOAL
    if mode == FACE_GOAL and facing:
        mode = DRIVE
    if mode == BACK_UP and np.hypot(*(X_WB[:2] - origin)) >= config.backup_distance:
        mode = DRIVE if facing else FACE_GOAL
    if mode == DRIVE:
        proposed = np.asarray(propose(), dtype=float)
        factors = np.asarray(config.slow_down_factors, dtype=float)
        if abs(proposed[0]) < config.standstill_speed and (
            abs(proposed[1]) < config.standstill_turn_rate
        ):
            factors = factors[:0]
        slowed = np.stack([proposed[0] * factors, np.full_like(factors, proposed[1])], axis=1)
        reasons = ["planner" if f == 1.0 else "slow" for f in factors]
        if tracking_goal_B is not None and config.tracking_speeds:
            speeds = np.asarray(config.tracking_speeds, dtype=float)
            slowed = np.vstack([slowed, pure_pursuit(tracking_goal_B, speeds)])
            reasons += ["track"] * len(speeds)
        passing = np.flatnonzero(safe(slowed)) if len(slowed) else slowed[:0, 0]
        if passing.size:
            return Decision(slowed[passing[0]], DRIVE, reasons[passing[0]], origin)
        mode = BACK_UP if facing else FACE_GOAL
        origin = np.asarray(X_WB[:2], dtype=float)
    turns = np.stack([turn, reverse_arc, forward_arc])
    *turns_safe, backup_safe = safe(np.vstack([turns, backup]))
    turn_safe = turns_safe[0]
    if mode == FACE_GOAL:
        for command, ok in zip(turns, turns_safe, strict=True):
            if ok:
                return Decision(command, FACE_GOAL, "turn", origin)
        mode, origin = BACK_UP, np.asarray(X_WB[:2], dtype=float)
    if backup_safe:
        return Decision(backup, BACK_UP, "backup", origin)
    if turn_safe and not facing:
        return Decision(turn, FACE_GOAL, "turn", origin)
    return Decision(np.zeros(2), DRIVE, "stop", origin)
