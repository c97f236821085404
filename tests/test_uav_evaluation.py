"""``lflh uav evaluate``: SPL, shortest paths, the swept collision check, goals, the files,
resume and errors."""

import csv
import json
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial
from runs_test_tasks import exit_on_two

from lflh_drake import runs
from lflh_drake.cli import main
from lflh_drake.diagrams.uav_collection import straight_line_planner
from lflh_drake.forests import Forest, distance_to_obstacles, generate_forest, save_forest
from lflh_drake.forests.generator import ForestConfig
from lflh_drake.metrics import success_weighted_path_length
from lflh_drake.systems.goal_sequence import GoalSequence
from lflh_drake.uav.evaluation import (
    GOAL_COLUMNS,
    RESULT_COLUMNS,
    UavEvaluationError,
    evaluate_uav,
    read_goals,
    read_results,
    summarize_trials,
)
from lflh_drake.uav.paths import (
    ForestClearance,
    GoalDraws,
    SweptSphereCheck,
    first_contact_on_segment,
    flight_plane,
    shortest_path,
)

RADIUS = 0.2  # the body sphere (QuadrotorConfig's default)
NO_RINGS = np.zeros((0, 7))


def _forest(pillars, bounds=(-10.0, 10.0, -10.0, 10.0, 3.0), start=(-8.0, 0.0, 1.0)):
    return Forest(pillars=pillars, rings=NO_RINGS, bounds=bounds, start=start)


@pytest.fixture(scope="module")
def small_forest_file(tmp_path_factory):
    """A 26 x 26 m forest, start in a corner so that goals 20 m apart fit."""
    config = ForestConfig(
        size=(26.0, 26.0, 3.0), pillars=40, rings=20, min_distance=1.2, start_xy=(-11.0, -11.0)
    )
    path = tmp_path_factory.mktemp("forest") / "small.npz"
    save_forest(path, generate_forest(config, 4))
    return path


# --------------------------------------------------------------------------- SPL


def test_spl_by_hand():
    # Reached at 10 m by 12.5 m flown (0.8); reached having flown 18 m of a 20 m shortest
    # path (a shortcut: max(p, l) = l, so 1, not 1.11); cut by a collision (0).
    assert success_weighted_path_length([1, 1, 0], [10.0, 20.0, 15.0], [12.5, 18.0, 3.0]) == (
        pytest.approx((0.8 + 1.0 + 0.0) / 3.0)
    )
    assert success_weighted_path_length([1], [5.0], [5.0]) == 1.0
    assert math.isnan(success_weighted_path_length([], [], []))
    with pytest.raises(ValueError, match="finite shortest path"):
        success_weighted_path_length([1], [math.inf], [3.0])


def test_summary_counts_the_goal_a_collision_interrupts_but_not_the_one_the_cap_cuts():
    def goal(trial, index, outcome, shortest, flown):
        counted = outcome != "cap"
        success = outcome == "reached"
        return {
            "trial": trial,
            "goal": index,
            "success": success,
            "counted": counted,
            "shortest_m": shortest,
            "flown_m": flown,
        }

    results = [
        {
            "trial": 0,
            "end": "collision",
            "survival_time_s": 40.0,
            "survival_distance_m": 60.0,
            "spl": 0.4,
            "error": "",
        },
        {
            "trial": 1,
            "end": "cap",
            "survival_time_s": 60.0,
            "survival_distance_m": 100.0,
            "spl": 0.5,
            "error": "",
        },
        {"trial": 2, "end": "error", "error": "RuntimeError: boom"},
    ]
    goals = {
        0: [goal(0, 0, "reached", 20.0, 25.0), goal(0, 1, "collision", 18.0, 9.0)],
        1: [goal(1, 0, "reached", 30.0, 30.0), goal(1, 1, "cap", 19.0, 4.0)],
        2: [],
    }
    summary = summarize_trials(results, goals)
    # Three counted goals: 20 / 25, the collision's 0, 30 / 30.
    assert summary["spl"] == pytest.approx((0.8 + 0.0 + 1.0) / 3.0)
    assert summary["goals_counted"] == 3 and summary["goals_reached"] == 2
    assert summary["goals_attempted"] == 4
    assert summary["survival_time_s"] == {"mean": 50.0, "std": 10.0}  # population std
    assert summary["survival_distance_m"] == {"mean": 80.0, "std": 20.0}
    assert summary["ends"] == {"collision": 1, "cap": 1, "error": 1}
    assert summary["errors"] == 1 and summary["trials"] == 3
    assert summary["table_iii"] == "50.00 ± 10.00 s, 80.00 ± 20.00 m, SPL 0.60"


