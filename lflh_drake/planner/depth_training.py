"""Behaviour cloning of the quadrotor's depth planner f_theta (LfLH Alg. 1, line 13, 3D).

Loss per sample, on the training set of ``lflh uav synthesize``
(:mod:`lflh_drake.uav.synthesis`): the predicted B-spline sampled at the stored plan
times against the plan, mean squared position error (m^2) plus ``velocity_weight`` times
the mean squared velocity error ((m/s)^2), both summed over x, y, z, plus
``smoothness_weight`` times the mean squared jerk residual of the control points
(Q[i+3] - 3 Q[i+2] + 3 Q[i+1] - Q[i], m^2; Ego-Planner's smoothness term).

Augmentations: each training batch mirrors a random half of its samples left to right
(image columns reversed; y of goal, velocity and plan negated; the angular velocity, a
pseudo-vector, becomes (-wx, wy, -wz)) and adds Gaussian noise of ``depth_noise_std`` to
the pixels that return. The held-out set is the last ``held_out_fraction`` of the plans
(consecutive plans overlap in time, so a plan's samples never sit on both sides); its
loss, without augmentation, and its position and velocity RMSE go to ``PLANNER.csv``
each epoch. ``PLANNER.pt.ckpt`` holds what ``--resume`` needs; ``PLANNER.json`` is the
model card (:mod:`lflh_drake.models.cards`).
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

from lflh_drake import bspline
from lflh_drake.io import atomic_torch_save
from lflh_drake.models.cards import (
    data_record,
    loss_curve,
    new_session,
    upstream_card,
    write_model_card,
)
from lflh_drake.planner.depth_planner import DepthPlanner, DepthPlannerConfig, save_depth_planner
from lflh_drake.planner.training import resume_or_start
from lflh_drake.runs import torch_single_thread

TRAINING_SET_KEYS = (
    "depth",
    "local_goals",
    "velocities",
    "angular_velocities",
    "plan_index",
    "plan_times",
    "plan_positions",
    "plan_velocities",
    "settings",
)
LOG_COLUMNS = (
    "epoch",
    "train_loss",
    "held_out_loss",
    "held_out_position_rmse_m",
    "held_out_velocity_rmse_mps",
)


class DepthTrainingSetError(ValueError):
    """A training set that does not follow the schema of ``lflh uav synthesize``, or a
    checkpoint of another configuration."""


@dataclass(frozen=True)
class DepthPlannerTrainingConfig:
    epochs: int = 20
    batch_size: int = 128
    learning_rate: float = 1e-3
    held_out_fraction: float = 0.1
    velocity_weight: float = 1.0
    smoothness_weight: float = 1.0
    depth_noise_std: float = 0.03  # m
    flip_fraction: float = 0.5  # share of each batch mirrored
    seed: int = 0


@dataclass
class DepthTrainingSet:
    """The arrays of a training set (schema in :mod:`lflh_drake.uav.synthesis`)."""

    depth: torch.Tensor  # (S, h, w) float16, m
    local_goals: torch.Tensor  # (S, 3)
    velocities: torch.Tensor  # (S, 3)
    angular_velocities: torch.Tensor  # (S, 3)
    plan_index: np.ndarray  # (S,)
    plan_times: np.ndarray  # (T,)
    plan_positions: torch.Tensor  # (n, T, 3)
    plan_velocities: torch.Tensor  # (n, T, 3)
    planner: DepthPlannerConfig
    settings: dict

    def __len__(self) -> int:
        return self.depth.shape[0]


def load_depth_training_set(data_dir: str | os.PathLike) -> DepthTrainingSet:
    """Read ``data_dir/training_set.npz``; errors name the file and the key."""
    path = Path(data_dir) / "training_set.npz"
    if not path.is_file():
        raise DepthTrainingSetError(f"{path}: no training set (run lflh uav synthesize first)")
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise DepthTrainingSetError(f"{path}: not an npz file ({error})") from error
    with archive:
        missing = [k for k in TRAINING_SET_KEYS if k not in archive.files]
        if missing:
            raise DepthTrainingSetError(
                f"{path}: missing key(s) {missing}; expected a depth training set of "
                "lflh uav synthesize"
            )
        arrays = {k: np.asarray(archive[k]) for k in TRAINING_SET_KEYS}
    settings = json.loads(str(arrays["settings"]))
    try:
        planner = DepthPlannerConfig.from_dict(settings["synthesis"]["planner"])
    except (KeyError, TypeError, ValueError) as error:
        raise DepthTrainingSetError(f"{path}: settings hold no planner input ({error})") from error
    count, plans = arrays["depth"].shape[0], arrays["plan_positions"].shape[0]
    times = arrays["plan_times"].shape[0]
    expected = {
        "depth": (count, *planner.input_shape),
        "local_goals": (count, 3),
        "velocities": (count, 3),
        "angular_velocities": (count, 3),
        "plan_index": (count,),
        "plan_positions": (plans, times, 3),
        "plan_velocities": (plans, times, 3),
    }
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise DepthTrainingSetError(
                f"{path}: key {key!r} has shape {arrays[key].shape}, expected {shape}"
            )
    index = arrays["plan_index"]
    if count == 0 or index.min() < 0 or index.max() >= plans:
        raise DepthTrainingSetError(f"{path}: plan_index must index plan_positions' {plans} plans")
    if arrays["plan_times"].max() > planner.duration + 1e-9:
        raise DepthTrainingSetError(
            f"{path}: plans run {arrays['plan_times'].max():.3f} s, longer than the "
            f"planner's spline ({planner.duration:.3f} s)"
        )

    def f32(key: str) -> torch.Tensor:
        return torch.as_tensor(arrays[key], dtype=torch.float32)

    return DepthTrainingSet(
        depth=torch.as_tensor(arrays["depth"].astype(np.float16)),
        local_goals=f32("local_goals"),
        velocities=f32("velocities"),
        angular_velocities=f32("angular_velocities"),
        plan_index=index.astype(np.int64),
        plan_times=arrays["plan_times"].astype(np.float64),
        plan_positions=f32("plan_positions"),
        plan_velocities=f32("plan_velocities"),
        planner=planner,
        settings=settings,
    )


_MIRROR = torch.tensor([1.0, -1.0, 1.0])
_MIRROR_PSEUDO = torch.tensor([-1.0, 1.0, -1.0])


class _Batches:
    """Tensors of one split and the loss of f_theta on them."""

    def __init__(self, data: DepthTrainingSet, rows: np.ndarray, config: DepthPlannerConfig):
        self.depth = data.depth[rows]
        self.goals = data.local_goals[rows]
        self.velocities = data.velocities[rows]
        self.omegas = data.angular_velocities[rows]
        plans = torch.as_tensor(data.plan_index[rows])
        self.positions = data.plan_positions[plans]
        self.plan_velocities = data.plan_velocities[plans]
        n, dt = config.num_control_points, config.knot_span
        self.position_map = torch.as_tensor(
            bspline.sample_matrix(data.plan_times, n, dt), dtype=torch.float32
        )
        self.velocity_map = torch.as_tensor(
            bspline.sample_matrix(data.plan_times, n, dt, 1), dtype=torch.float32
        )
        self.jerk_map = torch.as_tensor(bspline.difference_matrix(n, 3), dtype=torch.float32)
        self.max_depth = config.max_depth

    def __len__(self) -> int:
        return self.depth.shape[0]

    def loss(
        self,
        network: DepthPlanner,
        index: torch.Tensor,
        training: DepthPlannerTrainingConfig,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loss, mean squared position error, mean squared velocity error); with a
        ``generator``, augmented."""
        depth = self.depth[index].float()[:, None]
        goals, velocities, omegas = self.goals[index], self.velocities[index], self.omegas[index]
        positions, plan_velocities = self.positions[index], self.plan_velocities[index]
        if generator is not None:
            flip = torch.rand(len(index), generator=generator) < training.flip_fraction
            depth = torch.where(flip[:, None, None, None], depth.flip(-1), depth)
            vector = torch.where(flip[:, None], _MIRROR, 1.0)
            pseudo = torch.where(flip[:, None], _MIRROR_PSEUDO, 1.0)
            goals, velocities, omegas = goals * vector, velocities * vector, omegas * pseudo
            positions = positions * vector[:, None]
            plan_velocities = plan_velocities * vector[:, None]
            if training.depth_noise_std > 0.0:
                noise = training.depth_noise_std * torch.randn(depth.shape, generator=generator)
                returns = depth < self.max_depth
                depth = torch.where(returns, (depth + noise).clamp(1e-3, self.max_depth), depth)
        control_points = network(depth, goals, velocities, omegas)
        position_error = ((self.position_map @ control_points - positions) ** 2).sum(-1).mean()
        velocity_error = (
            ((self.velocity_map @ control_points - plan_velocities) ** 2).sum(-1).mean()
        )
        jerk = ((self.jerk_map @ control_points) ** 2).sum(-1).mean()
        loss = (
            position_error
            + training.velocity_weight * velocity_error
            + training.smoothness_weight * jerk
        )
        return loss, position_error, velocity_error

    def evaluate(
        self, network: DepthPlanner, training: DepthPlannerTrainingConfig
    ) -> tuple[float, float, float]:
        """Held-out (loss, position RMSE m, velocity RMSE m/s), unaugmented."""
        totals = np.zeros(3)
        with torch.no_grad():
            for start in range(0, len(self), 512):
                index = torch.arange(start, min(start + 512, len(self)))
                terms = self.loss(network, index, training)
                totals += np.array([t.item() for t in terms]) * len(index)
        loss, position, velocity = totals / max(len(self), 1)
        return float(loss), float(np.sqrt(position)), float(np.sqrt(velocity))


