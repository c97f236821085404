"""BARN world sets: the schema, validation, loading, saving and per-world views.

A world set is an ``.npz`` with the keys below (``cspace`` and ``metrics`` optional).
Two are bundled, loaded by name (:data:`BUNDLED_WORLD_SETS`): ``"barn"``,
``lflh_drake/worlds/data/barn_worlds.npz``, the 300 BARN worlds (Perille et al. 2020) in the
BARN Challenge's index order, for reporting; and ``"tuning"``, ``tuning_worlds.npz``, 96
worlds from :func:`lflh_drake.worlds.generator.generate_world_grid`
(:data:`~lflh_drake.worlds.generator.TUNING_COMMAND`), on which settings are chosen.

======================  ==================  ===============================================
key                     shape, dtype        meaning
======================  ==================  ===============================================
``grids``               (N, 30, 30) u1      1 = obstacle; ``[r, c]``, r across the field
                                            (world x), c along travel (world y)
``cspace``              (N, 30, 30) u1      ``grids`` dilated by a 5x5 block
``paths``               (N, P, 2) i8        reference A* path as (r, c) cells, first cell
                                            duplicated, padded with -1
``path_lengths``        (N,) i8             valid rows of each path
``metrics``             (N, 5) f8           difficulty metrics averaged over the path (cell
                                            units): closest-obstacle distance, visibility,
                                            dispersion, characteristic dimension, tortuosity
``optimal_time``        (N,) f8             BARN Challenge optimal time OT (s)
``cylinders_xy``        (K, 2) f8           cylinder centres (m, world frame), start box too
``cylinder_offsets``    (N + 1,) i8         world i owns ``cylinders_xy[off[i]:off[i+1]]``
``cylinder_radius``     () f8               0.075 m
``start``               (3,) f8             challenge start pose (x, y, yaw)
``goal``                (2,) f8             challenge goal (x, y)
``goal_tolerance``      () f8               1.0 m
======================  ==================  ===============================================

Keys outside the schema are ignored, so a file may carry extra annotations.
"""

from __future__ import annotations

import contextlib
import importlib.resources
import math
import operator
import os
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.io import atomic_write_npz

GRID_SHAPE = (30, 30)
CELL_SIZE = 0.15  # m
# Centre of cell (0, 0) in the world frame (m); cell (r, c) sits at origin + 0.15 (r, c).
FIRST_CELL_CENTRE_XY = (-4.425, 5.175)
# The BARN Challenge maps path cells one cell lower in r and c when it computes OT
# (its ``path_coord_to_gazebo_coord``); reproduced only so OT values compare.
BARN_CHALLENGE_CELL_ORIGIN_XY = (-4.575, 5.075)
FIELD_X_RANGE = (-4.5, 0.0)  # m, outer edges of the 30 x 30 field
FIELD_Y_RANGE = (5.1, 9.6)
BARN_CHALLENGE_SPEED = 2.0  # m/s, OT = reference path length / this speed

CHALLENGE_START_POSE = (-2.25, 3.0, math.pi / 2)  # (x m, y m, yaw rad)
CHALLENGE_GOAL_XY = (-2.25, 13.0)
CHALLENGE_GOAL_TOLERANCE = 1.0  # m
# The LfLH paper's 2020 protocol: start this far behind the first path cell (x kept away
# from the start-box walls), goal this far past the last path cell.
PAPER_START_BACKOFF = 1.0  # m
PAPER_START_X_RANGE = (-3.9, -0.5)  # m
PAPER_GOAL_OVERSHOOT = 0.3  # m

METRIC_NAMES = (
    "closest_obstacle_distance",
    "average_visibility",
    "dispersion",
    "characteristic_dimension",
    "tortuosity",
)

# Names accepted wherever a world-set file is: "barn" reports, "tuning" tunes.
BUNDLED_WORLD_SETS = {"barn": "barn_worlds.npz", "tuning": "tuning_worlds.npz"}
# The leading bytes by which numpy.load tells an .npz (a zip) and an .npy from a pickle.
_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"


