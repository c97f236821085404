"""Jackal dynamics: a unicycle with first-order, rate-limited command tracking.

State ``x = (x, y, yaw, v, omega)`` (m, m, rad, m/s, rad/s) of the body frame B in the
world W; command ``u = (v_cmd, omega_cmd)``. The commanded velocities are clipped to the
velocity limits, and each velocity approaches its command with time constant ``tau``,
its rate saturated by the acceleration limits::

    xdot     = v cos(yaw)           vdot     = clip((clip(v_cmd) - v) / tau, +-a_max)
    ydot     = v sin(yaw)           omegadot = clip((clip(omega_cmd) - omega) / tau, +-alpha_max)
    yawdot   = omega

The plant (``lflh_drake.systems.jackal_plant``) and every planner that rolls commands
forward call these functions, so simulation and planning share one model.
"""

from __future__ import annotations

import numpy as np

from lflh_drake.robots import JACKAL, JackalConfig

STATE_SIZE = 5
COMMAND_SIZE = 2


def _check_last_axis(name: str, array: np.ndarray, size: int) -> None:
    if array.shape[-1:] != (size,):
        raise ValueError(f"{name} must have shape (..., {size}), got {array.shape}")


def jackal_state_derivatives(
    state: np.ndarray, command: np.ndarray, config: JackalConfig = JACKAL
) -> np.ndarray:
    """Time derivative of the Jackal state; broadcasts over leading axes.

    Args:
      state: (..., 5) array (x, y, yaw, v, omega).
      command: (..., 2) array (v_cmd, omega_cmd).
    Returns:
      (..., 5) array of derivatives.
    """
    state = np.asarray(state, dtype=float)
    command = np.asarray(command, dtype=float)
    _check_last_axis("state", state, STATE_SIZE)
    _check_last_axis("command", command, COMMAND_SIZE)
    yaw, velocity = state[..., 2], state[..., 3:5]
    target = np.clip(command, -config.velocity_limits, config.velocity_limits)
    acceleration = np.clip(
        (target - velocity) / config.tracking_time_constant,
        -config.acceleration_limits,
        config.acceleration_limits,
    )
    v, omega = velocity[..., 0], velocity[..., 1]
    return np.concatenate(
        [np.stack([v * np.cos(yaw), v * np.sin(yaw), omega], axis=-1), acceleration], axis=-1
    )


def rollout(
    state: np.ndarray,
    commands: np.ndarray,
    dt: float,
    config: JackalConfig = JACKAL,
    substeps: int = 4,
) -> np.ndarray:
    """Roll a command sequence forward with fixed-step RK2 (midpoint) integration.

    Args:
      state: (..., 5) initial state; leading axes batch independent rollouts.
      commands: (H, ..., 2) one command per step of length ``dt`` (zero-order hold), or
        (..., 2) to hold a single command for one step.
      dt: step length (s); each step is split into ``substeps`` RK2 substeps.
    Returns:
      (H + 1, ..., 5) states, the initial state first.
    """
    state = np.asarray(state, dtype=float)
    commands = np.asarray(commands, dtype=float)
    _check_last_axis("state", state, STATE_SIZE)
    _check_last_axis("commands", commands, COMMAND_SIZE)
    if commands.ndim == state.ndim:
        commands = commands[None]
    if dt <= 0.0 or substeps < 1:
        raise ValueError(f"rollout needs dt > 0 and substeps >= 1, got {dt}, {substeps}")
    h = dt / substeps
    states = [state]
    for command in commands:
        for _ in range(substeps):
            midpoint = state + 0.5 * h * jackal_state_derivatives(state, command, config)
            state = state + h * jackal_state_derivatives(midpoint, command, config)
        states.append(state)
    return np.stack(states)


