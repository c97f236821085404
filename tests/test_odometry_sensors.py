"""OdometrySensors: the noisy pose feed and wheel encoders as a Drake system."""

import numpy as np
import pytest

from lflh_drake.robots import OdometryNoiseConfig
from lflh_drake.systems.odometry_sensors import OdometrySensors

NOISE = OdometryNoiseConfig(
    pose_position_std=0.03,
    pose_yaw_std=0.02,
    encoder_v_std=0.05,
    encoder_omega_std=0.04,
    encoder_scale_std=0.1,
)


def _outputs(dut, state, unit_noise):
    context = dut.CreateDefaultContext()
    dut.GetInputPort("state").FixValue(context, state)
    dut.GetInputPort("noise").FixValue(context, unit_noise)
    return (
        dut.GetOutputPort("pose_measurement").Eval(context),
        dut.GetOutputPort("velocity_measurement").Eval(context),
    )


def test_ports():
    dut = OdometrySensors(NOISE)
    assert dut.GetInputPort("state").size() == 5
    assert dut.GetInputPort("noise").size() == 5
    assert dut.GetOutputPort("pose_measurement").size() == 3
    assert dut.GetOutputPort("velocity_measurement").size() == 2


def test_measurements_by_hand():
    dut = OdometrySensors(NOISE, unit_scale_noise=[1.0, -2.0])  # s_v = 0.1, s_w = -0.2
    state = np.array([1.0, 2.0, 3.1, 1.5, -0.5])
    pose, velocity = _outputs(dut, state, np.array([1.0, -1.0, 2.0, 0.5, 1.0]))
    # yaw 3.1 + 2 * 0.02 = 3.14 stays below pi; positions move by one std each.
    np.testing.assert_allclose(pose, [1.03, 1.97, 3.14], atol=1e-12)
    np.testing.assert_allclose(velocity, [1.5 * 1.1 + 0.5 * 0.05, -0.5 * 0.8 + 0.04], atol=1e-12)


def test_noise_free_is_the_truth_and_yaw_wraps():
    dut = OdometrySensors(NOISE)
    state = np.array([0.0, 0.0, np.pi - 0.01, 0.3, 0.2])
    pose, velocity = _outputs(dut, state, np.zeros(5))
    np.testing.assert_allclose(pose, state[:3])
    np.testing.assert_allclose(velocity, state[3:])
    pose, _ = _outputs(dut, state, np.array([0.0, 0.0, 1.0, 0.0, 0.0]))
    np.testing.assert_allclose(pose[2], np.pi - 0.01 + 0.02 - 2 * np.pi)


def test_bad_scale_noise_shape():
    with pytest.raises(ValueError, match="unit_scale_noise"):
        OdometrySensors(NOISE, unit_scale_noise=[1.0, 2.0, 3.0])
