"""Behaviour cloning of f_theta on a synthesized training set (LfLH Alg. 1, line 13).

MSE between f_theta's action and the plan's first action, with mirror augmentation (every
batch also holds its left-right mirror image), Gaussian range noise and a random scaling
of the echoes' ranges (``range_scale``). The held-out set
is the last ``held_out_fraction`` of the plans (plans overlap in time, so samples of one
plan never sit on both sides). ``PLANNER.pt.ckpt`` holds what ``--resume`` needs,
``PLANNER.csv`` the loss of every epoch and ``PLANNER.json`` the model card
(:mod:`lflh_drake.models.cards`), rewritten by a resumed training.
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from lflh_drake.io import atomic_torch_save
from lflh_drake.models.cards import (
    data_record,
    loss_curve,
    new_session,
    upstream_card,
    write_model_card,
)
from lflh_drake.planner.model import (
    PlannerConfig,
    PlannerNetwork,
    mirror,
    planner_inputs,
    save_planner,
)

TRAINING_SET_KEYS = ("scans", "local_goals", "velocities", "actions", "plan_index")


class TrainingSetError(ValueError):
    """A training set that does not follow the schema of ``lflh synthesize``."""


@dataclass(frozen=True)
class PlannerTrainingConfig:
    epochs: int = 30
    batch_size: int = 256
    learning_rate: float = 1e-3
    held_out_fraction: float = 0.1
    range_noise_std: float = 0.03  # m
    # Each training scan's echoes are brought closer by a factor drawn from this range.
    # The clearance filter keeps every training obstacle >= 0.5 m from the plan (no scan
    # reads below 0.53 m), while BARN's gaps put cylinders 0.2-0.4 m away: without it the
    # planner crawled there. BARN worlds 0:300:30 (challenge): success 0.6 / score 0.27
    # without, 0.7 / 0.34 with (0.4, 1.0).
    range_scale: tuple[float, float] = (0.4, 1.0)
    seed: int = 0


def load_training_set(data_dir: str | os.PathLike) -> dict[str, np.ndarray]:
    path = Path(data_dir) / "training_set.npz"
    if not path.is_file():
        raise TrainingSetError(f"{path}: no training set (run lflh synthesize first)")
    with np.load(path, allow_pickle=False) as archive:
        missing = [k for k in TRAINING_SET_KEYS if k not in archive.files]
        if missing:
            raise TrainingSetError(f"{path}: missing key(s) {missing}")
        data = {k: np.asarray(archive[k]) for k in (*TRAINING_SET_KEYS, "range_max")}
        if "settings" in archive.files:  # JSON of lflh synthesize's settings
            data["settings"] = np.asarray(archive["settings"])
    count = data["scans"].shape[0]
    expected = {"scans": (count, 720), "local_goals": (count, 2), "velocities": (count, 2)}
    expected |= {"actions": (count, 2), "plan_index": (count,)}
    for key, shape in expected.items():
        if data[key].shape != shape:
            raise TrainingSetError(
                f"{path}: key {key!r} has shape {data[key].shape}, expected {shape}"
            )
    return data


def _loss(
    network,
    batch,
    config: PlannerConfig,
    noise_std: float,
    generator,
    range_scale: tuple[float, float] = (1.0, 1.0),
) -> torch.Tensor:
    scans, goals, velocities, actions = batch
    low, high = range_scale
    if (low, high) != (1.0, 1.0):
        # Echoes move closer; beams with no echo stay at max range.
        factors = low + (high - low) * torch.rand((scans.shape[0], 1), generator=generator)
        scans = torch.where(scans < config.range_max - 1e-6, scans * factors, scans)
    if noise_std > 0.0:
        scans = scans + noise_std * torch.randn(scans.shape, generator=generator)
    original = (scans, goals, velocities, actions)
    scans, goals, velocities, actions = (
        torch.cat([a, b]) for a, b in zip(original, mirror(*original), strict=True)
    )
    predicted = network(planner_inputs(scans, goals, velocities, config))
    limits = network.limits
    return (((predicted - actions) / limits) ** 2).mean()


def resume_or_start(
    checkpoint_path: Path | None,
    signature: dict,
    network: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    generator: torch.Generator,
    log_path: Path,
    mismatch: ValueError,
) -> tuple[int, list[dict]]:
    """Restore network, optimizer and sampler from ``checkpoint_path`` when it exists
    (raising ``mismatch`` if it was written with another ``signature``); otherwise start
    afresh, removing an old log. Returns the epoch to go on from and the earlier sessions.
    Shared by the Jackal's and the quadrotor's behaviour cloning."""
    if checkpoint_path is not None and checkpoint_path.exists():
        state = torch.load(checkpoint_path, weights_only=False)
        if state.get("signature") != signature:
            raise mismatch
        network.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        generator.set_state(state["generator"])
        return state["epoch"], state.get("sessions", [])
    if log_path.exists():
        log_path.unlink()
    return 0, []


def train_planner(
    data_dir: str | os.PathLike,
    out_path: str | os.PathLike,
    training: PlannerTrainingConfig | None = None,
    planner_config: PlannerConfig | None = None,
    resume: bool = False,
    progress: bool = True,
    command: str | None = None,
) -> Path:
    """Behaviour cloning on ``data_dir/training_set.npz``; writes ``out_path``, its log
    ``.csv``, checkpoint ``.ckpt`` and card ``.json``; returns ``out_path``.

    ``command`` is the command line recorded in the card (default: this process's).
    """
    started = time.perf_counter()
    training = training or PlannerTrainingConfig()
    training_set_record = data_record(Path(data_dir) / "training_set.npz")
    data = load_training_set(data_dir)
    planner_config = planner_config or PlannerConfig(range_max=float(data["range_max"]))
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    checkpoint_path = out_path.with_name(out_path.name + ".ckpt")
    log_path = out_path.with_suffix(".csv")

    plans = np.unique(data["plan_index"])
    held_out_plans = plans[int(len(plans) * (1.0 - training.held_out_fraction)) :]
    held_out = np.isin(data["plan_index"], held_out_plans)
    tensors = [torch.as_tensor(data[k], dtype=torch.float32) for k in TRAINING_SET_KEYS[:4]]
    train = [t[torch.as_tensor(~held_out)] for t in tensors]
    test = [t[torch.as_tensor(held_out)] for t in tensors]

    torch.manual_seed(training.seed)
    network = PlannerNetwork(planner_config)
    optimizer = torch.optim.Adam(network.parameters(), lr=training.learning_rate)
    generator = torch.Generator().manual_seed(training.seed)
    signature = {"training": asdict(training), "config": planner_config.to_dict()}
    signature["training"].pop("epochs")
    epoch, earlier_sessions = resume_or_start(
        checkpoint_path if resume else None,
        signature,
        network,
        optimizer,
        generator,
        log_path,
        TrainingSetError(f"{checkpoint_path}: checkpoint comes from another configuration"),
    )
    session = new_session(command, epoch)

    def sessions_so_far() -> list[dict]:
        session.update(
            epochs=[session["epochs"][0], epoch], wall_time_s=time.perf_counter() - started
        )
        return [*earlier_sessions, session]

    count = train[0].shape[0]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=training.epochs, initial=epoch, desc="planner train", unit="epoch")
    while epoch < training.epochs:
        network.train()
        order = torch.randperm(count, generator=generator)
        total = 0.0
        for start in range(0, count, training.batch_size):
            index = order[start : start + training.batch_size]
            loss = _loss(
                network,
                [t[index] for t in train],
                planner_config,
                training.range_noise_std,
                generator,
                training.range_scale,
            )
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(index)
        network.eval()
        with torch.no_grad():
            held_out_loss = _loss(network, test, planner_config, 0.0, generator).item()
        new = not log_path.exists()
        with open(log_path, "a", newline="") as handle:
            writer = csv.writer(handle)
            if new:
                writer.writerow(["epoch", "train_loss", "held_out_loss"])
            writer.writerow([epoch, total / count, held_out_loss])
        epoch += 1
        atomic_torch_save(
            checkpoint_path,
            {
                "signature": signature,
                "model": network.state_dict(),
                "optimizer": optimizer.state_dict(),
                "generator": generator.get_state(),
                "epoch": epoch,
                "sessions": sessions_so_far(),
            },
        )
        if bar is not None:
            bar.update(1)
            bar.set_postfix(held_out=f"{held_out_loss:.4f}")
    if bar is not None:
        bar.close()
    save_planner(
        out_path,
        network,
        {"data": str(data_dir), "training": asdict(training), "samples": int(count)},
    )
    write_model_card(
        out_path,
        "planner",
        sessions=sessions_so_far(),
        data={"training_set": training_set_record},
        settings={
            "training": asdict(training),
            "model": planner_config.to_dict(),
            "train_samples": int(count),
            "held_out_samples": int(test[0].shape[0]),
        },
        upstream=_upstream(data.get("settings")),
        loss=_loss_curve(log_path),
    )
    return out_path


def _upstream(settings_json: np.ndarray | None) -> dict:
    """The training set's settings and the card of the hallucinator that rendered it."""
    settings = json.loads(str(settings_json)) if settings_json is not None else None
    hallucinator = None
    if settings is not None and "hallucinator" in settings:
        hallucinator = upstream_card(settings["hallucinator"], settings.get("hallucinator_sha256"))
    return {"training_set": settings, "hallucinator": hallucinator}


def _loss_curve(log_path: Path) -> dict:
    """The card's ``loss_curve``: first and last rows of ``PLANNER.csv``."""
    with open(log_path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return loss_curve(
        log_path.name,
        "MSE of (v, omega) over the robot's limits; train with augmentation, held-out without",
        [{"loss": float(row["train_loss"])} for row in rows],
        [{"loss": float(row["held_out_loss"])} for row in rows],
    )