def split_plans(plan_index: np.ndarray, held_out_fraction: float) -> np.ndarray:
    """Boolean mask of the held-out samples: those of the last ``held_out_fraction`` of
    the plans present."""
    plans = np.unique(plan_index)
    held_out_plans = plans[int(round(len(plans) * (1.0 - held_out_fraction))) :]
    return np.isin(plan_index, held_out_plans)


def held_out_errors(
    network: DepthPlanner,
    data: DepthTrainingSet,
    training: DepthPlannerTrainingConfig = DepthPlannerTrainingConfig(),  # noqa: B008
    blank_image: bool = False,
) -> tuple[float, float, float]:
    """(loss, position RMSE m, velocity RMSE m/s) of ``network`` on ``data``'s held-out
    split (:func:`split_plans`), unaugmented; with ``blank_image`` every pixel reads
    ``max_depth`` (nothing seen): how much the network's plans rest on its image."""
    rows = np.flatnonzero(split_plans(data.plan_index, training.held_out_fraction))
    batches = _Batches(data, rows, network.config)
    if blank_image:
        batches.depth = torch.full_like(batches.depth, network.config.max_depth)
    network.eval()
    return batches.evaluate(network, training)


def train_depth_planner(
    data_dir: str | os.PathLike,
    out_path: str | os.PathLike,
    training: DepthPlannerTrainingConfig | None = None,
    resume: bool = False,
    progress: bool = True,
    command: str | None = None,
) -> Path:
    """Behaviour cloning on ``data_dir/training_set.npz``; writes ``out_path``, its log
    ``.csv``, checkpoint ``.ckpt`` and card ``.json``; returns ``out_path``. The planner's
    input configuration is the training set's.

    Runs on one torch thread: on the shared 2-core machine a training step of 128 samples
    took 0.15 s on one thread and 0.4-1.4 s on two (bench_uav_synthesis.py).
    """
    with torch_single_thread():
        return _train_depth_planner(data_dir, out_path, training, resume, progress, command)


