"""The ``lflh worlds`` verbs: ``show`` draws one world, ``generate`` writes a world set.

``generate`` with comma lists of fills and smoothing counts writes ``--n`` worlds for each
pair (see ``generate_world_grid``); the bundled tuning set is ``TUNING_COMMAND``'s output.

Handlers take the parsed arguments and return an exit status. Bad input raises
``WorldFileError``, ``IndexError`` or ``ValueError`` with a one-line message, which
``lflh_drake.cli.main`` prints and turns into exit status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from lflh_drake.worlds.barn import load_world_set, save_world_set


def run_worlds_show(args: argparse.Namespace) -> int:
    """Draw world ``args.index`` of ``args.worlds`` (bundled BARN if None) to a PNG."""
    from lflh_drake.worlds.plotting import save_world_png

    world = load_world_set(args.worlds)[args.index]
    out = args.out if args.out is not None else f"world_{args.index:03d}.png"
    print(f"wrote {save_world_png(world, out)}")
    return 0


def run_worlds_generate(args: argparse.Namespace) -> int:
    """Generate ``args.n`` cellular-automaton worlds per (fill, smoothing) pair and save
    them to ``args.out``."""
    from tqdm import tqdm

    from lflh_drake.worlds.generator import generate_world_grid

    total = args.n * len(args.fill) * len(args.smoothing)
    with tqdm(total=total, desc="generating worlds", unit="world") as progress:
        world_set = generate_world_grid(
            args.n, args.fill, args.smoothing, args.seed, on_world_done=progress.update
        )
    save_world_set(args.out, world_set)
    print(f"wrote {args.out} ({len(world_set)} worlds)")
    return 0


def _comma_list(kind: type) -> Callable[[str], tuple]:
    def parse(text: str) -> tuple:
        try:
            return tuple(kind(item) for item in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a {kind.__name__} or a comma list of them, got {text!r}"
            ) from None

    return parse


def add_worlds_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``worlds show`` and ``worlds generate`` to an argparse ``subparsers`` object."""
    worlds = subparsers.add_parser("worlds", help="BARN worlds: draw one, generate new ones")
    verbs = worlds.add_subparsers(dest="worlds_verb", required=True, metavar="VERB")

    show = verbs.add_parser("show", help="PNG of one world: cylinders, path, start and goal")
    show.add_argument("--index", type=int, required=True, help="world index, 0-based")
    show.add_argument(
        "--worlds",
        default=None,
        help="world set .npz, or 'barn' (the default, 300 BARN worlds) or 'tuning' (96 worlds)",
    )
    show.add_argument("--out", default=None, help="PNG to write (default: world_III.png)")
    show.set_defaults(func=run_worlds_show)

    generate = verbs.add_parser(
        "generate", help="cellular-automaton worlds after Perille et al. 2020 -> .npz"
    )
    generate.add_argument(
        "--n", type=int, required=True, help="number of worlds (per fill and smoothing pair)"
    )
    generate.add_argument(
        "--fill",
        type=_comma_list(float),
        required=True,
        help="initial fill fraction, or a comma list of them (BARN: 0.15,0.20,0.25,0.30)",
    )
    generate.add_argument(
        "--smoothing",
        type=_comma_list(int),
        required=True,
        help="smoothing passes, or a comma list of them (BARN: 2,3,4)",
    )
    generate.add_argument("--seed", type=int, required=True)
    generate.add_argument("--out", required=True, help="world set .npz to write")
    generate.set_defaults(func=run_worlds_generate)
    return worlds
