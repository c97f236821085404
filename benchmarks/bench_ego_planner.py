"""Time the Ego-Planner decoder and measure how well obstacles explain recorded plans.

1. Forward (batch solve) and backward (IFT vector-Jacobian product) per plan on one core,
   2D with 10 obstacle slots and 3D with 15, on recorded plans with random obstacles
   around them (as a hallucinator would place them).
2. Forward throughput on two cores: CasADi's threaded map against a pool of two worker
   processes, each solving half the batch serially.
3. On recorded 2 m/s plans (a 2-minute collection run): the obstacle-free reconstruction
   error, and how far Adam on the obstacle centres (through ``ego_plan``) brings it down.

Run: ``python benchmarks/bench_ego_planner.py [--batch B] [--adam-plans N] [--adam-steps S]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import time

import numpy as np
import torch

from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.ego_planner import EgoPlanner, EgoPlannerConfig, ego_plan, plan_targets

_WORKER_PLANNER: EgoPlanner | None = None


def _init_worker(config: EgoPlannerConfig) -> None:
    global _WORKER_PLANNER
    _WORKER_PLANNER = EgoPlanner(config)


def _solve_chunk(arrays: tuple[np.ndarray, ...]) -> np.ndarray:
    return _WORKER_PLANNER.solve(*arrays).success


def obstacles_around(
    positions: np.ndarray, slots: int, rng: np.random.Generator
) -> tuple[np.ndarray, ...]:
    """Obstacles beside random points of each plan (B, T, D): some touch it, some not."""
    batch, samples, dim = positions.shape
    picks = rng.integers(10, samples, size=(batch, slots))
    anchors = np.take_along_axis(positions, picks[..., None], axis=1)
    direction = rng.normal(size=(batch, slots, dim))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    centers = anchors + rng.uniform(0.5, 1.2, (batch, slots, 1)) * direction
    semi_axes = rng.uniform(0.2, 0.5, (batch, slots, dim))
    return centers, semi_axes, np.ones((batch, slots))


def problems_3d(batch: int, slots: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Flights towards goals 2-4 m ahead, obstacles around the straight plan."""
    start = np.zeros((batch, 3, 3))
    start[:, 1] = rng.normal(0.0, 0.3, (batch, 3))
    start[:, 1, 0] += rng.uniform(0.5, 1.8, batch)
    start[:, 2] = rng.normal(0.0, 1.0, (batch, 3))
    goal = np.column_stack([rng.uniform(2.0, 4.0, batch), rng.normal(0.0, 0.7, (batch, 2))])
    line = np.linspace(0.0, 1.0, 125)[None, :, None] * goal[:, None, :]
    return (start, goal, *obstacles_around(line, slots, rng))


def time_forward_backward(planner: EgoPlanner, inputs: tuple[np.ndarray, ...]) -> dict:
    """Second of two runs: the first builds the CasADi maps for this batch size."""
    batch = inputs[0].shape[0]
    for _ in range(2):
        start = time.perf_counter()
        solution = planner.solve(*inputs)
        forward = time.perf_counter() - start
    ones = np.ones_like(solution.positions)
    for _ in range(2):
        start = time.perf_counter()
        planner.input_gradients(solution, *inputs, ones, ones)
        backward = time.perf_counter() - start
    iterations = solution.iterations[solution.iterations >= 0]
    return {
        "forward_ms": 1e3 * forward / batch,
        "backward_ms": 1e3 * backward / batch,
        "success": solution.success.mean(),
        "iterations": iterations.mean() if iterations.size else float("nan"),
    }


