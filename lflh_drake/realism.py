"""How real the simulated Jackal is: the ``ideal`` and ``jackal`` presets and the latency model.

- ``ideal``: the kinematic plant (``JackalPlant``), planners reading the true state and a
  scan of that instant, their command acting on the next integration step.
- ``jackal``: the multibody plant (``JackalMultibody``: skid steering, motor limits,
  discrete steps), the LiDAR at its own rate with the planners acting on the latest
  complete scan, a sensor-to-wheel delay with jitter, the planners and the costmap on the
  robot's own odometry (``OnlineOdometry``: the speed from the plant's wheel encoders and
  the gyro's yaw rate, dead-reckoned, drifting; :mod:`lflh_drake.wheel_odometry`), and
  per-trial randomness: besides the LiDAR and odometry noise and the delay jitter, each
  trial draws its encoder and gyro scale errors and a ground friction within
  +-``friction_spread`` of the nominal, all from the trial's seed (:func:`trial_realism`).

The latency model. Scans (and the state sampled with them) are captured at
``k / lidar_rate_hz``; the local planner decides at its own period from the latest
capture; its command reaches the wheel controller ``delay + u`` after that capture, with
``u`` drawn uniformly in ``[-jitter, jitter]`` per command from the episode's seed. A
command is handed on one planner period after its decision (the delay line samples the
planner's output at the planner's rate), so a delay shorter than one planner period plus
one scan period cannot be realised (:class:`LatencyError`). Releases keep their order, as
messages on one ROS topic do: a command whose draw would overtake its predecessor is
released with it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from lflh_drake.robots import JACKAL_MULTIBODY, JackalMultibodyConfig

REALISM_PRESETS = ("ideal", "jackal")
PLANTS = ("kinematic", "multibody")
DEFAULT_REALISM = "ideal"
RELEASE_TOLERANCE = 1e-9  # s: a release at t + 1e-9 counts as t (periodic times round)
JACKAL_FRICTION_SPREAD = 0.1  # +-10 %: floors and tyres differ more than that between runs
# Second words of the per-trial random streams' seeds, (seed, stream): one per quantity,
# so that adding a draw of one kind never shifts another.
SCALE_STREAM, FRICTION_STREAM = 1, 2


class LatencyError(ValueError):
    """A latency that the loop cannot realise."""


class RealismError(ValueError):
    """An unknown realism preset or override."""


@dataclass(frozen=True)
class LatencyConfig:
    """Sensor-to-wheel timing (s, Hz). ROS Jackals show about 0.1 s from scan to wheels."""

    delay: float = 0.1  # s, scan capture to the command reaching the wheel controller
    jitter: float = 0.01  # s, half-width of the uniform per-command perturbation
    lidar_rate_hz: float = 50.0  # BARN's Gazebo UST-10

    def __post_init__(self) -> None:
        for name in ("delay", "jitter", "lidar_rate_hz"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise LatencyError(f"latency {name} must be a finite number, got {value!r}")
        if self.jitter < 0.0:
            raise LatencyError(f"latency jitter must be >= 0 s, got {self.jitter}")
        if not self.lidar_rate_hz > 0.0:
            raise LatencyError(f"latency lidar_rate_hz must be > 0, got {self.lidar_rate_hz}")

    @property
    def scan_period(self) -> float:
        return 1.0 / self.lidar_rate_hz

    def minimum_delay(self, control_period: float) -> float:
        """The shortest delay realisable with a planner at ``control_period`` (s)."""
        return control_period + self.scan_period

    def check(self, control_period: float) -> None:
        """Raise :class:`LatencyError` unless ``delay - jitter`` is realisable."""
        shortest = self.minimum_delay(control_period)
        if self.delay - self.jitter < shortest - RELEASE_TOLERANCE:
            raise LatencyError(
                f"latency delay - jitter = {self.delay - self.jitter:.4g} s is shorter than "
                f"one planner period plus one scan period ({shortest:.4g} s): impossible"
            )


@dataclass(frozen=True)
class RealismConfig:
    """The plant and the timing of one closed loop (see the module docstring)."""

    name: str = DEFAULT_REALISM
    plant: str = "kinematic"  # "kinematic" | "multibody"
    latency: LatencyConfig | None = None  # None: the ideal loop, no sampling or delay
    multibody: JackalMultibodyConfig = field(default_factory=lambda: JACKAL_MULTIBODY)
    odometry: bool = False  # planners see OnlineOdometry's estimate instead of the truth
    friction_spread: float = 0.0  # relative half-width of the per-trial ground friction

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise RealismError(f"realism plant must be one of {list(PLANTS)}, got {self.plant!r}")
        if not 0.0 <= self.friction_spread < 1.0:
            raise RealismError(
                f"realism friction_spread must lie in [0, 1), got {self.friction_spread}"
            )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# The overrides a user may give a preset, and where each lands.
REALISM_OVERRIDES = {
    "delay": "latency",
    "jitter": "latency",
    "lidar_rate_hz": "latency",
    "ground_friction": "multibody",
    "wheel_torque_limit": "multibody",
    "time_step": "multibody",
    "friction_spread": "trial",
    "odometry": "trial",  # 0: the planners see the true state (for ablations)
}


def realism_config(name: str, overrides: dict | None = None) -> RealismConfig:
    """The preset ``name`` (``ideal`` or ``jackal``) with ``overrides`` applied.

    Overrides (keys of :data:`REALISM_OVERRIDES`) need a preset that has the part they
    change: latency fields need ``jackal``'s latency, friction its multibody plant.
    """
    if name not in REALISM_PRESETS:
        raise RealismError(f"unknown realism {name!r}; expected one of {list(REALISM_PRESETS)}")
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(REALISM_OVERRIDES))
    if unknown:
        raise RealismError(
            f"unknown realism override(s) {unknown}; expected some of {sorted(REALISM_OVERRIDES)}"
        )
    if name == "ideal":
        if overrides:
            raise RealismError(
                f"realism 'ideal' has no latency or multibody plant to override: "
                f"{sorted(overrides)} need --realism jackal"
            )
        return RealismConfig()
    latency = {k: float(v) for k, v in overrides.items() if REALISM_OVERRIDES[k] == "latency"}
    multibody = {k: float(v) for k, v in overrides.items() if REALISM_OVERRIDES[k] == "multibody"}
    try:
        multibody_config = dataclasses.replace(JACKAL_MULTIBODY, **multibody)
    except ValueError as error:
        raise RealismError(str(error)) from None
    return RealismConfig(
        name=name,
        plant="multibody",
        latency=LatencyConfig(**latency),
        multibody=multibody_config,
        odometry=bool(overrides.get("odometry", 1.0)),
        friction_spread=float(overrides.get("friction_spread", JACKAL_FRICTION_SPREAD)),
    )


def trial_realism(config: RealismConfig, seed: int) -> RealismConfig:
    """``config`` with this trial's ground friction, uniform in +-``friction_spread``."""
    if config.friction_spread == 0.0 or config.plant != "multibody":
        return config
    scale = np.random.default_rng([int(seed) % 2**32, FRICTION_STREAM]).uniform(
        1.0 - config.friction_spread, 1.0 + config.friction_spread
    )
    multibody = dataclasses.replace(
        config.multibody, ground_friction=config.multibody.ground_friction * float(scale)
    )
    return dataclasses.replace(config, multibody=multibody)


def unit_scale_noise(seed: int) -> np.ndarray:
    """This trial's two standard-normal odometry scale samples (encoder v, gyro omega)."""
    return np.random.default_rng([int(seed) % 2**32, SCALE_STREAM]).standard_normal(2)


def jitter_draw(seed: int, index: int, jitter: float) -> float:
    """The ``index``-th command's delay perturbation (s), uniform in [-jitter, jitter].

    A function of (seed, index) only, so a run's delays do not depend on how often
    anything else draws.
    """
    if jitter == 0.0:
        return 0.0
    return float(np.random.default_rng([int(seed) % 2**32, int(index)]).uniform(-jitter, jitter))


def release_time(
    capture_time: float, previous_release: float, delay: float, perturbation: float
) -> float:
    """When a command computed from a capture at ``capture_time`` reaches the wheels (s):
    ``capture_time + delay + perturbation``, never before the previous command's release."""
    return max(previous_release, capture_time + delay + perturbation)
