"""``lflh uav compare`` (Table III, the survival plot) and analysis/uav_results.ipynb."""

import json
import math
from pathlib import Path

import nbformat
import numpy as np
import pytest
import torch
from nbclient import NotebookClient

from lflh_drake import runs
from lflh_drake.cli import main
from lflh_drake.forests import generate_forest, save_forest
from lflh_drake.forests.generator import ForestConfig
from lflh_drake.io import atomic_write_json
from lflh_drake.planner.depth_planner import DepthPlanner, save_depth_planner
from lflh_drake.uav import compare
from lflh_drake.uav.evaluation import GOALS_SCHEMA, RESULTS_SCHEMA, read_results

ANALYSIS = Path(__file__).resolve().parents[1] / "analysis"
CAP_S = 300.0


def _write_folder(folder, trials, max_minutes=CAP_S / 60.0, shares=None):
    """A results folder: ``trials`` = [(end, survival_time_s, planning_ms, goals)], goals
    as [(success, shortest_m, flown_m, counted)]; ``shares``: per trial, the branch share
    columns of its row."""
    folder.mkdir(parents=True)
    with (
        runs.AppendingCsvWriter(folder / "results.csv", RESULTS_SCHEMA, ValueError) as results,
        runs.AppendingCsvWriter(folder / "goals.csv", GOALS_SCHEMA, ValueError) as goal_rows,
    ):
        for trial, (end, survival, planning_ms, goals) in enumerate(trials):
            if end == "error":
                results.append({"trial": trial, "seed": trial, "end": "error", "error": "boom"})
                continue
            for index, (success, shortest, flown, counted) in enumerate(goals):
                goal_rows.append(
                    {
                        "trial": trial,
                        "goal": index,
                        "success": success,
                        "shortest_m": shortest,
                        "flown_m": flown,
                        "counted": counted,
                    }
                )
            results.append(
                {
                    "trial": trial,
                    "seed": trial,
                    "end": end,
                    "survival_time_s": survival,
                    "survival_distance_m": 2.0 * survival,
                    "goals_attempted": len(goals),
                    "planning_ms_per_step": planning_ms,
                    **(shares[trial] if shares else {}),
                    "error": "",
                }
            )
    atomic_write_json(folder / "settings.json", {"max_minutes": max_minutes})
    return folder


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("uav_results")
    ego = _write_folder(
        root / "ego",
        [
            ("collision", 100.0, 30.0, [(True, 20.0, 25.0, True), (False, 20.0, 10.0, True)]),
            ("collision", 50.0, 40.0, [(False, 22.0, 30.0, True)]),
            ("cap", CAP_S, 50.0, [(True, 20.0, 20.0, True), (False, 21.0, 5.0, False)]),
        ],
    )
    lflh = _write_folder(
        root / "lflh",
        [
            ("cap", CAP_S, 1.0, [(True, 20.0, 40.0, True)]),
            ("cap", CAP_S, 2.0, [(True, 20.0, 20.0, True)]),
            ("collision", 200.0, 3.0, [(False, 20.0, 1.0, True)]),
            ("error", None, None, []),
        ],
        shares=[
            {"share_distance_network": 0.5, "share_distance_detour": 0.3},
            {"share_distance_network": 1.0, "share_distance_detour": 0.0},
            {"share_distance_network": 0.9, "share_distance_stop": 0.1},
            {},
        ],
    )
    return ego, lflh


def test_table_iii_by_hand(folders):
    ego, lflh = compare.load_result_sets([("Ego-Planner", folders[0]), ("LfLH", folders[1])])
    times = np.array([100.0, 50.0, CAP_S])
    assert ego.summary["survival_time_s"] == pytest.approx(
        {"mean": times.mean(), "std": times.std()}
    )
    # SPL over counted goals: (20 / 25 + 0 + 0 + 20 / 20) / 4.
    assert ego.summary["spl"] == pytest.approx((0.8 + 1.0) / 4.0)
    assert lflh.summary["spl"] == pytest.approx((0.5 + 1.0 + 0.0) / 3.0)
    # The errored trial is counted apart, not in the means.
    assert lflh.summary["ends"] == {"collision": 1, "cap": 2, "error": 1}
    assert lflh.summary["survival_time_s"]["mean"] == pytest.approx(800.0 / 3.0)
    assert lflh.summary["planning_ms_per_step"]["mean"] == pytest.approx(2.0)
    assert ego.cap_s == CAP_S
    rows = compare.table_iii_rows([ego, lflh])
    assert rows[0] == ["metric", "Ego-Planner", "LfLH"]
    assert rows[1][1] == f"{times.mean():.2f} ± {times.std():.2f}"
    assert rows[2][2] == f"{1600.0 / 3.0:.2f} ± {np.std([600.0, 600.0, 400.0]):.2f}"
    assert rows[3][1:] == ["0.45", "0.50"]
    assert rows[4][1] == f"40.000 ± {np.std([30.0, 40.0, 50.0]):.3f}"
    assert rows[5][1:] == ["2 / 4", "2 / 3"]  # the goal the cap cut is not counted
    # f_theta's share: network + detour, over the trials that flew (no shares for Ego).
    assert compare.f_theta_share(lflh.rows) == pytest.approx((0.8 + 1.0 + 0.9) / 3.0)
    assert compare.f_theta_share(ego.rows) is None and rows[7][1] == "-"
    assert rows[7][0].startswith("f_theta's plans")
    text = compare.format_table_iii([ego, lflh])
    assert "planning 20.0 x cheaper per step than Ego-Planner" in text
    assert f"survival time {800.0 / 3.0 / 150.0:.2f} x Ego-Planner's" in text
    assert f"distance {1600.0 / 3.0 / 300.0:.2f} x" in text  # 2 m per s flown in each


