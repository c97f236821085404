"""Cost of Ego-Planner on its own depth perception, by component, on one core.

A body flies the planner's own reference perfectly (position and velocity of the plan,
yaw toward the flight direction 1 s ahead, as Ego-Planner's trajectory server) through a
forest of the ``lflh`` preset (40 x 40 m, 400 pillars, 400 rings) to random goals 20 m
apart, seeing it with the 640 x 480 depth camera rendered at the pixels the map reads
(``EGO_CAMERA``: every 4th row and column, 160 x 120 rays): every frame (30 Hz, or
``--fusion-hz``) is fused (hits from every rendered pixel, free space from every 4th)
and the trajectory checked; the planner (``ego_planner_config()``, as it flies in the
closed loop) replans at 10 Hz. ``bench_uav_closed_loop.py`` times the whole loop.
Times are CPU times of this thread (the machine is shared).
Reported: time per simulated second by component (rendering is the camera's, not the
planner's), then per call: fusion of one frame (hits, free space, update), inflating the
whole window from scratch, A* around a colliding segment, one pair solve, one replan, and
the one-time CasADi build per number of control points. The flight's closest approach
to the obstacles (m) and peak reference speed are printed too.

Run: ``python benchmarks/bench_ego_local_planner.py [--seconds 20] [--seed 0]
[--fusion-hz 30]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from lflh_drake.depth_rendering import render_depth
from lflh_drake.diagrams.uav_collection import EGO_CAMERA, ego_planner_config
from lflh_drake.forests import distance_to_obstacles, generate_forest, random_free_point
from lflh_drake.navigation.ego_local_planner import EgoLocalPlanner
from lflh_drake.navigation.ego_replan import EgoReplanFsm, PlannerMode
from lflh_drake.navigation.voxel_map import CameraIntrinsics


def _minimum(function, repeats: int = 20) -> float:  # noqa: ANN001
    best = np.inf
    for _ in range(repeats):
        started = time.thread_time()
        function()
        best = min(best, time.thread_time() - started)
    return best


def fly(seconds: float, seed: int, fusion_hz: float = 30.0) -> dict:
    forest = generate_forest("lflh", seed)
    obstacles = forest.obstacles
    camera = EGO_CAMERA
    intrinsics = CameraIntrinsics.of(camera)
    config = ego_planner_config()
    planner = EgoLocalPlanner(config)
    # The one-time CasADi builds, apart from the flight: one Function per n in use.
    build_started = time.thread_time()
    planner.solver.prepare(range(9, 33))
    build_time = (time.thread_time() - build_started) / 24
    rng = np.random.default_rng(seed)
    position = np.array([*forest.start[:2], 1.0])
    fsm = EgoReplanFsm.create(planner, position, 0.0, seed)
    goal = random_free_point(forest, rng, 0.6, 1.0, away_from=position, min_separation=20.0)
    fsm.set_goal(goal, position)
    velocity, yaw = np.zeros(3), 0.0
    render_time, goals, path, speeds = 0.0, 0, [position], [0.0]
    solve_time = astar_time = 0.0
    solves = astar_calls = 0
    frames = int(round(seconds * fusion_hz))
    next_replan = 0.0
    for frame in range(frames):
        t = frame / fusion_hz
        state = fsm.trajectory.state(t)
        position, velocity = state[0], state[1]
        chord = fsm.trajectory.sample([t + 1.0])[0] - position
        if np.hypot(chord[0], chord[1]) > 0.1:
            yaw = float(np.arctan2(chord[1], chord[0]))
        X_WC = RigidTransform(RollPitchYaw(0.0, 0.0, yaw), position) @ camera.X_BC
        started = time.thread_time()
        depth = render_depth(X_WC, camera, obstacles)
        render_time += time.thread_time() - started
        fsm.fuse(depth, X_WC.GetAsMatrix4(), intrinsics, t, position, velocity)
        if t >= next_replan - 1e-9:
            next_replan += config.replan_period
            before = fsm.num_replans
            previous = fsm.trajectory
            fsm.replan(t, position, velocity)
            if fsm.num_replans > before and fsm.trajectory is not previous:
                stats = fsm.trajectory.stats
                solve_time += stats.solve_time
                solves += stats.solves
                astar_time += stats.astar_time
                astar_calls += stats.astar_calls
        path.append(position)
        speeds.append(float(np.linalg.norm(velocity)))
        if fsm.mode == PlannerMode.GOAL_REACHED:
            goals += 1
            goal = random_free_point(forest, rng, 0.6, 1.0, away_from=position, min_separation=20.0)
            fsm.set_goal(goal, position)
    clearance = distance_to_obstacles(forest, np.array(path))
    return {
        "fsm": fsm,
        "seconds": frames / fusion_hz,
        "render": render_time,
        "goals": goals,
        "clearance": float(clearance.min()),
        "peak_speed": float(max(speeds)),
        "solve": (solve_time, solves),
        "astar": (astar_time, astar_calls),
        "build": build_time,
        "camera": camera,
        "intrinsics": intrinsics,
        "depth": depth,
        "X_WC": X_WC.GetAsMatrix4(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated flight (s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--fusion-hz",
        type=float,
        default=30.0,
        help="frames fused per s (the camera's 30 Hz; Ego-Planner's grid map updates at 20 Hz)",
    )
    args = parser.parse_args()
    result = fly(args.seconds, args.seed, args.fusion_hz)
    fsm, seconds = result["fsm"], result["seconds"]
    times = fsm.times
    print(
        f"flight: {seconds:.1f} s simulated, {result['goals']} goals reached, "
        f"{fsm.num_replans} replans ({fsm.num_failures} failed), "
        f"{fsm.num_emergency_stops} emergency stops, closest approach "
        f"{result['clearance']:.2f} m, peak reference speed {result['peak_speed']:.2f} m/s"
    )
    print(f"\n{'component':<36}{'ms per simulated s':>20}{'calls per s':>14}")
    rows = [
        (f"fusion ({args.fusion_hz:g} Hz, 160x120 of 640x480)", times.fusion, times.fusions),
        (f"trajectory check ({args.fusion_hz:g} Hz)", times.check, times.checks),
        ("replanning (10 Hz + on collision)", times.replan, times.replans),
    ]
    for name, total, calls in rows:
        print(f"{name:<36}{1e3 * total / seconds:>20.1f}{calls / seconds:>14.1f}")
    planner_total = times.fusion + times.check + times.replan
    print(f"{'planner total':<36}{1e3 * planner_total / seconds:>20.1f}")
    print(f"{'(camera rendering, not the planner)':<36}{1e3 * result['render'] / seconds:>20.1f}")
    print(f"planner: {seconds / planner_total:.1f} x faster than real time")

    voxel_map, depth, X_WC = fsm.map, result["depth"], result["X_WC"]
    intrinsics = result["intrinsics"]
    R, p = X_WC[:3, :3], X_WC[:3, 3]
    hits = voxel_map._hit_voxels(depth, R, p, intrinsics)
    missed = voxel_map._missed_voxels(depth, R, p, intrinsics)[0]
    per_call = [
        (
            "fusion, hits (every rendered pixel)",
            _minimum(lambda: voxel_map._hit_voxels(depth, R, p, intrinsics)),
        ),
        (
            "fusion, free space (every 4th)",
            _minimum(lambda: voxel_map._missed_voxels(depth, R, p, intrinsics)),
        ),
        ("fusion, log-odds update", _minimum(lambda: voxel_map._update(hits, missed, 0, 0))),
        ("inflation of the window from scratch", _minimum(voxel_map._reinflate, 10)),
    ]
    solve_time, solves = result["solve"]
    astar_time, astar_calls = result["astar"]
    print(f"\n{'per call (min of repeats / flight mean)':<44}{'ms':>8}")
    for name, seconds_per_call in per_call:
        print(f"{name:<44}{1e3 * seconds_per_call:>8.2f}")
    astar_mean = astar_time / max(astar_calls, 1)
    print(f"{'A* around a colliding segment (mean)':<44}{1e3 * astar_mean:>8.2f}")
    print(f"{'pair solve, Newton (mean)':<44}{1e3 * solve_time / max(solves, 1):>8.2f}")
    print(f"{'replanning step (mean)':<44}{1e3 * times.replan / max(times.replans, 1):>8.2f}")
    print(f"{'CasADi build per n, once (mean)':<44}{1e3 * result['build']:>8.2f}")
    print(
        f"window {voxel_map.shape} voxels, {int(voxel_map.occupied.sum())} occupied; "
        f"{astar_calls} A* calls, {solves} solves"
    )


if __name__ == "__main__":
    main()
