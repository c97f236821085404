"""3D obstacles of the quadrotor's worlds: finite vertical cylinders (pillars), capsules
(the segments that make up Ego-Planner's rings), axis-aligned ellipsoids (hallucinated
obstacles) and an optional ground plane.

One :class:`Obstacles3D` is what the depth camera renders, what the collision monitor
checks the body sphere against and what a forest file turns into. Frame: W (z up), m.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


def _rows(value: object, width: int, name: str) -> np.ndarray:
    array = np.array(value, dtype=float).reshape(-1, width) if np.size(value) else None
    if array is None:
        array = np.zeros((0, width))
    if not np.isfinite(array).all():
        raise ValueError(f"Obstacles3D.{name} must be finite")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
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
