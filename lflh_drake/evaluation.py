"""Closed-loop BARN evaluation: ``lflh evaluate`` and :func:`evaluate`.

Runs a local planner (``dwa`` or ``lflh``) on a selection of worlds, ``trials`` times each,
under the ``challenge`` or ``paper`` protocol (see
:mod:`lflh_drake.diagrams.closed_loop_ugv`), in parallel worker processes, and writes:

``DIR/results.csv``
    one row per run, appended (flushed and fsynced) as runs finish; columns
    :data:`RESULT_COLUMNS`. A run whose simulation raised is a row with its ``error``
    message and empty outcome columns.
``DIR/summary.json``
    written atomically at the end: :func:`lflh_drake.metrics.summarize_runs` of the
    requested runs, plus the settings, counts and wall time.
``DIR/settings.json``
    the evaluation's settings, written when it starts; a later run into the same DIR
    must agree on them (other indices or more trials are fine).
``DIR/replays/world_WWW_trial_T.html``
    with ``--record``: a self-contained Meshcat replay of every run.

``--realism`` picks the simulated robot (:mod:`lflh_drake.realism`): ``ideal`` (the
kinematic plant, zero latency; the default) or ``jackal`` (the multibody Jackal, the
LiDAR at 50 Hz, a 0.1 +- 0.01 s sensor-to-wheel delay, planners on the robot's drifting
odometry, per-trial friction and odometry scale errors); ``--latency``,
``--latency-jitter`` and ``--friction`` adjust ``jackal``. It is recorded in
``settings.json`` and is part of the resume identity (a folder written before the flag
existed counts as ``ideal``).

Re-running with the same ``--out`` skips the runs that already have a row without error
(the latest row of a (world, trial) counts), so an interrupted evaluation loses at most
its in-flight runs; runs that ended in an error are retried.

Workers use the ``spawn`` start method (Drake contexts do not pickle and forked Drake
processes can hang), build every diagram inside the worker, and run torch with one
thread. ``--workers 1`` runs in this process.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from lflh_drake import runs as shared
from lflh_drake.planner.safety import BRANCH_SHARE_COLUMNS, DEPLOYMENT_PRESETS
from lflh_drake.robots import FOOTPRINTS
from lflh_drake.worlds.barn import BUNDLED_WORLD_SETS, WorldSet, load_world_set

RESULT_COLUMNS = (
    "world",
    "trial",
    "success",
    "collision",
    "timeout",
    "time_s",
    "score",
    "reason",
    "optimal_time",
    "path_length_m",
    "sim_time_s",
    "wall_s",
    "planning_steps",
    "clock_start_s",
    "goal_distance_m",
    "min_clearance_m",
    "seed",
    "protocol",
    "deployment",
    "footprint",
    "error",
    *BRANCH_SHARE_COLUMNS,
)
_INT_COLUMNS = ("world", "trial", "planning_steps", "seed")
_BOOL_COLUMNS = ("success", "collision", "timeout")
_FLOAT_COLUMNS = (
    "time_s",
    "score",
    "optimal_time",
    "path_length_m",
    "sim_time_s",
    "wall_s",
    "clock_start_s",
    "goal_distance_m",
    "min_clearance_m",
    *BRANCH_SHARE_COLUMNS,
)
# Settings that must match between runs written into one folder.
_IDENTITY_KEYS = (
    "planner",
    "weights",
    "dwa_config",
    "protocol",
    "time_limit",
    "goal_tolerance",
    "worlds",
    "lidar_noise_std",
    "global_planner",
    "deployment",
    "deployment_config",
    "weights_sha256",
    "footprint",
    "realism",
    "realism_config",
)
# Identity keys a folder written before realism existed lacks; it ran ``ideal``.
_REALISM_KEYS = ("realism", "realism_config")
PLANNER_CHOICES = ("lflh", "dwa")
DWA_CONFIG_CHOICES = ("barn", "fast")


class EvaluationError(ValueError):
    """Bad evaluation input (worlds, indices, planner, output folder): a one-line message."""


# --------------------------------------------------------------------------- indices


def parse_indices(text: str | None, count: int, source: str = "the world set") -> list[int]:
    """World indices from ``"3"``, ``"0:50"``, ``"0:300:6"`` or a comma list of those.

    ``None`` selects all ``count`` worlds. Every index (and every explicit slice bound)
    must lie inside the set; duplicates are dropped, first occurrence kept.
    """
    if text is None:
        return list(range(count))
    indices: list[int] = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise EvaluationError(f"--indices {text!r}: empty item")
        try:
            parts = [int(p) if p.strip() else None for p in item.split(":")]
        except ValueError:
            raise EvaluationError(
                f"--indices {text!r}: {item!r} is not an index or a slice START:STOP[:STEP]"
            ) from None
        if len(parts) == 1:
            (index,) = parts
            if index is None or not 0 <= index < count:
                raise EvaluationError(
                    f"--indices: world index {item} is out of range: {source} has {count} "
                    f"worlds, valid indices 0..{count - 1}"
                )
            indices.append(index)
            continue
        if len(parts) > 3:
            raise EvaluationError(f"--indices {text!r}: {item!r} has more than two ':'")
        start, stop, *rest = parts
        step = rest[0] if rest else None
        if step == 0:
            raise EvaluationError(f"--indices {text!r}: slice step cannot be 0")
        for bound in (start, stop):
            if bound is not None and not 0 <= bound <= count:
                raise EvaluationError(
                    f"--indices: slice {item} reaches outside {source}, which has {count} "
                    f"worlds (START and STOP in 0..{count}; STOP is exclusive)"
                )
        indices.extend(range(count)[slice(start, stop, step)])
    unique = list(dict.fromkeys(indices))
    if not unique:
        raise EvaluationError(f"--indices {text!r} selects no worlds")
    return unique


# --------------------------------------------------------------------------- results.csv


RESULTS_SCHEMA = shared.RowSchema(
    columns=RESULT_COLUMNS,
    key=("world", "trial"),
    int_columns=frozenset(_INT_COLUMNS),
    bool_columns=frozenset(_BOOL_COLUMNS),
    float_columns=frozenset(_FLOAT_COLUMNS),
    required_unless_error=("success",),
)


def format_result_row(row: dict) -> str:
    """One CSV line (with newline) of ``row`` in :data:`RESULT_COLUMNS` order."""
    return RESULTS_SCHEMA.format_row(row)


class ResultsWriter(shared.AppendingCsvWriter):
    """Appends rows to ``results.csv``, each with one ``write`` then ``fsync``.

    A line is written by a single system call on an append-mode descriptor, so a killed
    process leaves whole lines; a torn last line (power loss) is terminated before the
    next append and ignored by :func:`read_results`.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        super().__init__(path, RESULTS_SCHEMA, EvaluationError)


