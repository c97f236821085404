"""``lflh compare``: the methods it runs, with what, and the table it prints."""

from __future__ import annotations

import numpy as np
import pytest

import lflh_drake.evaluation as evaluation
from lflh_drake.cli import main
from lflh_drake.evaluation import ResultsWriter


def _fake_evaluate(calls: list[dict]):
    """An ``evaluate`` that records its call and writes ``trials`` rows per world."""

    def fake(planner, worlds, indices, *, trials, out_dir, **options):
        calls.append({"planner": planner, "trials": trials, "out_dir": out_dir, **options})
        times = []
        with ResultsWriter(out_dir / "results.csv") as writer:
            for world in (0, 1):
                for trial in range(trials):
                    time_s = 10.0 + world + trial
                    times.append(time_s)
                    writer.append(
                        {"world": world, "trial": trial, "success": True, "time_s": time_s}
                    )
        return {
            "success_rate": 1.0,
            "time_mean_s": float(np.mean(times)),
            "time_std_s": float(np.std(times)),
            "barn_score": 0.25,
            "wall_s": 60.0,
        }

    return fake


def test_compare_runs_every_method_with_the_trials_asked(tmp_path, monkeypatch, capsys):
    calls: list[dict] = []
    monkeypatch.setattr(evaluation, "evaluate", _fake_evaluate(calls))
    out = tmp_path / "compare"
    argv = ["compare", "--indices", "0:2", "--trials", "3", "--quiet", "--out", str(out)]
    assert main([*argv, "--realism", "jackal", "--weights", "jackal-2.1"]) == 0
    assert [call["planner"] for call in calls] == ["lflh", "dwa", "dwa"]
    assert [call["trials"] for call in calls] == [3, 3, 3]
    assert [call.get("dwa_config") for call in calls[1:]] == ["fast", "barn"]
    assert calls[0]["weights"] == "jackal-2.1"
    # every method's folder says its realism, so ideal and jackal results never mix
    assert [call["out_dir"].name for call in calls] == ["2.1-jackal", "2.0-jackal", "0.5-jackal"]
    printed = capsys.readouterr().out
    assert "3 trials each, realism jackal" in printed
    # the summary's mean and std over the six runs (2 worlds x 3 trials): 11.5 +- 0.96 s
    assert "11.5 +- 1.0" in printed
    assert (out / "per_world_time.png").stat().st_size > 0


def test_compare_refuses_zero_trials(tmp_path, capsys):
    assert main(["compare", "--trials", "0", "--quiet", "--out", str(tmp_path / "c")]) == 2
    assert "--trials must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("realism", "weights"), [("ideal", "jackal-2.0"), ("jackal", "jackal-2.1")]
)
def test_compare_defaults_to_the_planner_shipped_for_the_realism(
    tmp_path, monkeypatch, realism, weights
):
    calls: list[dict] = []
    monkeypatch.setattr(evaluation, "evaluate", _fake_evaluate(calls))
    out = tmp_path / "compare"
    assert main(["compare", "--realism", realism, "--quiet", "--out", str(out)]) == 0
    assert calls[0]["weights"] == weights
    assert calls[0]["out_dir"].parent == out / "lflh"
