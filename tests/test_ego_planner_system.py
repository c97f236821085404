"""EgoPlannerSystem: ports, planning toward the goal, goal changes, and a closed loop."""

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from pydrake.trajectories import BsplineTrajectory

from lflh_drake.navigation.ego_local_planner import EgoLocalPlannerConfig
from lflh_drake.navigation.ego_replan import PlannerMode
from lflh_drake.navigation.voxel_map import VoxelMapConfig
from lflh_drake.systems.ego_planner_system import EgoPlannerStatus, EgoPlannerSystem
from lflh_drake.systems.quadrotor import add_quadrotor
from lflh_drake.systems.se3_controller import Se3Controller


@dataclass(frozen=True)
class SmallCamera:
    """64 x 48 with the 640 x 480 camera's field of view, looking along +Bx."""

    width: int = 64
    height: int = 48
    fx: float = 38.72
    fy: float = 38.72
    cx: float = 32.1
    cy: float = 24.3
    rate_hz: float = 30.0


CAMERA = SmallCamera()
# Every pixel of the small image, free space from every pixel.
CONFIG = EgoLocalPlannerConfig(voxel_map=VoxelMapConfig(stride=1, free_stride=1))
R_BC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def render_pillars(X_WC: np.ndarray, pillars: np.ndarray) -> np.ndarray:
    """Depth (H, W) of vertical cylinders (x, y, r, z_min, z_max) seen from X_WC."""
    u = (np.arange(CAMERA.width) + 0.5 - CAMERA.cx) / CAMERA.fx
    v = (np.arange(CAMERA.height) + 0.5 - CAMERA.cy) / CAMERA.fy
    rays_C = np.stack(np.broadcast_arrays(u[None, :], v[:, None], 1.0), axis=-1).reshape(-1, 3)
    rays = rays_C @ X_WC[:3, :3].T  # unit depth along C's z
    origin = X_WC[:3, 3]
    depth = np.full(len(rays), np.inf)
    for x, y, r, z_min, z_max in pillars:
        offset = origin[:2] - [x, y]
        a = np.sum(rays[:, :2] ** 2, axis=1)
        b = rays[:, :2] @ offset
        c = offset @ offset - r * r
        disc = b * b - a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / a
        z = origin[2] + t * rays[:, 2]
        hit = (disc >= 0.0) & (t > 0.0) & (z >= z_min) & (z <= z_max)
        depth = np.where(hit, np.minimum(depth, t), depth)
    depth[~np.isfinite(depth) | (depth > 5.0)] = 0.0
    return depth.reshape(CAMERA.height, CAMERA.width).astype(np.float32)


class PillarCamera(LeafSystem):
    """state -> depth_image of fixed pillars (the test's renderer)."""

    def __init__(self, pillars: np.ndarray) -> None:
        super().__init__()
        self._pillars = pillars
        self._state = self.DeclareVectorInputPort("state", 12)
        self.DeclareAbstractOutputPort(
            "depth_image",
            lambda: AbstractValue.Make(np.zeros((CAMERA.height, CAMERA.width), np.float32)),
            self._render,
        )

    def _render(self, context, output):
        x = self._state.Eval(context)
        X_WC = np.eye(4)
        X_WC[:3, :3] = RollPitchYaw(x[3:6]).ToRotationMatrix().matrix() @ R_BC
        X_WC[:3, 3] = x[:3]
        output.set_value(render_pillars(X_WC, self._pillars))


def test_ports():
    dut = EgoPlannerSystem(CAMERA, CONFIG)
    names = [dut.get_input_port(i).get_name() for i in range(4)]
    assert names == ["depth_image", "X_WC", "state", "goal"]
    assert dut.GetInputPort("state").size() == 12 and dut.GetInputPort("goal").size() == 3
    names = [dut.get_output_port(i).get_name() for i in range(3)]
    assert names == ["reference", "emergency_stop", "status"]
    assert dut.GetOutputPort("emergency_stop").size() == 1
    with pytest.raises(ValueError, match="lacks fx"):
        EgoPlannerSystem(type("NoIntrinsics", (), {"width": 4, "height": 3})())


def fixed_inputs(dut, context, position, goal, depth=None):
    state = np.zeros(12)
    state[:3] = position
    if depth is None:
        depth = np.zeros((CAMERA.height, CAMERA.width), np.float32)
    dut.GetInputPort("depth_image").FixValue(context, AbstractValue.Make(depth))
    dut.GetInputPort("state").FixValue(context, state)
    return dut.GetInputPort("goal").FixValue(context, np.asarray(goal, dtype=float))


