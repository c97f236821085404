"""The quadrotor's kinematics, the SE(3) tracking law, the mixer and the yaw reference."""

import dataclasses

import numpy as np
import pytest
from pydrake.examples import QuadrotorPlant
from pydrake.math import RollPitchYaw
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import (
    FlatReference,
    body_rates_from_rpy_rates,
    desired_attitude,
    kinematics_from_state,
    pose_from_state,
    reference_position,
    rotation_from_rpy,
    rotor_forces_from_wrench,
    sample_reference,
    se3_tracking_control,
    wrench_from_rotor_forces,
    yaw_toward_flight_direction,
)

RNG = np.random.default_rng(3)


def _vee(matrix):
    return np.array([matrix[2, 1], matrix[0, 2], matrix[1, 0]])


def _state(p=(0, 0, 0), rpy=(0, 0, 0), v=(0, 0, 0), rpy_dot=(0, 0, 0)):
    return np.concatenate([p, rpy, v, rpy_dot]).astype(float)


def test_config_matches_quadrotor_plant_defaults():
    plant = QuadrotorPlant()
    assert QUADROTOR.mass == plant.m()
    assert QUADROTOR.gravity == plant.g()
    assert QUADROTOR.arm_length == plant.length()
    np.testing.assert_array_equal(QUADROTOR.inertia_matrix, plant.inertia())
    assert QUADROTOR.thrust_coefficient == plant.force_constant()
    assert QUADROTOR.moment_coefficient == plant.moment_constant()
    assert QUADROTOR.hover_rotor_force == pytest.approx(0.775 * 9.81 / 4)
    assert QUADROTOR.max_rotor_force == pytest.approx(2.5 * 0.775 * 9.81 / 4)
    assert QUADROTOR.control_rate_hz >= 100.0


@pytest.mark.parametrize(
    "field, value",
    [("mass", 0.0), ("k_R", -1.0), ("max_rotor_force_over_hover", 0.9), ("inertia", (1, 1))],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match="QuadrotorConfig"):
        dataclasses.replace(QUADROTOR, **{field: value})


def test_rotation_matches_drake_roll_pitch_yaw():
    rpy = RNG.uniform(-1.5, 1.5, size=(6, 3))
    expected = np.stack([RollPitchYaw(a).ToRotationMatrix().matrix() for a in rpy])
    np.testing.assert_allclose(rotation_from_rpy(rpy), expected, atol=1e-14)


def test_body_rates_against_finite_differences_of_rotation():
    # R(t) along rpy(t) = rpy0 + rpy_dot t: hat(w_B) = R^T dR/dt.
    h = 1e-6
    for _ in range(5):
        rpy0 = RNG.uniform(-1.2, 1.2, size=3)
        rpy_dot = RNG.uniform(-2.0, 2.0, size=3)
        R = rotation_from_rpy(rpy0)
        R_dot = (rotation_from_rpy(rpy0 + h * rpy_dot) - rotation_from_rpy(rpy0 - h * rpy_dot)) / (
            2 * h
        )
        w_hat = R.T @ R_dot
        np.testing.assert_allclose(w_hat, -w_hat.T, atol=1e-8)
        np.testing.assert_allclose(body_rates_from_rpy_rates(rpy0, rpy_dot), _vee(w_hat), atol=1e-8)
        drake = RollPitchYaw(rpy0).CalcAngularVelocityInChildFromRpyDt(rpy_dot)
        np.testing.assert_allclose(body_rates_from_rpy_rates(rpy0, rpy_dot), drake, atol=1e-14)


def test_kinematics_and_pose_from_state():
    state = _state(p=(1, 2, 3), rpy=(0.1, -0.2, 2.5), v=(4, 5, 6), rpy_dot=(0, 0, 0.7))
    kinematics = kinematics_from_state(state)
    np.testing.assert_array_equal(kinematics.p_WB, [1, 2, 3])
    np.testing.assert_array_equal(kinematics.v_WB, [4, 5, 6])
    # A pure yaw rate seen in a tilted body.
    np.testing.assert_allclose(kinematics.w_B, 0.7 * kinematics.R_WB.T @ [0, 0, 1], atol=1e-15)
    X_WB = pose_from_state(state)
    np.testing.assert_allclose(X_WB.rotation().matrix(), kinematics.R_WB, atol=1e-15)
    np.testing.assert_array_equal(X_WB.translation(), [1, 2, 3])
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        pose_from_state(np.zeros(13))


