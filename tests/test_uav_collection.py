"""Flight-data collection: the quadrotor plans schema, the random flight policy, random
goals, the collection diagram with restarts after collisions, and ``lflh uav collect``."""

import json

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from lflh_drake.cli import main
from lflh_drake.datasets import (
    PlanDataset,
    PlanFileError,
    QuadrotorPlanDataset,
    cut_plans,
    cut_quadrotor_plans,
    load_plans,
    load_quadrotor_plans,
    save_plans,
    save_quadrotor_plans,
    to_flight_frame,
)
from lflh_drake.diagrams.uav_collection import (
    EGO_CAMERA,
    UavCollectionSettings,
    add_ego_planner,
    forest_near,
    run_uav_collection,
)
from lflh_drake.forests import Forest, distance_to_obstacles, generate_forest
from lflh_drake.robots import QUADROTOR
from lflh_drake.systems.random_goals import RandomGoals
from lflh_drake.uav.exploration import (
    COMMAND,
    TARGET,
    FlightExplorationConfig,
    command_profile,
    exploration_tick,
    initial_exploration_state,
    rollout_exploration,
)
from lflh_drake.uav.goals import GoalConfig, choose_goal
from lflh_drake.uav.references import minimum_jerk_to_point

DT = 0.005


def _helix(samples=1200, speed=1.5, climb=0.2, omega=0.7, heading0=2.8):
    """(T, 10) rows of a helix at constant speed, yawed along its horizontal velocity."""
    t = np.arange(samples) * DT
    heading = heading0 + omega * t
    radius = speed / omega
    p = np.column_stack(
        [
            4.0 + radius * (np.sin(heading) - np.sin(heading0)),
            -2.0 - radius * (np.cos(heading) - np.cos(heading0)),
            1.0 + climb * t,
        ]
    )
    v = np.column_stack([speed * np.cos(heading), speed * np.sin(heading), np.full_like(t, climb)])
    a = np.column_stack(
        [-speed * omega * np.sin(heading), speed * omega * np.cos(heading), np.zeros_like(t)]
    )
    return np.column_stack([p, v, a, np.angle(np.exp(1j * heading))])


# -- the plans schema ------------------------------------------------------------------


def test_flight_frame_by_hand():
    # Body at (1, 2, 3) with yaw 90 deg: +y of W is straight ahead, z stays up.
    window = np.zeros((2, 10))
    window[0] = [1, 2, 3, 0, 1, 0.5, -2, 0, 9.81, np.pi / 2]
    window[1] = [1, 3, 3.5, 1, 0, 0, 0, 0, 0, 0.3]
    plan = to_flight_frame(window)
    np.testing.assert_allclose(plan[0], [0, 0, 0, 1, 0, 0.5, 0, 2, 9.81], atol=1e-12)
    np.testing.assert_allclose(plan[1], [1, 0, 0.5, 0, -1, 0, 0, 0, 0], atol=1e-12)


def test_helix_plans_are_identical_in_their_own_frames():
    trajectory = _helix()
    plans, starts = cut_quadrotor_plans(trajectory, plan_length=500, stride=100)
    assert plans.shape == (len(starts), 500, 9) and len(starts) == 8
    np.testing.assert_array_equal(starts, np.arange(0, 1200 - 500 + 1, 100))
    # Yawed along the flight: the first velocity is along +x (and up), the centripetal
    # acceleration along +y (a left turn), whatever the world heading, also across the
    # +-pi wrap of the yaw column.
    expected = [[0, 0, 0, 1.5, 0, 0.2, 0, 1.5 * 0.7, 0]] * 8
    np.testing.assert_allclose(plans[:, 0], expected, atol=1e-12)
    np.testing.assert_allclose(plans, np.broadcast_to(plans[0], plans.shape), atol=1e-9)


def test_plans_never_cross_segments():
    trajectory = _helix()
    plans, starts = cut_quadrotor_plans(trajectory, 500, 100, segments=[[0, 650], [650, 1200]])
    np.testing.assert_array_equal(starts, [0, 100, 650])
    np.testing.assert_allclose(plans[2, 0, :3], 0.0)


