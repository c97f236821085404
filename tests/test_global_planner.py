"""A* on the occupancy grid, path helpers, and the GlobalPlanner system."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import PortDataType

from lflh_drake.geometry import Obstacles2D, scan_from_pose
from lflh_drake.navigation.costmap import OccupancyGrid
from lflh_drake.navigation.global_planner import (
    GlobalPlannerConfig,
    astar,
    cost_multipliers,
    local_goal,
    path_ahead,
    plan_path,
)
from lflh_drake.robots import JACKAL, LidarConfig
from lflh_drake.systems.global_planner import GlobalPlanner

START = np.array([-2.25, 3.0])
GOAL = np.array([-2.25, 13.0])


def wall_points(x_range, y, spacing=0.02):
    xs = np.arange(x_range[0], x_range[1] + 1e-9, spacing)
    return np.stack([xs, np.full(xs.shape, y)], axis=1)


def test_astar_straight_in_free_space():
    free = np.ones((20, 20))
    assert astar(free, (0, 0), (10, 0)) == [(i, 0) for i in range(11)]
    assert astar(free, (2, 3), (7, 8)) == [(2 + i, 3 + i) for i in range(6)]


def test_astar_goes_around_a_wall():
    multipliers = np.ones((20, 20))
    multipliers[10, :16] = np.inf  # a wall across ix = 10, open for iy >= 16
    path = astar(multipliers, (5, 5), (15, 5))
    assert path[0] == (5, 5) and path[-1] == (15, 5)
    assert all(np.isfinite(multipliers[cell]) for cell in path)
    assert all(
        max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in zip(path, path[1:], strict=False)
    )
    crossing = [cell for cell in path if cell[0] == 10]
    assert crossing and all(cell[1] >= 16 for cell in crossing)


def test_astar_cheapest_detour_length_by_hand():
    multipliers = np.ones((20, 20))
    multipliers[10, :16] = np.inf
    path = astar(multipliers, (9, 5), (11, 5))
    # Up 11 cells to row 16 beside the wall, across, and down again: one diagonal each
    # way saves a step: 2 * (10 + sqrt 2).
    length = sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False))
    assert length == pytest.approx(2 * (10 + math.sqrt(2)))


def test_astar_returns_none_when_the_goal_is_walled_in():
    multipliers = np.ones((20, 20))
    multipliers[12:17, 12] = multipliers[12:17, 16] = np.inf
    multipliers[12, 12:17] = multipliers[16, 12:17] = np.inf
    assert astar(multipliers, (2, 2), (14, 14)) is None


def test_astar_rejects_impassable_ends():
    multipliers = np.ones((5, 5))
    multipliers[0, 0] = np.inf
    with pytest.raises(ValueError, match="start"):
        astar(multipliers, (0, 0), (4, 4))
    with pytest.raises(ValueError, match="goal"):
        astar(multipliers, (1, 1), (5, 5))


def test_cost_multipliers_by_hand():
    grid = OccupancyGrid()
    grid.mark_occupied([[-2.225, 8.025]])  # fine cell (75, 180), inside planning cell (37, 90)
    config = GlobalPlannerConfig(lethal_radius=0.25, cost_radius=0.6, cost_weight=4.0)
    multipliers = cost_multipliers(grid, config)
    assert multipliers.shape == (80, 160)
    assert np.isinf(multipliers[37, 90]) and np.isinf(multipliers[37, 92])
    # Planning cell (37, 94) holds fine cells (74..75, 188..189): the nearest is 8 fine
    # cells (0.4 m) away, so the soft cost is 1 + 4 ((0.6 - 0.4) / 0.35)^2.
    assert multipliers[37, 94] == pytest.approx(1 + 4 * (0.2 / 0.35) ** 2)
    assert multipliers[37, 110] == 1.0


def test_plan_in_free_space_is_the_straight_line():
    path = plan_path(OccupancyGrid(), START, GOAL)
    np.testing.assert_array_equal(path[0], START)
    np.testing.assert_array_equal(path[-1], GOAL)
    np.testing.assert_allclose(path[:, 0], -2.25, atol=1e-9)
    assert np.all(np.diff(path[:, 1]) > 0.0)
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() == pytest.approx(10.0)


def test_plan_goes_around_a_wall_with_clearance():
    grid = OccupancyGrid()
    wall = wall_points((-4.0, -1.0), 8.0)
    grid.mark_occupied(wall)
    path = plan_path(grid, START, GOAL)
    assert path is not None
    clearance = np.min(np.linalg.norm(path[:, None, :] - wall[None], axis=2), axis=1)
    # Lethal radius 0.25 m, less half a fine cell's diagonal twice: once for the wall
    # point's offset from its cell centre, once for the path point's from the nearest
    # fine cell centre of its (passable) planning cell.
    assert clearance.min() > 0.25 - 0.05 * math.sqrt(2)
    crossing = path[np.argmin(np.abs(path[:, 1] - 8.0))]
    assert crossing[0] < -4.0 or crossing[0] > -1.0


def test_soft_cost_keeps_the_path_in_the_middle_of_a_gap():
    grid = OccupancyGrid()
    # A wall at y = 8 with a 1.2 m gap from x = -3.2 to -2.0 (centre -2.6); the straight
    # line at x = -2.25 would scrape its right edge.
    grid.mark_occupied(np.vstack([wall_points((-6.0, -3.2), 8.0), wall_points((-2.0, 2.0), 8.0)]))
    for weight, expected_x, tolerance in ((4.0, -2.6, 0.1), (0.0, -2.25, 0.06)):
        path = plan_path(grid, START, GOAL, GlobalPlannerConfig(cost_weight=weight))
        crossing = path[np.argmin(np.abs(path[:, 1] - 8.0))]
        assert crossing[0] == pytest.approx(expected_x, abs=tolerance)


def test_plan_from_inside_the_inflation_starts_at_the_nearest_free_cell():
    grid = OccupancyGrid()
    grid.mark_occupied(wall_points((-3.0, -1.5), 3.1))  # 0.1 m ahead of the start
    path = plan_path(grid, START, GOAL)
    np.testing.assert_array_equal(path[0], START)
    np.testing.assert_array_equal(path[-1], GOAL)
    multipliers = cost_multipliers(grid, GlobalPlannerConfig())
    cells = np.floor((path[1:-1] - grid.origin) / 0.1).astype(int)
    assert np.all(np.isfinite(multipliers[cells[:, 0], cells[:, 1]]))


def test_plan_returns_none_when_the_goal_is_walled_in():
    grid = OccupancyGrid()
    angles = np.linspace(0.0, 2.0 * np.pi, 400)
    grid.mark_occupied(GOAL + 1.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1))
    assert plan_path(grid, START, GOAL) is None


def test_plan_rejects_points_outside_the_grid():
    with pytest.raises(ValueError, match="goal_xy"):
        plan_path(OccupancyGrid(), START, [10.0, 0.0])
    with pytest.raises(ValueError, match="integer multiple"):
        plan_path(OccupancyGrid(), START, GOAL, GlobalPlannerConfig(resolution=0.07))


def test_path_ahead_and_local_goal_by_hand():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 2.0]])
    # Nearest vertex to (0.9, 0.2) is (1, 0); 1.5 m on lies at (1, 1.5).
    np.testing.assert_allclose(path_ahead(path, [0.9, 0.2], 1.5), [[1, 0], [1, 1], [1, 1.5]])
    np.testing.assert_allclose(local_goal(path, [0.9, 0.2], 1.5), [1.0, 1.5])
    np.testing.assert_allclose(local_goal(path, [0.0, 0.0], 10.0), [1.0, 2.0])
    np.testing.assert_allclose(local_goal(path, [0.0, 0.0], 0.0), [0.0, 0.0])
    np.testing.assert_allclose(path_ahead(path[:1], [5.0, 5.0], 1.0), path[:1])
    with pytest.raises(ValueError, match="lookahead"):
        local_goal(path, [0.0, 0.0], -1.0)


# --------------------------------------------------------------------------- the system


def wall_scan(X_WB, y=7.0):
    """A scan of a 2 m wall of cylinders across x in [-1, 1] at ``y``."""
    wall = Obstacles2D.discs(np.stack([np.linspace(-1, 1, 21), np.full(21, y)], axis=1), 0.075)
    return scan_from_pose(X_WB, JACKAL.lidar, wall)


def make_planner_context(X_WB, scan):
    dut = GlobalPlanner((0.0, 10.0))
    context = dut.CreateDefaultContext()
    dut.GetInputPort("scan").FixValue(context, scan)
    dut.GetInputPort("state").FixValue(context, np.r_[X_WB, 0.0, 0.0])
    return dut, context


def test_global_planner_ports():
    dut = GlobalPlanner(GOAL)
    assert dut.num_input_ports() == 2 and dut.num_output_ports() == 2
    assert dut.get_input_port(0).get_name() == "scan"
    assert dut.get_input_port(0).size() == JACKAL.lidar.num_beams
    assert dut.get_input_port(1).get_name() == "state"
    assert dut.get_input_port(1).size() == 5
    for index, name in enumerate(("global_path", "costmap")):
        assert dut.get_output_port(index).get_name() == name
        assert dut.get_output_port(index).get_data_type() == PortDataType.kAbstractValued


def test_fresh_context_starts_with_an_empty_grid_and_the_goal():
    dut = GlobalPlanner(GOAL)
    context = dut.CreateDefaultContext()
    np.testing.assert_array_equal(dut.GetOutputPort("global_path").Eval(context), [GOAL])
    costmap = dut.GetOutputPort("costmap").Eval(context)
    assert isinstance(costmap, OccupancyGrid) and not costmap.occupied().any()


def test_path_avoids_a_scanned_wall_from_the_first_replan():
    X_WB = np.array([0.0, 5.0, np.pi / 2])
    dut, context = make_planner_context(X_WB, wall_scan(X_WB))
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.0)  # the t = 0 events: scan first, then the replan
    memory = dut.memory(context)
    assert memory.num_replans == 1 and memory.num_failures == 0
    assert memory.grid.occupied().any()
    path = dut.GetOutputPort("global_path").Eval(context)
    np.testing.assert_array_equal(path[0], X_WB[:2])
    np.testing.assert_array_equal(path[-1], [0.0, 10.0])
    crossing = path[np.argmin(np.abs(path[:, 1] - 7.0))]
    assert abs(crossing[0]) > 1.0 + 0.075 + 0.2  # around an end of the wall

    simulator.AdvanceTo(0.5)
    memory = dut.memory(context)
    assert memory.num_replans == 3  # t = 0, 0.2, 0.4
    # Scans at t = 0, 0.04, .., 0.48 (13): wall cells saturate at the log-odds limit.
    assert memory.grid.log_odds.max() == pytest.approx(3.5)
    assert not dut.memory(dut.CreateDefaultContext()).grid.occupied().any()


def test_no_path_falls_back_to_the_straight_line():
    # A 360 deg LiDAR sees the robot shut in a ring of cylinders 2 m across.
    lidar = LidarConfig(angle_min=-np.pi, angle_max=np.pi * (1.0 - 2.0 / 720))
    X_WB = np.array([0.0, 5.0, np.pi / 2])
    angles = np.linspace(0.0, 2.0 * np.pi, 150, endpoint=False)
    ring = Obstacles2D.discs(X_WB[:2] + np.stack([np.cos(angles), np.sin(angles)], 1), 0.03)
    dut = GlobalPlanner((0.0, 10.0), lidar=lidar)
    context = dut.CreateDefaultContext()
    dut.GetInputPort("scan").FixValue(context, scan_from_pose(X_WB, lidar, ring))
    dut.GetInputPort("state").FixValue(context, np.r_[X_WB, 0.0, 0.0])
    Simulator(dut, context).AdvanceTo(0.0)
    memory = dut.memory(context)
    assert memory.num_replans == 1 and memory.num_failures == 1
    np.testing.assert_array_equal(memory.path, [X_WB[:2], [0.0, 10.0]])


def test_global_planner_rejects_bad_parameters():
    with pytest.raises(ValueError, match="goal_xy"):
        GlobalPlanner([0.0, 50.0])
    with pytest.raises(ValueError, match="goal_xy"):
        GlobalPlanner([0.0])
    with pytest.raises(ValueError, match="replan_period"):
        GlobalPlanner(GOAL, replan_period=0.0)
