"""DepthLfLHPlanner: ports, inputs in the plan frame and its output against hand
computation, bad images, and a short closed-loop flight with an untrained network."""

import dataclasses
import functools
import math

import numpy as np
import pytest
import torch
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from lflh_drake.diagrams.closed_loop_uav import (
    TrialSettings,
    evaluation_planner,
    lflh_planner,
    run_trial,
)
from lflh_drake.diagrams.uav_collection import PlannerWiring
from lflh_drake.forests import Forest, generate_forest, save_forest
from lflh_drake.forests.generator import ForestConfig
from lflh_drake.planner.depth_planner import (
    DepthImageSizeError,
    DepthPlanner,
    DepthPlannerConfig,
    save_depth_planner,
)
from lflh_drake.robots import QUADROTOR
from lflh_drake.systems.depth_lflh_planner import DepthLfLHPlanner, network_inputs
from lflh_drake.uav.safety import (
    FLIGHT_BRANCH_SHARE_COLUMNS,
    FlightBranch,
    FlightSafetyConfig,
    flight_deployment,
)

CONFIG = DepthPlannerConfig()


def _constant_network(velocity_P=(0.0, 0.0, 0.0)) -> DepthPlanner:
    """f_theta whose last layer is zero but for its bias: a(0) = 0 and every velocity
    control point ``velocity_P`` (m/s), whatever the inputs."""
    torch.manual_seed(0)
    network = DepthPlanner(CONFIG)
    last = network.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        bias = np.zeros((CONFIG.num_control_points - 2, 3))
        bias[1:] = np.asarray(velocity_P) / CONFIG.max_speed
        last.bias.copy_(torch.as_tensor(bias.ravel(), dtype=torch.float32))
    return network


def _fixed(context, system, depth, state, goal):
    system.GetInputPort("depth_image").FixValue(context, AbstractValue.Make(depth))
    system.GetInputPort("state").FixValue(context, state)
    system.GetInputPort("goal").FixValue(context, goal)


def _step(system, context, time):
    """Run the planner's periodic update at ``time`` (a step of 0.1 s starting there)."""
    context.SetTime(time)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(time + 0.05)
    return simulator.get_context()


def _state(position, yaw, velocity, rpy_rates=(0.0, 0.0, 0.0)):
    state = np.zeros(12)
    state[0:3], state[5], state[6:9], state[9:12] = position, yaw, velocity, rpy_rates
    return state


def test_ports():
    system = DepthLfLHPlanner(_constant_network())
    inputs = [system.get_input_port(k).get_name() for k in range(system.num_input_ports())]
    outputs = [system.get_output_port(k).get_name() for k in range(system.num_output_ports())]
    assert inputs == ["depth_image", "X_WC", "state", "goal"]
    assert outputs == ["reference", "branch", "status"]
    assert system.camera == CONFIG.camera and system.period == 0.1


