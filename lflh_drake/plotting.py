"""Figures of plan datasets: overlaid plans and the distributions of v and omega."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from lflh_drake.datasets import PlanDataset
from lflh_drake.io import atomic_savefig


def plot_plan_datasets(
    datasets: Sequence[PlanDataset],
    labels: Sequence[str] | None = None,
    plans_to_draw: int = 36,
    seed: int = 0,
):
    """One column per dataset: a few dozen plans overlaid (in their first-pose frames),
    and histograms of v and omega over every point of every plan."""
    import matplotlib.pyplot as plt

    if labels is None:
        labels = [f"{d.max_speed:g} m/s" for d in datasets]
    figure, axes = plt.subplots(
        3, len(datasets), figsize=(4.2 * len(datasets), 10.5), squeeze=False
    )
    rng = np.random.default_rng(seed)
    for column, (dataset, label) in enumerate(zip(datasets, labels, strict=True)):
        plans = dataset.plans
        chosen = rng.choice(len(plans), size=min(plans_to_draw, len(plans)), replace=False)
        ax = axes[0, column]
        for index in chosen:
            ax.plot(plans[index, :, 0], plans[index, :, 1], lw=0.9, alpha=0.8)
        ax.plot(0.0, 0.0, "k>", ms=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{label}: {len(chosen)} of {len(plans)} plans")
        ax.set_xlabel("x in first-pose frame (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
        for row, (channel, name, unit) in enumerate(
            [(3, "v", "m/s"), (4, "omega", "rad/s")], start=1
        ):
            ax = axes[row, column]
            ax.hist(plans[:, :, channel].ravel(), bins=60, color=f"C{row - 1}", alpha=0.85)
            ax.set_xlabel(f"{name} ({unit})")
            ax.set_ylabel("odometry points")
            ax.set_title(f"{label}: {name}")
    figure.tight_layout()
    return figure


def save_plan_datasets_png(
    path: str | os.PathLike,
    datasets: Sequence[PlanDataset],
    labels: Sequence[str] | None = None,
) -> None:
    import matplotlib.pyplot as plt

    figure = plot_plan_datasets(datasets, labels)
    try:
        atomic_savefig(figure, path, dpi=110)
    finally:
        plt.close(figure)
