"""``lflh evaluate``: results rows, resume, bad input, worker processes."""

import argparse
import csv
import importlib.util
import json

import numpy as np
import pytest
from navigation_test_systems import (
    PurePursuitPlanner,
    StraightLineGlobalPlanner,
    make_pure_pursuit,
    make_straight_line_global_planner,
)

from lflh_drake.diagrams import closed_loop_ugv
from lflh_drake.evaluation import (
    RESULT_COLUMNS,
    EvaluationError,
    ResultsWriter,
    add_evaluate_parser,
    evaluate,
    format_result_row,
    latest_rows,
    parse_indices,
    read_results,
)

# Short runs: the pure-pursuit test planner hits a cylinder within ~2 s in BARN worlds.
SHORT = ["--time-limit", "3", "--quiet"]


@pytest.fixture
def lflh(monkeypatch):
    """``lflh_drake.cli.main`` with ``evaluate`` registered (whether or not cli.py has it)."""
    from lflh_drake import cli

    original = cli.build_parser

    def build_parser():
        parser = original()
        verbs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        if "evaluate" not in verbs.choices:
            add_evaluate_parser(verbs)
        return parser

    monkeypatch.setattr(cli, "build_parser", build_parser)
    return cli.main


@pytest.fixture
def test_planners(monkeypatch):
    """Every planner kind builds the test planners (runs happen in this process)."""
    monkeypatch.setattr(
        closed_loop_ugv,
        "make_local_planner",
        lambda *args, **kwargs: PurePursuitPlanner(),
    )
    monkeypatch.setattr(
        closed_loop_ugv,
        "make_global_planner",
        lambda goal, *args, **kwargs: StraightLineGlobalPlanner(goal),
    )


def _csv_rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


# --------------------------------------------------------------------------- indices


def test_parse_indices():
    assert parse_indices("0:5", 300) == [0, 1, 2, 3, 4]
    assert parse_indices("0:300:100", 300) == [0, 100, 200]
    assert parse_indices("7,3,7,10:12", 300) == [7, 3, 10, 11]
    assert parse_indices(None, 3) == [0, 1, 2]
    assert parse_indices("250:", 300)[-1] == 299


@pytest.mark.parametrize("text", ["300", "0:301", "-1", "a", "1:2:0", "5:5", "1,,2"])
def test_bad_indices_raise_one_line_errors(text):
    with pytest.raises(EvaluationError) as caught:
        parse_indices(text, 300)
    assert "\n" not in str(caught.value)


# --------------------------------------------------------------------------- command line