def _dataset(plans):
    return QuadrotorPlanDataset(
        plans=plans, dt=DT, max_speed=2.0, seed=7, policy="random", settings={"a": 1}
    )


def test_save_load_round_trip(tmp_path):
    plans, _ = cut_quadrotor_plans(_helix())
    save_quadrotor_plans(tmp_path / "plans.npz", _dataset(plans))
    loaded = load_quadrotor_plans(tmp_path / "plans.npz")
    np.testing.assert_array_equal(loaded.plans, plans)
    assert (loaded.dt, loaded.max_speed, loaded.seed, loaded.policy) == (DT, 2.0, 7, "random")
    assert loaded.settings == {"a": 1} and loaded.trajectory is None
    assert [p.name for p in tmp_path.iterdir()] == ["plans.npz"]


@pytest.mark.parametrize(
    "corrupt, message",
    [
        (lambda p: p[:, :, :6], r"\(n, N \(N = 500\), 9\)"),
        (lambda p: np.where(np.arange(9) == 4, np.inf, p), "NaN/inf"),
        (lambda p: p + np.eye(9)[2], "first position"),
        (lambda p: p * 1000.0, "m/s"),
    ],
)
def test_bad_quadrotor_plans_are_clear_errors(tmp_path, corrupt, message):
    plans, _ = cut_quadrotor_plans(_helix())
    np.savez(tmp_path / "bad.npz", plans=corrupt(plans), dt=DT, robot="quadrotor")
    with pytest.raises(PlanFileError, match=message) as info:
        load_quadrotor_plans(tmp_path / "bad.npz")
    assert "bad.npz" in str(info.value)


def test_bad_optional_key_names_the_key(tmp_path):
    plans, _ = cut_quadrotor_plans(_helix())
    np.savez(tmp_path / "bad.npz", plans=plans, dt=DT, trajectory=np.zeros((5, 9)))
    with pytest.raises(PlanFileError, match=r"'trajectory'.*\(n, 10\)"):
        load_quadrotor_plans(tmp_path / "bad.npz")


def test_each_robots_loader_refuses_the_others_file(tmp_path):
    quadrotor_plans, _ = cut_quadrotor_plans(_helix())
    save_quadrotor_plans(tmp_path / "uav.npz", _dataset(quadrotor_plans))
    with pytest.raises(PlanFileError, match="quadrotor plans file.*expected a Jackal"):
        load_plans(tmp_path / "uav.npz")
    jackal = np.zeros((300, 5))
    jackal[:, 0] = np.arange(300) * 0.02
    jackal[:, 3] = 1.0
    jackal_plans, _ = cut_plans(jackal)
    save_plans(
        tmp_path / "ugv.npz",
        PlanDataset(plans=jackal_plans, dt=0.02, max_speed=1.0, seed=0, settings={}),
    )
    with pytest.raises(PlanFileError, match="Jackal plans file.*expected a quadrotor"):
        load_quadrotor_plans(tmp_path / "ugv.npz")
    # A Jackal file from before the robot marker is still recognised by its shape.
    np.savez(tmp_path / "old.npz", plans=jackal_plans, dt=0.02)
    with pytest.raises(PlanFileError, match="Jackal plans file.*expected a quadrotor"):
        load_quadrotor_plans(tmp_path / "old.npz")
    assert len(load_plans(tmp_path / "old.npz")) == len(jackal_plans)


# -- the random flight policy ----------------------------------------------------------


def test_command_profile_ramps_then_holds():
    profile = command_profile(
        np.array([0.0, 1.0, 0.0]),
        np.array([1.0, -1.0, 0.0]),
        np.array([0.5, 4.0, 1.0]),
        np.array([0.0, 0.25, 1.0, 3.0]),
    )
    expected = [[0.0, 1.0, 0.0], [0.125, 0.0, 0.0], [0.5, -1.0, 0.0], [1.0, -1.0, 0.0]]
    np.testing.assert_allclose(profile, expected)