def test_plans_toward_the_goal_in_absolute_time():
    dut = EgoPlannerSystem(CAMERA, CONFIG)
    context = dut.CreateDefaultContext()
    start, goal = np.array([1.0, 2.0, 1.0]), np.array([6.0, 3.0, 1.2])
    fixed_inputs(dut, context, start, goal)
    # Before initialization it holds the body where it is.
    hold = dut.GetOutputPort("reference").Eval(context)
    np.testing.assert_allclose(hold.value(3.0).ravel(), start)
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.35)
    reference = dut.GetOutputPort("reference").Eval(context)
    assert isinstance(reference, BsplineTrajectory) and reference.rows() == 3
    assert reference.basis().order() == 4
    # Replanned at 0.3 s from the previous plan's state; it ends at the goal (within
    # the 7.5 m horizon), at rest.
    assert reference.start_time() == pytest.approx(0.3)
    np.testing.assert_allclose(reference.value(reference.end_time()).ravel(), goal, atol=1e-9)
    np.testing.assert_allclose(
        reference.EvalDerivative(reference.end_time(), 1).ravel(), 0.0, atol=1e-9
    )
    status = dut.GetOutputPort("status").Eval(context)
    assert isinstance(status, EgoPlannerStatus) and status.mode == PlannerMode.FLYING
    assert status.num_replans >= 4 and status.last_reason == "ok"
    assert dut.GetOutputPort("emergency_stop").Eval(context)[0] == 0.0
    assert dut.flight(context).times.fusions == 11  # 30 Hz over [0, 0.35]


def test_a_new_goal_starts_a_new_flight_and_the_emergency_flag_follows_the_fsm():
    dut = EgoPlannerSystem(CAMERA, CONFIG)
    context = dut.CreateDefaultContext()
    start = np.array([0.0, 0.0, 1.0])
    goal_port = fixed_inputs(dut, context, start, [4.0, 0.0, 1.0])
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.15)
    goal_port.GetMutableData().set_value(np.array([0.0, 4.0, 1.0]))
    simulator.AdvanceTo(0.25)
    reference = dut.GetOutputPort("reference").Eval(context)
    np.testing.assert_allclose(reference.value(reference.end_time()).ravel(), [0.0, 4.0, 1.0])
    flight = dut.flight(context)
    np.testing.assert_array_equal(flight.global_start, start)  # from the body, at rest
    assert dut.GetOutputPort("emergency_stop").Eval(context)[0] == 0.0
    flight._emergency_stop(0.25, start, np.zeros(3), "test")
    # The outputs follow the flight at its next update (the fusion at 0.2667 s; at
    # 0.3 s, at rest, it would plan again from the odometry).
    simulator.AdvanceTo(0.27)
    assert flight.mode == PlannerMode.EMERGENCY_STOP
    assert dut.GetOutputPort("emergency_stop").Eval(context)[0] == 1.0
    assert dut.GetOutputPort("status").Eval(context).num_emergency_stops == 1
    # A second simulation of a fresh context flies its own flight (its own map).
    other = dut.CreateDefaultContext()
    fixed_inputs(dut, other, start, [4.0, 0.0, 1.0])
    Simulator(dut, other).AdvanceTo(0.05)
    assert dut.flight(other) is not flight and dut.flight(other).times.fusions == 2


def test_closed_loop_flies_past_a_pillar_it_only_sees():
    # A pillar on the straight line, known to the planner only from the depth images.
    # Ego-Planner's own inflation (0.099 m) accepts plans about 0.1-0.2 m from what it
    # has mapped, less than the 0.2 m body; two voxels (0.199 m) keep the body clear.
    pillars = np.array([[3.0, 0.0, 0.35, 0.0, 3.0]])
    goal = np.array([6.5, 0.2, 1.0])
    config = dataclasses.replace(
        CONFIG, voxel_map=dataclasses.replace(CONFIG.voxel_map, inflation=0.199)
    )
    builder = DiagramBuilder()
    quadrotor = add_quadrotor(builder)
    controller = builder.AddSystem(Se3Controller())
    camera = builder.AddSystem(PillarCamera(pillars))
    dut = builder.AddSystem(EgoPlannerSystem(CAMERA, config))
    goal_source = builder.AddSystem(ConstantVectorSource(goal))
    builder.Connect(quadrotor.state_output, controller.GetInputPort("state"))
    builder.Connect(dut.GetOutputPort("reference"), controller.GetInputPort("reference"))
    builder.Connect(controller.GetOutputPort("propeller_force"), quadrotor.propeller_force_input)
    builder.Connect(quadrotor.state_output, camera.get_input_port())
    builder.Connect(camera.get_output_port(), dut.GetInputPort("depth_image"))
    builder.Connect(quadrotor.state_output, dut.GetInputPort("state"))
    builder.Connect(goal_source.get_output_port(), dut.GetInputPort("goal"))
    log = LogVectorOutput(quadrotor.state_output, builder, 0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    x0 = np.zeros(12)
    x0[2] = 1.0
    quadrotor.plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0)
    simulator.AdvanceTo(7.0)
    positions = log.FindLog(context).data()[:3].T
    clearance = np.min(
        np.hypot(positions[:, None, 0] - pillars[:, 0], positions[:, None, 1] - pillars[:, 1])
        - pillars[:, 2],
        axis=1,
    )
    flight = dut.flight(dut.GetMyContextFromRoot(context))
    assert flight.num_emergency_stops == 0
    assert clearance.min() > 0.25  # the body sphere (0.2 m) never touches
    assert np.linalg.norm(positions[-1] - goal) < 0.3
    assert flight.map.occupied.sum() > 100  # it did map the pillars
