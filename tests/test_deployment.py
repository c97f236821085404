"""Deployment of f_theta: local goal, safety check, state machine, presets, LfLHPlanner."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.systems.analysis import Simulator

from lflh_drake.dynamics import held_command_rollout
from lflh_drake.footprint import contains_points, points_inside
from lflh_drake.navigation.costmap import OccupancyGrid
from lflh_drake.planner.local_goal import local_goal_on_path
from lflh_drake.planner.model import PlannerNetwork
from lflh_drake.planner.safety import (
    DEPLOYMENT_PRESETS,
    Branch,
    DeploymentConfigError,
    DeploymentState,
    Mode,
    SafetyConfig,
    blind_points_body,
    check_horizons,
    checked_pose_count,
    command_is_safe,
    commands_are_safe,
    decide,
    deployment_config,
    pure_pursuit,
    read_deployment_overrides,
    scan_points_body,
)
from lflh_drake.robots import JACKAL
from lflh_drake.systems.lflh_planner import LfLHPlanner

FREE = np.full(720, 30.0)
STRAIGHT_PATH = np.stack([np.linspace(0, 5, 51), np.zeros(51)], axis=1)


def _wall_scan(distance):
    """A scan of a wall across the robot's path, ``distance`` m ahead of the sensor."""
    angles = JACKAL.lidar.beam_angles
    with np.errstate(divide="ignore"):
        ranges = distance / np.cos(angles)
    return np.where((np.cos(angles) > 0.05) & (ranges < 30.0), ranges, 30.0)


def _decide(
    scan_or_points,
    goal_B,
    proposal,
    state=DeploymentState(),  # noqa: B008
    X_WB=(0.0, 0.0, 0.0),
    velocity=(0.0, 0.0),
    config=SafetyConfig(),  # noqa: B008
    tracking_goal_B=None,
):
    points = np.asarray(scan_or_points, dtype=float)
    if points.ndim == 1:
        points = scan_points_body(points)
    return decide(
        state,
        np.asarray(X_WB, dtype=float),
        np.asarray(velocity, dtype=float),
        points,
        np.asarray(goal_B, dtype=float),
        lambda: np.asarray(proposal, dtype=float),
        config,
        tracking_goal_B=tracking_goal_B,
    )


def _constant_network(v_over_limit: float, omega_over_limit: float = 0.0) -> PlannerNetwork:
    """f_theta answering tanh(bias) * limits whatever it sees."""
    network = PlannerNetwork()
    torch.nn.init.zeros_(network.layers[-1].weight)
    with torch.no_grad():
        network.layers[-1].bias.copy_(torch.tensor([v_over_limit, omega_over_limit]))
    return network


# --------------------------------------------------------------------------- geometry


def test_scan_points_in_body_frame():
    scan = FREE.copy()
    scan[359] = 1.0  # the beam just right of straight ahead
    points = scan_points_body(scan)
    assert points.shape == (1, 2)
    angle = JACKAL.lidar.beam_angles[359]
    np.testing.assert_allclose(points[0], [0.055 + np.cos(angle), np.sin(angle)])


def test_footprint_contains_points_by_hand():
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2]])
    point = np.array([[0.27, 0.0]])  # just beyond the 0.254 m half length
    np.testing.assert_array_equal(contains_points(point, poses, JACKAL.footprint), [0, 0])
    np.testing.assert_array_equal(contains_points(point, poses, JACKAL.footprint, 0.05), [1, 0])


def test_blind_points_are_those_behind_the_field_of_view():
    X_WB = np.array([1.0, 2.0, np.pi / 2])  # facing +y
    points_W = np.array([[1.0, 1.6], [1.0, 2.5], [1.5, 2.0]])  # behind, ahead, to the right
    np.testing.assert_allclose(blind_points_body(points_W, X_WB), [[-0.4, 0.0]], atol=1e-12)


def test_pure_pursuit_by_hand():
    # Goal (1, 1): the arc tangent to the heading through it has radius 1.
    np.testing.assert_allclose(
        pure_pursuit(np.array([1.0, 1.0]), [0.5, 0.25]), [[0.5, 0.5], [0.25, 0.25]]
    )
    np.testing.assert_allclose(pure_pursuit(np.array([2.0, 0.0]), [0.5]), [[0.5, 0.0]])


# --------------------------------------------------------------------------- local goal


