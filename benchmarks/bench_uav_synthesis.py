"""Cost of the quadrotor's depth training data and of its learned planner f_theta.

The issue's target: synthesis of the training set (all plans of the 20-minute ``--policy
ego`` dataset, 2396 plans x ``--sets-per-plan``) in at most 20 minutes on this 2-core
machine. Rows:

- one set's parts on one core: the clearance test of 15 hallucinated ellipsoids against
  the 500-point plan, the 5 random obstacles, the render, the preprocessing;
- ``lflh uav synthesize`` on the first ``--plans`` plans with ``--workers`` processes
  (g_psi sampling, spawned pool, writing included), and that rate extrapolated to the
  whole plans file;
- f_theta: one batch-1 query (what deployment pays per step, one torch thread) and one
  training step of a 128-sample batch on one thread and on all (training uses one: on a
  busy shared machine two threads were several times slower).

Usage: ``python benchmarks/bench_uav_synthesis.py --hallucinator quadrotor-2.0 [--plans P]
[--count 300] [--workers 2]``. Without ``--hallucinator`` an untrained 3D g_psi is used,
whose sets mostly fall within c of their plans (dropped early: synthesis looks cheaper).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from lflh_drake.datasets import load_quadrotor_plans
from lflh_drake.depth_rendering import render_depth
from lflh_drake.geometry3d import Obstacles3D
from lflh_drake.models import resolve_model
from lflh_drake.planner.depth_planner import DepthPlanner, depth_network_input
from lflh_drake.uav.synthesis import (
    UavSynthesisConfig,
    camera_pose_in_plan_frame,
    sample_random_obstacles,
    synthesize_depth_training_set,
    within_clearance,
)

TARGET_S = 20 * 60


def _best(function, repeats: int) -> float:
    """Median wall time (s) of ``function()`` over ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def _untrained_hallucinator(folder: Path) -> Path:
    from lflh_drake.hallucination.model import HallucinationEncoder
    from lflh_drake.hallucination.setups import QUADROTOR_DECODER, QUADROTOR_MODEL
    from lflh_drake.hallucination.training import save_hallucinator

    torch.manual_seed(0)
    path = folder / "untrained.pt"
    encoder = HallucinationEncoder(QUADROTOR_MODEL).double()
    save_hallucinator(path, encoder, QUADROTOR_DECODER, {})
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", default="out/uav/ego-20/plans.npz")
    parser.add_argument("--hallucinator", default=None)
    parser.add_argument("--count", type=int, default=300, help="plans synthesized")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sets-per-plan", type=int, default=UavSynthesisConfig().sets_per_plan)
    args = parser.parse_args()

    config = UavSynthesisConfig(sets_per_plan=args.sets_per_plan)
    dataset = load_quadrotor_plans(args.plans)
    rng = np.random.default_rng(0)
    plan = dataset.plans[len(dataset) // 2]
    halluc = np.column_stack(
        [rng.uniform([0.0, -3.0, -1.0], [4.0, 3.0, 1.0], (15, 3)), rng.uniform(0.3, 0.9, (15, 3))]
    )
    scene = Obstacles3D(np.zeros((0, 5)), np.zeros((0, 7)), halluc, -1.5)
    X_PC = camera_pose_in_plan_frame(plan, config.planner)
    camera = config.planner.camera
    depth = render_depth(X_PC, camera, scene)
    print(f"one set, one core (camera {camera.width} x {camera.height}, 15 + 5 ellipsoids):")
    parts = {
        "clearance test (15 ellipsoids, 500 points)": lambda: within_clearance(
            plan[:, :3], halluc, config.clearance
        ),
        "5 random obstacles": lambda: sample_random_obstacles(plan, config, rng),
        "render_depth": lambda: render_depth(X_PC, camera, scene),
        "depth_network_input": lambda: depth_network_input(depth, config.planner),
    }
    for name, function in parts.items():
        print(f"  {name:45s} {1e3 * _best(function, 50):7.2f} ms")

    with tempfile.TemporaryDirectory() as folder:
        hallucinator = (
            resolve_model(args.hallucinator, "hallucinator")
            if args.hallucinator
            else _untrained_hallucinator(Path(folder))
        )
        count = min(args.count, len(dataset))
        start = time.perf_counter()
        out = synthesize_depth_training_set(
            args.plans,
            hallucinator,
            Path(folder) / "set",
            config,
            workers=args.workers,
            progress=False,
            max_plans=count,
        )
        wall = time.perf_counter() - start
        with np.load(out) as archive:
            settings = json.loads(str(archive["settings"]))
        kept, dropped = settings["sets_kept"], settings["sets_dropped"]
    whole = wall / count * len(dataset)
    print(
        f"lflh uav synthesize, {count} plans x {args.sets_per_plan} sets, "
        f"{args.workers} workers: {wall:.1f} s wall ({1e3 * wall / count:.1f} ms per plan), "
        f"kept {kept} / {kept + dropped} sets ({kept / max(kept + dropped, 1):.2f})"
    )
    print(
        f"  extrapolated to all {len(dataset)} plans: {whole:.0f} s "
        f"(target <= {TARGET_S} s: {'met' if whole <= TARGET_S else 'NOT met'})"
    )

    network = DepthPlanner(config.planner)
    image = depth_network_input(depth, config.planner)
    state = torch.zeros(1, 3)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    with torch.no_grad():
        query = _best(lambda: network(image, state, state, state), 50)
    torch.set_num_threads(threads)
    batch = image.repeat(128, 1, 1, 1)
    states = torch.zeros(128, 3)
    optimizer = torch.optim.Adam(network.parameters())

    def step() -> None:
        loss = network(batch, states, states, states).square().mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    step()
    print(f"f_theta query, batch 1, one thread: {1e3 * query:.2f} ms")
    for count in sorted({1, threads}):
        torch.set_num_threads(count)
        print(f"f_theta training step, batch 128, {count} thread(s): {1e3 * _best(step, 5):.0f} ms")
    torch.set_num_threads(threads)


if __name__ == "__main__":
    main()
