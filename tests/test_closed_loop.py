"""The closed-loop diagram, its monitors and episodes, with test-only planners."""

import math

import numpy as np
import pytest
from navigation_test_systems import (
    PurePursuitPlanner,
    StandStillPlanner,
    StraightLineGlobalPlanner,
    make_pure_pursuit,
    make_straight_line_global_planner,
    world_set_with_cylinders,
)
from pydrake.systems.framework import EventStatus

from lflh_drake.diagrams.closed_loop_ugv import (
    PAPER_GOAL_TOLERANCE,
    EpisodeSettings,
    build_closed_loop,
    run_episode,
)
from lflh_drake.evaluation import RESULT_COLUMNS
from lflh_drake.footprint import disc_distances
from lflh_drake.metrics import clock_start_time, first_crossing_time
from lflh_drake.navigation_monitors import (
    EpisodeMonitor,
    footprint_clearance,
    goal_reached,
    in_collision,
    timed_out,
)
from lflh_drake.planner.safety import BRANCH_SHARE_COLUMNS
from lflh_drake.robots import JACKAL
from lflh_drake.systems.jackal_plant import JackalPlant
from lflh_drake.worlds.barn import load_world_set

FOOTPRINT = (0.508, 0.430)  # half extents 0.254 x 0.215
RADIUS = 0.075
START_X, START_Y = -2.25, 3.0  # challenge start, facing +y


@pytest.fixture(scope="module")
def empty_world_set():
    return world_set_with_cylinders([np.zeros((0, 2))])


def _episode(world_set, planner_factory=make_pure_pursuit, **settings):
    return run_episode(
        EpisodeSettings(**settings),
        world_set,
        planner_factory=planner_factory,
        global_planner_factory=make_straight_line_global_planner,
    )


# --------------------------------------------------------------------------- geometry


def test_box_disc_distance_along_an_axis():
    d = disc_distances([0.0, 0.0, 0.0], FOOTPRINT, [[1.0, 0.0], [0.0, -1.0]], RADIUS)
    np.testing.assert_allclose(d, [1.0 - 0.254 - 0.075, 1.0 - 0.215 - 0.075])


def test_box_disc_distance_off_a_corner_is_euclidean():
    # 0.3 m past the corner in x, 0.4 m in y: 0.5 m to the corner.
    d = disc_distances([0.0, 0.0, 0.0], FOOTPRINT, [[0.554, 0.615]], RADIUS)
    np.testing.assert_allclose(d, [0.5 - 0.075])


def test_box_disc_distance_follows_the_yaw():
    # Facing +y, the box is 0.508 m long along y: a disc 1 m ahead on y is 0.671 m away,
    # a disc 1 m to the side on x is 0.71 m away.
    X_WB = [1.0, 2.0, math.pi / 2]
    d = disc_distances(X_WB, FOOTPRINT, [[1.0, 3.0], [0.0, 2.0]], RADIUS)
    np.testing.assert_allclose(d, [1.0 - 0.254 - 0.075, 1.0 - 0.215 - 0.075])


def test_disc_centre_inside_the_box_is_a_negative_distance():
    d = disc_distances([0.0, 0.0, 0.0], FOOTPRINT, [[0.1, 0.0]], RADIUS)
    np.testing.assert_allclose(d, [-(0.254 - 0.1) - 0.075])


def test_touching_is_a_collision():
    # Exactly representable: a 0.5 m box touched by a 0.25 m disc 0.5 m from its centre.
    assert footprint_clearance([0.0, 0.0, 0.0], (0.5, 0.5), [[0.5, 0.0]], 0.25) == 0.0
    assert in_collision([0.0, 0.0, 0.0], (0.5, 0.5), [[0.5, 0.0]], 0.25)
    assert not in_collision([0.0, 0.0, 0.0], FOOTPRINT, [[0.254 + 0.0751, 0.0]], RADIUS)
    assert footprint_clearance([0.0, 0.0, 0.0], FOOTPRINT, np.zeros((0, 2)), RADIUS) == math.inf