def time_two_cores(config: EgoPlannerConfig, inputs: tuple[np.ndarray, ...]) -> dict:
    """Plans/s of the forward solve and the fraction solved, per way of batching."""
    batch = inputs[0].shape[0]
    timings = {}
    serial = EgoPlanner(config)
    threaded = EgoPlanner(dataclasses.replace(config, num_threads=2))
    for name, planner in (("1 core, serial loop", serial), ("2 threads, CasADi map", threaded)):
        planner.solve(*inputs)
        start = time.perf_counter()
        success = planner.solve(*inputs).success
        timings[name] = (batch / (time.perf_counter() - start), success.mean())
    # forkserver: a clean interpreter per worker (fork after torch threads is unsafe).
    context = multiprocessing.get_context("forkserver")
    with context.Pool(2, initializer=_init_worker, initargs=(config,)) as pool:
        halves = [tuple(a[i] for a in inputs) for i in np.array_split(np.arange(batch), 2)]
        pool.map(_solve_chunk, halves)
        start = time.perf_counter()
        success = np.concatenate(pool.map(_solve_chunk, halves))
        timings["2 processes, pool"] = (batch / (time.perf_counter() - start), success.mean())
    return timings


def rmse(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(error**2, axis=-1))))


def adam_on_centers(
    planner: EgoPlanner, targets, plans: np.ndarray, steps: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Per-plan position RMSE before/after Adam on the obstacle centres (semi-axes 0.3 m)."""
    slots = planner.config.num_obstacles
    start_state = torch.tensor(targets.start_state[plans])
    goal = torch.tensor(targets.goal[plans])
    target_positions = torch.tensor(targets.positions[plans])
    target_velocities = torch.tensor(targets.velocities[plans])
    # Start beside the plan, alternately left and right of its heading, 0.9 m off.
    positions, velocities = targets.positions[plans], targets.velocities[plans]
    samples = np.linspace(10, positions.shape[1] - 5, slots).astype(int)
    heading = velocities[:, samples] / np.maximum(
        np.linalg.norm(velocities[:, samples], axis=-1, keepdims=True), 1e-3
    )
    left = np.stack([-heading[..., 1], heading[..., 0]], axis=-1)
    side = np.where(np.arange(slots) % 2 == 0, 1.0, -1.0)[None, :, None]
    jitter = rng.normal(0.0, 0.05, left.shape)
    centers = torch.tensor(positions[:, samples] + 0.9 * side * left + jitter, requires_grad=True)
    semi_axes = torch.full(centers.shape, 0.3, dtype=torch.float64)
    mask = torch.ones(centers.shape[:2], dtype=torch.float64)
    optimizer = torch.optim.Adam([centers], lr=0.05)
    failed = 0
    start = time.perf_counter()
    for step in range(steps + 1):
        decoded, decoded_velocities, valid = ego_plan(
            planner, start_state, goal, centers, semi_axes, mask
        )
        per_plan = ((decoded - target_positions) ** 2).sum(-1).mean(-1)
        velocity_error = ((decoded_velocities - target_velocities) ** 2).sum(-1).mean(-1)
        if step == 0:
            initial = per_plan.detach().sqrt().numpy()
        failed += int((~valid).sum())
        if step == steps:
            break
        loss = (per_plan + 0.1 * velocity_error)[valid].sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    elapsed = (time.perf_counter() - start) / ((steps + 1) * len(plans))
    return initial, per_plan.detach().sqrt().numpy(), failed, elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--adam-plans", type=int, default=16)
    parser.add_argument("--adam-steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)

    start = time.perf_counter()
    plans = run_collection(CollectionSettings(max_speed=2.0, minutes=2, seed=1)).plans
    print(f"collected {len(plans)} plans (2 m/s, 2 min) in {time.perf_counter() - start:.1f} s")
    targets = plan_targets(plans)
    picks = rng.integers(0, len(plans), args.batch)

    config_2d = EgoPlannerConfig(dim=2, num_threads=1)
    planner_2d = EgoPlanner(config_2d)
    inputs_2d = (
        targets.start_state[picks],
        targets.goal[picks],
        *obstacles_around(targets.positions[picks], config_2d.num_obstacles, rng),
    )
    config_3d = EgoPlannerConfig(dim=3, num_threads=1)
    inputs_3d = problems_3d(args.batch, config_3d.num_obstacles, rng)

    print(f"\nper plan, one core, batch {args.batch} (anchor model, sqpmethod + qrqp):")
    print(
        f"{'case':<24}{'forward ms':>12}{'backward ms':>13}{'total ms':>10}"
        f"{'iterations':>12}{'success':>9}"
    )
    for name, planner, inputs in (
        ("2D, 10 obstacles", planner_2d, inputs_2d),
        ("3D, 15 obstacles", EgoPlanner(config_3d), inputs_3d),
    ):
        row = time_forward_backward(planner, inputs)
        print(
            f"{name:<24}{row['forward_ms']:>12.3f}{row['backward_ms']:>13.3f}"
            f"{row['forward_ms'] + row['backward_ms']:>10.3f}{row['iterations']:>12.1f}"
            f"{row['success']:>9.3f}"
        )
    for name, config in (("ellipse model, 2D", "ellipse"), ("ipopt, 2D", "ipopt")):
        variant = (
            EgoPlannerConfig(collision_model="ellipse", num_threads=1)
            if config == "ellipse"
            else EgoPlannerConfig(solver="ipopt", num_threads=1)
        )
        row = time_forward_backward(EgoPlanner(variant), inputs_2d)
        print(
            f"{name:<24}{row['forward_ms']:>12.3f}{row['backward_ms']:>13.3f}"
            f"{row['forward_ms'] + row['backward_ms']:>10.3f}{row['iterations']:>12.1f}"
            f"{row['success']:>9.3f}"
        )

    print(f"\nforward throughput on two cores, batch {args.batch}:")
    print(f"  {'case':<29}{'plans/s':>10}{'success':>9}")
    for dim_name, config, inputs in (("2D", config_2d, inputs_2d), ("3D", config_3d, inputs_3d)):
        for name, (rate, success) in time_two_cores(config, inputs).items():
            print(f"  {dim_name} {name:<26}{rate:>10.0f}{success:>9.3f}")

    free = planner_2d.solve(
        targets.start_state,
        targets.goal,
        np.zeros((len(plans), 1, 2)),
        np.ones((len(plans), 1, 2)),
        np.zeros((len(plans), 1)),
    )
    print(f"\nobstacle-free reconstruction of all {len(plans)} plans:")
    print(
        f"  position RMSE {rmse(free.positions - targets.positions):.3f} m, "
        f"velocity RMSE {rmse(free.velocities - targets.velocities):.3f} m/s, "
        f"success {free.success.mean():.3f}"
    )

    chosen = rng.choice(len(plans), size=min(args.adam_plans, len(plans)), replace=False)
    initial, final, failed, per_step = adam_on_centers(
        planner_2d, targets, chosen, args.adam_steps, rng
    )
    free_error = np.sqrt(
        np.mean(np.sum((free.positions[chosen] - targets.positions[chosen]) ** 2, -1), -1)
    )
    print(
        f"\nAdam (lr 0.05, {args.adam_steps} steps) on the 10 obstacle centres of "
        f"{len(chosen)} plans, semi-axes 0.3 m:"
    )
    print(
        f"  position RMSE obstacle-free {np.sqrt(np.mean(free_error**2)):.3f} m, "
        f"at the initial obstacles {np.sqrt(np.mean(initial**2)):.3f} m, "
        f"after Adam {np.sqrt(np.mean(final**2)):.3f} m"
    )
    ratio = final / free_error
    print(
        f"  per-plan RMSE after / obstacle-free: median {np.median(ratio):.3f}, "
        f"mean {ratio.mean():.3f}, below 0.1 for {np.mean(ratio < 0.1):.0%} of plans"
    )
    print(
        f"  failed solves {failed} of {(args.adam_steps + 1) * len(chosen)}, "
        f"{1e3 * per_step:.2f} ms per plan and step (forward + backward)"
    )


if __name__ == "__main__":
    main()
