"""The online odometry estimators on random drives of the multibody Jackal.

Drives ``JackalMultibody`` in open space with the collection's random exploration policy
(``RandomExploration``, the 2.0 m/s preset) for ``--seconds`` per seed, logging the true
planar state and the four wheel rates at the odometry rate. Then, on the same readings
(:func:`lflh_drake.wheel_odometry.measure_odometry`: encoders from the wheels, a gyro on
the chassis, white noise and per-run scale errors of ``JACKAL.odometry``), it prints
the final and RMS position and yaw errors against the truth and the wall time per update
of:

- ``before``: the dead reckoning this project's ``OnlineOdometry`` did before the EKF,
  the chassis' true speed and yaw rate with noise
  (:func:`lflh_drake.odometry.apply_odometry_noise`), trapezoid steps;
- ``wheels``: wheel-only odometry, (v_enc, omega_enc) dead-reckoned (ROS
  ``diff_drive_controller``'s odom);
- ``enc v + gyro``: v_enc and the gyro's yaw rate dead-reckoned (what
  ``OnlineOdometry`` does in the ``--realism jackal`` loop);
- ``ekf``: :func:`lflh_drake.wheel_odometry.run_ekf` fusing all three with the
  config's ``wheel_skid_std``; ``ekf, skid std x5``: the same with it five times larger
  (the skid error persists over a turn, about 25 samples, so white-noise weighting
  over-trusts it by about sqrt(25)); ``ekf, no skid term``: ``wheel_skid_std = 0``
  (static covariances, as ``robot_localization`` is usually configured).

It also prints the wheel yaw rate's relative error in turns (|omega| > 0.3 rad/s), which
``OdometryNoiseConfig.wheel_skid_std`` is set from.

Measured (loaded 2-core machine), ``--seconds 60 --seeds 4``; mean over seeds [max]:

=================  ==============  ==============  ==============  ==============  =====
estimator          final pos m     RMS pos m       final yaw rad   RMS yaw rad     us/up
=================  ==============  ==============  ==============  ==============  =====
before             2.163 [5.080]   1.336 [3.202]   0.257 [0.505]   0.202 [0.472]   67
wheels             10.305 [20.21]  7.348 [12.61]   1.694 [2.544]   1.409 [2.063]   66
enc v + gyro       1.970 [4.881]   1.323 [3.243]   0.263 [0.461]   0.197 [0.434]   69
ekf                2.355 [5.615]   1.573 [3.704]   0.317 [0.526]   0.224 [0.494]   84
ekf, skid std x5   2.010 [4.947]   1.352 [3.283]   0.268 [0.472]   0.200 [0.440]   86
ekf, no skid term  8.615 [16.81]   5.596 [10.23]   1.165 [1.767]   0.978 [1.548]   83
=================  ==============  ==============  ==============  ==============  =====

Wheel yaw rate in turns: relative error mean -0.132, RMS 0.196. With ``--max-omega 0.7``
(gentler drives) the order is the same: enc v + gyro 1.905 m / 0.064 rad final, ekf
2.706 / 0.095, ekf skid x5 2.161 / 0.073, wheels 4.968 / 0.191 (skid mean -0.091, RMS
0.138). The wheels' yaw rate is biased, not noisy, so any weight on it moves the yaw
away from the gyro's; the loop therefore dead-reckons v_enc with the gyro ("enc v +
gyro"), the best and the cheapest. ("before" drew its noise differently: same scale
errors, other white noise.)

    python benchmarks/bench_online_odometry.py [--seconds 60] [--seeds 4] [--max-omega W]

``--max-omega`` caps the policy's yaw-rate targets (default the preset's 3 rad/s), for
gentler drives.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, RandomSource

from lflh_drake.exploration import exploration_preset
from lflh_drake.odometry import apply_odometry_noise, wrap_angle
from lflh_drake.realism import unit_scale_noise
from lflh_drake.robots import JACKAL, JACKAL_MULTIBODY
from lflh_drake.systems.jackal_multibody import WHEELS, JackalMultibody
from lflh_drake.systems.random_exploration import RandomExploration
from lflh_drake.wheel_odometry import dead_reckon, encoder_twist, measure_odometry, run_ekf

TURNING = 0.3  # rad/s: the skid statistics count samples turning at least this fast


def random_drive(
    seconds: float, seed: int, max_omega: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 5) true states and (T, 4) wheel rates of the multibody Jackal at 50 Hz; the
    2.0 m/s exploration preset, its yaw-rate targets within +-``max_omega`` if given."""
    exploration = exploration_preset(2.0)
    if max_omega is not None:
        exploration = dataclasses.replace(exploration, max_angular_velocity=max_omega)
    period = 1.0 / JACKAL.odometry.rate_hz
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("jackal", JackalMultibody(JACKAL, JACKAL_MULTIBODY))
    policy = builder.AddSystem(RandomExploration(exploration, JACKAL))
    uniforms = builder.AddSystem(RandomSource(RandomDistribution.kUniform, 2, exploration.period))
    builder.Connect(uniforms.get_output_port(0), policy.GetInputPort("uniform_samples"))
    builder.Connect(policy.GetOutputPort("command"), plant.GetInputPort("command"))
    state_log = LogVectorOutput(plant.GetOutputPort("state"), builder, period)
    wheel_log = LogVectorOutput(plant.GetOutputPort("wheel_rates"), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.SetRandomContext(context, RandomGenerator(seed))
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(context), np.zeros(5))
    simulator.AdvanceTo(seconds)
    samples = int(round(seconds / period)) + 1
    states = state_log.FindLog(context).data().T[:samples]
    wheels = wheel_log.FindLog(context).data().T[:samples]
    return states, wheels


