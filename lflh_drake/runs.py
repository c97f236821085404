"""Machinery shared by the closed-loop evaluations (``lflh evaluate``, ``lflh uav evaluate``).

An evaluation runs many independent tasks (episodes, trials) and keeps its results in a
folder that a killed run can resume from:

- :class:`RowSchema` types the columns of a results table (ints, bools, floats, text)
  and names the columns that identify a row;
- :class:`AppendingCsvWriter` appends one row per ``write`` + ``fsync``, so a killed
  process leaves whole lines, and refuses a file of other columns;
- :func:`read_rows` reads such a file back, typed, skipping a torn last line;
  :func:`latest_rows` keeps the last row of each key;
- :func:`run_tasks` runs the tasks in this process or in ``spawn`` worker processes and
  hands each result over as it finishes; a worker that dies becomes a failure result;
- :func:`check_out_dir` keeps one folder to one set of settings.

Workers use the ``spawn`` start method (Drake contexts do not pickle and forked Drake
processes can hang) and run torch and BLAS with one thread.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import io
import json
import math
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

Task = TypeVar("Task")
Result = TypeVar("Result")


class RunFolderError(ValueError):
    """A results file or output folder that this evaluation cannot use (one line)."""


# --------------------------------------------------------------------------- rows


@dataclass(frozen=True)
class RowSchema:
    """The columns of a results table and how each is typed.

    Columns in ``int_columns`` read as int (None when empty), ``bool_columns`` as bool
    (written 1 / 0; None when empty), ``float_columns`` as float (NaN when empty); the
    others stay text. A row parses only if every ``key`` column is set and, unless its
    ``error_column`` is non-empty, every ``required_unless_error`` column too.
    """

    columns: tuple[str, ...]
    key: tuple[str, ...]
    int_columns: frozenset[str] = field(default_factory=frozenset)
    bool_columns: frozenset[str] = field(default_factory=frozenset)
    float_columns: frozenset[str] = field(default_factory=frozenset)
    required_unless_error: tuple[str, ...] = ()
    error_column: str | None = "error"

    def __post_init__(self) -> None:
        for name in ("int_columns", "bool_columns", "float_columns"):
            object.__setattr__(self, name, frozenset(getattr(self, name)))
        named = (
            set(self.key)
            | self.int_columns
            | self.bool_columns
            | self.float_columns
            | set(self.required_unless_error)
            | ({self.error_column} if self.error_column else set())
        )
        unknown = sorted(named - set(self.columns))
        if unknown:
            raise ValueError(f"RowSchema names columns it does not have: {unknown}")

    def format_row(self, row: dict) -> str:
        """One CSV line (with newline) of ``row`` in column order; missing values empty."""
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(
            [_format_value(row.get(column)) for column in self.columns]
        )
        return buffer.getvalue()

    def parse_row(self, raw: dict) -> dict | None:
        """Typed row, or None if it is malformed (missing or unparsable fields)."""
        if None in raw or any(value is None for value in raw.values()):
            return None  # too many or too few fields
        row: dict = {}
        try:
            for column, value in raw.items():
                if column in self.int_columns:
                    row[column] = int(value) if value != "" else None
                elif column in self.bool_columns:
                    row[column] = None if value == "" else bool(int(value))
                elif column in self.float_columns:
                    row[column] = float(value) if value != "" else math.nan
                else:
                    row[column] = value
        except ValueError:
            return None
        if any(row.get(column) is None for column in self.key):
            return None
        errored = bool(self.error_column and row.get(self.error_column))
        if not errored and any(row.get(c) is None for c in self.required_unless_error):
            return None
        return row

    def row_key(self, row: dict) -> tuple:
        return tuple(row[column] for column in self.key)


def _format_value(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, float | np.floating):
        return repr(float(value))  # numpy scalars print as np.float64(...) otherwise
    if isinstance(value, np.integer):
        return str(int(value))
    return " ".join(str(value).split())  # one line, no stray whitespace


class AppendingCsvWriter:
    """Appends rows of ``schema`` to a CSV file, each with one ``write`` then ``fsync``.

    A line is written by a single system call on an append-mode descriptor, so a killed
    process leaves whole lines; a torn last line (power loss) is terminated before the
    next append and ignored by :func:`read_rows`. A non-empty file must have the
    schema's header, else ``error`` (a ValueError subclass) is raised.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        schema: RowSchema,
        error: type[ValueError] = RunFolderError,
    ) -> None:
        self.path = Path(path)
        self.schema = schema
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            _check_header(self.path, schema.columns, error)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        if new:
            self._write(",".join(schema.columns) + "\n")
        elif not _ends_with_newline(self.path):
            self._write("\n")

    def _write(self, text: str) -> None:
        data = text.encode()
        written = os.write(self._fd, data)
        if written != len(data):  # pragma: no cover - regular files write fully
            raise OSError(f"{self.path}: short write")
        os.fsync(self._fd)

    def append(self, row: dict) -> None:
        self._write(self.schema.format_row(row))

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> AppendingCsvWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_header(path: Path, columns: tuple[str, ...], error: type[ValueError]) -> None:
    with open(path, newline="") as handle:
        header = next(csv.reader(handle), [])
    if tuple(header) != columns:
        missing = [c for c in columns if c not in header]
        raise error(
            f"{path}: its columns are not those this version writes (missing: "
            f"{', '.join(missing[:4]) or 'none'}{' ...' if len(missing) > 4 else ''}); "
            "use another --out"
        )


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as handle:
        handle.seek(-1, os.SEEK_END)
        return handle.read(1) == b"\n"


