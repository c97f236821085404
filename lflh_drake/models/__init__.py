"""Trained models shipped with lflh-drake, addressable by name.

Each model file ``<kind>-<name>.pt`` sits beside ``<kind>-<name>.json``, which records the
command and data that produced it. ``--hallucinator jackal-2.0`` resolves here.
"""

from __future__ import annotations

import json
from pathlib import Path

_HERE = Path(__file__).resolve().parent


def shipped_models(kind: str) -> list[str]:
    """Names of the shipped models of ``kind`` (e.g. ``"hallucinator"``)."""
    return sorted(p.stem[len(kind) + 1 :] for p in _HERE.glob(f"{kind}-*.pt"))


def resolve_model(name_or_path: str, kind: str) -> Path:
    """A shipped model's file by name, or ``name_or_path`` itself if it is a file."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = _HERE / f"{kind}-{name_or_path}.pt"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(
        f"{name_or_path!r} is neither a {kind} file nor a shipped {kind} "
        f"(shipped: {', '.join(shipped_models(kind)) or 'none'})"
    )


def model_provenance(name: str, kind: str) -> dict:
    """The recorded command and data of a shipped model."""
    return json.loads((_HERE / f"{kind}-{name}.json").read_text())
