"""JackalPlant and the dynamics it shares with the planners."""

import numpy as np
import pytest

from lflh_drake.dynamics import (
    held_command_rollout,
    held_velocity,
    jackal_state_derivatives,
    rollout,
)
from lflh_drake.robots import JACKAL
from lflh_drake.systems.jackal_plant import JackalPlant


def _derivatives(dut, state, command):
    context = dut.CreateDefaultContext()
    context.SetContinuousState(state)
    dut.GetInputPort("command").FixValue(context, command)
    return dut.EvalTimeDerivatives(context).CopyToVector()


def test_ports():
    dut = JackalPlant()
    assert dut.num_input_ports() == 1
    assert dut.GetInputPort("command").size() == 2
    assert dut.GetOutputPort("state").size() == 5
    assert dut.GetOutputPort("pose").size() == 3
    assert dut.num_continuous_states() == 5


def test_outputs_are_the_state_and_pose():
    dut = JackalPlant()
    context = dut.CreateDefaultContext()
    state = np.array([1.0, -2.0, 0.7, 0.5, -0.3])
    context.SetContinuousState(state)
    np.testing.assert_array_equal(dut.GetOutputPort("state").Eval(context), state)
    np.testing.assert_array_equal(dut.GetOutputPort("pose").Eval(context), state[:3])


def test_derivatives_unsaturated_by_hand():
    # yaw = 30 deg, v = 1.2, omega = -0.5; command a small change so nothing saturates.
    dut = JackalPlant()
    tau = JACKAL.tracking_time_constant
    state = np.array([0.3, 0.4, np.pi / 6, 1.2, -0.5])
    command = np.array([1.3, -0.2])
    expected = [
        1.2 * np.sqrt(3) / 2,
        1.2 * 0.5,
        -0.5,
        (1.3 - 1.2) / tau,
        (-0.2 + 0.5) / tau,
    ]
    np.testing.assert_allclose(_derivatives(dut, state, command), expected, rtol=1e-12)


def test_acceleration_limits_bind():
    # A full reversal of the command asks for far more than 20 m/s^2 and 25 rad/s^2.
    dut = JackalPlant()
    state = np.array([0.0, 0.0, 0.0, 2.0, 4.0])
    xdot = _derivatives(dut, state, np.array([-2.0, -4.0]))
    np.testing.assert_allclose(xdot[3:], [-20.0, -25.0])
    xdot = _derivatives(dut, np.array([0.0, 0.0, 0.0, -2.0, -4.0]), np.array([2.0, 4.0]))
    np.testing.assert_allclose(xdot[3:], [20.0, 25.0])


def test_velocity_limits_clip_the_command():
    # Commanding 5 m/s / 9 rad/s from exactly the limits leaves the velocities there.
    dut = JackalPlant()
    state = np.array([0.0, 0.0, 0.0, 2.0, -4.0])
    np.testing.assert_allclose(_derivatives(dut, state, np.array([5.0, -9.0]))[3:], [0.0, 0.0])


def test_derivatives_match_finite_differences_of_rollout():
    state = np.array([0.0, 0.0, 0.2, 0.8, 0.4])
    command = np.array([0.85, 0.45])
    h = 1e-5
    states = rollout(state, command, h, substeps=1)
    finite_difference = (states[1] - states[0]) / h
    np.testing.assert_allclose(
        finite_difference, jackal_state_derivatives(state, command), rtol=1e-4, atol=1e-6
    )


def test_rollout_constant_command_gives_a_circle():
    # Starting already at (v, omega), the robot stays on the circle of radius v / omega.
    v, omega = 1.0, 0.5
    states = rollout(np.array([0.0, 0.0, 0.0, v, omega]), np.tile([v, omega], (100, 1)), 0.05)
    radius = v / omega
    centre = np.array([0.0, radius])
    np.testing.assert_allclose(np.linalg.norm(states[:, :2] - centre, axis=1), radius, rtol=1e-5)
    np.testing.assert_allclose(states[-1, 2], omega * 5.0, rtol=1e-9)


def test_held_velocity_by_hand():
    # 0 -> 1 m/s: the error (1 m/s) is at a_max * tau, so it decays exponentially at once.
    # 0 -> 2 m/s: it ramps at 20 m/s^2 for 0.05 s (to 1 m/s), then decays.
    # omega 0 -> 4 rad/s: ramps at 25 rad/s^2 until 1.25 rad/s short, at t = 0.11 s.
    times = np.array([0.0, 0.05, 0.1, 0.11, 0.16])
    one = held_velocity(np.zeros(2), np.array([1.0, 4.0]), times)
    np.testing.assert_allclose(one[:, 0], 1.0 - np.exp(-times / 0.05))
    np.testing.assert_allclose(one[:, 1], [0.0, 1.25, 2.5, 2.75, 4.0 - 1.25 * np.exp(-1.0)])
    two = held_velocity(np.zeros(2), np.array([2.0, 0.0]), times)
    np.testing.assert_allclose(two[:3, 0], [0.0, 1.0, 2.0 - np.exp(-1.0)])
    # Beyond the limit the command is clipped, as by the plant.
    far = held_velocity(np.array([2.0, 0.0]), np.array([5.0, 0.0]), times)
    np.testing.assert_allclose(far[:, 0], 2.0)


def test_held_command_rollout_matches_the_stepped_rollout():
    rng = np.random.default_rng(3)
    for _ in range(20):
        state = np.r_[
            rng.normal(size=2), rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-4, 4)
        ]
        commands = rng.uniform([-2.5, -5.0], [2.5, 5.0], size=(3, 2))
        horizons = rng.uniform(0.1, 2.0, size=3)
        fast = held_command_rollout(state, commands, horizons, num_poses=10)
        for command, horizon, poses in zip(commands, horizons, fast, strict=True):
            steps = np.tile(command, (400, 1))
            stepped = rollout(state, steps, horizon / 400, substeps=4)[40::40]
            np.testing.assert_allclose(poses, stepped, atol=2e-3)


def test_simulated_velocities_stay_within_limits():
    from pydrake.systems.analysis import Simulator

    dut = JackalPlant()
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("command").FixValue(context, [10.0, -10.0])
    simulator.AdvanceTo(0.05)
    v, omega = context.get_continuous_state_vector().CopyToVector()[3:]
    # Ramping at exactly the acceleration limits for 0.05 s.
    np.testing.assert_allclose([v, omega], [1.0, -1.25], rtol=1e-6)
    simulator.AdvanceTo(1.0)
    v, omega = context.get_continuous_state_vector().CopyToVector()[3:]
    np.testing.assert_allclose([v, omega], [2.0, -4.0], atol=1e-6)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="state"):
        jackal_state_derivatives(np.zeros(4), np.zeros(2))
    with pytest.raises(ValueError, match="command"):
        jackal_state_derivatives(np.zeros(5), np.zeros(3))
