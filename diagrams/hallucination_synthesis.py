"""Synthesis of the planner's training set from plans and a learned hallucinator.

The per-sample pipeline is what a Drake diagram of this stage would wire (hallucinated
obstacle source -> ``Lidar2D`` at the plan's start pose), but it has no dynamics, so it
calls the LiDAR system's ray caster directly on batches instead of stepping a Simulator:
the scan is ``lflh_drake.geometry.scan_from_pose``, the very function ``Lidar2D``
evaluates. g_psi runs once in the parent process; rendering is spread over processes
(spawned, each seeded per plan, so the result does not depend on the worker count).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch

from lflh_drake.datasets import load_plans
from lflh_drake.io import atomic_write_npz
from lflh_drake.models.cards import file_sha256
from lflh_drake.synthesis import SynthesisConfig, plan_local_goal, synthesize_plan

_MAX_OBSTACLES = 32  # slots stored per sample for inspection (10 + 5 fit)


def _render_chunk(args: tuple) -> list[tuple]:
    plans, centers, semi_axes, indices, config_dict, seed = args
    config = SynthesisConfig(**config_dict)
    out = []
    for plan, plan_centers, plan_axes, index in zip(
        plans, centers, semi_axes, indices, strict=True
    ):
        rng = np.random.default_rng([seed, int(index)])
        for scan, obstacles in synthesize_plan(plan, plan_centers, plan_axes, config, rng):
            out.append((int(index), scan, obstacles.centers, obstacles.semi_axes))
    return out


def synthesize_training_set(
    plans_path: str | os.PathLike,
    hallucinator_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: SynthesisConfig | None = None,
    workers: int = 2,
    seed: int = 0,
    progress: bool = True,
) -> Path:
    """Write ``out_dir/training_set.npz`` (schema in :mod:`lflh_drake.synthesis`)."""
    from lflh_drake.hallucination.training import load_hallucinator

    config = config or SynthesisConfig()
    dataset = load_plans(plans_path)
    hallucinator = load_hallucinator(hallucinator_path)
    plans = dataset.plans
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        distribution = hallucinator.encoder(torch.as_tensor(plans, dtype=torch.float64))
        sets = [distribution.sample(generator) for _ in range(config.sets_per_plan)]
    centers = torch.stack([c for c, _ in sets], dim=1).numpy()  # (n, sets, K, 2)
    semi_axes = torch.stack([s for _, s in sets], dim=1).numpy()

    chunk = max(1, len(plans) // (8 * max(workers, 1)))
    jobs = [
        (
            plans[i : i + chunk],
            centers[i : i + chunk],
            semi_axes[i : i + chunk],
            np.arange(i, min(i + chunk, len(plans))),
            config.to_dict(),
            seed,
        )
        for i in range(0, len(plans), chunk)
    ]
    results: list[tuple] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(plans), desc="synthesize", unit="plan")
    if workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            for job, rows in zip(jobs, pool.map(_render_chunk, jobs), strict=True):
                results.extend(rows)
                if bar is not None:
                    bar.update(len(job[0]))
    else:
        for job in jobs:
            results.extend(_render_chunk(job))
            if bar is not None:
                bar.update(len(job[0]))
    if bar is not None:
        bar.close()
    if not results:
        raise RuntimeError("every obstacle set was dropped; no training samples")

    plan_index = np.array([r[0] for r in results])
    obstacle_centers = np.full((len(results), _MAX_OBSTACLES, 2), np.nan, dtype=np.float32)
    obstacle_axes = np.full_like(obstacle_centers, np.nan)
    for row, (_, _, c, s) in enumerate(results):
        obstacle_centers[row, : len(c)] = c
        obstacle_axes[row, : len(s)] = s
    chosen = plans[plan_index]
    out_dir = Path(out_dir)
    out_path = out_dir / "training_set.npz"
    settings = config.to_dict() | {
        "plans": str(plans_path),
        "plans_sha256": file_sha256(plans_path),
        "hallucinator": str(hallucinator_path),
        "hallucinator_sha256": file_sha256(hallucinator_path),  # its card records the same
        "seed": seed,
        "plans_used": len(plans),
        "sets_kept": len(results),
        "sets_dropped": len(plans) * config.sets_per_plan - len(results),
    }
    atomic_write_npz(
        out_path,
        scans=np.stack([r[1] for r in results]).astype(np.float32),
        local_goals=np.stack([plan_local_goal(p, config.goal_distance) for p in chosen]).astype(
            np.float32
        ),
        velocities=chosen[:, 0, 3:5].astype(np.float32),
        actions=chosen[:, config.action_index, 3:5].astype(np.float32),
        plan_index=plan_index.astype(np.int64),
        obstacle_centers=obstacle_centers,
        obstacle_semi_axes=obstacle_axes,
        range_max=np.float64(config.range_max),
        settings=np.array(json.dumps(settings, sort_keys=True)),
    )
    return out_path
