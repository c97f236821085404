"""Each robot's settings of learned hallucination, chosen from the plans file.

``lflh hallucinate train|eval`` read the ``robot`` marker of a plans file
(:mod:`lflh_drake.datasets.common`) and take that robot's :class:`HallucinationSetup`:
the model and loss settings (:class:`HallucinationConfig`) and the decoder's problem
(:class:`EgoPlannerConfig`). Everything else (encoder, losses, training, metrics) is one
code path for D = 2 and D = 3.

- Jackal (2D): 10 axis-aligned ellipses, the paper's 2D weights; plans (n, 125, 5).
- Quadrotor (3D, paper Sec. IV-B and the authors' code, field notes section 3): 15
  axis-aligned ellipsoids, size prior mean 0.6 m and variance 0.2 m^2, clearance
  c = 0.6 m, lambda_1 = 0.5, lambda_2 = 5.0; the 3D Ego-Planner with its weights
  1.0 / 0.5 / 0.1, v_max 2 m/s, a_max 3 m/s^2 and per-axis limits as its code has them.
  Plans (n, 500, 9) at 0.005 s; every 4th point is kept, 125 points at 0.02 s
  (t = 0 .. 2.48 s, the last kept point is the decoder's goal). The spline has 13 control
  points at a 0.248 s knot span, so it has no detail that 0.02 s samples miss (it bends
  at most every 0.25 s), and the sum over 125 points balances the reconstruction against
  the regularisers at the paper's N = 125 and its weights: with 500 points the same
  error would weigh 4 x more beside them.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lflh_drake.datasets import PlanFileError, load_plans, load_quadrotor_plans
from lflh_drake.datasets import jackal as jackal_plans
from lflh_drake.datasets import quadrotor as quadrotor_plans
from lflh_drake.ego_planner import EgoPlannerConfig
from lflh_drake.hallucination.model import HallucinationConfig
from lflh_drake.robots import JACKAL

# Ego-Planner's collision term is a soft penalty: its plans sink into the clearance zone
# until collision and smoothness forces balance, about 0.25-0.35 m short of a 0.5 m
# clearance. For the re-plan among obstacles to reproduce p while every obstacle keeps
# c = 0.5 m from p, the decoder plans with a wider safety distance. Measured on held-out
# 2.0 m/s plans after 60 epochs (margin 0.15 m, ramp 25 unless noted):
#
#   decoder clearance   recon / no-obstacle   cross-track ratio   valid fraction
#   0.5 (margin 0.1, ramp 10)     0.55               0.45               0.48
#   0.75 (margin 0.1, ramp 10)    0.39               0.32               0.59
#   1.0 (margin 0.1)              0.29               0.26               0.86
#   1.0 (margin 0.2)              0.35               0.34               0.97
#   1.2                           0.29               0.23               0.94
#
# The smoothness and feasibility weights stay Ego-Planner's, so the no-obstacle baseline
# is the planner's own.
HALLUCINATION_DECODER = EgoPlannerConfig(clearance=1.2)

QUADROTOR_MODEL = HallucinationConfig(
    num_obstacles=15,
    dim=3,
    plan_length=125,
    robot=quadrotor_plans.ROBOT,
    plan_stride=4,
    lambda_prior=0.5,
    lambda_collision=5.0,
    clearance=0.6,
    size_prior_mean=0.6,
    size_prior_variance=0.2,
    # Surfaces of prior-sized obstacles just outside the clearance: 0.6 + 0.6 + 0.15 m.
    initial_lateral_offset=1.35,
    # The size prior's variance (0.2 m^2, a standard deviation of 0.45 m around 0.6 m)
    # makes sampled sizes vary widely; without the anchoring their surfaces came and went
    # from the plan, and the re-plans among samples were much worse than among the mean set
    # (below).
    surface_anchored=True,
    # Velocity errors weigh 4 x in the reconstruction: measured below, the cross-track
    # ratio fell from 0.39 (weight 1) to 0.26, while 0.25 raised it to 0.52.
    velocity_weight=4.0,
)
# The decoder's safety distance is wider than c for the reason given above
# HALLUCINATION_DECODER. Measured on the held-out end (240 plans) of the 20-minute
# `--policy ego` flight (seed 0), one obstacle set sampled per plan; 16-20 epochs:
#
#   decoder clearance, model           recon / no-obstacle   cross-track ratio   valid
#   1.2                                       0.59                 0.42           0.97
#   1.5                                       0.53                 0.46           1.00
#   1.5, surface-anchored sizes               0.51                 0.39           0.93
#   2.0, surface-anchored sizes               0.58                 0.50           0.97
#   1.5, surface-anchored, velocity weight 0.25   0.64             0.52           0.95
#   1.5, surface-anchored, velocity weight 2      0.47             0.36           0.97
#   1.5, surface-anchored, velocity weight 4      0.41             0.26           0.98
#   1.5, surface-anchored, velocity weight 8      0.42             0.31           0.97
#
# (without the anchoring, the mean set of the 1.5 model gave a cross-track ratio of 0.37
# against 0.46 for the sampled sets; with it, 0.37 and 0.39). One thread: the quadrotor's
# training leaves the second core to others.
QUADROTOR_DECODER = EgoPlannerConfig(
    dim=3,
    num_obstacles=15,
    clearance=1.5,
    max_velocity=2.0,
    max_acceleration=3.0,
    feasibility_norm="axis",
    num_threads=1,
)


@dataclass(frozen=True)
class HallucinationSetup:
    """One robot's hallucination settings and its plans loader."""

    robot: str
    description: str  # its plans files in words, for errors
    model: HallucinationConfig
    decoder: EgoPlannerConfig
    load: Callable[[str | os.PathLike], Any]


