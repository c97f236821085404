"""A random forest for the quadrotor: the :class:`Forest` value, its file schema, loading,
saving, and the distance and free-point queries that start and goal sampling use.

A forest file is an ``.npz`` with exactly these keys (extra keys are ignored):

================  ===============  ==========================================================
key               shape, dtype     meaning
================  ===============  ==========================================================
``pillars``       (N, 5) f8        x, y, radius, z_min, z_max (m, frame W): vertical
                                   cylinders in the layout of ``Obstacles3D.cylinders``;
                                   z_min < 0, pillars start below the ground
``rings``         (M, 7) f8        cx, cy, cz, yaw, horizontal semi-axis, vertical
                                   semi-axis, tube radius (m, rad): ellipses in the vertical
                                   plane through the direction (cos yaw, sin yaw, 0), their
                                   centre line thickened to a tube (``ring_capsules``)
``bounds``        (5,) f8          x_min, x_max, y_min, y_max, z_max (m) of the forest
``ground_z``      () f8            height of the ground plane (m), 0 for generated forests
``start``         (3,) f8          start point (m); generated forests keep every obstacle
                                   out of a vertical cylinder of radius
                                   ``start_clearance`` around it
``preset``        () str           the preset the forest came from, or ``"custom"``
``seed``          () i8            the generator's seed
``settings``      () str           JSON object: the generator's ``ForestConfig`` and the
                                   requested and placed counts
================  ===============  ==========================================================

Frame W: z up, metres. Every error names the file and the key (:class:`ForestFileError`).
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.geometry3d import Obstacles3D, ring_capsules
from lflh_drake.io import atomic_write_npz

PILLAR_COLUMNS = ("x", "y", "radius", "z_min", "z_max")
RING_COLUMNS = (
    "cx",
    "cy",
    "cz",
    "yaw",
    "horizontal_semi_axis",
    "vertical_semi_axis",
    "tube_radius",
)
BOUNDS_COLUMNS = ("x_min", "x_max", "y_min", "y_max", "z_max")
# Chords per ring in collision and rendering geometry: the chord of a 1.2 m semi-axis
# then strays at most 1 cm inside the true ellipse.
RING_SEGMENTS = 24

_REAL, _INTEGER, _TEXT = "fiu", "iu", "U"
_KIND_NAMES = {_REAL: "real (float)", _INTEGER: "integer", _TEXT: "string"}
# key -> (shape with None for a free length, accepted dtype kinds)
_SCHEMA: dict[str, tuple[tuple[int | None, ...], str]] = {
    "pillars": ((None, len(PILLAR_COLUMNS)), _REAL),
    "rings": ((None, len(RING_COLUMNS)), _REAL),
    "bounds": ((len(BOUNDS_COLUMNS),), _REAL),
    "ground_z": ((), _REAL),
    "start": ((3,), _REAL),
    "preset": ((), _TEXT),
    "seed": ((), _INTEGER),
    "settings": ((), _TEXT),
}


class ForestFileError(ValueError):
    """A forest (file) that does not follow the documented schema."""


def _shape_text(shape: tuple[int | None, ...]) -> str:
    names = ["N" if d is None else str(d) for d in shape]
    return "(" + ", ".join(names) + ("," if len(shape) == 1 else "") + ")"


def _check_array(value: Any, key: str, source: str) -> np.ndarray:
    shape, kinds = _SCHEMA[key]
    array = np.asarray(value)
    if kinds == _REAL and array.size == 0 and array.ndim in (1, 2) and len(shape) == 2:
        array = array.reshape(0, shape[1])  # an empty list means no obstacles
    expected = f"shape {_shape_text(shape)} {_KIND_NAMES[kinds]}"
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        raise ForestFileError(
            f"{source}: key '{key}': expected {expected}, got shape {array.shape}"
        )
    if array.dtype.kind not in kinds:
        raise ForestFileError(
            f"{source}: key '{key}': expected {expected}, got dtype {array.dtype}"
        )
    if kinds == _REAL:
        array = array.astype(np.float64)
        if not np.isfinite(array).all():
            raise ForestFileError(f"{source}: key '{key}': has NaN/inf values")
    return array


def _first_bad_row(mask: np.ndarray) -> int | None:
    rows = np.flatnonzero(mask)
    return int(rows[0]) if rows.size else None


def _check_values(arrays: dict[str, np.ndarray], source: str) -> None:
    pillars, rings, bounds = arrays["pillars"], arrays["rings"], arrays["bounds"]
    row = _first_bad_row((pillars[:, 2] <= 0.0) | (pillars[:, 4] < pillars[:, 3]))
    if row is not None:
        raise ForestFileError(
            f"{source}: key 'pillars': row {row} is {pillars[row].tolist()}, expected "
            f"columns {PILLAR_COLUMNS} with radius > 0 and z_max >= z_min"
        )
    row = _first_bad_row((rings[:, 4:] <= 0.0).any(axis=1))
    if row is not None:
        raise ForestFileError(
            f"{source}: key 'rings': row {row} is {rings[row].tolist()}, expected columns "
            f"{RING_COLUMNS} with semi-axes and tube radius > 0"
        )
    if not (bounds[0] < bounds[1] and bounds[2] < bounds[3] and bounds[4] > arrays["ground_z"]):
        raise ForestFileError(
            f"{source}: key 'bounds': got {bounds.tolist()}, expected {BOUNDS_COLUMNS} with "
            "x_min < x_max, y_min < y_max and z_max above ground_z"
        )


def _parse_settings(text: str, source: str) -> dict[str, Any]:
    try:
        settings = json.loads(text)
    except json.JSONDecodeError as error:
        raise ForestFileError(
            f"{source}: key 'settings': expected a JSON object, got invalid JSON ({error})"
        ) from error
    if not isinstance(settings, dict):
        raise ForestFileError(
            f"{source}: key 'settings': expected a JSON object, got {type(settings).__name__}"
        )
    return settings


@dataclass(frozen=True, eq=False)
class Forest:
    """Pillars and rings in W with the start point; arrays are validated and read-only.

    ``pillars`` (N, 5) and ``rings`` (M, 7) follow the module's schema; ``bounds`` is
    (x_min, x_max, y_min, y_max, z_max). Construction raises :class:`ForestFileError`
    naming ``source`` and the offending key.
    """

    pillars: np.ndarray
    rings: np.ndarray
    bounds: np.ndarray
    start: np.ndarray
    preset: str = "custom"
    seed: int = -1
    settings: Mapping[str, Any] = field(default_factory=dict)
    ground_z: float = 0.0
    source: str = "forest"

    def __post_init__(self) -> None:
        arrays = {
            key: _check_array(getattr(self, key), key, self.source)
            for key in ("pillars", "rings", "bounds", "ground_z", "start")
        }
        _check_values(arrays, self.source)
        for key, value in arrays.items():
            if key == "ground_z":
                object.__setattr__(self, key, float(value))
                continue
            value.setflags(write=False)
            object.__setattr__(self, key, value)
        object.__setattr__(self, "preset", str(self.preset))
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "settings", dict(self.settings))

    def __repr__(self) -> str:
        return (
            f"Forest({self.preset!r}, seed {self.seed}: {len(self.pillars)} pillars, "
            f"{len(self.rings)} rings, from {self.source})"
        )

    @cached_property
    def obstacles(self) -> Obstacles3D:
        """:meth:`to_obstacles` with the default ring segments, built once."""
        return self.to_obstacles()

    def to_obstacles(self, ring_segments: int = RING_SEGMENTS) -> Obstacles3D:
        """Pillars as cylinders, each ring as ``ring_segments`` capsules, the ground plane."""
        capsules = [
            ring_capsules(ring[:3], ring[3], ring[4], ring[5], ring[6], ring_segments)
            for ring in self.rings
        ]
        return Obstacles3D(
            cylinders=self.pillars,
            capsules=np.vstack([np.zeros((0, 7)), *capsules]),
            ellipsoids=np.zeros((0, 6)),
            ground_z=self.ground_z,
        )


def save_forest(path: str | os.PathLike, forest: Forest) -> None:
    """Write ``forest`` to ``path`` atomically in the module's schema."""
    atomic_write_npz(
        path,
        pillars=forest.pillars,
        rings=forest.rings,
        bounds=forest.bounds,
        ground_z=np.float64(forest.ground_z),
        start=forest.start,
        preset=np.array(forest.preset),
        seed=np.int64(forest.seed),
        settings=np.array(json.dumps(forest.settings, sort_keys=True)),
    )


