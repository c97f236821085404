"""The ``lflh`` command line.

Each verb is a function from parsed arguments to a call into the package; errors a user
can fix (bad files, bad options) end in a one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from lflh_drake.exploration import EXPLORATION_PRESETS
from lflh_drake.realism import PLANTS


class UserError(Exception):
    """An error the user can fix; printed without a traceback."""


def _collect(args: argparse.Namespace) -> int:
    from lflh_drake.datasets import save_plans
    from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
    from lflh_drake.io import atomic_write_json, atomic_write_text
    from lflh_drake.plotting import save_plan_datasets_png

    settings = CollectionSettings(
        max_speed=float(args.max_speed),
        minutes=args.minutes,
        seed=args.seed,
        stride=args.stride,
        plant=args.plant,
    )
    out = Path(args.out)
    meshcat = None
    if args.record:
        from lflh_drake.io import replay_meshcat

        meshcat = replay_meshcat()
    started = time.perf_counter()
    dataset = run_collection(settings, progress=not args.quiet, meshcat=meshcat)
    wall_time = time.perf_counter() - started
    save_plans(out / "plans.npz", dataset)
    atomic_write_json(out / "settings.json", dataset.settings)
    written = [out / "plans.npz", out / "settings.json"]
    if not args.no_plot:
        save_plan_datasets_png(out / "plans.png", [dataset])
        written.append(out / "plans.png")
    if meshcat is not None:
        atomic_write_text(out / "collection.html", meshcat.StaticHtml())
        written.append(out / "collection.html")
    print(
        f"collected {len(dataset)} plans from {args.minutes:g} simulated min at "
        f"{settings.max_speed:g} m/s in {wall_time:.1f} s wall "
        f"({wall_time / args.minutes:.2f} s per simulated minute)"
    )
    for path in written:
        print(f"wrote {path}")
    return 0


def _plans_show(args: argparse.Namespace) -> int:
    from lflh_drake.datasets import load_plans
    from lflh_drake.plotting import save_plan_datasets_png

    datasets = [load_plans(path) for path in args.plans]
    save_plan_datasets_png(args.out, datasets)
    print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lflh", description="Learning from Learned Hallucination on Drake."
    )
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    collect = verbs.add_parser("collect", help="random exploration in open space -> DIR/plans.npz")
    collect.add_argument(
        "--max-speed",
        required=True,
        choices=sorted(EXPLORATION_PRESETS),
        help="exploration preset (the paper's three datasets)",
    )
    collect.add_argument("--minutes", type=float, default=10.0, help="simulated minutes")
    collect.add_argument(
        "--plant",
        default="kinematic",
        choices=list(PLANTS),
        help="the robot the policy drives: the kinematic unicycle (default) or the multibody "
        "Jackal of --realism jackal (skid steering, motor limits)",
    )
    collect.add_argument("--seed", type=int, default=0)
    collect.add_argument(
        "--stride", type=int, default=25, help="odometry points between plan starts (0.02 s)"
    )
    collect.add_argument("--out", required=True, help="output folder")
    collect.add_argument(
        "--record", action="store_true", help="also save a Meshcat replay DIR/collection.html"
    )
    collect.add_argument("--no-plot", action="store_true", help="skip DIR/plans.png")
    collect.add_argument("--quiet", action="store_true", help="no progress bar")
    collect.set_defaults(func=_collect)

    plans = verbs.add_parser("plans", help="inspect plan datasets")
    plans_verbs = plans.add_subparsers(dest="plans_verb", required=True, metavar="VERB")
    show = plans_verbs.add_parser("show", help="PNG of plans and v/omega histograms")
    show.add_argument("--plans", nargs="+", required=True, help="one or more plans.npz")
    show.add_argument("--out", default="plans.png")
    show.set_defaults(func=_plans_show)

    from lflh_drake.evaluation import add_evaluate_parser
    from lflh_drake.forests.commands import add_forests_parsers
    from lflh_drake.hallucination.commands import add_hallucinate_parser
    from lflh_drake.models.commands import add_models_parser
    from lflh_drake.pipeline import add_pipeline_parsers
    from lflh_drake.planner.commands import add_planner_parsers
    from lflh_drake.uav.commands import add_uav_parsers
    from lflh_drake.worlds.commands import add_worlds_parser

    add_evaluate_parser(verbs)
    add_forests_parsers(verbs)
    add_hallucinate_parser(verbs)
    add_models_parser(verbs)
    add_pipeline_parsers(verbs)
    add_planner_parsers(verbs)
    add_uav_parsers(verbs)
    add_worlds_parser(verbs)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from lflh_drake.datasets import PlanFileError
    from lflh_drake.worlds.barn import WorldFileError

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.command = shlex.join(["lflh", *argv])  # recorded in the cards of trained models
    try:
        return args.func(args)
    except (
        UserError,
        PlanFileError,
        WorldFileError,
        FileNotFoundError,
        IndexError,
        ValueError,
    ) as error:
        print(f"lflh {args.verb}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
