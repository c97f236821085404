"""Time ``smooth_odometry`` on 1 min and 10 min of 50 Hz odometry and report its accuracy.

The drive imitates the Jackal in the Drake simulation rather than a smooth profile: random
(v, omega) commands in [0, 2] m/s x [-3, 3] rad/s, each held 0.2-1.0 s, are tracked with
the Jackal's first-order lag and acceleration limits, so the velocities have kinks.

Run: ``python benchmarks/bench_odometry.py [--repeats N] [--seed S]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lflh_drake.odometry import (
    OdometryMeasurements,
    apply_odometry_noise,
    integrate_encoders,
    smooth_odometry,
    trajectory_errors,
    velocity_errors,
)
from lflh_drake.robots import JACKAL, JackalConfig


def jackal_drive(duration_s: float, robot: JackalConfig, rng: np.random.Generator) -> np.ndarray:
    """(T, 5) truth rows (x, y, yaw, v, omega) at the odometry rate, integrated at 1 kHz."""
    rate_hz = robot.odometry.rate_hz
    substeps = 20
    h = 1.0 / (rate_hz * substeps)
    step_count = int(round(duration_s * rate_hz)) * substeps
    command = np.zeros(2)
    twist = np.zeros(2)
    command_ends_at = 0.0
    state = np.array([0.0, 0.0, 0.0])
    rows = []
    for step in range(step_count):
        t = step * h
        if step % substeps == 0:
            rows.append([*state, *twist])
        if t >= command_ends_at:
            command = np.array([rng.uniform(0.0, 2.0), rng.uniform(-3.0, 3.0)])
            command_ends_at = t + rng.uniform(0.2, 1.0)
        rate = (command - twist) / robot.tracking_time_constant
        rate = np.clip(rate, -robot.acceleration_limits, robot.acceleration_limits)
        previous_twist = twist
        twist = twist + rate * h
        mean_v, mean_omega = 0.5 * (previous_twist + twist)
        mid_yaw = state[2] + 0.5 * mean_omega * h
        state = state + h * np.array(
            [mean_v * np.cos(mid_yaw), mean_v * np.sin(mid_yaw), mean_omega]
        )
    return np.array(rows)


def benchmark(duration_s: float, repeats: int, seed: int) -> None:
    noise = JACKAL.odometry
    rng = np.random.default_rng(seed)
    truth = jackal_drive(duration_s, JACKAL, rng)
    unit_scale_noise = rng.standard_normal(2)
    pose, velocity = apply_odometry_noise(
        truth, rng.standard_normal(truth.shape), unit_scale_noise, noise
    )
    measurements = OdometryMeasurements(pose=pose, velocity=velocity, dt=1.0 / noise.rate_hz)

    wall_times = []
    for _ in range(repeats):
        start = time.perf_counter()
        smoothed = smooth_odometry(measurements, noise)
        wall_times.append(time.perf_counter() - start)

    dead_reckoned = integrate_encoders(velocity, measurements.dt, pose[0])
    rows = [
        ("pose feed", trajectory_errors(pose, truth[:, :3]), None),
        (
            "encoders",
            trajectory_errors(dead_reckoned, truth[:, :3]),
            velocity_errors(velocity, truth[:, 3:]),
        ),
        (
            "smoothed",
            trajectory_errors(smoothed.poses, truth[:, :3]),
            velocity_errors(smoothed.velocities, truth[:, 3:]),
        ),
    ]
    print(
        f"\n{duration_s / 60:.0f} min, {len(truth)} poses: smooth_odometry wall time "
        f"min {min(wall_times):.2f} s, median {np.median(wall_times):.2f} s ({repeats} runs)"
    )
    print(f"  {'source':<10} {'pos m':>8} {'yaw rad':>8} {'v m/s':>8} {'w rad/s':>8}")
    for name, pose_errors, twist_errors in rows:
        v_text = f"{twist_errors['v_rmse']:8.4f}" if twist_errors else f"{'-':>8}"
        w_text = f"{twist_errors['omega_rmse']:8.4f}" if twist_errors else f"{'-':>8}"
        print(
            f"  {name:<10} {pose_errors['position_rmse']:8.4f} {pose_errors['yaw_rmse']:8.4f}"
            f" {v_text} {w_text}"
        )
    true_scale = unit_scale_noise * noise.encoder_scale_std
    print(
        f"  encoder scale errors (s_v, s_w): true ({true_scale[0]:+.4f}, {true_scale[1]:+.4f})"
        f" estimated ({smoothed.encoder_scale_errors[0]:+.4f}, "
        f"{smoothed.encoder_scale_errors[1]:+.4f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per length")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for duration_s in (60.0, 600.0):
        benchmark(duration_s, args.repeats, args.seed)


if __name__ == "__main__":
    main()