def test_local_goal_on_path_in_body_frame():
    path = np.stack([np.zeros(31), np.linspace(0.0, 3.0, 31)], axis=1)  # along +y
    goal = local_goal_on_path(path, np.array([0.0, 0.5, np.pi / 2]), 1.5)
    np.testing.assert_allclose(goal, [1.5, 0.0], atol=1e-9)  # 1.5 m along: y = 2.0
    # 0.3 m off the path: 0.3 m to it, then 1.2 m along it (to y = 1.2 + 0.5).
    goal = local_goal_on_path(path, np.array([0.3, 0.5, np.pi / 2]), 1.5)
    np.testing.assert_allclose(goal, [1.2, 0.3], atol=1e-9)


def test_training_and_deployment_share_the_local_goal():
    # Synthesis takes the goal of a plan (robot at its start, in its own frame) from the
    # same function deployment uses; a curved plan shows the distance is along the path.
    from lflh_drake.synthesis import plan_local_goal

    angles = np.linspace(0.0, np.pi / 2, 101)
    plan = np.zeros((101, 5))
    plan[:, 0], plan[:, 1] = np.sin(angles), 1.0 - np.cos(angles)  # a quarter circle, r 1
    expected = local_goal_on_path(plan[:, :2], np.zeros(3), 1.2)
    np.testing.assert_allclose(plan_local_goal(plan, 1.2), expected)
    # 1.2 m of arc on a circle of radius 1: the chord is 2 sin(0.6), not 1.2 m.
    np.testing.assert_allclose(np.hypot(*expected), 2 * np.sin(0.6), atol=0.02)


def test_local_goal_hidden_behind_an_obstacle_is_pulled_back_into_sight():
    # The path runs 1 m ahead, then turns left; the goal 1.7 m along it is at (1, 0.7).
    ahead = np.stack([np.linspace(0.0, 1.0, 11), np.zeros(11)], axis=1)
    left = np.stack([np.ones(15), np.linspace(0.1, 1.5, 15)], axis=1)
    path = np.vstack([ahead, left])
    X_WB = np.zeros(3)
    np.testing.assert_allclose(local_goal_on_path(path, X_WB, 1.7), [1.0, 0.7], atol=1e-9)
    # Hit points near (0.6, 0.5) block the lines to (1, 0.6) and beyond (the point
    # (0.62, 0.45) is 0.067 m off the line to (1, 0.6)); the line to (1, 0.5) passes
    # 0.125 m from it, outside the 0.1 m half width.
    points = np.array([[0.6, 0.5], [0.62, 0.45], [0.58, 0.55]])
    goal = local_goal_on_path(path, X_WB, 1.7, points, sight_half_width=0.1)
    np.testing.assert_allclose(goal, [1.0, 0.5], atol=1e-9)
    # Without a sight width (training's goal) nothing is pulled back.
    np.testing.assert_allclose(local_goal_on_path(path, X_WB, 1.7, points), [1.0, 0.7])
    # A wall across the path at x = 0.25: the farthest point before it.
    wall = np.stack([np.full(50, 0.25), np.linspace(-1.0, 1.0, 50)], axis=1)
    np.testing.assert_allclose(local_goal_on_path(path, X_WB, 1.7, wall, 0.1), [0.2, 0.0])


# --------------------------------------------------------------------------- the check


def test_safety_check_stops_a_command_that_would_collide():
    points = scan_points_body(_wall_scan(0.6))  # 0.655 m ahead of B: 0.4 m past the bumper
    assert not command_is_safe(np.array([2.0, 0.0]), np.array([2.0, 0.0]), points)
    assert command_is_safe(np.array([0.0, 0.0]), np.array([0.0, 0.0]), points)


def test_creeping_into_an_obstacle_is_not_safe():
    # 0.1 m/s for 0.5 s covers 5 cm, short of a wall 0.2 m beyond the bumper; the check
    # still looks min_travel (0.3 m) ahead, so the creep is refused.
    points = scan_points_body(_wall_scan(0.4))
    assert not command_is_safe(np.array([0.1, 0.0]), np.zeros(2), points)
    assert command_is_safe(np.array([0.1, 0.0]), np.zeros(2), points, SafetyConfig(min_travel=0.0))