class WorldFileError(ValueError):
    """A world set (file or arrays) that does not follow the documented schema."""


# --------------------------------------------------------------------------- conversions


def cell_to_world(cells: ArrayLike) -> np.ndarray:
    """World-frame centres (x, y) in m of grid cells (r, c); shape (..., 2) -> (..., 2)."""
    cells = np.asarray(cells, dtype=float)
    _require_last_axis_2(cells, "cells")
    return np.asarray(FIRST_CELL_CENTRE_XY) + CELL_SIZE * cells


def world_to_cell(points_xy: ArrayLike) -> np.ndarray:
    """The (r, c) cell containing each world point (x, y); shape (..., 2) -> (..., 2) int.

    Points outside the field give indices outside ``0..29``; callers check the range.
    """
    points_xy = np.asarray(points_xy, dtype=float)
    _require_last_axis_2(points_xy, "points_xy")
    # Cell edges lie half a cell below the centres, so floor from the lower edge.
    lower_edge = np.asarray(FIRST_CELL_CENTRE_XY) - CELL_SIZE / 2
    return np.floor((points_xy - lower_edge) / CELL_SIZE + 1e-9).astype(np.int64)


def barn_challenge_cell_to_world(cells: ArrayLike) -> np.ndarray:
    """The BARN Challenge's shifted mapping (0.15 r - 4.575, 0.15 c + 5.075), used for OT."""
    cells = np.asarray(cells, dtype=float)
    _require_last_axis_2(cells, "cells")
    return np.asarray(BARN_CHALLENGE_CELL_ORIGIN_XY) + CELL_SIZE * cells


def barn_challenge_optimal_time(
    path_cells: ArrayLike,
    start_xy: ArrayLike = CHALLENGE_START_POSE[:2],
    goal_xy: ArrayLike = CHALLENGE_GOAL_XY,
) -> float:
    """OT (s) as the BARN Challenge scores it: start -> path cells -> goal at 2 m/s.

    The polyline runs from the challenge start through the (shifted) path cells to the
    challenge goal; this reproduces every bundled ``optimal_time`` exactly.
    """
    waypoints = np.vstack(
        [
            np.asarray(start_xy, dtype=float).reshape(1, 2),
            barn_challenge_cell_to_world(np.asarray(path_cells).reshape(-1, 2)),
            np.asarray(goal_xy, dtype=float).reshape(1, 2),
        ]
    )
    length = np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum()
    return float(length / BARN_CHALLENGE_SPEED)


def _require_last_axis_2(array: np.ndarray, name: str) -> None:
    if array.ndim == 0 or array.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {array.shape}")


# --------------------------------------------------------------------------- one world


class StartGoal(NamedTuple):
    """A navigation task: start pose (x, y, yaw) and goal position (x, y), world frame."""

    start_pose: np.ndarray
    goal_xy: np.ndarray