def held_velocity(
    velocity: np.ndarray, command: np.ndarray, times: np.ndarray, config: JackalConfig = JACKAL
) -> np.ndarray:
    """Exact (v, omega) at ``times`` (s) while one command is held.

    Each velocity's error to its clipped target shrinks at the acceleration limit while
    it is larger than ``a_max * tau``, then decays exponentially with ``tau``.

    Args:
      velocity: (..., 2) initial (v, omega).
      command: (..., 2) held (v_cmd, omega_cmd).
      times: (..., T) times from the start (>= 0), broadcasting with the leading axes.
    Returns:
      (..., T, 2) velocities.
    """
    velocity = np.asarray(velocity, dtype=float)[..., None, :]
    target = np.clip(
        np.asarray(command, dtype=float), -config.velocity_limits, config.velocity_limits
    )
    target = target[..., None, :]
    t = np.asarray(times, dtype=float)[..., None]
    tau = config.tracking_time_constant
    limit = config.acceleration_limits
    error = target - velocity
    magnitude = np.abs(error)
    ramp_end = np.maximum(0.0, (magnitude - limit * tau) / limit)
    ramping = magnitude - limit * t
    decaying = np.minimum(magnitude, limit * tau) * np.exp(-np.maximum(t - ramp_end, 0.0) / tau)
    remaining = np.where(t < ramp_end, ramping, decaying)
    return target - np.sign(error) * remaining


def held_command_rollout(
    state: np.ndarray,
    commands: np.ndarray,
    horizons: np.ndarray,
    num_poses: int,
    config: JackalConfig = JACKAL,
    samples_per_pose: int = 8,
) -> np.ndarray:
    """Roll each of K held commands forward over its own horizon, without a time loop.

    The velocities are exact (:func:`held_velocity`); yaw and position are integrated by
    the trapezoidal rule on ``samples_per_pose`` samples between returned poses. This is
    the same model as :func:`rollout`, vectorised over time for the planners' checks.

    Args:
      state: (5,) initial state shared by all commands, or (K, 5), one per command.
      commands: (K, 2) held commands.
      horizons: (K,) rollout length of each command (s, > 0).
      num_poses: poses returned per command, evenly spaced in time up to its horizon.
    Returns:
      (K, num_poses, 5) states at ``horizon * (1..num_poses) / num_poses``.
    """
    state = np.asarray(state, dtype=float)
    commands = np.asarray(commands, dtype=float)
    _check_last_axis("state", state, STATE_SIZE)
    _check_last_axis("commands", commands, COMMAND_SIZE)
    horizons = np.broadcast_to(np.asarray(horizons, dtype=float), commands.shape[:1])
    if num_poses < 1 or samples_per_pose < 1 or np.any(horizons <= 0.0):
        raise ValueError(
            "held_command_rollout needs num_poses, samples_per_pose >= 1, horizons > 0"
        )
    if state.ndim > 1 and state.shape[0] != commands.shape[0]:
        raise ValueError(
            f"held_command_rollout: {state.shape[0]} states for {commands.shape[0]} commands"
        )
    state = np.broadcast_to(state, (commands.shape[0], STATE_SIZE))
    fractions = np.linspace(0.0, 1.0, num_poses * samples_per_pose + 1)
    times = horizons[:, None] * fractions  # (K, S)
    velocity = held_velocity(state[:, 3:5], commands, times, config)  # (K, S, 2)
    dt = np.diff(times, axis=1)[..., None]
    yaw = state[:, 2:3] + np.concatenate(
        [
            np.zeros((len(commands), 1)),
            np.cumsum(0.5 * dt[..., 0] * (velocity[:, 1:, 1] + velocity[:, :-1, 1]), axis=1),
        ],
        axis=1,
    )
    planar = velocity[..., 0:1] * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    xy = state[:, None, :2] + np.concatenate(
        [
            np.zeros((len(commands), 1, 2)),
            np.cumsum(0.5 * dt * (planar[:, 1:] + planar[:, :-1]), axis=1),
        ],
        axis=1,
    )
    states = np.concatenate([xy, yaw[..., None], velocity], axis=-1)
    return states[:, samples_per_pose::samples_per_pose]