def test_survival_curve_by_hand(folders):
    ego = compare.load_result_set("ego", folders[0])
    times, fractions = compare.survival_curve(ego.rows, CAP_S)
    np.testing.assert_allclose(times, [0.0, 50.0, 100.0, CAP_S])
    np.testing.assert_allclose(fractions, [1.0, 2.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0])
    lflh = compare.load_result_set("lflh", folders[1])
    times, fractions = compare.survival_curve(lflh.rows, CAP_S)  # the error row left out
    np.testing.assert_allclose(times, [0.0, 200.0, CAP_S])
    np.testing.assert_allclose(fractions, [1.0, 2.0 / 3.0, 2.0 / 3.0])


def test_compare_command_prints_the_table_and_writes_the_plot(folders, tmp_path, capsys):
    out = tmp_path / "compare"
    argv = ["uav", "compare", "--results", f"ego={folders[0]}", f"lflh={folders[1]}"]
    assert main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Table III" in printed and "Survival Time (s)" in printed and "paper" in printed
    assert (out / "survival.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| SPL | 0.45 | 0.50 |" in (out / "table_iii.md").read_text()
    for bad, message in (
        ([f"ego{folders[0]}"], "expected LABEL=DIR"),
        ([f"ego={tmp_path / 'none'}"], "no results file for 'ego'"),
        ([f"a={folders[0]}", f"a={folders[1]}"], "labels must differ"),
    ):
        assert main(["uav", "compare", "--results", *bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
    assert main(["uav", "compare", "--out", str(out)]) == 2
    assert "--trials" in capsys.readouterr().err


def test_running_mode_flies_both_planners_on_the_same_seeds(tmp_path, monkeypatch, capsys):
    """``--trials``: each planner into DIR/<planner>, the same forests and seeds (the
    oracle stands in for Ego-Planner here, to keep the test short)."""
    monkeypatch.setattr(compare, "COMPARED_PLANNERS", ("oracle", "lflh"))
    forest = tmp_path / "forest.npz"
    config = ForestConfig(
        size=(26.0, 26.0, 3.0), pillars=40, rings=20, min_distance=1.2, start_xy=(-11.0, -11.0)
    )
    save_forest(forest, generate_forest(config, 4))
    weights = tmp_path / "random.pt"
    torch.manual_seed(0)
    save_depth_planner(weights, DepthPlanner(), {})
    out = tmp_path / "run"
    argv = ["uav", "compare", "--trials", "1", "--seed", "7", "--forest", str(forest)]
    argv += ["--weights", str(weights), "--max-minutes", "0.02", "--quiet", "--out", str(out)]
    argv += ["--deployment", "authors"]
    assert main(argv) == 0
    settings = json.loads((out / "lflh" / "settings.json").read_text())
    assert settings["deployment"] == "authors"
    (oracle,) = read_results(out / "oracle" / "results.csv")
    (lflh,) = read_results(out / "lflh" / "results.csv")
    assert oracle["seed"] == lflh["seed"] == 7 and not lflh["error"]
    assert math.isfinite(lflh["planning_ms_per_step"])
    assert "oracle" in capsys.readouterr().out and (out / "survival.png").is_file()


def test_notebook_runs_end_to_end(folders, tmp_path, monkeypatch):
    out = tmp_path / "analysis"
    specs = [
        {"label": "Ego-Planner", "path": str(folders[0])},
        {"label": "LfLH", "path": str(folders[1])},
    ]
    monkeypatch.setenv("LFLH_UAV_RESULTS", json.dumps(specs))
    monkeypatch.setenv("LFLH_ANALYSIS_OUT", str(out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(ANALYSIS / "uav_results.ipynb", as_version=4)
    client = NotebookClient(
        notebook, timeout=120, kernel_name="python3", resources={"metadata": {"path": ANALYSIS}}
    )
    client.execute()
    assert (out / "survival.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Survival Time (s)" in (out / "table_iii.md").read_text()
    outputs = json.dumps([cell.get("outputs", []) for cell in notebook.cells])
    assert "Survival Distance (m)" in outputs and "0.45" in outputs
