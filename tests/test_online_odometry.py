"""The robot's own odometry in the loop: exact on a noise-free arc, drifting by its scale
error, the costmap following the drift; per-trial friction and scale draws."""

import dataclasses

import numpy as np
import pytest
from navigation_test_systems import (
    PurePursuitPlanner,
    world_set_with_cylinders,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from lflh_drake.diagrams.closed_loop_ugv import build_closed_loop
from lflh_drake.realism import realism_config, trial_realism, unit_scale_noise
from lflh_drake.robots import JACKAL, OdometryNoiseConfig
from lflh_drake.systems.global_planner import GlobalPlanner
from lflh_drake.systems.online_odometry import OnlineOdometry

QUIET = OdometryNoiseConfig(encoder_v_std=0.0, encoder_omega_std=0.0, encoder_scale_std=0.02)
V, OMEGA = 1.0, 0.5  # m/s, rad/s


class ArcTruth(LeafSystem):
    """The true state on a constant-twist arc from the origin, heading +x."""

    def __init__(self) -> None:
        super().__init__()
        self.DeclareVectorOutputPort("state", 5, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        t = context.get_time()
        radius = V / OMEGA
        output.SetFromVector(
            [radius * np.sin(OMEGA * t), radius * (1 - np.cos(OMEGA * t)), OMEGA * t, V, OMEGA]
        )


def odometry_on_arc(unit_scale, duration=2.0):
    builder = DiagramBuilder()
    truth = builder.AddSystem(ArcTruth())
    dut = builder.AddSystem(OnlineOdometry(QUIET))
    noise = builder.AddSystem(ConstantVectorSource(np.zeros(5)))
    builder.Connect(truth.get_output_port(), dut.GetInputPort("state"))
    builder.Connect(noise.get_output_port(), dut.GetInputPort("noise"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    dut.set_unit_scale_noise(dut.GetMyMutableContextFromRoot(context), unit_scale)
    # just past ``duration``, so that the update at ``duration`` has happened
    simulator.AdvanceTo(duration + 1e-10)
    estimate = dut.GetOutputPort("state").Eval(dut.GetMyContextFromRoot(context))
    return estimate, truth.get_output_port().Eval(truth.GetMyContextFromRoot(context))


def test_noise_free_odometry_is_exact_on_an_arc():
    estimate, truth = odometry_on_arc([0.0, 0.0])
    np.testing.assert_allclose(estimate, truth, atol=1e-9)


def test_scale_errors_drift_as_computed_by_hand():
    # v measured 2 % fast (one sigma of encoder_scale_std): after 2 s on the arc the
    # estimate is the same arc scaled by 1.02 about the start, yaw unchanged.
    estimate, truth = odometry_on_arc([1.0, 0.0])
    np.testing.assert_allclose(estimate[:2], 1.02 * truth[:2], atol=1e-9)
    assert estimate[2] == pytest.approx(truth[2])
    # the gyro 2 % fast: yaw drifts by 0.02 * omega * t
    estimate, truth = odometry_on_arc([0.0, 1.0])
    assert estimate[2] - truth[2] == pytest.approx(0.02 * OMEGA * 2.0, abs=1e-9)


def _costmap_after_drive(encoder_scale_error: float):
    """A jackal-realism drive past one post with the encoder speed ``1 + error`` fast:
    (occupied cells around the post, estimate - truth at the end, distance driven)."""
    post = np.array([-1.25, 6.0])
    world = world_set_with_cylinders([post[None]])[0]
    odometry = OdometryNoiseConfig(
        encoder_v_std=0.0, encoder_omega_std=0.0, encoder_scale_std=abs(encoder_scale_error) or 1.0
    )
    robot = dataclasses.replace(JACKAL, odometry=odometry)
    goal = np.array([-2.25, 13.0])
    diagram, handles = build_closed_loop(
        world,
        np.array([-2.25, 3.0, np.pi / 2]),
        goal,
        PurePursuitPlanner(speed=1.5),
        global_planner=GlobalPlanner(goal, lidar=robot.lidar),
        robot=robot,
        realism=realism_config("jackal", {"friction_spread": 0.0}),
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    handles.initialize_context(diagram, context, seed=0)
    sign = np.sign(encoder_scale_error)
    handles.odometry.set_unit_scale_noise(
        handles.odometry.GetMyMutableContextFromRoot(context), [sign, 0.0]
    )
    simulator.AdvanceTo(3.5)
    planner_state = diagram.GetOutputPort("planner_state").Eval(context)
    truth = diagram.GetOutputPort("state").Eval(context)
    grid = handles.global_planner.memory(handles.global_planner.GetMyContextFromRoot(context)).grid
    cells = grid.occupied_points(post - [0.6, 1.5], post + [0.6, 3.0])
    return cells, planner_state[:3] - truth[:3], truth[1] - 3.0


def test_the_costmap_follows_the_drifting_estimate():
    exact_cells, exact_error, _ = _costmap_after_drive(0.0)
    drift_cells, drift_error, driven = _costmap_after_drive(0.2)
    # no scale error: the estimate is the truth, as old as the 50 Hz chain makes it (the
    # odometry and the sampler each hold one 20 ms tick: 0.06 m at 1.5 m/s), and the post
    # is mapped where it stands
    assert np.abs(exact_error).max() < 0.07
    assert len(exact_cells) and abs(exact_cells[:, 1].mean() - 6.0) < 0.15
    # 20 % fast encoders: the estimate runs 0.2 x the distance driven ahead (less the
    # 0.06 m the estimate lags), and scans placed at the estimate map the post ahead of
    # where it is, smeared over the drift accumulated while it was in view
    assert drift_error[1] - exact_error[1] == pytest.approx(0.2 * driven, rel=0.05)
    assert abs(drift_error[0]) < 0.05
    assert drift_cells[:, 1].mean() > 6.0 + 0.25


def test_trials_draw_their_own_friction_and_scale_errors():
    jackal = realism_config("jackal")
    frictions = [trial_realism(jackal, seed).multibody.ground_friction for seed in range(200)]
    nominal = jackal.multibody.ground_friction
    assert min(frictions) >= 0.9 * nominal and max(frictions) <= 1.1 * nominal
    assert np.std(frictions) > 0.03 * nominal  # uniform over +-10 %: std 5.8 %
    assert trial_realism(jackal, 5) == trial_realism(jackal, 5) != trial_realism(jackal, 6)
    assert trial_realism(realism_config("ideal"), 5) == realism_config("ideal")
    fixed = realism_config("jackal", {"friction_spread": 0.0})
    assert trial_realism(fixed, 5).multibody.ground_friction == nominal
    scales = np.array([unit_scale_noise(seed) for seed in range(500)])
    assert abs(scales.mean()) < 0.15 and abs(scales.std() - 1.0) < 0.1
