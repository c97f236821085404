"""How much the quadrotor's learned planners rest on their depth image.

For each planner and each depth training set (its held-out split, as ``lflh uav planner
train`` makes it): the held-out position and velocity RMSE of the plan, then the same
with every pixel blanked to ``max_depth`` (nothing seen). A planner whose error barely
grows without the image plans from its other inputs (the local goal, v, omega).

Run: ``python benchmarks/bench_depth_planner_image_use.py [--planners quadrotor-2.0
quadrotor-random-2.0 quadrotor-random-2.1] [--data out/uav/depth-2.0 ...]``.
"""

from __future__ import annotations

import argparse

import torch

from lflh_drake.models import resolve_model
from lflh_drake.planner.depth_planner import load_depth_planner
from lflh_drake.planner.depth_training import (
    DepthPlannerTrainingConfig,
    held_out_errors,
    load_depth_training_set,
    split_plans,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--planners",
        nargs="+",
        default=["quadrotor-2.0", "quadrotor-random-2.0", "quadrotor-random-2.1"],
        help="shipped names or planner files",
    )
    parser.add_argument(
        "--data",
        nargs="+",
        default=["out/uav/depth-2.0", "out/uav/depth-random-2.0", "out/uav/depth-random-2.1"],
        help="depth training set folders (lflh uav synthesize)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    networks = {
        name: load_depth_planner(resolve_model(name, "planner"))[0] for name in args.planners
    }
    print(
        f"{'planner':<22} {'held-out set':<26} {'n':>6} {'pos RMSE':>9} {'vel RMSE':>9} "
        f"{'pos blank':>10} {'vel blank':>10} {'ratio':>6}"
    )
    held_out_fraction = DepthPlannerTrainingConfig().held_out_fraction
    for folder in args.data:
        data = load_depth_training_set(folder)
        for name, network in networks.items():
            _, position, velocity = held_out_errors(network, data)
            _, blank_position, blank_velocity = held_out_errors(network, data, blank_image=True)
            count = int(split_plans(data.plan_index, held_out_fraction).sum())
            print(
                f"{name:<22} {folder:<26} {count:>6} {position:>9.3f} {velocity:>9.3f} "
                f"{blank_position:>10.3f} {blank_velocity:>10.3f} {blank_position / position:>6.2f}"
            )


if __name__ == "__main__":
    main()
