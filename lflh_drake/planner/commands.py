"""``lflh synthesize`` and ``lflh planner train``."""

from __future__ import annotations

import argparse

from lflh_drake.models import resolve_model
from lflh_drake.models.cards import card_path
from lflh_drake.synthesis import add_synthesis_arguments


def _synthesize(args: argparse.Namespace) -> int:
    from lflh_drake.diagrams.hallucination_synthesis import synthesize_training_set
    from lflh_drake.synthesis import synthesis_config_from_args

    out = synthesize_training_set(
        args.plans,
        resolve_model(args.hallucinator, "hallucinator"),
        args.out,
        synthesis_config_from_args(args, sets_per_plan=args.sets_per_plan),
        workers=args.workers,
        seed=args.seed,
        progress=not args.quiet,
    )
    print(f"wrote {out}")
    return 0


def _planner_train(args: argparse.Namespace) -> int:
    from lflh_drake.planner.training import PlannerTrainingConfig, train_planner

    out = train_planner(
        args.data,
        args.out,
        PlannerTrainingConfig(epochs=args.epochs, seed=args.seed),
        resume=args.resume,
        progress=not args.quiet,
        command=args.command,
    )
    print(f"wrote {out}")
    print(f"wrote {card_path(out)}")
    return 0


def add_planner_parsers(verbs: argparse._SubParsersAction) -> None:
    synthesize = verbs.add_parser(
        "synthesize", help="plans + hallucinator -> LiDAR training set DIR/training_set.npz"
    )
    synthesize.add_argument("--plans", required=True)
    synthesize.add_argument(
        "--hallucinator", required=True, help="a hallucinator.pt or a shipped name (jackal-2.0)"
    )
    synthesize.add_argument("--out", required=True, help="output folder")
    synthesize.add_argument("--sets-per-plan", type=int, default=10)
    add_synthesis_arguments(synthesize)
    synthesize.add_argument("--workers", type=int, default=2)
    synthesize.add_argument("--seed", type=int, default=0)
    synthesize.add_argument("--quiet", action="store_true")
    synthesize.set_defaults(func=_synthesize)

    planner = verbs.add_parser("planner", help="the learned planner f_theta")
    sub = planner.add_subparsers(dest="planner_verb", required=True, metavar="VERB")
    train = sub.add_parser("train", help="behaviour cloning on DIR/training_set.npz")
    train.add_argument("--data", required=True, help="folder written by lflh synthesize")
    train.add_argument("--out", required=True, help="PLANNER.pt (card PLANNER.json beside)")
    train.add_argument("--epochs", type=int, default=30)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--resume", action="store_true")
    train.add_argument("--quiet", action="store_true")
    train.set_defaults(func=_planner_train)