def test_cli_two_worlds_one_trial(lflh, test_planners, tmp_path, capsys):
    out = tmp_path / "eval"
    argv = ["evaluate", "--planner", "dwa", "--worlds", "barn", "--indices", "0,100"]
    assert lflh([*argv, "--trials", "1", "--workers", "1", "--out", str(out), *SHORT]) == 0
    rows = _csv_rows(out / "results.csv")
    assert [(r["world"], r["trial"]) for r in rows] == [("0", "0"), ("100", "0")]
    assert list(rows[0]) == list(RESULT_COLUMNS)
    assert all(r["error"] == "" and r["collision"] == "1" for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 2 and summary["worlds"] == 2 and summary["collisions"] == 2
    assert summary["success_rate"] == 0.0 and summary["barn_score"] == 0.0
    assert summary["paper_time"] == "∞"
    assert summary["settings"]["protocol"] == "challenge"
    assert summary["settings"]["time_limit"] == 3.0
    printed = capsys.readouterr().out
    assert "2 runs on 2 worlds" in printed and "results.csv" in printed


def test_resume_skips_finished_rows_and_retries_errors(lflh, test_planners, tmp_path):
    out = tmp_path / "eval"
    argv = ["evaluate", "--planner", "dwa", "--indices", "0:2", "--trials", "2"]
    argv += ["--out", str(out), *SHORT]
    assert lflh(argv) == 0
    first = _csv_rows(out / "results.csv")
    assert len(first) == 4
    assert lflh(argv) == 0
    assert _csv_rows(out / "results.csv") == first  # nothing re-run

    # An interrupted run: the last row was never written, another ended in an error.
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    world, trial = (int(v) for v in lines[1].split(",")[:2])
    errored = format_result_row({"world": world, "trial": trial, "error": "RuntimeError: boom"})
    assert read_results_text(lines[0] + errored)[0]["error"] == "RuntimeError: boom"
    (out / "results.csv").write_text("".join([lines[0], errored, *lines[2:-1]]))
    assert lflh(argv) == 0
    rows = latest_rows(read_results(out / "results.csv"))
    assert len(rows) == 4 and not any(row["error"] for row in rows.values())
    assert len(_csv_rows(out / "results.csv")) == 5  # the error row stays, superseded
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["skipped_done_runs"] == 2
    assert summary["new_runs"] == 2 and summary["errors"] == 0


def read_results_text(text):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "results.csv"
        path.write_text(text)
        return read_results(path)


def _raising_planner():
    raise RuntimeError("boom")


def test_runs_that_raise_count_as_failures(tmp_path):
    summary = evaluate(
        worlds="barn",
        indices=[0, 1],
        out_dir=tmp_path,
        time_limit=2.0,
        progress=False,
        planner_factory=_raising_planner,
        global_planner_factory=make_straight_line_global_planner,
    )
    assert summary["runs"] == 2 and summary["errors"] == 2 and summary["worlds"] == 2
    assert summary["success_rate"] == 0.0 and summary["barn_score"] == 0.0
    assert summary["error_rate"] == 1.0 and summary["paper_time_infinite"]
    rows = read_results(tmp_path / "results.csv")
    assert all(row["error"] == "RuntimeError: boom" for row in rows)


def test_resume_refuses_other_deployments_weights_or_footprints(tmp_path, monkeypatch):
    from lflh_drake import evaluation

    calls = []
    monkeypatch.setattr(evaluation, "_run_tasks", lambda tasks, *a: calls.append(tasks) or [])
    out = tmp_path / "eval"
    options = {"planner": "lflh", "indices": "0", "out_dir": out, "progress": False}
    first = evaluate(**options, deployment="authors", deployment_config={"horizon": 0.3})
    settings = json.loads((out / "settings.json").read_text())
    assert settings["deployment"] == "authors"
    assert settings["deployment_config"] == {"horizon": 0.3}
    assert settings["deployment_resolved"]["horizon"] == 0.3
    assert len(settings["weights_sha256"]) == 64
    assert first["settings"]["footprint"] == "barn"
    for change, key in (
        ({"deployment": "full", "deployment_config": {"horizon": 0.3}}, "deployment"),
        ({"deployment": "authors", "deployment_config": {"horizon": 0.2}}, "deployment_config"),
        (
            {
                "deployment": "authors",
                "deployment_config": {"horizon": 0.3},
                "weights": "jackal-1.0",
            },
            "weights_sha256",
        ),
        (
            {"deployment": "authors", "deployment_config": {"horizon": 0.3}, "footprint": "outer"},
            "footprint",
        ),
    ):
        with pytest.raises(EvaluationError, match=f"other settings.*{key}"):
            evaluate(**options, **change)
    with pytest.raises(EvaluationError, match="unknown SafetyConfig field 'horizn'"):
        evaluate(**options, deployment_config={"horizn": 1.0}, deployment="authors")


def test_deployment_config_file_from_the_command_line(lflh, tmp_path, monkeypatch, capsys):
    from lflh_drake import evaluation

    monkeypatch.setattr(evaluation, "_run_tasks", lambda tasks, *a: [])
    config = tmp_path / "no_tracking.toml"
    config.write_text("tracking_speeds = []\nstandstill_speed = 0.0\n")
    out = tmp_path / "eval"
    argv = ["evaluate", "--planner", "lflh", "--indices", "0", "--quiet", "--out", str(out)]
    assert lflh([*argv, "--deployment-config", str(config)]) == 0
    settings = json.loads((out / "settings.json").read_text())
    assert settings["deployment"] == "full"
    assert settings["deployment_config"] == {"standstill_speed": 0.0, "tracking_speeds": []}
    config.write_text("tracking_speed = 1\n")
    assert lflh([*argv, "--deployment-config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "no_tracking.toml" in err and "tracking_speed" in err


def test_a_results_file_of_other_columns_is_refused(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("world,trial,success\n0,0,1\n")
    with pytest.raises(EvaluationError, match="columns"):
        ResultsWriter(path)


def test_torn_last_line_is_ignored_and_terminated(tmp_path):
    path = tmp_path / "results.csv"
    with ResultsWriter(path) as writer:
        writer.append(
            {
                "world": 0,
                "trial": 0,
                "success": True,
                "collision": False,
                "timeout": False,
                "time_s": 5.0,
                "score": 0.5,
                "error": "",
            }
        )
    with open(path, "a") as handle:
        handle.write("1,0,1,0,0,4.")  # a crash in the middle of a line
    assert [row["world"] for row in read_results(path)] == [0]
    with ResultsWriter(path) as writer:
        writer.append(
            {
                "world": 2,
                "trial": 0,
                "success": False,
                "collision": True,
                "timeout": False,
                "time_s": 1.0,
                "score": 0.0,
                "error": "",
            }
        )
    rows = read_results(path)
    assert [row["world"] for row in rows] == [0, 2]
    assert rows[0]["success"] is True and rows[1]["collision"] is True


def test_bad_indices_exit_2_with_a_clear_message(lflh, tmp_path, capsys):
    code = lflh(["evaluate", "--planner", "dwa", "--indices", "299:301", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lflh evaluate: error:") and "300 worlds" in err
    assert len(err.splitlines()) == 1


def test_worlds_file_of_the_wrong_schema_exits_2(lflh, tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    np.savez(bad, grids=np.zeros((2, 30, 30), dtype=np.uint8))
    code = lflh(["evaluate", "--planner", "dwa", "--worlds", str(bad), "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "bad.npz" in err and "missing key" in err and len(err.splitlines()) == 1
    assert (
        lflh(
            [
                "evaluate",
                "--planner",
                "dwa",
                "--worlds",
                str(tmp_path / "none.npz"),
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "no such worlds file" in capsys.readouterr().err


def test_planner_file_of_the_wrong_kind_exits_2(lflh, tmp_path, capsys):
    weights = tmp_path / "plans.npz"
    np.savez(weights, plans=np.zeros((1, 125, 5)))
    code = lflh(
        [
            "evaluate",
            "--planner",
            "lflh",
            "--weights",
            str(weights),
            "--indices",
            "0",
            "--out",
            str(tmp_path / "eval"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "plans.npz" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "eval" / "results.csv").exists()
    assert (
        lflh(
            [
                "evaluate",
                "--planner",
                "dwa",
                "--weights",
                str(weights),
                "--out",
                str(tmp_path / "eval"),
            ]
        )
        == 2
    )
    assert "--weights applies to --planner lflh only" in capsys.readouterr().err


def test_other_settings_in_the_same_folder_exit_2(lflh, test_planners, tmp_path, capsys):
    out = str(tmp_path / "eval")
    assert lflh(["evaluate", "--planner", "dwa", "--indices", "0", "--out", out, *SHORT]) == 0
    code = lflh(
        [
            "evaluate",
            "--planner",
            "dwa",
            "--indices",
            "0",
            "--protocol",
            "paper",
            "--out",
            out,
            *SHORT,
        ]
    )
    assert code == 2
    assert "other settings" in capsys.readouterr().err


# --------------------------------------------------------------------------- Python API


def test_evaluate_in_spawned_workers(tmp_path):
    summary = evaluate(
        worlds="barn",
        indices=[0, 100],
        trials=1,
        protocol="paper",
        workers=2,
        out_dir=tmp_path,
        time_limit=2.0,
        progress=False,
        planner_factory=make_pure_pursuit,
        global_planner_factory=make_straight_line_global_planner,
    )
    rows = read_results(tmp_path / "results.csv")
    assert sorted(row["world"] for row in rows) == [0, 100]
    assert all(not row["error"] and row["protocol"] == "paper" for row in rows), rows
    assert summary["valid_runs"] == 2 and summary["settings"]["time_limit"] == 2.0


@pytest.mark.skipif(
    importlib.util.find_spec("lflh_drake.systems.dwa_planner") is None
    or importlib.util.find_spec("lflh_drake.systems.global_planner") is None,
    reason="DWA / global planner not available yet",
)
def test_cli_with_dwa_and_the_global_planner(lflh, tmp_path):
    out = tmp_path / "dwa"
    argv = ["evaluate", "--planner", "dwa", "--dwa-config", "barn", "--indices", "0,1"]
    assert (
        lflh(
            [
                *argv,
                "--trials",
                "1",
                "--workers",
                "1",
                "--out",
                str(out),
                "--time-limit",
                "2",
                "--quiet",
            ]
        )
        == 0
    )
    rows = read_results(out / "results.csv")
    assert len(rows) == 2 and all(not row["error"] for row in rows), rows
    assert all(row["path_length_m"] > 0.1 for row in rows)  # DWA drove off


def test_record_saves_a_replay_per_run(lflh, test_planners, tmp_path):
    out = tmp_path / "eval"
    argv = ["evaluate", "--planner", "dwa", "--indices", "0", "--trials", "2", "--record"]
    assert lflh([*argv, "--out", str(out), "--time-limit", "0.5", "--quiet"]) == 0
    replays = sorted(p.name for p in (out / "replays").iterdir())
    assert replays == ["world_000_trial_0.html", "world_000_trial_1.html"]
