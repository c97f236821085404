"""Ego-Planner's replan on a synthetic voxel map, and its FSM's emergency stop."""

import dataclasses

import numpy as np
import pytest

from lflh_drake.navigation.ego_local_planner import (
    EgoLocalPlanner,
    EgoLocalPlannerConfig,
    LocalPlan,
    feasibility_ratio,
    first_collision,
    fit_pinned_bspline,
    local_target,
    quintic,
    stopping_control_points,
    transfer_time,
)
from lflh_drake.navigation.ego_replan import EgoReplanFsm, PlannerMode
from lflh_drake.navigation.voxel_map import VoxelMap

CONFIG = EgoLocalPlannerConfig()
PILLAR_RADIUS = 0.3
# A wall of pillars across x = 3 m, 1.6 m apart: 1.0 m gaps between the surfaces.
PILLARS_Y = np.arange(-4.2, 4.3, 1.6)


@pytest.fixture(scope="module")
def planner() -> EgoLocalPlanner:
    return EgoLocalPlanner(CONFIG)


def pillar_points(x: float, y: float, radius: float) -> np.ndarray:
    grid = np.mgrid[-radius:radius:0.05, -radius:radius:0.05, 0.0:2.9:0.05].reshape(3, -1).T
    grid = grid[np.hypot(grid[:, 0], grid[:, 1]) < radius]
    return grid + [x, y, 0.0]


@pytest.fixture(scope="module")
def pillar_wall() -> VoxelMap:
    voxel_map = VoxelMap(CONFIG.voxel_map, center=(3.0, 0.0))
    for y in PILLARS_Y:
        voxel_map.mark_occupied(pillar_points(3.0, y, PILLAR_RADIUS))
    return voxel_map


def surface_distance(points: np.ndarray) -> np.ndarray:
    """Distance (m) of points (T, 3) to the nearest pillar surface."""
    offsets = np.hypot(points[:, None, 0] - 3.0, points[:, None, 1] - PILLARS_Y[None, :])
    return offsets.min(axis=1) - PILLAR_RADIUS


def assert_within_limits(plan, config=CONFIG):
    slack = 1.0 + config.feasibility_tolerance
    velocity = np.diff(plan.control_points, axis=0) / plan.knot_span
    acceleration = np.diff(plan.control_points, n=2, axis=0) / plan.knot_span**2
    assert np.abs(velocity).max() <= config.max_velocity * slack + 1e-4
    assert np.abs(acceleration).max() <= config.max_acceleration * slack + 1e-4
    # The curve lies in the control points' hull: sampled, per axis, too.
    times = np.linspace(plan.start_time, plan.end_time, 300)
    assert np.abs(plan.sample(times, 1)).max() <= config.max_velocity * slack + 1e-4
    assert np.abs(plan.sample(times, 2)).max() <= config.max_acceleration * slack + 1e-4


# -- pieces ------------------------------------------------------------------------------


def test_quintic_meets_both_states():
    rng = np.random.default_rng(0)
    start, end = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    duration, h = 2.5, 1e-4
    times = np.array([0.0, h, 2 * h, duration - 2 * h, duration - h, duration])
    p = quintic(start, end, duration, times)
    for (p0, p1, p2), state in ((p[:3], start), (p[-3:][::-1], end)):
        sign = 1.0 if state is start else -1.0
        np.testing.assert_allclose(p0, state[0], atol=1e-12)
        np.testing.assert_allclose(sign * (-3 * p0 + 4 * p1 - p2) / (2 * h), state[1], atol=1e-6)
        np.testing.assert_allclose((p0 - 2 * p1 + p2) / h**2, state[2], atol=1e-3)


def test_fit_pinned_bspline_meets_both_states_and_fits_a_line_exactly():
    ts = 0.24
    line = np.linspace([0.0, 0.0, 1.0], [3.6, 1.2, 1.0], 10)
    velocity = (line[1] - line[0]) / ts
    start = np.stack([line[0], velocity, np.zeros(3)])
    end = np.stack([line[-1], velocity, np.zeros(3)])
    control = fit_pinned_bspline(line, ts, start, end)
    assert control.shape == (12, 3)
    knots = (control[:-2] + 4 * control[1:-1] + control[2:]) / 6
    np.testing.assert_allclose(knots, line, atol=1e-12)  # a line is a spline: exact fit
    # Pins: p, v, a at both ends.
    np.testing.assert_allclose((control[2] - control[0]) / (2 * ts), velocity, atol=1e-12)
    np.testing.assert_allclose((control[-1] - control[-3]) / (2 * ts), velocity, atol=1e-12)


