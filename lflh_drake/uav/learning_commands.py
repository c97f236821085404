"""``lflh uav synthesize`` and ``lflh uav planner train``: the quadrotor's depth training
data and its learned planner f_theta."""

from __future__ import annotations

import argparse

from lflh_drake.models import resolve_model
from lflh_drake.models.cards import card_path


def _synthesize(args: argparse.Namespace) -> int:
    from lflh_drake.planner.depth_planner import QUADROTOR_LOCAL_GOAL_DISTANCE, DepthPlannerConfig
    from lflh_drake.uav.synthesis import UavSynthesisConfig, synthesize_depth_training_set

    goal_distance = args.local_goal_distance or QUADROTOR_LOCAL_GOAL_DISTANCE

    out = synthesize_depth_training_set(
        args.plans,
        resolve_model(args.hallucinator, "hallucinator"),
        args.out,
        UavSynthesisConfig(
            sets_per_plan=args.sets_per_plan,
            local_goal=args.local_goal,
            future_horizon=args.future_horizon,
            planner=DepthPlannerConfig(local_goal_distance=goal_distance),
        ),
        workers=args.workers,
        seed=args.seed,
        progress=not args.quiet,
        max_plans=args.max_plans,
    )
    print(f"wrote {out}")
    print(f"wrote {out.with_name('settings.json')}")
    print(f"wrote {out.with_name('examples.png')}")
    return 0


def add_synthesize_parser(uav_verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    synthesize = uav_verbs.add_parser(
        "synthesize", help="plans + 3D hallucinator -> depth training set DIR/training_set.npz"
    )
    synthesize.add_argument("--plans", required=True, help="a quadrotor plans.npz")
    synthesize.add_argument(
        "--hallucinator", required=True, help="a 3D hallucinator.pt or a shipped name"
    )
    synthesize.add_argument("--out", required=True, help="output folder")
    synthesize.add_argument("--sets-per-plan", type=int, default=8)
    synthesize.add_argument(
        "--local-goal-distance",
        type=float,
        default=None,
        help="m along each plan (default 5: a plan's reach at full speed, so its end)",
    )
    synthesize.add_argument(
        "--local-goal",
        choices=("flight", "plan", "future"),
        default="flight",
        help="flight: on the straight line to the goal the flight was heading for, as "
        "deployment computes it (plans of random flights have none: along the plan); plan: "
        "along the plan; future: on the straight line to where the flight was "
        "--future-horizon s after the plan's start (hindsight goals for --policy random "
        "flights, from the plans file's trajectory)",
    )
    synthesize.add_argument(
        "--future-horizon",
        type=float,
        default=3.5,
        help="s after the plan's start, for --local-goal future (clipped at the flight's end)",
    )
    synthesize.add_argument("--workers", type=int, default=2)
    synthesize.add_argument("--seed", type=int, default=0)
    synthesize.add_argument("--max-plans", type=int, default=None, help="only the first plans")
    synthesize.add_argument("--quiet", action="store_true", help="no progress bar")
    synthesize.set_defaults(func=_synthesize)
    return synthesize


def _planner_train(args: argparse.Namespace) -> int:
    from lflh_drake.planner.depth_training import (
        DepthPlannerTrainingConfig,
        train_depth_planner,
    )

    out = train_depth_planner(
        args.data,
        args.out,
        DepthPlannerTrainingConfig(epochs=args.epochs, seed=args.seed),
        resume=args.resume,
        progress=not args.quiet,
        command=args.command,
    )
    print(f"wrote {out}")
    print(f"wrote {out.with_suffix('.csv')}")
    print(f"wrote {card_path(out)}")
    return 0


def add_planner_parser(uav_verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    planner = uav_verbs.add_parser("planner", help="the quadrotor's learned depth planner")
    sub = planner.add_subparsers(dest="uav_planner_verb", required=True, metavar="VERB")
    train = sub.add_parser("train", help="behaviour cloning on DIR/training_set.npz")
    train.add_argument("--data", required=True, help="folder written by lflh uav synthesize")
    train.add_argument("--out", required=True, help="PLANNER.pt (log .csv, card .json beside)")
    train.add_argument("--epochs", type=int, default=20)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--resume", action="store_true", help="go on from PLANNER.pt.ckpt")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=_planner_train)
    return planner