def read_rows(path: str | os.PathLike, schema: RowSchema) -> list[dict]:
    """The rows of a CSV file of ``schema``, typed; malformed lines (a torn last line)
    are skipped. Rows keep file order; see :func:`latest_rows` for one row per key."""
    text = Path(path).read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # drop a torn last line
    rows = []
    for raw in csv.DictReader(io.StringIO(text)):
        row = schema.parse_row(raw)
        if row is not None:
            rows.append(row)
    return rows


def latest_rows(rows: Iterable[dict], key: Sequence[str]) -> dict[tuple, dict]:
    """The last row of each ``key`` (a tuple of column values), in order of first
    appearance."""
    latest: dict[tuple, dict] = {}
    for row in rows:
        latest[tuple(row[column] for column in key)] = row
    return latest


# --------------------------------------------------------------------------- folder


def check_out_dir(
    out_dir: Path,
    settings: dict,
    identity_keys: Sequence[str],
    error: type[ValueError] = RunFolderError,
) -> None:
    """Write ``out_dir/settings.json``; refuse a folder whose settings differ.

    Settings under ``identity_keys`` must equal those already recorded there (a resumed
    evaluation may add runs, not change what they mean); the others are updated.
    """
    from lflh_drake.io import atomic_write_json

    settings = json.loads(json.dumps(settings))  # as read back: tuples become lists
    path = out_dir / "settings.json"
    if path.is_file():
        try:
            previous = json.loads(path.read_text())
        except ValueError as exception:
            raise error(f"{path}: not a readable settings file ({exception})") from exception
        differing = {
            key: (previous.get(key), settings.get(key))
            for key in identity_keys
            if previous.get(key) != settings.get(key)
        }
        if differing:
            details = ", ".join(
                f"{k}: {old!r} there, {new!r} now" for k, (old, new) in differing.items()
            )
            raise error(f"{out_dir} holds results of other settings ({details}); use another --out")
        settings = {**previous, **settings}
    atomic_write_json(path, settings)


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def qualified_name(function: Callable) -> str:
    """``module.qualname`` of a callable (how a custom factory is recorded in settings)."""
    return f"{getattr(function, '__module__', '?')}.{getattr(function, '__qualname__', function)}"


# --------------------------------------------------------------------------- workers


def init_worker() -> None:
    """Worker start: one thread for torch / BLAS (set before torch is imported)."""
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"


def limit_torch_threads() -> None:
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


@contextlib.contextmanager
def torch_single_thread() -> Iterator[None]:
    """One torch thread while runs go in this process, restored after.

    Batch-1 planner queries are ~50x slower with two threads than with one (thread
    start-up per call; 4.5 ms against 0.09 ms for the 722-256-256-2 MLP here).
    """
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _run_in_worker(run_task: Callable[[Task], Result], task: Task) -> Result:
    limit_torch_threads()
    result = run_task(task)
    limit_torch_threads()
    return result


def run_tasks(
    tasks: Sequence[Task],
    run_task: Callable[[Task], Result],
    failed: Callable[[Task, str], Result],
    workers: int,
    on_result: Callable[[Result], None],
) -> None:
    """Run every task and call ``on_result`` with each result as it finishes.

    ``run_task`` must turn its own exceptions into a result (a run that raised is a row,
    never lost); ``failed(task, message)`` makes the result of a task whose worker died.
    With ``workers == 1`` the tasks run here in order, with one torch thread; otherwise
    in ``min(workers, len(tasks))`` spawned processes, and ``run_task`` and the tasks
    must pickle (module-level functions, plain data).
    """
    if not tasks:
        return
    if workers == 1:
        with torch_single_thread():
            for task in tasks:
                on_result(run_task(task))
        return
    context = multiprocessing.get_context("spawn")
    executor = concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)), mp_context=context, initializer=init_worker
    )
    try:
        futures = {executor.submit(_run_in_worker, run_task, task): task for task in tasks}
        for future in concurrent.futures.as_completed(futures):
            task = futures[future]
            try:
                result = future.result()
            except Exception as error:  # noqa: BLE001 - e.g. a worker process died
                result = failed(task, f"{type(error).__name__}: {error}")
            on_result(result)
    except BaseException:
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)