def load_forest(path: str | os.PathLike) -> Forest:
    """Read and validate a forest file; every error is a :class:`ForestFileError`
    naming the file and, where one is at fault, the key and what it should hold."""
    path = Path(path)
    if not path.is_file():
        raise ForestFileError(f"{path}: no such forest file")
    # np.load on a foreign file blames pickling; say what is wrong instead.
    if not zipfile.is_zipfile(path):
        raise ForestFileError(f"{path}: not an .npz forest file (expected a zip archive of arrays)")
    unreadable = (OSError, ValueError, EOFError, zipfile.BadZipFile)
    try:
        with np.load(path, allow_pickle=False) as archive:
            missing = [key for key in _SCHEMA if key not in archive.files]
            if missing:
                raise ForestFileError(
                    f"{path}: missing key(s) {missing}; a forest file needs {list(_SCHEMA)}"
                )
            arrays = {key: _check_array(archive[key], key, str(path)) for key in _SCHEMA}
    except ForestFileError:
        raise
    except unreadable as error:  # e.g. an object array, refused without pickle
        raise ForestFileError(f"{path}: not a readable .npz forest file ({error})") from error
    return Forest(
        pillars=arrays["pillars"],
        rings=arrays["rings"],
        bounds=arrays["bounds"],
        start=arrays["start"],
        preset=str(arrays["preset"]),
        seed=int(arrays["seed"]),
        settings=_parse_settings(str(arrays["settings"]), str(path)),
        ground_z=float(arrays["ground_z"]),
        source=str(path),
    )