def test_a_command_latency_checks_from_where_the_commands_in_flight_take_the_robot():
    # At 1 m/s straight on, a stop command brakes to rest within d0 (the rollout's own
    # figure). With a wall 5 cm past that the stop is safe if it acts at once; with 0.1 s
    # of latency the robot first rolls 0.1 m on at 1 m/s, so the same stop is not.
    velocity = np.array([1.0, 0.0])
    stop = held_command_rollout(
        np.array([0.0, 0.0, 0.0, *velocity]), np.zeros((1, 2)), np.array([1.0]), 50
    )
    d0 = stop[0, -1, 0]
    assert 0.0 < d0 < 0.1
    bumper = JACKAL.footprint[0] / 2.0
    wall_B = np.stack([np.full(41, bumper + d0 + 0.05), np.linspace(-0.4, 0.4, 41)], axis=1)
    assert command_is_safe(np.zeros(2), velocity, wall_B)
    late = SafetyConfig(command_latency=0.1)
    assert not command_is_safe(np.zeros(2), velocity, wall_B, late)
    # ... and a wall 5 cm past d0 + 0.1 m is safe again: the latency adds exactly v * 0.1
    assert command_is_safe(np.zeros(2), velocity, wall_B + [0.1, 0.0], late)
    assert not command_is_safe(np.zeros(2), velocity, wall_B + [0.04, 0.0], late)
    with pytest.raises(ValueError, match="command_latency"):
        SafetyConfig(command_latency=-0.1)


def test_the_checks_braking_limit_sets_where_a_stop_ends():
    # From 2 m/s a stop at a = 4.5 m/s^2 ramps down for 2 / 4.5 s, covering
    # v^2 / (2 a) = 0.444 m, then the lag's tail adds at most a tau^2 / 2 + v_tail tau
    # (0.0056 + 0.011 m). A wall 0.2 m ahead of the bumper stops the robot in time at
    # the kinematic plant's 20 m/s^2 (0.1 m + tail), not at 4.5 m/s^2; one 0.48 m ahead
    # does at both.
    velocity = np.array([2.0, 0.0])
    braking = SafetyConfig(check_linear_acceleration=4.5)
    stop = held_command_rollout(
        np.array([0.0, 0.0, 0.0, *velocity]),
        np.zeros((1, 2)),
        np.array([1.0]),
        200,
        braking.rollout_robot(JACKAL),
    )
    assert 4.0 / 9.0 < stop[0, -1, 0] < 4.0 / 9.0 + 0.02
    bumper = JACKAL.footprint[0] / 2.0
    wall_B = np.stack([np.full(41, bumper + 0.2), np.linspace(-0.4, 0.4, 41)], axis=1)
    assert command_is_safe(np.zeros(2), velocity, wall_B)
    assert not command_is_safe(np.zeros(2), velocity, wall_B, braking)
    assert command_is_safe(np.zeros(2), velocity, wall_B + [0.28, 0.0], braking)
    # only the linear limit changes; None keeps the robot's model as it is
    assert braking.rollout_robot(JACKAL).max_angular_acceleration == JACKAL.max_angular_acceleration
    assert SafetyConfig().rollout_robot(JACKAL) is JACKAL
    for bad in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError, match="check_linear_acceleration"):
            SafetyConfig(check_linear_acceleration=bad)


def test_a_braking_tail_requires_a_stop_to_stay_possible():
    # At 2 m/s straight on, hold (2, 0) and check only 0.05 s of it: 0.1 m, clear of a
    # wall 0.3 m ahead of the bumper. Braking after 0.04 s (0.08 m) at 4.5 m/s^2 needs
    # 0.444 m more (plus < 2 cm of lag), so with the tail the command is unsafe; at the
    # kinematic 20 m/s^2 the stop takes 0.1 m (plus the lag) and it stays safe.
    velocity = np.array([2.0, 0.0])
    command = np.array([2.0, 0.0])
    short = {"horizon": 0.05, "min_travel": 0.0}
    bumper = JACKAL.footprint[0] / 2.0
    wall_B = np.stack([np.full(41, bumper + 0.3), np.linspace(-0.4, 0.4, 41)], axis=1)
    assert command_is_safe(command, velocity, wall_B, SafetyConfig(**short))
    slow = {**short, "check_linear_acceleration": 4.5}
    assert command_is_safe(command, velocity, wall_B, SafetyConfig(**slow))
    assert not command_is_safe(command, velocity, wall_B, SafetyConfig(**slow, brake_after=0.04))
    assert command_is_safe(command, velocity, wall_B, SafetyConfig(**short, brake_after=0.04))
    # 0.08 + 0.444 + lag < 0.55 m: a wall 0.56 m ahead leaves room to stop, 0.50 m not
    far = wall_B + [0.26, 0.0]
    assert command_is_safe(command, velocity, far, SafetyConfig(**slow, brake_after=0.04))
    near = wall_B + [0.20, 0.0]
    assert not command_is_safe(command, velocity, near, SafetyConfig(**slow, brake_after=0.04))
    # a batch is checked command by command: braking from a slower hand-over fits
    batch = np.array([[2.0, 0.0], [0.5, 0.0]])
    slow_start = np.array([0.5, 0.0])
    safe = commands_are_safe(batch, slow_start, near, SafetyConfig(**slow, brake_after=0.04))
    assert safe.tolist() == [True, True]
    for bad in (-0.1, math.nan):
        with pytest.raises(ValueError, match="brake_after"):
            SafetyConfig(brake_after=bad)


