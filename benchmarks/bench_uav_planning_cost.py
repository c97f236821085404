"""Planning cost per 10 Hz step: the learned quadrotor planner (f_theta + its check) vs
Ego-Planner's perception and replanning, measured side by side in one flight.

One trial of ``lflh uav evaluate --planner ego`` flies in a forest of the ``lflh`` preset
(40 x 40 m, 400 pillars, 400 rings). Every callback of Ego-Planner is timed: the fusion
of each depth frame into its voxel map with the trajectory check that follows (30 Hz),
and the replan (10 Hz); its cost per planning step is their sum over the replans. At each
of Ego-Planner's replans, the LfLH planner (:class:`DepthLfLHPlanner`, its own 160 x 120
camera rendered from the same body pose, untimed: the camera is the sensor's cost) takes
one step on the same state and goal: the image's points, f_theta, the check and any
recovery, exactly what its periodic update does. Both are CPU times of this thread
(``time.thread_time``: other processes on the shared machine do not count), on one core
(torch, numpy and CasADi set to one thread).

``--deployment`` picks its deployment preset (default ``full``: detours cost a batched
query and their checks). ``--weights`` picks the LfLH network (default the shipped
``quadrotor-2.0``; if it is not shipped, a randomly initialised network of the default
configuration, which costs the same per query; the check's cost then reflects that
network's plans).

Run: ``python benchmarks/bench_uav_planning_cost.py [--seconds 20] [--seed 100]``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from pydrake.common.value import AbstractValue  # noqa: E402
from pydrake.math import RigidTransform, RollPitchYaw  # noqa: E402

from lflh_drake.depth_rendering import camera_pose, render_depth  # noqa: E402
from lflh_drake.diagrams.closed_loop_uav import TrialSettings, run_trial  # noqa: E402
from lflh_drake.planner.depth_planner import DepthPlanner  # noqa: E402
from lflh_drake.systems.depth_lflh_planner import DepthLfLHPlanner  # noqa: E402
from lflh_drake.systems.ego_planner_system import EgoPlannerSystem  # noqa: E402
from lflh_drake.uav.safety import (  # noqa: E402
    DEFAULT_FLIGHT_DEPLOYMENT,
    FLIGHT_DEPLOYMENT_PRESETS,
    FlightBranch,
    flight_deployment,
)

TARGET_RATIO = 20.0  # the issue's: f_theta with its check >= 20 x cheaper per step


def _lflh_planner(weights: str, deployment: str) -> tuple[DepthLfLHPlanner, str]:
    safety = flight_deployment(deployment)
    try:
        return DepthLfLHPlanner.from_weights(weights, safety=safety), weights
    except FileNotFoundError:
        torch.manual_seed(0)
        planner = DepthLfLHPlanner(DepthPlanner(), safety=safety)
        return planner, f"random weights ({weights} is not shipped)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds flown")
    parser.add_argument("--seed", type=int, default=100, help="the trial's seed (forest, goals)")
    parser.add_argument("--weights", default="quadrotor-2.0")
    parser.add_argument(
        "--deployment",
        default=DEFAULT_FLIGHT_DEPLOYMENT,
        choices=list(FLIGHT_DEPLOYMENT_PRESETS),
        help="the LfLH planner's deployment preset",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = TrialSettings(seed=args.seed, planner="ego", max_minutes=args.seconds / 60.0)
    obstacles = settings.load_forest().obstacles
    shadow, label = _lflh_planner(args.weights, args.deployment)
    shadow_context = shadow.CreateDefaultContext()
    camera = shadow.camera
    ego_fusion: list[float] = []
    ego_replan: list[float] = []
    lflh_steps: list[float] = []
    lflh_network: list[float] = []
    branches: list[int] = []
    # Every f_theta query (the plan to the goal, and the detours') goes through this.
    propose_turned = shadow.propose_turned

    def timed_propose(context, angles):  # noqa: ANN001, ANN202
        started = time.thread_time()
        try:
            return propose_turned(context, angles)
        finally:
            lflh_network[-1] += time.thread_time() - started

    shadow.propose_turned = timed_propose
    fuse, replan = EgoPlannerSystem._fuse, EgoPlannerSystem._replan

    @functools.wraps(fuse)
    def timed_fuse(self, context, state):  # noqa: ANN001, ANN202
        started = time.thread_time()
        fuse(self, context, state)
        ego_fusion.append(time.thread_time() - started)

    @functools.wraps(replan)
    def timed_replan(self, context, state):  # noqa: ANN001, ANN202
        started = time.thread_time()
        replan(self, context, state)
        ego_replan.append(time.thread_time() - started)
        # The LfLH planner's step on the same state, goal and a frame of its own camera.
        x = np.asarray(self.GetInputPort("state").Eval(context), dtype=float)
        X_WC = camera_pose(RigidTransform(RollPitchYaw(x[3:6]), x[0:3]), camera)
        shadow.GetInputPort("depth_image").FixValue(
            shadow_context, AbstractValue.Make(render_depth(X_WC, camera, obstacles))
        )
        shadow.GetInputPort("X_WC").FixValue(shadow_context, AbstractValue.Make(X_WC))
        shadow.GetInputPort("state").FixValue(shadow_context, x)
        shadow.GetInputPort("goal").FixValue(
            shadow_context, self.GetInputPort("goal").Eval(context)
        )
        shadow_context.SetTime(context.get_time())
        lflh_network.append(0.0)
        started = time.thread_time()
        memory = shadow.step(shadow_context)
        lflh_steps.append(time.thread_time() - started)
        shadow.set_memory(shadow_context, memory)
        branches.append(int(memory.status.branch))

    EgoPlannerSystem._fuse, EgoPlannerSystem._replan = timed_fuse, timed_replan
    started = time.perf_counter()
    result = run_trial(settings)
    wall = time.perf_counter() - started
    EgoPlannerSystem._fuse, EgoPlannerSystem._replan = fuse, replan

    steps = len(ego_replan)
    ego_total = (sum(ego_fusion) + sum(ego_replan)) / steps
    lflh = np.array(lflh_steps)
    print(
        f"one ego trial, seed {args.seed}, lflh forest: {result.outcome.end_time:.1f} s simulated "
        f"(end: {result.outcome.end}), {wall:.1f} s wall; {steps} planning steps"
    )
    print(f"LfLH network: {label}")
    print(f"{'per 10 Hz planning step (ms CPU)':<44} {'mean':>8} {'median':>8} {'p95':>8}")

    def line(name: str, values: np.ndarray, mean: float | None = None) -> None:
        values = 1e3 * np.asarray(values)
        mean = 1e3 * mean if mean is not None else values.mean()
        print(
            f"{name:<44} {mean:>8.2f} {np.median(values):>8.2f} {np.percentile(values, 95):>8.2f}"
        )

    fusions_per_step = len(ego_fusion) / steps
    line(
        f"Ego-Planner fusion + check ({fusions_per_step:.1f} frames)",
        np.array(ego_fusion) * fusions_per_step,
    )
    line("Ego-Planner replan", ego_replan)
    print(f"{'Ego-Planner total':<44} {1e3 * ego_total:>8.2f}")
    line("LfLH f_theta (depth preprocessing + CNN)", lflh_network)
    line("LfLH check + recoveries + image to points", lflh - np.array(lflh_network))
    line("LfLH total", lflh)
    shares = np.bincount(branches, minlength=len(FlightBranch)) / len(branches)
    print(
        "LfLH branches on Ego-Planner's flight: "
        + ", ".join(f"{b.label} {100 * shares[b]:.0f} %" for b in FlightBranch)
    )
    ratio = ego_total / lflh.mean()
    verdict = "meets" if ratio >= TARGET_RATIO else "misses"
    print(
        f"Ego-Planner / LfLH per step (means): {ratio:.1f} x "
        f"({verdict} the >= {TARGET_RATIO:.0f} x target)"
    )


if __name__ == "__main__":
    main()
