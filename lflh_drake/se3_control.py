"""Geometric tracking control of a quadrotor on SE(3) (Lee, Leok, McClamroch 2010).

Plain functions over numpy arrays, shared by :class:`lflh_drake.systems.se3_controller.
Se3Controller` and anything that needs the quadrotor's kinematics (the depth camera's
body pose, planners' start states):

- ``QuadrotorPlant``'s 12-state (x y z, roll pitch yaw, then their time derivatives) to
  p_WB, v_WB, R_WB and the body angular velocity w_B (slots 9-11 are Euler-angle rates,
  not body rates);
- the tracking law: reference position, velocity, acceleration and jerk, yaw and yaw rate
  -> total thrust f and body moment M_B, with the desired angular velocity from the jerk;
- the mixer from (f, M_B) to the four rotors of the "+" layout, with saturation;
- the yaw reference that turns toward the direction of flight, as Ego-Planner's
  ``traj_server`` does.

Frames: W is the world (z up, gravity along -z), B the body (x forward along rotor 0,
z along the thrust). Angles follow Drake's ``RollPitchYaw``: R_WB = Rz(yaw) Ry(pitch)
Rx(roll). Units SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.trajectories import Trajectory

from lflh_drake.robots import QuadrotorConfig

STATE_SIZE = 12
NUM_ROTORS = 4


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """R_WB = Rz(yaw) Ry(pitch) Rx(roll), shape (..., 3, 3) for rpy of shape (..., 3)."""
    rpy = np.asarray(rpy, dtype=float)
    cr, cp, cy = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sr, sp, sy = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def body_rates_from_rpy_rates(rpy: np.ndarray, rpy_dot: np.ndarray) -> np.ndarray:
    """w_B, the angular velocity of B in W expressed in B, from Euler angles and their rates.

    Shapes (..., 3). The same map as Drake's ``RollPitchYaw.
    CalcAngularVelocityInChildFromRpyDt``, which ``QuadrotorPlant`` uses.
    """
    rpy = np.asarray(rpy, dtype=float)
    rpy_dot = np.asarray(rpy_dot, dtype=float)
    cr, cp = np.cos(rpy[..., 0]), np.cos(rpy[..., 1])
    sr, sp = np.sin(rpy[..., 0]), np.sin(rpy[..., 1])
    roll_dot, pitch_dot, yaw_dot = rpy_dot[..., 0], rpy_dot[..., 1], rpy_dot[..., 2]
    return np.stack(
        [
            roll_dot - sp * yaw_dot,
            cr * pitch_dot + sr * cp * yaw_dot,
            -sr * pitch_dot + cr * cp * yaw_dot,
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class QuadrotorKinematics:
    """The body's motion from a QuadrotorPlant state: p_WB (m), v_WB (m/s), R_WB, w_B
    (rad/s, angular velocity of B in W, expressed in B)."""

    p_WB: np.ndarray
    v_WB: np.ndarray
    R_WB: np.ndarray
    w_B: np.ndarray


def _check_state(state: np.ndarray) -> np.ndarray:
    state = np.asarray(state, dtype=float)
    if state.shape != (STATE_SIZE,):
        raise ValueError(f"quadrotor state must have shape (12,), got {state.shape}")
    return state


def kinematics_from_state(state: np.ndarray) -> QuadrotorKinematics:
    """Split a QuadrotorPlant state (12,) into p_WB, v_WB, R_WB and w_B.

    The same maps as :func:`rotation_from_rpy` and :func:`body_rates_from_rpy_rates`, on
    Python floats: the controller calls this at 100 Hz, where numpy's per-call overhead
    on 3-vectors was most of the cost.
    """
    state = _check_state(state)
    roll, pitch, yaw, roll_dot, pitch_dot, yaw_dot = state[3:6].tolist() + state[9:12].tolist()
    cr, cp, cy = math.cos(roll), math.cos(pitch), math.cos(yaw)
    sr, sp, sy = math.sin(roll), math.sin(pitch), math.sin(yaw)
    R_WB = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    w_B = np.array(
        [
            roll_dot - sp * yaw_dot,
            cr * pitch_dot + sr * cp * yaw_dot,
            -sr * pitch_dot + cr * cp * yaw_dot,
        ]
    )
    return QuadrotorKinematics(p_WB=state[0:3], v_WB=state[6:9], R_WB=R_WB, w_B=w_B)


def pose_from_state(state: np.ndarray) -> RigidTransform:
    """X_WB, the body pose in W, from a QuadrotorPlant state (12,)."""
    state = _check_state(state)
    return RigidTransform(RollPitchYaw(state[3:6]), state[0:3])


@dataclass(frozen=True)
class FlatReference:
    """A reference for the tracking law: p_d (m), v_d (m/s), a_d (m/s^2), j_d (m/s^3) in W,
    yaw_d (rad) and yaw_rate_d (rad/s)."""

    p_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    j_d: np.ndarray
    yaw_d: float = 0.0
    yaw_rate_d: float = 0.0


def sample_reference(trajectory: Trajectory, t: float) -> tuple[np.ndarray, ...]:
    """p, v, a, j (each (3,)) of a position trajectory in W at time t.

    Outside [start_time, end_time] the trajectory's first or last point is held at rest.
    Raises ValueError unless ``trajectory`` has 3 rows and 1 column.
    """
    if trajectory.rows() != 3 or trajectory.cols() != 1:
        raise ValueError(
            "reference trajectory must have 3 rows and 1 column (p_W in m), got "
            f"{trajectory.rows()} x {trajectory.cols()}"
        )
    start, end = trajectory.start_time(), trajectory.end_time()
    if not start <= t <= end:
        zero = np.zeros(3)
        return trajectory.value(min(max(t, start), end))[:, 0], zero, zero, zero
    return (
        trajectory.value(t)[:, 0],
        trajectory.EvalDerivative(t, 1)[:, 0],
        trajectory.EvalDerivative(t, 2)[:, 0],
        trajectory.EvalDerivative(t, 3)[:, 0],
    )


def reference_position(trajectory: Trajectory, t: float) -> np.ndarray:
    """p (3,) of a position trajectory at time t, held at its ends (what
    :func:`sample_reference` gives first, without the derivatives)."""
    return trajectory.value(min(max(t, trajectory.start_time()), trajectory.end_time()))[:, 0]


def yaw_toward_flight_direction(
    last_yaw: float, chord_W: np.ndarray, dt: float, config: QuadrotorConfig
) -> tuple[float, float]:
    """The next yaw reference and its rate, turning toward the horizontal ``chord_W``.

    ``chord_W`` is where the reference will be ``config.yaw_lookahead`` from now minus
    where it is (Ego-Planner's traj_server looks 1 s ahead). A chord shorter than
    ``config.yaw_hold_distance`` (hovering, climbing straight up) holds ``last_yaw``; the
    turn per step is at most ``config.max_yaw_rate * dt``, the short way round.
    Returns (yaw in [-pi, pi), yaw rate in rad/s).
    """
    chord_x, chord_y = float(chord_W[0]), float(chord_W[1])
    if math.hypot(chord_x, chord_y) < config.yaw_hold_distance:
        return _wrap(float(last_yaw)), 0.0
    max_step = config.max_yaw_rate * dt
    step = min(max(_wrap(math.atan2(chord_y, chord_x) - last_yaw), -max_step), max_step)
    return _wrap(last_yaw + step), step / dt


# The control update works on Python floats and 3-tuples: numpy's per-call overhead on
# 3-vectors (~1-2 us an operation, ~40 us for np.cross) made up most of its cost.
Vector3 = tuple[float, float, float]


def _wrap(angle: float) -> float:
    """:func:`~lflh_drake.odometry.wrap_angle` of one float."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _cross(a: Vector3, b: Vector3) -> Vector3:
    a0, a1, a2 = a
    b0, b1, b2 = b
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


def _dot(a: Vector3, b: Vector3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _add(a: Vector3, b: Vector3) -> Vector3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _unit_and_rate(vector: Vector3, rate: Vector3) -> tuple[Vector3, Vector3]:
    """u = vector / |vector| and its time derivative."""
    norm = math.sqrt(_dot(vector, vector))
    unit = (vector[0] / norm, vector[1] / norm, vector[2] / norm)
    along = _dot(unit, rate)
    return unit, tuple((r - u * along) / norm for r, u in zip(rate, unit, strict=True))


@dataclass(frozen=True)
class DesiredAttitude:
    """What the position loop asks of the attitude loop: the thrust f (N) along the
    current body z, the desired attitude R_WC and its angular velocity w_C (rad/s, in C,
    the desired body frame: hat(w_C) = R_WC^T dR_WC/dt)."""

    thrust: float
    R_WC: np.ndarray
    w_C: np.ndarray


def desired_attitude(
    kinematics: QuadrotorKinematics, reference: FlatReference, config: QuadrotorConfig
) -> DesiredAttitude:
    """The position loop of Lee et al.'s controller, with the jerk feed-forward.

    The desired thrust direction b3_c is that of ``A = -k_x e_x - k_v e_v + g e3 + a_d``
    (e_x = p - p_d, e_v = v - v_d) and ``f = m A . R_WB e3``. Its rate, from
    ``dA/dt = -k_x e_v - k_v e_a + j_d`` with e_a the error of the acceleration that f
    gives, and the yaw rate make w_C a feed-forward of the reference's jerk and yaw rate.
    b1_c is the yaw direction (cos yaw_d, sin yaw_d, 0) projected normal to b3_c.
    """
    c = config
    p, v = kinematics.p_WB.tolist(), kinematics.v_WB.tolist()
    p_d, v_d, a_d, j_d = (
        np.asarray(x, dtype=float).tolist()
        for x in (reference.p_d, reference.v_d, reference.a_d, reference.j_d)
    )
    e_v = [v[i] - v_d[i] for i in range(3)]
    desired = [-c.k_x * (p[i] - p_d[i]) - c.k_v * e_v[i] + a_d[i] for i in range(3)]
    desired[2] += c.gravity
    b3 = tuple(kinematics.R_WB[:, 2].tolist())
    thrust = c.mass * _dot(desired, b3)
    acceleration = [thrust / c.mass * b3[i] for i in range(3)]
    acceleration[2] -= c.gravity
    desired_rate = [-c.k_x * e_v[i] - c.k_v * (acceleration[i] - a_d[i]) + j_d[i] for i in range(3)]
    # A commanded free fall (A ~ 0) leaves the direction free: keep the current one.
    if math.sqrt(_dot(desired, desired)) < 1e-6:
        desired, desired_rate = b3, (0.0, 0.0, 0.0)
    b3_c, b3_c_dot = _unit_and_rate(desired, desired_rate)

    cos_yaw, sin_yaw = math.cos(reference.yaw_d), math.sin(reference.yaw_d)
    b1_d = (cos_yaw, sin_yaw, 0.0)
    b1_d_dot = (-reference.yaw_rate_d * sin_yaw, reference.yaw_rate_d * cos_yaw, 0.0)
    b2_c, b2_c_dot = _unit_and_rate(
        _cross(b3_c, b1_d), _add(_cross(b3_c_dot, b1_d), _cross(b3_c, b1_d_dot))
    )
    b1_c = _cross(b2_c, b3_c)
    b1_c_dot = _add(_cross(b2_c_dot, b3_c), _cross(b2_c, b3_c_dot))
    R_WC = np.array([b1_c, b2_c, b3_c]).T
    # vee(R_WC^T dR_WC/dt): entry (i, j) of R^T dR is column i of R dotted with column j
    # of dR.
    w_C = np.array([_dot(b3_c, b2_c_dot), _dot(b1_c, b3_c_dot), _dot(b2_c, b1_c_dot)])
    return DesiredAttitude(thrust, R_WC, w_C)


def se3_tracking_control(
    kinematics: QuadrotorKinematics, reference: FlatReference, config: QuadrotorConfig
) -> tuple[float, np.ndarray]:
    """Lee et al.'s geometric controller: total thrust f (N) and body moment M_B (N m).

    The thrust and desired attitude come from :func:`desired_attitude`; the attitude loop
    is ``M_B = J (-k_R e_R - k_Omega e_Omega) + w x J w - J (hat(w) R^T R_c w_C)`` with
    ``e_R = vee(R_c^T R - R^T R_c) / 2`` and ``e_Omega = w - R^T R_c w_C``. The desired
    angular acceleration is taken as zero (it needs the snap). Gains are per unit mass
    and inertia (see :class:`QuadrotorConfig`).
    """
    c = config
    target = desired_attitude(kinematics, reference, config)
    R_CB = target.R_WC.T @ kinematics.R_WB  # R_c^T R; its transpose is R^T R_c
    e_R = (
        0.5 * (R_CB[2, 1] - R_CB[1, 2]),
        0.5 * (R_CB[0, 2] - R_CB[2, 0]),
        0.5 * (R_CB[1, 0] - R_CB[0, 1]),
    )
    w_c_B = tuple((R_CB.T @ target.w_C).tolist())
    w = tuple(kinematics.w_B.tolist())
    J = tuple(float(x) for x in c.inertia)  # diagonal: J @ x is J * x
    J_w = (J[0] * w[0], J[1] * w[1], J[2] * w[2])
    gyroscopic, transport = _cross(w, J_w), _cross(w, w_c_B)
    moment = np.array(
        [
            J[i] * (-c.k_R * e_R[i] - c.k_Omega * (w[i] - w_c_B[i]))
            + gyroscopic[i]
            - J[i] * transport[i]
            for i in range(3)
        ]
    )
    return target.thrust, moment


def wrench_from_rotor_forces(
    rotor_forces: np.ndarray, config: QuadrotorConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(f, M_B) of propeller forces (..., 4), as QuadrotorPlant applies them.

    ``f = kF sum(u)``, ``Mx = L kF (u1 - u3)``, ``My = L kF (u2 - u0)``,
    ``Mz = kM (u0 - u1 + u2 - u3)``. Returns f (...,) and M_B (..., 3).
    """
    u = np.asarray(rotor_forces, dtype=float)
    lift = config.arm_length * config.thrust_coefficient
    moment = np.stack(
        [
            lift * (u[..., 1] - u[..., 3]),
            lift * (u[..., 2] - u[..., 0]),
            config.moment_coefficient * (u[..., 0] - u[..., 1] + u[..., 2] - u[..., 3]),
        ],
        axis=-1,
    )
    return config.thrust_coefficient * u.sum(axis=-1), moment


def rotor_forces_from_wrench(
    thrust: float, moment_B: np.ndarray, config: QuadrotorConfig
) -> np.ndarray:
    """The four propeller forces that give thrust f and moment M_B, within the limits.

    The exact inverse of :func:`wrench_from_rotor_forces` where it fits in
    [min_rotor_force, max_rotor_force]. Otherwise the yaw moment, the weakest and least
    urgent axis, is scaled down first until the rotors fit; what still does not fit is
    clipped rotor by rotor.
    """
    c = config
    mx, my, mz = (float(m) for m in moment_B)
    lift = 2.0 * c.arm_length * c.thrust_coefficient
    collective = float(thrust) / (4.0 * c.thrust_coefficient)
    tilt = [collective + m / lift for m in (-my, mx, my, -mx)]
    # The yaw moment adds the same amount to rotors 0 and 2 and takes it from 1 and 3.
    sign = (mz > 0.0) - (mz < 0.0)
    yaw_sign = [sign * s for s in (1.0, -1.0, 1.0, -1.0)]
    yaw_per_rotor = abs(mz) / (4.0 * c.moment_coefficient)
    low, high = c.min_rotor_force, c.max_rotor_force
    scale = 0.0
    if all(low <= f <= high for f in tilt):
        room = min(high - f if s > 0.0 else f - low for f, s in zip(tilt, yaw_sign, strict=True))
        scale = 1.0 if yaw_per_rotor <= room else room / yaw_per_rotor
    return np.array(
        [
            min(max(f + scale * yaw_per_rotor * s, low), high)
            for f, s in zip(tilt, yaw_sign, strict=True)
        ]
    )
