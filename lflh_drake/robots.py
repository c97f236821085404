"""Robot configurations: limits, footprint and sensor geometry, one object per robot.

Every number a system, a planner or a training loop needs about a robot lives here, so a
second robot (the quadrotor) is an addition rather than an edit everywhere. Units are SI
(m, s, rad) throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class LidarConfig:
    """A planar scanning LiDAR (defaults: Hokuyo UST-10 on the Jackal).

    Beam ``i`` points at ``angle_min + i * (angle_max - angle_min) / (num_beams - 1)`` in
    the sensor frame S (x forward, y left), i.e. beams are ordered right to left.
    """

    num_beams: int = 720
    angle_min: float = -2.35619449  # rad, -135 deg
    angle_max: float = 2.35619449  # rad, +135 deg
    range_min: float = 0.1  # m
    range_max: float = 30.0  # m
    rate_hz: float = 50.0
    noise_std: float = 0.0  # m, Gaussian range noise (the UST-10 spec is 0.001 m)
    # Position of the sensor origin S in the robot body frame B (m).
    p_BS: tuple[float, float] = (0.055, 0.0)

    def __post_init__(self) -> None:
        if self.num_beams < 2:
            raise ValueError(f"LidarConfig.num_beams must be >= 2, got {self.num_beams}")
        if not self.angle_min < self.angle_max:
            raise ValueError("LidarConfig needs angle_min < angle_max")
        if not 0.0 <= self.range_min < self.range_max:
            raise ValueError("LidarConfig needs 0 <= range_min < range_max")
        if self.noise_std < 0.0:
            raise ValueError("LidarConfig.noise_std must be >= 0")

    @property
    def beam_angles(self) -> np.ndarray:
        """Beam directions in the sensor frame (rad), shape (num_beams,)."""
        return np.linspace(self.angle_min, self.angle_max, self.num_beams)


@dataclass(frozen=True)
class OdometryNoiseConfig:
    """Noise of the odometry sources that the GTSAM smoother fuses.

    The pose feed models visual odometry / motion capture; the wheel encoders report body
    velocities with white noise and a constant per-run scale error (wheel slip, tyre
    radius), which makes their integral drift.
    """

    rate_hz: float = 50.0
    pose_position_std: float = 0.03  # m
    pose_yaw_std: float = float(np.deg2rad(1.0))  # rad
    encoder_v_std: float = 0.02  # m/s
    encoder_omega_std: float = 0.03  # rad/s
    encoder_scale_std: float = 0.02  # fraction, drawn once per run for v and omega


@dataclass(frozen=True)
class JackalConfig:
    """Clearpath Jackal: differential drive treated as a unicycle.

    Commands (v, omega) are clipped to the velocity limits and tracked with a first-order
    lag of time constant ``tracking_time_constant``, the rate of change saturated by the
    acceleration limits.
    """

    max_linear_velocity: float = 2.0  # m/s (backing up allowed, same bound)
    max_angular_velocity: float = 4.0  # rad/s
    max_linear_acceleration: float = 20.0  # m/s^2
    max_angular_acceleration: float = 25.0  # rad/s^2
    tracking_time_constant: float = 0.05  # s
    # Boxes (length along x, width along y) centred on the body origin: planners keep
    # the conservative ``footprint`` clear; a run counts as a collision when the true
    # ``collision_footprint`` (chassis 0.42 x 0.31 m plus wheels) touches an obstacle.
    footprint: tuple[float, float] = (0.508, 0.430)  # m
    collision_footprint: tuple[float, float] = (0.458, 0.416)  # m
    control_rate_hz: float = 25.0
    lidar: LidarConfig = field(default_factory=LidarConfig)
    odometry: OdometryNoiseConfig = field(default_factory=OdometryNoiseConfig)

    @property
    def velocity_limits(self) -> np.ndarray:
        """(v_max, omega_max)."""
        return np.array([self.max_linear_velocity, self.max_angular_velocity])

    @property
    def acceleration_limits(self) -> np.ndarray:
        """(a_max, alpha_max)."""
        return np.array([self.max_linear_acceleration, self.max_angular_acceleration])


JACKAL = JackalConfig()
