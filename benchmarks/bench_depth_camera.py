"""Frames per second of the analytic depth renderer (``render_depth``), on one core.

Scenes: random forests in a 40 x 40 m field as Ego-Planner's simulator draws them,
pillars of radius 0.25-0.6 m and heights 0-3 m (from 0.5 m below the ground), 250 or 800
of them, and the ``lflh``-like field of 400 pillars and 400 rings (ellipses of semi-axes
~0.9 x 0.8 m, tube radius 0.05 m, 24 capsules each). The camera flies at 1.5 m, at
random poses inside the field that are at least 0.3 m clear of every obstacle, level or
tilted as in flight (roll and pitch up to 0.3 rad). Each case renders the same poses
several times and reports the median and the fastest frame.

Usage: python benchmarks/bench_depth_camera.py [--poses 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from lflh_drake.depth_rendering import camera_pose, render_depth
from lflh_drake.geometry3d import Obstacles3D, ring_capsules, sphere_clearance
from lflh_drake.robots import DepthCameraConfig

FIELD = 40.0  # m, side of the square field centred on the origin


def forest(rng: np.random.Generator, pillars: int, rings: int) -> Obstacles3D:
    """Pillars (and rings) uniformly in the field, on a ground plane at z = 0."""
    half = FIELD / 2
    cylinders = np.column_stack(
        [
            rng.uniform(-half, half, (pillars, 2)),
            rng.uniform(0.25, 0.6, pillars),
            np.full(pillars, -0.5),
            rng.uniform(0.0, 3.0, pillars),
        ]
    )
    capsules = [
        ring_capsules(
            np.array([*rng.uniform(-half, half, 2), rng.uniform(0.7, 2.0)]),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(0.8, 1.0),
            rng.uniform(0.8, 1.2),
            0.05,
        )
        for _ in range(rings)
    ]
    return Obstacles3D(cylinders, np.vstack([np.zeros((0, 7)), *capsules]), np.zeros((0, 6)), 0.0)


def poses(
    rng: np.random.Generator, obstacles: Obstacles3D, count: int, tilt: float
) -> list[RigidTransform]:
    """Body poses X_WB at 1.5 m, 0.3 m clear of every obstacle, yaw uniform."""
    found = []
    while len(found) < count:
        p_WB = np.array([*rng.uniform(-FIELD / 2 + 5, FIELD / 2 - 5, 2), 1.5])
        if sphere_clearance(p_WB[None], obstacles)[0] < 0.3:
            continue
        roll, pitch = rng.uniform(-tilt, tilt, 2)
        found.append(RigidTransform(RollPitchYaw(roll, pitch, rng.uniform(-np.pi, np.pi)), p_WB))
    return found


def frame_times(
    camera: DepthCameraConfig, obstacles: Obstacles3D, X_WBs: list[RigidTransform], repeats: int
) -> np.ndarray:
    """Seconds per frame, each pose rendered ``repeats`` times (after one warm-up)."""
    X_WCs = [camera_pose(X_WB, camera) for X_WB in X_WBs]
    render_depth(X_WCs[0], camera, obstacles)
    times = []
    for _ in range(repeats):
        for X_WC in X_WCs:
            start = time.perf_counter()
            render_depth(X_WC, camera, obstacles)
            times.append(time.perf_counter() - start)
    return np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=20, help="camera poses per scene")
    parser.add_argument("--repeats", type=int, default=3, help="renders of each pose")
    args = parser.parse_args()
    if args.poses < 1 or args.repeats < 1:
        parser.error("--poses and --repeats must be >= 1")

    rng = np.random.default_rng(0)
    scenes = [
        ("250 pillars", forest(rng, 250, 0)),
        ("800 pillars", forest(rng, 800, 0)),
        ("400 pillars + 400 rings", forest(rng, 400, 400)),
    ]
    cameras = [DepthCameraConfig.preset(name) for name in ("640x480", "160x120", "64x48")]
    print(
        f"{args.poses} poses x {args.repeats} renders per case; camera 1.5 m up, "
        "range 0.1-5 m; ms per frame\n"
    )
    print(
        f"{'scene':<25} {'attitude':<9} {'image':>8} {'median':>8} {'fastest':>8} "
        f"{'fps':>6} {'hit px':>7}"
    )
    for scene, obstacles in scenes:
        for attitude, tilt in (("level", 0.0), ("tilted", 0.3)):
            X_WBs = poses(np.random.default_rng(1), obstacles, args.poses, tilt)
            for camera in cameras:
                times = frame_times(camera, obstacles, X_WBs, args.repeats)
                hits = np.mean(
                    [
                        (render_depth(camera_pose(X, camera), camera, obstacles) > 0).mean()
                        for X in X_WBs
                    ]
                )
                median = np.median(times)
                print(
                    f"{scene:<25} {attitude:<9} {camera.width:>4}x{camera.height:<3} "
                    f"{1e3 * median:>8.2f} {1e3 * times.min():>8.2f} {1 / median:>6.0f} "
                    f"{100 * hits:>6.0f}%"
                )


if __name__ == "__main__":
    main()
