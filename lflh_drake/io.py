"""Atomic file writes: a reader never sees a half-written artefact.

Everything is written to a temporary file in the destination's folder and moved into
place with ``os.replace``, which is atomic on POSIX and Windows.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; move it onto ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates the file 0600; give it the permissions open() would have.
        os.chmod(tmp_name, 0o666 & ~_current_umask())
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def atomic_write_npz(path: str | os.PathLike, **arrays: Any) -> None:
    """``np.savez_compressed`` to ``path`` atomically (``path`` is used exactly as given)."""
    with atomic_open(path, "wb") as handle:
        np.savez_compressed(handle, **arrays)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_open(path, "w") as handle:
        handle.write(text)


def atomic_write_json(path: str | os.PathLike, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def atomic_savefig(figure: Any, path: str | os.PathLike, **kwargs: Any) -> None:
    """Save a matplotlib figure atomically; the format comes from ``path``'s suffix."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    with atomic_open(path, "wb") as handle:
        figure.savefig(handle, **kwargs)


def atomic_torch_save(path: str | os.PathLike, payload: Any) -> None:
    """``torch.save`` to ``path`` atomically."""
    import torch

    with atomic_open(path, "wb") as handle:
        torch.save(payload, handle)


def load_torch_artefact(
    path: str | os.PathLike, expected_format: str, kind: str, error: type[Exception]
) -> dict:
    """Load a ``torch.save``-d dict whose ``"format"`` is ``expected_format``; anything
    else (no file, not torch, another kind of artefact) raises ``error`` naming the file."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: no such {kind} file")
    try:
        payload = torch.load(path, weights_only=False, map_location="cpu")
    except Exception as exception:  # torch raises many types for a foreign file
        raise error(f"{path}: not a torch file ({exception})") from exception
    if not isinstance(payload, dict) or payload.get("format") != expected_format:
        raise error(f"{path}: not an lflh {kind} (expected format {expected_format})")
    return payload


def replay_meshcat():
    """A Meshcat made for self-contained HTML replays (``StaticHtml``), without Drake's
    "Meshcat listening at http://..." line: that server dies with the process, so the
    address would only mislead; commands print where the HTML went instead."""
    import logging

    from pydrake.geometry import Meshcat

    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        return Meshcat()
    finally:
        logger.setLevel(level)
