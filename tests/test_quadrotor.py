"""The quadrotor plant with its rotor limits, the Se3Controller and both in closed loop."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink
from pydrake.trajectories import BsplineTrajectory, PiecewisePolynomial

from lflh_drake.odometry import wrap_angle
from lflh_drake.robots import QUADROTOR
from lflh_drake.se3_control import sample_reference
from lflh_drake.systems.quadrotor import add_quadrotor
from lflh_drake.systems.se3_controller import Se3Controller

LOG_PERIOD = 0.01  # s


def _fly(reference, duration, initial_state, config=QUADROTOR):
    """Closed loop from ``initial_state``; returns (times, states, forces, yaw refs)."""
    builder = DiagramBuilder()
    quadrotor = add_quadrotor(builder, config)
    controller = builder.AddSystem(Se3Controller(config))
    builder.Connect(quadrotor.state_output, controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("propeller_force"), quadrotor.propeller_force_input)
    builder.ExportInput(controller.GetInputPort("reference"), "reference")
    logs = {}
    for name, port in (
        ("state", quadrotor.state_output),
        ("force", controller.GetOutputPort("propeller_force")),
        ("yaw", controller.GetOutputPort("yaw_reference")),
    ):
        logs[name] = builder.AddSystem(VectorLogSink(port.size(), LOG_PERIOD))
        builder.Connect(port, logs[name].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("reference").FixValue(context, reference)
    quadrotor.plant.GetMyMutableContextFromRoot(context).SetContinuousState(initial_state)
    simulator.AdvanceTo(duration)
    data = {name: log.FindLog(context) for name, log in logs.items()}
    return (
        data["state"].sample_times(),
        data["state"].data().T,
        data["force"].data().T,
        data["yaw"].data().T,
    )


def _at_rest(p, yaw=0.0):
    state = np.zeros(12)
    state[:3] = p
    state[5] = yaw
    return state


def _figure_eight():
    """Lemniscate of Gerono, 4 m x 2 m with a 0.2 m climb, peak speed 1.4 m/s."""
    w = 0.5
    t = np.arange(0.0, 20.0 + 1e-9, 0.1)
    positions = np.vstack([2 * np.sin(w * t), np.sin(2 * w * t), 1.5 + 0.2 * np.sin(w * t)])

    def velocity(s):
        return np.array(
            [[2 * w * np.cos(w * s)], [2 * w * np.cos(2 * w * s)], [0.2 * w * np.cos(w * s)]]
        )

    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        t, positions, velocity(t[0]), velocity(t[-1])
    )


def test_ports():
    dut = Se3Controller()
    assert [dut.get_input_port(i).get_name() for i in range(2)] == ["state", "reference"]
    assert dut.GetInputPort("state").size() == 12
    assert dut.GetOutputPort("propeller_force").size() == 4
    assert dut.GetOutputPort("yaw_reference").size() == 2
    builder = DiagramBuilder()
    handles = add_quadrotor(builder)
    assert handles.propeller_force_input.size() == 4
    assert handles.state_output.size() == 12
    assert handles.visualizer is None


def test_rotor_saturation_in_front_of_the_plant():
    builder = DiagramBuilder()
    handles = add_quadrotor(builder)
    builder.ExportInput(handles.propeller_force_input, "propeller_force")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("propeller_force").FixValue(context, [10.0, 10.0, -3.0, -3.0])
    derivatives = diagram.EvalTimeDerivatives(context).CopyToVector()
    # Clipped to (max, max, 0, 0): thrust 2 max, a pitch moment L (0 - max).
    c = QUADROTOR
    assert derivatives[8] == pytest.approx(2 * c.max_rotor_force / c.mass - c.gravity)
    assert derivatives[10] == pytest.approx(-c.arm_length * c.max_rotor_force / c.inertia[1])


def test_hover_is_an_equilibrium():
    p = np.array([0.5, -1.0, 2.0])
    reference = PiecewisePolynomial(p.reshape(3, 1))
    _, states, forces, yaw = _fly(reference, 2.0, _at_rest(p, yaw=0.4))
    np.testing.assert_allclose(forces, QUADROTOR.hover_rotor_force, rtol=1e-12)
    np.testing.assert_allclose(states[-1], _at_rest(p, yaw=0.4), atol=1e-10)
    np.testing.assert_allclose(yaw, [[0.4, 0.0]] * len(yaw), atol=1e-15)


def test_tracks_a_figure_eight_within_centimetres():
    reference = _figure_eight()
    times, states, forces, _ = _fly(reference, 20.0, _at_rest(reference.value(0.0)[:, 0]))
    expected = np.array([sample_reference(reference, t)[0] for t in times])
    error = np.linalg.norm(states[:, :3] - expected, axis=1)
    assert error[0] == 0.0 and error.max() > 0.1  # it starts at rest on a moving reference
    settled = error[times >= 4.0]
    # Measured: RMS 0.05 mm, max 0.07 mm; without the jerk feed-forward ~2 mm, 3 mm.
    assert np.sqrt(np.mean(settled**2)) < 0.005
    assert settled.max() < 0.01
    # The start from rest saturates the rotors, and they stay within their limits.
    assert forces.min() >= QUADROTOR.min_rotor_force
    assert forces.max() <= QUADROTOR.max_rotor_force
    assert np.isclose(forces.max(), QUADROTOR.max_rotor_force)


def test_a_far_reference_saturates_rotors_and_is_reached():
    goal = np.array([3.0, -2.0, 2.5])
    _, states, forces, _ = _fly(PiecewisePolynomial(goal.reshape(3, 1)), 6.0, _at_rest([0, 0, 1]))
    assert np.isclose(forces, QUADROTOR.max_rotor_force).any()
    assert np.isclose(forces, QUADROTOR.min_rotor_force).any()
    assert forces.min() >= QUADROTOR.min_rotor_force
    assert forces.max() <= QUADROTOR.max_rotor_force
    np.testing.assert_allclose(states[-1, :3], goal, atol=0.01)
    assert np.abs(states[:, 3:5]).max() < 1.2  # roll and pitch stay well away from 90 deg


def test_yaw_turns_toward_the_flight_direction_on_an_ego_planner_bspline():
    # A uniform cubic B-spline as Ego-Planner outputs it, from t = 1 s to 4 s in absolute
    # time: a straight 3 m flight toward (-1, 1) (heading 135 deg), starting at yaw 0.
    knot_span, num_control_points = 0.25, 15
    direction = np.array([-1.0, 1.0, 0.0]) / np.sqrt(2.0)
    fraction = np.clip((np.arange(num_control_points) - 2) / (num_control_points - 5), 0, 1)
    control_points = [np.array([0, 0, 1.0]) + 3.0 * s * direction for s in fraction]
    start = 1.0
    basis = BsplineBasis(
        4, num_control_points, KnotVectorType.kUniform, start, start + 12 * knot_span
    )
    reference = BsplineTrajectory(basis, [q.reshape(3, 1) for q in control_points])
    assert reference.end_time() == pytest.approx(4.0)
    times, states, _, yaw = _fly(reference, 7.0, _at_rest([0, 0, 1.0]))
    # Held while the chord 1 s ahead is short; then the yaw reference turns at most
    # max_yaw_rate toward 135 deg (before the reference moves: it looks ahead) and the
    # body follows it.
    np.testing.assert_allclose(yaw[times < 0.2], 0.0, atol=1e-15)
    assert np.abs(yaw[times < 1.0, 0]).max() > 0.5
    assert np.abs(yaw[:, 1]).max() == pytest.approx(QUADROTOR.max_yaw_rate)
    yaw_steps = np.abs(wrap_angle(np.diff(yaw[:, 0])))
    assert yaw_steps.max() <= QUADROTOR.max_yaw_rate * LOG_PERIOD + 1e-9
    turned = times >= 2.0
    np.testing.assert_allclose(yaw[turned, 0], 3 * np.pi / 4, atol=1e-9)
    np.testing.assert_allclose(states[turned, 5], 3 * np.pi / 4, atol=0.01)
    # After the end the last point is held: the body stops there.
    np.testing.assert_allclose(states[-1, :3], control_points[-1], atol=0.005)
    np.testing.assert_allclose(states[-1, 6:9], 0.0, atol=0.01)


def test_yaw_reference_starts_from_the_body_yaw():
    p = np.array([0.0, 0.0, 1.0])
    _, _, _, yaw = _fly(PiecewisePolynomial(p.reshape(3, 1)), 0.1, _at_rest(p, yaw=-2.5))
    np.testing.assert_allclose(yaw[:, 0], -2.5)


def test_bad_reference_is_a_clear_error():
    with pytest.raises(ValueError, match="3 rows and 1 column"):
        _fly(PiecewisePolynomial(np.zeros((2, 1))), 0.1, _at_rest([0, 0, 1]))


def test_meshcat_draws_the_body_and_rotors():
    meshcat = Meshcat()
    builder = DiagramBuilder()
    handles = add_quadrotor(builder, meshcat=meshcat)
    builder.ExportInput(handles.propeller_force_input, "propeller_force")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("propeller_force").FixValue(context, np.zeros(4))
    diagram.ForcedPublish(context)
    for part in ("body", "arm_x", "arm_y", "rotor_0", "rotor_3"):
        assert meshcat.HasPath(f"/lflh/quadrotor/{part}")
