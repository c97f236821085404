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

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.trajectories import Trajectory

from lflh_drake.odometry import wrap_angle
from lflh_drake.robots import QuadrotorConfig

STATE_SIZE = 12
NUM_ROTORS = 4
_E3 = np.array([0.0, 0.0, 1.0])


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
    """Split a QuadrotorPlant state (12,) into p_WB, v_WB, R_WB and w_B."""
    state = _check_state(state)
    rpy = state[3:6]
    return QuadrotorKinematics(
        p_WB=state[0:3],
        v_WB=state[6:9],
        R_WB=rotation_from_rpy(rpy),
        w_B=body_rates_from_rpy_rates(rpy, state[9:12]),
    )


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
    if np.hypot(chord_W[0], chord_W[1]) < config.yaw_hold_distance:
        return float(wrap_angle(last_yaw)), 0.0
    max_step = config.max_yaw_rate * dt
    step = float(
        np.clip(wrap_angle(np.arctan2(chord_W[1], chord_W[0]) - last_yaw), -max_step, max_step)
    )
    return float(wrap_angle(last_yaw + step)), step / dt


def _vee(matrix: np.ndarray) -> np.ndarray:
    return np.array([matrix[2, 1], matrix[0, 2], matrix[1, 0]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~40 us on 3-vectors: seven calls were most of a control update.
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _unit_and_rate(vector: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u = vector / |vector| and its time derivative."""
    norm = np.linalg.norm(vector)
    unit = vector / norm
    return unit, (rate - unit * (unit @ rate)) / norm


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
    e_v = kinematics.v_WB - reference.v_d
    desired = -c.k_x * (kinematics.p_WB - reference.p_d) - c.k_v * e_v + reference.a_d
    desired = desired + c.gravity * _E3
    b3 = kinematics.R_WB[:, 2]
    thrust = c.mass * float(desired @ b3)
    acceleration = thrust / c.mass * b3 - c.gravity * _E3
    desired_rate = -c.k_x * e_v - c.k_v * (acceleration - reference.a_d) + reference.j_d
    # A commanded free fall (A ~ 0) leaves the direction free: keep the current one.
    if np.linalg.norm(desired) < 1e-6:
        desired, desired_rate = b3, np.zeros(3)
    b3_c, b3_c_dot = _unit_and_rate(desired, desired_rate)

    cos_yaw, sin_yaw = np.cos(reference.yaw_d), np.sin(reference.yaw_d)
    b1_d = np.array([cos_yaw, sin_yaw, 0.0])
    b1_d_dot = reference.yaw_rate_d * np.array([-sin_yaw, cos_yaw, 0.0])
    b2_c, b2_c_dot = _unit_and_rate(
        _cross(b3_c, b1_d), _cross(b3_c_dot, b1_d) + _cross(b3_c, b1_d_dot)
    )
    b1_c = _cross(b2_c, b3_c)
    b1_c_dot = _cross(b2_c_dot, b3_c) + _cross(b2_c, b3_c_dot)
    R_WC = np.column_stack([b1_c, b2_c, b3_c])
    R_WC_dot = np.column_stack([b1_c_dot, b2_c_dot, b3_c_dot])
    return DesiredAttitude(thrust, R_WC, _vee(R_WC.T @ R_WC_dot))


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
    R = kinematics.R_WB
    w = kinematics.w_B
    target = desired_attitude(kinematics, reference, config)
    e_R = 0.5 * _vee(target.R_WC.T @ R - R.T @ target.R_WC)
    w_c_B = R.T @ target.R_WC @ target.w_C
    e_w = w - w_c_B
    J = np.asarray(c.inertia)  # diagonal: J @ x is J * x
    moment = J * (-c.k_R * e_R - c.k_Omega * e_w) + _cross(w, J * w) - J * _cross(w, w_c_B)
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
    mx, my, mz = moment_B
    lift = 2.0 * c.arm_length * c.thrust_coefficient
    collective = thrust / (4.0 * c.thrust_coefficient)
    tilt = collective + np.array([-my, mx, my, -mx]) / lift
    # The yaw moment adds the same amount to rotors 0 and 2 and takes it from 1 and 3.
    yaw_sign = np.sign(mz) * np.array([1.0, -1.0, 1.0, -1.0])
    yaw_per_rotor = abs(mz) / (4.0 * c.moment_coefficient)
    low, high = c.min_rotor_force, c.max_rotor_force
    scale = 0.0
    if np.all(tilt >= low) and np.all(tilt <= high):
        room = float(np.min(np.where(yaw_sign > 0.0, high - tilt, tilt - low)))
        scale = 1.0 if yaw_per_rotor <= room else room / yaw_per_rotor
    return np.clip(tilt + scale * yaw_per_rotor * yaw_sign, low, high)