def test_local_target_by_hand():
    start, goal = np.array([0.0, 0.0, 1.0]), np.array([20.0, 0.0, 1.0])
    target, velocity = local_target(start, start, goal, CONFIG)
    np.testing.assert_allclose(target, [7.5, 0.0, 1.0])
    np.testing.assert_allclose(velocity, [2.0, 0.0, 0.0])
    # 3 m off the path at x = 4: the horizon point is sqrt(7.5^2 - 9) further along.
    target, _ = local_target([4.0, 3.0, 1.0], start, goal, CONFIG)
    np.testing.assert_allclose(target, [4.0 + np.sqrt(7.5**2 - 9.0), 0.0, 1.0])
    # Within the horizon of the goal: the goal, at rest (it is within braking distance).
    target, velocity = local_target([15.0, 0.0, 1.0], start, goal, CONFIG)
    np.testing.assert_allclose(target, goal)
    np.testing.assert_array_equal(velocity, np.zeros(3))
    # 1.5 m short of the goal the local target flies on (braking distance 0.67 m).
    _, velocity = local_target([11.0, 0.0, 1.0], start, [20.0, 0.0, 1.0], CONFIG)
    assert velocity[0] == 2.0 and CONFIG.braking_distance == pytest.approx(2.0 / 3.0)


def test_knot_span_and_transfer_time_are_ego_planners():
    assert CONFIG.knot_span == pytest.approx(0.24)
    # 7.5 m from rest at 2 m/s, 3 m/s^2: (7.5 - 4/3) / 2 + 4/3 s.
    assert transfer_time(7.5, CONFIG) == pytest.approx((7.5 - 4 / 3) / 2 + 4 / 3)
    assert transfer_time(0.75, CONFIG) == pytest.approx(0.5)


def test_feasibility_ratio_by_hand():
    ts = 0.2
    control = np.zeros((8, 3))
    control[:, 0] = np.arange(8) * 0.3  # 1.5 m/s: feasible
    assert feasibility_ratio(control, ts, CONFIG) == 1.0
    control[:, 0] = np.arange(8) * 0.5  # 2.5 m/s on x
    assert feasibility_ratio(control, ts, CONFIG) == pytest.approx(2.5 / 2.0)
    control[:, 0] = 0.0
    # A bump on y: velocity 0.48 / 0.2 = 2.4 m/s, acceleration -2 0.48 / 0.2^2 = -24 m/s^2;
    # sqrt(24 / 3) beats 2.4 / 2.
    control[4, 1] = 0.48
    assert feasibility_ratio(control, ts, CONFIG) == pytest.approx(np.sqrt(8.0))
    control[4, 1] = 0.2**2 * 3.0 * 1.04 / 2  # 4 % over a_max: within the 5 % tolerance
    assert feasibility_ratio(control, ts, CONFIG) == 1.0


def test_feasibility_ratio_on_the_speed_by_hand():
    speed = dataclasses.replace(CONFIG, feasibility_norm="speed")
    ts = 0.2
    control = np.zeros((8, 3))
    control[:, 0] = control[:, 1] = np.arange(8) * 0.3  # 1.5 m/s on x and y: 2.12 m/s
    assert feasibility_ratio(control, ts, CONFIG) == 1.0
    assert feasibility_ratio(control, ts, speed) == pytest.approx(1.5 * np.sqrt(2.0) / 2.0)
    control[:, 1] = 0.0  # 1.5 m/s
    assert feasibility_ratio(control, ts, speed) == 1.0
    with pytest.raises(ValueError, match="feasibility_norm"):
        dataclasses.replace(CONFIG, feasibility_norm="sum")


