"""Top-down pictures of BARN worlds: cylinders, reference path, start box, challenge task."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lflh_drake.io import atomic_savefig
from lflh_drake.worlds.barn import CHALLENGE_GOAL_TOLERANCE, FIELD_X_RANGE, FIELD_Y_RANGE, World

if TYPE_CHECKING:
    from matplotlib.axes import Axes

_FIELD_COLOUR = "0.25"
_START_BOX_COLOUR = "tab:brown"
_ARROW_LENGTH = 0.6  # m, drawn along the start yaw


def _in_field(points_xy: np.ndarray) -> np.ndarray:
    x, y = points_xy[:, 0], points_xy[:, 1]
    return (
        (FIELD_X_RANGE[0] <= x)
        & (x <= FIELD_X_RANGE[1])
        & (FIELD_Y_RANGE[0] <= y)
        & (y <= FIELD_Y_RANGE[1])
    )


def plot_world(world: World, ax: Axes | None = None) -> Axes:
    """Draw ``world`` top-down (world frame, metres) on ``ax``; returns the axes.

    Cylinders at their true radius (start box in brown), the reference path through the
    cell centres, and the challenge start (arrow along its yaw) and goal (tolerance circle).
    """
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Rectangle

    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(4.5, 10.0))
    in_field = _in_field(world.cylinders_xy)
    for mask, colour, label in (
        (in_field, _FIELD_COLOUR, "cylinders"),
        (~in_field, _START_BOX_COLOUR, "start box"),
    ):
        circles = [Circle(xy, world.cylinder_radius) for xy in world.cylinders_xy[mask]]
        ax.add_collection(PatchCollection(circles, facecolor=colour, edgecolor="none", label=label))
    ax.add_patch(
        Rectangle(
            (FIELD_X_RANGE[0], FIELD_Y_RANGE[0]),
            FIELD_X_RANGE[1] - FIELD_X_RANGE[0],
            FIELD_Y_RANGE[1] - FIELD_Y_RANGE[0],
            fill=False,
            linestyle=":",
            edgecolor="0.6",
        )
    )
    path_xy = world.path_xy
    ax.plot(path_xy[:, 0], path_xy[:, 1], color="tab:blue", lw=1.5, label="reference path")

    start_pose, goal_xy = world.challenge_start_goal()
    x, y, yaw = start_pose
    ax.annotate(
        "",
        xy=(x + _ARROW_LENGTH * np.cos(yaw), y + _ARROW_LENGTH * np.sin(yaw)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 2},
    )
    ax.plot(x, y, "o", color="tab:green", label="challenge start")
    ax.add_patch(
        Circle(goal_xy, CHALLENGE_GOAL_TOLERANCE, fill=False, linestyle="--", edgecolor="tab:red")
    )
    ax.plot(*goal_xy, "*", color="tab:red", ms=12, label="challenge goal")

    margin = 0.5
    ax.set_xlim(FIELD_X_RANGE[0] - margin, FIELD_X_RANGE[1] + margin)
    ax.set_ylim(-margin, goal_xy[1] + CHALLENGE_GOAL_TOLERANCE + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"world {world.index} (OT {world.optimal_time:.2f} s)")
    ax.legend(loc="upper right", fontsize="small")
    return ax


def save_world_png(world: World, path: str | os.PathLike) -> Path:
    """Write a picture of ``world`` to ``path`` atomically; returns the path written."""
    from matplotlib.figure import Figure

    # A bare Figure, not pyplot: nothing global to leak or close.
    figure = Figure(figsize=(4.5, 10.0))
    plot_world(world, figure.add_subplot())
    figure.tight_layout()
    atomic_savefig(figure, path, dpi=120)
    return Path(path)
