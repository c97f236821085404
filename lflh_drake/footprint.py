"""The ground robot's footprint: one box, and every test made against it.

The footprint is a box (length along B's x, width along B's y) centred on the body
origin B. The collision monitor asks for exact box-disc distances
(:func:`disc_distances`), the LfLH safety check whether points fall inside the box at
rolled-out poses (:func:`contains_points`), and DWA covers the box with discs
(:func:`covering_circles`) to read distances off a distance field. Each planner pads the
box by its own margin (``padding``); which box the monitor uses is a choice of the
evaluation (``lflh evaluate --footprint``, :data:`lflh_drake.robots.FOOTPRINTS`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def _half_extents(footprint: tuple[float, float], padding: float = 0.0) -> np.ndarray:
    half = 0.5 * np.asarray(footprint, dtype=float) + float(padding)
    if half.shape != (2,) or np.any(half <= 0.0):
        raise ValueError(f"footprint must be (length, width) > 0, got {footprint}")
    return half


def to_body_frame(points_W: ArrayLike, X_WB: ArrayLike) -> np.ndarray:
    """(K, 2) world-frame points expressed in B: R_WB^T (p_W - p_WB)."""
    X_WB = np.asarray(X_WB, dtype=float)
    offsets = np.asarray(points_W, dtype=float).reshape(-1, 2) - X_WB[:2]
    cos_yaw, sin_yaw = math.cos(X_WB[2]), math.sin(X_WB[2])
    return np.stack(
        [
            cos_yaw * offsets[:, 0] + sin_yaw * offsets[:, 1],
            -sin_yaw * offsets[:, 0] + cos_yaw * offsets[:, 1],
        ],
        axis=1,
    )


def disc_distances(
    X_WB: ArrayLike,
    footprint: tuple[float, float],
    centers: ArrayLike,
    radii: float | ArrayLike,
) -> np.ndarray:
    """(K,) exact signed distances (m) from the box at X_WB (x, y, yaw) to each disc.

    Positive: the gap between box and disc; zero: touching; negative: overlap (minus the
    penetration depth of the disc's centre into the box, less its radius).
    """
    X_WB = np.asarray(X_WB, dtype=float)
    if X_WB.shape != (3,):
        raise ValueError(f"X_WB must have shape (3,), got {X_WB.shape}")
    half_extents = _half_extents(footprint)
    excess = np.abs(to_body_frame(centers, X_WB)) - half_extents  # > 0 outside a slab
    outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
    inside = np.minimum(excess.max(axis=1), 0.0)
    return outside + inside - np.asarray(radii, dtype=float)


def min_disc_distance(
    X_WB: ArrayLike,
    footprint: tuple[float, float],
    centers: ArrayLike,
    radii: float | ArrayLike,
) -> float:
    """Smallest :func:`disc_distances` (m); +inf without discs.

    Only discs that can be nearest are measured exactly: the box lies within its
    half-diagonal of B, so |p_C - p_B| - r - half-diagonal bounds a disc's distance from
    below and |p_C - p_B| - r from above.
    """
    centers = np.asarray(centers, dtype=float).reshape(-1, 2)
    if centers.shape[0] == 0:
        return math.inf
    radii = np.broadcast_to(np.asarray(radii, dtype=float), centers.shape[:1])
    centre_distances = np.hypot(*(centers - np.asarray(X_WB, dtype=float)[:2]).T) - radii
    half_diagonal = float(np.hypot(*_half_extents(footprint)))
    candidates = centre_distances - half_diagonal <= centre_distances.min()
    return float(disc_distances(X_WB, footprint, centers[candidates], radii[candidates]).min())


def points_inside(
    points_B: np.ndarray, footprint: tuple[float, float], padding: float = 0.0
) -> np.ndarray:
    """(M,) whether each point (M, 2), in B, lies in the padded box at B (boundary in)."""
    half = _half_extents(footprint, padding)
    return np.all(np.abs(np.asarray(points_B, dtype=float).reshape(-1, 2)) <= half, axis=1)


def contains_points(
    points_B0: np.ndarray,
    poses_B0: np.ndarray,
    footprint: tuple[float, float],
    padding: float = 0.0,
) -> np.ndarray:
    """(P,) whether the padded box at each pose (x, y, yaw in a frame B0) contains any of
    the points (M, 2) given in B0 (on the boundary counts as inside)."""
    poses_B0 = np.asarray(poses_B0, dtype=float).reshape(-1, 3)
    if points_B0.shape[0] == 0:
        return np.zeros(poses_B0.shape[0], dtype=bool)
    half_length, half_width = _half_extents(footprint, padding)
    offsets = points_B0[None, :, :] - poses_B0[:, None, :2]
    cos_yaw = np.cos(poses_B0[:, 2])[:, None]
    sin_yaw = np.sin(poses_B0[:, 2])[:, None]
    along = cos_yaw * offsets[..., 0] + sin_yaw * offsets[..., 1]
    across = -sin_yaw * offsets[..., 0] + cos_yaw * offsets[..., 1]
    inside = (np.abs(along) <= half_length) & (np.abs(across) <= half_width)
    return inside.any(axis=1)


def covering_circles(
    footprint: tuple[float, float], discs: tuple[int, int] = (4, 3)
) -> tuple[np.ndarray, np.ndarray]:
    """Discs on a grid (``discs[0]`` along x by ``discs[1]`` along y) that cover the box.

    Each disc circumscribes one of the equal sub-boxes, so the union covers the box
    exactly at its corners and bulges past its sides by at most r - (sub-box half-side):
    3 cm with 4 x 3 discs on a 0.508 x 0.430 m box, 5 cm with 3 x 2.

    Returns:
        centres p_BC (n, 2) in B (m) and radii (n,) (m).
    """
    length, width = footprint
    if not (length > 0.0 and width > 0.0):
        raise ValueError(f"footprint must be positive (length, width), got {footprint}")
    if discs[0] < 1 or discs[1] < 1:
        raise ValueError(f"discs must be >= 1 along each axis, got {discs}")
    half_x, half_y = length / (2 * discs[0]), width / (2 * discs[1])
    xs = -length / 2 + half_x * (2 * np.arange(discs[0]) + 1)
    ys = -width / 2 + half_y * (2 * np.arange(discs[1]) + 1)
    centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    return centres, np.full(centres.shape[0], math.hypot(half_x, half_y))
