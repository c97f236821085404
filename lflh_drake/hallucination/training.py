"""Training and evaluation of the hallucination function g_psi (LfLH Eqn. 1).

Each step samples one obstacle set per plan from g_psi, re-plans every plan among its
obstacles with the differentiable Ego-Planner, and descends

    recon(plan, re-plan) + lambda_prior * prior + lambda_collision * collision.

The robot (Jackal 2D, quadrotor 3D) and with it every robot-specific number come from the
plans file (:mod:`lflh_drake.hallucination.setups`); this module is the same for both.

Artefacts in the output folder:

- ``checkpoint.pt``: everything needed to resume (model, optimiser, epoch, step inside the
  epoch, shuffling order, random states), written atomically every ``checkpoint_every``
  steps and at the end of every epoch;
- ``log.csv``: one row per epoch and split with every loss term and the failed solves;
- ``hallucinator.pt``: the trained g_psi with its configurations and provenance;
- ``hallucinator.json``: its model card (:mod:`lflh_drake.models.cards`), rewritten by a
  resumed training.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from lflh_drake.ego_planner import EgoPlanner, EgoPlannerConfig, ego_plan, plan_targets
from lflh_drake.hallucination.losses import (
    collision_loss,
    cross_track_errors,
    ellipse_distances,
    exact_ellipse_distances,
    footprint_gaps,
    prior_loss,
    reconstruction_errors,
)
from lflh_drake.hallucination.model import (
    HallucinationConfig,
    HallucinationEncoder,
    plan_positions,
    plan_tangents,
)
from lflh_drake.hallucination.setups import (
    load_plans_for,
    model_plans,
    setup_for_robot,
)
from lflh_drake.io import atomic_torch_save, load_torch_artefact
from lflh_drake.models.cards import file_sha256, loss_curve, new_session, write_model_card

HALLUCINATOR_FORMAT = "lflh-hallucinator-v1"
LOG_FIELDS = (
    "epoch",
    "split",
    "loss",
    "reconstruction",
    "prior",
    "collision",
    "failed_solves",
    "samples",
)


class CheckpointError(ValueError):
    """A checkpoint or hallucinator file that does not fit the run or the code."""


def _describe(config: dict) -> str:
    return f"{config.get('dim', 2)}D {config.get('robot', 'jackal')}"


@dataclass(frozen=True)
class TrainingConfig:
    """Optimisation settings of ``lflh hallucinate train``."""

    epochs: int = 60
    batch_size: int = 32
    learning_rate: float = 1e-3
    held_out_fraction: float = 0.1
    seed: int = 0
    max_plans: int | None = None  # use at most this many plans (before the split)
    checkpoint_every: int = 25  # steps

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.checkpoint_every < 1:
            raise ValueError("epochs, batch_size and checkpoint_every must be >= 1")
        if not 0.0 < self.held_out_fraction < 1.0:
            raise ValueError(f"held_out_fraction must be in (0, 1), got {self.held_out_fraction}")
        if not self.learning_rate > 0.0:
            raise ValueError("learning_rate must be > 0")


@dataclass
class PlanTensors:
    """A plan batch with the decoder's boundary conditions, as float64 tensors."""

    plans: torch.Tensor  # (B, N, C): the model's plans (C = 5 in 2D, 9 in 3D)
    start_state: torch.Tensor  # (B, 3, D)
    goal: torch.Tensor  # (B, D)
    target_positions: torch.Tensor  # (B, N, D)
    target_velocities: torch.Tensor  # (B, N, D)

    @classmethod
    def from_plans(cls, plans: np.ndarray) -> PlanTensors:
        problems = plan_targets(plans)
        return cls(
            plans=torch.as_tensor(plans, dtype=torch.float64),
            start_state=torch.as_tensor(problems.start_state, dtype=torch.float64),
            goal=torch.as_tensor(problems.goal, dtype=torch.float64),
            target_positions=torch.as_tensor(problems.positions, dtype=torch.float64),
            target_velocities=torch.as_tensor(problems.velocities, dtype=torch.float64),
        )

    def __len__(self) -> int:
        return self.plans.shape[0]

    def subset(self, index: np.ndarray | torch.Tensor) -> PlanTensors:
        index = torch.as_tensor(index, dtype=torch.long)
        return PlanTensors(*(getattr(self, f.name)[index] for f in dataclasses.fields(self)))


