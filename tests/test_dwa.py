"""DWA: the dynamic window, footprint clearance, arc choice, recovery, and the system."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import PortDataType

from lflh_drake.dynamics import rollout
from lflh_drake.footprint import covering_circles
from lflh_drake.geometry import Obstacles2D, scan_from_pose
from lflh_drake.navigation.costmap import OccupancyGrid
from lflh_drake.navigation.dwa import (
    DWA_PRESETS,
    DwaConfig,
    DwaMemory,
    ObstacleField,
    RecoveryMode,
    dwa_preset,
    dwa_step,
    dynamic_window,
    field_half_size,
    footprint_clearance,
    gather_obstacle_points,
    sample_commands,
)
from lflh_drake.robots import JACKAL, JackalConfig
from lflh_drake.systems.dwa_planner import DwaPlanner

BARN = DWA_PRESETS["barn"]
FAST = DWA_PRESETS["fast"]
HALF_FOOTPRINT = np.array(JACKAL.footprint) / 2.0


def box_clearance(X_WB, centres, radius):
    """Exact gap (m) between the footprint box at X_WB (3,) and discs (K, 2), by hand."""
    cos_yaw, sin_yaw = math.cos(X_WB[2]), math.sin(X_WB[2])
    offset = np.asarray(centres) - X_WB[:2]
    p_BC = np.stack(
        [
            cos_yaw * offset[:, 0] + sin_yaw * offset[:, 1],
            -sin_yaw * offset[:, 0] + cos_yaw * offset[:, 1],
        ],
        axis=1,
    )
    excess = np.abs(p_BC) - HALF_FOOTPRINT
    outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1) + np.minimum(excess.max(axis=1), 0.0)
    return float(np.min(outside - radius))


def wall(start, end, spacing=0.05):
    count = int(np.ceil(np.linalg.norm(np.subtract(end, start)) / spacing)) + 1
    return np.linspace(start, end, count)


def straight_path(start=(0.0, 0.0), end=(10.0, 0.0)):
    return np.linspace(start, end, 101)


def step_among(centres, state, path, config=BARN, memory=None, remembered=()):
    """One DWA step among discs (radius 0.075) with the obstacle points the system would
    gather: the scan's echoes, plus a costmap holding the ``remembered`` points."""
    scan = scan_from_pose(state[:3], JACKAL.lidar, Obstacles2D.discs(np.asarray(centres), 0.075))
    costmap = OccupancyGrid()
    costmap.mark_occupied(np.reshape(remembered, (-1, 2)))
    points = gather_obstacle_points(
        state[:3], scan, JACKAL.lidar, costmap, field_half_size(config, JACKAL)
    )
    return dwa_step(state, points, path, memory or DwaMemory(), config)


# --------------------------------------------------------------------------- configuration


def test_presets_are_barns_dwa_and_the_papers_dwa_2():
    assert (BARN.max_linear_velocity, BARN.num_linear_samples, BARN.num_angular_samples) == (
        0.5,
        6,
        20,
    )
    assert (FAST.max_linear_velocity, FAST.num_linear_samples, FAST.num_angular_samples) == (
        2.0,
        24,
        80,
    )
    for config in (BARN, FAST):
        assert config.sim_time == 2.0 and config.control_rate_hz == 20.0
        assert (config.path_distance_weight, config.goal_distance_weight) == (0.75, 1.0)
        _, acceleration, _ = config.limits(JACKAL)
        np.testing.assert_array_equal(acceleration, [10.0, 20.0])
    assert dwa_preset("fast") is FAST
    with pytest.raises(ValueError, match="unknown DWA preset"):
        dwa_preset("slow")


