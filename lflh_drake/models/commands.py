"""``lflh models list`` and ``lflh models ship``."""

from __future__ import annotations

import argparse

from lflh_drake.models import model_provenance, models_dir, ship_model, shipped_models
from lflh_drake.models.cards import MODEL_KINDS, card_command


def _describe(card: dict) -> str:
    if "schema" not in card:
        return "hand-typed card"
    git = card["git"]
    commit = "no git" if git is None else git["commit"][:10] + (" dirty" if git["dirty"] else "")
    held_out = card["loss_curve"]["held_out"]
    return (
        f"{commit}, {card['epochs']} epochs, {card['wall_time_s']:.0f} s, held-out loss "
        f"{held_out['first']['loss']:.4g} -> {held_out['last']['loss']:.4g}"
    )


def _list(args: argparse.Namespace) -> int:
    print(f"shipped models in {models_dir()}")
    for kind in MODEL_KINDS:
        for name in shipped_models(kind):
            card = model_provenance(name, kind)
            print(f"{kind}-{name}  ({_describe(card)})")
            print(f"    {card_command(card)}")
    return 0


def _ship(args: argparse.Namespace) -> int:
    weights, card = ship_model(args.kind, args.source, args.name, replace=args.replace)
    print(f"wrote {weights}")
    print(f"wrote {card}")
    return 0


def add_models_parser(verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = verbs.add_parser("models", help="shipped models and their cards")
    sub = parser.add_subparsers(dest="models_verb", required=True, metavar="VERB")

    listing = sub.add_parser("list", help="the shipped models and the commands that made them")
    listing.set_defaults(func=_list)

    ship = sub.add_parser(
        "ship", help="copy trained weights + card into the models folder as KIND-NAME"
    )
    ship.add_argument("--kind", required=True, choices=MODEL_KINDS)
    ship.add_argument(
        "--from",
        dest="source",
        required=True,
        help="PLANNER.pt, or DIR/hallucinator.pt (or DIR) from lflh hallucinate train",
    )
    ship.add_argument("--name", required=True, help="shipped name, e.g. jackal-2.0")
    ship.add_argument("--replace", action="store_true", help="overwrite a shipped model")
    ship.set_defaults(func=_ship)
    return parser