# --------------------------------------------------------------------------- shortest paths


def test_straight_line_in_open_space_is_the_euclidean_distance():
    plane = flight_plane(_forest(np.zeros((0, 5))), 1.0, RADIUS)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.uniform(-9.0, 9.0, (2, 2))
        length, points = shortest_path(plane, [*a, 1.0], [*b, 1.0])
        assert length == pytest.approx(np.hypot(*(b - a)), abs=1e-9)
        assert len(points) == 2
    # Ending where the path first comes within 2 m of the goal, and lifted in height.
    length, _ = shortest_path(plane, [-8.0, 0.0, 1.0], [8.0, 0.0, 1.0], stop_within=2.0)
    assert length == pytest.approx(14.0)
    length, _ = shortest_path(plane, [-8.0, 0.0, 0.5], [4.0, 0.0, 1.0])
    assert length == pytest.approx(math.hypot(12.0, 0.5))


def test_path_around_one_pillar_is_the_tangent_arc_tangent_detour():
    # A pillar of radius 3 between points 5 m either side: the shortest path of the
    # centre runs on tangents to the circle of radius rho = 3.2 and along its arc.
    forest = _forest([[0.0, 0.0, 3.0, -3.0, 3.0]])
    plane = flight_plane(forest, 1.0, RADIUS)
    length, points = shortest_path(plane, [-5.0, 0.0, 1.0], [5.0, 0.0, 1.0])
    rho, d = 3.0 + RADIUS, 5.0
    detour = 2.0 * math.sqrt(d * d - rho * rho) + rho * (math.pi - 2.0 * math.acos(rho / d))
    assert detour < length < 1.013 * detour  # certified, so never shorter
    # The path is collision-free for the sphere.
    samples = np.vstack(
        [
            a + np.linspace(0, 1, 200)[:, None] * (b - a)
            for a, b in zip(points[:-1], points[1:], strict=True)
        ]
    )
    assert distance_to_obstacles(forest, samples).min() > RADIUS
    # A short pillar that the plane passes over more than r above does not count.
    stump = flight_plane(_forest([[0.0, 0.0, 3.0, -3.0, 0.7]]), 1.0, RADIUS)
    assert shortest_path(stump, [-5.0, 0.0, 1.0], [5.0, 0.0, 1.0])[0] == pytest.approx(10.0)


def test_free_cells_match_the_exact_distance(small_forest_file):
    from lflh_drake.forests import load_forest

    forest = load_forest(small_forest_file)
    plane = flight_plane(forest, 1.0, RADIUS)
    rng = np.random.default_rng(1)
    cells = np.column_stack([rng.integers(0, n, 4000) for n in plane.free.shape])
    centres = np.column_stack([plane.centre_of(cells), np.ones(len(cells))])
    expected = distance_to_obstacles(forest, centres) > plane.threshold
    np.testing.assert_array_equal(plane.free[cells[:, 0], cells[:, 1]], expected)
    assert 0.05 < 1.0 - expected.mean() < 0.6  # the sample sees obstacles and free space


# --------------------------------------------------------------------------- collision


def test_collision_check_catches_a_graze_between_steps():
    # Two samples 2 m apart, each 0.52 m from a pillar of radius 1; the segment between
    # them passes 0.15 m from it, inside the 0.2 m sphere.
    forest = _forest([[0.0, 0.0, 1.0, -3.0, 3.0]])
    clearance = ForestClearance(forest)
    a, b = np.array([-1.0, -1.15, 1.0]), np.array([1.0, -1.15, 1.0])
    assert distance_to_obstacles(forest, np.array([a, b])).min() > 2 * RADIUS  # ends clear
    check = first_contact_on_segment(clearance, a, b, RADIUS)
    entry = (1.0 - math.sqrt((1.0 + RADIUS) ** 2 - 1.15**2)) / 2.0  # |p| = 1.2 first
    assert check.fraction == pytest.approx(entry, abs=1e-3 / 2.0)
    assert check.min_clearance <= RADIUS
    # 0.25 m off the pillar the same sweep is clear.
    a[1] = b[1] = -1.25
    assert first_contact_on_segment(clearance, a, b, RADIUS).fraction is None
    # The sample-by-sample check sees the graze, and sees it once its steps get close.
    sweep = SweptSphereCheck(clearance, RADIUS)
    assert sweep.advance([-6.0, -1.15, 1.0]) is None
    assert sweep.advance([-1.0, -1.15, 1.0]) is None
    assert sweep.advance([1.0, -1.15, 1.0]) == pytest.approx(entry, abs=1e-3)
    sweep = SweptSphereCheck(clearance, RADIUS)
    contacts = [sweep.advance([x, -1.15, 1.0]) for x in np.arange(-6.0, 0.0, 0.01)]
    first = next(k for k, c in enumerate(contacts) if c is not None)
    assert -6.0 + 0.01 * (first - 1 + contacts[first]) == pytest.approx(-0.3428, abs=2e-3)
    assert sweep.queries < first / 2  # far from the pillar, steps go unqueried