def test_hover_at_zero_error_gives_m_g_over_4_per_rotor():
    yaw = 0.8
    state = _state(p=(1, -2, 1.5), rpy=(0, 0, yaw))
    reference = FlatReference(
        np.array([1.0, -2.0, 1.5]), np.zeros(3), np.zeros(3), np.zeros(3), yaw, 0.0
    )
    thrust, moment = se3_tracking_control(kinematics_from_state(state), reference, QUADROTOR)
    assert thrust == pytest.approx(0.775 * 9.81)
    np.testing.assert_allclose(moment, 0.0, atol=1e-15)
    np.testing.assert_allclose(
        rotor_forces_from_wrench(thrust, moment, QUADROTOR), 0.775 * 9.81 / 4, rtol=1e-14
    )


def test_position_error_pitches_toward_the_reference_by_hand():
    # 0.1 m behind the reference along x, level, at rest: A = (k_x 0.1, 0, g), so the
    # desired attitude is a pitch theta = atan(k_x 0.1 / g) about +y; e_R = (0, -sin theta, 0).
    c = QUADROTOR
    state = _state(p=(-0.1, 0, 1))
    reference = FlatReference(np.array([0.0, 0, 1]), np.zeros(3), np.zeros(3), np.zeros(3))
    thrust, moment = se3_tracking_control(kinematics_from_state(state), reference, c)
    theta = np.arctan2(c.k_x * 0.1, c.gravity)
    assert thrust == pytest.approx(c.mass * c.gravity)
    np.testing.assert_allclose(moment, [0.0, c.inertia[1] * c.k_R * np.sin(theta), 0.0], atol=1e-15)


def test_desired_angular_velocity_is_the_rate_of_the_desired_attitude():
    # On the reference (p, v and attitude on track), w_C from the jerk and yaw-rate
    # feed-forward equals vee(R_C^T dR_C/dt) by finite differences along the reference.
    t_samples = np.linspace(0.0, 4.0, 41)
    positions = np.vstack(
        [2 * np.sin(0.7 * t_samples), np.sin(1.4 * t_samples), 1 + 0.3 * np.cos(t_samples)]
    )
    trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        t_samples, positions, np.zeros((3, 1)), np.zeros((3, 1))
    )
    yaw_rate = 0.9

    def on_track(t):
        p, v, a, j = sample_reference(trajectory, t)
        reference = FlatReference(p, v, a, j, 0.3 + yaw_rate * t, yaw_rate)
        level = kinematics_from_state(_state(p=p, v=v))
        # R_C does not depend on the body's attitude; w_C does (through e_a).
        R_WC = desired_attitude(level, reference, QUADROTOR).R_WC
        return dataclasses.replace(level, R_WB=R_WC), reference

    h = 1e-5
    for t in (0.73, 1.94, 3.17):  # between knots, where the jerk is continuous
        kinematics, reference = on_track(t)
        target = desired_attitude(kinematics, reference, QUADROTOR)
        R_dot = (on_track(t + h)[0].R_WB - on_track(t - h)[0].R_WB) / (2 * h)
        expected = _vee(target.R_WC.T @ R_dot)
        assert np.linalg.norm(expected) > 0.5  # the check is not trivially zero
        np.testing.assert_allclose(target.w_C, expected, atol=1e-5)
        # On track the moment only cancels the gyroscopic term: no attitude error.
        w_B = target.w_C
        thrust, moment = se3_tracking_control(
            dataclasses.replace(kinematics, w_B=w_B), reference, QUADROTOR
        )
        J = QUADROTOR.inertia_matrix
        np.testing.assert_allclose(moment, np.cross(w_B, J @ w_B), atol=1e-12)


def test_mixer_by_hand_and_round_trip():
    thrust, moment = wrench_from_rotor_forces(np.array([1.0, 2.0, 3.0, 4.0]), QUADROTOR)
    assert thrust == pytest.approx(10.0)
    np.testing.assert_allclose(moment, [0.15 * (2 - 4), 0.15 * (3 - 1), 0.0245 * (1 - 2 + 3 - 4)])
    for _ in range(5):
        rotor_forces = RNG.uniform(0.5, 4.0, size=4)
        f, m = wrench_from_rotor_forces(rotor_forces, QUADROTOR)
        np.testing.assert_allclose(rotor_forces_from_wrench(f, m, QUADROTOR), rotor_forces)


