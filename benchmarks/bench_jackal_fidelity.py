"""Fidelity and cost of the multibody Jackal against the kinematic plant.

Prints, for both plants (``JackalPlant``: unicycle with rate limits; ``JackalMultibody``:
four wheels on the ground), the step responses the issue names: 0 -> 1.9 m/s, braking
from 2 m/s, turning in place; then the wall time per simulated second of each plant
alone and of closed-loop runs under ``--realism ideal`` and ``jackal`` in the same
process, and whether a run's outcome moves with the integrator's maximum step under each
realism. Writes the responses as a PNG (``--figure``).

    python benchmarks/bench_jackal_fidelity.py [--figure jackal_fidelity.png] [--worlds 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from lflh_drake.diagrams.closed_loop_ugv import EpisodeSettings, run_episode
from lflh_drake.robots import JACKAL, JACKAL_MULTIBODY
from lflh_drake.systems.jackal_multibody import JackalMultibody
from lflh_drake.systems.jackal_plant import JackalPlant
from lflh_drake.worlds.barn import load_world_set

LOG_PERIOD = 0.005  # s
PLANTS = ("kinematic", "multibody")


def make_plant(kind: str):
    return JackalPlant(JACKAL) if kind == "kinematic" else JackalMultibody(JACKAL, JACKAL_MULTIBODY)


def step_response(kind: str, command, initial, duration: float):
    """(times, states (5, T), wall seconds of AdvanceTo) holding ``command``."""
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("jackal", make_plant(kind))
    source = builder.AddSystem(ConstantVectorSource(np.asarray(command, dtype=float)))
    builder.Connect(source.get_output_port(), plant.GetInputPort("command"))
    log = LogVectorOutput(plant.GetOutputPort("state"), builder, LOG_PERIOD)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.set_initial_state(plant.GetMyMutableContextFromRoot(context), np.asarray(initial, float))
    simulator.get_mutable_integrator().set_maximum_step_size(0.02)
    simulator.Initialize()
    started = time.perf_counter()
    simulator.AdvanceTo(duration)
    wall = time.perf_counter() - started
    data = log.FindLog(context)
    return data.sample_times(), data.data(), wall


def first_time(times: np.ndarray, values: np.ndarray, threshold: float) -> float:
    reached = np.flatnonzero(values >= threshold)
    return float(times[reached[0]]) if len(reached) else float("nan")


def responses(figure: str | None) -> None:
    print("Step responses (kinematic = JackalPlant, multibody = JackalMultibody)")
    print(f"{'':34s}{'kinematic':>12s}{'multibody':>12s}")
    curves = {}
    rows = {
        "0 -> 1.9 m/s: time to 1.9*0.95 (s)": [],
        "0 -> 1.9 m/s: time to 1.9*0.99 (s)": [],
        "braking from 2 m/s: distance (m)": [],
        "braking from 2 m/s: time to 0.05 (s)": [],
        "turn in place 2 rad/s: steady (rad/s)": [],
        "turn in place 2 rad/s: t to 90 % (s)": [],
        "turn in place 2 rad/s: drift (m)": [],
        "arc 1 m/s, 1 rad/s: radius (m)": [],
    }
    for kind in PLANTS:
        t, x, _ = step_response(kind, [1.9, 0.0], [0, 0, 0, 0, 0], 1.5)
        rows["0 -> 1.9 m/s: time to 1.9*0.95 (s)"].append(first_time(t, x[3], 0.95 * 1.9))
        rows["0 -> 1.9 m/s: time to 1.9*0.99 (s)"].append(first_time(t, x[3], 0.99 * 1.9))
        curves[kind, "accelerate"] = (t, x[3])
        t, x, _ = step_response(kind, [0.0, 0.0], [0, 0, 0, 2.0, 0], 1.5)
        rows["braking from 2 m/s: distance (m)"].append(float(x[0, -1]))
        rows["braking from 2 m/s: time to 0.05 (s)"].append(first_time(t, -x[3], -0.05))
        curves[kind, "brake"] = (t, x[3])
        t, x, _ = step_response(kind, [0.0, 2.0], [0, 0, 0, 0, 0], 1.5)
        steady = float(np.mean(x[4, t > 1.0]))
        rows["turn in place 2 rad/s: steady (rad/s)"].append(steady)
        rows["turn in place 2 rad/s: t to 90 % (s)"].append(first_time(t, x[4], 0.9 * steady))
        rows["turn in place 2 rad/s: drift (m)"].append(float(np.hypot(x[0, -1], x[1, -1])))
        curves[kind, "turn"] = (t, x[4])
        t, x, _ = step_response(kind, [1.0, 1.0], [0, 0, 0, 0, 0], 4.0)
        late = t > 2.0
        rows["arc 1 m/s, 1 rad/s: radius (m)"].append(
            float(np.mean(x[3, late]) / np.mean(x[4, late]))
        )
    for name, values in rows.items():
        print(f"{name:34s}" + "".join(f"{v:12.3f}" for v in values))
    if figure:
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
        titles = {
            "accelerate": "0 -> 1.9 m/s: v (m/s)",
            "brake": "braking from 2 m/s: v (m/s)",
            "turn": "turn in place at 2 rad/s: omega (rad/s)",
        }
        for ax, test in zip(axes, titles, strict=True):
            for kind in PLANTS:
                t, y = curves[kind, test]
                ax.plot(t, y, label=kind)
            ax.set_title(titles[test], fontsize=10)
            ax.set_xlabel("t (s)")
            ax.grid(alpha=0.3)
        axes[0].legend()
        fig.tight_layout()
        fig.savefig(figure, dpi=120)
        print(f"figure: {figure}")


def plant_cost() -> None:
    print("\nPlant alone, arc command (1 m/s, 1 rad/s), 10 s simulated:")
    walls = {}
    for kind in PLANTS:
        step_response(kind, [1.0, 1.0], [0, 0, 0, 0, 0], 0.5)  # warm up
        _, _, wall = step_response(kind, [1.0, 1.0], [0, 0, 0, 0, 0], 10.0)
        walls[kind] = wall / 10.0
        print(f"  {kind:10s} {1e3 * walls[kind]:7.2f} ms wall per simulated s")
    print(f"  multibody / kinematic: {walls['multibody'] / walls['kinematic']:.1f} x")


def closed_loop_cost(worlds: int, planners: list[str]) -> None:
    print(
        f"\nClosed loop, tuning worlds 0..{worlds - 1}, challenge protocol; wall includes the "
        "build (network load, world geometry):"
    )
    world_set = load_world_set("tuning")
    print(
        f"  {'planner':7s} {'world':>5s} {'realism':8s} {'outcome':>9s} {'time s':>7s} "
        f"{'sim s':>6s} {'wall s':>7s} {'wall/sim':>8s}"
    )
    totals: dict[tuple[str, str], list[float]] = {}
    for planner in planners:
        for world in range(worlds):
            for realism in ("ideal", "jackal"):
                settings = EpisodeSettings(world_index=world, planner=planner, realism=realism)
                result = run_episode(settings, world_set)
                ratio = result.wall_s / result.sim_time_s
                sums = totals.setdefault((planner, realism), [0.0, 0.0])
                sums[0] += result.wall_s
                sums[1] += result.sim_time_s
                print(
                    f"  {planner:7s} {world:5d} {realism:8s} {result.reason:>9s} "
                    f"{result.time_s:7.2f} {result.sim_time_s:6.2f} {result.wall_s:7.2f} "
                    f"{ratio:8.3f}"
                )
    for planner in planners:
        ideal = totals[planner, "ideal"][0] / totals[planner, "ideal"][1]
        jackal = totals[planner, "jackal"][0] / totals[planner, "jackal"][1]
        print(
            f"  {planner}: wall per simulated s {ideal:.3f} (ideal) vs {jackal:.3f} (jackal): "
            f"{jackal / ideal:.2f} x (target <= 3 x)"
        )


def step_dependence(world: int) -> None:
    print(f"\nIntegrator-step dependence, LfLH on tuning world {world} (max step 0.02 vs 0.005 s):")
    world_set = load_world_set("tuning")
    for realism in ("ideal", "jackal"):
        results = [
            run_episode(
                EpisodeSettings(world_index=world, planner="lflh", realism=realism, max_step=step),
                world_set,
            )
            for step in (0.02, 0.005)
        ]
        print(f"  {realism:7s} " + "   ".join(f"{r.reason} {r.time_s:6.2f} s" for r in results))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", default="jackal_fidelity.png", help="PNG path ('' for none)")
    parser.add_argument("--worlds", type=int, default=1, help="tuning worlds per planner")
    parser.add_argument("--planners", default="lflh,dwa")
    parser.add_argument(
        "--step-world", type=int, default=1, help="tuning world of the step check (-1: none)"
    )
    args = parser.parse_args()
    responses(args.figure or None)
    plant_cost()
    if args.worlds > 0:
        closed_loop_cost(args.worlds, args.planners.split(","))
    if args.step_world >= 0:
        step_dependence(args.step_world)


if __name__ == "__main__":
    main()