def errors(poses: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(final position m, RMS position m, final |yaw| rad, RMS yaw rad)."""
    position = np.linalg.norm(poses[:, :2] - truth[:, :2], axis=1)
    yaw = np.abs(wrap_angle(poses[:, 2] - truth[:, 2]))
    return np.array(
        [position[-1], np.sqrt(np.mean(position**2)), yaw[-1], np.sqrt(np.mean(yaw**2))]
    )


def timed(function, *args) -> tuple[np.ndarray, float]:
    started = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="drive length per seed")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--max-omega", type=float, default=None, help="rad/s, yaw-rate cap")
    args = parser.parse_args()
    noise = JACKAL.odometry
    inflated = dataclasses.replace(noise, wheel_skid_std=5.0 * noise.wheel_skid_std)
    no_skid = dataclasses.replace(noise, wheel_skid_std=0.0)
    dt = 1.0 / noise.rate_hz
    left = np.array([side > 0.0 for _, _, side in WHEELS])
    names = ("before", "wheels", "enc v + gyro", "ekf", "ekf, skid std x5", "ekf, no skid term")
    table = {name: [] for name in names}
    costs = {name: [] for name in names}
    skid = []
    for seed in range(args.seeds):
        truth, wheel_rates = random_drive(args.seconds, seed, args.max_omega)
        twist = encoder_twist(
            wheel_rates[:, left],
            wheel_rates[:, ~left],
            JACKAL_MULTIBODY.wheel_radius,
            JACKAL_MULTIBODY.wheel_separation,
        )
        turning = np.abs(truth[:, 4]) > TURNING
        skid.append((twist[turning, 1] - truth[turning, 4]) / truth[turning, 4])
        rng = np.random.default_rng([seed, 7])
        scales = unit_scale_noise(seed)
        readings = measure_odometry(
            twist, truth[:, 4], rng.standard_normal((len(truth), 3)), scales, noise
        )
        _, before = apply_odometry_noise(truth, rng.standard_normal(truth.shape), scales, noise)
        start = truth[0, :3]
        runs = {
            "before": (dead_reckon, before, dt, start),
            "wheels": (dead_reckon, readings[:, :2], dt, start),
            "enc v + gyro": (dead_reckon, readings[:, [0, 2]], dt, start),
            "ekf": (run_ekf, readings, dt, start, noise),
            "ekf, skid std x5": (run_ekf, readings, dt, start, inflated),
            "ekf, no skid term": (run_ekf, readings, dt, start, no_skid),
        }
        for name, (function, *inputs) in runs.items():
            poses, wall = timed(function, *inputs)
            table[name].append(errors(poses, truth))
            costs[name].append(wall / len(truth))
    skid = np.concatenate(skid)
    print(
        f"Multibody Jackal, random exploration (2.0 m/s preset, yaw-rate targets within "
        f"+-{args.max_omega or exploration_preset(2.0).max_angular_velocity:g} rad/s), "
        f"{args.seconds:g} s x "
        f"{args.seeds} seeds at {noise.rate_hz:g} Hz; mean over seeds (max in brackets)"
    )
    print(
        f"{'estimator':<18}{'final pos m':>16}{'RMS pos m':>16}{'final yaw rad':>16}"
        f"{'RMS yaw rad':>16}{'us/update':>11}"
    )
    for name in names:
        values = np.array(table[name])
        cells = "".join(
            f"{mean:>8.3f} [{top:5.3f}]"
            for mean, top in zip(values.mean(0), values.max(0), strict=True)
        )
        print(f"{name:<18}{cells}{1e6 * np.mean(costs[name]):>10.0f}")
    print(
        f"wheel yaw rate in turns (|omega| > {TURNING} rad/s): relative error mean "
        f"{skid.mean():+.3f}, RMS {np.sqrt(np.mean(skid**2)):.3f} ({len(skid)} samples)"
    )


if __name__ == "__main__":
    main()
