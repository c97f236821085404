"""Wall time of 60 s of closed-loop SE(3) tracking (QuadrotorPlant + Se3Controller).

The reference is a figure eight (lemniscate of Gerono, 4 m x 2 m, peak speed 1.4 m/s, a
0.2 m climb) given as a PiecewisePolynomial, flown from rest at its start point; the
tracking error is reported after the first 4 s. Each controller rate is timed
``--repeats`` times (min reported); the integrator is Drake's default (RK3, error
controlled), which takes about one step per control period.

Run: ``python benchmarks/bench_quadrotor.py [--seconds 60] [--rates 100 200] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import sample_reference
from lflh_drake.systems.quadrotor import add_quadrotor
from lflh_drake.systems.se3_controller import Se3Controller

SETTLE_S = 4.0


def figure_eight(duration_s: float) -> PiecewisePolynomial:
    w = 0.5  # rad/s: a 12.6 s lap
    t = np.arange(0.0, duration_s + 0.1 + 1e-9, 0.1)
    positions = np.vstack([2 * np.sin(w * t), np.sin(2 * w * t), 1.5 + 0.2 * np.sin(w * t)])

    def velocity(s: float) -> np.ndarray:
        return np.array(
            [[2 * w * np.cos(w * s)], [2 * w * np.cos(2 * w * s)], [0.2 * w * np.cos(w * s)]]
        )

    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        t, positions, velocity(t[0]), velocity(t[-1])
    )


def fly(config: QuadrotorConfig, duration_s: float) -> dict[str, float]:
    reference = figure_eight(duration_s)
    builder = DiagramBuilder()
    quadrotor = add_quadrotor(builder, config)
    controller = builder.AddSystem(Se3Controller(config))
    builder.Connect(quadrotor.state_output, controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("propeller_force"), quadrotor.propeller_force_input)
    log = builder.AddSystem(VectorLogSink(12, 0.01))
    builder.Connect(quadrotor.state_output, log.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    # A fixed input is not copied on each evaluation (a ConstantValueSource would be).
    controller.GetInputPort("reference").FixValue(
        controller.GetMyMutableContextFromRoot(context), reference
    )
    initial_state = np.zeros(12)
    initial_state[:3] = reference.value(0.0)[:, 0]
    quadrotor.plant.GetMyMutableContextFromRoot(context).SetContinuousState(initial_state)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration_s)
    wall = time.perf_counter() - start
    states = log.FindLog(context)
    times = states.sample_times()
    expected = np.array([sample_reference(reference, t)[0] for t in times])
    error = np.linalg.norm(states.data()[:3].T - expected, axis=1)[times >= SETTLE_S]
    return {
        "wall_s": wall,
        "steps": simulator.get_num_steps_taken(),
        "rms_m": float(np.sqrt(np.mean(error**2))),
        "max_m": float(error.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 200.0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(
        f"{args.seconds:.0f} s simulated, figure eight at up to 1.4 m/s, error after {SETTLE_S} s"
    )
    print(
        f"{'rate Hz':>8} {'wall s':>8} {'x real time':>12} {'steps':>7} {'us/period':>10} "
        f"{'rms mm':>8} {'max mm':>8}"
    )
    for rate in args.rates:
        config = dataclasses.replace(QUADROTOR, control_rate_hz=rate)
        runs = [fly(config, args.seconds) for _ in range(args.repeats)]
        best = min(runs, key=lambda run: run["wall_s"])
        updates = args.seconds * rate
        print(
            f"{rate:8.0f} {best['wall_s']:8.2f} {args.seconds / best['wall_s']:12.1f} "
            f"{best['steps']:7d} {1e6 * best['wall_s'] / updates:10.0f} "
            f"{1e3 * best['rms_m']:8.3f} {1e3 * best['max_m']:8.3f}"
        )


if __name__ == "__main__":
    main()
