"""Scans per second of the analytic LiDAR ray caster, on one core.

Cases:
  (a) single scans of the Jackal LiDAR in a BARN world (~300 discs): at the challenge
      start pose, and inside the obstacle field on the world's reference path; both
      through ``scan_from_pose`` and through the ``Lidar2D`` system's output port;
  (b) batches of scans, each against its own random ellipses, as the training-set
      renderer calls it.

The caster uses no BLAS and numpy's elementwise loops are single-threaded, so each
figure is one core's.

Usage: python benchmarks/bench_lidar.py [--seconds 2] [--world 140]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lflh_drake.geometry import Obstacles2D, cast_rays, scan_from_pose
from lflh_drake.robots import JACKAL
from lflh_drake.systems.lidar import Lidar2D

WORLDS_FILE = Path(__file__).resolve().parents[1] / "lflh_drake/worlds/data/barn_worlds.npz"


def scans_per_second(call: Callable[[], object], scans_per_call: int, seconds: float) -> float:
    """Repeats ``call`` for about ``seconds`` (after one warm-up call)."""
    call()
    calls = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        call()
        calls += 1
    return calls * scans_per_call / (time.perf_counter() - start)


def barn_world(world: int) -> tuple[Obstacles2D, np.ndarray, np.ndarray]:
    """The world's cylinders, the challenge start pose and a pose inside the field."""
    data = np.load(WORLDS_FILE)
    offsets = data["cylinder_offsets"]
    cylinders = Obstacles2D.discs(
        data["cylinders_xy"][offsets[world] : offsets[world + 1]], float(data["cylinder_radius"])
    )
    # A free cell of the reference path near y = 7 m, mid-field (cell centres as in README).
    path = data["paths"][world, : data["path_lengths"][world]]
    path_xy = np.stack([-4.425 + 0.15 * path[:, 0], 5.175 + 0.15 * path[:, 1]], axis=1)
    mid_field = path_xy[np.argmin(np.abs(path_xy[:, 1] - 7.0))]
    return cylinders, data["start"], np.array([mid_field[0], mid_field[1], np.pi / 2])


def pose_text(X_WB: np.ndarray) -> str:
    return "({:.2f}, {:.2f}, {:.2f})".format(*X_WB)


def random_ellipses(
    rng: np.random.Generator, batch: int, count: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-scan ellipses 1.2-5 m around a sensor at the origin, semi-axes 0.05-1 m."""
    distance = rng.uniform(1.2, 5.0, (batch, count))
    bearing = rng.uniform(-np.pi, np.pi, (batch, count))
    centers = np.stack([distance * np.cos(bearing), distance * np.sin(bearing)], axis=-1)
    semi_axes = rng.uniform(0.05, 1.0, (batch, count, 2))
    return centers, semi_axes, rng.uniform(-np.pi, np.pi, (batch, count))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per case (s)")
    parser.add_argument("--world", type=int, default=140, help="BARN world index (0-299)")
    parser.add_argument("--batch", type=int, default=1024, help="scans per batched call")
    parser.add_argument("--ellipses", type=int, default=15, help="ellipses per batched scan")
    args = parser.parse_args()
    if args.seconds <= 0.0:
        parser.error("--seconds must be > 0")

    lidar = JACKAL.lidar
    cylinders, start_pose, field_pose = barn_world(args.world)
    lidar_system = Lidar2D(lidar, cylinders)
    context = lidar_system.CreateDefaultContext()
    pose_port = lidar_system.GetInputPort("pose").FixValue(context, start_pose)
    scan_port = lidar_system.GetOutputPort("scan")

    def system_scan(X_WB: np.ndarray) -> Callable[[], object]:
        def call() -> object:
            # A new pose invalidates the cached scan, as a moving robot does.
            pose_port.GetMutableData().set_value(X_WB)
            return scan_port.Eval(context)

        return call

    rng = np.random.default_rng(0)
    centers, semi_axes, rotations = random_ellipses(rng, args.batch, args.ellipses)
    p_WS, yaw_WS = np.zeros((args.batch, 2)), rng.uniform(-np.pi, np.pi, args.batch)

    def batched_call() -> object:
        return cast_rays(
            p_WS,
            yaw_WS,
            lidar.beam_angles,
            centers,
            semi_axes,
            rotations,
            range_min=lidar.range_min,
            range_max=lidar.range_max,
        )

    world = f"BARN {args.world}, {len(cylinders)} discs"
    cases = [
        (f"{world}, start {pose_text(start_pose)}", "scan_from_pose", 1, start_pose),
        (f"{world}, field {pose_text(field_pose)}", "scan_from_pose", 1, field_pose),
        (f"{world}, start", "Lidar2D Eval", 1, start_pose),
        (f"{world}, field", "Lidar2D Eval", 1, field_pose),
    ]
    print(f"{lidar.num_beams} beams, {args.seconds:g} s per case\n")
    print(f"{'scene':<52} {'call':<16} {'scans/call':>10} {'scans/s':>10} {'ms/call':>8}")
    for scene, via, per_call, X_WB in cases:
        if via == "scan_from_pose":
            call = lambda X_WB=X_WB: scan_from_pose(X_WB, lidar, cylinders)  # noqa: E731
        else:
            call = system_scan(X_WB)
        rate = scans_per_second(call, per_call, args.seconds)
        print(f"{scene:<52} {via:<16} {per_call:>10} {rate:>10.0f} {1e3 * per_call / rate:>8.3f}")
    scene = f"{args.ellipses} random ellipses per scan"
    rate = scans_per_second(batched_call, args.batch, args.seconds)
    print(
        f"{scene:<52} {'cast_rays':<16} {args.batch:>10} {rate:>10.0f} "
        f"{1e3 * args.batch / rate:>8.3f}"
    )


if __name__ == "__main__":
    main()
