"""Cost of the quadrotor's closed loop with Ego-Planner on its depth camera, by component.

One trial of ``lflh uav evaluate --planner ego`` (``diagrams/closed_loop_uav.py``) in a
forest of the ``lflh`` preset (40 x 40 m, 400 pillars, 400 rings): QuadrotorPlant, the
SE(3) controller at 100 Hz, the 640 x 480 camera rendered at its every 4th pixel in each
direction (``EGO_CAMERA``, 160 x 120 rays, 30 Hz), Ego-Planner's fusion of every frame,
its trajectory checks and replanning (10 Hz and on collision), and the evaluation's
swept-sphere monitor after every step. The issue's target: at least 5 x faster than real
time on one core, i.e. at most 200 ms of compute per simulated second.

Times are CPU times of the simulating thread (``time.thread_time``: another process's
load on the shared machine does not count), measured by wrapping each component's
callback; "plant, integrator, Drake" is the rest of the simulation's CPU time; A* (the
planner's and the guide path's searches) and the CasADi solves are parts of planning.
The set-up (forest, flight plane, the pair solver's Functions for 9 to 32 control
points, built ahead here: once per process, ~1.3 s with their compiled kernels from
sx_jit's cache, ~11 s the first time on a machine), the A* kernel's first call (numba
compiles it once per machine, ~1.7 s, and loads it from its cache after, ~0.25 s) and the
l_i afterwards are not the loop's and are printed apart; larger plans (A*-guided tries)
still build their Functions in the loop. Pin the process to one core for the wall-clock
column (``taskset -c 0``); numpy and CasADi are set to one thread here.

Measured (``taskset -c 1 nice -n 10``, a machine loaded by another session's runs; the
previous commit, whose CasADi solves ran in CasADi's interpreter, measured 357-365 ms/s in
the same session, the same trial)::

    trial: seed 100, 60.0 s simulated (cap), 101.7 m, 3 goals reached, SPL 0.854, ...
    camera (160x120 rays of 640x480, 30 Hz)                   80.5         30.0
    fusion (30 Hz)                                            52.0         30.0
    trajectory check (30 Hz)                                   6.7         29.3
    planning (10 Hz + on collision)                          112.3         11.7
      of which A* (numba)                                     13.9         82.6
      of which CasADi solves                                  52.7         67.3
    monitor (every step)                                      10.4        147.9
    controller (100 Hz)                                       17.9        100.0
    Ego-Planner system glue                                    7.2
    plant, integrator, Drake (the rest)                       20.0
    closed loop total (CPU)                                  307.0

Run: ``python benchmarks/bench_uav_closed_loop.py [--seconds 60] [--seed 100]``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402

import numpy as np  # noqa: E402

from lflh_drake.diagrams import closed_loop_uav  # noqa: E402
from lflh_drake.diagrams.closed_loop_uav import TrialSettings, run_trial  # noqa: E402
from lflh_drake.diagrams.uav_collection import ego_planner_config  # noqa: E402
from lflh_drake.ego_planner import EgoPairSolver  # noqa: E402
from lflh_drake.navigation import astar3d, ego_local_planner, ego_replan  # noqa: E402
from lflh_drake.navigation.ego_local_planner import EgoLocalPlanner  # noqa: E402
from lflh_drake.systems.depth_camera import DepthCamera  # noqa: E402
from lflh_drake.systems.ego_planner_system import EgoPlannerSystem  # noqa: E402
from lflh_drake.systems.se3_controller import Se3Controller  # noqa: E402
from lflh_drake.uav.monitor import FlightMonitor  # noqa: E402

TARGET_MS_PER_SECOND = 200.0

_spent: dict[str, float] = defaultdict(float)
_calls: dict[str, int] = defaultdict(int)


def _timed(name: str, method):  # noqa: ANN001, ANN202
    @functools.wraps(method)
    def wrapper(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        started = time.thread_time()
        try:
            return method(*args, **kwargs)
        finally:
            _spent[name] += time.thread_time() - started
            _calls[name] += 1

    return wrapper


def _instrument() -> None:
    """Wrap the components' callbacks (before any system is built: events bind them)."""
    DepthCamera._take_frame = _timed("camera", DepthCamera._take_frame)
    EgoPlannerSystem._fuse = _timed("ego fuse event", EgoPlannerSystem._fuse)
    EgoPlannerSystem._replan = _timed("ego replan event", EgoPlannerSystem._replan)
    Se3Controller._update = _timed("controller", Se3Controller._update)
    FlightMonitor.__call__ = _timed("monitor", FlightMonitor.__call__)
    # Inside planning: the A* searches (the planner's and the guide path's) and the solves.
    ego_local_planner.astar_path = _timed("A*", ego_local_planner.astar_path)
    ego_replan.astar_path = _timed("A*", ego_replan.astar_path)
    EgoPairSolver.solve = _timed("CasADi solves", EgoPairSolver.solve)
    closed_loop_uav.shortest_paths = _timed("l_i after the trial", closed_loop_uav.shortest_paths)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated cap (s)")
    parser.add_argument("--seed", type=int, default=100, help="forest and goals seed")
    args = parser.parse_args()
    _instrument()
    build_started = time.thread_time()
    EgoLocalPlanner(ego_planner_config()).solver.prepare(range(9, 33))
    build_time = time.thread_time() - build_started
    # The A* kernel's first call compiles it (numba, ~2 s), or loads it from numba's cache.
    kernel_started = time.thread_time()
    tiny = np.ones((3, 3, 3), dtype=bool)
    tiny[1, 1, 1] = False
    astar3d.astar_search(tiny, (1, 1, 1), (1, 1, 1))
    kernel_time = time.thread_time() - kernel_started
    cached = bool(astar3d._astar_kernel.stats.cache_hits)
    kernel_how = "loaded from numba's cache" if cached else "compiled"
    captured = {}

    class TimedSimulator(closed_loop_uav.Simulator):
        """The trial's simulator, timing each AdvanceTo."""

        def __init__(self, diagram) -> None:  # noqa: ANN001
            super().__init__(diagram)
            captured["diagram"], captured["simulator"] = diagram, self

        def AdvanceTo(self, t: float):  # noqa: ANN201, N802
            started, wall = time.thread_time(), time.perf_counter()
            try:
                return super().AdvanceTo(t)
            finally:
                _spent["loop"] += time.thread_time() - started
                _spent["loop wall"] += time.perf_counter() - wall

    closed_loop_uav.Simulator = TimedSimulator
    cpu_started, wall_started = time.thread_time(), time.perf_counter()
    settings = TrialSettings(seed=args.seed, max_minutes=args.seconds / 60.0, planner="ego")
    result = run_trial(settings)
    cpu_total, wall_total = time.thread_time() - cpu_started, time.perf_counter() - wall_started
    row = result.to_row()
    seconds = row["survival_time_s"]
    planner = result.planner_status
    diagram = captured["diagram"]
    ego = diagram.GetSubsystemByName("ego_planner")
    context = ego.GetMyContextFromRoot(captured["simulator"].get_context())
    flight = ego.flight(context)
    times = flight.times
    print(
        f"trial: seed {args.seed}, {seconds:.1f} s simulated ({row['end']}), "
        f"{row['survival_distance_m']:.1f} m, {row['goals_reached']} goals reached, SPL "
        f"{row['spl']:.3f}, closest approach {row['min_clearance_m']:.3f} m; "
        f"{planner.get('num_replans')} replans ({planner.get('num_failures')} failed), "
        f"{planner.get('num_emergency_stops')} emergency stops"
    )
    components = [
        ("camera (160x120 rays of 640x480, 30 Hz)", _spent["camera"], _calls["camera"]),
        ("fusion (30 Hz)", times.fusion, times.fusions),
        ("trajectory check (30 Hz)", times.check, times.checks),
        ("planning (10 Hz + on collision)", times.replan, times.replans),
        ("monitor (every step)", _spent["monitor"], _calls["monitor"]),
        ("controller (100 Hz)", _spent["controller"], _calls["controller"]),
    ]
    ego_events = _spent["ego fuse event"] + _spent["ego replan event"]
    ego_other = ego_events - times.fusion - times.check - times.replan
    components.append(("Ego-Planner system glue", ego_other, 0))
    named = sum(total for _, total, _ in components)
    components.append(("plant, integrator, Drake (the rest)", _spent["loop"] - named, 0))
    print(f"\n{'component':<42}{'ms per simulated s':>20}{'calls per s':>13}")
    parts = [
        ("  of which A* (numba)", _spent["A*"], _calls["A*"]),
        ("  of which CasADi solves", _spent["CasADi solves"], _calls["CasADi solves"]),
    ]
    for name, total, calls in components[:4] + parts + components[4:]:
        rate = f"{calls / seconds:13.1f}" if calls else f"{'':13}"
        print(f"{name:<42}{1e3 * total / seconds:>20.1f}{rate}")
    loop_ms = 1e3 * _spent["loop"] / seconds
    print(f"{'closed loop total (CPU)':<42}{loop_ms:>20.1f}")
    print(f"{'closed loop total (wall)':<42}{1e3 * _spent['loop wall'] / seconds:>20.1f}")
    print(
        f"closed loop: {1e3 / loop_ms:.1f} x faster than real time on one core (CPU time; "
        f"target >= {1e3 / TARGET_MS_PER_SECOND:.0f} x, <= {TARGET_MS_PER_SECOND:.0f} ms/s)"
    )
    print(
        f"outside the loop: CasADi builds {build_time:.1f} s, A* kernel {kernel_how} in "
        f"{kernel_time:.2f} s, set-up and l_i "
        f"{cpu_total - _spent['loop']:.1f} s CPU (l_i {_spent['l_i after the trial']:.1f} s); "
        f"whole trial {wall_total:.1f} s wall"
    )


if __name__ == "__main__":
    main()