# --------------------------------------------------------------------------- goals


def test_goals_are_far_apart_clear_and_reachable():
    # A closed ring of pillars of radius 0.5 every 0.9 m around (5, 5), radius 6: its
    # inside is free space no flight can reach.
    angles = np.linspace(0.0, 2.0 * np.pi, 42, endpoint=False)
    ring = [[5 + 6 * np.cos(t), 5 + 6 * np.sin(t), 0.5, -3.0, 3.0] for t in angles]
    forest = _forest(ring, bounds=(-15.0, 15.0, -15.0, 15.0, 3.0), start=(-13.0, -13.0, 1.0))
    plane = flight_plane(forest, 1.0, RADIUS)
    draws = GoalDraws(forest, plane, forest.start, seed=3)
    assert plane.is_free([5.0, 5.0]) and not draws.reachable[tuple(plane.cell_of([5.0, 5.0]))]
    goals = np.array([draws[k] for k in range(30)])
    previous = np.vstack([forest.start, goals[:-1]])
    assert np.all(np.hypot(*(goals - previous)[:, :2].T) >= 20.0)
    assert np.all(distance_to_obstacles(forest, goals) > 0.5)
    assert np.all(np.hypot(goals[:, 0] - 5.0, goals[:, 1] - 5.0) > 6.0)  # none inside
    assert np.all(goals[:, 2] == 1.0)
    # Goal k depends on the seed and k only.
    again = GoalDraws(forest, plane, forest.start, seed=3)
    np.testing.assert_array_equal(again[29], goals[29])
    np.testing.assert_array_equal(again.drawn, goals)


def test_goal_sequence_switches_on_arrival():
    dut = GoalSequence([[5.0, 0.0, 1.0], [-5.0, 0.0, 1.0]], tolerance=2.0, period=0.01)
    assert dut.get_input_port().get_name() == "state"
    assert dut.GetOutputPort("goal").size() == 3
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    state = np.zeros(12)
    state[0:3] = [0.0, 0.0, 1.0]
    dut.get_input_port().FixValue(context, state)
    simulator.AdvanceTo(0.05)
    assert dut.progress(context).index == 0
    np.testing.assert_array_equal(dut.GetOutputPort("goal").Eval(context), [5.0, 0.0, 1.0])
    state[0:3] = [3.5, 0.0, 1.0]  # 1.5 m from goal 0
    dut.get_input_port().FixValue(context, state)
    simulator.AdvanceTo(0.1)
    progress = dut.progress(context)
    assert progress.index == 1 and progress.issued_from == (3.5, 0.0, 1.0)
    assert progress.issued_time == pytest.approx(0.05)  # the first update after the move
    state[0:3] = [-4.0, 0.0, 1.0]
    dut.get_input_port().FixValue(context, state)
    simulator.AdvanceTo(0.2)
    assert dut.progress(context).index == 1  # the last one is kept


# --------------------------------------------------------------------------- test planners


class _Hover(LeafSystem):
    """Holds the start point: flies nowhere, so every trial ends at the cap."""

    def __init__(self, fail_after: float | None = None):
        super().__init__()
        self.DeclareVectorInputPort("state", 12)
        self.DeclareVectorInputPort("goal", 3)
        hold = PiecewisePolynomial(np.zeros((3, 1)))
        self._hold = AbstractValue.Make(hold)
        self.DeclareAbstractOutputPort("reference", lambda: self._hold.Clone(), self._calc)
        if fail_after is not None:
            self.DeclarePeriodicPublishEvent(fail_after, fail_after, self._fail)

    def _calc(self, context, output):
        p_W = self.get_input_port(0).Eval(context)[0:3]
        output.set_value(PiecewisePolynomial(p_W.reshape(3, 1)))

    def _fail(self, context):
        raise RuntimeError("planner failed in flight")