SETUPS = {
    jackal_plans.ROBOT: HallucinationSetup(
        jackal_plans.ROBOT,
        "2D Jackal plans (n, 125, 5)",
        HallucinationConfig(),
        HALLUCINATION_DECODER,
        load_plans,
    ),
    quadrotor_plans.ROBOT: HallucinationSetup(
        quadrotor_plans.ROBOT,
        "3D quadrotor plans (n, 500, 9)",
        QUADROTOR_MODEL,
        QUADROTOR_DECODER,
        load_quadrotor_plans,
    ),
}


# Named (model, decoder) changes to a robot's setup, ``lflh hallucinate train --preset``.
# "authors": the setup as it is. "tight" (Jackal): obstacles that explain the plans from
# close by (issue 12): a decoder 10 x stiffer than Ego-Planner's (lambda_c 5.0) at a
# 0.6 m safety distance, and the regulariser and validity check on the robot's box, so
# that c = 5 cm (the ``tight`` synthesis filter's) means the robot fits with 5 cm to
# spare; the regulariser acts from c + 0.15 m as the authors' preset does. Measured on
# the 356 plans of `lflh collect --max-speed 2.0 --minutes 3 --seed 7` after an equal
# budget (20 epochs on the 596 plans of a 5-minute seed-0 run; 8 epochs on its first 240
# for the exact pair), `benchmarks/bench_hallucination.py` (valid: the model's own check;
# sink: safety distance minus the re-plan's nearest distance 0.5 s from its pinned ends;
# dist: nearest obstacle to the plan's centre line; gap: to the robot's box; m):
#
#   decoder (safety, lambda_c), model     ratio  x-ratio  valid  box5cm  sink50  dist50  gap50
#   shipped jackal-2.0 (1.2, 0.5), centre  0.31   0.22    0.94   0.99    0.31    0.69   0.39
#   1.2, 0.5, centre c 0.5 (authors)       0.39   0.35    0.95   0.99    0.18    0.76   0.46
#   0.6, 5.0, box c 0.05, margin 0.05      0.45   0.35    0.72   0.72    0.01    0.41   0.12
#   0.5, 5.0, box c 0.05, margin 0.05      0.54   0.42    0.83   0.83   -0.01    0.41   0.14
#   0.6, 5.0, box c 0.05, margin 0.15      0.49   0.42    0.91   0.91    0.01    0.47   0.19
#   240 plans, 8 epochs, margin 0.05: anchor  0.68  0.56  0.84   0.84   -0.04    0.52   0.26
#   240 plans, 8 epochs, margin 0.05: exact   0.76  0.66  0.76   0.76   -0.01    0.46   0.19
#
# The stiffness, not the distance model, keeps the re-plans out of their clearance: among
# the same learned obstacles (the margin-0.05 model) lambda_c 0.5 / 5 gave a median sink
# of 0.053 / 0.010 m, the exact distance the same as the anchor's (the obstacles are
# nearly discs, for which the anchor's half-plane is the tangent one), and training
# through the exact distance was worse at an equal budget and ~2 x slower.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "authors": {},
    "tight": {
        jackal_plans.ROBOT: {
            "model": {"footprint": JACKAL.footprint, "clearance": 0.05},
            "decoder": {"clearance": 0.6, "collision_weight": 5.0},
        }
    },
}


