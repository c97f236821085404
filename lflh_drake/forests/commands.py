"""The ``lflh forests`` verbs: ``generate`` writes a forest file, ``show`` draws one.

Handlers take the parsed arguments and return an exit status. Bad input raises
``ForestFileError`` or ``ValueError`` with a one-line message, which
``lflh_drake.cli.main`` prints and turns into exit status 2.
"""

from __future__ import annotations

import argparse
import time

from lflh_drake.forests.forest import Forest, save_forest
from lflh_drake.forests.generator import FOREST_PRESETS, generate_forest, resolve_forest


def _describe(forest: Forest) -> str:
    x_min, x_max, y_min, y_max, z_max = forest.bounds
    return (
        f"preset {forest.preset}, seed {forest.seed}: {len(forest.pillars)} pillars, "
        f"{len(forest.rings)} rings in {x_max - x_min:g} x {y_max - y_min:g} x {z_max:g} m"
    )


def run_forests_generate(args: argparse.Namespace) -> int:
    """Generate the preset forest ``args.preset`` with ``args.seed`` into ``args.out``."""
    started = time.perf_counter()
    forest = generate_forest(args.preset, args.seed)
    elapsed = time.perf_counter() - started
    save_forest(args.out, forest)
    print(f"wrote {args.out} ({_describe(forest)}; generated in {elapsed * 1e3:.0f} ms)")
    return 0


def run_forests_show(args: argparse.Namespace) -> int:
    """Draw ``args.forest`` (a preset or a file) to a PNG, and to Meshcat HTML on request."""
    from lflh_drake.forests.plotting import save_forest_html, save_forest_png

    forest = resolve_forest(args.forest, args.seed)
    print(f"wrote {save_forest_png(forest, args.out)} ({_describe(forest)})")
    if args.html is not None:
        print(f"wrote {save_forest_html(forest, args.html)}")
    return 0


def add_forests_parsers(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``forests generate`` and ``forests show`` to an argparse ``subparsers`` object."""
    forests = verbs.add_parser("forests", help="quadrotor random forests: generate, draw")
    forest_verbs = forests.add_subparsers(dest="forests_verb", required=True, metavar="VERB")

    generate = forest_verbs.add_parser(
        "generate", help="a random forest after Ego-Planner's map generator -> .npz"
    )
    generate.add_argument("--preset", required=True, choices=sorted(FOREST_PRESETS))
    generate.add_argument("--seed", type=int, default=0)
    generate.add_argument("--out", required=True, help="forest .npz to write")
    generate.set_defaults(func=run_forests_generate)

    show = forest_verbs.add_parser("show", help="top-view PNG (and Meshcat HTML) of a forest")
    show.add_argument(
        "--forest",
        required=True,
        help=f"forest .npz, or a preset {sorted(FOREST_PRESETS)} generated with --seed",
    )
    show.add_argument("--seed", type=int, default=0, help="seed when --forest is a preset")
    show.add_argument("--out", default="forest.png", help="PNG to write")
    show.add_argument("--html", default=None, help="also write a Meshcat scene to this HTML")
    show.set_defaults(func=run_forests_show)
    return forests
