"""Model cards: the JSON file beside every trained model that says how it was made.

``train_hallucinator`` and ``train_planner`` write ``<weights>.json`` beside the weights
they write (``DIR/hallucinator.json``, ``PLANNER.json``), atomically, when training ends;
a resumed training rewrites it with one more session. ``lflh models ship`` copies weights
and card into the models folder. Schema ``lflh-model-card-v1``, every key always present
(null where a value is unknown, e.g. ``git`` where git or the repository is absent):

=================  ==================================================================
key                meaning
=================  ==================================================================
``schema``         ``"lflh-model-card-v1"``
``name``           the weights file's stem, or the shipped name
``kind``           ``"hallucinator"`` or ``"planner"``
``command``        the command line of the invocation that finished the training
``sessions``       one entry per invocation (a fresh run, then each resume):
                   ``command``, ``epochs`` [first, stop), ``wall_time_s``, ``git``
``git``            ``{"commit", "dirty"}`` of the source tree that finished it, or null
``weights``        ``{"file", "sha256"}`` of the weights written
``data``           ``{role: {"path", "sha256"}}`` of each input data file
``settings``       every training setting (dataclass fields) and model configuration
``upstream``       what the data came from: collection settings, the training set's
                   settings, the hallucinator that rendered it and its card
``loss_curve``     ``{"log", "metric", "epochs", "train", "held_out"}``, each split
                   ``{"first", "last"}``: the log's first and last rows of that split
``epochs``         epochs trained in all
``wall_time_s``    training wall time summed over the sessions (s)
``versions``       python, numpy, torch, drake and lflh-drake versions of the last session
``written_utc``    when the card was written (ISO 8601, UTC)
``shipped_from``   where ``lflh models ship`` copied it from (null before shipping)
=================  ==================================================================

Cards written by hand before this schema existed have no ``schema`` key; they are listed
in :data:`LEGACY_CARDS` until their models are retrained and re-shipped.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shlex
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

from lflh_drake.io import atomic_write_json

CARD_SCHEMA = "lflh-model-card-v1"
MODEL_KINDS = ("hallucinator", "planner")
CARD_KEYS = (
    "schema",
    "name",
    "kind",
    "command",
    "sessions",
    "git",
    "weights",
    "data",
    "settings",
    "upstream",
    "loss_curve",
    "epochs",
    "wall_time_s",
    "versions",
    "written_utc",
    "shipped_from",
)
# Shipped cards typed by hand before cards were written by the training commands, as
# (kind, name). Each must still be such a card (the tests check it), so re-shipping a model
# with ``lflh models ship`` means deleting its entry here; the list is then empty.
LEGACY_CARDS: tuple[tuple[str, str], ...] = (
    ("hallucinator", "jackal-0.4"),
    ("hallucinator", "jackal-1.0"),
    ("planner", "jackal-0.4"),
    ("planner", "jackal-1.0"),
)
# What each legacy card records instead of the schema.
LEGACY_CARD_KEYS = ("name", "kind", "data_command", "train_command")


class ModelCardError(ValueError):
    """A model card that is missing, not JSON, or off the schema."""


def card_path(weights_path: str | os.PathLike) -> Path:
    """The card beside a weights file: ``X.pt`` -> ``X.json``."""
    return Path(weights_path).with_suffix(".json")


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def invocation_command() -> str:
    """The command line of this process: ``lflh ...`` when it is the ``lflh`` entry point
    (``lflh`` or ``python -m lflh_drake.cli``), else ``python`` and its arguments."""
    program = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path("python")
    if program.name == "lflh" or program.parts[-2:] == ("lflh_drake", "cli.py"):
        return shlex.join(["lflh", *sys.argv[1:]])
    return shlex.join(["python", *sys.argv])


def git_state(directory: str | os.PathLike | None = None) -> dict | None:
    """``{"commit", "dirty"}`` of the git checkout holding ``directory`` (default: this
    package's source), or None without git or when the package is not tracked there (an
    install in site-packages inside some other repository)."""
    directory = Path(directory) if directory is not None else Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(directory), *args],
            capture_output=True,
            text=True,
            timeout=30,
            check=True,
        ).stdout

    try:
        git("ls-files", "--error-unmatch", "__init__.py")
        commit = git("rev-parse", "HEAD").strip()
        dirty = bool(git("status", "--porcelain").strip())
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": dirty}


def software_versions() -> dict[str, str | None]:
    """Versions of Python and of the packages that shape a trained model."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for distribution in ("lflh-drake", "numpy", "torch", "drake"):
        try:
            versions[distribution] = metadata.version(distribution)
        except metadata.PackageNotFoundError:
            versions[distribution] = None
    return versions


def new_session(command: str | None, first_epoch: int) -> dict:
    """The record of one training invocation, before it has run."""
    return {
        "command": command if command is not None else invocation_command(),
        "epochs": [first_epoch, first_epoch],
        "wall_time_s": 0.0,
        "git": git_state(),
    }


