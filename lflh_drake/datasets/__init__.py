"""Motion-plan datasets (``plans.npz``) of both robots.

- :mod:`~lflh_drake.datasets.common`: what every plans file shares (windows cut at a
  stride, the ``robot`` marker, atomic writes, settings JSON, validation errors that name
  the file and the key);
- :mod:`~lflh_drake.datasets.jackal`: the Jackal's plans (n, 125, 5) from ``lflh collect``;
  its names are also importable from here, as they always were;
- :mod:`~lflh_drake.datasets.quadrotor`: the quadrotor's plans (n, 500, 9) from
  ``lflh uav collect``.

Each loader refuses the other robot's file with a message saying what it expected.
"""

from lflh_drake.datasets.common import PlanFileError, cut_windows, window_starts
from lflh_drake.datasets.jackal import (
    PLAN_COLUMNS,
    PLAN_DT,
    PLAN_LENGTH,
    PlanDataset,
    cut_plans,
    load_plans,
    save_plans,
    to_first_pose_frame,
    validate_plans,
)
from lflh_drake.datasets.quadrotor import (
    QuadrotorPlanDataset,
    cut_quadrotor_plans,
    load_quadrotor_plans,
    save_quadrotor_plans,
    to_flight_frame,
    validate_quadrotor_plans,
)

__all__ = [
    "PLAN_COLUMNS",
    "PLAN_DT",
    "PLAN_LENGTH",
    "PlanDataset",
    "PlanFileError",
    "QuadrotorPlanDataset",
    "cut_plans",
    "cut_quadrotor_plans",
    "cut_windows",
    "load_plans",
    "load_quadrotor_plans",
    "save_plans",
    "save_quadrotor_plans",
    "to_first_pose_frame",
    "to_flight_frame",
    "validate_plans",
    "validate_quadrotor_plans",
    "window_starts",
]