@dataclass(frozen=True, eq=False)
class World:
    """One world of a :class:`WorldSet` (read-only views of the set's arrays).

    ``path_cells`` keeps BARN's format (first cell duplicated, no padding); ``start``,
    ``goal`` and ``goal_tolerance`` are the file's task, which for BARN is the challenge.
    """

    index: int
    grid: np.ndarray  # (30, 30) uint8, 1 = obstacle
    cspace: np.ndarray | None  # (30, 30) uint8 or None when the file has none
    path_cells: np.ndarray  # (L, 2) int64 (r, c)
    cylinders_xy: np.ndarray  # (K_i, 2) float, m
    cylinder_radius: float  # m
    optimal_time: float  # s
    metrics: np.ndarray | None  # (5,) in METRIC_NAMES order, or None
    start: np.ndarray  # (3,) x, y, yaw
    goal: np.ndarray  # (2,)
    goal_tolerance: float  # m

    @property
    def path_xy(self) -> np.ndarray:
        """Reference path through the true cell centres (m), shape (L, 2)."""
        return cell_to_world(self.path_cells)

    def challenge_start_goal(self) -> StartGoal:
        """Current BARN Challenge task: start (-2.25, 3.0, pi/2), goal (-2.25, 13.0)."""
        return StartGoal(np.array(CHALLENGE_START_POSE), np.array(CHALLENGE_GOAL_XY))

    def paper_start_goal(self) -> StartGoal:
        """The LfLH paper's task: 1 m behind the first path cell, 0.3 m past the last.

        The start x is clipped to [-3.9, -0.5] so the robot clears the start-box walls; yaw
        is pi/2 (along travel). Uses the true cell centres, consistent with the cylinders
        (the 2020 scripts used the Challenge's one-cell-shifted mapping, 0.15 m off).
        """
        first_xy, last_xy = self.path_xy[0], self.path_xy[-1]
        start_x = float(np.clip(first_xy[0], *PAPER_START_X_RANGE))
        start_pose = np.array([start_x, first_xy[1] - PAPER_START_BACKOFF, math.pi / 2])
        goal_xy = np.array([last_xy[0], last_xy[1] + PAPER_GOAL_OVERSHOOT])
        return StartGoal(start_pose, goal_xy)


# --------------------------------------------------------------------------- the schema


@dataclass(frozen=True)
class _KeySpec:
    # Dimensions are ints (fixed), or "N" (worlds), "P" (path rows), "K" (cylinders),
    # "N+1": symbols bind at their first key, in schema order, and must agree after.
    shape: tuple[int | str, ...]
    kinds: str  # accepted numpy dtype kinds
    dtype: type
    required: bool = True


_INTEGER, _REAL, _CELLS = "iu", "fiu", "biu"
_SCHEMA: dict[str, _KeySpec] = {
    "grids": _KeySpec(("N", *GRID_SHAPE), _CELLS, np.uint8),
    "cspace": _KeySpec(("N", *GRID_SHAPE), _CELLS, np.uint8, required=False),
    "paths": _KeySpec(("N", "P", 2), _INTEGER, np.int64),
    "path_lengths": _KeySpec(("N",), _INTEGER, np.int64),
    "metrics": _KeySpec(("N", len(METRIC_NAMES)), _REAL, np.float64, required=False),
    "optimal_time": _KeySpec(("N",), _REAL, np.float64),
    "cylinders_xy": _KeySpec(("K", 2), _REAL, np.float64),
    "cylinder_offsets": _KeySpec(("N+1",), _INTEGER, np.int64),
    "cylinder_radius": _KeySpec((), _REAL, np.float64),
    "start": _KeySpec((3,), _REAL, np.float64),
    "goal": _KeySpec((2,), _REAL, np.float64),
    "goal_tolerance": _KeySpec((), _REAL, np.float64),
}
_KIND_NAMES = {_INTEGER: "integer", _REAL: "real (float)", _CELLS: "0/1 (integer or bool)"}


def _shape_text(shape: tuple[int | str | None, ...]) -> str:
    return "(" + ", ".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


def _resolve_dimension(dimension: int | str, sizes: Mapping[str, int]) -> int | None:
    """The required length of one axis; None while its symbol is still unbound."""
    if isinstance(dimension, int):
        return dimension
    if dimension == "N+1":
        return sizes["N"] + 1 if "N" in sizes else None
    return sizes.get(dimension)


