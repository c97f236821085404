"""Wall time per simulated minute of ``lflh uav collect``, for each way of flying.

The issue's target: a 20-minute ``--policy ego`` dataset in at most 15 minutes of wall
time, i.e. at most 45 s per simulated minute. Rows:

- ``random``: the 3D pi_rand in open space;
- ``ego / straight-line``: the collection diagram in the ``record`` forest with the
  obstacle-blind stand-in planner (goals, collision monitor, restarts, no planning);
- ``ego / Ego-Planner, blank camera``: Ego-Planner in the loop on depth images that see
  nothing (its map stays empty, so this is its planning floor, without fusion);
- ``ego / Ego-Planner``: the real ``--policy ego``: Ego-Planner on its depth camera
  (the 640 x 480 camera at every 4th pixel, 30 Hz), each frame fused at its capture pose.

Usage: ``python benchmarks/bench_uav_collect.py [--minutes 1.0] [--seed 0]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.primitives import ConstantValueSource

from lflh_drake.diagrams.uav_collection import (
    EGO_CAMERA,
    PlannerWiring,
    UavCollectionSettings,
    add_ego_planner,
    run_uav_collection,
)

TARGET_SECONDS_PER_MINUTE = 15 * 60 / 20


def blank_camera_ego(wiring: PlannerWiring):
    blank = np.zeros((EGO_CAMERA.height, EGO_CAMERA.width), np.float32)
    depth = wiring.builder.AddSystem(ConstantValueSource(AbstractValue.Make(blank)))
    return add_ego_planner(wiring, depth.get_output_port(0), EGO_CAMERA)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=1.0, help="simulated minutes per row")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = [
        ("random", dict(policy="random"), None),
        ("ego / straight-line", dict(policy="ego", planner="straight-line"), None),
        ("ego / Ego-Planner, blank camera", dict(policy="ego"), blank_camera_ego),
        ("ego / Ego-Planner", dict(policy="ego", planner="ego"), None),
    ]
    print(
        f"{'policy / planner':34s} {'sim min':>7s} {'wall s':>7s} {'s/sim min':>9s} "
        f"{'20 min':>7s} {'plans':>6s} {'crashes':>7s} {'mean |v|':>8s}"
    )
    for name, options, planner in rows:
        settings = UavCollectionSettings(minutes=args.minutes, seed=args.seed, **options)
        started = time.perf_counter()
        try:
            dataset = run_uav_collection(settings, planner=planner)
        except ValueError as error:
            print(f"{name:34s} unavailable: {error}")
            continue
        wall = time.perf_counter() - started
        per_minute = wall / args.minutes
        speed = np.linalg.norm(dataset.trajectory[:, 3:6], axis=1).mean()
        print(
            f"{name:34s} {args.minutes:7.2f} {wall:7.1f} {per_minute:9.1f} "
            f"{20 * per_minute / 60:6.1f}m {len(dataset):6d} {len(dataset.collisions):7d} "
            f"{speed:8.2f}"
        )
    print(
        f"target: a 20-minute ego dataset in <= 15 min wall = "
        f"{TARGET_SECONDS_PER_MINUTE:.0f} s per simulated minute"
    )


if __name__ == "__main__":
    main()
