"""Wall time of open-space collection per simulated minute, for each preset.

    python benchmarks/bench_collect.py --minutes 2

Runs the whole ``run_collection`` (Drake simulation, GTSAM smoothing, plan cutting) on
one core and prints seconds of wall time per simulated minute, then the accuracy of the
raw pose feed, dead-reckoned wheel encoders and the GTSAM-smoothed trajectory against
the simulator's truth in the same runs.
"""

from __future__ import annotations

import argparse
import time

from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.exploration import EXPLORATION_PRESETS
from lflh_drake.odometry import integrate_encoders, trajectory_errors, velocity_errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=2.0, help="simulated minutes per run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'preset':>8} {'sim min':>8} {'plans':>6} {'wall s':>8} {'wall s / sim min':>17}")
    datasets = {}
    for preset in sorted(EXPLORATION_PRESETS):
        settings = CollectionSettings(max_speed=float(preset), minutes=args.minutes, seed=args.seed)
        started = time.perf_counter()
        dataset = run_collection(settings)
        wall = time.perf_counter() - started
        print(
            f"{preset:>8} {args.minutes:>8.1f} {len(dataset):>6d} {wall:>8.2f} "
            f"{wall / args.minutes:>17.2f}"
        )
        datasets[preset] = dataset

    print("\nodometry vs truth (RMSE): position m, yaw rad, v m/s, omega rad/s")
    print(f"{'preset':>8} {'source':>10} {'pos':>8} {'yaw':>8} {'v':>8} {'omega':>8}")
    for preset, dataset in datasets.items():
        truth = dataset.truth_trajectory
        dead_reckoning = integrate_encoders(dataset.odometry_velocity, dataset.dt, truth[0, :3])
        sources = {
            "pose feed": (dataset.odometry_pose, None),
            "encoders": (dead_reckoning, dataset.odometry_velocity),
            "smoothed": (dataset.trajectory[:, :3], dataset.trajectory[:, 3:]),
        }
        for name, (poses, velocities) in sources.items():
            pose_error = trajectory_errors(poses, truth[:, :3])
            row = f"{preset:>8} {name:>10} {pose_error['position_rmse']:>8.4f}"
            row += f" {pose_error['yaw_rmse']:>8.4f}"
            if velocities is None:
                row += f" {'-':>8} {'-':>8}"
            else:
                speed_error = velocity_errors(velocities, truth[:, 3:])
                row += f" {speed_error['v_rmse']:>8.4f} {speed_error['omega_rmse']:>8.4f}"
            print(row)


if __name__ == "__main__":
    main()