def test_network_inputs_in_the_plan_frame_by_hand():
    # Yawed 90 deg: W's +y is P's +x. The goal 10 m along +y: the local goal 5 m ahead.
    state = _state([1.0, 2.0, 1.5], math.pi / 2, [0.0, 1.0, 0.5], rpy_rates=(0.0, 0.0, 0.3))
    goal, velocity, omega = network_inputs(state, np.array([1.0, 12.0, 1.5]), 5.0)
    np.testing.assert_allclose(goal, [5.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(velocity, [1.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(omega, [0.0, 0.0, 0.3], atol=1e-12)
    # A goal nearer than the lookahead is the local goal itself.
    goal, _, _ = network_inputs(state, np.array([-1.0, 2.0, 2.5]), 5.0)
    np.testing.assert_allclose(goal, [0.0, 2.0, 1.0], atol=1e-12)


def test_reference_is_the_network_plan_in_W_by_hand():
    """With the check off: the control points are Ego-Planner's start (p, v, a = 0)
    followed by steps of knot_span * velocity_P, rotated by the yaw into W."""
    velocity_P = np.array([0.5, 0.0, 0.0])
    system = DepthLfLHPlanner(_constant_network(velocity_P), safety=FlightSafetyConfig(check=False))
    context = system.CreateDefaultContext()
    p, v_W, yaw = np.array([1.0, 2.0, 1.5]), np.array([0.0, 1.0, 0.0]), math.pi / 2
    depth = np.zeros((CONFIG.camera.height, CONFIG.camera.width), np.float32)
    _fixed(context, system, depth, _state(p, yaw, v_W), np.array([1.0, 20.0, 1.5]))
    # Before the first step: a hold where the body is.
    before = system.GetOutputPort("reference").Eval(context)
    np.testing.assert_allclose(before.value(3.0).ravel(), p)
    context = _step(system, context, 0.4)
    dt = CONFIG.knot_span
    step_W = np.array([0.0, 0.5, 0.0]) * dt  # P's +x is W's +y
    expected = [p - v_W * dt, p, p + v_W * dt]
    for _ in range(CONFIG.num_control_points - 3):
        expected.append(expected[-1] + step_W)
    reference = system.GetOutputPort("reference").Eval(context)
    assert reference.start_time() == pytest.approx(0.4)
    assert reference.end_time() == pytest.approx(0.4 + CONFIG.duration)
    np.testing.assert_allclose(
        np.hstack(reference.control_points()).T, np.array(expected), atol=1e-6
    )
    np.testing.assert_allclose(reference.value(0.4).ravel(), p, atol=1e-6)
    assert system.GetOutputPort("branch").Eval(context)[0] == float(FlightBranch.NETWORK)
    status = system.GetOutputPort("status").Eval(context)
    assert (status.num_replans, status.num_failures, status.num_emergency_stops) == (1, 0, 0)
    assert status.planning_time_s > 0.0


class _TowardTheGoal(DepthPlanner):
    """f_theta that flies straight at 1 m/s toward its local goal, whatever it sees."""

    def forward(self, depth, goal, velocity, angular_velocity):  # noqa: ANN001, ANN201
        direction = goal / goal.norm(dim=1, keepdim=True)
        steps = torch.arange(CONFIG.num_control_points, dtype=torch.float32) - 1.0
        return steps[None, :, None] * CONFIG.knot_span * direction[:, None, :]


def test_turned_plans_head_to_the_turned_local_goals_in_one_batch():
    system = DepthLfLHPlanner(_TowardTheGoal(CONFIG), safety=FlightSafetyConfig(check=False))
    context = system.CreateDefaultContext()
    depth = np.zeros((CONFIG.camera.height, CONFIG.camera.width), np.float32)
    p, yaw = np.array([1.0, 2.0, 1.5]), math.pi / 2  # P's +x is W's +y
    _fixed(context, system, depth, _state(p, yaw, [0.0, 0.0, 0.0]), np.array([1.0, 20.0, 1.5]))
    angles = (0.0, math.radians(30.0), -math.radians(60.0))
    plans = system.propose_turned(context, angles)
    assert [plan.reason for plan in plans] == ["network", "detour", "detour"]
    for plan, angle in zip(plans, angles, strict=True):
        heading = np.diff(plan.control_points[[1, -1]], axis=0)[0]
        # Turned about z, counter-clockwise: from W's +y (yaw 90 deg) by the angle.
        expected = np.array([math.cos(yaw + angle), math.sin(yaw + angle), 0.0])
        np.testing.assert_allclose(heading / np.linalg.norm(heading), expected, atol=1e-6)
        np.testing.assert_allclose(plan.control_points[1], p, atol=1e-6)
    np.testing.assert_allclose(
        system.propose(context).control_points, plans[0].control_points, atol=1e-6
    )


def test_a_wall_ahead_stops_the_plan():
    """A depth image of a wall 1 m ahead everywhere: the plan into it is stopped."""
    system = DepthLfLHPlanner(_constant_network([2.0, 0.0, 0.0]))
    context = system.CreateDefaultContext()
    depth = np.full((CONFIG.camera.height, CONFIG.camera.width), 1.0, np.float32)
    _fixed(context, system, depth, _state([0.0, 0.0, 1.5], 0.0, [2.0, 0.0, 0.0]), [20, 0, 1.5])
    # The camera at the body's pose (0, 0, 1.5), looking along +x.
    X_WC = RigidTransform(np.array([0.0, 0.0, 1.5])) @ system.camera.X_BC
    system.GetInputPort("X_WC").FixValue(context, AbstractValue.Make(X_WC))
    context = _step(system, context, 0.0)
    assert system.GetOutputPort("branch").Eval(context)[0] == float(FlightBranch.STOP)
    status = system.GetOutputPort("status").Eval(context)
    assert (status.num_failures, status.num_emergency_stops) == (1, 1)
    stop = system.GetOutputPort("reference").Eval(context)
    assert stop.value(stop.end_time())[0, 0] == pytest.approx(4.0 / 6.0)  # v^2 / (2 a)


def test_a_depth_image_of_the_wrong_size_is_a_clear_error():
    system = DepthLfLHPlanner(_constant_network(), safety=FlightSafetyConfig(check=False))
    context = system.CreateDefaultContext()
    _fixed(
        context,
        system,
        np.zeros((48, 64), np.float32),
        _state([0, 0, 1.5], 0, [0, 0, 0]),
        [9, 0, 1.5],
    )
    with pytest.raises(DepthImageSizeError, match=r"expected \(120, 160\)"):
        _step(system, context, 0.0)


def _wiring() -> tuple[DiagramBuilder, PlannerWiring]:
    """A builder with a body at rest at the origin, a goal 4 m ahead and one pillar."""
    forest = Forest(
        pillars=np.array([[3.0, 0.0, 0.3, -1.0, 3.0]]),
        rings=np.zeros((0, 7)),
        bounds=(-5.0, 5.0, -5.0, 5.0, 3.0),
        start=(0.0, 0.0, 1.0),
    )
    builder = DiagramBuilder()
    state = builder.AddSystem(ConstantVectorSource(np.zeros(12))).get_output_port()
    goal = builder.AddSystem(ConstantVectorSource(np.array([4.0, 0.0, 1.0]))).get_output_port()
    return builder, PlannerWiring(builder, state, goal, forest, QUADROTOR, 0)


def test_the_factory_takes_its_camera_from_the_network(tmp_path):
    path = tmp_path / "planner.pt"
    save_depth_planner(path, DepthPlanner(DepthPlannerConfig(camera_preset="64x48", pool=1)), {})
    builder, wiring = _wiring()
    reference = lflh_planner(wiring, weights=str(path))
    camera = next(s for s in builder.GetSystems() if s.get_name() == "depth_camera")
    assert (camera.camera.width, camera.camera.height) == (64, 48)
    assert reference.get_name() == "reference"
    planner = next(s for s in builder.GetSystems() if s.get_name() == "lflh_planner")
    assert planner.safety == flight_deployment("full")  # the default deployment


def test_the_factory_deploys_the_preset_with_its_overrides(tmp_path):
    path = tmp_path / "planner.pt"
    save_depth_planner(path, DepthPlanner(CONFIG), {})
    builder, wiring = _wiring()
    factory = evaluation_planner("lflh", str(path), "authors", {"blind_reach": 0.3})
    factory(wiring)
    planner = next(s for s in builder.GetSystems() if s.get_name() == "lflh_planner")
    assert planner.safety == dataclasses.replace(flight_deployment("authors"), blind_reach=0.3)


@pytest.fixture(scope="module")
def random_planner_file(tmp_path_factory):
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("planner") / "random.pt"
    save_depth_planner(path, DepthPlanner(CONFIG), {"note": "untrained"})
    return path


def test_a_short_flight_with_an_untrained_network(random_planner_file, tmp_path):
    config = ForestConfig(
        size=(26.0, 26.0, 3.0), pillars=40, rings=20, min_distance=1.2, start_xy=(-11.0, -11.0)
    )
    forest_path = tmp_path / "forest.npz"
    save_forest(forest_path, generate_forest(config, 4))
    settings = TrialSettings(
        forest=str(forest_path), planner="lflh", weights=str(random_planner_file), max_minutes=0.05
    )
    result = run_trial(settings, functools.partial(lflh_planner, weights=str(random_planner_file)))
    row = result.to_row()
    assert row["end"] in ("cap", "collision") and row["error"] == ""
    assert row["planning_steps"] == pytest.approx(10 * row["survival_time_s"], abs=1.5)
    assert row["planning_ms_per_step"] > 0.0
    steps = [row[c] for c in FLIGHT_BRANCH_SHARE_COLUMNS if c.startswith("share_steps_")]
    assert sum(steps) == pytest.approx(1.0)
    distance = [row[c] for c in FLIGHT_BRANCH_SHARE_COLUMNS if c.startswith("share_distance_")]
    if row["survival_distance_m"] > 0.01:
        assert sum(distance) == pytest.approx(1.0)
    # run_trial with no factory resolves --planner lflh --weights the same way.
    again = run_trial(settings).to_row()
    assert again["survival_time_s"] == row["survival_time_s"]
