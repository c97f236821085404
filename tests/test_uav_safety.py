"""The quadrotor LfLH deployment's check and recoveries (lflh_drake/uav/safety.py)."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from lflh_drake.depth_rendering import camera_pose, depth_to_points, render_depth
from lflh_drake.geometry3d import Obstacles3D
from lflh_drake.navigation.ego_local_planner import LocalPlan
from lflh_drake.robots import QUADROTOR, DepthCameraConfig
from lflh_drake.uav.safety import (
    FLIGHT_DEPLOYMENT_PRESETS,
    DepthView,
    FlightBranch,
    FlightDeploymentState,
    FlightMode,
    FlightSafetyConfig,
    arc_plan,
    body_clearance,
    braking_plan,
    clearances,
    decide_flight,
    first_collision_time,
    flight_deployment,
    goal_side,
    in_view,
    plan_collision_time,
    remember,
    vertical_plan,
)

CAMERA = DepthCameraConfig.preset("160x120")
RADIUS = QUADROTOR.collision_radius
HEIGHT = 1.5


def _line_plan(start, velocity, time=0.0, duration=2.5, knot_span=0.1):
    """A constant-velocity B-spline: control point k at start + velocity (k - 1) dt."""
    count = round(duration / knot_span) + 3
    control = np.asarray(start) + np.outer(np.arange(count) - 1.0, velocity) * knot_span
    return LocalPlan(control, knot_span, time, True, "network")


def _view(obstacles, position=(0.0, 0.0, HEIGHT), yaw=0.0):
    X_WC = camera_pose(RigidTransform(RollPitchYaw(0.0, 0.0, yaw), np.array(position)), CAMERA)
    return DepthView(render_depth(X_WC, CAMERA, obstacles), CAMERA, X_WC)


def _pillar(x, y, radius=0.3):
    return Obstacles3D(
        cylinders=np.array([[x, y, radius, 0.0, 3.0]]),
        capsules=np.zeros((0, 7)),
        ellipsoids=np.zeros((0, 6)),
        ground_z=0.0,
    )


def test_first_collision_time_by_hand():
    times = np.array([0.0, 0.5, 1.0, 1.5])
    positions = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0], [3.0, 0.0, 1.0]])
    # A point 0.29 m from the third sample, 0.71 m from the second: radius 0.3 hits at 1.0 s.
    points = np.array([[2.0], [0.29], [1.0]])
    assert first_collision_time(times, positions, points, 0.3) == 1.0
    assert first_collision_time(times, positions, points, 0.28) == math.inf
    assert first_collision_time(times, positions, np.zeros((3, 0)), 0.3) == math.inf
    # The spheres reach from z = 0.72 to 1.28 m: a ground or a ceiling inside that hits.
    assert first_collision_time(times, positions, points, 0.28, (0.71, 1.29)) == math.inf
    assert first_collision_time(times, positions, points, 0.28, (0.73, None)) == 0.0
    assert first_collision_time(times, positions, points, 0.28, (None, 1.27)) == 0.0


def test_in_view_by_hand():
    X_WC = camera_pose(RigidTransform(np.array([0.0, 0.0, HEIGHT])), CAMERA).GetAsMatrix4()
    horizontal, _ = CAMERA.field_of_view  # ~ 79 deg for this camera
    inside, outside = 0.9 * horizontal / 2.0, 1.1 * horizontal / 2.0
    positions = np.array(
        [
            [2.0, 0.0, HEIGHT],  # straight ahead
            [-1.0, 0.0, HEIGHT],  # behind
            [CAMERA.range_max + 0.1, 0.0, HEIGHT],  # beyond the range
            [2.0 * math.cos(inside), 2.0 * math.sin(inside), HEIGHT],  # left, in view
            [2.0 * math.cos(outside), -2.0 * math.sin(outside), HEIGHT],  # right, outside
        ]
    )
    assert in_view(positions, X_WC, CAMERA).tolist() == [True, False, False, True, False]


def test_braking_plan_stops_at_v_squared_over_2a():
    p0, v0, a = np.array([1.0, 2.0, HEIGHT]), np.array([1.2, -1.6, 0.0]), 3.0  # |v| = 2
    plan = braking_plan(p0, v0, 5.0, a)
    np.testing.assert_allclose(plan.state(5.0), [p0, v0, -a * v0 / 2.0], atol=1e-12)
    stop = p0 + v0 / 2.0 * (4.0 / (2.0 * a))
    np.testing.assert_allclose(plan.sample([plan.end_time, plan.end_time + 1.0]), [stop, stop])
    assert plan.end_time - 5.0 >= 2.0 / a  # it does not stop sooner than it can
    # Straight: every sample on the line through p0 along v0, never past the stop.
    samples = plan.sample(np.linspace(5.0, plan.end_time, 50))
    along = (samples - p0) @ v0 / 2.0
    np.testing.assert_allclose(samples, p0 + np.outer(along, v0 / 2.0), atol=1e-12)
    assert along.max() <= 4.0 / (2.0 * a) + 1e-9


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_arc_plan_turns_by_its_angle_from_rest_to_rest(sign):
    config = FlightSafetyConfig()
    p0, heading = np.array([0.0, 0.0, HEIGHT]), 0.5
    plan = arc_plan(p0, heading, sign, 2.0, config)
    r, angle = config.arc_radius, config.arc_angle
    # In the frame of the heading: (r sin(angle), sign r (1 - cos(angle))).
    forward = np.array([math.cos(heading), math.sin(heading), 0.0])
    left = np.array([-math.sin(heading), math.cos(heading), 0.0])
    end = p0 + r * math.sin(angle) * forward + sign * r * (1.0 - math.cos(angle)) * left
    np.testing.assert_allclose(plan.sample([plan.end_time])[0], end, atol=1e-12)
    np.testing.assert_allclose(plan.state(2.0), [p0, np.zeros(3), np.zeros(3)], atol=1e-12)
    np.testing.assert_allclose(plan.sample([plan.end_time], 1), 0.0, atol=1e-12)
    times = np.linspace(2.0, plan.end_time, 200)
    samples = plan.sample(times)
    np.testing.assert_allclose(samples[:, 2], HEIGHT)  # level
    np.testing.assert_allclose(
        np.linalg.norm(samples - (p0 + sign * r * left), axis=1), r, atol=5e-3
    )
    speeds = np.linalg.norm(plan.sample(times, 1), axis=1)
    assert 0.9 * config.arc_speed < speeds.max() <= config.arc_speed * 1.01


def test_goal_side():
    assert goal_side([0, 0, 0], 0.0, [5, 1, 0]) == 1.0
    assert goal_side([0, 0, 0], 0.0, [5, -1, 0]) == -1.0
    assert goal_side([0, 0, 0], math.pi / 2, [1, 5, 0]) == -1.0


def test_the_check_stops_a_plan_into_a_pillar():
    """A pillar 2 m ahead: the straight 2 m/s plan into it hits it in under 1 s (its
    surface, less the body, is 1.5 m away: 0.75 s); it brakes to rest before the pillar.
    A plan passing 1.2 m to its side flies."""
    view = _view(_pillar(2.0, 0.0))
    assert view.points_W.shape[1] > 100
    into = _line_plan([0.0, 0.0, HEIGHT], [2.0, 0.0, 0.0])
    config = FlightSafetyConfig()
    radius = RADIUS + config.margin
    collision = plan_collision_time(into, 0.0, view, radius, config)
    assert collision == pytest.approx((2.0 - 0.3 - radius) / 2.0, abs=0.03)
    decision = decide_flight(
        FlightDeploymentState(),
        0.0,
        np.array([0.0, 0.0, HEIGHT]),
        np.array([2.0, 0.0, 0.0]),
        0.0,
        np.array([20.0, 0.0, HEIGHT]),
        view,
        lambda: into,
        RADIUS,
        QUADROTOR.max_acceleration,
        config,
    )
    assert decision.branch == FlightBranch.STOP and decision.state.mode == FlightMode.STOPPING
    assert decision.collision_time == pytest.approx(collision)
    stop = decision.plan.sample([decision.plan.end_time])[0]
    assert stop[0] == pytest.approx(4.0 / (2.0 * QUADROTOR.max_acceleration))
    assert stop[0] + RADIUS < 2.0 - 0.3
    past = _line_plan([0.0, 0.0, HEIGHT], [2.0, 0.0, 0.0])
    beside_view = _view(_pillar(2.0, 1.2))
    assert plan_collision_time(past, 0.0, beside_view, radius, config) == math.inf
    # Beyond the 1 s horizon the same pillar does not stop the plan (4 m ahead: 1.6 s).
    assert plan_collision_time(into, 0.0, _view(_pillar(4.0, 0.0)), radius, config) == math.inf


def _decide(previous, velocity, proposal, view, time=1.0, config=FlightSafetyConfig()):  # noqa: B008
    return decide_flight(
        previous,
        time,
        np.array([0.0, 0.0, HEIGHT]),
        np.asarray(velocity, dtype=float),
        0.0,
        np.array([10.0, 5.0, HEIGHT]),  # to the left
        view,
        lambda: proposal,
        RADIUS,
        QUADROTOR.max_acceleration,
        config,
    )


def test_stop_then_turn_toward_the_goal_then_fly_when_clear():
    blocked = _view(_pillar(1.2, 0.0))
    into = _line_plan([0.0, 0.0, HEIGHT], [2.0, 0.0, 0.0], time=1.0)
    braking = braking_plan([0.0, 0.0, HEIGHT], [1.0, 0.0, 0.0], 0.9, 3.0)
    stopping = FlightDeploymentState(FlightMode.STOPPING, 1.0, braking)
    # Still moving: the same braking plan goes on.
    decision = _decide(stopping, [0.5, 0.0, 0.0], into, blocked)
    assert decision.branch == FlightBranch.STOP and decision.plan is braking
    # At rest: an arc to the goal's side (left), clear of the pillar.
    decision = _decide(stopping, [0.02, 0.0, 0.0], into, blocked)
    assert decision.branch == FlightBranch.TURN and decision.state.mode == FlightMode.TURNING
    config = FlightSafetyConfig()
    left = config.arc_radius * (1.0 - math.cos(config.arc_angle))
    assert decision.plan.sample([decision.plan.end_time])[0][1] == pytest.approx(left)
    # While the arc lasts it is kept; once f_theta's plan is clear, it flies.
    turning = decision.state
    assert _decide(turning, [0.3, 0.1, 0.0], into, blocked, time=1.3).plan is decision.plan
    clear = _line_plan([0.0, 0.0, HEIGHT], [0.0, 0.0, 0.0], time=1.3)
    flown = _decide(turning, [0.3, 0.1, 0.0], clear, blocked, time=1.3)
    assert flown.branch == FlightBranch.NETWORK and flown.plan is clear
    assert flown.state == FlightDeploymentState()


def test_no_clear_arc_backs_off_and_no_check_flies_as_is():
    # Pillars close on both sides ahead: neither arc is clear.
    walls = Obstacles3D(
        cylinders=np.array([[0.45, 0.35, 0.15, 0.0, 3.0], [0.45, -0.35, 0.15, 0.0, 3.0]]),
        capsules=np.zeros((0, 7)),
        ellipsoids=np.zeros((0, 6)),
        ground_z=0.0,
    )
    view = _view(walls)
    into = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.0, 0.0], time=1.0)
    at_rest = FlightDeploymentState(FlightMode.STOPPING, 1.0, None)
    decision = _decide(at_rest, [0.0, 0.0, 0.0], into, view)
    assert decision.branch == FlightBranch.BACK
    assert decision.plan.sample([decision.plan.end_time])[0][0] < -0.1  # behind
    unchecked = _decide(
        at_rest, [0.0, 0.0, 0.0], into, view, config=FlightSafetyConfig(check=False)
    )
    assert unchecked.branch == FlightBranch.NETWORK and unchecked.plan is into
    assert math.isnan(unchecked.collision_time)


def test_a_plan_out_of_view_is_not_clear():
    """Open space, but a plan sideways leaves what the camera shows."""
    view = _view(Obstacles3D.empty(ground_z=0.0))
    config = FlightSafetyConfig()
    sideways = _line_plan([0.0, 0.0, HEIGHT], [0.0, 1.0, 0.0])
    ahead = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.0, 0.0])
    assert plan_collision_time(ahead, 0.0, view, RADIUS, config) == math.inf
    # Refused at the first sample past blind_reach (samples 0.05 m apart at 1 m/s).
    refused = plan_collision_time(sideways, 0.0, view, RADIUS, config)
    assert config.blind_reach < refused <= config.blind_reach + 0.06
    unseen_ok = FlightSafetyConfig(require_seen=False)
    assert plan_collision_time(sideways, 0.0, view, RADIUS, unseen_ok) == math.inf


def test_view_points_are_the_image_points_within_reach():
    view = _view(_pillar(2.0, 0.0))
    every = depth_to_points(view.depth, CAMERA, view.X_WC)
    np.testing.assert_allclose(view.points_W, every, atol=1e-9)
    near = _view(_pillar(2.0, 0.0)).points_within(2.0)
    depth = view.depth[view.depth > 0.0]
    assert near.shape[1] == np.count_nonzero(depth <= 2.0) < every.shape[1]
    np.testing.assert_allclose(near, every[:, depth <= 2.0], atol=1e-9)


def test_memory_keeps_what_left_the_view_near_the_body():
    """A pillar seen ahead, then out of view after a turn: remembered, it still stops a
    plan into it; once the body is far from it, it is forgotten; what is in view now is
    left to the current image."""
    config = FlightSafetyConfig()
    seen = _view(_pillar(1.0, 0.0, radius=0.2))
    memory = remember(np.zeros((3, 0)), seen, [0.0, 0.0, HEIGHT], config)
    assert memory.shape[1] > 10
    assert np.linalg.norm(memory - [[0.0], [0.0], [HEIGHT]], axis=0).max() <= config.memory_reach
    turned = _view(Obstacles3D.empty(ground_z=0.0), yaw=math.pi / 2)  # looking along +y
    assert in_view(memory.T, turned.X_WC, CAMERA).sum() == 0
    kept = remember(memory, turned, [0.0, 0.0, HEIGHT], config)
    np.testing.assert_allclose(kept[:, : memory.shape[1]], memory)
    # Sliding sideways along -x toward the pillar (behind the camera now): refused.
    toward = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.0, 0.0])
    no_seen = FlightSafetyConfig(require_seen=False)
    with_memory = DepthView(turned.depth, CAMERA, turned.X_WC, kept)
    assert plan_collision_time(toward, 0.0, with_memory, RADIUS, no_seen) < 1.0
    assert plan_collision_time(toward, 0.0, turned, RADIUS, no_seen) == math.inf
    # In view again, the remembered points give way to the current image.
    again = DepthView(seen.depth, CAMERA, seen.X_WC, kept)
    assert again.remembered.shape[1] == 0
    # Far away, forgotten.
    assert remember(kept, turned, [10.0, 0.0, HEIGHT], config).shape[1] == 0


def test_clearances_by_hand():
    positions = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 2.8]])
    points = np.array([[0.0, 0.1, 1.0], [5.0, 5.0, 5.0]]).T  # 0.1 m from the first
    # The second: 1.0 m from the near point (clipped at 0.3) but 0.1 m under the ceiling.
    got = clearances(positions, points, 0.3, (0.0, 2.9))
    np.testing.assert_allclose(got, [0.1, 0.1])
    np.testing.assert_allclose(clearances(positions, points, 0.05), [0.05, 0.05])


def _inside_the_margin():
    """The body 0.23 m from a pillar's surface ahead: outside its 0.2 m sphere, inside the
    checked 0.25 m (hover drift), looking at the pillar."""
    view = _view(_pillar(0.5, 0.0, radius=0.27))
    radius = RADIUS + FlightSafetyConfig().margin
    clearance = body_clearance([0.0, 0.0, HEIGHT], view, radius, FlightSafetyConfig())
    return view, radius, clearance


def test_body_clearance_is_the_nearest_image_point():
    view, radius, clearance = _inside_the_margin()
    assert 0.23 - 0.005 < clearance < 0.23 + 0.01  # pixel points on the surface
    assert clearance == pytest.approx(
        np.linalg.norm(view.points_W - np.array([[0.0], [0.0], [HEIGHT]]), axis=0).min()
    )


def test_escape_from_inside_the_margin():
    view, radius, clearance = _inside_the_margin()
    away = _line_plan([0.0, 0.0, HEIGHT], [-0.5, 0.0, 0.0])
    closer = _line_plan([0.0, 0.0, HEIGHT], [0.5, 0.0, 0.0])
    hover = _line_plan([0.0, 0.0, HEIGHT], [0.0, 0.0, 0.0])
    # Backing away leaves the view; samples 5 mm (0.01 s) apart.
    blind = FlightSafetyConfig(require_seen=False, max_sample_spacing=0.005)
    # Without the escape nothing is clear: the body is already inside the radius.
    assert plan_collision_time(away, 0.0, view, radius, blind, clearance) == 0.0
    escape = dataclasses.replace(blind, escape_tolerance=0.005)
    assert plan_collision_time(away, 0.0, view, radius, escape, clearance) == math.inf
    # Refused at the first sample 5 mm nearer (at 0.5 m/s: 0.01 s).
    refused = plan_collision_time(closer, 0.0, view, radius, escape, clearance)
    assert 0.01 <= refused <= 0.02 + 1e-9
    # Staying inside the radius is no escape: refused at the horizon's end.
    assert plan_collision_time(hover, 0.0, view, radius, escape, clearance) == pytest.approx(
        escape.horizon
    )
    # A 2 cm tolerance stops at the floor instead: the body's 0.2 m + half the margin.
    loose = dataclasses.replace(blind, escape_tolerance=0.02)
    floored = plan_collision_time(closer, 0.0, view, radius, loose, clearance)
    reach_floor = (clearance - (RADIUS + 0.5 * loose.margin)) / 0.5
    assert reach_floor <= floored <= reach_floor + 0.01 + 1e-9
    # From under the floor (a clearance of 0.21 m given), no nearer than 0.21 m at all,
    # but away is still clear.
    under = plan_collision_time(closer, 0.0, view, radius, loose, 0.21)
    assert (clearance - 0.21) / 0.5 <= under <= (clearance - 0.21) / 0.5 + 0.01 + 1e-9
    assert plan_collision_time(away, 0.0, view, radius, loose, 0.21) == math.inf


def test_inside_the_margin_authors_hold_full_backs_off():
    view, _, _ = _inside_the_margin()
    into = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.0, 0.0], time=1.0)
    at_rest = FlightDeploymentState(FlightMode.STOPPING, 1.0, None)
    authors = _decide(
        at_rest, [0.0, 0.0, 0.0], into, view, config=FLIGHT_DEPLOYMENT_PRESETS["authors"]
    )
    assert authors.branch == FlightBranch.HOLD
    full = _decide(at_rest, [0.0, 0.0, 0.0], into, view, config=FLIGHT_DEPLOYMENT_PRESETS["full"])
    assert full.branch == FlightBranch.BACK
    assert full.plan.sample([full.plan.end_time])[0][0] < -0.1  # away from the pillar


def test_a_clear_detour_is_flown_in_order_and_keeps_driving():
    blocked = _view(_pillar(1.2, -0.2))
    into = _line_plan([0.0, 0.0, HEIGHT], [2.0, 0.0, 0.0], time=1.0)  # 0.2 m off its axis
    second = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.5, 0.0], time=1.0)  # 0.42 m clear
    third = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.3, 0.0], time=1.0)
    asked = []

    def detours(angles):
        asked.append(tuple(angles))
        return [into, second, third]

    config = FlightSafetyConfig(detour_angles=(0.3, -0.3, 0.6))
    driving = FlightDeploymentState()
    position, velocity = np.array([0.0, 0.0, HEIGHT]), np.array([2.0, 0.0, 0.0])
    goal = np.array([10.0, 0.0, HEIGHT])
    args = (blocked, lambda: into, RADIUS, QUADROTOR.max_acceleration, config)
    decision = decide_flight(driving, 1.0, position, velocity, 0.0, goal, *args, detours)
    assert asked == [config.detour_angles]
    assert decision.branch == FlightBranch.DETOUR and decision.plan is second
    assert decision.state == FlightDeploymentState()  # still driving: no recovery
    assert math.isfinite(decision.collision_time)  # f_theta's own plan was refused
    # No detour given: the same step brakes.
    braked = decide_flight(driving, 1.0, position, velocity, 0.0, goal, *args)
    assert braked.branch == FlightBranch.STOP


def test_vertical_plan_by_hand():
    config = FlightSafetyConfig()
    plan = vertical_plan([1.0, 2.0, 1.5], -0.4, 3.0, config)
    end = plan.sample([plan.end_time])[0]
    np.testing.assert_allclose(end, [1.0, 2.0, 1.1], atol=1e-9)
    times = np.linspace(plan.start_time, plan.end_time, 400)
    velocities = np.gradient(plan.sample(times), times, axis=0)
    np.testing.assert_allclose(velocities[[0, -1]], 0.0, atol=0.02)  # from rest to rest
    np.testing.assert_allclose(velocities[:, :2], 0.0, atol=1e-9)  # straight down
    assert np.abs(velocities[:, 2]).max() == pytest.approx(config.vertical_speed, rel=0.05)


def test_boxed_in_climbs_toward_the_goal_then_holds():
    # Pillars close on both sides ahead (no arc) and remembered points behind (no back-off).
    walls = Obstacles3D(
        cylinders=np.array([[0.45, 0.35, 0.15, 0.0, 3.0], [0.45, -0.35, 0.15, 0.0, 3.0]]),
        capsules=np.zeros((0, 7)),
        ellipsoids=np.zeros((0, 6)),
        ground_z=0.0,
    )
    behind = np.array(
        [[-0.3, y, z] for y in (-0.3, -0.15, 0.0, 0.15, 0.3) for z in (1.4, 1.5, 1.6)]
    )
    X_WC = camera_pose(RigidTransform(np.array([0.0, 0.0, HEIGHT])), CAMERA)
    view = DepthView(render_depth(X_WC, CAMERA, walls), CAMERA, X_WC, behind.T)
    into = _line_plan([0.0, 0.0, HEIGHT], [1.0, 0.0, 0.0], time=1.0)
    at_rest = FlightDeploymentState(FlightMode.STOPPING, 1.0, None)
    full = FLIGHT_DEPLOYMENT_PRESETS["full"]
    decision = _decide(at_rest, [0.0, 0.0, 0.0], into, view, config=full)
    # The goal is at the body's height: up first (the ceiling is 1.4 m above).
    assert decision.branch == FlightBranch.VERTICAL
    assert decision.plan.sample([decision.plan.end_time])[0][2] == pytest.approx(
        HEIGHT + full.vertical_step
    )
    # While it lasts the step is kept and counted as VERTICAL.
    kept = _decide(decision.state, [0.0, 0.0, 0.3], into, view, time=1.2, config=full)
    assert kept.branch == FlightBranch.VERTICAL and kept.plan is decision.plan
    # Under a ceiling and over the ground with no room for a step: it holds.
    tight = dataclasses.replace(full, ceiling_height=HEIGHT + 0.3, ground_height=HEIGHT - 0.3)
    assert _decide(at_rest, [0.0, 0.0, 0.0], into, view, config=tight).branch == FlightBranch.HOLD


def test_deployment_presets():
    assert not flight_deployment("network").check
    assert flight_deployment("authors") == FlightSafetyConfig()
    full = flight_deployment("full")
    assert full.detour_angles and full.escape_tolerance and full.vertical_step
    with pytest.raises(ValueError, match="unknown deployment 'bold'; expected one of network"):
        flight_deployment("bold")
    with pytest.raises(ValueError, match="detour_angles"):
        FlightSafetyConfig(detour_angles=(0.0,))
    with pytest.raises(ValueError, match="escape_tolerance must be > 0 or None"):
        FlightSafetyConfig(escape_tolerance=0.0)


def test_deployment_overrides_from_a_mapping_or_a_file(tmp_path):
    got = flight_deployment("full", {"blind_reach": 0.3, "check_stride": 1, "vertical_step": None})
    assert got.blind_reach == 0.3 and got.check_stride == 1 and got.vertical_step is None
    assert got.detour_angles == FLIGHT_DEPLOYMENT_PRESETS["full"].detour_angles
    path = tmp_path / "d.toml"
    path.write_text("detour_angles = [0.5, -0.5]\nescape_tolerance = 0.01\n")
    got = flight_deployment("authors", path)
    assert got.detour_angles == (0.5, -0.5) and got.escape_tolerance == 0.01
    for overrides, message in (
        ({"blind": 0.3}, "unknown FlightSafetyConfig field 'blind'"),
        ({"check_stride": 1.5}, "field 'check_stride' must be an integer"),
        ({"horizon": None}, "field 'horizon' must be a number"),
        ({"horizon": -1.0}, "deployment_config: FlightSafetyConfig.horizon must be > 0"),
    ):
        with pytest.raises(ValueError, match=message):
            flight_deployment("full", overrides)
    path.write_text("not toml [")
    with pytest.raises(ValueError, match="d.toml: not valid .toml"):
        flight_deployment("full", path)