def test_a_turn_rate_margin_also_checks_the_tighter_arc():
    # At (1 m/s, 1 rad/s), holding that command for 2 s ends at the 1 m circle's point at
    # 2 rad, (sin 2, 1 - cos 2) = (0.91, 1.42); turning 30 % faster it ends on the
    # 0.77 m circle at 2.6 rad, (0.40, 1.43), up to the 0.05 s lag, which turns it
    # 0.015 rad late (2 cm). A post there is clear of every nominal pose: safe without the
    # margin, unsafe with it.
    config = SafetyConfig(horizon=2.0)
    command = velocity = np.array([1.0, 1.0])
    start = np.array([0.0, 0.0, 0.0, *velocity])
    tighter = held_command_rollout(start, (command * [1.0, 1.3])[None], np.array([2.0]), 400)
    nominal = held_command_rollout(start, command[None], np.array([2.0]), 400)
    assert np.allclose(nominal[0, -1, :2], [np.sin(2.0), 1.0 - np.cos(2.0)], atol=0.01)
    radius = 1.0 / 1.3
    hand = radius * np.array([np.sin(2.6), 1.0 - np.cos(2.6)])
    assert np.allclose(tighter[0, -1, :2], hand, atol=0.03)
    post = hand[None]
    assert not contains_points(post, nominal[0, :, :3], JACKAL.footprint).any()
    assert command_is_safe(command, velocity, post, config)
    margined = SafetyConfig(horizon=2.0, turn_rate_margin=0.3)
    assert not command_is_safe(command, velocity, post, margined)
    # a batch keeps each command's own answer: braking to a straight line misses the post
    both = commands_are_safe(np.array([command, [1.0, 0.0]]), velocity, post, margined)
    assert both.tolist() == [False, True]
    with pytest.raises(ValueError, match="turn_rate_margin"):
        SafetyConfig(turn_rate_margin=-0.1)


def test_checked_poses_follow_travel_and_rotation():
    config = SafetyConfig()
    command = np.array([[0.1, 2.0]])
    horizon = check_horizons(command, config)[0]
    assert horizon == pytest.approx(3.0)  # 0.3 m of travel at 0.1 m/s
    # 6 rad of rotation in 3 s: 3 deg apart needs 115 poses (10 would be 0.6 rad apart).
    count = checked_pose_count(command, np.zeros(2), np.array([horizon]), config)
    assert count == math.ceil(2.0 * 3.0 / np.deg2rad(3.0))
    # A fast straight command: 0.5 s at 2 m/s, 2 cm apart.
    fast = np.array([[2.0, 0.0]])
    assert checked_pose_count(fast, np.zeros(2), check_horizons(fast, config), config) == 50


