"""The random exploration policy pi_rand of LfLH's ground-robot experiments.

pi_rand samples a target (v, omega) at random within its limits and ramps the command
toward it by constant increments per tick; when both components have arrived it samples
the next target. With the default ramp times a full-range change of v takes 1.5 s, so the
commands wander smoothly like a random walk instead of stepping.

The paper's three datasets are the presets ``"0.4"`` (v held at 0.4 m/s, omega varying),
``"1.0"`` and ``"2.0"`` (v and omega varying, v up to that maximum).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lflh_drake.robots import JACKAL, JackalConfig


@dataclass(frozen=True)
class ExplorationConfig:
    """Limits and increments of pi_rand.

    Targets: v ~ U[min_linear_velocity, max_linear_velocity] (m/s) and
    omega ~ U[-max_angular_velocity, max_angular_velocity] (rad/s). Each tick (at
    ``rate_hz``) the command moves toward the target by at most the increment that covers
    the full range in ``linear_ramp_time`` / ``angular_ramp_time`` seconds, further capped
    by the robot's acceleration limits.
    """

    max_linear_velocity: float
    min_linear_velocity: float
    max_angular_velocity: float
    linear_ramp_time: float = 1.5  # s for a full-range change of v
    angular_ramp_time: float = 1.5  # s for a full-range change of omega
    rate_hz: float = 50.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_linear_velocity <= self.max_linear_velocity:
            raise ValueError(
                "ExplorationConfig needs 0 <= min_linear_velocity <= max_linear_velocity, got "
                f"{self.min_linear_velocity}, {self.max_linear_velocity}"
            )
        if self.max_angular_velocity <= 0.0 or self.rate_hz <= 0.0:
            raise ValueError("ExplorationConfig needs max_angular_velocity > 0 and rate_hz > 0")
        if self.linear_ramp_time <= 0.0 or self.angular_ramp_time <= 0.0:
            raise ValueError("ExplorationConfig ramp times must be > 0 s")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def increments(self, robot: JackalConfig = JACKAL) -> np.ndarray:
        """Per-tick command change (dv [m/s], domega [rad/s])."""
        linear_range = max(self.max_linear_velocity, 1e-9)
        angular_range = 2.0 * self.max_angular_velocity
        wanted = np.array(
            [linear_range / self.linear_ramp_time, angular_range / self.angular_ramp_time]
        )
        return np.minimum(wanted, robot.acceleration_limits) * self.period

    def to_dict(self) -> dict:
        return asdict(self)


EXPLORATION_PRESETS: dict[str, ExplorationConfig] = {
    "0.4": ExplorationConfig(
        max_linear_velocity=0.4, min_linear_velocity=0.4, max_angular_velocity=1.5
    ),
    "1.0": ExplorationConfig(
        max_linear_velocity=1.0, min_linear_velocity=0.0, max_angular_velocity=2.0
    ),
    "2.0": ExplorationConfig(
        max_linear_velocity=2.0, min_linear_velocity=0.0, max_angular_velocity=3.0
    ),
}


def exploration_preset(max_speed: float | str) -> ExplorationConfig:
    """The preset of one of the paper's datasets, by its max speed (0.4, 1.0 or 2.0)."""
    key = f"{float(max_speed):.1f}"
    if key not in EXPLORATION_PRESETS:
        raise ValueError(
            f"no exploration preset for max speed {max_speed!r}; "
            f"choose one of {sorted(EXPLORATION_PRESETS)}"
        )
    return EXPLORATION_PRESETS[key]


def sample_target(uniforms: np.ndarray, config: ExplorationConfig) -> np.ndarray:
    """Map two U[0, 1) samples to a target (v, omega) within the limits."""
    low = np.array([config.min_linear_velocity, -config.max_angular_velocity])
    high = np.array([config.max_linear_velocity, config.max_angular_velocity])
    return low + np.asarray(uniforms, dtype=float) * (high - low)


def exploration_step(
    command: np.ndarray,
    target: np.ndarray,
    uniforms: np.ndarray,
    increments: np.ndarray,
    config: ExplorationConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """One tick of pi_rand.

    Moves ``command`` toward ``target`` by at most ``increments``; if it has arrived in
    both components, draws the next target from ``uniforms`` (two U[0, 1) samples).
    Returns (next command, next target).
    """
    command = np.asarray(command, dtype=float)
    target = np.asarray(target, dtype=float)
    next_command = command + np.clip(target - command, -increments, increments)
    if np.allclose(next_command, target, rtol=0.0, atol=1e-12):
        target = sample_target(uniforms, config)
    return next_command, target
