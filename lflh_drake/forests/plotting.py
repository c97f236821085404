"""Pictures of a forest: a top view (matplotlib) and a Meshcat scene.

In Meshcat the pillars are ``Cylinder`` shapes (drawn from the ground up) and all rings
together are one triangle mesh of tubes: 900 rings of 24 capsules each as separate
objects would make a page of tens of MB, the mesh costs a few.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lflh_drake.forests.forest import RING_SEGMENTS, Forest
from lflh_drake.io import atomic_savefig, atomic_write_text, replay_meshcat

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from pydrake.geometry import Meshcat

_TUBE_SIDES = 6  # vertices around a ring's tube in the Meshcat mesh


def ring_footprints(rings: np.ndarray) -> np.ndarray:
    """(M, 2, 2) ends of each ring's top-view footprint: centre -+ horizontal semi-axis
    along yaw."""
    direction = np.column_stack([np.cos(rings[:, 3]), np.sin(rings[:, 3])])
    half = rings[:, 4:5] * direction
    return np.stack([rings[:, :2] - half, rings[:, :2] + half], axis=1)


def plot_forest(forest: Forest, ax: Axes | None = None) -> Axes:
    """Draw ``forest`` top-down (W, metres) on ``ax``: pillars as discs shaded by height,
    rings as their footprint segments, the start with its clear disc, the bounds."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Circle, Rectangle

    # Greens without its near-white end, so that the lowest stumps still show.
    pillar_colours = ListedColormap(colormaps["Greens"](np.linspace(0.3, 1.0, 256)))

    x_min, x_max, y_min, y_max, z_max = forest.bounds
    if ax is None:
        import matplotlib.pyplot as plt

        scale = 9.0 / max(x_max - x_min, y_max - y_min)
        _, ax = plt.subplots(figsize=((x_max - x_min) * scale + 1.5, (y_max - y_min) * scale))
    discs = PatchCollection(
        [Circle(p[:2], p[2]) for p in forest.pillars], cmap=pillar_colours, edgecolor="none"
    )
    discs.set_array(forest.pillars[:, 4])
    discs.set_clim(0.0, z_max)
    ax.add_collection(discs)
    ax.figure.colorbar(discs, ax=ax, label="pillar top z (m)", shrink=0.8)
    ax.add_collection(
        LineCollection(ring_footprints(forest.rings), colors="tab:orange", linewidths=1.5)
    )
    ax.add_patch(
        Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False, edgecolor="0.5", ls=":")
    )
    clearance = forest.settings.get("config", {}).get("start_clearance")
    if clearance:
        ax.add_patch(Circle(forest.start[:2], clearance, fill=False, edgecolor="tab:red", ls="--"))
    ax.plot(*forest.start[:2], marker="*", color="tab:red", markersize=12, ls="none")
    ax.set_xlim(x_min - 0.5, x_max + 0.5)
    ax.set_ylim(y_min - 0.5, y_max + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"forest {forest.preset}, seed {forest.seed}: {len(forest.pillars)} pillars, "
        f"{len(forest.rings)} rings (orange), start *"
    )
    return ax


def save_forest_png(forest: Forest, path: str | os.PathLike) -> Path:
    """:func:`plot_forest` saved to ``path`` atomically; returns the path."""
    import matplotlib.pyplot as plt

    ax = plot_forest(forest)
    ax.figure.tight_layout()
    atomic_savefig(ax.figure, path, dpi=120)
    plt.close(ax.figure)
    return Path(path)


def ring_tube_mesh(
    rings: np.ndarray, segments: int = RING_SEGMENTS, sides: int = _TUBE_SIDES
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (F, 3) of every ring's tube, closed around the ring."""
    if len(rings) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32)
    angle = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)  # (S,)
    yaw = rings[:, 3:4]
    a, b, tube = rings[:, 4:5], rings[:, 5:6], rings[:, 6]
    u = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)  # (M, 1, 3)
    z = np.array([0.0, 0.0, 1.0])
    normal = np.cross(u, z)  # the ring plane's normal
    centre = rings[:, None, :3] + (a * np.cos(angle))[..., None] * u
    centre = centre + (b * np.sin(angle))[..., None] * z  # (M, S, 3)
    # In-plane direction away from the ellipse's centre line (the curve's outward normal).
    outward = (b * np.cos(angle))[..., None] * u + (a * np.sin(angle))[..., None] * z
    outward /= np.linalg.norm(outward, axis=-1, keepdims=True)
    phi = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    cos_phi, sin_phi = np.cos(phi)[:, None], np.sin(phi)[:, None]  # (K, 1)
    around = cos_phi * outward[:, :, None, :] + sin_phi * normal[:, :, None, :]  # (M, S, K, 3)
    vertices = centre[:, :, None, :] + tube[:, None, None, None] * around  # (M, S, K, 3)
    s, k = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    s_next, k_next = (s + 1) % segments, (k + 1) % sides
    corner = [s * sides + k, s_next * sides + k, s_next * sides + k_next, s * sides + k_next]
    quads = np.stack([c.ravel() for c in corner], axis=1)  # (S * K, 4)
    one_ring = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    offsets = (np.arange(len(rings)) * segments * sides)[:, None, None]
    faces = (one_ring[None] + offsets).reshape(-1, 3).astype(np.int32)
    return vertices.reshape(-1, 3), faces


def add_forest_to_meshcat(meshcat: Meshcat, forest: Forest, prefix: str = "forest") -> None:
    """Draw the ground, the pillars (above the ground), the rings and the start."""
    from pydrake.geometry import Box, Cylinder, Rgba, Sphere
    from pydrake.math import RigidTransform

    x_min, x_max, y_min, y_max, _ = forest.bounds
    meshcat.SetObject(
        f"{prefix}/ground", Box(x_max - x_min, y_max - y_min, 0.02), Rgba(0.8, 0.8, 0.75, 1.0)
    )
    meshcat.SetTransform(
        f"{prefix}/ground",
        RigidTransform([(x_min + x_max) / 2, (y_min + y_max) / 2, forest.ground_z - 0.01]),
    )
    for i, (x, y, radius, z_min, z_max) in enumerate(forest.pillars):
        bottom = max(z_min, forest.ground_z)
        if z_max - bottom < 1e-3:
            continue  # a stump that does not show above the ground
        path = f"{prefix}/pillars/{i}"
        meshcat.SetObject(path, Cylinder(radius, z_max - bottom), Rgba(0.3, 0.55, 0.3, 1.0))
        meshcat.SetTransform(path, RigidTransform([x, y, (bottom + z_max) / 2]))
    vertices, faces = ring_tube_mesh(forest.rings)
    if len(faces):
        meshcat.SetTriangleMesh(
            f"{prefix}/rings",
            np.asfortranarray(vertices.T),
            np.asfortranarray(faces.T),
            Rgba(0.95, 0.55, 0.1, 1.0),
        )
    meshcat.SetObject(f"{prefix}/start", Sphere(0.2), Rgba(0.85, 0.1, 0.1, 1.0))
    meshcat.SetTransform(f"{prefix}/start", RigidTransform(forest.start))


def save_forest_html(forest: Forest, path: str | os.PathLike) -> Path:
    """A self-contained Meshcat page of ``forest`` (``Meshcat.StaticHtml``); needs
    ``DRAKE_ALLOW_NETWORK`` to allow meshcat (a local server only)."""

    meshcat = replay_meshcat()
    add_forest_to_meshcat(meshcat, forest)
    atomic_write_text(path, meshcat.StaticHtml())
    return Path(path)