def test_limits_never_exceed_the_robots():
    config = DwaConfig(max_linear_velocity=3.0, max_linear_acceleration=50.0)
    velocity, acceleration, _ = config.limits(JACKAL)
    np.testing.assert_array_equal(velocity, [2.0, 1.57])
    np.testing.assert_array_equal(acceleration, [20.0, 20.0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_linear_velocity": 0.0}, "max_linear_velocity"),
        ({"min_linear_velocity": -1.0}, "min_linear_velocity"),
        ({"num_angular_samples": 0}, "sample"),
        ({"sim_step": 3.0}, "sim_step"),
        ({"footprint_padding": -0.1}, "footprint_padding"),
        ({"footprint_discs": (0, 2)}, "footprint_discs"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DwaConfig(**kwargs)


def test_memory_round_trips_through_a_vector():
    memory = DwaMemory(RecoveryMode.ROTATE, 1.5, -1.0, (2.0, 3.0), 0.7)
    assert DwaMemory.from_vector(memory.to_vector()) == memory
    with pytest.raises(ValueError, match="shape"):
        DwaMemory.from_vector(np.zeros(4))


# --------------------------------------------------------------------------- window


def test_dynamic_window_by_hand():
    # One 0.05 s period: 10 m/s^2 -> 0.5 m/s, 20 rad/s^2 -> 1 rad/s.
    lower, upper = dynamic_window([0.3, 0.5], BARN)
    np.testing.assert_allclose(lower, [0.0, -0.5])  # v clipped at min_vel_x = 0
    np.testing.assert_allclose(upper, [0.5, 1.5])  # v at 0.5, omega within 1.57
    lower, upper = dynamic_window([1.0, -1.2], FAST)
    np.testing.assert_allclose(lower, [0.5, -1.57])
    np.testing.assert_allclose(upper, [1.5, -0.2])
    lower, upper = dynamic_window([0.3, 0.0], BARN, allow_reverse=True)
    np.testing.assert_allclose(lower, [-0.2, -1.0])
    # Faster than the limit by more than a step: the reachable command nearest to it.
    lower, upper = dynamic_window([1.5, 0.0], BARN)
    np.testing.assert_allclose([lower[0], upper[0]], [1.0, 1.0])


def test_sampled_commands_cover_the_window_and_include_zero():
    lower, upper = dynamic_window([0.2, 0.3], FAST)
    commands = sample_commands(lower, upper, FAST)
    assert commands.shape == (24 * 80, 2)
    assert np.all(commands >= lower) and np.all(commands <= upper)
    np.testing.assert_allclose(commands.min(axis=0), lower)
    np.testing.assert_allclose(commands.max(axis=0), upper)
    assert np.any(commands[:, 1] == 0.0) and np.any(commands[:, 0] == 0.0)


# --------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("discs", [(3, 2), (4, 3)])
def test_footprint_discs_cover_the_box_with_a_small_bulge(discs):
    centres, radii = covering_circles(JACKAL.footprint, discs)
    assert centres.shape == (discs[0] * discs[1], 2)
    xs = np.linspace(-HALF_FOOTPRINT[0], HALF_FOOTPRINT[0], 41)
    ys = np.linspace(-HALF_FOOTPRINT[1], HALF_FOOTPRINT[1], 41)
    box = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    to_centres = np.linalg.norm(box[:, None, :] - centres[None], axis=2)
    assert np.all(np.min(to_centres - radii, axis=1) <= 1e-12)
    # Bulge past the sides: r minus the smaller sub-box half-side.
    half_x, half_y = HALF_FOOTPRINT / np.array(discs)
    assert radii[0] - min(half_x, half_y) < {(3, 2): 0.053, (4, 3): 0.033}[discs]


@pytest.mark.parametrize("resolution", [0.025, 0.05])
def test_obstacle_field_is_a_tight_lower_bound(resolution):
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.5, 1.5, (40, 2))
    field = ObstacleField(points, [0.0, 0.0], 2.0, resolution, 0.8)
    queries = rng.uniform(-1.8, 1.8, (2000, 2))
    true = np.min(np.linalg.norm(queries[:, None] - points[None], axis=2), axis=1)
    estimate = field.distance(queries)
    assert np.all(estimate <= true + 1e-12)
    near = true < 0.6
    assert np.all(estimate[near] >= true[near] - 2 * math.sqrt(2) * resolution - 1e-12)


def test_footprint_clearance_is_a_lower_bound_on_the_exact_box_gap():
    rng = np.random.default_rng(4)
    centres = rng.uniform(-1.5, 1.5, (30, 2))
    # Obstacle points on the discs' rims, as the scan would return them.
    rim = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    points = (centres[:, None] + 0.075 * np.stack([np.cos(rim), np.sin(rim)], -1)).reshape(-1, 2)
    field = ObstacleField(points, [0.0, 0.0], 2.5, 0.025, 0.8)
    circles = covering_circles(JACKAL.footprint)
    poses = np.column_stack([rng.uniform(-1.0, 1.0, (300, 2)), rng.uniform(-np.pi, np.pi, 300)])
    estimate = footprint_clearance(poses, field, circles)
    exact = np.array([box_clearance(pose, centres, 0.075) for pose in poses])
    clear = exact >= 0.0  # overlaps are only known to be overlaps (estimate < 0)
    assert clear.sum() > 50 and (~clear).sum() > 50
    assert np.all(estimate[clear] <= exact[clear] + 1e-9)
    assert np.all(estimate[~clear] < 0.0)
    # Loose by at most the disc bulge, the field's 2 sqrt(2) res and the rim sampling.
    near = exact < 0.3
    assert np.all(estimate[near] >= exact[near] - 0.033 - 2 * math.sqrt(2) * 0.025 - 0.002)


# --------------------------------------------------------------------------- choosing arcs


@pytest.mark.parametrize("config", [BARN, FAST], ids=["barn", "fast"])
def test_free_space_drives_straight_at_the_window_top_speed(config):
    path = straight_path()
    decision = dwa_step(np.zeros(5), np.zeros((0, 2)), path, DwaMemory(), config)
    np.testing.assert_allclose(decision.command, [0.5, 0.0])  # 10 m/s^2 * 0.05 s
    top = config.max_linear_velocity
    decision = dwa_step(np.array([0, 0, 0, top, 0]), np.zeros((0, 2)), path, DwaMemory(), config)
    np.testing.assert_allclose(decision.command, [top, 0.0])
    assert decision.memory.mode == RecoveryMode.NONE


@pytest.mark.parametrize("config", [BARN, FAST], ids=["barn", "fast"])
def test_an_obstacle_ahead_makes_it_turn_or_slow_without_collision(config):
    top = config.max_linear_velocity
    state = np.array([0.0, 0.0, 0.0, top, 0.0])
    # Driving on at top speed would reach the wall within the 2 s horizon.
    ahead = HALF_FOOTPRINT[0] + 0.075 + 0.7 * top * config.sim_time
    obstacles = wall([ahead, -0.6], [ahead, 0.6])
    decision = step_among(obstacles, state, straight_path(), config)
    command = decision.command
    assert command[0] < top or abs(command[1]) > 0.0
    # The arc DWA assumed (the command held for sim_time) keeps the padding at every
    # rolled-out pose: the clearance estimate is a lower bound.
    commands = np.broadcast_to(command, (config.num_sim_steps, 2))
    for pose in rollout(state, commands, config.sim_step, JACKAL, substeps=2)[:, :3]:
        assert box_clearance(pose, obstacles, 0.075) >= config.footprint_padding


def test_closed_loop_through_a_gap_never_touches_an_obstacle():
    # A wall across the path at x = 1.5 with a 1.05 m gap, its centre 0.2 m off the path.
    obstacles = np.vstack([wall([1.5, -2.0], [1.5, -0.4]), wall([1.5, 0.8], [1.5, 2.0])])
    path = straight_path(end=(5.0, 0.0))
    state, memory = np.zeros(5), DwaMemory()
    for _ in range(100):  # 5 s at 20 Hz
        decision = step_among(obstacles, state, path, BARN, memory)
        memory = decision.memory
        state = rollout(state, decision.command, BARN.control_period, JACKAL, substeps=5)[-1]
        assert box_clearance(state[:3], obstacles, 0.075) > 0.0
    # Through the gap, its back clear of the wall.
    assert state[0] > 1.5 + 0.075 + HALF_FOOTPRINT[0]
    assert memory.mode == RecoveryMode.NONE


def test_commands_stay_inside_the_dynamic_window():
    rng = np.random.default_rng(5)
    for config in (BARN, FAST):
        velocity_limits, acceleration_limits, _ = config.limits(JACKAL)
        step = acceleration_limits * config.control_period
        for _ in range(6):
            state = np.array(
                [0.0, 0.0, rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 1.0), rng.uniform(-1, 1)]
            )
            state[3:] *= velocity_limits
            obstacles = rng.uniform(-2.5, 2.5, (25, 2))
            obstacles = obstacles[np.linalg.norm(obstacles, axis=1) > 0.5]
            decision = step_among(obstacles, state, straight_path(), config)
            assert np.all(np.abs(decision.command - state[3:]) <= step + 1e-12)
            assert np.all(np.abs(decision.command) <= velocity_limits + 1e-12)


# --------------------------------------------------------------------------- recovery


def u_trap(side=0.45, back=None):
    """Walls ahead (x = 0.55) and beside (y = +-side) a robot at the origin facing +x."""
    walls = [wall([0.55, -0.6], [0.55, 0.6]), wall([-0.2, side], [0.55, side])]
    walls.append(wall([-0.2, -side], [0.55, -side]))
    if back is not None:
        walls.append(wall([back, -0.6], [back, 0.6]))
    return np.vstack(walls)


def test_boxed_in_facing_the_path_it_backs_up():
    obstacles = u_trap()
    decision = step_among(obstacles, np.zeros(5), straight_path())
    np.testing.assert_allclose(decision.command, [-BARN.escape_velocity, 0.0])
    assert decision.memory.mode == RecoveryMode.BACKUP
    backing = rollout(np.zeros(5), np.broadcast_to(decision.command, (10, 2)), 0.1, JACKAL)
    assert all(box_clearance(pose, obstacles, 0.075) > 0.0 for pose in backing[:, :3])


def test_recovery_turns_in_place_toward_the_path():
    # Stuck in free space with the path behind: turn toward it (left: it lies at +y).
    path = straight_path(end=(-5.0, 0.1))
    stuck = DwaMemory(anchor_xy=(0.0, 0.0), anchor_time=BARN.stuck_time)
    decision = dwa_step(np.zeros(5), np.zeros((0, 2)), path, stuck, BARN)
    assert decision.memory.mode == RecoveryMode.ROTATE
    np.testing.assert_array_equal(decision.command, [0.0, BARN.rotate_velocity])
    assert decision.memory.mode_time_left == pytest.approx(BARN.rotate_time - 0.05)
    # Facing the path again, normal DWA takes over.
    facing = np.array([0.0, 0.0, np.pi, 0.0, 0.0])
    decision = dwa_step(facing, np.zeros((0, 2)), path, decision.memory, BARN)
    assert decision.memory.mode == RecoveryMode.NONE and decision.command[0] > 0.0


def test_shut_in_on_all_sides_it_stops():
    # The wall behind lies in the LiDAR's blind 90 deg: only the costmap remembers it.
    behind = wall([-0.35, -0.6], [-0.35, 0.6])
    blind = step_among(u_trap(), np.zeros(5), straight_path())
    assert blind.command[0] < 0.0
    decision = step_among(
        u_trap(), np.zeros(5), straight_path(), remembered=behind + [0.075, 0.0]
    )  # the rim facing it
    np.testing.assert_array_equal(decision.command, [0.0, 0.0])
    assert decision.memory.mode == RecoveryMode.NONE


def test_stuck_detector_triggers_recovery_in_free_space():
    path = straight_path()
    idle = DwaMemory(anchor_xy=(0.0, 0.0), anchor_time=BARN.stuck_time)
    decision = dwa_step(np.zeros(5), np.zeros((0, 2)), path, idle, BARN)
    assert decision.memory.mode == RecoveryMode.BACKUP
    np.testing.assert_allclose(decision.command, [-BARN.escape_velocity, 0.0])
    # Just short of the stuck time it drives on and the timer runs.
    waiting = DwaMemory(anchor_xy=(0.0, 0.0), anchor_time=BARN.stuck_time - 0.1)
    decision = dwa_step(np.zeros(5), np.zeros((0, 2)), path, waiting, BARN)
    assert decision.memory.mode == RecoveryMode.NONE and decision.command[0] > 0.0
    assert decision.memory.anchor_time == pytest.approx(BARN.stuck_time - 0.05)


def test_at_the_goal_it_brakes():
    state = np.array([9.9, 0.0, 0.0, 2.0, 0.0])
    decision = dwa_step(state, np.zeros((0, 2)), straight_path(), DwaMemory(), FAST)
    np.testing.assert_allclose(decision.command, [1.5, 0.0])  # 10 m/s^2 for 0.05 s
    assert decision.evaluation is None


def test_dwa_step_rejects_bad_input():
    with pytest.raises(ValueError, match="state"):
        dwa_step(np.zeros(3), np.zeros((0, 2)), straight_path(), DwaMemory(), BARN)
    with pytest.raises(ValueError, match="path"):
        dwa_step(np.zeros(5), np.zeros((0, 2)), np.zeros((0, 2)), DwaMemory(), BARN)
    with pytest.raises(ValueError, match="memory"):
        dwa_step(np.zeros(5), np.zeros((0, 2)), straight_path(), None, BARN)


# --------------------------------------------------------------------------- the system


def test_dwa_planner_ports_and_state():
    dut = DwaPlanner(BARN)
    names = [dut.get_input_port(i).get_name() for i in range(dut.num_input_ports())]
    assert names == ["scan", "state", "global_path", "costmap"]
    assert dut.GetInputPort("scan").size() == JACKAL.lidar.num_beams
    assert dut.GetInputPort("state").size() == 5
    for name in ("global_path", "costmap"):
        assert dut.GetInputPort(name).get_data_type() == PortDataType.kAbstractValued
    assert dut.num_output_ports() == 1
    assert dut.get_output_port(0).get_name() == "command"
    assert dut.get_output_port(0).size() == 2
    assert dut.num_discrete_state_groups() == 1
    assert dut.CreateDefaultContext().get_discrete_state_vector().size() == 2 + DwaMemory.SIZE
    periodic = dut.GetUniquePeriodicDiscreteUpdateAttribute()
    assert periodic.period_sec() == pytest.approx(0.05) and periodic.offset_sec() == 0.0


def planner_context(dut, state, path, scan=None):
    context = dut.CreateDefaultContext()
    if scan is None:
        scan = np.full(JACKAL.lidar.num_beams, JACKAL.lidar.range_max)
    dut.GetInputPort("scan").FixValue(context, scan)
    dut.GetInputPort("state").FixValue(context, state)
    dut.GetInputPort("global_path").FixValue(context, path)
    return context


def test_dwa_planner_updates_periodically_like_dwa_step():
    dut = DwaPlanner(BARN)
    path = straight_path()
    context = planner_context(dut, np.zeros(5), path)
    np.testing.assert_array_equal(dut.GetOutputPort("command").Eval(context), [0.0, 0.0])
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(0.0)
    np.testing.assert_allclose(dut.GetOutputPort("command").Eval(context), [0.5, 0.0])
    # A new state is only acted on at the next tick (t = 0.05).
    moving = np.array([0.0, 0.0, 0.0, 0.5, 0.0])
    dut.GetInputPort("state").FixValue(context, moving)
    obstacles = wall([1.5, -0.6], [1.5, 0.6])
    scan = scan_from_pose(moving[:3], JACKAL.lidar, Obstacles2D.discs(obstacles, 0.075))
    dut.GetInputPort("scan").FixValue(context, scan)
    simulator.AdvanceTo(0.04)
    np.testing.assert_allclose(dut.GetOutputPort("command").Eval(context), [0.5, 0.0])
    memory = dut.memory(context)
    simulator.AdvanceTo(0.06)  # events at t = 0.05 run at the start of the next step
    expected = step_among(obstacles, moving, path, BARN, memory)
    np.testing.assert_allclose(dut.GetOutputPort("command").Eval(context), expected.command)
    assert dut.memory(context) == expected.memory


def test_dwa_planner_sees_the_costmaps_obstacles():
    dut = DwaPlanner(BARN)
    path = straight_path()
    context = planner_context(dut, np.zeros(5), path)
    costmap = OccupancyGrid()
    costmap.mark_occupied(wall([0.45, -0.6], [0.45, 0.6]))
    dut.GetInputPort("costmap").FixValue(context, costmap)
    Simulator(dut, context).AdvanceTo(0.0)
    command = dut.GetOutputPort("command").Eval(context)
    assert command[0] < 0.5  # the scan alone would give (0.5, 0)


def test_dwa_planner_rejects_bad_parameters():
    with pytest.raises(ValueError, match="config"):
        DwaPlanner("barn")
    with pytest.raises(ValueError, match="robot"):
        DwaPlanner(BARN, robot=JackalConfig().lidar)
