"""Costs and accuracy of the quadrotor evaluation harness (``lflh uav evaluate``).

Prints, for forests of the ``lflh`` preset (40 x 40 m, 400 pillars, 400 rings):

- the flight plane (the body sphere's free space at 1 m on a 0.05 m grid): build time,
  the A* moves' tables, free and reachable fractions;
- l_i for goals drawn as the harness draws them: wall time per goal, l_i against the
  straight line, and the same l_i on a 0.025 m grid (the grid's error in practice);
- the swept-sphere collision check: cost per query and the share of steps queried in an
  oracle flight;
- one oracle trial (``--minutes`` simulated minutes): wall time and its split.

Run: ``python benchmarks/bench_uav_evaluation.py [--seeds 0 1] [--goals 4] [--minutes 1]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lflh_drake.diagrams.closed_loop_uav import TrialSettings, run_trial
from lflh_drake.forests import distance_to_obstacles, resolve_forest
from lflh_drake.robots import QUADROTOR
from lflh_drake.uav.paths import ForestClearance, GoalDraws, flight_plane, shortest_path

TOLERANCE = 2.0  # m, the goal tolerance l_i stops at


def _timed(function, *args, **kwargs):
    started = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - started


def bench_paths(seed: int, goals: int) -> None:
    forest = resolve_forest("lflh", seed)
    radius = QUADROTOR.collision_radius
    plane, build_s = _timed(flight_plane, forest, 1.0, radius, 0.05)
    _, moves_s = _timed(lambda: plane._moves)
    draws = GoalDraws(forest, plane, forest.start, seed)
    print(
        f"seed {seed}: flight plane {plane.free.shape[0]} x {plane.free.shape[1]} cells in "
        f"{build_s:.2f} s (+ {moves_s:.2f} s of A* move tables), free "
        f"{plane.free.mean():.3f}, reachable {draws.reachable.mean():.3f}"
    )
    fine = flight_plane(forest, 1.0, radius, 0.025)
    previous = forest.start
    for k in range(goals):
        goal = draws[k]
        (length, _), path_s = _timed(
            shortest_path, plane, previous, goal, draws.reachable, TOLERANCE
        )
        fine_length = shortest_path(fine, previous, goal, None, TOLERANCE)[0]
        straight = np.linalg.norm(goal - previous) - TOLERANCE
        print(
            f"  goal {k}: l_i {length:6.2f} m in {path_s:.2f} s; straight line "
            f"{straight:6.2f} m (x{length / straight:.3f}); at 0.025 m {fine_length:6.2f} m "
            f"(0.05 m grid {100 * (length / fine_length - 1):+.2f} %)"
        )
        previous = goal


def bench_clearance(seed: int) -> None:
    """Queries along a 40 m line in 2 cm steps (one per step at 2 m/s, 100 Hz): the local
    subset is rebuilt every metre."""
    forest = resolve_forest("lflh", seed)
    clearance = ForestClearance(forest)
    x = np.arange(-20.0, 20.0, 0.02)
    points = np.column_stack([x, np.full_like(x, 0.3), np.ones_like(x)])
    _, seconds = _timed(lambda: [clearance(p[None]) for p in points])
    _, full_seconds = _timed(lambda: [distance_to_obstacles(forest, p) for p in points[:200]])
    print(
        f"seed {seed}: clearance query along a flight {1e6 * seconds / len(points):.0f} us "
        f"(the whole forest: {1e6 * full_seconds / 200:.0f} us)"
    )


def bench_trial(seed: int, minutes: float) -> None:
    settings = TrialSettings(seed=seed, forest="lflh", planner="oracle", max_minutes=minutes)
    result, seconds = _timed(run_trial, settings)
    row = result.to_row()
    print(
        f"seed {seed}: oracle trial, {row['survival_time_s']:.0f} s simulated in {seconds:.1f} s "
        f"wall ({row['real_time_factor']:.1f} x real time): end {row['end']}, "
        f"{row['goals_reached']} goals reached, SPL {row['spl']:.3f}, "
        f"{row['survival_distance_m']:.0f} m; {row['clearance_queries']} of {row['steps']} "
        f"steps needed clearance queries; min clearance {row['min_clearance_m']:.3f} m"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--goals", type=int, default=4)
    parser.add_argument("--minutes", type=float, default=1.0)
    args = parser.parse_args()
    for seed in args.seeds:
        bench_paths(seed, args.goals)
        bench_clearance(seed)
    bench_trial(args.seeds[0], args.minutes)


if __name__ == "__main__":
    main()