def _capsule_distance(point: np.ndarray, capsules: np.ndarray) -> np.ndarray:
    """Distance from one point (3,) to each capsule's surface, negative inside."""
    start, along = capsules[:, 0:3], capsules[:, 3:6] - capsules[:, 0:3]
    length_squared = np.maximum((along * along).sum(axis=1), 1e-12)
    fraction = np.clip(((point - start) * along).sum(axis=1) / length_squared, 0.0, 1.0)
    nearest = start + fraction[:, None] * along
    return np.linalg.norm(point - nearest, axis=1) - capsules[:, 6]


def distance_to_obstacles(forest: Forest, points_W: ArrayLike) -> np.ndarray:
    """(K,) distance (m) from each point to the nearest pillar, ring tube or the ground;
    0 inside an obstacle. ``points_W`` is (K, 3) or (3,)."""
    points = np.asarray(points_W, dtype=float).reshape(-1, 3)
    obstacles = forest.obstacles
    distance = points[:, 2] - forest.ground_z
    if len(obstacles.cylinders):
        cylinders = obstacles.cylinders
        radial = (
            np.hypot(
                points[:, None, 0] - cylinders[None, :, 0],
                points[:, None, 1] - cylinders[None, :, 1],
            )
            - cylinders[None, :, 2]
        )
        vertical = np.maximum(
            cylinders[None, :, 3] - points[:, None, 2], points[:, None, 2] - cylinders[None, :, 4]
        )
        to_cylinders = np.hypot(np.maximum(radial, 0.0), np.maximum(vertical, 0.0))
        distance = np.minimum(distance, to_cylinders.min(axis=1))
    if len(forest.rings):
        # A ring lies within max(semi-axes) + tube of its centre: only rings whose
        # bound beats the nearest pillar or ground need their capsules checked.
        capsules = obstacles.capsules.reshape(len(forest.rings), -1, 7)
        reach = forest.rings[:, 4:6].max(axis=1) + forest.rings[:, 6]
        lower = np.linalg.norm(points[:, None, :] - forest.rings[None, :, :3], axis=2) - reach
        for k in np.flatnonzero((lower < distance[:, None]).any(axis=1)):
            near = capsules[lower[k] < distance[k]].reshape(-1, 7)
            distance[k] = min(distance[k], _capsule_distance(points[k], near).min())
    return np.maximum(distance, 0.0)


def random_free_point(
    forest: Forest,
    rng: np.random.Generator,
    clearance: float,
    height: float | tuple[float, float] = 1.0,
    *,
    away_from: ArrayLike | None = None,
    min_separation: float = 0.0,
    margin: float = 1.0,
    max_attempts: int = 10_000,
) -> np.ndarray:
    """A point (3,) drawn uniformly in the forest's bounds shrunk by ``margin`` (m), at
    ``height`` (m; a (low, high) pair draws it uniformly), farther than ``clearance`` (m)
    from every obstacle and the ground, and at least ``min_separation`` (m, horizontal)
    from ``away_from`` (a point or (K, 3) points) when given.

    The evaluation harness draws goals this way (>= 20 m from the previous one). Raises
    ValueError when ``max_attempts`` draws find no such point.
    """
    x_min, x_max, y_min, y_max, _ = forest.bounds
    if x_max - x_min <= 2.0 * margin or y_max - y_min <= 2.0 * margin:
        raise ValueError(f"margin {margin} m leaves no room inside bounds {forest.bounds}")
    low, high = (height, height) if np.isscalar(height) else height
    others = None if away_from is None else np.asarray(away_from, dtype=float).reshape(-1, 3)
    attempts = 0
    while attempts < max_attempts:
        batch = min(64, max_attempts - attempts)
        attempts += batch
        candidates = np.column_stack(
            [
                rng.uniform(x_min + margin, x_max - margin, batch),
                rng.uniform(y_min + margin, y_max - margin, batch),
                rng.uniform(low, high, batch),
            ]
        )
        if others is not None:
            separation = np.hypot(
                candidates[:, None, 0] - others[None, :, 0],
                candidates[:, None, 1] - others[None, :, 1],
            ).min(axis=1)
            candidates = candidates[separation >= min_separation]
        if len(candidates):
            free = np.flatnonzero(distance_to_obstacles(forest, candidates) > clearance)
            if free.size:
                return candidates[free[0]]
    raise ValueError(
        f"no point clear by {clearance} m (and {min_separation} m from the given points) "
        f"found in {max_attempts} draws in {forest!r}"
    )