def preset_configs(
    setup: HallucinationSetup, preset: str
) -> tuple[HallucinationConfig, EgoPlannerConfig]:
    """(model, decoder) of ``setup`` changed as :data:`PRESETS` ``[preset]`` says;
    ValueError naming the preset and the robot where it has none for that robot."""
    if preset not in PRESETS:
        raise ValueError(f"unknown hallucination preset {preset!r}; known: {sorted(PRESETS)}")
    if not PRESETS[preset]:
        return setup.model, setup.decoder
    if setup.robot not in PRESETS[preset]:
        raise ValueError(
            f"hallucination preset {preset!r} is defined for {sorted(PRESETS[preset])}, "
            f"not for the {setup.robot} plans given"
        )
    changes = PRESETS[preset][setup.robot]
    return (
        dataclasses.replace(setup.model, **changes.get("model", {})),
        dataclasses.replace(setup.decoder, **changes.get("decoder", {})),
    )


class ConfigurationMismatchError(PlanFileError):
    """Plans of one robot given to a model or checkpoint of another."""


def setup_for_robot(robot: str) -> HallucinationSetup:
    if robot not in SETUPS:
        raise ValueError(f"no hallucination setup for robot {robot!r}; known: {sorted(SETUPS)}")
    return SETUPS[robot]


def plans_file_robot(path: str | os.PathLike) -> str:
    """The robot whose plans ``path`` holds (its ``robot`` marker; files from before the
    marker are told apart by their columns). Unreadable files are left to the loaders,
    whose errors name the problem: they are reported here as the Jackal's."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            if "robot" in archive.files:
                return str(archive["robot"])
            if "plans" in archive.files and archive["plans"].shape[-1:] == (9,):
                return quadrotor_plans.ROBOT
    except (OSError, ValueError, EOFError):
        pass
    return jackal_plans.ROBOT


def load_plans_for(
    path: str | os.PathLike, expected: HallucinationConfig | None = None, what: str = ""
) -> tuple[HallucinationSetup, Any]:
    """(setup, dataset) of the plans file at ``path``.

    With ``expected`` (a trained model's or a checkpoint's configuration, described by
    ``what``), plans of another robot are refused with a
    :class:`ConfigurationMismatchError` naming both.
    """
    robot = plans_file_robot(path)
    if expected is not None and robot != expected.robot:
        found = SETUPS[robot].description if robot in SETUPS else f"plans of robot {robot!r}"
        wanted = SETUPS[expected.robot].description if expected.robot in SETUPS else ""
        raise ConfigurationMismatchError(
            f"{path}: holds {found}, but {what or 'the model'} is a {expected.dim}D "
            f"{expected.robot} hallucinator that expects {wanted}"
        )
    setup = setup_for_robot(robot)
    return setup, setup.load(path)


def model_plans(
    plans: np.ndarray, config: HallucinationConfig, source: str = "plans"
) -> np.ndarray:
    """Recorded plans (n, M, C) -> the (n, N, C) plans the model sees: every
    ``plan_stride``-th point. ValueError naming ``source`` unless the shape fits."""
    plans = np.asarray(plans, dtype=np.float64)
    columns, stride = config.plan_columns, config.plan_stride
    recorded = config.plan_length * stride - (stride - 1)  # fewest points that give N
    if (
        plans.ndim != 3
        or plans.shape[2] != columns
        or not recorded <= plans.shape[1] <= recorded + stride - 1
    ):
        expected = SETUPS[config.robot].description if config.robot in SETUPS else ""
        raise ConfigurationMismatchError(
            f"{source}: shape {plans.shape} does not fit this {config.dim}D {config.robot} "
            f"hallucinator; it expects {expected}"
        )
    return plans[:, ::stride]