def _add(wiring, planner):
    system = wiring.builder.AddSystem(planner)
    wiring.builder.Connect(wiring.state, system.GetInputPort("state"))
    wiring.builder.Connect(wiring.goal, system.GetInputPort("goal"))
    return system.GetOutputPort("reference")


def hover_planner(wiring):
    return _add(wiring, _Hover())


def failing_planner(wiring):
    return _add(wiring, _Hover(fail_after=1.0))


def _csv_rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


# --------------------------------------------------------------------------- files


def test_tiny_run_writes_results_goals_and_summary(small_forest_file, tmp_path):
    out = tmp_path / "eval"
    summary = evaluate_uav(
        "oracle",
        small_forest_file,
        trials=1,
        seed=0,
        out_dir=out,
        max_minutes=0.5,
        record=True,
        progress=False,
    )
    results = _csv_rows(out / "results.csv")
    assert list(results[0]) == list(RESULT_COLUMNS) and len(results) == 1
    assert list(_csv_rows(out / "goals.csv")[0]) == list(GOAL_COLUMNS)
    (row,) = read_results(out / "results.csv")
    goals = read_goals(out / "goals.csv")
    assert row["end"] == "cap" and row["survival_time_s"] == 30.0 and not row["error"]
    assert row["goals_attempted"] == len(goals) >= 2 and row["goals_reached"] >= 1
    # The flown distance and time split exactly among the goals.
    assert sum(g["flown_m"] for g in goals) == pytest.approx(row["survival_distance_m"])
    assert sum(g["time_s"] for g in goals) == pytest.approx(30.0)
    assert goals[-1]["outcome"] == "cap" and not goals[-1]["counted"]
    counted = [g for g in goals if g["counted"]]
    assert all(g["success"] and g["flown_m"] >= 0.9 * g["shortest_m"] for g in counted)
    spl = success_weighted_path_length(
        [1] * len(counted), [g["shortest_m"] for g in counted], [g["flown_m"] for g in counted]
    )
    assert row["spl"] == pytest.approx(spl) and summary["spl"] == pytest.approx(spl)
    assert 0.9 < spl <= 1.0  # the oracle flies its shortest path, with a margin
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["survival_time_s"] == {"mean": 30.0, "std": 0.0}
    assert on_disk["ends"] == {"collision": 0, "cap": 1, "error": 0}
    assert on_disk["settings"]["forest"] == str(small_forest_file.resolve())
    assert (out / "replays" / "trial_000.html").stat().st_size > 100_000


def test_a_collision_ends_the_trial_and_fails_its_goal(small_forest_file, tmp_path):
    # The obstacle-blind straight line meets a pillar or a ring on the way.
    summary = evaluate_uav(
        "straight",
        small_forest_file,
        trials=1,
        seed=0,
        out_dir=tmp_path,
        max_minutes=1.0,
        progress=False,
        planner_factory=straight_line_planner,
    )
    (row,) = read_results(tmp_path / "results.csv")
    goals = read_goals(tmp_path / "goals.csv")
    assert row["end"] == "collision" and row["survival_time_s"] < 60.0
    assert goals[-1]["outcome"] == "collision" and goals[-1]["counted"]
    assert not goals[-1]["success"]
    contact = [row["collision_x"], row["collision_y"], row["collision_z"]]
    from lflh_drake.forests import load_forest

    clearance = distance_to_obstacles(load_forest(small_forest_file), contact)[0]
    assert clearance == pytest.approx(RADIUS, abs=2e-3)  # the first contact, not deeper
    assert summary["ends"]["collision"] == 1 and summary["spl"] < 1.0