def test_first_collision_lets_a_curve_leave_the_inflation_but_not_enter_an_obstacle():
    voxel_map = VoxelMap(CONFIG.voxel_map, center=(0.0, 0.0))
    voxel_map.mark_occupied([[0.05, 0.05, 1.05]])  # voxel x, y in [0, 0.1), z in [1.0, 1.1)
    times = np.arange(101) * 0.01
    escape = CONFIG.escape_time  # 0.5 s; the inflation (one voxel) covers x in [-0.1, 0.2)

    def along_x(x):
        return np.column_stack([x, np.full(len(x), 0.05), np.full(len(x), 1.05)])

    # From inside the inflation straight out: no collision.
    leaving = along_x(0.155 + times)
    assert voxel_map.is_occupied(leaving[:1])[0]
    assert first_collision(voxel_map, leaving, times, escape) is None
    # Out and back in later: back in the inflation below x = 0.2 m.
    back = along_x(np.concatenate([0.155 + times[:60], 0.155 + times[59::-1]]))
    back_times = np.arange(len(back)) * 0.01
    assert first_collision(voxel_map, back, back_times, escape) == pytest.approx(1.15)
    # Staying in the inflation longer than escape_time: a collision when it runs out.
    staying = along_x(np.full(101, 0.155))
    assert first_collision(voxel_map, staying, times, escape) == pytest.approx(0.51)
    # Into the obstacle itself (x < 0.1 m), even before leaving the inflation.
    through = along_x(0.155 - times)
    assert first_collision(voxel_map, through, times, escape) == pytest.approx(0.06)
    # From free space: the first inflated sample.
    toward = along_x(1.005 - times)
    assert first_collision(voxel_map, toward, times, escape) == pytest.approx(0.81)


def test_stopping_trajectory_brakes_to_rest_at_the_stopping_point():
    position, velocity = np.array([1.0, 2.0, 1.0]), np.array([1.2, -1.6, 0.0])  # 2 m/s
    control = stopping_control_points(position, velocity, CONFIG)
    plan = LocalPlan(control, 0.1, 5.0, True, "stop")
    np.testing.assert_allclose(plan.state(5.0)[:2], [position, velocity], atol=1e-12)
    stop = position + velocity * (2.0 / 3.0) / 2.0  # v |v| / (2 a_max)
    np.testing.assert_allclose(plan.sample([plan.end_time])[0], stop, atol=1e-12)
    np.testing.assert_allclose(plan.state(plan.end_time)[1:], 0.0, atol=1e-9)
    times = np.linspace(5.0, plan.end_time, 200)
    along = plan.sample(times, 1) @ (velocity / 2.0)
    # Brakes without speeding up or backing off by more than the fit's ripple (mm/s).
    assert np.linalg.norm(plan.sample(times, 1), axis=1).max() <= 2.0 + 1e-9
    assert along.min() > -0.01
    assert ((plan.sample(times) - position) @ (velocity / 2.0)).max() < 2.0 / 3.0 + 0.01


# -- replans -----------------------------------------------------------------------------


