"""The ``lflh uav`` verbs: the quadrotor's command group.

``lflh_drake.cli.build_parser`` calls :func:`add_uav_parsers` once. To add a verb (e.g.
``uav evaluate``), write ``add_<verb>_parser(uav_verbs)`` in your own module, which adds
one sub-parser to ``uav_verbs`` and sets its ``func``, and list it in
:func:`_uav_verb_adders`. Errors a user can fix raise ValueError (or a subclass); the
``lflh`` entry point prints them on one line with exit status 2.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

from lflh_drake.forests import FOREST_PRESETS
from lflh_drake.uav import PLANNERS, POLICIES

VerbAdder = Callable[[argparse._SubParsersAction], argparse.ArgumentParser]


def run_uav_collect(args: argparse.Namespace) -> int:
    from lflh_drake.datasets.quadrotor import save_quadrotor_plans
    from lflh_drake.diagrams.uav_collection import UavCollectionSettings, run_uav_collection
    from lflh_drake.io import atomic_write_json, atomic_write_text
    from lflh_drake.uav.plotting import save_quadrotor_plans_png

    settings = UavCollectionSettings(
        policy=args.policy,
        minutes=args.minutes,
        seed=args.seed,
        stride=args.stride,
        forest=args.forest,
        planner=args.planner,
    )
    out = Path(args.out)
    meshcat = None
    if args.record:
        from lflh_drake.io import replay_meshcat

        meshcat = replay_meshcat()
    started = time.perf_counter()
    dataset = run_uav_collection(settings, progress=not args.quiet, meshcat=meshcat)
    wall_time = time.perf_counter() - started
    if len(dataset) == 0:
        raise ValueError(
            f"{args.minutes:g} simulated min gave no plan of {settings.plan_length} points "
            f"(every flight segment was shorter): fly longer"
        )
    save_quadrotor_plans(out / "plans.npz", dataset)
    atomic_write_json(out / "settings.json", dataset.settings)
    written = [out / "plans.npz", out / "settings.json"]
    if not args.no_plot:
        save_quadrotor_plans_png(out / "plans.png", [dataset])
        written.append(out / "plans.png")
    if meshcat is not None:
        atomic_write_text(out / "collection.html", meshcat.StaticHtml())
        written.append(out / "collection.html")
    print(
        f"collected {len(dataset)} plans from {args.minutes:g} simulated min of "
        f"--policy {args.policy} ({len(dataset.collisions)} collisions) in {wall_time:.1f} s "
        f"wall ({wall_time / args.minutes:.2f} s per simulated minute)"
    )
    for path in written:
        print(f"wrote {path}")
    return 0


def add_collect_parser(uav_verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    collect = uav_verbs.add_parser(
        "collect", help="fly a policy, record the motion -> DIR/plans.npz (n, 500, 9)"
    )
    collect.add_argument("--minutes", type=float, default=10.0, help="simulated minutes")
    collect.add_argument("--seed", type=int, default=0)
    collect.add_argument("--out", required=True, help="output folder")
    collect.add_argument(
        "--policy",
        choices=POLICIES,
        default="ego",
        help="ego: a planner to random goals in a forest (the paper's way); random: random "
        "exploration in open space",
    )
    collect.add_argument(
        "--forest",
        default="record",
        help=f"forest preset {sorted(FOREST_PRESETS)} (generated with --seed) or a forest "
        ".npz (--policy ego)",
    )
    collect.add_argument(
        "--planner",
        choices=PLANNERS,
        default="ego",
        help="who flies --policy ego: Ego-Planner, or the obstacle-blind straight-line "
        "stand-in (crashes often; for tests)",
    )
    collect.add_argument(
        "--stride", type=int, default=100, help="odometry points between plan starts (0.005 s)"
    )
    collect.add_argument(
        "--record", action="store_true", help="also save a Meshcat replay DIR/collection.html"
    )
    collect.add_argument("--no-plot", action="store_true", help="skip DIR/plans.png")
    collect.add_argument("--quiet", action="store_true", help="no progress bar")
    collect.set_defaults(func=run_uav_collect)
    return collect


def _uav_verb_adders() -> list[VerbAdder]:
    """Every ``uav`` sub-verb, one adder each (imported here, so ``lflh`` starts fast)."""
    from lflh_drake.uav.compare import add_compare_parser
    from lflh_drake.uav.evaluation import add_evaluate_parser
    from lflh_drake.uav.learning_commands import add_planner_parser, add_synthesize_parser

    return [
        add_collect_parser,
        add_evaluate_parser,
        add_synthesize_parser,
        add_planner_parser,
        add_compare_parser,
    ]


def uav_subparsers(uav: argparse.ArgumentParser) -> argparse._SubParsersAction:
    """The sub-verb action of the ``uav`` parser, to which each adder adds its verb."""
    return uav.add_subparsers(dest="uav_verb", required=True, metavar="VERB")


def add_uav_parsers(verbs: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """Add ``lflh uav`` and its sub-verbs to the top-level ``verbs``; returns the
    sub-verb action (more verbs can be added to it)."""
    uav = verbs.add_parser("uav", help="the quadrotor: flight data (collect), Table III (evaluate)")
    uav_verbs = uav_subparsers(uav)
    for add in _uav_verb_adders():
        add(uav_verbs)
    return uav_verbs