def test_resume_skips_done_trials_and_refuses_other_settings(small_forest_file, tmp_path):
    options = dict(
        forest=small_forest_file,
        seed=5,
        out_dir=tmp_path,
        max_minutes=0.05,
        progress=False,
        planner_factory=hover_planner,
    )
    evaluate_uav(trials=1, **options)
    first = _csv_rows(tmp_path / "results.csv")
    summary = evaluate_uav(trials=2, **options)
    rows = _csv_rows(tmp_path / "results.csv")
    assert rows[0] == first[0] and [r["trial"] for r in rows] == ["0", "1"]
    assert rows[1]["seed"] == "6"  # trial k is seeded S + k
    assert summary["skipped_done_trials"] == 1 and summary["new_trials"] == 1
    assert summary["trials"] == 2 and summary["spl"] is None  # hovering: no counted goal
    for change, key in (({"max_minutes": 0.1}, "max_minutes"), ({"seed": 6}, "seed")):
        with pytest.raises(UavEvaluationError, match=f"other settings.*{key}"):
            evaluate_uav(trials=2, **{**options, **change})


def test_a_trial_that_raises_is_an_error_row_and_is_retried(small_forest_file, tmp_path):
    options = dict(
        forest=small_forest_file,
        trials=1,
        out_dir=tmp_path,
        max_minutes=0.05,
        progress=False,
        planner_factory=failing_planner,
    )
    summary = evaluate_uav(**options)
    (row,) = read_results(tmp_path / "results.csv")
    assert row["end"] == "error" and "planner failed in flight" in row["error"]
    assert summary["errors"] == 1 and summary["ends"]["error"] == 1
    assert summary["survival_time_s"]["mean"] is None
    summary = evaluate_uav(**options)  # errors are retried, the old row stays
    assert len(read_results(tmp_path / "results.csv")) == 2 and summary["new_trials"] == 1


def test_a_dead_worker_is_a_row_not_a_loss():
    results = []
    failed = lambda task, message: {"task": task, "error": message}  # noqa: E731
    runs.run_tasks([1, 2, 3], exit_on_two, failed, 2, results.append)
    assert sorted(r["task"] for r in results) == [1, 2, 3]
    assert any("BrokenProcessPool" in r.get("error", "") for r in results)


def test_bad_input_exits_2_with_one_line(small_forest_file, tmp_path, capsys):
    base = ["uav", "evaluate", "--out", str(tmp_path / "e"), "--trials", "1"]
    for argv, message in (
        (
            ["--planner", "lflh", "--weights", str(tmp_path / "none.pt")],
            "is neither a planner file nor a shipped planner",
        ),
        (["--planner", "oracle", "--weights", "w.pt"], "--weights applies to --planner lflh"),
        (
            ["--planner", "ego", "--deployment", "authors"],
            "--deployment applies to --planner lflh only",
        ),
        (
            ["--planner", "oracle", "--deployment-config", str(tmp_path / "d.json")],
            "--deployment-config applies to --planner lflh only",
        ),
        (["--planner", "oracle", "--forest", str(tmp_path / "none.npz")], "no such forest"),
        (["--planner", "oracle", "--forest", "lflh", "--max-minutes", "0"], "max_minutes"),
    ):
        assert main([*base, *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "e" / "results.csv").exists()


def test_the_lflh_deployment_and_its_overrides_are_recorded(small_forest_file, tmp_path):
    import torch

    from lflh_drake.planner.depth_planner import DepthPlanner, save_depth_planner

    torch.manual_seed(0)
    weights = tmp_path / "random.pt"
    save_depth_planner(weights, DepthPlanner(), {"note": "untrained"})
    options = dict(
        planner="lflh",
        weights=str(weights),
        forest=str(small_forest_file),
        trials=1,
        out_dir=tmp_path / "e",
        max_minutes=0.01,
        deployment="authors",
        progress=False,
    )
    evaluate_uav(**options, deployment_config={"blind_reach": 0.3})
    settings = json.loads((tmp_path / "e" / "settings.json").read_text())
    assert settings["deployment"] == "authors"
    assert settings["deployment_config"] == {"blind_reach": 0.3}
    assert settings["deployment_resolved"]["blind_reach"] == 0.3
    assert settings["deployment_resolved"]["detour_angles"] == []  # the authors preset
    # Other overrides are other trials: refused in the same folder.
    with pytest.raises(UavEvaluationError, match="deployment_config"):
        evaluate_uav(**options, deployment_config={"blind_reach": 0.2})
    with pytest.raises(UavEvaluationError, match="unknown FlightSafetyConfig field 'blind'"):
        evaluate_uav(**{**options, "out_dir": tmp_path / "f"}, deployment_config={"blind": 1.0})