@dataclass
class LossTerms:
    loss: torch.Tensor
    reconstruction: torch.Tensor
    prior: torch.Tensor
    collision: torch.Tensor
    failed_solves: int
    samples: int


def hallucination_losses(
    encoder: HallucinationEncoder,
    planner: EgoPlanner,
    batch: PlanTensors,
    generator: torch.Generator | None = None,
    collision_scale: float = 1.0,
) -> LossTerms:
    """The loss of Eqn. (1) on one batch, one sampled obstacle set per plan.

    ``collision_scale`` multiplies lambda_collision (the ramp over training).
    """
    config = encoder.config
    distribution = encoder(batch.plans)
    centers, semi_axes = distribution.sample(generator)
    mask = torch.ones(centers.shape[:2], dtype=torch.float64)
    positions, velocities, valid = ego_plan(
        planner, batch.start_state, batch.goal, centers, semi_axes, mask
    )
    errors = reconstruction_errors(
        positions,
        velocities,
        batch.target_positions,
        batch.target_velocities,
        config.velocity_weight,
    )
    valid = valid.bool()
    reconstruction = errors[valid].mean() if valid.any() else errors.sum() * 0.0
    recorded_positions = plan_positions(batch.plans)
    prior = prior_loss(distribution, centers, recorded_positions, config).mean()
    collision = collision_loss(
        recorded_positions if config.footprint is None else batch.plans[..., :3],
        centers,
        semi_axes,
        config.clearance + config.collision_margin,
        config.pair_collision_weight,
        config.footprint,
    ).mean()
    loss = (
        reconstruction
        + config.lambda_prior * prior
        + collision_scale * config.lambda_collision * collision
    )
    return LossTerms(
        loss=loss,
        reconstruction=reconstruction,
        prior=prior,
        collision=collision,
        failed_solves=int((~valid).sum()),
        samples=len(batch),
    )


def _run_signature(
    plans_digest: str,
    model: HallucinationConfig,
    decoder: EgoPlannerConfig,
    training: TrainingConfig,
) -> dict:
    """What must match for a checkpoint to be resumed (epochs may grow)."""
    training_values = asdict(training)
    training_values.pop("epochs")
    return {
        "plans_sha256": plans_digest,
        "model": model.to_dict(),
        "decoder": asdict(decoder),
        "training": training_values,
    }


