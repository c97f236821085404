"""The motion-plan dataset ``plans.npz``: cutting, schema, validation, atomic writes.

Schema of ``plans.npz`` (written by ``lflh collect``):

================  =============  ==========================================================
key               shape, dtype   meaning
================  =============  ==========================================================
``plans``         (n, N, 5) f8   x, y, yaw, v, omega of N odometry points at ``dt``, each
                                 plan in the frame of its own first pose (x = y = yaw = 0
                                 at index 0); yaw continuous (unwrapped) within a plan
``truth_plans``   (n, N, 5) f8   the same windows cut from the simulator's ground truth
``start_times``   (n,) f8        time (s) of each plan's first point in the run
``dt``            () f8          0.02 s
``max_speed``     () f8          the exploration preset (0.4, 1.0 or 2.0 m/s)
``seed``          () i8          the run's random seed
``trajectory``    (T, 5) f8      the whole smoothed trajectory, world frame
``truth_trajectory`` (T, 5) f8   the whole ground-truth trajectory, world frame
``odometry_pose`` (T, 3) f8      the raw pose feed (x, y, yaw), world frame
``odometry_velocity`` (T, 2) f8  the raw wheel-encoder velocities (v, omega)
``settings``      () str         JSON of the run's settings
================  =============  ==========================================================

Defaults follow the paper: N = 125 points of 0.02 s (a 2.5 s plan).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lflh_drake.io import atomic_write_npz

PLAN_LENGTH = 125
PLAN_DT = 0.02
PLAN_COLUMNS = ("x", "y", "yaw", "v", "omega")
# A plan whose speeds exceed these was not recorded in m/s and rad/s from a Jackal.
_PLAUSIBLE_SPEED = np.array([5.0, 10.0])


_OPTIONAL_ARRAYS = (
    "truth_plans",
    "start_times",
    "trajectory",
    "truth_trajectory",
    "odometry_pose",
    "odometry_velocity",
)


class PlanFileError(ValueError):
    """A plans file that does not follow the documented schema."""


def to_first_pose_frame(window: np.ndarray) -> np.ndarray:
    """Express a (N, 5) world-frame window in the frame of its first pose.

    Positions become p_P = R(-yaw_0) (p_W - p_W0); yaw becomes yaw - yaw_0. Velocities
    are body-frame quantities and stay as they are.
    """
    window = np.asarray(window, dtype=float)
    x0, y0, yaw0 = window[0, :3]
    cos0, sin0 = np.cos(yaw0), np.sin(yaw0)
    dx, dy = window[:, 0] - x0, window[:, 1] - y0
    plan = window.copy()
    plan[:, 0] = cos0 * dx + sin0 * dy
    plan[:, 1] = -sin0 * dx + cos0 * dy
    plan[:, 2] = window[:, 2] - yaw0
    return plan


def cut_plans(
    trajectory: np.ndarray, plan_length: int = PLAN_LENGTH, stride: int = 25
) -> tuple[np.ndarray, np.ndarray]:
    """Cut a (T, 5) world-frame trajectory into overlapping plans.

    Returns (plans (n, plan_length, 5) in their first-pose frames, start indices (n,)).
    The trajectory's yaw is unwrapped first so that yaw is continuous inside each plan.
    """
    trajectory = np.asarray(trajectory, dtype=float)
    if trajectory.ndim != 2 or trajectory.shape[1] != 5:
        raise ValueError(f"trajectory must have shape (T, 5), got {trajectory.shape}")
    if plan_length < 2 or stride < 1:
        raise ValueError(f"need plan_length >= 2 and stride >= 1, got {plan_length}, {stride}")
    trajectory = trajectory.copy()
    trajectory[:, 2] = np.unwrap(trajectory[:, 2])
    starts = np.arange(0, trajectory.shape[0] - plan_length + 1, stride)
    plans = np.stack([to_first_pose_frame(trajectory[s : s + plan_length]) for s in starts])
    return plans.reshape(len(starts), plan_length, 5), starts


@dataclass(frozen=True)
class PlanDataset:
    """A validated ``plans.npz``."""

    plans: np.ndarray
    dt: float
    max_speed: float
    seed: int
    settings: dict
    truth_plans: np.ndarray | None = None
    start_times: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    truth_trajectory: np.ndarray | None = None
    odometry_pose: np.ndarray | None = None
    odometry_velocity: np.ndarray | None = None

    def __len__(self) -> int:
        return self.plans.shape[0]


def save_plans(path: str | os.PathLike, dataset: PlanDataset) -> None:
    """Write ``dataset`` to ``path`` atomically in the documented schema."""
    arrays = {
        "plans": dataset.plans,
        "dt": np.float64(dataset.dt),
        "max_speed": np.float64(dataset.max_speed),
        "seed": np.int64(dataset.seed),
        "settings": np.array(json.dumps(dataset.settings, sort_keys=True)),
    }
    for key in _OPTIONAL_ARRAYS:
        value = getattr(dataset, key)
        if value is not None:
            arrays[key] = value
    atomic_write_npz(path, **arrays)


def validate_plans(plans: np.ndarray, dt: float, source: str = "plans") -> None:
    """Raise :class:`PlanFileError` unless ``plans`` follows the schema."""
    if plans.ndim != 3 or plans.shape[2] != 5 or plans.shape[1] < 2:
        raise PlanFileError(
            f"{source}: 'plans' must have shape (n, N, 5) with columns {PLAN_COLUMNS}, "
            f"got {plans.shape}"
        )
    if plans.shape[0] == 0:
        raise PlanFileError(f"{source}: 'plans' holds no plans")
    if not np.issubdtype(plans.dtype, np.floating):
        raise PlanFileError(f"{source}: 'plans' must be a float array, got {plans.dtype}")
    bad = ~np.isfinite(plans)
    if bad.any():
        index = int(np.argwhere(bad)[0][0])
        raise PlanFileError(f"{source}: 'plans' has NaN/inf values (first in plan {index})")
    if not np.isfinite(dt) or not 0.0 < dt < 1.0:
        raise PlanFileError(f"{source}: 'dt' must be a time step in seconds, got {dt}")
    origin_error = np.abs(plans[:, 0, :3]).max()
    if origin_error > 1e-6:
        raise PlanFileError(
            f"{source}: each plan must start at its own first pose (x = y = yaw = 0 at index "
            f"0); found a first pose {origin_error:.3g} away"
        )
    speeds = np.abs(plans[:, :, 3:5]).max(axis=(0, 1))
    if np.any(speeds > _PLAUSIBLE_SPEED):
        raise PlanFileError(
            f"{source}: |v|, |omega| reach {speeds[0]:.3g} m/s, {speeds[1]:.3g} rad/s; "
            "expected m/s and rad/s of a ground robot (at most 5 m/s, 10 rad/s)"
        )
    step = np.linalg.norm(np.diff(plans[:, :, :2], axis=1), axis=2).max()
    if step > _PLAUSIBLE_SPEED[0] * dt * 2.0:
        raise PlanFileError(
            f"{source}: consecutive positions jump by up to {step:.3g} m in dt = {dt} s; "
            "expected positions in metres"
        )


def load_plans(path: str | os.PathLike) -> PlanDataset:
    """Read and validate a ``plans.npz``; errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise PlanFileError(f"{path}: no such plans file")
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise PlanFileError(f"{path}: not a readable .npz file ({error})") from error
    with archive:
        missing = [k for k in ("plans", "dt") if k not in archive.files]
        if missing:
            raise PlanFileError(f"{path}: missing key(s) {missing}; expected the plans schema")
        plans = np.asarray(archive["plans"])
        dt = float(archive["dt"])
        validate_plans(plans, dt, str(path))
        optional = {
            key: np.asarray(archive[key], dtype=float)
            for key in _OPTIONAL_ARRAYS
            if key in archive.files
        }
        settings = json.loads(str(archive["settings"])) if "settings" in archive.files else {}
        return PlanDataset(
            plans=plans.astype(float),
            dt=dt,
            max_speed=float(archive["max_speed"]) if "max_speed" in archive.files else np.nan,
            seed=int(archive["seed"]) if "seed" in archive.files else -1,
            settings=settings,
            **optional,
        )