def _train_depth_planner(
    data_dir: str | os.PathLike,
    out_path: str | os.PathLike,
    training: DepthPlannerTrainingConfig | None,
    resume: bool,
    progress: bool,
    command: str | None,
) -> Path:
    started = time.perf_counter()
    training = training or DepthPlannerTrainingConfig()
    set_path = Path(data_dir) / "training_set.npz"
    data = load_depth_training_set(data_dir)
    planner_config = data.planner
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    checkpoint_path = out_path.with_name(out_path.name + ".ckpt")
    log_path = out_path.with_suffix(".csv")

    held_out = split_plans(data.plan_index, training.held_out_fraction)
    if held_out.all() or not held_out.any():
        raise DepthTrainingSetError(
            f"{set_path}: {len(np.unique(data.plan_index))} plan(s) cannot be split into "
            f"training and held-out sets (held_out_fraction {training.held_out_fraction})"
        )
    train = _Batches(data, np.flatnonzero(~held_out), planner_config)
    test = _Batches(data, np.flatnonzero(held_out), planner_config)

    torch.manual_seed(training.seed)
    network = DepthPlanner(planner_config)
    optimizer = torch.optim.Adam(network.parameters(), lr=training.learning_rate)
    generator = torch.Generator().manual_seed(training.seed)
    signature = {"training": asdict(training), "config": planner_config.to_dict()}
    signature["training"].pop("epochs")
    signature["training_set_sha256"] = data_record(set_path)["sha256"]
    epoch, earlier_sessions = resume_or_start(
        checkpoint_path if resume else None,
        signature,
        network,
        optimizer,
        generator,
        log_path,
        DepthTrainingSetError(
            f"{checkpoint_path}: checkpoint comes from another configuration or "
            "training set; train afresh without --resume"
        ),
    )
    session = new_session(command, epoch)

    def sessions_so_far() -> list[dict]:
        session.update(
            epochs=[session["epochs"][0], epoch], wall_time_s=time.perf_counter() - started
        )
        return [*earlier_sessions, session]

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=training.epochs, initial=epoch, desc="uav planner train", unit="epoch")
    count = len(train)
    while epoch < training.epochs:
        network.train()
        order = torch.randperm(count, generator=generator)
        total = 0.0
        for start in range(0, count, training.batch_size):
            index = order[start : start + training.batch_size]
            loss, _, _ = train.loss(network, index, training, generator)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(index)
        network.eval()
        held_out_loss, position_rmse, velocity_rmse = test.evaluate(network, training)
        new = not log_path.exists()
        with open(log_path, "a", newline="") as handle:
            writer = csv.writer(handle)
            if new:
                writer.writerow(LOG_COLUMNS)
            writer.writerow([epoch, total / count, held_out_loss, position_rmse, velocity_rmse])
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
            bar.set_postfix(held_out=f"{held_out_loss:.4f}", pos_rmse=f"{position_rmse:.3f}")
    if bar is not None:
        bar.close()
    save_depth_planner(
        out_path,
        network,
        {"data": str(data_dir), "training": asdict(training), "samples": int(count)},
    )
    write_model_card(
        out_path,
        "planner",
        sessions=sessions_so_far(),
        data={"training_set": data_record(set_path)},
        settings={
            "training": asdict(training),
            "model": planner_config.to_dict(),
            "robot": "quadrotor",
            "train_samples": int(count),
            "held_out_samples": int(len(test)),
        },
        upstream=_upstream(data.settings),
        loss=_loss_curve(log_path),
    )
    return out_path


def _upstream(settings: dict) -> dict:
    """The training set's settings and the card of the hallucinator that rendered it."""
    hallucinator = None
    if "hallucinator" in settings:
        hallucinator = upstream_card(settings["hallucinator"], settings.get("hallucinator_sha256"))
    return {"training_set": settings, "hallucinator": hallucinator}


def _loss_curve(log_path: Path) -> dict:
    """The card's ``loss_curve``: first and last rows of ``PLANNER.csv``."""
    with open(log_path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return loss_curve(
        log_path.name,
        "position MSE (m^2) + velocity MSE ((m/s)^2) + jerk residual (m^2) of the sampled "
        "B-spline against the plan; train with augmentation, held-out without",
        [{"loss": float(row["train_loss"])} for row in rows],
        [
            {
                "loss": float(row["held_out_loss"]),
                "position_rmse_m": float(row["held_out_position_rmse_m"]),
                "velocity_rmse_mps": float(row["held_out_velocity_rmse_mps"]),
            }
            for row in rows
        ],
    )
