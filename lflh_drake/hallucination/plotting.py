"""A figure like LfLH's Fig. 1(b): plans, their hallucinated obstacles, the re-plans."""

from __future__ import annotations

import os

import numpy as np

from lflh_drake.io import atomic_savefig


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
    """One panel per plan.

    Args:
      plans: (P, N, 5) plans in their first-pose frames.
      center_mean, center_std: (P, K, 2) centre Gaussians (m); drawn as dashed 1-sigma
        ellipses of the centre's location.
      size_mean: (P, K, 2) semi-axes at the mean size (m); drawn as shaded ellipses at
        the mean centre.
      sampled_centers, sampled_semi_axes: (P, K, 2) one sampled obstacle set (outlines).
      reconstructions: (P, N, 2) the decoder's re-plan among the sampled set.
      no_obstacle_plans: (P, N, 2) the decoder's plan without obstacles.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    count = plans.shape[0]
    rows = int(np.ceil(count / columns))
    figure, axes = plt.subplots(rows, columns, figsize=(4.5 * columns, 4.2 * rows), squeeze=False)
    for index, ax in enumerate(axes.flat):
        if index >= count:
            ax.axis("off")
            continue
        for k in range(center_mean.shape[1]):
            cx, cy = center_mean[index, k]
            ax.add_patch(
                Ellipse((cx, cy), *(2 * size_mean[index, k]), color="tab:red", alpha=0.25, lw=0)
            )
            ax.add_patch(
                Ellipse(
                    (cx, cy),
                    *(2 * center_std[index, k]),
                    fill=False,
                    ls="--",
                    color="tab:red",
                    lw=0.8,
                )
            )
            ax.add_patch(
                Ellipse(
                    tuple(sampled_centers[index, k]),
                    *(2 * sampled_semi_axes[index, k]),
                    fill=False,
                    color="0.3",
                    lw=0.8,
                )
            )
        ax.plot(plans[index, :, 0], plans[index, :, 1], "k-", lw=2.0, label="plan p")
        ax.plot(*reconstructions[index].T, "-", color="tab:green", lw=1.5, label="d(C_obst)")
        ax.plot(*no_obstacle_plans[index].T, ":", color="tab:blue", lw=1.5, label="d(empty)")
        ax.plot(0.0, 0.0, "k>", ms=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_title(f"plan {index}")
        if index == 0:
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


def save_hallucination_figure(
    path: str | os.PathLike, hallucinator, plans: np.ndarray, seed: int = 0
) -> None:
    """Decode a few plans with ``hallucinator`` and save the Fig. 1(b)-style PNG."""
    import torch

    from lflh_drake.ego_planner import EgoPlanner, ego_plan
    from lflh_drake.hallucination.training import PlanTensors

    data = PlanTensors.from_plans(plans)
    planner = EgoPlanner(hallucinator.decoder_config)
    with torch.no_grad():
        distribution = hallucinator.encoder(data.plans)
        centers, semi_axes = distribution.sample(torch.Generator().manual_seed(seed))
        ones = torch.ones(centers.shape[:2], dtype=torch.float64)
        positions, _, _ = ego_plan(planner, data.start_state, data.goal, centers, semi_axes, ones)
        empty, _, _ = ego_plan(planner, data.start_state, data.goal, centers, semi_axes, 0 * ones)
    save_hallucination_png(
        path,
        plans=plans,
        center_mean=distribution.center_mean.numpy()[..., :2],
        center_std=np.exp(0.5 * distribution.center_log_variance.numpy())[..., :2],
        size_mean=torch.nn.functional.softplus(distribution.size_mean).numpy()[..., :2],
        sampled_centers=centers.numpy()[..., :2],
        sampled_semi_axes=semi_axes.numpy()[..., :2],
        reconstructions=positions.numpy()[..., :2],
        no_obstacle_plans=empty.numpy()[..., :2],
    )
