"""Robot configurations: limits, footprint and sensor geometry, one object per robot.

Every number a system, a planner or a training loop needs about a robot lives here, so a
second robot (the quadrotor) is an addition rather than an edit everywhere. Units are SI
(m, s, rad) throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pydrake.math import RigidTransform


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
class DepthCameraConfig:
    """A pinhole depth camera (defaults: the authors' and Ego-Planner's simulated camera).

    Camera frame C as Drake's: x right, y down, z along the optical axis. Pixel (row i,
    column j) looks along ((j + 0.5 - cx) / fx, (i + 0.5 - cy) / fy, 1) in C, as VTK and
    Drake's ``RgbdSensor`` cast it. A pixel reads its depth along the optical axis (not
    the range) where that lies in [range_min, range_max], else 0, as ROS depth images do.

    The camera sits at ``p_BC`` in the body frame B with orientation ``rpy_BC`` (Drake's
    ``RollPitchYaw``); the default (-pi/2, 0, -pi/2) looks along +Bx with Cx = -By and
    Cy = -Bz. Use :meth:`preset` or :meth:`scaled` for smaller images with the same field
    of view.
    """

    width: int = 640  # pixels
    height: int = 480  # pixels
    fx: float = 387.229248046875  # pixels
    fy: float = 387.229248046875  # pixels
    cx: float = 321.04638671875  # pixels
    cy: float = 243.44969177246094  # pixels
    range_min: float = 0.1  # m, along the optical axis
    range_max: float = 5.0  # m, Ego-Planner's sensing horizon
    rate_hz: float = 30.0
    noise_std: float = 0.0  # m, Gaussian depth noise on pixels that return
    p_BC: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m
    rpy_BC: tuple[float, float, float] = (-np.pi / 2, 0.0, -np.pi / 2)  # rad

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"DepthCameraConfig.{name} must be an integer >= 1, got {value!r}")
        numbers = (self.fx, self.fy, self.cx, self.cy, self.range_min, self.range_max)
        if not np.all(np.isfinite(numbers)):
            raise ValueError("DepthCameraConfig intrinsics and ranges must be finite")
        if self.fx <= 0.0 or self.fy <= 0.0:
            raise ValueError(f"DepthCameraConfig needs fx, fy > 0, got {self.fx}, {self.fy}")
        if not 0.0 <= self.range_min < self.range_max:
            raise ValueError(
                "DepthCameraConfig needs 0 <= range_min < range_max, got "
                f"{self.range_min}, {self.range_max}"
            )
        if not self.rate_hz > 0.0:
            raise ValueError(f"DepthCameraConfig.rate_hz must be > 0, got {self.rate_hz}")
        if not self.noise_std >= 0.0:
            raise ValueError(f"DepthCameraConfig.noise_std must be >= 0, got {self.noise_std}")
        for name in ("p_BC", "rpy_BC"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise ValueError(f"DepthCameraConfig.{name} must be 3 finite numbers")
            object.__setattr__(self, name, tuple(float(x) for x in value))

    def scaled(self, factor: float) -> DepthCameraConfig:
        """The same camera with ``factor`` times the resolution (same field of view).

        The continuous image coordinates scale by ``factor``, so fx, fy, cx and cy do
        too; ``factor * width`` and ``factor * height`` must be whole numbers.
        """
        width, height = factor * self.width, factor * self.height
        whole = abs(width - round(width)) < 1e-9 and abs(height - round(height)) < 1e-9
        if not (factor > 0.0 and whole):
            raise ValueError(
                f"DepthCameraConfig.scaled: factor {factor} must give a whole image size "
                f"from {self.width} x {self.height}"
            )
        return replace(
            self,
            width=round(width),
            height=round(height),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=self.cx * factor,
            cy=self.cy * factor,
        )

    def strided(self, stride: int) -> DepthCameraConfig:
        """The camera made of every ``stride``-th row and column of this one (pixels 0,
        stride, 2 stride, ...): the exact pixels ``depth_to_points(..., stride)`` reads,
        rendered without the others."""
        if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
            raise ValueError(
                f"DepthCameraConfig.strided: stride must be an integer >= 1, got {stride!r}"
            )
        return replace(
            self,
            width=-(-self.width // stride),
            height=-(-self.height // stride),
            fx=self.fx / stride,
            fy=self.fy / stride,
            cx=(self.cx - 0.5) / stride + 0.5,
            cy=(self.cy - 0.5) / stride + 0.5,
        )

    @classmethod
    def preset(cls, name: str) -> DepthCameraConfig:
        """One of ``DEPTH_CAMERA_PRESETS`` ("640x480", "320x240", "160x120", "64x48")."""
        if name not in DEPTH_CAMERA_PRESETS:
            raise ValueError(
                f"unknown depth camera preset {name!r}; expected one of "
                f"{sorted(DEPTH_CAMERA_PRESETS)}"
            )
        return cls().scaled(DEPTH_CAMERA_PRESETS[name])

    @property
    def field_of_view(self) -> tuple[float, float]:
        """(horizontal, vertical) angle between the outermost pixel edges (rad)."""
        horizontal = np.arctan(self.cx / self.fx) + np.arctan((self.width - self.cx) / self.fx)
        vertical = np.arctan(self.cy / self.fy) + np.arctan((self.height - self.cy) / self.fy)
        return float(horizontal), float(vertical)

    @property
    def X_BC(self) -> RigidTransform:
        """The camera pose in the body frame (pydrake is imported here: robots.py stays light)."""
        from pydrake.math import RigidTransform, RollPitchYaw

        return RigidTransform(RollPitchYaw(self.rpy_BC), np.array(self.p_BC))


# Factors of the default 640 x 480 camera.
DEPTH_CAMERA_PRESETS: dict[str, float] = {
    "640x480": 1.0,
    "320x240": 0.5,
    "160x120": 0.25,
    "64x48": 0.1,
}


@dataclass(frozen=True)
class OdometryNoiseConfig:
    """Noise of the odometry sources: the collection's GTSAM smoother and the online EKF.

    The pose feed models visual odometry / motion capture; the wheel encoders report body
    velocities with white noise and a constant per-run scale error (wheel slip, tyre
    radius), which makes their integral drift. Online (``--realism jackal``,
    :mod:`lflh_drake.wheel_odometry`) the encoders' (v, omega) come from the wheel rates,
    a gyro adds its own yaw rate, and an EKF fuses the three; the last four fields are
    used there only.
    """

    rate_hz: float = 50.0
    pose_position_std: float = 0.03  # m
    pose_yaw_std: float = float(np.deg2rad(1.0))  # rad
    encoder_v_std: float = 0.02  # m/s, white noise of the encoders' speed
    encoder_omega_std: float = 0.03  # rad/s, white noise of the encoders' yaw rate
    # Fraction, drawn once per run: the encoders' (both v and omega, one tyre radius
    # error) and, online, the gyro's own.
    encoder_scale_std: float = 0.02
    gyro_omega_std: float = 0.03  # rad/s, white noise of the gyro's yaw rate
    # Fraction of |omega_enc|: the EKF's extra std of the wheel yaw rate, which a
    # skid-steer's sideways slip makes wrong (not simulated as noise: the multibody plant
    # skids by itself); the RMS relative error measured on the multibody Jackal in turns
    # (benchmarks/bench_online_odometry.py: 0.20, mean -0.13).
    wheel_skid_std: float = 0.2
    # The EKF's constant-velocity model: white acceleration of these spectral densities'
    # square roots, so that over one period dt the speed random-walks by
    # ekf_acceleration_density * sqrt(dt) (m/s^2/sqrt(Hz) and rad/s^2/sqrt(Hz)).
    ekf_acceleration_density: float = 1.0
    ekf_yaw_acceleration_density: float = 3.0


FOOTPRINTS: dict[str, tuple[float, float]] = {
    # The Jackal URDF's collision envelope of chassis (0.42 x 0.31 m) plus wheels: what
    # BARN's Gazebo collision model touches obstacles with.
    "barn": (0.458, 0.416),
    # The outer size with fenders (Clearpath's spec sheet): the conservative box.
    "outer": (0.508, 0.430),
}
"""The Jackal's footprint boxes (length along x, width along y; m)."""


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
    # Boxes (length along x, width along y) centred on the body origin (see FOOTPRINTS):
    # planners keep the outer ``footprint`` clear (each adds its own padding); a run
    # counts as a collision when ``collision_footprint`` touches an obstacle.
    footprint: tuple[float, float] = (0.508, 0.430)  # m, FOOTPRINTS["outer"]
    collision_footprint: tuple[float, float] = (0.458, 0.416)  # m, FOOTPRINTS["barn"]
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
class JackalMultibodyConfig:
    """The Jackal as a rigid-body model (``lflh_drake.systems.jackal_multibody``).

    Masses and inertias are the Jackal URDF's (``jackal_description``); the wheel mapping
    and limits are ``jackal_control``'s diff-drive controller config (``control.yaml``).
    The motor torque limit and the ground friction are not published: the defaults give
    0 -> 1.9 m/s in about 0.3 s and a turn in place at the commanded rate (field notes,
    Sec. 9). Frames: chassis C (x forward, y left, z up, origin at the URDF's
    ``base_link``), wheel axes along Cy.
    """

    chassis_mass: float = 16.523  # kg
    p_CCcm: tuple[float, float, float] = (0.012, 0.002, 0.067)  # m, centre of mass in C
    chassis_inertia: tuple[float, float, float] = (0.3136, 0.3922, 0.4485)  # kg m^2 about Ccm
    wheel_mass: float = 0.477  # kg, each of four
    wheel_inertia: tuple[float, float, float] = (0.0013, 0.0024, 0.0013)  # kg m^2, axle = y
    wheel_radius: float = 0.098  # m
    wheel_width: float = 0.04  # m
    track: float = 0.376  # m, left-right wheel centres
    wheelbase: float = 0.262  # m, front-rear wheel centres
    wheel_vertical_offset: float = 0.0345  # m, axles above the chassis origin
    # diff_drive_controller: the wheel separation it uses is track * multiplier, which
    # makes a skid-steer robot turn at the commanded rate despite its wheels' slip.
    wheel_separation_multiplier: float = 1.5
    wheel_torque_limit: float = 3.0  # N m per wheel motor
    wheel_damping_gain: float = 10.0  # N m s / rad, velocity servo gain
    ground_friction: float = 0.6  # Coulomb coefficient, wheel-ground
    obstacle_friction: float = 0.1  # low, so that a robot pressed on a post does not climb it
    time_step: float = 0.005  # s, discrete MultibodyPlant step (and wheel-servo update)
    collision_height: float = 0.22  # m, height of the robot's collision box
    collision_bottom: float = 0.03  # m, the box's bottom above the ground at rest
    obstacle_height: float = 1.0  # m, BARN cylinders

    def __post_init__(self) -> None:
        positive = (
            "chassis_mass wheel_mass wheel_radius wheel_width track wheelbase "
            "wheel_separation_multiplier wheel_torque_limit wheel_damping_gain "
            "ground_friction obstacle_friction time_step collision_height obstacle_height"
        ).split()
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"JackalMultibodyConfig.{name} must be > 0, got {value!r}")
        for name in ("chassis_inertia", "wheel_inertia"):
            if not all(np.isfinite(v) and v > 0.0 for v in getattr(self, name)):
                raise ValueError(f"JackalMultibodyConfig.{name} must be 3 positive moments")

    @property
    def total_mass(self) -> float:
        return self.chassis_mass + 4.0 * self.wheel_mass

    @property
    def wheel_separation(self) -> float:
        """The diff-drive controller's wheel separation (m): track x multiplier."""
        return self.track * self.wheel_separation_multiplier


JACKAL_MULTIBODY = JackalMultibodyConfig()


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
