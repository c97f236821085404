"""3D obstacles of the quadrotor's worlds: finite vertical cylinders (pillars), capsules
(the segments that make up Ego-Planner's rings), axis-aligned ellipsoids (hallucinated
obstacles) and an optional ground plane.

One :class:`Obstacles3D` is what the depth camera renders, what the collision monitor
checks the body sphere against (:func:`sphere_clearance`) and what a forest file turns
into. Frame: W (z up), m.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

# (point, obstacle) elements evaluated at once by sphere_clearance.
_MAX_ELEMENTS_PER_CHUNK = 1 << 18
# Bisection steps of the ellipsoid distance: the bracket shrinks to 2^-60 of its width.
_ELLIPSOID_BISECTIONS = 60


def _rows(value: object, width: int, name: str) -> np.ndarray:
    array = np.array(value, dtype=float).reshape(-1, width) if np.size(value) else None
    if array is None:
        array = np.zeros((0, width))
    if not np.isfinite(array).all():
        raise ValueError(f"Obstacles3D.{name} must be finite")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Obstacles3D:
    """Obstacles in W.

    - ``cylinders``: (N, 5) rows (x, y, radius, z_min, z_max), vertical axis.
    - ``capsules``: (M, 7) rows (x0, y0, z0, x1, y1, z1, radius): the points within
      ``radius`` of the segment.
    - ``ellipsoids``: (K, 6) rows (cx, cy, cz, ax, ay, az), axis-aligned semi-axes.
    - ``ground_z``: height of the ground plane (everything below is solid), or None.
    """

    cylinders: np.ndarray
    capsules: np.ndarray
    ellipsoids: np.ndarray
    ground_z: float | None = None

    def __post_init__(self) -> None:
        cylinders = _rows(self.cylinders, 5, "cylinders")
        capsules = _rows(self.capsules, 7, "capsules")
        ellipsoids = _rows(self.ellipsoids, 6, "ellipsoids")
        if (cylinders[:, 2] <= 0.0).any() or (cylinders[:, 4] < cylinders[:, 3]).any():
            raise ValueError("Obstacles3D.cylinders need radius > 0 and z_max >= z_min")
        if (capsules[:, 6] <= 0.0).any():
            raise ValueError("Obstacles3D.capsules need radius > 0")
        if (ellipsoids[:, 3:] <= 0.0).any():
            raise ValueError("Obstacles3D.ellipsoids need semi-axes > 0")
        object.__setattr__(self, "cylinders", cylinders)
        object.__setattr__(self, "capsules", capsules)
        object.__setattr__(self, "ellipsoids", ellipsoids)
        if self.ground_z is not None:
            object.__setattr__(self, "ground_z", float(self.ground_z))

    @classmethod
    def empty(cls, ground_z: float | None = None) -> Obstacles3D:
        return cls(np.zeros((0, 5)), np.zeros((0, 7)), np.zeros((0, 6)), ground_z)

    @classmethod
    def concatenate(cls, parts: Iterable[Obstacles3D]) -> Obstacles3D:
        """All obstacles of ``parts``; the ground is the highest one given."""
        parts = list(parts)
        grounds = [p.ground_z for p in parts if p.ground_z is not None]
        return cls(
            np.vstack([np.zeros((0, 5)), *[p.cylinders for p in parts]]),
            np.vstack([np.zeros((0, 7)), *[p.capsules for p in parts]]),
            np.vstack([np.zeros((0, 6)), *[p.ellipsoids for p in parts]]),
            max(grounds) if grounds else None,
        )

    def __len__(self) -> int:
        return len(self.cylinders) + len(self.capsules) + len(self.ellipsoids)

    @cached_property
    def bounding_cylinders(self) -> np.ndarray:
        """(N + M + K, 5) vertical cylinders (x, y, radius, z_min, z_max) that contain the
        cylinders, capsules and ellipsoids, in that order: what renderers cull with."""
        p0, p1, r = self.capsules[:, 0:3], self.capsules[:, 3:6], self.capsules[:, 6]
        capsules = np.column_stack(
            [
                0.5 * (p0[:, :2] + p1[:, :2]),
                0.5 * np.hypot(*(p1[:, :2] - p0[:, :2]).T) + r,
                np.minimum(p0[:, 2], p1[:, 2]) - r,
                np.maximum(p0[:, 2], p1[:, 2]) + r,
            ]
        )
        e = self.ellipsoids
        ellipsoids = np.column_stack(
            [e[:, 0:2], np.maximum(e[:, 3], e[:, 4]), e[:, 2] - e[:, 5], e[:, 2] + e[:, 5]]
        )
        bounds = np.vstack([self.cylinders, capsules.reshape(-1, 5), ellipsoids.reshape(-1, 5)])
        bounds.setflags(write=False)
        return bounds


def ring_capsules(
    center: np.ndarray,
    yaw: float,
    horizontal_semi_axis: float,
    vertical_semi_axis: float,
    tube_radius: float,
    segments: int = 24,
) -> np.ndarray:
    """(segments, 7) capsules approximating an elliptical ring in a vertical plane.

    The ring's plane contains W's z axis and the direction (cos yaw, sin yaw, 0); its
    centre line is the ellipse with the given semi-axes, cut into ``segments`` chords.
    """
    if segments < 3:
        raise ValueError(f"a ring needs >= 3 segments, got {segments}")
    angles = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    along = horizontal_semi_axis * np.cos(angles)
    points = np.stack(
        [
            center[0] + along * np.cos(yaw),
            center[1] + along * np.sin(yaw),
            center[2] + vertical_semi_axis * np.sin(angles),
        ],
        axis=1,
    )
    return np.hstack([points[:-1], points[1:], np.full((segments, 1), tube_radius)])


def sphere_clearance(p_W: np.ndarray, obstacles: Obstacles3D) -> np.ndarray:
    """Signed distance (m) from each point p_W (P, 3) to the nearest obstacle surface.

    Positive outside every obstacle, negative inside one; a sphere of radius r centred at
    the point touches an obstacle iff the clearance is <= r. Exact for cylinders (side and
    caps), capsules and the ground (``z - ground_z``); for ellipsoids exact outside (the
    closest-point root found by bisection, to ~1e-12 m) and, inside, a bound
    -min(semi-axes) * (1 - |q / a|) of the right sign that is never below the true value.
    Returns +inf where there is no obstacle.
    """
    points = np.asarray(p_W, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"sphere_clearance: p_W must have shape (P, 3), got {points.shape}")
    clearance = np.full(len(points), np.inf)
    if obstacles.ground_z is not None:
        clearance = points[:, 2] - obstacles.ground_z
    for rows, distance in (
        (obstacles.cylinders, _cylinder_distances),
        (obstacles.capsules, _capsule_distances),
        (obstacles.ellipsoids, _ellipsoid_distances),
    ):
        if len(rows) == 0 or len(points) == 0:
            continue
        chunk = max(1, _MAX_ELEMENTS_PER_CHUNK // len(rows))
        for start in range(0, len(points), chunk):
            block = points[start : start + chunk, None, :]
            nearest = distance(block, rows).min(axis=1)
            np.minimum(
                clearance[start : start + chunk], nearest, out=clearance[start : start + chunk]
            )
    return clearance


def _cylinder_distances(p: np.ndarray, cylinders: np.ndarray) -> np.ndarray:
    """(P, N) signed distances from points (P, 1, 3) to finite vertical cylinders."""
    radial = np.hypot(p[..., 0] - cylinders[:, 0], p[..., 1] - cylinders[:, 1]) - cylinders[:, 2]
    axial = np.maximum(cylinders[:, 3] - p[..., 2], p[..., 2] - cylinders[:, 4])
    outside = np.hypot(np.maximum(radial, 0.0), np.maximum(axial, 0.0))
    return outside + np.minimum(np.maximum(radial, axial), 0.0)


def _capsule_distances(p: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """(P, M) signed distances from points (P, 1, 3) to capsules."""
    a, b = capsules[:, 0:3], capsules[:, 3:6]
    ab = b - a
    length_sq = np.maximum(np.einsum("mi,mi->m", ab, ab), 1e-300)
    ap = p - a
    s = np.clip(np.einsum("pmi,mi->pm", ap, ab) / length_sq, 0.0, 1.0)
    offset = ap - s[..., None] * ab
    return np.sqrt(np.einsum("pmi,pmi->pm", offset, offset)) - capsules[:, 6]


def _ellipsoid_distances(p: np.ndarray, ellipsoids: np.ndarray) -> np.ndarray:
    """(P, K) signed distances from points (P, 1, 3) to axis-aligned ellipsoids.

    Outside, the closest surface point is x_i = a_i^2 q_i / (t + a_i^2) for the root t > 0
    of sum (a_i q_i / (t + a_i^2))^2 = 1 (q the point relative to the centre), which is
    decreasing in t and <= 1 at t = |a * q|: bisection on [0, |a * q|] finds it.
    """
    q = np.abs(p - ellipsoids[:, 0:3])
    a = ellipsoids[:, 3:6]
    a_sq = a * a
    scaled = np.sqrt(np.einsum("pki,pki->pk", q / a, q / a))
    low = np.zeros(scaled.shape)
    high = np.sqrt(np.einsum("pki,pki->pk", a * q, a * q))
    for _ in range(_ELLIPSOID_BISECTIONS):
        middle = 0.5 * (low + high)
        ratio = a * q / (middle[..., None] + a_sq)
        above = np.einsum("pki,pki->pk", ratio, ratio) > 1.0
        low = np.where(above, middle, low)
        high = np.where(above, high, middle)
    t = 0.5 * (low + high)
    closest = a_sq * q / (t[..., None] + a_sq)
    outside = np.sqrt(np.einsum("pki,pki->pk", q - closest, q - closest))
    inside = -a.min(axis=-1) * (1.0 - scaled)
    return np.where(scaled > 1.0, outside, inside)