def data_record(path: str | os.PathLike) -> dict:
    """``{"path", "sha256"}`` of an input file, the path as given."""
    return {"path": str(path), "sha256": file_sha256(path)}


def loss_curve(
    log_file: str, metric: str, train_rows: list[dict], held_out_rows: list[dict]
) -> dict:
    """The ``loss_curve`` entry from a log's rows of each split, in epoch order."""
    if not train_rows or not held_out_rows:
        raise ModelCardError(f"{log_file}: the log holds no epoch of both splits")
    return {
        "log": log_file,
        "metric": metric,
        "epochs": len(held_out_rows),
        "train": {"first": train_rows[0], "last": train_rows[-1]},
        "held_out": {"first": held_out_rows[0], "last": held_out_rows[-1]},
    }


def write_model_card(
    weights_path: str | os.PathLike,
    kind: str,
    *,
    sessions: list[dict],
    data: dict[str, dict],
    settings: dict,
    upstream: dict,
    loss: dict,
) -> Path:
    """Write the card of ``weights_path`` (schema above) atomically; returns its path.

    ``sessions`` are the training invocations in order, the last one the current.
    """
    if kind not in MODEL_KINDS:
        raise ModelCardError(f"kind must be one of {MODEL_KINDS}, got {kind!r}")
    if not sessions:
        raise ModelCardError("a model card needs at least one training session")
    weights_path = Path(weights_path)
    card = {
        "schema": CARD_SCHEMA,
        "name": weights_path.stem,
        "kind": kind,
        "command": sessions[-1]["command"],
        "sessions": sessions,
        "git": sessions[-1]["git"],
        "weights": {"file": weights_path.name, "sha256": file_sha256(weights_path)},
        "data": data,
        "settings": settings,
        "upstream": upstream,
        "loss_curve": loss,
        "epochs": sessions[-1]["epochs"][1],
        "wall_time_s": sum(s["wall_time_s"] for s in sessions),
        "versions": software_versions(),
        "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "shipped_from": None,
    }
    path = card_path(weights_path)
    atomic_write_json(path, card)
    return path


def validate_model_card(card: Any, source: str) -> dict:
    """Check a card against the schema (or, for a card without ``schema``, the legacy keys);
    returns it. Errors name ``source`` and the key."""
    if not isinstance(card, dict):
        raise ModelCardError(f"{source}: a model card is a JSON object")
    if "schema" not in card:
        missing = [k for k in LEGACY_CARD_KEYS if k not in card]
        if missing:
            raise ModelCardError(f"{source}: legacy model card misses key(s) {missing}")
        return card
    if card["schema"] != CARD_SCHEMA:
        raise ModelCardError(f"{source}: schema {card['schema']!r}, expected {CARD_SCHEMA!r}")
    missing = [k for k in CARD_KEYS if k not in card]
    if missing:
        raise ModelCardError(f"{source}: missing key(s) {missing}")
    if card["kind"] not in MODEL_KINDS:
        raise ModelCardError(f"{source}: key 'kind' is {card['kind']!r}, expected {MODEL_KINDS}")
    if not isinstance(card["command"], str) or not card["command"]:
        raise ModelCardError(f"{source}: key 'command' must name the command that trained it")
    for key in ("weights", *(f"data.{role}" for role in card["data"])):
        record = card["weights"] if key == "weights" else card["data"][key[5:]]
        sha = record.get("sha256") if isinstance(record, dict) else None
        if not (isinstance(sha, str) and len(sha) == 64):
            raise ModelCardError(f"{source}: key '{key}' needs a 64-digit 'sha256'")
    return card


def read_model_card(path: str | os.PathLike) -> dict:
    """Read and validate a card; a legacy (hand-typed) card is returned as it is."""
    path = Path(path)
    if not path.is_file():
        raise ModelCardError(f"{path}: no model card (expected the JSON beside the weights)")
    try:
        card = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ModelCardError(f"{path}: not a JSON model card ({error})") from error
    return validate_model_card(card, str(path))


def card_command(card: dict) -> str:
    """The command that trained the model (a legacy card's ``train_command``)."""
    return card["command"] if "schema" in card else card["train_command"]


def upstream_card(weights_path: str | os.PathLike, sha256: str | None) -> dict | None:
    """What the card beside an upstream model's weights says, for a downstream card:
    ``{"card", "name", "command", "weights_sha256", "matches"}``; ``matches`` tells whether
    the card describes the weights with ``sha256`` (None for a legacy card, which records no
    hash). None if there is no readable card."""
    path = card_path(weights_path)
    try:
        card = read_model_card(path)
    except ModelCardError:
        return None
    recorded = card["weights"]["sha256"] if "schema" in card else None
    return {
        "card": str(path),
        "name": card["name"],
        "command": card_command(card),
        "weights_sha256": recorded,
        "matches": None if recorded is None or sha256 is None else recorded == sha256,
    }
