"""How close obstacles come in f_theta's training set and in BARN closed-loop runs.

    python benchmarks/bench_clearance_distribution.py                      # shipped jackal-2.0
    python benchmarks/bench_clearance_distribution.py --training-set DIR/training_set.npz \\
        --weights DIR/planner.pt --indices 0:300:10 --out out/clearance

The training set is a ``training_set.npz`` of ``lflh synthesize`` (``--training-set``),
or one synthesized here, into a temporary folder, from ``--plans`` and ``--hallucinator``
(default: the shipped jackal-2.0 hallucinator on the plans its card names) with the
``--synthesis`` preset. The BARN side runs the LfLH planner (``--weights``,
``--deployment``, default full) on a BARN world slice, challenge protocol, one trial each,
through :func:`lflh_drake.diagrams.closed_loop_ugv.run_episode`, and recomputes from the
logged 50 Hz trajectory and the world's cylinders what the robot met at each control step.

Three quantities, side by side as percentiles and binned fractions:

- **footprint, along the plan**: the smallest gap (m) between the robot's outer box
  (``JACKAL.footprint``, 0.508 x 0.430 m, the box planners keep clear) and any obstacle,
  over the 2.5 s plan (training: the sample's plan and its obstacle set; BARN: the next
  2.5 s of the driven path from each control step, the plan the robot did fly);
- **footprint, now**: the same gap at the sample's start pose / the control step's pose;
- **centre, along the plan**: the distance from the plan's centre line (the body origin)
  to the nearest obstacle surface, over the same 2.5 s;
- **minimum scan range** (m): the training scan's smallest range / the scan rendered
  without noise at each control step's pose (range max 2.5 m as in training).

Ellipse distances are measured to 128 points of each outline (exact box-point distances;
off by < 1 cm), disc distances exactly. The overlap figure the issue asks for is the
fraction of BARN control steps whose nearest obstacle (footprint, along the plan, and
now) is closer than the training set's 5th percentile. A PNG of the histograms goes to
``--out``. The default (30 worlds, 1500 training samples) takes ~3 minutes on one core.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from lflh_drake.geometry import Obstacles2D, scan_from_pose
from lflh_drake.robots import JACKAL, LidarConfig

PLAN_WINDOW = 125  # 50 Hz samples in a 2.5 s plan (and in the driven window)
CONTROL_STRIDE = 2  # 50 Hz states per 25 Hz control step
PERCENTILES = (1, 5, 10, 25, 50, 75, 90)
BINS = np.array([-np.inf, 0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0, np.inf])
OUTLINE_POINTS = 128


def box_gaps(poses: np.ndarray, points: np.ndarray, footprint: tuple[float, float]) -> np.ndarray:
    """(P, M) exact signed distance (m) from the box at each pose (P, 3) to each point (M, 2):
    positive outside, minus the depth inside (as ``footprint.disc_distances`` with r = 0)."""
    offset = points[None, :, :] - poses[:, None, :2]
    cos_yaw, sin_yaw = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    along = cos_yaw * offset[..., 0] + sin_yaw * offset[..., 1]
    across = -sin_yaw * offset[..., 0] + cos_yaw * offset[..., 1]
    excess = np.stack([np.abs(along), np.abs(across)], axis=-1) - 0.5 * np.asarray(footprint)
    outside = np.linalg.norm(np.maximum(excess, 0.0), axis=-1)
    return outside + np.minimum(excess.max(axis=-1), 0.0)


def ellipse_outlines(centers: np.ndarray, semi_axes: np.ndarray) -> np.ndarray:
    """(K * OUTLINE_POINTS, 2) points on the outlines of axis-aligned ellipses."""
    angle = np.linspace(0.0, 2.0 * np.pi, OUTLINE_POINTS, endpoint=False)
    unit = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return (centers[:, None, :] + semi_axes[:, None, :] * unit[None]).reshape(-1, 2)


def inside_any_ellipse(points: np.ndarray, centers: np.ndarray, semi_axes: np.ndarray):
    """(P,) whether each point lies inside one of the axis-aligned ellipses."""
    scaled = (points[:, None, :] - centers[None]) / semi_axes[None]
    return (np.linalg.norm(scaled, axis=-1) < 1.0).any(axis=1)


# --------------------------------------------------------------------------- training set


def training_distances(path: Path, samples: int, seed: int) -> tuple[dict, dict]:
    """Per training sample: the quantities of the module docstring, and the settings."""
    from lflh_drake.datasets import load_plans

    with np.load(path) as archive:
        scans = archive["scans"]
        plan_index = archive["plan_index"]
        centers_all = archive["obstacle_centers"]
        axes_all = archive["obstacle_semi_axes"]
        settings = json.loads(str(archive["settings"]))
    plans = load_plans(settings["plans"]).plans
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(len(scans), min(samples, len(scans)), replace=False))
    footprint = JACKAL.footprint
    half_diagonal = 0.5 * float(np.hypot(*footprint))
    plan_gap, start_gap, centre_gap = [], [], []
    for row in chosen:
        valid = ~np.isnan(centers_all[row, :, 0])
        centers = centers_all[row, valid].astype(float)
        semi_axes = axes_all[row, valid].astype(float)
        poses = plans[plan_index[row], :PLAN_WINDOW, :3]
        # Only ellipses that can be nearest over the plan or at its start are measured:
        # |p_C - p_B| less the major semi-axis and the box's half-diagonal bounds a gap
        # from below, less the minor semi-axis from above (and the centre distance too).
        reach = np.linalg.norm(poses[:, None, :2] - centers[None], axis=-1)  # (P, K)
        lower = reach - semi_axes.max(axis=1) - half_diagonal
        upper = reach - semi_axes.min(axis=1)
        candidates = (lower.min(axis=0) <= upper.min()) | (lower[0] <= upper[0].min())
        centers, semi_axes = centers[candidates], semi_axes[candidates]
        outline = ellipse_outlines(centers, semi_axes)
        gaps = box_gaps(poses, outline, footprint).min(axis=1)
        # An ellipse that swallows the box has no outline point inside it.
        gaps[inside_any_ellipse(poses[:, :2], centers, semi_axes)] = -1.0
        plan_gap.append(gaps.min())
        start_gap.append(gaps[0])
        centre = np.linalg.norm(poses[:, None, :2] - outline[None], axis=-1).min(axis=1)
        centre[inside_any_ellipse(poses[:, :2], centers, semi_axes)] = -1.0
        centre_gap.append(centre.min())
    values = {
        "footprint_plan": np.array(plan_gap),
        "footprint_now": np.array(start_gap),
        "centre_plan": np.array(centre_gap),
        "min_scan": scans.min(axis=1).astype(float),  # every sample: it costs nothing
    }
    return values, settings


def synthesize_here(args: argparse.Namespace, folder: Path) -> Path:
    """A training set synthesized from the plans and hallucinator (one worker)."""
    from lflh_drake.diagrams.hallucination_synthesis import synthesize_training_set
    from lflh_drake.models import resolve_model
    from lflh_drake.models.cards import card_path, read_model_card
    from lflh_drake.synthesis import SYNTHESIS_PRESETS

    hallucinator = resolve_model(args.hallucinator, "hallucinator")
    plans = args.plans
    if plans is None:  # the plans the hallucinator was trained on, as its card names them
        plans = read_model_card(card_path(hallucinator))["data"]["plans"]["path"]
        if not Path(plans).is_file():
            raise SystemExit(f"{plans} (from {args.hallucinator}'s card) is missing: --plans")
    return synthesize_training_set(
        plans,
        hallucinator,
        folder,
        SYNTHESIS_PRESETS[args.synthesis],
        workers=1,
        seed=args.seed,
        progress=False,
    )


# --------------------------------------------------------------------------- BARN runs


def run_distances(states: np.ndarray, cylinders: np.ndarray, radius: float) -> dict:
    """Per control step of one run (states (T, 6) at 50 Hz: t, x, y, yaw, v, omega)."""
    poses = states[:-1, 1:4]  # the last row is the final state, off the 50 Hz grid
    footprint = JACKAL.footprint
    # Only the 24 cylinders nearest each pose can be its nearest to the box: the box lies
    # within its half-diagonal (0.33 m) of the centre and 24 cylinders of 0.15 m cells
    # reach farther than that.
    centre_distance = np.linalg.norm(poses[:, None, :2] - cylinders[None], axis=-1)
    nearest = np.argpartition(centre_distance, 24, axis=1)[:, :24]
    gaps = np.empty(len(poses))
    for k, pose in enumerate(poses):
        gaps[k] = box_gaps(pose[None], cylinders[nearest[k]], footprint).min() - radius
    centre = centre_distance.min(axis=1) - radius
    # Sliding minimum over the next PLAN_WINDOW samples (the window shrinks at the end).
    padded = np.concatenate([gaps, np.full(PLAN_WINDOW - 1, np.inf)])
    window_gap = np.lib.stride_tricks.sliding_window_view(padded, PLAN_WINDOW).min(axis=1)
    padded = np.concatenate([centre, np.full(PLAN_WINDOW - 1, np.inf)])
    window_centre = np.lib.stride_tricks.sliding_window_view(padded, PLAN_WINDOW).min(axis=1)
    steps = slice(0, len(poses), CONTROL_STRIDE)
    lidar = LidarConfig(
        num_beams=JACKAL.lidar.num_beams,
        angle_min=JACKAL.lidar.angle_min,
        angle_max=JACKAL.lidar.angle_max,
        range_min=JACKAL.lidar.range_min,
        range_max=2.5,
        p_BS=JACKAL.lidar.p_BS,
    )
    scan_min = []
    for pose in poses[steps]:
        near = np.linalg.norm(cylinders - pose[:2], axis=1) < lidar.range_max + 0.5
        discs = Obstacles2D.discs(cylinders[near], radius)
        scan_min.append(scan_from_pose(pose, lidar, discs).min())
    return {
        "footprint_plan": window_gap[steps],
        "footprint_now": gaps[steps],
        "centre_plan": window_centre[steps],
        "min_scan": np.array(scan_min),
    }


def barn_distances(args: argparse.Namespace) -> tuple[dict, list[dict]]:
    from lflh_drake.diagrams.closed_loop_ugv import EpisodeSettings, run_episode
    from lflh_drake.evaluation import parse_indices
    from lflh_drake.worlds.barn import load_world_set

    world_set = load_world_set(args.worlds)
    per_run, outcomes = [], []
    for index in parse_indices(args.indices, len(world_set)):
        settings = EpisodeSettings(
            world_index=index, planner="lflh", weights=args.weights, deployment=args.deployment
        )
        result = run_episode(settings, world_set)
        world = world_set[index]
        cylinders = np.asarray(world.cylinders_xy, dtype=float)
        per_run.append(run_distances(result.states, cylinders, float(world.cylinder_radius)))
        outcomes.append({"world": index, "reason": result.reason, "score": result.score})
    values = {key: np.concatenate([run[key] for run in per_run]) for key in per_run[0]}
    return values, outcomes


# --------------------------------------------------------------------------- report


def print_side_by_side(name: str, training: np.ndarray, barn: np.ndarray) -> None:
    print(f"\n{name}")
    print(f"  {'percentile':>12} {'training':>10} {'BARN':>10}")
    for q in PERCENTILES:
        t_value, b_value = np.percentile(training, q), np.percentile(barn, q)
        print(f"  {q:>12d} {t_value:>10.3f} {b_value:>10.3f}")
    t_hist = np.histogram(training, BINS)[0] / len(training)
    b_hist = np.histogram(barn, BINS)[0] / len(barn)
    print(f"  {'bin (m)':>12} {'training':>10} {'BARN':>10}")
    for low, high, t_share, b_share in zip(BINS[:-1], BINS[1:], t_hist, b_hist, strict=True):
        label = (
            f"< {high:g}"
            if low == -np.inf
            else f">= {low:g}"
            if high == np.inf
            else (f"{low:g}-{high:g}")
        )
        print(f"  {label:>12} {t_share:>10.3f} {b_share:>10.3f}")


def save_png(path: Path, training: dict, barn: dict, labels: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lflh_drake.io import atomic_savefig

    figure, axes = plt.subplots(1, len(labels), figsize=(4.2 * len(labels), 3.4))
    edges = np.linspace(-0.1, 2.5, 53)
    for axis, (key, label) in zip(axes, labels.items(), strict=True):
        for values, name, color in (
            (training[key], "training set", "C0"),
            (barn[key], "BARN runs", "C3"),
        ):
            clipped = np.clip(values, edges[0], edges[-1])
            axis.hist(
                clipped, edges, density=True, histtype="step", lw=1.6, color=color, label=name
            )
        axis.axvline(np.percentile(training[key], 5), color="C0", ls="--", lw=1.0)
        axis.set_xlabel(f"{label} (m)")
        axis.set_yticks([])
    axes[0].legend(fontsize=8)
    axes[0].set_ylabel("density")
    figure.tight_layout()
    atomic_savefig(figure, path, dpi=120)
    plt.close(figure)


LABELS = {
    "footprint_plan": "footprint gap, along the plan (2.5 s)",
    "footprint_now": "footprint gap, now",
    "centre_plan": "centre distance, along the plan",
    "min_scan": "minimum scan range",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--training-set", default=None, help="a training_set.npz")
    parser.add_argument("--plans", default=None, help="plans.npz to synthesize from")
    parser.add_argument("--hallucinator", default="jackal-2.0")
    parser.add_argument("--synthesis", default="authors", help="preset to synthesize with")
    parser.add_argument("--samples", type=int, default=1500, help="training samples measured")
    parser.add_argument("--weights", default="jackal-2.0", help="LfLH planner for the runs")
    parser.add_argument("--deployment", default="full")
    parser.add_argument("--worlds", default="barn")
    parser.add_argument("--indices", default="0:300:10")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/clearance_distribution")
    args = parser.parse_args()

    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(args.training_set) if args.training_set else synthesize_here(args, Path(folder))
        training, settings = training_distances(path, args.samples, args.seed)
    training_wall = time.perf_counter() - started
    barn, outcomes = barn_distances(args)
    reasons = [o["reason"] for o in outcomes]
    print(f"training set: {path if args.training_set else 'synthesized here'}")
    print(
        f"  filter {settings.get('filter', 'centre')}, clearance {settings['clearance']} m, "
        f"random clearance {settings.get('random_clearance')}, "
        f"{len(training['footprint_plan'])} of {len(training['min_scan'])} samples measured "
        f"({training_wall:.0f} s)"
    )
    print(
        f"BARN runs: {args.worlds} {args.indices}, weights {args.weights}, deployment "
        f"{args.deployment}: {len(outcomes)} runs, {reasons.count('goal')} reached the goal, "
        f"score {np.mean([o['score'] for o in outcomes]):.3f}, "
        f"{len(barn['min_scan'])} control steps ({time.perf_counter() - started:.0f} s so far)"
    )
    print(f"footprint: the outer box {JACKAL.footprint} m; centre: the body origin")
    for key, label in LABELS.items():
        print_side_by_side(label + " (m)", training[key], barn[key])
    print("\noverlap: share of BARN control steps closer than the training set's 5th percentile")
    overlap = {}
    for key in LABELS:
        p5 = float(np.percentile(training[key], 5))
        overlap[key] = float(np.mean(barn[key] < p5))
        print(f"  {LABELS[key]:<40} p5 {p5:>6.3f} m   BARN steps below {overlap[key]:>6.3f}")
    out = Path(args.out)
    save_png(out / "clearance_distribution.png", training, barn, LABELS)
    from lflh_drake.io import atomic_write_json

    atomic_write_json(
        out / "clearance_distribution.json",
        {
            "args": vars(args),
            "overlap_below_training_p5": overlap,
            "percentiles": {
                side: {key: np.percentile(v, PERCENTILES).round(4).tolist() for key, v in d.items()}
                for side, d in (("training", training), ("barn", barn))
            },
            "runs": outcomes,
        },
    )
    print(f"wrote {out / 'clearance_distribution.png'} ({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