def read_results(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``results.csv``, typed (bools, ints, floats; NaN for empty floats).

    Malformed lines (a torn last line) are skipped. Rows keep file order; see
    :func:`latest_rows` for one row per (world, trial).
    """
    return shared.read_rows(path, RESULTS_SCHEMA)


def latest_rows(rows: Iterable[dict]) -> dict[tuple[int, int], dict]:
    """The last row of each (world, trial), in order of first appearance."""
    return shared.latest_rows(rows, RESULTS_SCHEMA.key)


# --------------------------------------------------------------------------- workers


@dataclass(frozen=True)
class _Task:
    settings: object  # EpisodeSettings (imported lazily)
    worlds: str | None  # path, or None for the bundled BARN worlds
    record_html: str | None
    planner_factory: Callable | None
    global_planner_factory: Callable | None


_WORLD_SETS: dict[str | None, WorldSet] = {}


def _world_set(source: str | None) -> WorldSet:
    if source not in _WORLD_SETS:
        _WORLD_SETS[source] = load_world_set(source)
    return _WORLD_SETS[source]


def _run_task(task: _Task) -> dict:
    """One run as a results row; any exception becomes the row's ``error``."""
    from lflh_drake.diagrams.closed_loop_ugv import run_episode

    started = time.perf_counter()
    settings = task.settings
    try:
        result = run_episode(
            settings,
            _world_set(task.worlds),
            record_html=task.record_html,
            planner_factory=task.planner_factory,
            global_planner_factory=task.global_planner_factory,
        )
        row = {**result.to_row(), **_setting_columns(settings), "error": ""}
        return row
    except Exception as error:  # noqa: BLE001 - the row records it; the evaluation goes on
        return _error_row(settings, f"{type(error).__name__}: {error}", started)


def _setting_columns(settings) -> dict:
    return {
        "deployment": settings.deployment if settings.planner == "lflh" else "",
        "footprint": settings.footprint,
    }


def _error_row(settings, message: str, started: float) -> dict:
    return {
        "world": settings.world_index,
        "trial": settings.trial,
        "protocol": settings.protocol,
        "seed": settings.effective_seed,
        "wall_s": time.perf_counter() - started,
        **_setting_columns(settings),
        "error": message or "error",
    }


# --------------------------------------------------------------------------- evaluate


def _check_planner(
    planner: str, weights: str | None, dwa_config: str, planner_factory: Callable | None
) -> None:
    """Build the planner once here, so a bad kind, preset or weights file fails early."""
    from lflh_drake.diagrams.closed_loop_ugv import make_local_planner

    if planner_factory is not None:
        return
    if planner not in PLANNER_CHOICES:
        raise EvaluationError(f"unknown planner {planner!r}; expected one of {PLANNER_CHOICES}")
    if weights is not None and planner != "lflh":
        raise EvaluationError("--weights applies to --planner lflh only")
    try:
        make_local_planner(planner, weights, dwa_config)
    except Exception as error:  # noqa: BLE001 - shown to the user as one line
        what = f"planner weights {weights!r}" if planner == "lflh" else f"{planner} planner"
        message = " ".join(str(error).split())
        if not isinstance(error, ValueError | FileNotFoundError):
            message = f"{type(error).__name__}: {message}"
        raise EvaluationError(f"{what}: {message}") from error


def evaluate(
    planner: str = "dwa",
    worlds: str | os.PathLike | None = "barn",
    indices: str | Sequence[int] | None = None,
    trials: int = 1,
    protocol: str = "challenge",
    workers: int = 1,
    out_dir: str | os.PathLike = "out/evaluation",
    *,
    weights: str | None = None,
    dwa_config: str = "fast",
    deployment: str = "full",
    deployment_config: str | os.PathLike | Mapping | None = None,
    footprint: str = "barn",
    time_limit: float | None = None,
    goal_tolerance: float | None = None,
    lidar_noise_std: float | None = None,
    realism: str = "ideal",
    realism_config: Mapping | None = None,
    record: bool = False,
    progress: bool = True,
    progress_label: str = "evaluate",
    planner_factory: Callable | None = None,
    global_planner_factory: Callable | None = None,
) -> dict:
    """Evaluate a planner on BARN worlds; write ``out_dir``'s files; return the summary.

    Args:
        planner: ``"dwa"`` or ``"lflh"`` (ignored when ``planner_factory`` is given).
        worlds: ``"barn"`` or None for the bundled 300 worlds, or a world-set ``.npz``.
        indices: a SLICE string (see :func:`parse_indices`), a list of indices, or None
            for every world.
        trials: runs per world (trial ``k`` seeds the LiDAR noise; see
            :func:`~lflh_drake.diagrams.closed_loop_ugv.episode_seed`).
        protocol: ``"challenge"`` (100 s) or ``"paper"`` (50 s).
        workers: worker processes (``spawn``); 1 runs in this process.
        weights, dwa_config: the planner's weights (LfLH; None: the realism's shipped
            planner, ``REALISM_LFLH_WEIGHTS``) or preset (DWA).
        deployment: how the LfLH planner is deployed: ``"network"``, ``"authors"`` or
            ``"full"`` (:data:`~lflh_drake.planner.safety.DEPLOYMENT_PRESETS`).
        deployment_config: ``SafetyConfig`` field overrides of the preset: a ``.json`` /
            ``.toml`` file or a mapping; recorded in the folder's settings.
        footprint: the collision monitor's box, ``"barn"`` (0.458 x 0.416 m, BARN's
            Gazebo model) or ``"outer"`` (0.508 x 0.430 m, with fenders).
        time_limit, goal_tolerance: override the protocol's.
        realism: ``"ideal"`` or ``"jackal"`` (:data:`~lflh_drake.realism.REALISM_PRESETS`).
        realism_config: overrides of the realism preset, keys of
            :data:`~lflh_drake.realism.REALISM_OVERRIDES` (``delay``, ``jitter`` (s),
            ``lidar_rate_hz``, ``ground_friction``, ...); recorded in the settings.
        record: write a Meshcat replay of every run under ``out_dir/replays``.
        progress_label: the progress bar's name (``lflh compare`` names the method).
        planner_factory, global_planner_factory: custom planners, as picklable
            module-level callables (``() -> System`` and ``(goal_xy) -> System``).

    Raises:
        EvaluationError (a ValueError) / WorldFileError for bad input, before any run.
    """
    from lflh_drake.diagrams.closed_loop_ugv import (
        DEFAULT_LFLH_WEIGHTS,
        LIDAR_NOISE_STD,
        REALISM_LFLH_WEIGHTS,
        EpisodeSettings,
    )
    from lflh_drake.io import atomic_write_json
    from lflh_drake.metrics import summarize_runs

    started = time.perf_counter()
    if trials < 1:
        raise EvaluationError(f"--trials must be >= 1, got {trials}")
    if workers < 1:
        raise EvaluationError(f"--workers must be >= 1, got {workers}")
    if worlds is None or str(worlds) == "barn":
        source = None
    elif str(worlds) in BUNDLED_WORLD_SETS:
        source = str(worlds)
    else:
        source = str(Path(worlds).resolve())
    _WORLD_SETS.clear()  # read the file afresh: it may have changed since a previous call
    world_set = _world_set(source)
    if indices is None or isinstance(indices, str):
        selected = parse_indices(indices, len(world_set), world_set.source)
    else:
        selected = parse_indices(
            ",".join(str(int(i)) for i in indices), len(world_set), world_set.source
        )
    if lidar_noise_std is None:
        lidar_noise_std = LIDAR_NOISE_STD
    if planner_factory is None and planner == "lflh":
        # an unknown realism is reported by EpisodeSettings below
        weights = weights or REALISM_LFLH_WEIGHTS.get(realism, DEFAULT_LFLH_WEIGHTS)
    is_lflh = planner_factory is None and planner == "lflh"
    overrides = _deployment_overrides(deployment, deployment_config) if is_lflh else {}
    if footprint not in FOOTPRINTS:
        raise EvaluationError(f"--footprint {footprint!r}: expected one of {list(FOOTPRINTS)}")
    realism_overrides = {k: float(v) for k, v in dict(realism_config or {}).items()}
    # Validates protocol, time limit, tolerance, realism and latency.
    try:
        template = EpisodeSettings(
            protocol=protocol,
            time_limit=time_limit,
            goal_tolerance=goal_tolerance,
            planner=planner,
            weights=weights,
            dwa_config=dwa_config,
            deployment=deployment,
            deployment_overrides=tuple(sorted(overrides.items())),
            footprint=footprint,
            lidar_noise_std=lidar_noise_std,
            realism=realism,
            realism_overrides=tuple(sorted(realism_overrides.items())),
        )
    except ValueError as error:
        raise EvaluationError(str(error)) from None
    _check_planner(planner, weights, dwa_config, planner_factory)

    out_dir = Path(out_dir)
    settings = {
        "planner": planner if planner_factory is None else shared.qualified_name(planner_factory),
        "weights": weights,
        "dwa_config": dwa_config if planner == "dwa" or planner_factory is not None else None,
        "protocol": protocol,
        "time_limit": template.effective_time_limit,
        "goal_tolerance": goal_tolerance,
        "worlds": "barn" if source is None else source,
        "lidar_noise_std": lidar_noise_std,
        "global_planner": (
            "default"
            if global_planner_factory is None
            else shared.qualified_name(global_planner_factory)
        ),
        "deployment": deployment if is_lflh else None,
        "deployment_config": overrides if is_lflh else None,
        "deployment_resolved": template.deployment_config.to_dict() if is_lflh else None,
        "weights_sha256": _weights_sha256(weights) if is_lflh else None,
        "footprint": footprint,
        "realism": realism,
        "realism_config": realism_overrides,
        "realism_resolved": template.realism_config.to_dict(),
    }
    shared.check_out_dir(out_dir, settings, _identity_keys(out_dir, realism), EvaluationError)
    results_path = out_dir / "results.csv"
    existing = latest_rows(read_results(results_path)) if results_path.is_file() else {}
    runs = [(world, trial) for world in selected for trial in range(trials)]
    done = {key for key, row in existing.items() if not row.get("error")}
    pending = [key for key in runs if key not in done]

    replays = out_dir / "replays"
    tasks = [
        _Task(
            settings=_replace_settings(template, world, trial),
            worlds=source,
            record_html=str(replays / f"world_{world:03d}_trial_{trial}.html") if record else None,
            planner_factory=planner_factory,
            global_planner_factory=global_planner_factory,
        )
        for world, trial in pending
    ]
    new_rows = _run_tasks(
        tasks,
        results_path,
        workers,
        progress,
        len(runs),
        len(runs) - len(pending),
        progress_label,
    )

    rows = latest_rows(read_results(results_path)) if results_path.is_file() else {}
    rows.update({(row["world"], row["trial"]): row for row in new_rows})
    requested = [rows[key] for key in runs if key in rows]
    summary = summarize_runs(requested)
    summary.update(
        {
            "requested_runs": len(runs),
            "skipped_done_runs": len(runs) - len(pending),
            "new_runs": len(new_rows),
            "indices": selected,
            "trials": trials,
            "settings": settings,
            "results_csv": str(results_path),
            "wall_s": time.perf_counter() - started,
        }
    )
    atomic_write_json(out_dir / "summary.json", shared.json_safe(summary))
    return summary


def _identity_keys(out_dir: Path, realism: str) -> tuple[str, ...]:
    """The resume identity; a folder from before ``--realism`` resumes as ``ideal``."""
    import json

    path = out_dir / "settings.json"
    if realism == "ideal" and path.is_file():
        try:
            previous = json.loads(path.read_text())
        except ValueError:
            return _IDENTITY_KEYS  # check_out_dir names the unreadable file
        if "realism" not in previous:
            return tuple(key for key in _IDENTITY_KEYS if key not in _REALISM_KEYS)
    return _IDENTITY_KEYS


def _deployment_overrides(deployment: str, config: str | os.PathLike | Mapping | None) -> dict:
    """The checked ``SafetyConfig`` overrides of ``--deployment-config`` (a file or a
    mapping); {} without one."""
    from lflh_drake.planner.safety import (
        DeploymentConfigError,
        deployment_config,
        read_deployment_overrides,
    )

    if deployment not in DEPLOYMENT_PRESETS:
        raise EvaluationError(
            f"--deployment {deployment!r}: expected one of {', '.join(DEPLOYMENT_PRESETS)}"
        )
    try:
        if config is None:
            return {}
        if isinstance(config, Mapping):
            overrides = dict(config)
            source = "deployment_config"
        else:
            overrides = read_deployment_overrides(config)
            source = str(config)
        deployment_config(deployment, overrides, source)  # every field checked here
    except DeploymentConfigError as error:
        raise EvaluationError(str(error)) from None
    return {key: list(v) if isinstance(v, tuple) else v for key, v in sorted(overrides.items())}


def _weights_sha256(weights: str) -> str:
    """SHA-256 of the planner file that ``weights`` names (a shipped name or a path)."""
    import hashlib

    from lflh_drake.models import resolve_model

    return hashlib.sha256(resolve_model(weights, "planner").read_bytes()).hexdigest()


def _replace_settings(template, world: int, trial: int):
    import dataclasses

    return dataclasses.replace(template, world_index=world, trial=trial)


def _run_tasks(
    tasks: list[_Task],
    results_path: Path,
    workers: int,
    progress: bool,
    total: int,
    done: int,
    label: str = "evaluate",
) -> list[dict]:
    from tqdm import tqdm

    rows: list[dict] = []
    bar = tqdm(total=total, initial=done, desc=label, unit="run", disable=not progress)
    successes = 0

    def finish(row: dict) -> None:
        nonlocal successes
        writer.append(row)
        rows.append(row)
        successes += bool(row.get("success"))
        bar.set_postfix(successes=successes, errors=sum(bool(r.get("error")) for r in rows))
        bar.update()

    with ResultsWriter(results_path) as writer, bar:
        shared.run_tasks(tasks, _run_task, _worker_failed_row, workers, finish)
    return rows


def _worker_failed_row(task: _Task, message: str) -> dict:
    """The row of a run whose worker process died (its wall time is unknown)."""
    row = _error_row(task.settings, message, time.perf_counter())
    row["wall_s"] = math.nan
    return row


# --------------------------------------------------------------------------- command line


def run_evaluate(args: argparse.Namespace) -> int:
    """Handler of ``lflh evaluate``."""
    try:
        summary = _evaluate_from_args(args)
    except KeyboardInterrupt:
        print(
            f"lflh evaluate: interrupted; finished runs are in {Path(args.out) / 'results.csv'}, "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    if summary["skipped_done_runs"]:
        print(
            f"resumed: {summary['skipped_done_runs']} of {summary['requested_runs']} runs "
            f"were already in {Path(args.out) / 'results.csv'}"
        )
    print(format_summary(summary))
    out = Path(args.out)
    for name in ("results.csv", "summary.json"):
        print(f"wrote {out / name}")
    if args.record:
        print(f"wrote one self-contained Meshcat replay per run under {out / 'replays'}")
    return 0


def _evaluate_from_args(args: argparse.Namespace) -> dict:
    return evaluate(
        planner=args.planner,
        worlds=args.worlds,
        indices=args.indices,
        trials=args.trials,
        protocol=args.protocol,
        workers=args.workers,
        out_dir=args.out,
        weights=args.weights,
        dwa_config=args.dwa_config,
        deployment=args.deployment,
        deployment_config=args.deployment_config,
        footprint=args.footprint,
        time_limit=args.time_limit,
        goal_tolerance=args.goal_tolerance,
        realism=args.realism,
        realism_config=realism_overrides_from_args(args),
        record=args.record,
        progress=not args.quiet,
    )


def format_summary(summary: dict) -> str:
    """Two lines: counts and rates, then times and score."""

    def number(value, digits: int = 3) -> str:
        return "n/a" if value is None else f"{value:.{digits}f}"

    first = (
        f"{summary['runs']} runs on {summary['worlds']} worlds: success "
        f"{number(summary['success_rate'])}, collision {number(summary['collision_rate'])}, "
        f"timeout {number(summary['timeout_rate'])}"
        + (
            f", error {number(summary['error_rate'])} ({summary['errors']} runs raised; "
            "counted as failures)"
            if summary["errors"]
            else ""
        )
    )
    second = (
        f"time over successes {number(summary['time_mean_s'], 2)} +- "
        f"{number(summary['time_std_s'], 2)} s (this run as a Table I cell: "
        f"{summary['paper_time']}), BARN score {number(summary['barn_score'])}"
    )
    lines = [first, second]
    shares = summary.get("branch_shares") or {}
    for kind in ("steps", "distance"):
        parts = [
            f"{key.removeprefix(f'share_{kind}_')} {100.0 * value:.1f} %"
            for key, value in shares.items()
            if key.startswith(f"share_{kind}_") and value > 0.0
        ]
        if parts:
            lines.append(
                f"share of {'control steps' if kind == 'steps' else 'distance'}: "
                + ", ".join(parts)
            )
    return "\n".join(lines)


def add_deployment_arguments(parser: argparse.ArgumentParser) -> None:
    """``--deployment`` and ``--deployment-config`` (LfLH planner only)."""
    parser.add_argument(
        "--deployment",
        default="full",
        choices=list(DEPLOYMENT_PRESETS),
        help="how f_theta is deployed: network (its command as is), authors (the authors' "
        "0.2 s check, turn in place, back up) or full (default)",
    )
    parser.add_argument(
        "--deployment-config",
        default=None,
        metavar="FILE",
        help="a .json or .toml table of SafetyConfig fields overriding the preset",
    )


def add_realism_arguments(parser: argparse.ArgumentParser) -> None:
    """``--realism`` and the overrides of its ``jackal`` preset."""
    from lflh_drake.realism import DEFAULT_REALISM, REALISM_PRESETS

    parser.add_argument(
        "--realism",
        default=DEFAULT_REALISM,
        choices=list(REALISM_PRESETS),
        help="the simulated robot: ideal (kinematic plant, zero latency; default) or jackal "
        "(multibody Jackal, LiDAR at 50 Hz, 0.1 +- 0.01 s sensor-to-wheel delay, planners on "
        "the robot's own odometry, per-trial friction and odometry scale errors)",
    )
    parser.add_argument(
        "--latency", type=float, default=None, metavar="S", help="jackal: sensor-to-wheel delay"
    )
    parser.add_argument(
        "--latency-jitter",
        type=float,
        default=None,
        metavar="S",
        help="jackal: half-width of the uniform per-command delay jitter",
    )
    parser.add_argument(
        "--friction", type=float, default=None, metavar="MU", help="jackal: wheel-ground friction"
    )


def realism_overrides_from_args(args: argparse.Namespace) -> dict[str, float]:
    """The realism overrides given on the command line (none if absent)."""
    given = {
        "delay": getattr(args, "latency", None),
        "jitter": getattr(args, "latency_jitter", None),
        "ground_friction": getattr(args, "friction", None),
    }
    return {key: value for key, value in given.items() if value is not None}


def add_evaluate_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``evaluate`` to an argparse ``subparsers`` object (the ``lflh`` verbs)."""
    parser = subparsers.add_parser(
        "evaluate", help="closed-loop runs on BARN worlds -> DIR/results.csv, DIR/summary.json"
    )
    parser.add_argument("--planner", required=True, choices=PLANNER_CHOICES)
    parser.add_argument(
        "--weights",
        default=None,
        metavar="PATH",
        help="LfLH planner file or shipped name (default jackal-2.0; jackal-2.1 under "
        "--realism jackal)",
    )
    parser.add_argument(
        "--dwa-config", default="fast", choices=DWA_CONFIG_CHOICES, help="DWA preset"
    )
    add_deployment_arguments(parser)
    parser.add_argument(
        "--footprint",
        default="barn",
        choices=sorted(FOOTPRINTS),
        help="the collision monitor's box: barn (0.458 x 0.416 m, BARN's Gazebo model; "
        "default) or outer (0.508 x 0.430 m, with fenders)",
    )
    parser.add_argument(
        "--worlds",
        default="barn",
        help="'barn' (the bundled 300 worlds, for reporting), 'tuning' (96 generated worlds, "
        "for choosing settings) or a world set .npz",
    )
    parser.add_argument(
        "--indices",
        default=None,
        metavar="SLICE",
        help="worlds to run: 'I', 'START:STOP[:STEP]' or a comma list of those (default all)",
    )
    parser.add_argument("--trials", type=int, default=1, help="runs per world")
    parser.add_argument("--protocol", default="challenge", choices=("challenge", "paper"))
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--record",
        action="store_true",
        help="save a Meshcat replay of every run as DIR/replays/world_WWW_trial_T.html "
        "(~2.6 MB each)",
    )
    parser.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="S",
        help="override the protocol's limit (100 s challenge, 50 s paper)",
    )
    parser.add_argument(
        "--goal-tolerance",
        type=float,
        default=None,
        metavar="M",
        help="override the world set's goal tolerance (1.0 m for BARN)",
    )
    add_realism_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run_evaluate)
    return parser
