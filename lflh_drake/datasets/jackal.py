"""The Jackal's motion-plan dataset ``plans.npz``: cutting, schema, validation.

Schema of ``plans.npz`` (written by ``lflh collect``; the shared part is in
:mod:`lflh_drake.datasets.common`):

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
``robot``         () str         ``"jackal"`` (absent in files from before the marker)
``settings``      () str         JSON of the run's settings
================  =============  ==========================================================

Defaults follow the paper: N = 125 points of 0.02 s (a 2.5 s plan).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from lflh_drake.datasets.common import (
    PlanFileError,
    check_plans_array,
    check_time_step,
    cut_windows,
    read_plan_file,
    save_plan_file,
    settings_from,
)

ROBOT = "jackal"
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

# What a Jackal plans file is, in the words of errors about the wrong robot's file.
DESCRIPTION = "a Jackal plans file ('plans' (n, 125, 5): x, y, yaw, v, omega; lflh collect)"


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
    trajectory = trajectory.copy()
    trajectory[:, 2] = np.unwrap(trajectory[:, 2])
    return cut_windows(trajectory, plan_length, stride, to_first_pose_frame, len(PLAN_COLUMNS))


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
        **{key: getattr(dataset, key) for key in _OPTIONAL_ARRAYS},
    }
    save_plan_file(path, ROBOT, dataset.settings, arrays)


def validate_plans(plans: np.ndarray, dt: float, source: str = "plans") -> None:
    """Raise :class:`PlanFileError` unless ``plans`` follows the schema."""
    check_plans_array(plans, PLAN_COLUMNS, source)
    check_time_step(dt, source)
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
    """Read and validate a Jackal ``plans.npz``; errors name the file and the key (a
    quadrotor's file is refused as such)."""
    # Imported here: the quadrotor module imports this one for the descriptions.
    from lflh_drake.datasets import quadrotor

    source = str(path)
    arrays = read_plan_file(
        path,
        ROBOT,
        expected=DESCRIPTION,
        describe={ROBOT: DESCRIPTION, quadrotor.ROBOT: quadrotor.DESCRIPTION},
    )
    plans = arrays["plans"]
    dt = float(arrays["dt"])
    validate_plans(plans, dt, source)
    return PlanDataset(
        plans=plans.astype(float),
        dt=dt,
        max_speed=float(arrays["max_speed"]) if "max_speed" in arrays else np.nan,
        seed=int(arrays["seed"]) if "seed" in arrays else -1,
        settings=settings_from(arrays, source),
        **{key: arrays[key].astype(float) for key in _OPTIONAL_ARRAYS if key in arrays},
    )
