"""What every robot's ``plans.npz`` shares: windows cut at a stride, the ``robot`` marker,
atomic writes, the settings JSON, and validation whose errors name the file and the key.

A plans file is an ``.npz`` of plans (n, N, C) cut from one recorded trajectory, each in a
frame of its own first pose, plus ``dt``, ``seed``, ``robot`` (``"jackal"`` or
``"quadrotor"``; files written before the marker existed are Jackal files) and
``settings`` (JSON). The robot modules (:mod:`lflh_drake.datasets.jackal`,
:mod:`lflh_drake.datasets.quadrotor`) say what the C columns are and add their own keys.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lflh_drake.io import atomic_write_npz


class PlanFileError(ValueError):
    """A plans file that does not follow the documented schema."""


def window_starts(
    length: int,
    plan_length: int,
    stride: int,
    segments: np.ndarray | None = None,
) -> np.ndarray:
    """First indices of the windows of ``plan_length`` points, every ``stride`` points.

    ``segments`` (S, 2) holds [first, end) row ranges of separate recordings in one array
    (a flight restarted elsewhere after a collision): windows start anew in each and never
    cross from one into the next. Without it the whole array is one segment.
    """
    if plan_length < 2 or stride < 1:
        raise ValueError(f"need plan_length >= 2 and stride >= 1, got {plan_length}, {stride}")
    if segments is None:
        segments = np.array([[0, length]])
    segments = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    if np.any(segments[:, 0] < 0) or np.any(segments[:, 1] > length):
        raise ValueError(f"segments must lie in [0, {length}], got {segments.tolist()}")
    starts = [np.arange(first, end - plan_length + 1, stride) for first, end in segments]
    return np.concatenate([np.zeros(0, dtype=np.int64), *starts]).astype(np.int64)


def cut_windows(
    trajectory: np.ndarray,
    plan_length: int,
    stride: int,
    to_frame: Callable[[np.ndarray], np.ndarray],
    columns: int,
    segments: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Cut a (T, D) trajectory into windows and map each with ``to_frame`` to (N, columns).

    Returns (plans (n, plan_length, columns), start indices (n,)); see
    :func:`window_starts` for ``segments``.
    """
    starts = window_starts(len(trajectory), plan_length, stride, segments)
    plans = np.zeros((len(starts), plan_length, columns))
    for i, start in enumerate(starts):
        plans[i] = to_frame(trajectory[start : start + plan_length])
    return plans, starts


def save_plan_file(
    path: str | os.PathLike, robot: str, settings: Mapping[str, Any], arrays: Mapping[str, Any]
) -> None:
    """Write ``arrays`` plus ``robot`` and ``settings`` (as sorted JSON) atomically;
    arrays that are None are left out."""
    payload = {key: value for key, value in arrays.items() if value is not None}
    payload["robot"] = np.array(robot)
    payload["settings"] = np.array(json.dumps(dict(settings), sort_keys=True))
    atomic_write_npz(path, **payload)


def _file_robot(arrays: Mapping[str, np.ndarray]) -> str:
    if "robot" in arrays:
        return str(arrays["robot"])
    # Jackal files from before the marker; a 9-column file is a quadrotor's anyway.
    return "quadrotor" if arrays["plans"].shape[-1:] == (9,) else "jackal"


def read_plan_file(
    path: str | os.PathLike,
    robot: str,
    expected: str,
    describe: Mapping[str, str],
) -> dict[str, np.ndarray]:
    """Every array of the plans file at ``path``, which must be ``robot``'s.

    ``expected`` says in words what the caller wanted ("a quadrotor plans file ..."),
    ``describe`` each robot's file in words; both go into the error when the file holds
    another robot's plans. Raises :class:`PlanFileError` naming the file when it is
    missing, unreadable, another robot's, or lacks ``plans`` or ``dt``.
    """
    path = Path(path)
    if not path.is_file():
        raise PlanFileError(f"{path}: no such plans file")
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise PlanFileError(f"{path}: not a readable .npz file ({error})") from error
    with archive:
        missing = [k for k in ("plans", "dt") if k not in archive.files]
        if missing:
            raise PlanFileError(f"{path}: missing key(s) {missing}; expected the plans schema")
        try:
            arrays = {key: np.asarray(archive[key]) for key in archive.files}
        except ValueError as error:  # an object array, refused without pickle
            raise PlanFileError(f"{path}: not a readable .npz file ({error})") from error
    found = _file_robot(arrays)
    if found != robot:
        what = describe.get(found, f"a plans file of robot '{found}'")
        raise PlanFileError(f"{path}: this is {what}; expected {expected}")
    return arrays


def settings_from(arrays: Mapping[str, np.ndarray], source: str) -> dict:
    """The ``settings`` JSON of a plans file as a dict ({} when absent)."""
    if "settings" not in arrays:
        return {}
    try:
        settings = json.loads(str(arrays["settings"]))
    except json.JSONDecodeError as error:
        raise PlanFileError(f"{source}: 'settings' is not JSON ({error})") from error
    if not isinstance(settings, dict):
        raise PlanFileError(f"{source}: 'settings' must be a JSON object")
    return settings


def check_plans_array(
    plans: np.ndarray, columns: Iterable[str], source: str, length_hint: str = "N"
) -> None:
    """Raise :class:`PlanFileError` unless ``plans`` is a finite float (n >= 1, N >= 2, C)
    array with C = len(columns); the message names the key and the expected shape."""
    columns = tuple(columns)
    if plans.ndim != 3 or plans.shape[2] != len(columns) or plans.shape[1] < 2:
        raise PlanFileError(
            f"{source}: 'plans' must have shape (n, {length_hint}, {len(columns)}) with "
            f"columns {columns}, got {plans.shape}"
        )
    if plans.shape[0] == 0:
        raise PlanFileError(f"{source}: 'plans' holds no plans")
    if not np.issubdtype(plans.dtype, np.floating):
        raise PlanFileError(f"{source}: 'plans' must be a float array, got {plans.dtype}")
    bad = ~np.isfinite(plans)
    if bad.any():
        index = int(np.argwhere(bad)[0][0])
        raise PlanFileError(f"{source}: 'plans' has NaN/inf values (first in plan {index})")


def check_time_step(dt: float, source: str) -> None:
    if not np.isfinite(dt) or not 0.0 < dt < 1.0:
        raise PlanFileError(f"{source}: 'dt' must be a time step in seconds, got {dt}")


def check_array_shape(
    arrays: Mapping[str, np.ndarray], key: str, shape: tuple[int | None, ...], source: str
) -> np.ndarray | None:
    """``arrays[key]`` as float if present (None if not); PlanFileError unless its shape
    matches ``shape`` (None: any length) and it is finite."""
    if key not in arrays:
        return None
    value = np.asarray(arrays[key])
    matches = value.ndim == len(shape) and all(
        want is None or want == got for want, got in zip(shape, value.shape, strict=False)
    )
    if not matches or not np.issubdtype(value.dtype, np.number):
        text = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise PlanFileError(
            f"{source}: '{key}' must be a numeric array of shape {text}, got "
            f"{value.shape} {value.dtype}"
        )
    if not np.all(np.isfinite(value)):
        raise PlanFileError(f"{source}: '{key}' has NaN/inf values")
    return value.astype(float)