def _explore(ticks, seed=0, start_z=1.5):
    """The reference flown over ``ticks`` ticks: knots of p (K, 3) and v (K, 3)."""
    config = FlightExplorationConfig()
    rng = np.random.default_rng(seed)
    state = initial_exploration_state(np.array([0, 0, start_z]), 0.3, rng.random(3), config)
    state = exploration_tick(state, 0.0, rng.random(3), config)
    knots = int(round(config.period / config.knot_period))
    tau = np.arange(knots + 1) * config.knot_period
    positions, velocities, targets = [], [], []
    for _ in range(ticks):
        p, v, _ = rollout_exploration(state, tau, config)
        positions.append(p[:-1])
        velocities.append(v[:-1])
        following = exploration_tick(state, config.period, rng.random(3), config)
        # The next tick starts exactly where this tick's reference has gone.
        np.testing.assert_array_equal(following[:3], p[-1])
        targets.append(following[TARGET])
        state = following
    return np.vstack(positions), np.vstack(velocities), np.array(targets)


def test_random_reference_keeps_every_limit():
    config = FlightExplorationConfig()
    p, v, targets = _explore(3000)  # 300 s
    speed = np.linalg.norm(v, axis=1)
    acceleration = np.linalg.norm(np.diff(v, axis=0), axis=1) / config.knot_period
    assert speed.max() <= config.max_speed + 1e-9 and speed.max() > 0.95 * config.max_speed
    assert acceleration.max() <= config.acceleration_budget + 1e-9
    assert acceleration.max() > 0.8 * config.acceleration_budget  # the budget is used
    assert config.altitude_range[0] <= p[:, 2].min() and p[:, 2].max() <= config.altitude_range[1]
    assert p[:, 2].max() - p[:, 2].min() > 1.0  # it does explore the band
    # Trapezoid positions: the Hermite spline through the knots is piecewise parabolic.
    steps = np.diff(p, axis=0)
    np.testing.assert_allclose(steps, 0.5 * config.knot_period * (v[1:] + v[:-1]), atol=1e-12)
    # Targets are redrawn (within their limits) as the commands arrive.
    assert len(np.unique(targets[:, 0])) > 20
    assert np.abs(targets[:, 1]).max() <= config.max_turn_rate


@pytest.mark.parametrize("z, flips", [(2.1, False), (2.2, True)])
def test_altitude_guard_turns_a_climb_before_the_ceiling(z, flips):
    config = FlightExplorationConfig()  # ceiling 2.5 m, vertical ramp 0.5 m/s^2, 10 Hz
    state = initial_exploration_state(np.array([0, 0, z]), 0.0, [0.5, 0.5, 1.0], config)
    state[COMMAND] = [1.0, 0.0, 0.5]
    # Climbing at 0.5 m/s, at most 0.55 m/s a tick later, the climb needs
    # 0.55^2 / (2 0.5) + 0.55 0.1 = 0.3575 m to stop: more than the 0.3 m left at 2.2 m.
    state = exploration_tick(state, 0.0, [0.5, 0.5, 1.0], config)
    assert state[TARGET][2] == pytest.approx(-0.5 if flips else 0.5)


# -- goals and the stand-in planner's trajectories ---------------------------------------


def _one_pillar_forest():
    return Forest(
        pillars=np.array([[5.0, 0.0, 0.5, -1.0, 3.0]]),
        rings=np.zeros((0, 7)),
        bounds=np.array([-10.0, 10.0, -10.0, 10.0, 3.0]),
        start=np.zeros(3),
    )


def test_choose_goal_by_hand():
    forest = _one_pillar_forest()
    config = GoalConfig(margin=0.0, min_distance=4.0, height_range=(1.0, 2.0))
    # Candidates map [0, 1) to [-10, 10) x [-10, 10) x [1, 2): inside the pillar, too
    # near the body at the origin, then free.
    uniforms = np.array([[0.75, 0.5, 0.5], [0.55, 0.5, 0.5], [0.25, 0.75, 0.0]])
    np.testing.assert_allclose(choose_goal(np.zeros(3), uniforms, forest, config), [-5, 5, 1])
    assert choose_goal(np.zeros(3), uniforms[:2], forest, config) is None


