"""EgoPlannerDecoder: ports, and outputs equal to the batch solver's."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue

from lflh_drake.ego_planner import EgoPlanner, EgoPlannerConfig, EllipsoidObstacles
from lflh_drake.systems.ego_planner_decoder import EgoPlannerDecoder, EgoTrajectory


@pytest.mark.parametrize("dim", [2, 3])
def test_ports(dim):
    dut = EgoPlannerDecoder(EgoPlannerConfig(dim=dim, num_threads=1))
    assert [dut.get_input_port(i).get_name() for i in range(3)] == [
        "start_state",
        "goal",
        "obstacles",
    ]
    assert dut.GetInputPort("start_state").size() == 3 * dim
    assert dut.GetInputPort("goal").size() == dim
    assert [dut.get_output_port(i).get_name() for i in range(2)] == ["trajectory", "positions"]
    assert dut.GetOutputPort("positions").size() == 125 * dim
    assert dut.HasDirectFeedthrough(0, 1) and dut.HasDirectFeedthrough(2, 0)


def test_outputs_equal_the_batch_solver():
    config = EgoPlannerConfig(num_threads=1)
    dut = EgoPlannerDecoder(config)
    context = dut.CreateDefaultContext()
    start_state = np.array([[0.0, 0.0], [1.5, 0.2], [0.5, -1.0]])
    goal = np.array([3.0, 0.4])
    obstacles = EllipsoidObstacles(
        np.array([[1.5, 0.3], [2.0, -1.0], [9.0, 9.0]]),
        np.array([[0.3, 0.5], [0.2, 0.2], [0.0, 0.0]]),
        np.array([True, True, False]),
    )
    dut.GetInputPort("start_state").FixValue(context, start_state.reshape(-1))
    dut.GetInputPort("goal").FixValue(context, goal)
    dut.GetInputPort("obstacles").FixValue(context, AbstractValue.Make(obstacles))

    trajectory = dut.GetOutputPort("trajectory").Eval(context)
    positions = dut.GetOutputPort("positions").Eval(context)
    expected = EgoPlanner(config).solve(
        start_state[None],
        goal[None],
        obstacles.centers[None],
        obstacles.semi_axes[None],
        obstacles.mask[None].astype(float),
    )
    assert isinstance(trajectory, EgoTrajectory) and trajectory.success
    np.testing.assert_allclose(trajectory.control_points, expected.control_points[0], atol=1e-12)
    np.testing.assert_allclose(trajectory.velocities, expected.velocities[0], atol=1e-12)
    np.testing.assert_allclose(positions.reshape(125, 2), expected.positions[0], atol=1e-12)
    assert positions[2] == trajectory.positions[1, 0]  # flattened point by point
    assert trajectory.knot_span == config.knot_span

    # The Drake B-spline is the same curve.
    spline = trajectory.to_bspline_trajectory()
    times = config.sample_times
    np.testing.assert_allclose(
        np.hstack([spline.value(t) for t in times]).T, trajectory.positions, atol=1e-12
    )


def test_unconnected_obstacles_mean_none_and_wrong_types_are_refused():
    dut = EgoPlannerDecoder(EgoPlannerConfig(num_threads=1))
    context = dut.CreateDefaultContext()
    dut.GetInputPort("start_state").FixValue(context, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    dut.GetInputPort("goal").FixValue(context, [2.0, 0.5])
    trajectory = dut.GetOutputPort("trajectory").Eval(context)
    free = dut.planner.no_obstacle_control_points(
        np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]]), np.array([[2.0, 0.5]])
    )
    np.testing.assert_allclose(trajectory.control_points, free[0], atol=1e-9)

    dut.GetInputPort("obstacles").FixValue(context, AbstractValue.Make(EllipsoidObstacles.empty(3)))
    with pytest.raises(ValueError, match="EllipsoidObstacles of dimension 2"):
        dut.GetOutputPort("positions").Eval(context)
