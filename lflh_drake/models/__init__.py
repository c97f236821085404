"""Trained models shipped with lflh-drake, addressable by name.

Each model file ``<kind>-<name>.pt`` sits beside its model card ``<kind>-<name>.json``
(:mod:`lflh_drake.models.cards`), which records the command and data that produced it.
``--hallucinator jackal-2.0`` (or ``quadrotor-2.0``) resolves here. The folder is this
package's unless the environment variable ``LFLH_MODELS_DIR`` names another (tests ship
into a temporary one).
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from lflh_drake.io import atomic_open, atomic_write_json
from lflh_drake.models.cards import (
    MODEL_KINDS,
    ModelCardError,
    card_path,
    file_sha256,
    read_model_card,
)

MODELS_DIR_ENV = "LFLH_MODELS_DIR"
_HERE = Path(__file__).resolve().parent
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def models_dir() -> Path:
    """The folder of shipped models: ``$LFLH_MODELS_DIR`` if set, else this package's."""
    override = os.environ.get(MODELS_DIR_ENV)
    return Path(override) if override else _HERE


def shipped_models(kind: str) -> list[str]:
    """Names of the shipped models of ``kind`` (e.g. ``"hallucinator"``)."""
    return sorted(p.stem[len(kind) + 1 :] for p in models_dir().glob(f"{kind}-*.pt"))


def resolve_model(name_or_path: str, kind: str) -> Path:
    """A shipped model's file by name, or ``name_or_path`` itself if it is a file."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = models_dir() / f"{kind}-{name_or_path}.pt"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(
        f"{name_or_path!r} is neither a {kind} file nor a shipped {kind} "
        f"(shipped: {', '.join(shipped_models(kind)) or 'none'})"
    )


def model_provenance(name: str, kind: str) -> dict:
    """The model card of a shipped model (a legacy, hand-typed card as it is)."""
    return read_model_card(models_dir() / f"{kind}-{name}.json")


def _check_loads(path: Path, kind: str) -> None:
    """Raise the loader's own error unless ``path`` is a model of ``kind``."""
    if kind == "planner":
        from lflh_drake.planner.depth_planner import is_depth_planner_file, load_depth_planner
        from lflh_drake.planner.model import load_planner

        # The quadrotor's depth planner or the Jackal's LiDAR planner.
        if is_depth_planner_file(path):
            load_depth_planner(path)
        else:
            load_planner(path)
    else:
        from lflh_drake.hallucination.training import load_hallucinator

        load_hallucinator(path)


def ship_model(
    kind: str,
    source: str | os.PathLike,
    name: str,
    *,
    replace: bool = False,
) -> tuple[Path, Path]:
    """Copy trained weights and their card into the models folder as ``<kind>-<name>``.

    ``source`` is the weights file (``PLANNER.pt``, ``DIR/hallucinator.pt``) or, for a
    hallucinator, its training folder. The card must be a schema card that describes these
    weights (same SHA-256); the weights must load as ``kind``. Both files are written
    atomically, the card last; ``replace`` allows overwriting a shipped model. Returns the
    paths of the shipped weights and card.
    """
    if kind not in MODEL_KINDS:
        raise ModelCardError(f"--kind must be one of {MODEL_KINDS}, got {kind!r}")
    if not _NAME.fullmatch(name):
        raise ModelCardError(f"--name {name!r}: use letters, digits, '.', '_' and '-' only")
    source = Path(source)
    if source.is_dir():
        source = source / "hallucinator.pt"
    if not source.is_file():
        raise FileNotFoundError(f"{source}: no such {kind} file")
    _check_loads(source, kind)
    card = read_model_card(card_path(source))
    if "schema" not in card:
        raise ModelCardError(
            f"{card_path(source)}: a hand-typed card; ship only what a training command wrote"
        )
    if card["kind"] != kind:
        raise ModelCardError(f"{card_path(source)}: the card is a {card['kind']}'s, not a {kind}'s")
    if file_sha256(source) != card["weights"]["sha256"]:
        raise ModelCardError(
            f"{card_path(source)}: describes other weights than {source} (SHA-256 differs)"
        )
    weights_out = models_dir() / f"{kind}-{name}.pt"
    if weights_out.exists() and not replace:
        raise ModelCardError(f"{weights_out}: a {kind} {name!r} is shipped already (--replace)")
    with open(source, "rb") as reader, atomic_open(weights_out, "wb") as writer:
        shutil.copyfileobj(reader, writer)
    card.update(
        name=name,
        weights={"file": weights_out.name, "sha256": card["weights"]["sha256"]},
        shipped_from=str(source),
    )
    atomic_write_json(card_path(weights_out), card)
    return weights_out, card_path(weights_out)
