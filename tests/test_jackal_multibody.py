"""The multibody Jackal: ports, diff-drive numbers, straight-line and turning response
against hand figures, SceneGraph collision against the exact footprint distance."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from lflh_drake.jackal_multibody import (
    PhysicsError,
    limit_speeds,
    planar_state,
    wheel_speeds,
    yaw_from_quaternion,
)
from lflh_drake.navigation_monitors import footprint_clearance
from lflh_drake.robots import FOOTPRINTS, JACKAL, JACKAL_MULTIBODY, JackalMultibodyConfig
from lflh_drake.systems.jackal_multibody import JackalMultibody, add_jackal_multibody

CONFIG = JACKAL_MULTIBODY
GRAVITY = 9.81  # m/s^2, MultibodyPlant's default


def simulate(command, duration, config=CONFIG, initial=(0.0, 0.0, 0.0, 0.0, 0.0)):
    """(times, states (5, T)) of the robot holding ``command`` from ``initial``."""
    builder = DiagramBuilder()
    dut = add_jackal_multibody(builder, multibody=config)
    source = builder.AddSystem(ConstantVectorSource(np.asarray(command, dtype=float)))
    builder.Connect(source.get_output_port(), dut.GetInputPort("command"))
    log = LogVectorOutput(dut.GetOutputPort("state"), builder, config.time_step)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    dut.set_initial_state(dut.GetMyMutableContextFromRoot(context), np.asarray(initial))
    simulator.AdvanceTo(duration)
    data = log.FindLog(context)
    return data.sample_times(), data.data()


def test_ports_and_initial_state():
    dut = JackalMultibody()
    assert [dut.get_input_port(i).get_name() for i in range(dut.num_input_ports())] == ["command"]
    assert dut.GetInputPort("command").size() == 2
    assert dut.GetOutputPort("state").size() == 5
    assert dut.GetOutputPort("pose").size() == 3
    context = dut.CreateDefaultContext()
    dut.set_initial_state(context, np.array([1.0, -2.0, 0.5, 0.7, -0.3]))
    np.testing.assert_allclose(dut.GetOutputPort("state").Eval(context), [1, -2, 0.5, 0.7, -0.3])
    np.testing.assert_allclose(dut.GetOutputPort("pose").Eval(context), [1, -2, 0.5])
    with pytest.raises(ValueError, match="shape"):
        dut.set_initial_state(context, np.zeros(3))


def test_diff_drive_mapping_and_speed_limiter_by_hand():
    # v = 1, omega = 2, s = 0.5, r = 0.1: (1 -+ 0.5) / 0.1
    np.testing.assert_allclose(wheel_speeds([1.0, 2.0], 0.1, 0.5), [5.0, 15.0])
    # v clipped to 2 then +0.1 per 5 ms at 20 m/s^2; omega -0.125 at 25 rad/s^2
    np.testing.assert_allclose(
        limit_speeds([1.95, 0.0], [3.0, -4.0], 0.005, [2.0, 4.0], [20.0, 25.0]), [2.0, -0.125]
    )


def test_planar_state_from_floating_base():
    yaw = 2.5
    quaternion = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    assert yaw_from_quaternion(quaternion) == pytest.approx(yaw)
    # moving sideways only: no forward speed
    velocities = [0.0, 0.0, 0.4, -np.sin(yaw), np.cos(yaw), 0.0]
    np.testing.assert_allclose(
        planar_state(quaternion + [3.0, 4.0, 0.06], velocities),
        [3.0, 4.0, yaw, 0.0, 0.4],
        atol=1e-12,
    )


def test_straight_line_speed_and_acceleration_against_hand_figures():
    times, states = simulate([1.9, 0.0], 1.5)
    v = states[3]
    # Rolling without slip at steady state: v = r * wheel rate = the command. The servo
    # needs no torque then; 0.1 % covers the contact's rolling losses.
    assert v[-1] == pytest.approx(1.9, rel=1e-3)
    assert abs(states[1, -1]) < 0.02 and abs(states[2, -1]) < 0.01  # straight
    # Mean acceleration from 0.5 to 1.5 m/s: friction bounds it by mu g (all four wheels
    # driven), the motors by 4 tau / (r M) = 6.6 m/s^2. Load moving to the rear wheels
    # (COM 0.13 m up, wheelbase 0.262 m) leaves the front wheels less grip while the rear
    # ones hit their torque limit: a hand iteration gives ~4.7 m/s^2, i.e. 0.8 mu g.
    acceleration = 1.0 / (times[np.argmax(v >= 1.5)] - times[np.argmax(v >= 0.5)])
    bound = CONFIG.ground_friction * GRAVITY
    assert 0.75 * bound <= acceleration <= bound


@pytest.mark.parametrize("multiplier", [1.0, 1.5])
def test_turn_in_place_slips_as_skid_steer_theory(multiplier):
    # Point wheels at (+-L/2, +-T/2) with equal loads and Coulomb friction: the yaw moment
    # balance at a turn in place gives Omega = u T / ((L^2 + T^2) / 2) for rim speed u, and
    # the controller's u = omega s / 2 makes Omega / omega = s T / (L^2 + T^2) (0.67 for
    # s = T, 1.01 with the 1.5 multiplier). 10 %: the wheels' width, the chassis's offset
    # centre of mass and the contact's compliance are not in the hand model.
    config = dataclasses.replace(CONFIG, wheel_separation_multiplier=multiplier)
    _, states = simulate([0.0, 1.0], 1.5, config)
    expected = config.wheel_separation * config.track / (config.track**2 + config.wheelbase**2)
    assert states[4, -1] == pytest.approx(expected, rel=0.1)
    assert np.hypot(states[0, -1], states[1, -1]) < 0.05  # in place
    if multiplier == 1.0:
        assert states[4, -1] < 0.75  # the slip a unicycle model does not have


def test_braking_reaches_rest():
    times, states = simulate([0.0, 0.0], 1.5, initial=(0.0, 0.0, 0.0, 2.0, 0.0))
    distance = states[0, -1]
    # at most the friction-limited stop v^2 / (2 mu g) = 0.34 m, plus 50 % for the ramp and
    # the rear wheels' torque limit
    assert abs(states[3, -1]) < 1e-3
    assert 0.2 < distance < 1.5 * 2.0**2 / (2 * CONFIG.ground_friction * GRAVITY)


@pytest.mark.parametrize("gap", [-0.01, 0.01])
def test_scene_graph_collision_matches_box_cylinder_distance(gap):
    length, width = FOOTPRINTS["barn"]
    radius = 0.075
    # a cylinder ahead of the box's front face, overlapping it by 1 cm or 1 cm clear, and
    # one beside it, clear
    centres = np.array([[length / 2 + radius + gap, 0.05], [0.0, width / 2 + radius + 0.3]])
    dut = JackalMultibody(JACKAL, CONFIG, centres, radius, FOOTPRINTS["barn"])
    context = dut.CreateDefaultContext()
    dut.set_initial_state(context, np.zeros(5))
    clearance = footprint_clearance(np.zeros(3), FOOTPRINTS["barn"], centres, radius)
    assert clearance == pytest.approx(gap)
    assert dut.touches_obstacle(context) == (gap < 0.0)
    assert dut.contact_in(context, clearance) == (gap < 0.0)


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="ground_friction"):
        JackalMultibodyConfig(ground_friction=0.0)
    with pytest.raises(ValueError, match="time_step"):
        JackalMultibodyConfig(time_step=-1.0)


def test_a_non_finite_state_is_a_physics_error():
    dut = JackalMultibody()
    context = dut.CreateDefaultContext()
    dut.set_initial_state(context, np.zeros(5))
    np.testing.assert_allclose(dut.pose_in(context), np.zeros(3), atol=1e-12)
    plant_context = dut.GetMutableSubsystemContext(dut.plant, context)
    # behind SetPositions's finiteness check, as a diverged step would leave it
    plant_context.get_mutable_discrete_state_vector().SetAtIndex(4, np.nan)  # chassis x
    with pytest.raises(PhysicsError, match="not finite"):
        dut.pose_in(context)
