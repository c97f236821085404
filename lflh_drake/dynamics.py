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