def test_plan_from_rest_through_a_wall_of_pillars(planner, pillar_wall):
    # The straight line to the goal runs into the pillar at y = 0.6.
    start = np.array([[0.0, 0.6, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    target, velocity = local_target(start[0], start[0], [12.0, 0.6, 1.0], CONFIG)
    plan = planner.plan(pillar_wall, start, target, velocity, time=2.0)
    assert plan.success and plan.reason == "ok"
    assert plan.stats.astar_calls >= 1 and plan.stats.solves >= 1
    np.testing.assert_allclose(plan.state(2.0), start, atol=1e-9)
    np.testing.assert_allclose(
        plan.state(plan.end_time), [target, velocity, np.zeros(3)], atol=1e-9
    )
    points = plan.sample(np.linspace(plan.start_time, plan.end_time, 600))
    assert not pillar_wall.is_occupied(points).any()
    # Pushed to about the 0.5 m clearance (the middle of a 1.0 m gap is 0.5 m from both).
    assert surface_distance(points).min() > 0.35
    assert_within_limits(plan)


def test_time_reallocation_restores_the_limits(planner, pillar_wall):
    # Flying away from the target at full speed: the initial fit needs far more than
    # a_max to turn around, so the knots are stretched until the plan is feasible.
    start = np.array([[1.0, 1.4, 1.0], [-2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    target = np.array([6.0, 1.4, 1.0])
    plan = planner.plan(pillar_wall, start, target, np.zeros(3), time=0.0)
    assert plan.success
    assert plan.stats.reallocations >= 1 and plan.knot_span > CONFIG.knot_span
    np.testing.assert_allclose(plan.state(0.0), start, atol=1e-9)
    assert_within_limits(plan)
    points = plan.sample(np.linspace(plan.start_time, plan.end_time, 600))
    assert not pillar_wall.is_occupied(points).any()


def hollow_box(center: np.ndarray, half: float, thickness: float = 0.2) -> np.ndarray:
    grid = np.mgrid[-half:half:0.05, -half:half:0.05, -half:half:0.05].reshape(3, -1).T
    grid = grid[np.abs(grid).max(axis=1) > half - thickness]
    return grid + center


def test_a_plan_into_an_enclosed_target_fails_without_raising(planner):
    voxel_map = VoxelMap(CONFIG.voxel_map, center=(0.0, 0.0))
    # Its wall within the checked first two thirds (Ego-Planner does not check the rest).
    target = np.array([4.0, 0.0, 1.2])
    voxel_map.mark_occupied(hollow_box(target, 1.5))
    start = np.array([[0.0, 0.0, 1.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    plan = planner.plan(voxel_map, start, target, np.zeros(3), time=0.0)
    assert not plan.success and plan.reason in ("collides", "end in an obstacle")
    assert plan.stats.astar_failures >= 1
    assert np.all(np.isfinite(plan.control_points))


def test_a_solver_breakdown_is_a_failed_plan(planner, pillar_wall, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("casadi says no\nsecond line")

    monkeypatch.setattr(planner._solver, "solve", broken)
    start = np.array([[0.0, 0.6, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    plan = planner.plan(pillar_wall, start, [7.5, 0.6, 1.0], np.zeros(3), time=0.0)
    assert not plan.success and plan.reason == "solver error: casadi says no"


# -- the FSM -----------------------------------------------------------------------------


def box_points(low, high) -> np.ndarray:
    return (
        np.mgrid[low[0] : high[0] : 0.05, low[1] : high[1] : 0.05, low[2] : high[2] : 0.05]
        .reshape(3, -1)
        .T
    )


def test_out_of_a_cup_the_fsm_follows_the_astar_path():
    # At rest in a cup open behind and above, its wall 0.8 m ahead, the target beyond;
    # a body-sized inflation (0.25 m) leaves little room in it.
    config = dataclasses.replace(
        CONFIG, voxel_map=dataclasses.replace(CONFIG.voxel_map, inflation=0.25)
    )
    planner = EgoLocalPlanner(config)
    voxel_map = VoxelMap(config.voxel_map, center=(0.0, 0.0))
    for low, high in (
        ((0.9, -1.0, 0.0), (1.0, 1.0, 1.8)),
        ((-0.5, -1.0, 0.0), (1.0, -0.9, 1.8)),
        ((-0.5, 0.9, 0.0), (1.0, 1.0, 1.8)),
    ):
        voxel_map.mark_occupied(box_points(low, high))
    position, goal = np.array([0.1, 0.0, 1.2]), np.array([4.0, 0.0, 1.2])
    fsm = EgoReplanFsm.create(planner, position)
    fsm.map = voxel_map
    fsm.set_goal(goal, position)
    fsm.replan(0.0, position, np.zeros(3))
    # Ego-Planner's tries (a quintic, two random detours) fail; the A* path's does not.
    assert fsm.mode == PlannerMode.FLYING and (fsm.num_replans, fsm.num_failures) == (4, 3)
    plan = fsm.trajectory
    samples = plan.sample(np.linspace(plan.start_time, plan.end_time, 500))
    assert not voxel_map.is_occupied(samples).any()
    np.testing.assert_allclose(samples[-1], goal, atol=1e-9)
    assert samples[:, 2].max() > 1.8  # over the wall
