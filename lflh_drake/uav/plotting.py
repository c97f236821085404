"""Figures of quadrotor plan datasets: plans seen from above and from the side, and the
distributions of speed and acceleration."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from lflh_drake.datasets.quadrotor import QuadrotorPlanDataset
from lflh_drake.io import atomic_savefig


def plot_quadrotor_plans(
    datasets: Sequence[QuadrotorPlanDataset],
    labels: Sequence[str] | None = None,
    plans_to_draw: int = 36,
    seed: int = 0,
):
    """One column per dataset: a few dozen plans in their first-pose frames projected on
    xy and xz, and histograms of the speed |v| (with its horizontal part) and of |a| over
    every point of every plan."""
    import matplotlib.pyplot as plt

    if labels is None:
        labels = [f"{d.policy} {d.max_speed:g} m/s" for d in datasets]
    figure, axes = plt.subplots(
        4, len(datasets), figsize=(4.4 * len(datasets), 14.0), squeeze=False
    )
    rng = np.random.default_rng(seed)
    for column, (dataset, label) in enumerate(zip(datasets, labels, strict=True)):
        plans = dataset.plans
        chosen = rng.choice(len(plans), size=min(plans_to_draw, len(plans)), replace=False)
        for row, (axis, name) in enumerate(((1, "y"), (2, "z"))):
            ax = axes[row, column]
            for index in chosen:
                ax.plot(plans[index, :, 0], plans[index, :, axis], lw=0.9, alpha=0.8)
            ax.plot(0.0, 0.0, "k>", ms=8)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("x in first-pose frame (m)")
            ax.set_ylabel(f"{name} (m)")
            ax.set_title(f"{label}: {len(chosen)} of {len(plans)} plans, x{name}")
            ax.grid(alpha=0.3)
        speed = np.linalg.norm(plans[:, :, 3:6], axis=2).ravel()
        horizontal = np.linalg.norm(plans[:, :, 3:5], axis=2).ravel()
        ax = axes[2, column]
        ax.hist(speed, bins=60, color="C0", alpha=0.8, label="|v|")
        ax.hist(horizontal, bins=60, color="C1", alpha=0.5, label="horizontal")
        ax.set_xlabel("speed (m/s)")
        ax.set_ylabel("odometry points")
        ax.set_title(f"{label}: speed")
        ax.legend()
        ax = axes[3, column]
        ax.hist(np.linalg.norm(plans[:, :, 6:9], axis=2).ravel(), bins=60, color="C2", alpha=0.85)
        ax.set_xlabel("|a| (m/s^2)")
        ax.set_ylabel("odometry points")
        ax.set_title(f"{label}: acceleration")
    figure.tight_layout()
    return figure


def save_quadrotor_plans_png(
    path: str | os.PathLike,
    datasets: Sequence[QuadrotorPlanDataset],
    labels: Sequence[str] | None = None,
) -> None:
    import matplotlib.pyplot as plt

    figure = plot_quadrotor_plans(datasets, labels)
    try:
        atomic_savefig(figure, path, dpi=100)
    finally:
        plt.close(figure)
