"""The numbers behind the multibody Jackal: diff-drive mapping, speed ramps, planar state.

These are the ROS ``diff_drive_controller``'s command path as ``jackal_control``
configures it, and the reduction of the rigid-body state to the planar state the
planners use. ``lflh_drake.systems.jackal_multibody`` calls them; they are plain
functions over arrays so that tests and benchmarks can check them by hand.

Frames: W the world (z up), C the chassis (x forward, y left, z up). Units SI.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

FLOATING_POSITIONS = 7  # quaternion (w, x, y, z), then p_WC (x, y, z)
FLOATING_VELOCITIES = 6  # w_WC, then v_WC, both expressed in W


class PhysicsError(RuntimeError):
    """The simulated physics failed: a diverged or non-finite plant state."""


def wheel_speeds(command: ArrayLike, wheel_radius: float, wheel_separation: float) -> np.ndarray:
    """Left and right wheel rates (rad/s) for (v, omega), as ``diff_drive_controller``.

    ``left = (v - omega s / 2) / r`` and ``right = (v + omega s / 2) / r`` with the
    controller's wheel separation ``s`` (track x multiplier). Broadcasts over leading axes.
    """
    command = np.asarray(command, dtype=float)
    v, omega = command[..., 0], command[..., 1]
    half = 0.5 * wheel_separation * omega
    return np.stack([(v - half) / wheel_radius, (v + half) / wheel_radius], axis=-1)


def limit_speeds(
    previous: ArrayLike,
    target: ArrayLike,
    dt: float,
    velocity_limits: ArrayLike,
    acceleration_limits: ArrayLike,
) -> np.ndarray:
    """One update of ``diff_drive_controller``'s ``SpeedLimiter`` for (v, omega).

    The target is clipped to +-``velocity_limits``, then the change from ``previous``
    to +-``acceleration_limits * dt`` (the controller has no jerk limit configured).
    """
    velocity_limits = np.asarray(velocity_limits, dtype=float)
    target = np.clip(np.asarray(target, dtype=float), -velocity_limits, velocity_limits)
    previous = np.asarray(previous, dtype=float)
    step = np.asarray(acceleration_limits, dtype=float) * dt
    return previous + np.clip(target - previous, -step, step)


def yaw_from_quaternion(quaternion_wxyz: ArrayLike) -> np.ndarray:
    """The yaw (rad, about Wz) of a rotation given as a (w, x, y, z) quaternion."""
    w, x, y, z = np.moveaxis(np.asarray(quaternion_wxyz, dtype=float), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def planar_state(positions: ArrayLike, velocities: ArrayLike) -> np.ndarray:
    """(x, y, yaw, v, omega) of the chassis from the floating base's positions and velocities.

    Args:
        positions: (..., >= 7) the chassis's quaternion (w, x, y, z) then p_WC (m).
        velocities: (..., >= 6) w_WC (rad/s) then v_WC (m/s), expressed in W.
    Returns:
        (..., 5): x, y (m), yaw (rad), v = v_WC along the heading (m/s), omega = w_WC's z
        component (rad/s). Sideways slip is not part of the planar state.
    """
    positions = np.asarray(positions, dtype=float)
    velocities = np.asarray(velocities, dtype=float)
    yaw = yaw_from_quaternion(positions[..., :4])
    v = velocities[..., 3] * np.cos(yaw) + velocities[..., 4] * np.sin(yaw)
    return np.stack([positions[..., 4], positions[..., 5], yaw, v, velocities[..., 2]], axis=-1)
