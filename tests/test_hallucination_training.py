"""Training g_psi: learning on held-out plans, resuming, and bad input."""

import csv
import json

import numpy as np
import pytest
import torch

from lflh_drake.cli import main
from lflh_drake.datasets import PlanFileError, save_plans
from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.hallucination.training import (
    CheckpointError,
    TrainingConfig,
    load_hallucinator,
    train_hallucinator,
)


@pytest.fixture(scope="module")
def plans_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("plans") / "plans.npz"
    save_plans(path, run_collection(CollectionSettings(max_speed=2.0, minutes=1.0, seed=5)))
    return path


def _log(folder):
    with open(folder / "log.csv") as handle:
        return list(csv.DictReader(handle))


def test_tiny_training_reduces_held_out_reconstruction(plans_file, tmp_path):
    training = TrainingConfig(epochs=4, batch_size=16, learning_rate=3e-3, held_out_fraction=0.2)
    train_hallucinator(plans_file, tmp_path, training=training, progress=False)
    held_out = [row for row in _log(tmp_path) if row["split"] == "held_out"]
    assert [int(row["epoch"]) for row in held_out] == [0, 1, 2, 3]
    first, last = float(held_out[0]["reconstruction"]), float(held_out[-1]["reconstruction"])
    assert last < 0.8 * first, (first, last)


def test_resume_continues_exactly(plans_file, tmp_path):
    training = TrainingConfig(epochs=2, batch_size=16, max_plans=48, checkpoint_every=1)
    straight = train_hallucinator(plans_file, tmp_path / "a", training=training, progress=False)
    first = TrainingConfig(epochs=1, batch_size=16, max_plans=48, checkpoint_every=1)
    train_hallucinator(plans_file, tmp_path / "b", training=first, progress=False)
    resumed = train_hallucinator(
        plans_file, tmp_path / "b", training=training, resume=True, progress=False
    )
    a = load_hallucinator(straight).encoder.state_dict()
    b = load_hallucinator(resumed).encoder.state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    assert len(_log(tmp_path / "b")) == len(_log(tmp_path / "a")) == 4


def test_resume_refuses_another_configuration(plans_file, tmp_path):
    training = TrainingConfig(epochs=1, batch_size=16, max_plans=32)
    train_hallucinator(plans_file, tmp_path, training=training, progress=False)
    other = TrainingConfig(epochs=2, batch_size=8, max_plans=32)
    with pytest.raises(CheckpointError, match="another configuration"):
        train_hallucinator(plans_file, tmp_path, training=other, resume=True, progress=False)


def test_bad_plans_and_bad_hallucinator_files(tmp_path):
    plans = np.zeros((4, 125, 5))
    plans[1, 3, 0] = np.nan
    np.savez(tmp_path / "nan.npz", plans=plans, dt=0.02)
    with pytest.raises(PlanFileError, match="NaN"):
        train_hallucinator(tmp_path / "nan.npz", tmp_path / "out", progress=False)
    torch.save({"something": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not an lflh hallucinator"):
        load_hallucinator(tmp_path / "foreign.pt")


def test_cli_train_and_eval(plans_file, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["hallucinate", "train", "--plans", str(plans_file), "--out", str(out)]
    assert main([*args, "--epochs", "1", "--max-plans", "40", "--quiet"]) == 0
    assert (out / "hallucinator.pt").is_file() and (out / "hallucinations.png").is_file()
    metrics_path = tmp_path / "metrics.json"
    eval_args = ["hallucinate", "eval", "--hallucinator", str(out / "hallucinator.pt")]
    eval_args += ["--plans", str(plans_file), "--out", str(metrics_path), "--max-plans", "12"]
    assert main([*eval_args, "--quiet"]) == 0
    metrics = json.loads(metrics_path.read_text())
    for key in (
        "recon_rmse_m",
        "no_obstacle_rmse_m",
        "recon_cross_track_rmse_m",
        "no_obstacle_cross_track_rmse_m",
        "valid_fraction",
    ):
        assert np.isfinite(metrics[key]) and metrics[key] >= 0.0, key
    assert metrics["n_plans"] == 12
    assert metrics["recon_cross_track_rmse_m"] <= metrics["recon_rmse_m"] + 1e-12
    assert metrics_path.with_suffix(".png").is_file()
    capsys.readouterr()
    assert (
        main(
            [
                "hallucinate",
                "eval",
                "--hallucinator",
                "no-such-model",
                "--plans",
                str(plans_file),
                "--out",
                str(metrics_path),
            ]
        )
        == 2
    )
    assert "shipped" in capsys.readouterr().err