def test_mixer_matches_quadrotor_plant():
    # Level and at rest, QuadrotorPlant's rpy accelerations are J^-1 M_B and its vertical
    # acceleration f / m - g.
    plant = QuadrotorPlant()
    context = plant.CreateDefaultContext()
    context.SetContinuousState(_state(p=(0, 0, 1)))
    rotor_forces = np.array([1.1, 2.3, 1.7, 2.9])
    plant.get_input_port(0).FixValue(context, rotor_forces)
    derivatives = plant.EvalTimeDerivatives(context).CopyToVector()
    thrust, moment = wrench_from_rotor_forces(rotor_forces, QUADROTOR)
    np.testing.assert_allclose(derivatives[9:12], moment / np.array(QUADROTOR.inertia))
    assert derivatives[8] == pytest.approx(thrust / QUADROTOR.mass - QUADROTOR.gravity)
    np.testing.assert_allclose(derivatives[6:8], 0.0, atol=1e-15)


def test_saturation_gives_up_yaw_first_then_clips():
    c = QUADROTOR
    thrust, tilt = 1.2 * c.mass * c.gravity, np.array([0.3, -0.2, 0.0])
    # A yaw moment far beyond what the rotors can give: thrust and roll/pitch are kept.
    rotor_forces = rotor_forces_from_wrench(thrust, tilt + [0, 0, 5.0], c)
    assert np.all(rotor_forces >= c.min_rotor_force - 1e-12)
    assert np.all(rotor_forces <= c.max_rotor_force + 1e-12)
    f, m = wrench_from_rotor_forces(rotor_forces, c)
    assert f == pytest.approx(thrust)
    np.testing.assert_allclose(m[:2], tilt[:2])
    assert 0.0 < m[2] < 5.0
    # As much yaw as fits: some rotor sits on a limit.
    on_limit = np.isclose(rotor_forces, c.max_rotor_force) | np.isclose(rotor_forces, 0.0)
    assert on_limit.any()
    # Thrust beyond the limits: every rotor at its maximum, or at its minimum.
    np.testing.assert_allclose(rotor_forces_from_wrench(100.0, np.zeros(3), c), c.max_rotor_force)
    np.testing.assert_allclose(rotor_forces_from_wrench(-5.0, np.zeros(3), c), c.min_rotor_force)


def test_yaw_reference_turns_toward_flight_rate_limited():
    c = QuadrotorConfig(max_yaw_rate=1.0)
    dt = 0.01
    # Far from the chord's heading: one step of max_yaw_rate dt toward it.
    yaw, rate = yaw_toward_flight_direction(0.0, np.array([-1.0, 1.0, 0.0]), dt, c)
    assert yaw == pytest.approx(0.01) and rate == pytest.approx(1.0)
    # Close to it: reached exactly.
    yaw, rate = yaw_toward_flight_direction(0.785, np.array([1.0, 1.0, 0.0]), dt, c)
    assert yaw == pytest.approx(np.pi / 4) and rate == pytest.approx((np.pi / 4 - 0.785) / dt)
    # The short way round across +-pi.
    yaw, rate = yaw_toward_flight_direction(3.1, np.array([-1.0, -0.1, 0.0]), dt, c)
    assert rate == pytest.approx(1.0) and yaw == pytest.approx(3.11)
    # Nearly hovering or climbing straight up: hold.
    for chord in ([0.05, 0.05, 0.0], [0.0, 0.0, 2.0]):
        assert yaw_toward_flight_direction(-2.0, np.array(chord), dt, c) == (-2.0, 0.0)


def test_sample_reference_holds_ends_and_checks_shape():
    trajectory = PiecewisePolynomial.FirstOrderHold(
        [1.0, 3.0], np.array([[0, 2], [0, 4], [1, 1.0]])
    )
    p, v, a, j = sample_reference(trajectory, 2.0)
    np.testing.assert_allclose(p, [1, 2, 1])
    np.testing.assert_allclose(v, [1, 2, 0])
    for t, expected in ((0.0, [0, 0, 1]), (5.0, [2, 4, 1])):
        p, v, a, j = sample_reference(trajectory, t)
        np.testing.assert_allclose(p, expected)
        np.testing.assert_array_equal(np.concatenate([v, a, j]), 0.0)
    with pytest.raises(ValueError, match="3 rows and 1 column"):
        sample_reference(PiecewisePolynomial(np.zeros((2, 1))), 0.0)
    # The position alone, as the yaw's look-ahead takes it.
    for t, expected in ((0.0, [0, 0, 1]), (2.0, [1, 2, 1]), (5.0, [2, 4, 1])):
        np.testing.assert_allclose(reference_position(trajectory, t), expected)
