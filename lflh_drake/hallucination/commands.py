"""``lflh hallucinate train`` and ``lflh hallucinate eval``, for either robot's plans file
(the file says which; :mod:`lflh_drake.hallucination.setups`)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from lflh_drake.models import resolve_model
from lflh_drake.models.cards import card_path

# The choices of setups.PRESETS and ego_planner.COLLISION_MODELS, spelled out so that
# building the parser imports neither torch nor CasADi (a test ties them).
PRESET_NAMES = ("authors", "tight")
DECODER_COLLISION_MODELS = ("anchor", "ellipse", "exact")


def _train(args: argparse.Namespace) -> int:
    from lflh_drake.hallucination.plotting import save_hallucination_figure
    from lflh_drake.hallucination.setups import plans_file_robot, preset_configs, setup_for_robot
    from lflh_drake.hallucination.training import (
        TrainingConfig,
        load_hallucinator,
        train_hallucinator,
    )
    from lflh_drake.robots import JACKAL

    training = TrainingConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        seed=args.seed,
        max_plans=args.max_plans,
    )
    setup = setup_for_robot(plans_file_robot(args.plans))
    model, decoder = preset_configs(setup, args.preset)
    decoder = _replace_given(
        decoder,
        max_velocity=args.max_velocity,
        clearance=args.decoder_clearance,
        collision_model=args.decoder_collision,
        collision_weight=args.decoder_collision_weight,
    )
    model = _replace_given(model, clearance=args.clearance, collision_margin=args.collision_margin)
    if args.collision_footprint is not None:
        # HallucinationConfig refuses a box for 3D plans, naming the field.
        box = JACKAL.footprint if args.collision_footprint == "box" else None
        model = dataclasses.replace(model, footprint=box)
    out = train_hallucinator(
        args.plans,
        args.out,
        model,
        decoder,
        training,
        resume=args.resume,
        progress=not args.quiet,
        command=args.command,
    )
    print(f"wrote {out}")
    print(f"wrote {card_path(out)}")
    print(f"wrote {Path(args.out) / 'log.csv'}")
    if not args.no_plot:
        dataset = setup.load(args.plans)
        figure = Path(args.out) / "hallucinations.png"
        held_out = dataset.plans[-6 * 25 :: 25]  # plans from the held-out end of the run
        for path in save_hallucination_figure(figure, load_hallucinator(out), held_out, args.seed):
            print(f"wrote {path}")
    return 0


def _replace_given(config, **fields):
    """``config`` with the fields given on the command line (not None) replaced."""
    return dataclasses.replace(
        config, **{key: value for key, value in fields.items() if value is not None}
    )


def _eval(args: argparse.Namespace) -> int:
    from lflh_drake.hallucination.plotting import save_hallucination_figure
    from lflh_drake.hallucination.setups import load_plans_for
    from lflh_drake.hallucination.training import evaluate_hallucinator, load_hallucinator
    from lflh_drake.io import atomic_write_json

    hallucinator = load_hallucinator(resolve_model(args.hallucinator, "hallucinator"))
    _, dataset = load_plans_for(
        args.plans, hallucinator.encoder.config, f"hallucinator {args.hallucinator!r}"
    )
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
        "decoder_sink_p50_m",
        "decoder_sink_p90_m",
        "obstacle_distance_p10_m",
        "obstacle_distance_p50_m",
        "footprint_gap_p10_m",
        "footprint_gap_p50_m",
        "centre_valid_fraction",
        "footprint_valid_fraction",
    ):
        if key not in metrics:  # the footprint's keys are 2D only
            continue
        print(
            f"{key:>32}: {metrics[key]:.4f}"
            if isinstance(metrics[key], float)
            else f"{key:>32}: {metrics[key]}"
        )
    print(f"wrote {args.out}")
    if not args.no_plot:
        figure = Path(args.out).with_suffix(".png")
        chosen = np.linspace(0, len(dataset) - 1, 6).astype(int)
        for path in save_hallucination_figure(
            figure, hallucinator, dataset.plans[chosen], args.seed
        ):
            print(f"wrote {path}")
    return 0


def add_hallucinate_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = verbs.add_parser("hallucinate", help="learn the hallucination function g_psi")
    sub = parser.add_subparsers(dest="hallucinate_verb", required=True, metavar="VERB")

    train = sub.add_parser(
        "train", help="train g_psi on plans.npz -> DIR/hallucinator.pt + card DIR/hallucinator.json"
    )
    train.add_argument(
        "--plans",
        required=True,
        help="plans.npz from lflh collect (Jackal, 2D) or lflh uav collect (quadrotor, 3D)",
    )
    train.add_argument("--out", required=True, help="output folder")
    train.add_argument("--epochs", type=int, default=60)
    train.add_argument("--batch-size", type=int, default=32)
    train.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--max-plans", type=int, default=None, help="use the first K plans")
    train.add_argument(
        "--max-velocity", type=float, default=None, help="decoder's v_max (m/s; default: 2.0)"
    )
    train.add_argument(
        "--preset",
        choices=PRESET_NAMES,
        default="authors",
        help="decoder and collision regulariser (setups.PRESETS): authors (the robot's "
        "defaults) or tight (Jackal: a stiff decoder at a 0.6 m safety distance, the "
        "regulariser and validity on the footprint box); the flags below override it",
    )
    train.add_argument(
        "--decoder-clearance",
        "--safety-distance",
        dest="decoder_clearance",
        type=float,
        default=None,
        metavar="M",
        help="decoder's safety distance (m; default: the preset's, see setups.py)",
    )
    train.add_argument(
        "--decoder-collision",
        choices=DECODER_COLLISION_MODELS,
        default=None,
        help="decoder's collision distance: anchor (convexified, default), ellipse "
        "(first-order) or exact (the true ellipse distance)",
    )
    train.add_argument(
        "--decoder-collision-weight",
        type=float,
        default=None,
        metavar="LC",
        help="decoder's collision weight lambda_c (Ego-Planner's 0.5 by default)",
    )
    train.add_argument(
        "--collision-footprint",
        choices=("centre", "box"),
        default=None,
        help="measure the regulariser's and the validity check's clearance c from the "
        "plan's centre line or from the robot's box at each pose (2D)",
    )
    train.add_argument(
        "--clearance", type=float, default=None, metavar="M", help="c (m) of the regulariser"
    )
    train.add_argument(
        "--collision-margin",
        type=float,
        default=None,
        metavar="M",
        help="the regulariser acts from c + this (m)",
    )
    train.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.pt")
    train.add_argument(
        "--no-plot",
        action="store_true",
        help="skip DIR/hallucinations.png (and, for 3D plans, DIR/hallucinations.html)",
    )
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)

    evaluate = sub.add_parser("eval", help="reconstruction metrics -> METRICS.json")
    evaluate.add_argument(
        "--hallucinator", required=True, help="a hallucinator.pt or a shipped name (jackal-2.0)"
    )
    evaluate.add_argument("--plans", required=True)
    evaluate.add_argument(
        "--out", required=True, help="METRICS.json (a PNG, for 3D plans also an HTML, beside)"
    )
    evaluate.add_argument("--max-plans", type=int, default=None)
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument("--no-plot", action="store_true")
    evaluate.add_argument("--quiet", action="store_true")
    evaluate.set_defaults(func=_eval)
    return parser
