"""``lflh pipeline`` end to end on a tiny configuration."""

import json

import numpy as np

from lflh_drake.cli import main


def test_pipeline_writes_every_stage(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["pipeline", "--max-speed", "1.0", "--out", str(out), "--minutes", "0.3"]
    args += ["--hallucination-epochs", "1", "--planner-epochs", "1", "--indices", "60"]
    assert main([*args, "--workers", "1", "--quiet"]) == 0
    assert np.load(out / "plans" / "plans.npz")["plans"].shape[1:] == (125, 5)
    assert (out / "hallucination" / "hallucinator.pt").is_file()
    training_set = np.load(out / "training_set" / "training_set.npz")
    assert training_set["scans"].shape[1] == 720 and len(training_set["actions"]) > 0
    assert (out / "planner.pt").is_file()
    summary = json.loads((out / "evaluation" / "summary.json").read_text())
    assert summary["runs"] == 1
    printed = capsys.readouterr().out
    for stage in ("[1/5]", "[2/5]", "[3/5]", "[4/5]", "[5/5]", "BARN score"):
        assert stage in printed
