"""``lflh pipeline --robot quadrotor``: the whole of LfLH for the quadrotor.

From scratch, each stage into its own sub-folder of DIR (any stage can be inspected or
re-run by hand with the verb named beside it):

    1 collect      DIR/plans/plans.npz                  (lflh uav collect)
    2 hallucinate  DIR/hallucination/hallucinator.pt    (lflh hallucinate train)
    3 synthesize   DIR/training_set/training_set.npz    (lflh uav synthesize)
    4 train        DIR/planner.pt                       (lflh uav planner train)
    5 evaluate     DIR/evaluation/{results.csv, goals.csv, summary.json}
                                                        (lflh uav evaluate --planner lflh)

The defaults are the shipped ``quadrotor-2.0`` models' settings: 20 simulated minutes of
``--policy ego`` flight in the ``record`` forest, 30 hallucination epochs, 8 obstacle sets
per plan, 20 planner epochs; the evaluation is Table III's protocol on the ``lflh`` forest
preset (``--trials``, ``--max-minutes``). With ``--policy random`` the synthesis takes its
local goals from hindsight (``lflh uav synthesize --local-goal future``), as the shipped
``quadrotor-random-2.1`` planner.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

QUADROTOR_DEFAULTS = {"minutes": 20.0, "hallucination_epochs": 30, "planner_epochs": 20}


def _stage(number: int, name: str, started: float) -> None:
    print(f"[{number}/5] {name} ({time.perf_counter() - started:.0f} s elapsed)", flush=True)


def run_quadrotor_pipeline(args: argparse.Namespace) -> int:
    from lflh_drake.datasets.quadrotor import save_quadrotor_plans
    from lflh_drake.diagrams.uav_collection import UavCollectionSettings, run_uav_collection
    from lflh_drake.hallucination.training import TrainingConfig, train_hallucinator
    from lflh_drake.planner.depth_training import (
        DepthPlannerTrainingConfig,
        train_depth_planner,
    )
    from lflh_drake.uav.evaluation import evaluate_uav, format_summary
    from lflh_drake.uav.synthesis import UavSynthesisConfig, synthesize_depth_training_set

    if args.max_speed not in (None, "2.0"):
        raise ValueError(
            f"--robot quadrotor flies at up to 2.0 m/s (QuadrotorConfig.max_velocity); "
            f"got --max-speed {args.max_speed}"
        )
    if args.trials < 1 or not args.max_minutes > 0.0:
        raise ValueError("--trials must be >= 1 and --max-minutes > 0")
    settings = {
        key: QUADROTOR_DEFAULTS[key] if getattr(args, key) is None else getattr(args, key)
        for key in QUADROTOR_DEFAULTS
    }
    out = Path(args.out)
    started = time.perf_counter()
    progress = not args.quiet
    _stage(1, f"collect {settings['minutes']:g} simulated min of --policy {args.policy}", started)
    plans_path = out / "plans" / "plans.npz"
    dataset = run_uav_collection(
        UavCollectionSettings(policy=args.policy, minutes=settings["minutes"], seed=args.seed),
        progress=progress,
    )
    if len(dataset) == 0:
        raise ValueError(f"--minutes {settings['minutes']:g} gave no whole plan: fly longer")
    save_quadrotor_plans(plans_path, dataset)
    _stage(2, "learn hallucination g_psi (3D)", started)
    hallucinator = train_hallucinator(
        plans_path,
        out / "hallucination",
        training=TrainingConfig(epochs=settings["hallucination_epochs"], seed=args.seed),
        progress=progress,
        command=args.command,
    )
    _stage(3, "synthesize depth training data", started)
    synthesize_depth_training_set(
        plans_path,
        hallucinator,
        out / "training_set",
        # Goal-less random flights get hindsight goals (README, "Without a planner").
        UavSynthesisConfig(local_goal="future" if args.policy == "random" else "flight"),
        workers=args.workers,
        seed=args.seed,
        progress=progress,
    )
    _stage(4, "learn the depth planner f_theta", started)
    planner = train_depth_planner(
        out / "training_set",
        out / "planner.pt",
        DepthPlannerTrainingConfig(epochs=settings["planner_epochs"], seed=args.seed),
        progress=progress,
        command=args.command,
    )
    _stage(5, f"evaluate: {args.trials} trials in --forest {args.forest}", started)
    summary = evaluate_uav(
        "lflh",
        args.forest,
        trials=args.trials,
        seed=args.seed,
        out_dir=out / "evaluation",
        max_minutes=args.max_minutes,
        workers=args.workers,
        weights=str(planner),
        progress=progress,
    )
    print(f"done in {time.perf_counter() - started:.0f} s")
    print(format_summary(summary))
    return 0


def add_quadrotor_pipeline_arguments(pipeline: argparse.ArgumentParser) -> None:
    """The quadrotor's own options of ``lflh pipeline`` (``--robot quadrotor``)."""
    from lflh_drake.uav import POLICIES

    group = pipeline.add_argument_group("--robot quadrotor")
    group.add_argument(
        "--policy",
        choices=POLICIES,
        default="ego",
        help="flight data: Ego-Planner in the record forest (the paper's) or random "
        "exploration in open space",
    )
    group.add_argument("--forest", default="lflh", help="evaluation forest preset or .npz")
    group.add_argument("--trials", type=int, default=10, help="evaluation trials")
    group.add_argument("--max-minutes", type=float, default=20.0, help="evaluation cap per trial")