def _check_and_convert(
    arrays: Mapping[str, ArrayLike | None], source: str
) -> dict[str, np.ndarray | None]:
    """Validate every key of the schema; return canonical, read-only arrays."""
    missing = [k for k, spec in _SCHEMA.items() if spec.required and arrays.get(k) is None]
    if missing:
        raise WorldFileError(
            f"{source}: missing key(s) {missing}; a world set needs {list(_SCHEMA)} "
            "('cspace' and 'metrics' optional)"
        )
    sizes: dict[str, int] = {}
    converted: dict[str, np.ndarray | None] = {}
    for key, spec in _SCHEMA.items():
        if arrays.get(key) is None:
            converted[key] = None
            continue
        value = np.asarray(arrays[key])
        expected = tuple(_resolve_dimension(d, sizes) for d in spec.shape)
        expected_text = _shape_text(spec.shape)
        bound = [d if want is None else want for d, want in zip(spec.shape, expected, strict=True)]
        if tuple(bound) != spec.shape:
            expected_text += f" = {_shape_text(tuple(bound))}"
        shape_ok = value.ndim == len(expected) and all(
            want is None or got == want for got, want in zip(value.shape, expected, strict=True)
        )
        if not shape_ok:
            raise WorldFileError(
                f"{source}: key '{key}': expected shape {expected_text} "
                f"{_KIND_NAMES[spec.kinds]}, got shape {value.shape}"
            )
        if value.dtype.kind not in spec.kinds:
            raise WorldFileError(
                f"{source}: key '{key}': expected dtype {_KIND_NAMES[spec.kinds]} "
                f"with shape {expected_text}, got {value.dtype}"
            )
        # Before the cast to uint8, which would wrap e.g. 256 round to a free 0.
        if spec.kinds == _CELLS and value.size and (value.min() < 0 or value.max() > 1):
            raise WorldFileError(f"{source}: key '{key}': cells must be 0 (free) or 1 (obstacle)")
        for symbol, got in zip(spec.shape, value.shape, strict=True):
            if isinstance(symbol, str) and symbol != "N+1":
                sizes.setdefault(symbol, got)
        converted[key] = value.astype(spec.dtype)
    _check_values(converted, sizes, source)
    for value in converted.values():
        if value is not None:
            value.setflags(write=False)
    return converted


def _check_values(arrays: dict[str, np.ndarray | None], sizes: dict[str, int], source: str) -> None:
    num_worlds, path_rows = sizes["N"], sizes["P"]
    if num_worlds == 0:
        raise WorldFileError(f"{source}: key 'grids': holds no worlds, expected shape (N, 30, 30)")
    for key in ("metrics", "optimal_time", "cylinders_xy", "start", "goal"):
        value = arrays[key]
        if value is not None and not np.isfinite(value).all():
            raise WorldFileError(f"{source}: key '{key}': has NaN/inf values")
    for key in ("optimal_time", "cylinder_radius", "goal_tolerance"):
        if not (arrays[key] > 0).all():
            raise WorldFileError(f"{source}: key '{key}': must be > 0")

    lengths = arrays["path_lengths"]
    short_or_long = np.flatnonzero((lengths < 2) | (lengths > path_rows))
    if short_or_long.size:
        i = int(short_or_long[0])
        raise WorldFileError(
            f"{source}: key 'path_lengths': world {i} has {int(lengths[i])}, expected "
            f"2 <= path_lengths <= paths.shape[1] = {path_rows}"
        )
    paths = arrays["paths"]
    is_valid_row = np.arange(path_rows)[None, :] < lengths[:, None]  # (N, P)
    in_grid = (paths >= 0).all(axis=2) & (paths < np.array(GRID_SHAPE)).all(axis=2)
    outside = np.argwhere(is_valid_row & ~in_grid)
    if outside.size:
        i, row = (int(v) for v in outside[0])
        raise WorldFileError(
            f"{source}: key 'paths': world {i} row {row} is {paths[i, row].tolist()}, "
            f"outside the {GRID_SHAPE[0]} x {GRID_SHAPE[1]} grid"
        )
    badly_padded = np.argwhere(~is_valid_row & (paths != -1).any(axis=2))
    if badly_padded.size:
        i, row = (int(v) for v in badly_padded[0])
        raise WorldFileError(
            f"{source}: key 'paths': world {i} row {row} lies past path_lengths[{i}] = "
            f"{int(lengths[i])} and must be padding (-1, -1)"
        )

    offsets, num_cylinders = arrays["cylinder_offsets"], sizes["K"]
    if offsets[0] != 0 or offsets[-1] != num_cylinders:
        raise WorldFileError(
            f"{source}: key 'cylinder_offsets': expected offsets from 0 to "
            f"len(cylinders_xy) = {num_cylinders}, got {offsets[0]} .. {offsets[-1]}"
        )
    decreasing = np.flatnonzero(np.diff(offsets) < 0)
    if decreasing.size:
        i = int(decreasing[0])
        raise WorldFileError(
            f"{source}: key 'cylinder_offsets': must be non-decreasing, but "
            f"offsets[{i + 1}] = {offsets[i + 1]} < offsets[{i}] = {offsets[i]}"
        )


