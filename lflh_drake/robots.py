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


@dataclass(frozen=True)
class QuadrotorConfig:
    """A quadrotor flown by a geometric SE(3) tracking controller (Lee et al. 2010).

    Body and rotors: the defaults are those of ``pydrake.examples.QuadrotorPlant`` (a "+"
    layout: rotor 0 on +Bx, 1 on +By, 2 on -Bx, 3 on -By); the plant is built from these
    numbers, so the controller and the plant agree. A rotor's input is the plant's
    ``propeller_force`` u; its thrust is ``thrust_coefficient * u`` and its drag moment
    about +Bz is ``+-moment_coefficient * u`` (+ for rotors 0 and 2).

    Gains are scaled by the mass and the inertia (k_x in 1/s^2, k_v in 1/s, k_R in 1/s^2,
    k_Omega in 1/s), so each axis closes with the same bandwidth: the force is
    ``m (-k_x e_x - k_v e_v + g e3 + a_d)`` and the moment ``J (-k_R e_R - k_Omega
    e_Omega)`` plus the feed-forward terms. Yaw turns toward the direction of flight as
    Ego-Planner's trajectory server does it: the heading of the reference's chord
    ``yaw_lookahead`` ahead, held while that chord is shorter than ``yaw_hold_distance``,
    and turned at most at ``max_yaw_rate``.
    """

    mass: float = 0.775  # kg
    arm_length: float = 0.15  # m, body centre to each rotor
    inertia: tuple[float, float, float] = (0.0015, 0.0025, 0.0035)  # kg m^2, diagonal in B
    thrust_coefficient: float = 1.0  # kF, N of thrust per unit of propeller_force
    moment_coefficient: float = 0.0245  # kM, N m of drag moment per unit of propeller_force
    gravity: float = 9.81  # m/s^2, fixed inside QuadrotorPlant
    min_rotor_force: float = 0.0  # propeller_force per rotor (N with kF = 1)
    max_rotor_force_over_hover: float = 2.5  # per rotor, a multiple of the hover force
    max_velocity: float = 2.0  # m/s, Ego-Planner's max_vel as the LfLH authors flew it
    max_acceleration: float = 3.0  # m/s^2, Ego-Planner's max_acc
    collision_radius: float = 0.2  # m, the body as a sphere about its origin
    # traj_server's rate; 200 Hz tracks no better here and costs twice (bench_quadrotor.py).
    control_rate_hz: float = 100.0
    k_x: float = 16.0  # 1/s^2
    k_v: float = 8.0  # 1/s
    k_R: float = 900.0  # 1/s^2
    k_Omega: float = 45.0  # 1/s
    max_yaw_rate: float = float(np.pi)  # rad/s, traj_server's YAW_DOT_MAX_PER_SEC
    yaw_lookahead: float = 1.0  # s, traj_server's time_forward
    yaw_hold_distance: float = 0.1  # m

    def __post_init__(self) -> None:
        positive = (
            "mass",
            "arm_length",
            "thrust_coefficient",
            "moment_coefficient",
            "gravity",
            "max_velocity",
            "max_acceleration",
            "collision_radius",
            "control_rate_hz",
            "k_x",
            "k_v",
            "k_R",
            "k_Omega",
            "max_yaw_rate",
            "yaw_hold_distance",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"QuadrotorConfig.{name} must be > 0, got {getattr(self, name)}")
        if len(self.inertia) != 3 or not min(self.inertia) > 0.0:
            raise ValueError(
                f"QuadrotorConfig.inertia must be 3 positive values, got {self.inertia}"
            )
        if self.yaw_lookahead < 0.0:
            raise ValueError(
                f"QuadrotorConfig.yaw_lookahead must be >= 0, got {self.yaw_lookahead}"
            )
        if not 0.0 <= self.min_rotor_force < self.hover_rotor_force < self.max_rotor_force:
            raise ValueError(
                "QuadrotorConfig needs 0 <= min_rotor_force < hover force < max rotor force "
                f"(got {self.min_rotor_force}, {self.hover_rotor_force}, {self.max_rotor_force})"
            )

    @property
    def hover_rotor_force(self) -> float:
        """propeller_force of each rotor in hover, m g / (4 kF)."""
        return self.mass * self.gravity / (4.0 * self.thrust_coefficient)

    @property
    def max_rotor_force(self) -> float:
        """Upper propeller_force limit of each rotor."""
        return self.max_rotor_force_over_hover * self.hover_rotor_force

    @property
    def inertia_matrix(self) -> np.ndarray:
        """J, the (3, 3) rotational inertia about the body origin in B (kg m^2)."""
        return np.diag(self.inertia)

    @property
    def control_period(self) -> float:
        """Controller update period (s)."""
        return 1.0 / self.control_rate_hz


QUADROTOR = QuadrotorConfig()
