"""A figure like LfLH's Fig. 1(b): plans, their hallucinated obstacles, the re-plans.

2D plans get one top view per plan; 3D plans a top (x, y) and a side (x, z) projection
(an axis-aligned ellipsoid's outline on a coordinate plane is the ellipse of its two
semi-axes in that plane), plus a Meshcat scene of the same plans (``StaticHtml``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lflh_drake.io import atomic_savefig, atomic_write_text, replay_meshcat

# (title, horizontal axis, vertical axis) of the projections drawn per plan, by dimension.
_VIEWS = {2: (("", 0, 1),), 3: (("top: x, y", 0, 1), ("side: x, z", 0, 2))}
_AXIS_NAMES = "xyz"
# Plans stand this far apart (m, along y) in the Meshcat scene.
_SCENE_SPACING = 8.0


def plot_hallucinations(
    plans: np.ndarray,
    center_mean: np.ndarray,
    center_std: np.ndarray,
    size_mean: np.ndarray,
    sampled_centers: np.ndarray,
    sampled_semi_axes: np.ndarray,
    reconstructions: np.ndarray,
    no_obstacle_plans: np.ndarray,
    columns: int = 3,
):
    """One panel per plan and view (2D: top; 3D: top and side).

    Args:
      plans: (P, N, D) plan positions in their first-pose frames (m).
      center_mean, center_std: (P, K, D) centre Gaussians (m); drawn as dashed 1-sigma
        ellipses of the centre's location.
      size_mean: (P, K, D) semi-axes at the mean size (m); drawn as shaded ellipses at
        the mean centre.
      sampled_centers, sampled_semi_axes: (P, K, D) one sampled obstacle set (outlines).
      reconstructions: (P, N, D) the decoder's re-plan among the sampled set.
      no_obstacle_plans: (P, N, D) the decoder's plan without obstacles.
      columns: plans per row.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    count, dim = plans.shape[0], plans.shape[-1]
    views = _VIEWS[dim]
    rows = int(np.ceil(count / columns))
    panels = columns * len(views)
    figure, axes = plt.subplots(rows, panels, figsize=(4.5 * panels, 4.2 * rows), squeeze=False)
    for slot, ax in enumerate(axes.flat):
        index, (view, i, j) = slot // len(views), views[slot % len(views)]
        if index >= count:
            ax.axis("off")
            continue
        for k in range(center_mean.shape[1]):
            center = (center_mean[index, k, i], center_mean[index, k, j])
            size, std = size_mean[index, k], center_std[index, k]
            sampled, sampled_size = sampled_centers[index, k], sampled_semi_axes[index, k]
            ax.add_patch(
                Ellipse(center, 2 * size[i], 2 * size[j], color="tab:red", alpha=0.25, lw=0)
            )
            ax.add_patch(
                Ellipse(
                    center, 2 * std[i], 2 * std[j], fill=False, ls="--", color="tab:red", lw=0.8
                )
            )
            ax.add_patch(
                Ellipse(
                    (sampled[i], sampled[j]),
                    2 * sampled_size[i],
                    2 * sampled_size[j],
                    fill=False,
                    color="0.3",
                    lw=0.8,
                )
            )
        for path, style, color, width, label in (
            (plans, "-", "k", 2.0, "plan p"),
            (reconstructions, "-", "tab:green", 1.5, "d(C_obst)"),
            (no_obstacle_plans, ":", "tab:blue", 1.5, "d(empty)"),
        ):
            ax.plot(path[index, :, i], path[index, :, j], style, color=color, lw=width, label=label)
        ax.plot(0.0, 0.0, "k>", ms=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel(f"{_AXIS_NAMES[i]} (m)")
        ax.set_ylabel(f"{_AXIS_NAMES[j]} (m)")
        ax.set_title(f"plan {index}" + (f", {view}" if view else ""))
        if slot == 0:
            ax.legend(loc="best", fontsize=8)
    figure.suptitle(
        "hallucinated obstacles: shaded = mean size at mean centre, dashed = 1-sigma of the "
        "centre, grey = one sample"
    )
    figure.tight_layout()
    return figure


def save_hallucination_png(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    import matplotlib.pyplot as plt

    figure = plot_hallucinations(**arrays)
    try:
        atomic_savefig(figure, path, dpi=100)
    finally:
        plt.close(figure)


def save_hallucination_html(
    path: str | os.PathLike,
    plans: np.ndarray,
    size_mean: np.ndarray,
    center_mean: np.ndarray,
    sampled_centers: np.ndarray,
    sampled_semi_axes: np.ndarray,
    reconstructions: np.ndarray,
    no_obstacle_plans: np.ndarray,
) -> None:
    """A self-contained Meshcat page of 3D plans (arrays (P, N, 3) and (P, K, 3) as in
    :func:`plot_hallucinations`), plan p side by side along y: the plan (black), the
    re-plan among the sampled set (green), the obstacle-free plan (blue), the sampled
    ellipsoids (grey) and the mean ones (red, at the mean centre). Needs
    ``DRAKE_ALLOW_NETWORK`` to allow meshcat (a local server only)."""
    from pydrake.geometry import Ellipsoid, Rgba
    from pydrake.math import RigidTransform

    meshcat = replay_meshcat()
    colors = {
        "plan": Rgba(0.0, 0.0, 0.0, 1.0),
        "replan": Rgba(0.1, 0.6, 0.1, 1.0),
        "no_obstacles": Rgba(0.1, 0.3, 0.9, 1.0),
    }
    for index in range(plans.shape[0]):
        offset = np.array([0.0, _SCENE_SPACING * index, 0.0])
        prefix = f"hallucinations/plan_{index}"
        for name, line in (
            ("plan", plans),
            ("replan", reconstructions),
            ("no_obstacles", no_obstacle_plans),
        ):
            vertices = np.asfortranarray((line[index] + offset).T)
            meshcat.SetLine(f"{prefix}/{name}", vertices, 3.0, colors[name])
        for kind, centers, axes, rgba in (
            ("sampled", sampled_centers, sampled_semi_axes, Rgba(0.4, 0.4, 0.4, 0.35)),
            ("mean", center_mean, size_mean, Rgba(0.85, 0.15, 0.15, 0.3)),
        ):
            for k in range(centers.shape[1]):
                obstacle = f"{prefix}/{kind}/{k}"
                meshcat.SetObject(obstacle, Ellipsoid(*axes[index, k]), rgba)
                meshcat.SetTransform(obstacle, RigidTransform(centers[index, k] + offset))
    atomic_write_text(path, meshcat.StaticHtml())


def save_hallucination_figure(
    path: str | os.PathLike, hallucinator, plans: np.ndarray, seed: int = 0
) -> list[Path]:
    """Decode a few recorded plans with ``hallucinator`` and save the Fig. 1(b)-style PNG
    at ``path``; for 3D plans also the Meshcat scene beside it (``.html``). Returns the
    paths written."""
    import torch

    from lflh_drake.ego_planner import EgoPlanner, ego_plan
    from lflh_drake.hallucination.model import plan_positions
    from lflh_drake.hallucination.setups import model_plans
    from lflh_drake.hallucination.training import PlanTensors

    data = PlanTensors.from_plans(model_plans(plans, hallucinator.encoder.config))
    planner = EgoPlanner(hallucinator.decoder_config)
    with torch.no_grad():
        distribution = hallucinator.encoder(data.plans)
        centers, semi_axes = distribution.sample(torch.Generator().manual_seed(seed))
        ones = torch.ones(centers.shape[:2], dtype=torch.float64)
        positions, _, _ = ego_plan(planner, data.start_state, data.goal, centers, semi_axes, ones)
        empty, _, _ = ego_plan(planner, data.start_state, data.goal, centers, semi_axes, 0 * ones)
    arrays = {
        "plans": plan_positions(torch.as_tensor(plans)).numpy(),
        "center_mean": distribution.center_mean.numpy(),
        "size_mean": torch.nn.functional.softplus(distribution.size_mean).numpy(),
        "sampled_centers": centers.numpy(),
        "sampled_semi_axes": semi_axes.numpy(),
        "reconstructions": positions.numpy(),
        "no_obstacle_plans": empty.numpy(),
    }
    center_std = np.exp(0.5 * distribution.center_log_variance.numpy())
    save_hallucination_png(path, center_std=center_std, **arrays)
    written = [Path(path)]
    if arrays["plans"].shape[-1] == 3:
        written.append(Path(path).with_suffix(".html"))
        save_hallucination_html(written[-1], **arrays)
    return written
