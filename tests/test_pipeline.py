"""``lflh pipeline`` end to end on a tiny configuration."""

import json

import numpy as np
import pytest

from lflh_drake.cli import main


def test_pipeline_writes_every_stage(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["pipeline", "--max-speed", "1.0", "--out", str(out), "--minutes", "0.3"]
    args += ["--hallucination-epochs", "1", "--planner-epochs", "1", "--indices", "60"]
    args += ["--collect-plant", "multibody", "--action-lead", "0.2"]
    args += ["--hallucination-preset", "tight", "--synthesis", "tight"]
    assert main([*args, "--workers", "1", "--quiet"]) == 0
    plans = np.load(out / "plans" / "plans.npz")
    assert plans["plans"].shape[1:] == (125, 5)
    assert json.loads(str(plans["settings"]))["plant"] == "multibody"
    card = json.loads((out / "hallucination" / "hallucinator.json").read_text())
    assert card["settings"]["model"]["footprint"] is not None  # the tight preset's box
    assert card["settings"]["decoder"]["clearance"] == 0.6
    training_set = np.load(out / "training_set" / "training_set.npz")
    assert training_set["scans"].shape[1] == 720 and len(training_set["actions"]) > 0
    assert json.loads(str(training_set["settings"]))["action_index"] == 10
    assert (out / "planner.pt").is_file()
    summary = json.loads((out / "evaluation" / "summary.json").read_text())
    assert summary["runs"] == 1
    printed = capsys.readouterr().out
    for stage in ("[1/5]", "[2/5]", "[3/5]", "[4/5]", "[5/5]", "BARN score"):
        assert stage in printed


def test_quadrotor_pipeline_writes_every_stage(tmp_path, capsys):
    out = tmp_path / "uav"
    args = ["pipeline", "--robot", "quadrotor", "--out", str(out), "--policy", "random"]
    args += ["--minutes", "0.2", "--hallucination-epochs", "1", "--planner-epochs", "1"]
    args += ["--trials", "1", "--max-minutes", "0.05", "--workers", "1", "--quiet"]
    assert main(args) == 0
    plans = np.load(out / "plans" / "plans.npz")["plans"]
    assert plans.shape[1:] == (500, 9)
    card = json.loads((out / "hallucination" / "hallucinator.json").read_text())
    assert "--robot quadrotor" in card["command"]
    training_set = np.load(out / "training_set" / "training_set.npz")
    assert training_set["depth"].shape[1:] == (60, 80) and len(training_set["depth"]) > 0
    # Goal-less random flights: hindsight local goals.
    assert json.loads(str(training_set["settings"]))["synthesis"]["local_goal"] == "future"
    assert (out / "planner.pt").is_file()
    summary = json.loads((out / "evaluation" / "summary.json").read_text())
    assert summary["trials"] == 1
    printed = capsys.readouterr().out
    for stage in ("[1/5]", "[2/5]", "[3/5]", "[4/5]", "[5/5]", "trials:"):
        assert stage in printed


def test_pipeline_refuses_a_jackal_run_without_its_speed_preset(capsys):
    assert main(["pipeline", "--out", "unused"]) == 2
    assert "--max-speed" in capsys.readouterr().err


def test_quadrotor_pipeline_refuses_another_speed(capsys):
    args = ["pipeline", "--robot", "quadrotor", "--max-speed", "1.0", "--out", "unused"]
    assert main(args) == 2
    assert "2.0 m/s" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("robot", "option"),
    [
        (["--robot", "quadrotor"], ["--deployment", "authors"]),
        (["--robot", "quadrotor"], ["--worlds", "tuning"]),
        (["--robot", "quadrotor"], ["--collect-plant", "multibody"]),
        (["--robot", "quadrotor"], ["--hallucination-preset", "tight"]),
        (["--max-speed", "2.0"], ["--trials", "3"]),
        (["--max-speed", "2.0"], ["--policy", "random"]),
    ],
)
def test_pipeline_refuses_the_other_robots_options(robot, option, capsys):
    assert main(["pipeline", *robot, *option, "--out", "unused"]) == 2
    error = capsys.readouterr().err
    assert option[0] in error and "is an option of --robot" in error