def test_random_goals_output_before_initialization_is_the_first_goal():
    forest = _one_pillar_forest()
    builder = DiagramBuilder()
    config = GoalConfig(candidates=2, margin=0.0, min_distance=4.0)
    goals = builder.AddSystem(RandomGoals(forest, config))
    builder.ExportInput(goals.GetInputPort("state"), "state")
    builder.ExportInput(goals.GetInputPort("uniform_samples"), "uniforms")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("state").FixValue(context, np.zeros(12))
    diagram.GetInputPort("uniforms").FixValue(context, [0.75, 0.5, 0.5, 0.25, 0.75, 0.0])
    goal_port = goals.GetOutputPort("goal")
    before = goal_port.Eval(goals.GetMyContextFromRoot(context)).copy()
    np.testing.assert_allclose(before, [-5, 5, 1])  # the pillar's candidate is refused
    simulator.Initialize()
    goals_context = goals.GetMyContextFromRoot(context)
    np.testing.assert_array_equal(goal_port.Eval(goals_context), before)
    np.testing.assert_array_equal(goals.GetOutputPort("issue").Eval(goals_context), [0.0, 1.0])


def test_minimum_jerk_reaches_rest_within_limits():
    c = QUADROTOR
    trajectory = minimum_jerk_to_point(
        2.0, [0, 0, 1], [1.5, 0.5, 0], [0, 1, 0], [6, -3, 2], c.max_velocity, c.max_acceleration
    )
    t = np.linspace(trajectory.start_time(), trajectory.end_time(), 2001)
    v = np.array([trajectory.EvalDerivative(s, 1)[:, 0] for s in t])
    np.testing.assert_allclose(trajectory.value(2.0)[:, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(v[0], [1.5, 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(trajectory.value(t[-1])[:, 0], [6, -3, 2], atol=1e-12)
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-12)
    assert np.linalg.norm(v, axis=1).max() <= c.max_velocity * 1.01
    acceleration = np.linalg.norm(np.diff(v, axis=0), axis=1) / (t[1] - t[0])
    assert acceleration.max() <= c.max_acceleration * 1.02


def test_forest_near_keeps_what_the_monitor_needs():
    forest = generate_forest("ego", 3)
    rng = np.random.default_rng(0)
    center = np.array([1.0, -2.0, 1.0])
    near = forest_near(forest, center, 6.0)
    assert len(near.pillars) < len(forest.pillars) / 4
    points = center + np.column_stack(
        [rng.uniform(-2.1, 2.1, (300, 2)), rng.uniform(0.0, 3.0, 300)]
    )
    full, local = distance_to_obstacles(forest, points), distance_to_obstacles(near, points)
    close = full < 0.5
    assert close.sum() > 10
    np.testing.assert_allclose(local[close], full[close])


# -- the collection diagram --------------------------------------------------------------


@pytest.fixture(scope="module")
def random_flight():
    return run_uav_collection(UavCollectionSettings(policy="random", minutes=0.5, seed=5))


def test_random_flight_schema(random_flight):
    d = random_flight
    samples = 30 * 200 + 1
    assert d.plans.shape == ((samples - 500) // 100 + 1, 500, 9)
    assert d.trajectory.shape == (samples, 10) and d.times.shape == (samples,)
    np.testing.assert_allclose(np.diff(d.times), DT, atol=1e-9)
    np.testing.assert_array_equal(d.segments, [[0, samples]])
    assert d.collisions.shape == (0, 4) and d.goals is None
    assert (d.dt, d.max_speed, d.seed, d.policy) == (DT, 2.0, 5, "random")
    np.testing.assert_allclose(d.start_times, np.arange(len(d)) * 100 * DT, atol=1e-9)
    np.testing.assert_allclose(d.plans[:, 0, :3], 0.0, atol=1e-12)


def test_random_flight_respects_the_limits(random_flight):
    d = random_flight
    speed = np.linalg.norm(d.trajectory[:, 3:6], axis=1)
    acceleration = np.linalg.norm(d.trajectory[:, 6:9], axis=1)
    assert 1.5 < speed.max() <= QUADROTOR.max_velocity
    assert acceleration.max() <= QUADROTOR.max_acceleration
    low, high = FlightExplorationConfig().altitude_range
    assert low <= d.trajectory[:, 2].min() and d.trajectory[:, 2].max() <= high


def test_plans_are_in_their_first_pose_frames(random_flight):
    d = random_flight
    plans = d.plans
    # Velocities and positions rotated alike: positions step by the mean velocity.
    steps = np.diff(plans[:, :, :3], axis=1) / DT
    np.testing.assert_allclose(steps, 0.5 * (plans[:, 1:, 3:6] + plans[:, :-1, 3:6]), atol=2e-3)
    # z is up in every frame, and x is the heading the body yawed to toward the flight.
    for plan, start in zip(plans, (d.start_times / DT).round().astype(int), strict=True):
        window = d.trajectory[start : start + 500]
        np.testing.assert_allclose(plan[:, 2], window[:, 2] - window[0, 2], atol=1e-12)
        np.testing.assert_allclose(plan[:, 5], window[:, 5], atol=1e-12)
    moving = np.hypot(plans[:, 0, 3], plans[:, 0, 4]) > 0.5
    assert moving.sum() > 5
    assert np.abs(np.arctan2(plans[moving, 0, 4], plans[moving, 0, 3])).max() < 0.8


@pytest.fixture(scope="module")
def forest_flight():
    settings = UavCollectionSettings(
        policy="ego", planner="straight-line", forest="ego", minutes=0.3, seed=2, stride=50
    )
    return settings, run_uav_collection(settings)


def test_a_collision_ends_the_segment_and_the_flight_restarts(forest_flight):
    settings, d = forest_flight
    forest = generate_forest("ego", settings.seed)
    assert len(d.collisions) >= 2
    assert len(d.segments) == len(d.collisions) + 1
    np.testing.assert_array_equal(d.segments[1:, 0], d.segments[:-1, 1])
    assert d.segments[0, 0] == 0 and d.segments[-1, 1] == len(d.times)
    radius = QUADROTOR.collision_radius
    assert np.all(distance_to_obstacles(forest, d.collisions[:, 1:]) < radius)
    for (first, end), (time, *_) in zip(d.segments[:-1], d.collisions, strict=True):
        # The segment flew up to its collision, clear of obstacles before it.
        assert d.times[end - 1] <= time < d.times[end - 1] + DT
        assert np.all(distance_to_obstacles(forest, d.trajectory[first : end - 1, :3]) >= radius)
    for first, _ in d.segments[1:]:
        # ... and the next starts at rest, at a free point.
        np.testing.assert_allclose(d.trajectory[first, 3:6], 0.0, atol=1e-12)
        assert distance_to_obstacles(forest, d.trajectory[first, :3])[0] > 1.0
    # Plans lie inside one segment each.
    first_times, last_times = d.times[d.segments[:, 0]], d.times[d.segments[:, 1] - 1]
    for start in d.start_times:
        inside = (first_times <= start) & (start + 499 * DT <= last_times + 1e-9)
        assert inside.any()


def test_goals_are_free_far_and_reissued_near(forest_flight):
    settings, d = forest_flight
    forest = generate_forest("ego", settings.seed)
    config = settings.goals
    assert len(d.goals) >= 3
    assert np.all(distance_to_obstacles(forest, d.goals[:, 1:]) > config.clearance)
    low, high = config.height_range
    assert np.all((d.goals[:, 3] >= low) & (d.goals[:, 3] <= high))
    restarts = set(np.round(d.collisions[:, 0], 9))
    for (time, *goal), (_, *previous) in zip(d.goals[1:], d.goals[:-1], strict=True):
        row = np.searchsorted(d.times, time + 1e-9) - 1  # after a restart: its first row
        body = d.trajectory[row, :3]
        assert np.hypot(*(np.array(goal[:2]) - body[:2])) >= config.min_distance - 0.1
        # A new goal: the body was within 5 m of the last one, or the flight restarted.
        near = np.linalg.norm(body - previous) < config.reach_tolerance + 0.1
        assert near or round(time, 9) in restarts


def test_ego_planner_flies_the_collection_diagram():
    # Ego-Planner wired by add_ego_planner, here on a camera that sees nothing (the real
    # camera adds only the depth source): it flies to its goals, Bspline references and all.
    camera = EGO_CAMERA

    def blind_ego(wiring):
        blank = np.zeros((camera.height, camera.width), np.float32)
        depth = wiring.builder.AddSystem(ConstantValueSource(AbstractValue.Make(blank)))
        return add_ego_planner(wiring, depth.get_output_port(0), camera)

    settings = UavCollectionSettings(policy="ego", forest="lflh", minutes=0.1, seed=4, stride=50)
    d = run_uav_collection(settings, planner=blind_ego)
    assert len(d) >= 2 and len(d.goals) >= 1
    speed = np.linalg.norm(d.trajectory[:, 3:6], axis=1)
    assert speed.max() > 1.0
    # The first segment flies toward the first goal.
    first, end = d.segments[0]
    start_gap, end_gap = np.linalg.norm(d.trajectory[[first, end - 1], :3] - d.goals[0, 1:], axis=1)
    assert end_gap < start_gap - 1.0


def test_cli_writes_files_and_same_seed_same_file(tmp_path, capsys):
    args = ["uav", "collect", "--policy", "random", "--minutes", "0.05", "--quiet"]
    assert main([*args, "--seed", "3", "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--seed", "3", "--out", str(tmp_path / "b"), "--no-plot"]) == 0
    assert main([*args, "--seed", "4", "--out", str(tmp_path / "c"), "--no-plot"]) == 0
    # Same seed, same file, byte for byte.
    assert (tmp_path / "a/plans.npz").read_bytes() == (tmp_path / "b/plans.npz").read_bytes()
    a, b, c = (np.load(tmp_path / name / "plans.npz") for name in "abc")
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert np.abs(a["plans"] - c["plans"]).max() > 0.1
    assert a["plans"].shape == (2, 500, 9) and str(a["robot"]) == "quadrotor"
    settings = json.loads((tmp_path / "a" / "settings.json").read_text())
    assert settings["policy"] == "random" and settings["seed"] == 3 and settings["dt"] == DT
    assert (tmp_path / "a" / "plans.png").stat().st_size > 10_000
    assert not (tmp_path / "b" / "plans.png").exists()
    assert load_quadrotor_plans(tmp_path / "a" / "plans.npz").seed == 3
    assert "wrote" in capsys.readouterr().out


def test_cli_record_writes_a_replay(tmp_path):
    args = ["uav", "collect", "--policy", "random", "--minutes", "0.05", "--quiet", "--no-plot"]
    assert main([*args, "--record", "--out", str(tmp_path)]) == 0
    html = (tmp_path / "collection.html").read_text()
    assert html.startswith("<") and "animation" in html.lower() and len(html) > 100_000


def test_cli_rejects_bad_options(capsys, tmp_path):
    out = str(tmp_path / "x")
    assert main(["uav", "collect", "--minutes", "-1", "--out", out]) == 2
    assert "minutes" in capsys.readouterr().err
    assert (
        main(["uav", "collect", "--forest", "moon", "--planner", "straight-line", "--out", out])
        == 2
    )
    assert "unknown forest 'moon'" in capsys.readouterr().err
    assert main(["uav", "collect", "--policy", "random", "--minutes", "0.01", "--out", out]) == 2
    assert "no plan" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["uav", "collect", "--policy", "sideways", "--out", out])
