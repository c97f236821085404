"""The quadrotor's flight-plan dataset ``plans.npz``: cutting, schema, validation.

Schema (written by ``lflh uav collect``; the shared part is in
:mod:`lflh_drake.datasets.common`):

=================  =============  =========================================================
key                shape, dtype   meaning
=================  =============  =========================================================
``plans``          (n, N, 9) f8   position, velocity, acceleration (x, y, z each; m, m/s,
                                  m/s^2) of N odometry points at ``dt``, each plan in the
                                  gravity-aligned frame P of its own first pose: origin at
                                  the first position, x along the body's heading (yaw) at
                                  that point, z up
``start_times``    (n,) f8        time (s) of each plan's first point in the run
``trajectory``     (T, 10) f8     the whole flight in W: p, v, a, then the body's yaw (rad,
                                  continuous within a segment)
``times``          (T,) f8        simulation time (s) of each trajectory row
``segments``       (S, 2) i8      [first, end) trajectory rows of each flight segment; a
                                  collision ends one and the flight restarts elsewhere;
                                  plans never cross from one segment into the next
``collisions``     (K, 4) f8      time (s) and position p_W (m) of each collision
``goals``          (G, 4) f8      time (s) each goal was issued and the goal p_W (m); only
                                  for flights to goals (``policy`` ego)
``dt``             () f8          0.005 s
``max_speed``      () f8          the policy's speed limit (m/s)
``seed``           () i8          the run's random seed
``policy``         () str         ``"ego"`` or ``"random"``
``robot``          () str         ``"quadrotor"``
``settings``       () str         JSON of the run's settings
=================  =============  =========================================================

Defaults follow the paper: N = 500 points of 0.005 s (a 2.5 s plan, its M = 500).
Velocity and acceleration are expressed in P as well (rotated, not re-measured): P moves
with no one, it is the first pose frozen.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from lflh_drake.datasets import jackal
from lflh_drake.datasets.common import (
    PlanFileError,
    check_array_shape,
    check_plans_array,
    check_time_step,
    cut_windows,
    read_plan_file,
    save_plan_file,
    settings_from,
)

ROBOT = "quadrotor"
PLAN_LENGTH = 500
PLAN_DT = 0.005
PLAN_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")
TRAJECTORY_COLUMNS = (*PLAN_COLUMNS, "yaw")
DESCRIPTION = (
    "a quadrotor plans file ('plans' (n, 500, 9): position, velocity, acceleration; "
    "lflh uav collect)"
)
# Beyond these the numbers were not m/s and m/s^2 of a small quadrotor.
_PLAUSIBLE_SPEED = 10.0
_PLAUSIBLE_ACCELERATION = 50.0


def to_flight_frame(window: np.ndarray) -> np.ndarray:
    """Express a (N, 10) window of W rows (p, v, a, yaw) in the frame P of its first pose.

    P is gravity-aligned: R_WP = Rz(yaw_0), p_WP = p_0. So p_P = Rz(-yaw_0) (p_W - p_0),
    v_P = Rz(-yaw_0) v_W, a_P = Rz(-yaw_0) a_W. Returns (N, 9).
    """
    window = np.asarray(window, dtype=float)
    cos0, sin0 = np.cos(window[0, 9]), np.sin(window[0, 9])
    vectors = window[:, :9].reshape(-1, 3, 3).copy()
    vectors[:, 0] -= window[0, :3]
    x, y = vectors[..., 0].copy(), vectors[..., 1].copy()
    vectors[..., 0] = cos0 * x + sin0 * y
    vectors[..., 1] = -sin0 * x + cos0 * y
    return vectors.reshape(-1, 9)


def cut_quadrotor_plans(
    trajectory: np.ndarray,
    plan_length: int = PLAN_LENGTH,
    stride: int = 100,
    segments: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Cut a (T, 10) W trajectory (p, v, a, yaw) into overlapping plans.

    Returns (plans (n, plan_length, 9) in their first-pose frames, start rows (n,)).
    Windows start every ``stride`` rows within each of ``segments`` ((S, 2) [first, end)
    rows; the whole trajectory when None).
    """
    trajectory = np.asarray(trajectory, dtype=float)
    if trajectory.ndim != 2 or trajectory.shape[1] != len(TRAJECTORY_COLUMNS):
        raise ValueError(
            f"trajectory must have shape (T, 10) with columns {TRAJECTORY_COLUMNS}, "
            f"got {trajectory.shape}"
        )
    return cut_windows(
        trajectory, plan_length, stride, to_flight_frame, len(PLAN_COLUMNS), segments
    )