def test_monitor_clearance_is_exact_off_the_corners():
    # Discs off a corner lie farther from B than the half-diagonal plus their radius, yet
    # can be the nearest: a square pre-filter on the centres dropped them.
    rng = np.random.default_rng(11)
    centres = rng.uniform(-1.2, 1.2, (400, 2))
    plant = JackalPlant()
    monitor = EpisodeMonitor(plant, FOOTPRINT, centres, RADIUS, [50.0, 50.0], 1.0, 10.0)
    poses = np.column_stack([rng.uniform(-0.3, 0.3, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
    for pose in poses:
        exact = disc_distances(pose, FOOTPRINT, centres, RADIUS).min()
        assert monitor.clearance(pose) == pytest.approx(exact, abs=1e-12)
    lone_corner_disc = np.array([[0.254 + 0.2, 0.215 + 0.1]])
    monitor = EpisodeMonitor(plant, FOOTPRINT, lone_corner_disc, RADIUS, [50.0, 50.0], 1.0, 10.0)
    assert monitor.clearance(np.zeros(3)) == pytest.approx(math.hypot(0.2, 0.1) - RADIUS)


def test_goal_and_timeout_checks():
    assert goal_reached([0.0, 0.9, 1.0], [0.0, 0.0], 1.0)
    assert not goal_reached([0.0, 1.1], [0.0, 0.0], 1.0)
    assert timed_out(12.0, clock_start_s=2.0, time_limit=10.0)
    assert not timed_out(11.9, clock_start_s=2.0, time_limit=10.0)
    assert timed_out(10.0, clock_start_s=math.nan, time_limit=10.0)  # never moved


def test_bundled_starts_are_collision_free_under_both_protocols():
    for world in load_world_set():
        for task in (world.challenge_start_goal(), world.paper_start_goal()):
            clearance = footprint_clearance(
                task.start_pose, JACKAL.footprint, world.cylinders_xy, world.cylinder_radius
            )
            assert clearance > 0.1, world.index


# --------------------------------------------------------------------------- monitor


def _monitor_context(x, y, yaw, cylinders):
    plant = JackalPlant()
    context = plant.CreateDefaultContext()
    plant.set_initial_state(context, np.array([x, y, yaw, 0.0, 0.0]))
    monitor = EpisodeMonitor(plant, FOOTPRINT, cylinders, RADIUS, [0.0, 10.0], 1.0, 5.0)
    return monitor, context


def test_monitor_stops_on_a_hand_placed_footprint_overlap():
    # Facing +y, the side of the box is at x + 0.215; the cylinder overlaps it by 1 cm.
    cylinder = [[0.215 + RADIUS - 0.01, 0.2]]
    monitor, context = _monitor_context(0.0, 0.0, math.pi / 2, cylinder)
    status = monitor(context)
    assert status.severity() == EventStatus.Severity.kReachedTermination
    assert monitor.outcome.reason == "collision"
    assert monitor.outcome.min_clearance == pytest.approx(-0.01)


def test_monitor_lets_a_clear_robot_go_on():
    monitor, context = _monitor_context(0.0, 0.0, math.pi / 2, [[0.215 + RADIUS + 0.01, 0.2]])
    assert monitor(context).severity() == EventStatus.Severity.kSucceeded
    assert monitor.outcome.reason is None
    assert monitor.outcome.min_clearance == pytest.approx(0.01)


# --------------------------------------------------------------------------- diagram


def test_diagram_ports_and_command_hold(empty_world_set):
    world = empty_world_set[0]
    task = world.challenge_start_goal()
    for planner, held in ((PurePursuitPlanner(), True), (StandStillPlanner(), False)):
        diagram, handles = build_closed_loop(
            world,
            task.start_pose,
            task.goal_xy,
            planner,
            global_planner=StraightLineGlobalPlanner(task.goal_xy),
        )
        assert diagram.GetOutputPort("state").size() == 5
        assert diagram.GetOutputPort("scan").size() == 720
        assert diagram.GetOutputPort("command").size() == 2
        # A feedthrough planner is sampled at the control rate; a discrete one is not.
        assert (handles.command_hold is not None) == held
        context = diagram.CreateDefaultContext()
        handles.initialize_context(diagram, context, seed=3)
        np.testing.assert_allclose(
            diagram.GetOutputPort("state").Eval(context), [START_X, START_Y, math.pi / 2, 0, 0]
        )


def test_scan_sees_the_world_cylinders():
    world_set = world_set_with_cylinders([np.array([[START_X, START_Y + 2.0]])])
    world = world_set[0]
    task = world.challenge_start_goal()
    diagram, handles = build_closed_loop(
        world,
        task.start_pose,
        task.goal_xy,
        PurePursuitPlanner(),
        global_planner=StraightLineGlobalPlanner(task.goal_xy),
    )
    context = diagram.CreateDefaultContext()
    handles.initialize_context(diagram, context)
    scan = diagram.GetOutputPort("scan").Eval(context)
    # The middle beams (+-0.003 rad) look ahead from 0.055 m in front of the centre.
    assert scan[359:361].min() == pytest.approx(2.0 - 0.055 - RADIUS, abs=1e-3)
    assert scan[0] == 30.0  # nothing behind on the right


# --------------------------------------------------------------------------- episodes


def test_goal_ends_a_straight_run_with_success_at_the_right_time(empty_world_set):
    result = _episode(empty_world_set)
    assert result.success and result.reason == "goal"
    assert not result.collision and not result.timeout
    # 10 m to the goal, 1 m tolerance: the clock runs from 0.1 m to 9 m at ~2 m/s.
    # The monitor interpolates between simulator steps, the check below between 50 Hz
    # log samples: the two agree to a millisecond.
    assert 4.40 < result.time_s < 4.55
    states = result.states
    moved = np.hypot(states[:, 1] - START_X, states[:, 2] - START_Y)
    goal_distance = np.hypot(states[:, 1] + 2.25, states[:, 2] - 13.0)
    start = clock_start_time(states[:, 0], states[:, 1:3])
    arrival = first_crossing_time(states[:, 0], goal_distance, 1.0, rising=False)
    assert result.clock_start_s == pytest.approx(start, abs=1e-3)
    assert result.time_s == pytest.approx(arrival - start, abs=1e-3)
    assert moved[-1] == pytest.approx(9.0, abs=0.05)  # stopped at the goal, not driven on
    assert result.path_length_m == pytest.approx(moved[-1], abs=1e-6)
    assert result.score == 0.5  # T < 2 OT
    assert result.min_clearance_m == math.inf


def test_collision_ends_a_run_into_a_cylinder():
    # A cylinder 2 m ahead: contact when the front (0.254 m ahead) meets its surface.
    world_set = world_set_with_cylinders([np.array([[START_X, START_Y + 2.0]])])
    result = _episode(world_set)
    assert result.collision and not result.success and result.reason == "collision"
    assert result.score == 0.0
    travelled = result.states[-1, 2] - START_Y
    assert 2.0 - 0.254 - RADIUS <= travelled < 2.0 - 0.254 - RADIUS + 0.05
    assert -0.05 < result.min_clearance_m <= 0.0


def test_run_starting_in_contact_is_a_collision_at_time_zero():
    world_set = world_set_with_cylinders([np.array([[START_X + 0.215 + RADIUS - 0.01, START_Y]])])
    result = _episode(world_set)
    assert result.collision and result.sim_time_s == 0.0


def test_timeout_ends_a_run_that_stands_still(empty_world_set):
    result = _episode(empty_world_set, planner_factory=StandStillPlanner, time_limit=1.5)
    assert result.timeout and not result.success and not result.collision
    assert result.reason == "timeout"
    assert result.sim_time_s == pytest.approx(1.5, abs=0.021)
    assert math.isnan(result.time_s) and math.isnan(result.clock_start_s)
    assert result.score == 0.0 and result.path_length_m == 0.0


def test_episode_result_fields(empty_world_set):
    result = _episode(empty_world_set, time_limit=1.0, world_index=0, trial=2)
    row = result.to_row()
    # A planner without a branch output has no share columns; the evaluation adds the
    # deployment, footprint and error columns.
    assert set(row) | {"error", "deployment", "footprint", *BRANCH_SHARE_COLUMNS} == set(
        RESULT_COLUMNS
    )
    assert (row["world"], row["trial"], row["protocol"]) == (0, 2, "challenge")
    assert result.timeout  # 1 s is too short to arrive
    # One command per control period (25 Hz), the first at t = 0.
    assert result.planning_steps == pytest.approx(result.sim_time_s * 25 + 1, abs=1)
    assert result.optimal_time == pytest.approx(empty_world_set.optimal_time[0])
    assert result.wall_s > 0.0 and result.states.shape[1] == 6


def test_protocols(empty_world_set):
    world = empty_world_set[0]
    paper = EpisodeSettings(protocol="paper")
    assert paper.effective_time_limit == 50.0
    assert EpisodeSettings().effective_time_limit == 100.0
    np.testing.assert_allclose(paper.task(world).start_pose, world.paper_start_goal().start_pose)
    np.testing.assert_allclose(EpisodeSettings().task(world).goal_xy, [-2.25, 13.0])
    assert paper.tolerance(world) == PAPER_GOAL_TOLERANCE
    assert EpisodeSettings().tolerance(world) == 1.0
    assert EpisodeSettings(protocol="paper", goal_tolerance=0.7).tolerance(world) == 0.7
    with pytest.raises(ValueError, match="protocol"):
        EpisodeSettings(protocol="gazebo")
    result = _episode(empty_world_set, protocol="paper", time_limit=0.5)
    np.testing.assert_allclose(result.states[0, 1:4], world.paper_start_goal().start_pose)


def test_trials_differ_only_by_seed():
    assert EpisodeSettings(trial=0).effective_seed != EpisodeSettings(trial=1).effective_seed
    assert EpisodeSettings(world_index=3, trial=1).effective_seed == (
        EpisodeSettings(world_index=3, trial=1).effective_seed
    )


def test_record_writes_a_meshcat_replay(empty_world_set, tmp_path):
    out = tmp_path / "replay.html"
    run_episode(
        EpisodeSettings(time_limit=0.5),
        empty_world_set,
        record_html=out,
        planner_factory=make_pure_pursuit,
        global_planner_factory=make_straight_line_global_planner,
    )
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>") or "<html" in text[:500]
    assert "meshcat" in text.lower()


def test_dwa_gets_the_global_planner_and_its_costmap():
    pytest.importorskip("lflh_drake.systems.dwa_planner")
    pytest.importorskip("lflh_drake.systems.global_planner")
    from lflh_drake.diagrams.closed_loop_ugv import make_local_planner

    world = load_world_set()[0]
    task = world.challenge_start_goal()
    diagram, handles = build_closed_loop(
        world, task.start_pose, task.goal_xy, make_local_planner("dwa", dwa_config="barn")
    )
    assert handles.command_hold is None  # DWA is discrete: no extra hold
    costmap = handles.local_planner.GetInputPort("costmap")
    context = diagram.CreateDefaultContext()
    handles.initialize_context(diagram, context)
    local_context = handles.local_planner.GetMyContextFromRoot(context)
    assert costmap.HasValue(local_context)  # wired to the global planner's costmap
    with pytest.raises(ValueError, match="unknown DWA config"):
        make_local_planner("dwa", dwa_config="slow")
    with pytest.raises(ValueError, match="unknown planner kind"):
        make_local_planner("teb")


# --------------------------------------------------------------------------- branch shares


def test_branch_shares_by_hand():
    from lflh_drake.diagrams.closed_loop_ugv import branch_shares
    from lflh_drake.planner.safety import Branch

    # Samples at 0, 1, 2, 3 s: the initial state (ignored), then NETWORK over [0, 1),
    # TURN over [1, 2), NETWORK over [2, 3). The robot drives 1 m/s in x, except while
    # turning (0.1 m).
    times = np.array([0.0, 1.0, 2.0, 3.0])
    logged = np.array([Branch.NO_PATH, Branch.NETWORK, Branch.TURN, Branch.NETWORK])
    t = np.linspace(0.0, 3.0, 31)
    x = np.where(t < 1.0, t, np.where(t < 2.0, 1.0 + 0.1 * (t - 1.0), 1.1 + (t - 2.0)))
    states = np.column_stack([t, x, np.zeros_like(t)])
    shares = branch_shares(times, logged, states)
    assert shares["share_steps_network"] == pytest.approx(2 / 3)
    assert shares["share_steps_turn"] == pytest.approx(1 / 3)
    assert shares["share_steps_no_path"] == 0.0
    assert shares["share_distance_network"] == pytest.approx(2.0 / 2.1)
    assert shares["share_distance_turn"] == pytest.approx(0.1 / 2.1)
    steps = sum(v for k, v in shares.items() if k.startswith("share_steps_"))
    assert steps == pytest.approx(1.0)


def test_shipped_planner_drives_an_easy_barn_world_with_the_full_deployment():
    settings = EpisodeSettings(world_index=0, planner="lflh", weights="jackal-2.0")
    result = run_episode(settings, load_world_set())
    assert result.success and result.min_clearance_m > 0.0, result.reason
    shares = result.branch_shares
    assert sum(v for k, v in shares.items() if k.startswith("share_distance_")) == pytest.approx(1)
    assert shares["share_distance_network"] > 0.5  # f_theta drives most of the way