def split_indices(count: int, held_out_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic (train, held-out) split; plans overlap in time, so the held-out set is
    one contiguous block at the end of the run rather than a random sample."""
    held_out = max(1, int(round(count * held_out_fraction)))
    if held_out >= count:
        raise ValueError(f"{count} plans are too few to hold out {held_out_fraction:.0%}")
    return np.arange(count - held_out), np.arange(count - held_out, count)


def _append_log(path: Path, rows: list[dict]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=LOG_FIELDS)
        if new:
            writer.writeheader()
        writer.writerows(rows)


def _evaluate_split(
    encoder: HallucinationEncoder,
    planner: EgoPlanner,
    data: PlanTensors,
    batch_size: int,
    seed: int,
) -> dict:
    generator = torch.Generator().manual_seed(seed)
    totals = {"loss": 0.0, "reconstruction": 0.0, "prior": 0.0, "collision": 0.0}
    failed = 0
    with torch.no_grad():
        for start in range(0, len(data), batch_size):
            batch = data.subset(np.arange(start, min(start + batch_size, len(data))))
            terms = hallucination_losses(encoder, planner, batch, generator)
            for key in totals:
                totals[key] += getattr(terms, key).item() * len(batch)
            failed += terms.failed_solves
    row = {key: value / len(data) for key, value in totals.items()}
    row.update(failed_solves=failed, samples=len(data))
    return row


def train_hallucinator(
    plans_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    model_config: HallucinationConfig | None = None,
    decoder_config: EgoPlannerConfig | None = None,
    training: TrainingConfig | None = None,
    resume: bool = False,
    progress: bool = True,
    command: str | None = None,
) -> Path:
    """Train g_psi on a ``plans.npz``; returns the path of ``hallucinator.pt``.

    The plans file says which robot it is; ``model_config`` and ``decoder_config`` default
    to that robot's (:data:`~lflh_drake.hallucination.setups.SETUPS`), and a given
    ``model_config`` of another robot is refused (``ConfigurationMismatchError``).
    With ``resume``, continues from ``out_dir/checkpoint.pt`` if it exists; a checkpoint of
    another configuration or plans file is refused with a :class:`CheckpointError`.
    ``command`` is the command line recorded in the model card (default: this process's).
    """
    started = time.perf_counter()
    setup, dataset = load_plans_for(plans_path, model_config, "the model configuration")
    model_config = model_config or setup.model
    decoder_config = decoder_config or setup.decoder
    if decoder_config.dim != model_config.dim:
        raise ValueError(
            f"decoder_config.dim = {decoder_config.dim}, the model's dim = {model_config.dim}"
        )
    # The decoder's threads set the process's share of the CPU (one for the quadrotor).
    torch.set_num_threads(decoder_config.num_threads)
    training = training or TrainingConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoint_path = out_dir / "checkpoint.pt"
    log_path = out_dir / "log.csv"
    recorded = dataset.plans
    if training.max_plans is not None:
        recorded = recorded[: training.max_plans]
    plans = model_plans(recorded, model_config, str(plans_path))
    signature = _run_signature(file_sha256(plans_path), model_config, decoder_config, training)

    torch.manual_seed(training.seed)
    encoder = HallucinationEncoder(model_config).double()
    optimizer = torch.optim.Adam(encoder.parameters(), lr=training.learning_rate)
    generator = torch.Generator().manual_seed(training.seed)
    shuffle_rng = np.random.default_rng(training.seed)
    epoch, step_in_epoch, order = 0, 0, None
    earlier_sessions: list[dict] = []
    if resume and checkpoint_path.exists():
        state = torch.load(checkpoint_path, weights_only=False)
        checkpoint_model = state["signature"]["model"]
        if _describe(checkpoint_model) != _describe(signature["model"]):
            raise CheckpointError(
                f"{checkpoint_path}: a checkpoint of a {_describe(checkpoint_model)} "
                f"hallucinator; {plans_path} holds {setup.description} for a "
                f"{_describe(signature['model'])} one; use another --out or drop --resume"
            )
        if state["signature"] != signature:
            differing = [k for k in signature if state["signature"].get(k) != signature[k]]
            raise CheckpointError(
                f"{checkpoint_path}: checkpoint comes from another configuration "
                f"(differs in {differing}); use another --out or drop --resume"
            )
        encoder.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        generator.set_state(state["generator"])
        shuffle_rng.bit_generator.state = state["shuffle_rng"]
        epoch, step_in_epoch, order = state["epoch"], state["step_in_epoch"], state["order"]
        earlier_sessions = state.get("sessions", [])
    elif log_path.exists():
        log_path.unlink()  # a fresh run starts a fresh log

    planner = EgoPlanner(decoder_config)
    train_index, held_out_index = split_indices(len(plans), training.held_out_fraction)
    all_data = PlanTensors.from_plans(plans)
    train_data, held_out_data = all_data.subset(train_index), all_data.subset(held_out_index)
    steps_per_epoch = int(np.ceil(len(train_data) / training.batch_size))
    session = new_session(command, epoch)

    def sessions_so_far(next_epoch: int) -> list[dict]:
        session.update(
            epochs=[session["epochs"][0], next_epoch],
            wall_time_s=time.perf_counter() - started,
        )
        return [*earlier_sessions, session]

    def save_checkpoint(next_epoch: int, next_step: int, next_order) -> None:
        atomic_torch_save(
            checkpoint_path,
            {
                "signature": signature,
                "model": encoder.state_dict(),
                "optimizer": optimizer.state_dict(),
                "generator": generator.get_state(),
                "shuffle_rng": shuffle_rng.bit_generator.state,
                "epoch": next_epoch,
                "step_in_epoch": next_step,
                "order": next_order,
                "sessions": sessions_so_far(next_epoch),
            },
        )

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=training.epochs * steps_per_epoch,
            initial=epoch * steps_per_epoch + step_in_epoch,
            desc="hallucinate train",
            unit="step",
        )
    while epoch < training.epochs:
        progress_fraction = epoch / max(training.epochs - 1, 1)
        collision_scale = 1.0 + (model_config.collision_ramp - 1.0) * progress_fraction
        if order is None:
            order = shuffle_rng.permutation(len(train_data))
        totals = {"loss": 0.0, "reconstruction": 0.0, "prior": 0.0, "collision": 0.0}
        failed = samples = 0
        for step in range(step_in_epoch, steps_per_epoch):
            batch = train_data.subset(
                order[step * training.batch_size : (step + 1) * training.batch_size]
            )
            terms = hallucination_losses(encoder, planner, batch, generator, collision_scale)
            optimizer.zero_grad()
            terms.loss.backward()
            torch.nn.utils.clip_grad_norm_(encoder.parameters(), 10.0)
            optimizer.step()
            for key in totals:
                totals[key] += getattr(terms, key).item() * terms.samples
            failed += terms.failed_solves
            samples += terms.samples
            if bar is not None:
                bar.update(1)
                bar.set_postfix(recon=f"{terms.reconstruction.item():.3f}", failed=failed)
            if (step + 1) % training.checkpoint_every == 0 and step + 1 < steps_per_epoch:
                save_checkpoint(epoch, step + 1, order)
        train_row = {key: value / max(samples, 1) for key, value in totals.items()}
        train_row.update(epoch=epoch, split="train", failed_solves=failed, samples=samples)
        held_out_row = _evaluate_split(
            encoder, planner, held_out_data, training.batch_size, training.seed + 1
        )
        held_out_row.update(epoch=epoch, split="held_out")
        _append_log(log_path, [train_row, held_out_row])
        epoch, step_in_epoch, order = epoch + 1, 0, None
        save_checkpoint(epoch, 0, None)
    if bar is not None:
        bar.close()
    out_path = out_dir / "hallucinator.pt"
    save_hallucinator(
        out_path,
        encoder,
        decoder_config,
        provenance={
            "plans": str(plans_path),
            "plans_sha256": signature["plans_sha256"],
            "robot": model_config.robot,
            "max_speed": dataset.max_speed,
            "plans_seed": dataset.seed,
            "training": asdict(training),
            "train_plans": len(train_data),
            "held_out_plans": len(held_out_data),
        },
    )
    write_model_card(
        out_path,
        "hallucinator",
        sessions=sessions_so_far(epoch),
        data={"plans": {"path": str(plans_path), "sha256": signature["plans_sha256"]}},
        settings={
            "training": asdict(training),
            "model": model_config.to_dict(),
            "decoder": asdict(decoder_config),
            "train_plans": len(train_data),
            "held_out_plans": len(held_out_data),
        },
        upstream={"plans": dataset.settings},
        loss=_loss_curve(log_path),
    )
    return out_path


def _loss_curve(log_path: Path) -> dict:
    """The card's ``loss_curve``: first and last ``log.csv`` rows of each split."""
    with open(log_path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    counts = ("failed_solves", "samples")
    by_split = {
        split: [
            {
                key: (int if key in counts else float)(row[key])
                for key in LOG_FIELDS
                if key not in ("epoch", "split")
            }
            for row in rows
            if row["split"] == split
        ]
        for split in ("train", "held_out")
    }
    return loss_curve(
        log_path.name,
        "Eqn. (1) per plan: loss = reconstruction + weighted prior and collision terms",
        by_split["train"],
        by_split["held_out"],
    )


def save_hallucinator(
    path: str | os.PathLike,
    encoder: HallucinationEncoder,
    decoder_config: EgoPlannerConfig,
    provenance: dict,
) -> None:
    atomic_torch_save(
        Path(path),
        {
            "format": HALLUCINATOR_FORMAT,
            "model_config": encoder.config.to_dict(),
            "decoder_config": asdict(decoder_config),
            "state_dict": {k: v.float() for k, v in encoder.state_dict().items()},
            "provenance": provenance,
        },
    )


@dataclass
class Hallucinator:
    """A trained g_psi with the decoder configuration it was trained with."""

    encoder: HallucinationEncoder
    decoder_config: EgoPlannerConfig
    provenance: dict


def load_hallucinator(path: str | os.PathLike) -> Hallucinator:
    """Load a ``hallucinator.pt``; errors name the file and what is wrong."""
    payload = load_torch_artefact(path, HALLUCINATOR_FORMAT, "hallucinator", CheckpointError)
    try:
        model_config = HallucinationConfig.from_dict(payload["model_config"])
        decoder_config = EgoPlannerConfig(**payload["decoder_config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"{path}: unusable configuration ({error})") from error
    setup_for_robot(model_config.robot)  # a robot this code knows
    encoder = HallucinationEncoder(model_config).double()
    try:
        encoder.load_state_dict({k: v.double() for k, v in payload["state_dict"].items()})
    except RuntimeError as error:
        raise CheckpointError(
            f"{path}: weights do not fit the configuration stored with them ({error})"
        ) from error
    encoder.eval()
    return Hallucinator(encoder, decoder_config, payload.get("provenance", {}))


def evaluate_hallucinator(
    hallucinator: Hallucinator,
    dataset,
    max_plans: int | None = None,
    seed: int = 0,
    batch_size: int = 64,
    progress: bool = False,
) -> dict:
    """The metrics of ``lflh hallucinate eval`` over the plans of ``dataset`` (a loaded
    plans file of the hallucinator's robot).

    One obstacle set is sampled per plan; the decoder re-plans among it and, for the
    baseline, without obstacles. Errors are measured at the model's plan points (every
    ``plan_stride``-th recorded point); cross-track errors are the part normal to the
    plan's direction of travel (:func:`~lflh_drake.hallucination.model.plan_tangents`).
    A set is valid when every recorded point of the plan keeps the clearance c from it
    (with ``config.footprint``: when the robot's box at every pose keeps c from it, as the
    synthesis' footprint filter tests it).

    How close the obstacles come, by the true distance (:func:`exact_ellipse_distances`;
    percentiles over plans):

    - ``decoder_sink_p50_m``, ``decoder_sink_p90_m``: the decoder's safety distance minus
      the nearest distance from the re-plan to the set, over solved plans and the samples
      more than two knot spans (0.5 s) from its pinned ends: how deep the re-plans sink
      into their clearance where the decoder could keep it (< 0: they stay outside);
    - ``obstacle_distance_p10_m``, ``obstacle_distance_p50_m``: the nearest distance from
      the recorded plan's centre line to the set;
    - 2D only: ``footprint_gap_p10_m``, ``footprint_gap_p50_m``, the same from the robot's
      box (:func:`footprint_gaps`); ``centre_valid_fraction`` and
      ``footprint_valid_fraction``, the share of sets the synthesis filters of the
      ``authors`` and ``tight`` presets (:data:`lflh_drake.synthesis.SYNTHESIS_PRESETS`:
      0.5 m from the centre line, 5 cm from the box) keep.
    """
    recorded = dataset.plans if max_plans is None else dataset.plans[:max_plans]
    plans = model_plans(recorded, hallucinator.encoder.config, "plans")
    data = PlanTensors.from_plans(plans)
    planner = EgoPlanner(hallucinator.decoder_config)
    config = hallucinator.encoder.config
    planar = config.dim == 2  # a footprint is 2D only (HallucinationConfig)
    if planar:
        from lflh_drake.geometry import Obstacles2D
        from lflh_drake.synthesis import SYNTHESIS_PRESETS, clear_of_plan

        filters = {key: SYNTHESIS_PRESETS[key] for key in ("authors", "tight")}
        if config.footprint is not None:  # the model's own validity: its box at its c
            own = dataclasses.replace(filters["tight"], footprint=config.footprint)
    generator = torch.Generator().manual_seed(seed)
    sums = {"recon": 0.0, "base": 0.0, "recon_cross": 0.0, "base_cross": 0.0}
    valid_sets = points = solved = failed = 0
    kept = {key: 0 for key in ("authors", "tight")}
    # The re-plan's samples the decoder can move: two knot spans from its pinned start
    # (position, velocity, acceleration) and end (position). An obstacle beside the first
    # 0.5 s cannot push the plan, so it would count as sinking whatever the decoder.
    decoder = hallucinator.decoder_config
    span = 2.0 * decoder.knot_span
    times = torch.as_tensor(decoder.sample_times)
    movable = (times >= span - 1e-9) & (times <= decoder.horizon - span + 1e-9)
    nearest: dict[str, list[np.ndarray]] = {"sink": [], "plan": [], "box": []}
    starts = range(0, len(data), batch_size)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="hallucinate eval", unit="batch")
    with torch.no_grad():
        for start in starts:
            batch = data.subset(np.arange(start, min(start + batch_size, len(data))))
            centers, semi_axes = hallucinator.encoder(batch.plans).sample(generator)
            ones = torch.ones(centers.shape[:2], dtype=torch.float64)
            positions, _, valid = ego_plan(
                planner, batch.start_state, batch.goal, centers, semi_axes, ones
            )
            base_positions, _, base_valid = ego_plan(
                planner, batch.start_state, batch.goal, centers, semi_axes, ones * 0.0
            )
            both = (valid.bool() & base_valid.bool()).numpy()
            failed += int((~both).sum())
            tangents = plan_tangents(batch.plans)
            target = batch.target_positions
            for key, estimate in (("recon", positions), ("base", base_positions)):
                error = (estimate - target).pow(2).sum(-1)[both]
                sums[key] += float(error.sum())
                cross = cross_track_errors(estimate, target, tangents)[both]
                sums[f"{key}_cross"] += float(cross.pow(2).sum())
            points += int(both.sum()) * target.shape[1]
            solved += int(both.sum())
            index = slice(start, start + len(batch))
            recorded_plans = torch.as_tensor(recorded[index], dtype=torch.float64)
            recorded_points = plan_positions(recorded_plans)
            if config.footprint is None:
                clearance = ellipse_distances(recorded_points, centers, semi_axes)
                valid_sets += int((clearance.amin(dim=(1, 2)) >= config.clearance).sum())
            decoded = exact_ellipse_distances(positions[:, movable], centers, semi_axes)
            decoded = decoded.amin(dim=(1, 2))
            nearest["sink"].append((hallucinator.decoder_config.clearance - decoded)[both].numpy())
            exact = exact_ellipse_distances(recorded_points, centers, semi_axes)
            nearest["plan"].append(exact.amin(dim=(1, 2)).numpy())
            if planar:
                box = filters["tight"].footprint
                gaps = footprint_gaps(recorded_plans[..., :3], box, centers, semi_axes)
                nearest["box"].append(gaps.amin(dim=(1, 2)).numpy())
                for plan, c, s in zip(
                    recorded[index], centers.numpy(), semi_axes.numpy(), strict=True
                ):
                    obstacles = Obstacles2D(c, s, np.zeros(len(c)))
                    for key, synthesis in filters.items():
                        kept[key] += clear_of_plan(plan, obstacles, synthesis, synthesis.clearance)
                    if config.footprint is not None:
                        valid_sets += clear_of_plan(plan, obstacles, own, config.clearance)
    if points == 0:
        raise RuntimeError("every decoder solve failed; no metrics can be computed")
    sink, plan_distance = np.concatenate(nearest["sink"]), np.concatenate(nearest["plan"])
    metrics = {
        "recon_rmse_m": float(np.sqrt(sums["recon"] / points)),
        "no_obstacle_rmse_m": float(np.sqrt(sums["base"] / points)),
        "recon_cross_track_rmse_m": float(np.sqrt(sums["recon_cross"] / points)),
        "no_obstacle_cross_track_rmse_m": float(np.sqrt(sums["base_cross"] / points)),
        "valid_fraction": valid_sets / len(data),
        "n_plans": len(data),
        "n_solved": solved,
        "failed_solves": failed,
        "decoder_sink_p50_m": float(np.percentile(sink, 50)),
        "decoder_sink_p90_m": float(np.percentile(sink, 90)),
        "obstacle_distance_p10_m": float(np.percentile(plan_distance, 10)),
        "obstacle_distance_p50_m": float(np.percentile(plan_distance, 50)),
    }
    if planar:
        box_gap = np.concatenate(nearest["box"])
        metrics.update(
            footprint_gap_p10_m=float(np.percentile(box_gap, 10)),
            footprint_gap_p50_m=float(np.percentile(box_gap, 50)),
            centre_valid_fraction=kept["authors"] / len(data),
            footprint_valid_fraction=kept["tight"] / len(data),
        )
    return metrics