@dataclass(frozen=True)
class QuadrotorPlanDataset:
    """A validated quadrotor ``plans.npz`` (the module docstring has the schema)."""

    plans: np.ndarray
    dt: float
    max_speed: float
    seed: int
    policy: str
    settings: dict = field(default_factory=dict)
    start_times: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    times: np.ndarray | None = None
    segments: np.ndarray | None = None
    collisions: np.ndarray | None = None
    goals: np.ndarray | None = None

    def __len__(self) -> int:
        return self.plans.shape[0]


_OPTIONAL_SHAPES: dict[str, tuple[int | None, ...]] = {
    "start_times": (None,),
    "trajectory": (None, len(TRAJECTORY_COLUMNS)),
    "times": (None,),
    "segments": (None, 2),
    "collisions": (None, 4),
    "goals": (None, 4),
}


def save_quadrotor_plans(path: str | os.PathLike, dataset: QuadrotorPlanDataset) -> None:
    """Write ``dataset`` to ``path`` atomically in the documented schema."""
    arrays = {
        "plans": dataset.plans,
        "dt": np.float64(dataset.dt),
        "max_speed": np.float64(dataset.max_speed),
        "seed": np.int64(dataset.seed),
        "policy": np.array(dataset.policy),
        **{key: getattr(dataset, key) for key in _OPTIONAL_SHAPES},
    }
    save_plan_file(path, ROBOT, dataset.settings, arrays)


def validate_quadrotor_plans(plans: np.ndarray, dt: float, source: str = "plans") -> None:
    """Raise :class:`PlanFileError` unless ``plans`` follows the schema: shape, finite
    values, each plan starting at its origin, speeds and steps of metres and seconds."""
    check_plans_array(plans, PLAN_COLUMNS, source, length_hint=f"N (N = {PLAN_LENGTH})")
    check_time_step(dt, source)
    origin_error = np.abs(plans[:, 0, :3]).max()
    if origin_error > 1e-6:
        raise PlanFileError(
            f"{source}: each plan must start at its own first position (x = y = z = 0 at "
            f"index 0); found a first point {origin_error:.3g} m away"
        )
    speed = np.linalg.norm(plans[:, :, 3:6], axis=2).max()
    acceleration = np.linalg.norm(plans[:, :, 6:9], axis=2).max()
    if speed > _PLAUSIBLE_SPEED or acceleration > _PLAUSIBLE_ACCELERATION:
        raise PlanFileError(
            f"{source}: |v|, |a| reach {speed:.3g} m/s, {acceleration:.3g} m/s^2; expected "
            f"m/s and m/s^2 of a quadrotor (at most {_PLAUSIBLE_SPEED:g} m/s, "
            f"{_PLAUSIBLE_ACCELERATION:g} m/s^2)"
        )
    step = np.linalg.norm(np.diff(plans[:, :, :3], axis=1), axis=2).max()
    if step > _PLAUSIBLE_SPEED * dt * 2.0:
        raise PlanFileError(
            f"{source}: consecutive positions jump by up to {step:.3g} m in dt = {dt} s; "
            "expected positions in metres"
        )


def load_quadrotor_plans(path: str | os.PathLike) -> QuadrotorPlanDataset:
    """Read and validate a quadrotor ``plans.npz``; errors name the file and the key (a
    Jackal's file is refused as such)."""
    source = str(path)
    arrays = read_plan_file(
        path,
        ROBOT,
        expected=DESCRIPTION,
        describe={ROBOT: DESCRIPTION, jackal.ROBOT: jackal.DESCRIPTION},
    )
    plans = arrays["plans"]
    dt = float(arrays["dt"])
    validate_quadrotor_plans(plans, dt, source)
    optional = {
        key: check_array_shape(arrays, key, shape, source)
        for key, shape in _OPTIONAL_SHAPES.items()
    }
    if optional["segments"] is not None:
        optional["segments"] = optional["segments"].astype(np.int64)
    return QuadrotorPlanDataset(
        plans=plans.astype(float),
        dt=dt,
        max_speed=float(arrays["max_speed"]) if "max_speed" in arrays else np.nan,
        seed=int(arrays["seed"]) if "seed" in arrays else -1,
        policy=str(arrays["policy"]) if "policy" in arrays else "",
        settings=settings_from(arrays, source),
        **optional,
    )