def test_denser_check_catches_what_sparse_poses_miss():
    # A slow, fast-turning command sweeps its corners through points that fall between
    # poses 0.6 rad apart: find such a point, then check that the check refuses it.
    config = SafetyConfig()
    command = np.array([[0.1, 2.0]])
    horizon = check_horizons(command, config)
    start = np.zeros(5)
    sparse = held_command_rollout(start, command, horizon, 10)[0, :, :3]
    dense = held_command_rollout(start, command, horizon, 2000)[0, :, :3]
    xs, ys = np.meshgrid(np.linspace(-0.6, 0.6, 121), np.linspace(-0.6, 0.6, 121))
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1)
    grid = grid[~points_inside(grid, JACKAL.footprint)]  # obstacles start outside the box
    # Swept by the footprint shrunk 5 mm: between two poses 3 deg apart the box's corner
    # (0.33 m from B) cuts a chord that strays under 0.5 mm from its arc.
    swept = np.array(
        [contains_points(p[None], dense, JACKAL.footprint, -0.005).any() for p in grid]
    )
    seen = np.array([contains_points(p[None], sparse, JACKAL.footprint).any() for p in grid])
    missed = grid[swept & ~seen]
    assert len(missed) > 0
    for point in missed[:: max(1, len(missed) // 10)]:
        assert not command_is_safe(command[0], np.zeros(2), point[None], config)
    # A point the sweep never reaches stays safe.
    assert command_is_safe(command[0], np.zeros(2), np.array([[3.0, 3.0]]), config)


def test_batch_check_agrees_with_one_at_a_time():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.5, 1.5, (60, 2))
    points = points[np.hypot(*points.T) > 0.45]
    commands = np.column_stack([rng.uniform(-0.5, 2.0, 12), rng.uniform(-3, 3, 12)])
    velocity = np.array([0.5, 0.2])
    batch = commands_are_safe(commands, velocity, points)
    # Each command alone has its own pose count, at least as dense as needed.
    single = [command_is_safe(c, velocity, points) for c in commands]
    np.testing.assert_array_equal(batch, single)


# --------------------------------------------------------------------------- state machine


def test_unsafe_command_is_slowed_on_a_tighter_or_the_same_arc():
    # Half speed still hits the wall, a quarter keeps clear: by default the turn rate is
    # kept (a tighter arc) ...
    decision = _decide(_wall_scan(0.6), [2.0, 0.5], [2.0, 0.4])
    assert decision.branch == Branch.SLOWED_TIGHTER and decision.state.mode == Mode.DRIVE
    np.testing.assert_allclose(decision.command, [0.5, 0.4])
    # ... or scaled with the speed (the same arc).
    same_arc = SafetyConfig(slow_down_keeps_turn_rate=False)
    decision = _decide(_wall_scan(0.6), [2.0, 0.5], [2.0, 0.4], config=same_arc)
    assert decision.branch == Branch.SLOWED
    np.testing.assert_allclose(decision.command, [0.5, 0.1])


def test_recoveries_turn_arc_and_back_up():
    # 0.15 m beyond the bumper no speed is safe: turn in place toward the goal's side.
    decision = _decide(_wall_scan(0.35), [2.0, 0.5], [2.0, 0.0])
    assert decision.branch == Branch.TURN and decision.state.mode == Mode.FACE_GOAL
    assert decision.command[0] == 0.0 and decision.command[1] > 0.0
    # Boxed in tightly: turning in place sweeps the corners into the wall, so the turn
    # toward the goal is made on an arc backward ...
    decision = _decide(_wall_scan(0.25), [2.0, 0.5], [1.0, 0.0])
    assert decision.branch == Branch.ARC_TURN and decision.state.mode == Mode.FACE_GOAL
    assert decision.command[0] < 0.0 and decision.command[1] > 0.0
    # ... and with the goal straight ahead it backs up.
    decision = _decide(_wall_scan(0.25), [2.0, 0.0], [1.0, 0.0], X_WB=(1.0, 2.0, 0.0))
    assert decision.branch == Branch.BACK_UP and decision.state.mode == Mode.BACK_UP
    assert decision.command[0] < 0.0 and decision.command[1] == 0.0
    np.testing.assert_allclose(decision.state.backup_origin, [1.0, 2.0])


def test_a_back_up_is_committed_to_then_faces_the_goal():
    config = SafetyConfig()
    backing = DeploymentState(Mode.BACK_UP, (0.0, 0.0), 1.0)
    # Backed up 0.1 m of 0.25: keeps backing up although f_theta's command is safe now.
    decision = _decide(FREE, [2.0, 1.0], [1.0, 0.0], backing, X_WB=(-0.1, 0.0, 0.0))
    assert decision.branch == Branch.BACK_UP and decision.command[0] == config.backup_speed
    # Far enough: turns to face the goal (it is 27 deg to the left) ...
    decision = _decide(FREE, [2.0, 1.0], [1.0, 0.0], backing, X_WB=(-0.3, 0.0, 0.0))
    assert decision.branch == Branch.TURN and decision.state.mode == Mode.FACE_GOAL
    assert decision.command[1] > 0
    # ... and once facing it, f_theta drives again.
    decision = _decide(FREE, [2.0, 0.1], [1.0, 0.0], decision.state)
    assert decision.branch == Branch.NETWORK and decision.state.mode == Mode.DRIVE
    np.testing.assert_allclose(decision.command, [1.0, 0.0])


def test_goal_far_off_the_heading_turns_in_place_first():
    decision = _decide(FREE, [-1.0, -0.5], [1.0, 0.0])
    assert decision.state.mode == Mode.FACE_GOAL and decision.branch == Branch.TURN
    assert decision.command[0] == 0.0 and decision.command[1] < 0


def test_recovery_turn_keeps_its_direction_until_it_ends():
    # The goal straight behind, a hair to the left: the turn starts left ...
    first = _decide(FREE, [-1.0, 0.01], [1.0, 0.0])
    assert first.branch == Branch.TURN and first.command[1] > 0.0
    assert first.state.turn_sign == 1.0
    # ... and stays left when the goal's bearing flips to a hair to the right.
    second = _decide(FREE, [-1.0, -0.01], [1.0, 0.0], first.state)
    assert second.branch == Branch.TURN and second.command[1] > 0.0
    # A new turn, from driving, picks its side afresh.
    fresh = _decide(FREE, [-1.0, -0.01], [1.0, 0.0])
    assert fresh.command[1] < 0.0


def test_unsafe_f_theta_command_falls_back_to_tracking_the_path():
    # A wall along the left side, 0.35 m off: f_theta's sharp left turn hits it at any
    # speed; following the path straight ahead does not.
    wall_left = np.stack([np.linspace(-0.5, 2.0, 60), np.full(60, 0.35)], axis=1)
    decision = _decide(wall_left, [1.5, 0.0], [1.0, 2.0], tracking_goal_B=np.array([0.5, 0.0]))
    assert decision.branch == Branch.PATH_TRACKING and decision.state.mode == Mode.DRIVE
    np.testing.assert_allclose(decision.command, [0.5, 0.0])
    # Without a tracking goal the robot has to recover instead.
    decision = _decide(wall_left, [1.5, 0.0], [1.0, 2.0])
    assert decision.branch in (Branch.BACK_UP, Branch.TURN, Branch.ARC_TURN)


def test_a_standstill_from_f_theta_hands_over_to_path_tracking():
    # (0, 0) stands still and is replaced by tracking the path; turning in place is not
    # standing still, so f_theta's command is kept.
    for proposal, branch, command in (
        ([0.0, 0.0], Branch.PATH_TRACKING, [0.5, 0.0]),
        ([0.0, 1.0], Branch.NETWORK, [0.0, 1.0]),
    ):
        decision = _decide(
            np.zeros((0, 2)), [1.5, 0.0], proposal, tracking_goal_B=np.array([0.5, 0.0])
        )
        assert decision.branch == branch
        np.testing.assert_allclose(decision.command, command)


# --------------------------------------------------------------------------- presets


def test_network_preset_sends_f_theta_whatever_it_sees():
    network = DEPLOYMENT_PRESETS["network"]
    decision = _decide(_wall_scan(0.2), [-1.0, 0.0], [2.0, 0.5], config=network)
    assert decision.branch == Branch.NETWORK
    np.testing.assert_allclose(decision.command, [2.0, 0.5])


def test_authors_preset_recovers_one_step_at_a_time():
    authors = DEPLOYMENT_PRESETS["authors"]
    assert authors.horizon == 0.2 and authors.backup_speed == -0.2
    # 0.5 m past the bumper a 2 m/s command is safe over 0.2 s (not over full's 0.5 s).
    points = scan_points_body(_wall_scan(0.75))
    assert command_is_safe(np.array([2.0, 0.0]), np.array([2.0, 0.0]), points, authors)
    assert not command_is_safe(np.array([2.0, 0.0]), np.array([2.0, 0.0]), points)
    # Unsafe: no slowing down, turn in place, and f_theta is asked again next step.
    decision = _decide(_wall_scan(0.3), [2.0, 0.5], [2.0, 0.0], config=authors)
    assert decision.branch == Branch.TURN and decision.state.mode == Mode.DRIVE
    # Turning unsafe too (the wall 1 mm past the bumper): back up, one step.
    decision = _decide(_wall_scan(0.2), [2.0, 0.5], [1.0, 0.0], config=authors)
    assert decision.branch == Branch.BACK_UP and decision.state.mode == Mode.DRIVE
    # Turning toward a goal far off the heading lasts until under 10 deg.
    decision = _decide(FREE, [-1.0, 0.5], [1.0, 0.0], config=authors)
    assert decision.branch == Branch.TURN and decision.state.mode == Mode.FACE_GOAL
    decision = _decide(FREE, [1.0, 0.5], [1.0, 0.0], decision.state, config=authors)
    assert decision.branch == Branch.TURN  # 27 deg: still turning
    decision = _decide(FREE, [1.0, 0.1], [1.0, 0.0], decision.state, config=authors)
    assert decision.branch == Branch.NETWORK


def test_deployment_config_files(tmp_path):
    path = tmp_path / "rows.json"
    path.write_text(json.dumps({"tracking_speeds": [0.4], "commit_recoveries": False}))
    config = deployment_config("full", read_deployment_overrides(path))
    assert config.tracking_speeds == (0.4,) and not config.commit_recoveries
    toml = tmp_path / "rows.toml"
    toml.write_text("horizon = 0.3\ngoal_sight_half_width = 0.2\n")
    assert deployment_config("authors", read_deployment_overrides(toml)).horizon == 0.3
    for text, message in (
        ({"horizn": 0.3}, "unknown SafetyConfig field 'horizn'"),
        ({"horizon": "long"}, "'horizon' must be a number"),
        ({"check": 1}, "'check' must be true or false"),
        ({"horizon": -1.0}, "horizon must be > 0"),
    ):
        path.write_text(json.dumps(text))
        with pytest.raises(DeploymentConfigError, match=message):
            deployment_config("full", read_deployment_overrides(path), str(path))
    path.write_text("{not json")
    with pytest.raises(DeploymentConfigError, match="rows.json: not valid"):
        read_deployment_overrides(path)
    with pytest.raises(DeploymentConfigError, match="unknown deployment 'best'"):
        deployment_config("best")


# --------------------------------------------------------------------------- the system


def _fix_inputs(dut, context, scan, state, path):
    dut.GetInputPort("scan").FixValue(context, scan)
    dut.GetInputPort("state").FixValue(context, np.asarray(state, dtype=float))
    dut.GetInputPort("global_path").FixValue(context, path)


def _step(dut, context):
    """Simulate past the next periodic update (at k * 0.04 s); returns the new memory."""
    next_update = math.floor(context.get_time() / 0.04 + 1e-9) * 0.04 + 0.04
    if context.get_time() == 0.0:
        next_update = 0.0
    simulator = Simulator(dut, context)
    simulator.AdvanceTo(next_update + 0.02)
    return dut.memory(context)


def test_system_ports_and_a_safe_forward_command():
    dut = LfLHPlanner(_constant_network(0.5))
    assert dut.GetInputPort("scan").size() == 720
    assert dut.GetInputPort("state").size() == 5
    assert dut.GetOutputPort("command").size() == 2
    assert dut.GetOutputPort("branch").size() == 1
    context = dut.CreateDefaultContext()
    assert dut.GetOutputPort("branch").Eval(context)[0] == Branch.NO_PATH
    _fix_inputs(dut, context, FREE, np.zeros(5), STRAIGHT_PATH)
    memory = _step(dut, context)
    np.testing.assert_allclose(memory.command, np.tanh([0.5, 0.0]) * [2.0, 4.0], rtol=1e-5)
    np.testing.assert_allclose(dut.GetOutputPort("command").Eval(context), memory.command)
    assert dut.GetOutputPort("branch").Eval(context)[0] == Branch.NETWORK
    # A wall just ahead: the safety check overrides f_theta.
    _fix_inputs(dut, context, _wall_scan(0.35), [0, 0, 0, 0.9, 0.0], STRAIGHT_PATH)
    assert _step(dut, context).command[0] <= 0.0
    assert dut.memory(context).deployment.mode == Mode.BACK_UP  # committed to
    # The goal behind the robot: turn in place toward it.
    context = dut.CreateDefaultContext()
    _fix_inputs(dut, context, FREE, np.zeros(5), -STRAIGHT_PATH + [0.0, 0.1])
    memory = _step(dut, context)
    assert memory.command[0] == 0.0 and memory.command[1] > 0.0
    assert memory.deployment.mode == Mode.FACE_GOAL and memory.branch == Branch.TURN


def test_costmap_cells_behind_the_lidar_stop_a_back_up():
    dut = LfLHPlanner(_constant_network(0.5))  # f_theta drives ahead
    context = dut.CreateDefaultContext()
    # Boxed in by a wall 0.25 m ahead, the goal straight ahead: the only way out is back.
    _fix_inputs(dut, context, _wall_scan(0.25), np.zeros(5), STRAIGHT_PATH)
    memory = _step(dut, context)
    assert memory.command[0] < 0.0 and memory.deployment.mode == Mode.BACK_UP
    # A cylinder 0.35 m behind the centre, out of the LiDAR's sight but in the costmap.
    costmap = OccupancyGrid()
    costmap.mark_occupied(np.array([[-0.35, 0.0]]))
    dut.GetInputPort("costmap").FixValue(context, costmap)
    memory = _step(dut, context)
    np.testing.assert_array_equal(memory.command, [0.0, 0.0])
    assert memory.branch == Branch.STOP
    # The same cell ahead of the robot is the scan's business: the costmap adds nothing.
    ahead = OccupancyGrid()
    ahead.mark_occupied(np.array([[1.0, 0.0]]))
    dut.GetInputPort("costmap").FixValue(context, ahead)
    assert _step(dut, context).command[0] < 0.0


def _square_of_walls(half_size: float) -> np.ndarray:
    """Points on a square of walls ``half_size`` (m) from B on every side."""
    side = np.linspace(-half_size, half_size, 81)
    edge = np.full_like(side, half_size)
    return np.vstack(
        [np.column_stack(p) for p in ((edge, side), (-edge, side), (side, edge), (side, -edge))]
    )


def test_points_inside_the_footprint_now_are_margin_or_map_artefacts():
    ahead = np.array([[0.24, 0.0]])  # in the planning box's 2.5 cm margin ahead
    # Checked against the true box: driving on hits it within 1.1 cm, backing up is free.
    assert not command_is_safe(np.array([0.5, 0.0]), np.zeros(2), ahead)
    assert command_is_safe(np.array([-0.2, 0.0]), np.zeros(2), ahead)
    # Inside the true box too: not an obstacle the robot can meet (it would be touching
    # it already), e.g. a costmap cell centre half a cell off a cylinder's surface.
    artefact = np.array([[0.1, 0.05]])
    assert command_is_safe(np.array([0.5, 0.0]), np.zeros(2), artefact)


def test_a_recorded_wedge_is_freed_by_checking_margin_points_against_the_true_box():
    # Recorded on tuning world 4 (shipped jackal-2.0) before points in the footprint's
    # margin were told apart: braked to rest 2 cm from a cylinder, costmap cells at the
    # planning box's rear corner, the robot stood still for the rest of the run.
    recorded = np.load(Path(__file__).parent / "data" / "wedge_tuning_world_4.npz")
    points = recorded["obstacle_points_B"].astype(float)
    inside = points_inside(points, JACKAL.footprint)
    assert inside.any()
    # f_theta stands still (its command in the recording was unsafe at every speed).
    decision = _decide(points, recorded["goal_B"], [0.0, 0.0], X_WB=recorded["X_WB"])
    assert decision.branch == Branch.TURN
    np.testing.assert_allclose(decision.command, [0.0, -1.5])  # toward the goal, right
    stuck = _decide(points[~inside], recorded["goal_B"], [0.0, 0.0], X_WB=recorded["X_WB"])
    assert stuck.branch != Branch.STOP  # the margin points were what held it


def test_a_robot_boxed_in_its_planning_margin_escapes_with_its_true_footprint():
    # Walls 0.32 m away on every side: outside both boxes, but the planning box's corners
    # (0.333 m from B) sweep into them when it turns, the true box's (0.309 m) do not.
    walls = _square_of_walls(0.32)
    decision = _decide(walls, [1.0, 0.5], [0.0, 0.0])
    assert decision.branch == Branch.ESCAPE
    np.testing.assert_allclose(decision.command, [0.0, 1.5])
    assert decision.state.mode == Mode.FACE_GOAL
    no_escape = SafetyConfig(escape_with_collision_footprint=False)
    assert _decide(walls, [1.0, 0.5], [0.0, 0.0], config=no_escape).branch == Branch.STOP
