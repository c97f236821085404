"""HLSD-style safety check and deployment logic of the learned planner.

Before a command is sent, it is rolled forward over ``horizon`` seconds with the plant's
own dynamics (:func:`lflh_drake.dynamics.rollout`) and the Jackal's footprint, padded,
is tested against the scan's hit points at every rolled-out pose. An unsafe command is
replaced by a recovery: turn in place toward the local goal if that is safe, else back up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lflh_drake.dynamics import rollout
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
    turn_in_place_above: float = np.deg2rad(60.0)  # rad heading error to the local goal
    turn_in_place_until: float = np.deg2rad(10.0)  # rad


def scan_points_body(scan: np.ndarray, robot: JackalConfig = JACKAL) -> np.ndarray:
    """(M, 2) hit points of a scan in the body frame B (beams at max range dropped)."""
    lidar = robot.lidar
    scan = np.nan_to_num(np.asarray(scan, dtype=float), nan=np.inf)
    hit = scan < lidar.range_max - 1e-6
    angles = lidar.beam_angles[hit]
    ranges = scan[hit]
    p_BS = np.asarray(lidar.p_BS)
    return p_BS + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)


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


def command_is_safe(
    command: np.ndarray,
    velocity: np.ndarray,
    scan_points_B: np.ndarray,
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
    robot: JackalConfig = JACKAL,
) -> bool:
    """Roll ``command`` forward from the current (v, omega) and test the footprint."""
    speed = abs(float(command[0]))
    horizon = config.horizon
    if speed > 1e-3:
        horizon = max(horizon, min(config.min_travel / speed, _MAX_HORIZON))
    steps = max(1, int(round(horizon / config.step)))
    start = np.array([0.0, 0.0, 0.0, velocity[0], velocity[1]])
    states = rollout(start, np.tile(command, (steps, 1)), config.step, robot, substeps=2)
    return not footprint_hits(scan_points_B, states[1:, :3], robot, config.padding).any()


def safe_command(
    proposed: np.ndarray,
    velocity: np.ndarray,
    scan: np.ndarray,
    goal_B: np.ndarray,
    config: SafetyConfig = SafetyConfig(),  # noqa: B008
    robot: JackalConfig = JACKAL,
    turn_direction: float = 0.0,
) -> tuple[np.ndarray, str]:
    """The command to send and why: ``"planner"``, ``"slow"``, ``"turn"``, ``"backup"`` or
    ``"stop"``."""
    points = scan_points_body(scan, robot)
    proposed = np.asarray(proposed, dtype=float)
    for factor in config.slow_down_factors:
        candidate = np.array([proposed[0] * factor, proposed[1]])
        if command_is_safe(candidate, velocity, points, config, robot):
            return candidate, "planner" if factor == 1.0 else "slow"
    # A recovery keeps the direction it started with (``turn_direction``); flipping toward
    # the goal's side at every step left the robot rocking in place.
    if turn_direction == 0.0:
        turn_direction = 1.0 if goal_B[1] >= 0.0 else -1.0
    turn = np.array([0.0, np.sign(turn_direction) * config.recovery_turn_rate])
    if command_is_safe(turn, velocity, points, config, robot):
        return turn, "turn"
    backup = np.array([config.backup_speed, 0.0])
    if command_is_safe(backup, velocity, points, config, robot):
        return backup, "backup"
    return np.zeros(2), "stop"
