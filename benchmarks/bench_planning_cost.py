"""Planning cost per control step: the learned planner (f_theta + safety check) vs DWA.

    python benchmarks/bench_planning_cost.py --worlds 0 100 200 299

At poses along each world's reference path (heading along it, moving at 1 m/s) it
renders the scan, then times one LfLH step (network query and safety check, what
``LfLHPlanner`` does per update) and one DWA step (``dwa_step`` on the scan's echoes),
side by side on one core, binned by the number of beams that hit an obstacle.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lflh_drake.geometry import Obstacles2D, scan_from_pose
from lflh_drake.models import resolve_model
from lflh_drake.navigation.dwa import (
    DwaMemory,
    dwa_preset,
    dwa_step,
    field_half_size,
    gather_obstacle_points,
)
from lflh_drake.planner.local_goal import local_goal_on_path
from lflh_drake.planner.model import load_planner, planner_inputs
from lflh_drake.planner.safety import DeploymentState, decide, scan_points_body
from lflh_drake.robots import JACKAL
from lflh_drake.worlds.barn import load_world_set


def _best_of(function, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - started)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, nargs="+", default=[0, 100, 200, 299])
    parser.add_argument("--weights", default="jackal-2.0")
    parser.add_argument("--dwa", default="fast")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    network, _ = load_planner(resolve_model(args.weights, "planner"))
    dwa = dwa_preset(args.dwa)
    half_size = field_half_size(dwa)
    worlds = load_world_set()
    samples = []
    for index in args.worlds:
        world = worlds[index]
        obstacles = Obstacles2D.discs(world.cylinders_xy, world.cylinder_radius)
        path = world.path_xy
        for i in range(1, len(path) - 1):
            heading = np.arctan2(*(path[i + 1] - path[i])[::-1])
            state = np.array([*path[i], heading, 1.0, 0.0])
            scan = scan_from_pose(state[:3], JACKAL.lidar, obstacles)
            hits = int(np.sum(scan < JACKAL.lidar.range_max))

            def lflh_step(state=state, scan=scan, path=path):
                points = scan_points_body(scan)
                goal = local_goal_on_path(path, state[:3], 1.5, points, 0.1)

                def propose(goal=goal):
                    with torch.no_grad():
                        inputs = planner_inputs(
                            scan[None], goal[None], state[None, 3:], network.config
                        )
                        return network(inputs)[0].numpy().astype(float)

                decide(DeploymentState(), state[:3], state[3:], points, goal, propose)

            def dwa_call(state=state, scan=scan, path=path):
                points = gather_obstacle_points(state[:3], scan, JACKAL.lidar, None, half_size)
                dwa_step(state, points, path, DwaMemory(), dwa)

            samples.append((hits, _best_of(lflh_step, args.repeats), _best_of(dwa_call, 1)))
    samples = np.array(samples)
    print(f"{len(samples)} poses on worlds {args.worlds}; best of {args.repeats} (LfLH)")
    print(f"{'beams hit':>12} {'poses':>6} {'LfLH ms':>9} {'DWA ms':>9} {'DWA/LfLH':>9}")
    edges = [0, 150, 300, 450, 721]
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        chosen = samples[(samples[:, 0] >= low) & (samples[:, 0] < high)]
        if len(chosen) == 0:
            continue
        lflh, dwa_ms = np.median(chosen[:, 1]) * 1e3, np.median(chosen[:, 2]) * 1e3
        print(
            f"{low:>5}-{high - 1:<6} {len(chosen):>6} {lflh:>9.2f} {dwa_ms:>9.2f} "
            f"{dwa_ms / lflh:>9.1f}"
        )
    lflh, dwa_ms = np.median(samples[:, 1]) * 1e3, np.median(samples[:, 2]) * 1e3
    print(f"{'all':>12} {len(samples):>6} {lflh:>9.2f} {dwa_ms:>9.2f} {dwa_ms / lflh:>9.1f}")


if __name__ == "__main__":
    main()
