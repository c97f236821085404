"""``lflh hallucinate train`` and ``lflh hallucinate eval``."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from lflh_drake.models import resolve_model
from lflh_drake.models.cards import card_path


def _train(args: argparse.Namespace) -> int:
    from lflh_drake.hallucination.model import HallucinationConfig
    from lflh_drake.hallucination.plotting import save_hallucination_figure
    from lflh_drake.hallucination.training import (
        HALLUCINATION_DECODER,
        TrainingConfig,
        load_hallucinator,
        train_hallucinator,
    )

    training = TrainingConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        seed=args.seed,
        max_plans=args.max_plans,
    )
    out = train_hallucinator(
        args.plans,
        args.out,
        HallucinationConfig(),
        dataclasses.replace(
            HALLUCINATION_DECODER,
            max_velocity=args.max_velocity,
            clearance=args.decoder_clearance,
        ),
        training,
        resume=args.resume,
        progress=not args.quiet,
        command=args.command,
    )
    print(f"wrote {out}")
    print(f"wrote {card_path(out)}")
    print(f"wrote {Path(args.out) / 'log.csv'}")
    if not args.no_plot:
        from lflh_drake.datasets import load_plans

        dataset = load_plans(args.plans)
        figure = Path(args.out) / "hallucinations.png"
        held_out = dataset.plans[-6 * 25 :: 25]  # plans from the held-out end of the run
        save_hallucination_figure(figure, load_hallucinator(out), held_out, args.seed)
        print(f"wrote {figure}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from lflh_drake.datasets import load_plans
    from lflh_drake.hallucination.plotting import save_hallucination_figure
    from lflh_drake.hallucination.training import evaluate_hallucinator, load_hallucinator
    from lflh_drake.io import atomic_write_json

    hallucinator = load_hallucinator(resolve_model(args.hallucinator, "hallucinator"))
    dataset = load_plans(args.plans)
    metrics = evaluate_hallucinator(
        hallucinator, dataset, args.max_plans, args.seed, progress=not args.quiet
    )
    metrics.update(hallucinator=str(args.hallucinator), plans=str(args.plans))
    atomic_write_json(args.out, metrics)
    for key in (
        "recon_rmse_m",
        "no_obstacle_rmse_m",
        "recon_cross_track_rmse_m",
        "no_obstacle_cross_track_rmse_m",
        "valid_fraction",
        "n_plans",
    ):
        print(
            f"{key:>32}: {metrics[key]:.4f}"
            if isinstance(metrics[key], float)
            else f"{key:>32}: {metrics[key]}"
        )
    print(f"wrote {args.out}")
    if not args.no_plot:
        figure = Path(args.out).with_suffix(".png")
        chosen = np.linspace(0, len(dataset) - 1, 6).astype(int)
        save_hallucination_figure(figure, hallucinator, dataset.plans[chosen], args.seed)
        print(f"wrote {figure}")
    return 0


def add_hallucinate_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = verbs.add_parser("hallucinate", help="learn the hallucination function g_psi")
    sub = parser.add_subparsers(dest="hallucinate_verb", required=True, metavar="VERB")

    train = sub.add_parser(
        "train", help="train g_psi on plans.npz -> DIR/hallucinator.pt + card DIR/hallucinator.json"
    )
    train.add_argument("--plans", required=True, help="plans.npz from lflh collect")
    train.add_argument("--out", required=True, help="output folder")
    train.add_argument("--epochs", type=int, default=60)
    train.add_argument("--batch-size", type=int, default=32)
    train.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--max-plans", type=int, default=None, help="use the first K plans")
    train.add_argument("--max-velocity", type=float, default=2.0, help="decoder's v_max (m/s)")
    train.add_argument(
        "--decoder-clearance",
        type=float,
        default=1.2,
        help="decoder's safety distance (m); see HALLUCINATION_DECODER",
    )
    train.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.pt")
    train.add_argument("--no-plot", action="store_true", help="skip DIR/hallucinations.png")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)

    evaluate = sub.add_parser("eval", help="reconstruction metrics -> METRICS.json")
    evaluate.add_argument(
        "--hallucinator", required=True, help="a hallucinator.pt or a shipped name (jackal-2.0)"
    )
    evaluate.add_argument("--plans", required=True)
    evaluate.add_argument("--out", required=True, help="METRICS.json (a PNG is saved beside)")
    evaluate.add_argument("--max-plans", type=int, default=None)
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument("--no-plot", action="store_true")
    evaluate.add_argument("--quiet", action="store_true")
    evaluate.set_defaults(func=_eval)
    return parser