# --------------------------------------------------------------------------- world sets


@dataclass(frozen=True, eq=False)
class WorldSet:
    """A validated set of worlds in the schema of this module (arrays read-only).

    Construction validates every key; ``source`` names the file in error messages.
    """

    grids: np.ndarray
    paths: np.ndarray
    path_lengths: np.ndarray
    optimal_time: np.ndarray
    cylinders_xy: np.ndarray
    cylinder_offsets: np.ndarray
    cylinder_radius: float
    start: np.ndarray
    goal: np.ndarray
    goal_tolerance: float
    cspace: np.ndarray | None = None
    metrics: np.ndarray | None = None
    source: str = field(default="world set", compare=False)

    def __post_init__(self) -> None:
        arrays = {key: getattr(self, key) for key in _SCHEMA}
        for key, value in _check_and_convert(arrays, self.source).items():
            if key in ("cylinder_radius", "goal_tolerance"):
                value = float(value)
            object.__setattr__(self, key, value)

    def __len__(self) -> int:
        return int(self.grids.shape[0])

    def __repr__(self) -> str:
        return f"WorldSet({len(self)} worlds from {self.source})"

    def __getitem__(self, index: int) -> World:
        return self.world(index)

    def __iter__(self) -> Iterator[World]:
        return (self.world(i) for i in range(len(self)))

    def world(self, index: int) -> World:
        """World ``index`` (0-based); IndexError names the valid range."""
        index = operator.index(index)
        if not 0 <= index < len(self):
            raise IndexError(
                f"world index {index} out of range: {self.source} has {len(self)} worlds, "
                f"valid indices 0..{len(self) - 1}"
            )
        first, last = self.cylinder_offsets[index], self.cylinder_offsets[index + 1]
        return World(
            index=index,
            grid=self.grids[index],
            cspace=None if self.cspace is None else self.cspace[index],
            path_cells=self.paths[index, : self.path_lengths[index]],
            cylinders_xy=self.cylinders_xy[first:last],
            cylinder_radius=self.cylinder_radius,
            optimal_time=float(self.optimal_time[index]),
            metrics=None if self.metrics is None else self.metrics[index],
            start=self.start,
            goal=self.goal,
            goal_tolerance=self.goal_tolerance,
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The schema's arrays (optional keys only when present), as saved to disk."""
        return {
            key: np.asarray(getattr(self, key)) for key in _SCHEMA if getattr(self, key) is not None
        }


@contextlib.contextmanager
def _bundled_worlds_path(name: str) -> Iterator[Path]:
    resource = importlib.resources.files("lflh_drake.worlds") / "data" / BUNDLED_WORLD_SETS[name]
    with importlib.resources.as_file(resource) as path:
        yield path


def load_world_set(path: str | os.PathLike | None = None) -> WorldSet:
    """Read and validate a world set: a file, or a bundled set by name (``"barn"``,
    ``"tuning"``; names win over files of that name); ``None`` is ``"barn"``.

    Errors (missing file, a file that is not an ``.npz``, any key off the schema) raise
    :class:`WorldFileError` naming the file and the key.
    """
    if path is None or str(path) in BUNDLED_WORLD_SETS:
        with _bundled_worlds_path("barn" if path is None else str(path)) as bundled:
            return load_world_set(bundled)
    path = Path(path)
    if not path.is_file():
        raise WorldFileError(
            f"{path}: no such worlds file (or name one of {sorted(BUNDLED_WORLD_SETS)})"
        )
    # Checked first: numpy reads anything but these as a pickle and blames allow_pickle.
    with open(path, "rb") as handle:
        magic = handle.read(len(_NPY_MAGIC))
    if not magic.startswith(_ZIP_MAGICS):
        what = "a single .npy array" if magic == _NPY_MAGIC else "not an .npz archive"
        raise WorldFileError(
            f"{path}: {what}; expected an .npz world set (as lflh worlds generate writes)"
        )
    unreadable = (OSError, ValueError, EOFError, zipfile.BadZipFile)
    try:
        archive = np.load(path, allow_pickle=False)
    except unreadable as error:
        raise WorldFileError(f"{path}: not a readable .npz world set ({error})") from error
    with archive:
        try:
            # Absent keys pass as None, so validation reports them all by name.
            arrays = {key: archive[key] if key in archive.files else None for key in _SCHEMA}
        except unreadable as error:  # e.g. an object array, refused without pickle
            raise WorldFileError(f"{path}: a key could not be read ({error})") from error
    return WorldSet(**arrays, source=str(path))


def concatenate_world_sets(world_sets: Sequence[WorldSet], source: str) -> WorldSet:
    """One set of the worlds of ``world_sets`` in order; they must share the task (start,
    goal, tolerance) and cylinder radius, and all have or all lack ``cspace``/``metrics``."""
    if not world_sets:
        raise ValueError("concatenate_world_sets needs at least one world set")
    first = world_sets[0]
    for other in world_sets[1:]:
        for key in ("start", "goal", "goal_tolerance", "cylinder_radius"):
            if not np.array_equal(getattr(other, key), getattr(first, key)):
                raise WorldFileError(f"{other.source}: key '{key}' differs from {first.source}'s")
        for key in ("cspace", "metrics"):
            if (getattr(other, key) is None) != (getattr(first, key) is None):
                raise WorldFileError(f"{other.source}: key '{key}' present in only some sets")
    path_rows = max(w.paths.shape[1] for w in world_sets)
    paths = np.concatenate(
        [
            np.pad(w.paths, ((0, 0), (0, path_rows - w.paths.shape[1]), (0, 0)), constant_values=-1)
            for w in world_sets
        ]
    )
    starts = np.cumsum([0] + [len(w.cylinders_xy) for w in world_sets[:-1]])
    offsets = [w.cylinder_offsets[:-1] + start for w, start in zip(world_sets, starts, strict=True)]
    offsets.append([starts[-1] + len(world_sets[-1].cylinders_xy)])

    def stacked(key: str) -> np.ndarray | None:
        if getattr(first, key) is None:
            return None
        return np.concatenate([getattr(w, key) for w in world_sets])

    return WorldSet(
        grids=stacked("grids"),
        cspace=stacked("cspace"),
        paths=paths,
        path_lengths=stacked("path_lengths"),
        metrics=stacked("metrics"),
        optimal_time=stacked("optimal_time"),
        cylinders_xy=stacked("cylinders_xy"),
        cylinder_offsets=np.concatenate(offsets),
        cylinder_radius=first.cylinder_radius,
        start=first.start,
        goal=first.goal,
        goal_tolerance=first.goal_tolerance,
        source=source,
    )


def save_world_set(path: str | os.PathLike, world_set: WorldSet) -> None:
    """Write ``world_set`` to ``path`` atomically in the same schema."""
    atomic_write_npz(path, **world_set.arrays())
