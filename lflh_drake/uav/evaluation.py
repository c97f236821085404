"""The quadrotor's evaluation as the paper scores it (Table III): ``lflh uav evaluate``.

Runs K trials (:mod:`lflh_drake.diagrams.closed_loop_uav`: trial k flies in the forest of
seed S + k until it collides or the cap is hit), in parallel worker processes, and writes:

``DIR/results.csv``
    one row per trial, appended (flushed and fsynced) as trials finish: columns
    :data:`RESULT_COLUMNS`; ``end`` is ``collision``, ``cap`` or ``error`` (a trial
    whose simulation raised: its message is in ``error``). ``planning_ms_per_step`` is
    the planner's CPU time per 10 Hz planning step (Ego-Planner: depth fusion, checks and
    replans; LfLH: image to points, f_theta, the check); for ``--planner lflh``,
    ``share_steps_<branch>`` / ``share_distance_<branch>`` are the fractions of planning
    steps and of distance flown in each :class:`~lflh_drake.uav.safety.FlightBranch`.
``DIR/goals.csv``
    one row per goal attempted: columns :data:`GOAL_COLUMNS`. ``shortest_m`` is l_i, the
    shortest path of the body sphere from where the goal was issued to where it first
    comes within the goal tolerance (where a flight to it ends), and ``flown_m`` is p_i;
    ``counted`` says whether the goal enters SPL (reached, or failed by a collision; the
    goal the cap cuts short is neither). A trial's goal rows are written just before its
    results row.
``DIR/summary.json``
    written atomically at the end (:func:`summarize_trials`): survival time and distance
    (mean and population std over the trials that did not raise), SPL over all counted
    goals, planning time per step, mean branch shares, the counts, the settings and the
    wall time.
``DIR/settings.json``
    the evaluation's settings; a later run into the same DIR must agree on them (more
    trials are fine).
``DIR/replays/trial_TTT.html``
    with ``--record``: a self-contained Meshcat replay of every trial.

Re-running with the same ``--out`` skips the trials that already have a results row
without error (the latest row of a trial counts) and retries the others; the machinery
(append-only CSV, spawn pool, settings check) is :mod:`lflh_drake.runs`, shared with
``lflh evaluate``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lflh_drake import runs
from lflh_drake.forests import FOREST_PRESETS
from lflh_drake.uav.safety import (
    DEFAULT_FLIGHT_DEPLOYMENT,
    FLIGHT_BRANCH_SHARE_COLUMNS,
    FLIGHT_DEPLOYMENT_PRESETS,
    FlightSafetyConfig,
    flight_deployment,
)

RESULT_COLUMNS = (
    "trial",
    "seed",
    "survival_time_s",
    "survival_distance_m",
    "goals_reached",
    "spl",
    "end",
    "goals_attempted",
    "goals_counted",
    "min_clearance_m",
    "collision_x",
    "collision_y",
    "collision_z",
    "wall_s",
    "real_time_factor",
    "steps",
    "clearance_queries",
    "planning_steps",
    "planning_failures",
    "emergency_stops",
    "planning_ms_per_step",
    *FLIGHT_BRANCH_SHARE_COLUMNS,
    "error",
)
RESULTS_SCHEMA = runs.RowSchema(
    columns=RESULT_COLUMNS,
    key=("trial",),
    int_columns=frozenset(
        {
            "trial",
            "seed",
            "goals_reached",
            "goals_attempted",
            "goals_counted",
            "steps",
            "clearance_queries",
            "planning_steps",
            "planning_failures",
            "emergency_stops",
        }
    ),
    float_columns=frozenset(
        {
            "survival_time_s",
            "survival_distance_m",
            "spl",
            "min_clearance_m",
            "collision_x",
            "collision_y",
            "collision_z",
            "wall_s",
            "real_time_factor",
            "planning_ms_per_step",
            *FLIGHT_BRANCH_SHARE_COLUMNS,
        }
    ),
    required_unless_error=("end", "survival_time_s"),
)
GOAL_COLUMNS = (
    "trial",
    "goal",
    "success",
    "shortest_m",
    "flown_m",
    "time_s",
    "outcome",
    "counted",
    "issued_time_s",
    "from_x",
    "from_y",
    "from_z",
    "goal_x",
    "goal_y",
    "goal_z",
)
GOALS_SCHEMA = runs.RowSchema(
    columns=GOAL_COLUMNS,
    key=("trial", "goal"),
    int_columns=frozenset({"trial", "goal"}),
    bool_columns=frozenset({"success", "counted"}),
    float_columns=frozenset(
        {
            "shortest_m",
            "flown_m",
            "time_s",
            "issued_time_s",
            "from_x",
            "from_y",
            "from_z",
            "goal_x",
            "goal_y",
            "goal_z",
        }
    ),
    required_unless_error=("success", "counted"),
    error_column=None,
)
# Settings that must match between trials written into one folder.
_IDENTITY_KEYS = (
    "planner",
    "weights",
    "deployment",
    "deployment_config",
    "forest",
    "forest_sha256",
    "seed",
    "max_minutes",
    "goal_tolerance",
    "goal_separation",
    "goal_clearance",
    "path_resolution",
    "quadrotor",
)
PLANNER_CHOICES = ("ego", "lflh", "oracle")
ENDS = ("collision", "cap", "error")


class UavEvaluationError(ValueError):
    """Bad evaluation input (planner, forest, trials, output folder): a one-line message."""


# --------------------------------------------------------------------------- files


def read_results(path: str | Path) -> list[dict]:
    """The typed rows of a ``results.csv`` (a torn last line skipped), in file order."""
    return runs.read_rows(path, RESULTS_SCHEMA)


def read_goals(path: str | Path) -> list[dict]:
    """The typed rows of a ``goals.csv`` (a torn last line skipped), in file order."""
    return runs.read_rows(path, GOALS_SCHEMA)


def trial_goals(results: dict[int, dict], goals: Iterable[dict]) -> dict[int, list[dict]]:
    """The goal rows of each trial in ``results`` (its latest row per trial): the latest
    row of each (trial, goal) below the trial's ``goals_attempted`` (rows of an earlier,
    interrupted attempt at the trial are superseded or dropped)."""
    latest = runs.latest_rows(goals, GOALS_SCHEMA.key)
    grouped: dict[int, list[dict]] = {}
    for trial, row in results.items():
        count = row.get("goals_attempted") or 0
        grouped[trial] = [latest[(trial, g)] for g in range(count) if (trial, g) in latest]
    return grouped


# --------------------------------------------------------------------------- summary


def _mean_std(values: Sequence[float]) -> dict:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return {"mean": None, "std": None}
    return {"mean": float(values.mean()), "std": float(values.std())}


def _finite(rows: Sequence[dict], column: str) -> list[float]:
    values = [row.get(column) for row in rows]
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def summarize_trials(results: Sequence[dict], goals: dict[int, list[dict]]) -> dict:
    """The Table III row of trial ``results`` (one row per trial) and their ``goals``.

    Survival time and distance: mean and population std over the trials that did not
    raise; SPL: :func:`~lflh_drake.metrics.success_weighted_path_length` over every
    counted goal of those trials (``spl``), and the mean of the trials' own SPLs
    (``spl_trial_mean``, over trials with a counted goal); ``planning_ms_per_step`` and
    each branch share (``branch_shares``): means over the trials that have them. Errors
    are counted apart.
    """
    from lflh_drake.metrics import success_weighted_path_length

    flown = [row for row in results if not row.get("error")]
    counted = [g for row in flown for g in goals.get(row["trial"], []) if g["counted"]]
    spl = success_weighted_path_length(
        [g["success"] for g in counted],
        [g["shortest_m"] for g in counted],
        [g["flown_m"] for g in counted],
    )
    trial_spls = [row["spl"] for row in flown if math.isfinite(row["spl"])]
    ends = {end: 0 for end in ENDS}
    for row in results:
        ends["error" if row.get("error") else row["end"]] += 1
    summary = {
        "trials": len(results),
        "errors": ends["error"],
        "ends": ends,
        "survival_time_s": _mean_std([row["survival_time_s"] for row in flown]),
        "survival_distance_m": _mean_std([row["survival_distance_m"] for row in flown]),
        "spl": spl,
        "spl_trial_mean": float(np.mean(trial_spls)) if trial_spls else None,
        "goals_attempted": sum(len(goals.get(row["trial"], [])) for row in flown),
        "goals_counted": len(counted),
        "goals_reached": sum(bool(g["success"]) for g in counted),
        "planning_ms_per_step": _mean_std(_finite(flown, "planning_ms_per_step")),
        "branch_shares": {
            column: float(np.mean(values))
            for column in FLIGHT_BRANCH_SHARE_COLUMNS
            if (values := _finite(flown, column))
        },
    }
    summary["table_iii"] = format_table_row(summary)
    return summary


def format_table_row(summary: dict) -> str:
    """``"101.99 ± 62.83 s, 174.15 ± 106.74 m, SPL 0.74"`` (the paper's Table III cells)."""

    def entry(stats: dict, unit: str) -> str:
        if stats["mean"] is None:
            return "-"
        return f"{stats['mean']:.2f} ± {stats['std']:.2f} {unit}"

    spl = summary["spl"]
    spl_text = "-" if spl is None or not math.isfinite(spl) else f"{spl:.2f}"
    return (
        f"{entry(summary['survival_time_s'], 's')}, "
        f"{entry(summary['survival_distance_m'], 'm')}, SPL {spl_text}"
    )


# --------------------------------------------------------------------------- trials


@dataclass(frozen=True)
class _TrialTask:
    settings: object  # TrialSettings (imported lazily: workers import what they run)
    record_html: str | None
    planner_factory: Callable | None


@dataclass(frozen=True)
class _TrialRows:
    row: dict
    goals: list[dict]


def _run_trial_task(task: _TrialTask) -> _TrialRows:
    """One trial as its rows; any exception becomes an ``end = error`` row."""
    from lflh_drake.diagrams.closed_loop_uav import run_trial

    started = time.perf_counter()
    try:
        result = run_trial(task.settings, task.planner_factory, task.record_html)
    except Exception as error:  # noqa: BLE001 - the row records it; the evaluation goes on
        return _error_rows(task, f"{type(error).__name__}: {error}", time.perf_counter() - started)
    return _TrialRows(result.to_row(), result.goal_rows())


def _error_rows(task: _TrialTask, message: str, wall_s: float = math.nan) -> _TrialRows:
    settings = task.settings
    row = {
        "trial": settings.trial,
        "seed": settings.trial_seed,
        "end": "error",
        "goals_attempted": 0,
        "wall_s": wall_s,
        "error": message or "error",
    }
    return _TrialRows(row, [])


def _run_tasks(
    tasks: list[_TrialTask], out_dir: Path, workers: int, progress: bool, total: int, done: int
) -> list[dict]:
    from tqdm import tqdm

    rows: list[dict] = []
    bar = tqdm(total=total, initial=done, desc="uav evaluate", unit="trial", disable=not progress)

    def finish(result: _TrialRows) -> None:
        for goal in result.goals:
            goals_writer.append(goal)
        results_writer.append(result.row)
        rows.append(result.row)
        bar.set_postfix(
            collisions=sum(r.get("end") == "collision" for r in rows),
            errors=sum(bool(r.get("error")) for r in rows),
        )
        bar.update()

    with (
        runs.AppendingCsvWriter(
            out_dir / "goals.csv", GOALS_SCHEMA, UavEvaluationError
        ) as goals_writer,
        runs.AppendingCsvWriter(
            out_dir / "results.csv", RESULTS_SCHEMA, UavEvaluationError
        ) as results_writer,
        bar,
    ):
        runs.run_tasks(tasks, _run_trial_task, _error_rows, workers, finish)
    return rows


# --------------------------------------------------------------------------- evaluate


def _forest_identity(forest: str | Path) -> tuple[str, str | None]:
    """The forest as recorded (a preset name, or the resolved file path) and the file's
    SHA-256; a file is loaded once here, so a bad one fails before any trial."""
    from lflh_drake.forests import resolve_forest

    if str(forest) in FOREST_PRESETS:
        return str(forest), None
    path = Path(forest).resolve()
    resolve_forest(path)  # validates (ForestFileError names the file and key)
    return str(path), hashlib.sha256(path.read_bytes()).hexdigest()


def _check_planner(template, planner_factory: Callable | None) -> None:
    """Build trial 0's diagram once here, so that a planner that cannot be built (not
    available yet, missing parts, bad weights) fails before any trial, in one line."""
    from lflh_drake.diagrams.closed_loop_uav import build_closed_loop_uav, evaluation_planner

    forest = template.load_forest()
    factory = planner_factory or evaluation_planner(
        template.planner,
        template.weights,
        template.deployment,
        dict(template.deployment_overrides),
    )
    try:
        build_closed_loop_uav(forest, np.array([forest.start]), factory, robot=template.quadrotor)
    except Exception as error:  # noqa: BLE001 - shown to the user as one line
        message = " ".join(str(error).split())
        if not isinstance(error, ValueError | FileNotFoundError):
            message = f"{type(error).__name__}: {message}"
        raise UavEvaluationError(f"planner {template.planner!r}: {message}") from error


def evaluate_uav(
    planner: str = "ego",
    forest: str | Path = "lflh",
    trials: int = 10,
    seed: int = 0,
    out_dir: str | Path = "out/uav_evaluation",
    *,
    max_minutes: float = 20.0,
    workers: int = 1,
    weights: str | None = None,
    deployment: str | None = None,
    deployment_config: str | os.PathLike | Mapping | None = None,
    record: bool = False,
    progress: bool = True,
    planner_factory: Callable | None = None,
) -> dict:
    """Fly ``trials`` trials, write ``out_dir``'s files and return the summary.

    Args:
        planner: ``"ego"``, ``"lflh"`` (the learned planner f_theta with its check) or
            ``"oracle"`` (the true forest's shortest path: a harness check); ignored
            with ``planner_factory``.
        forest: a preset (trial k flies in its forest of seed ``seed + k``) or a forest
            file (every trial in it; the goals differ).
        trials, seed: trials 0 .. trials - 1, seeded ``seed + k``.
        max_minutes: the cap, in simulated minutes.
        workers: worker processes (``spawn``); 1 runs in this process.
        weights: the LfLH planner's weights, a file or a shipped name (``--planner
            lflh`` only; default ``quadrotor-2.0``).
        deployment: how the LfLH planner is deployed, a preset of
            :data:`~lflh_drake.uav.safety.FLIGHT_DEPLOYMENT_PRESETS` (``--planner lflh``
            only; default ``full``).
        deployment_config: ``FlightSafetyConfig`` field overrides of that preset: a
            ``.json`` / ``.toml`` file or a mapping (``--deployment-config``).
        record: write a Meshcat replay of every trial under ``out_dir/replays``.
        planner_factory: a custom planner, a picklable module-level
            :data:`~lflh_drake.diagrams.uav_collection.PlannerFactory`.

    Raises:
        UavEvaluationError (a ValueError) / ForestFileError for bad input, before any
        trial.
    """
    from lflh_drake.diagrams.closed_loop_uav import EVALUATION_PLANNERS, TrialSettings
    from lflh_drake.io import atomic_write_json

    started = time.perf_counter()
    if trials < 1:
        raise UavEvaluationError(f"--trials must be >= 1, got {trials}")
    if workers < 1:
        raise UavEvaluationError(f"--workers must be >= 1, got {workers}")
    if planner_factory is None:
        if planner not in EVALUATION_PLANNERS:
            raise UavEvaluationError(
                f"unknown planner {planner!r}; expected one of {sorted(EVALUATION_PLANNERS)}"
            )
        if weights is not None and planner != "lflh":
            raise UavEvaluationError("--weights applies to --planner lflh only")
        if deployment is not None and planner != "lflh":
            raise UavEvaluationError("--deployment applies to --planner lflh only")
        if planner == "lflh":
            deployment = deployment or DEFAULT_FLIGHT_DEPLOYMENT
    if deployment is not None and deployment not in FLIGHT_DEPLOYMENT_PRESETS:
        raise UavEvaluationError(
            f"--deployment {deployment!r}: expected one of {', '.join(FLIGHT_DEPLOYMENT_PRESETS)}"
        )
    overrides, resolved = _resolve_deployment(deployment, deployment_config)
    forest_name, forest_sha256 = _forest_identity(forest)
    try:
        template = TrialSettings(
            seed=seed,
            forest=forest_name,
            planner=planner,
            weights=weights,
            deployment=deployment,
            deployment_overrides=tuple(overrides.items()),
            max_minutes=max_minutes,
        )
    except ValueError as error:
        raise UavEvaluationError(str(error)) from None
    _check_planner(template, planner_factory)

    out_dir = Path(out_dir)
    settings = {
        "planner": planner if planner_factory is None else runs.qualified_name(planner_factory),
        "weights": weights,
        "deployment": deployment,
        "deployment_config": overrides or None,
        # What the preset meant when these trials ran (presets can change between
        # versions; not an identity key, so that older folders still resume).
        "deployment_resolved": None if resolved is None else dataclasses.asdict(resolved),
        "forest": forest_name,
        "forest_sha256": forest_sha256,
        "seed": seed,
        "max_minutes": max_minutes,
        "goal_tolerance": template.goal_tolerance,
        "goal_separation": template.goal_separation,
        "goal_clearance": template.goal_clearance,
        "path_resolution": template.path_resolution,
        "quadrotor": dataclasses.asdict(template.quadrotor),
    }
    runs.check_out_dir(out_dir, settings, _IDENTITY_KEYS, UavEvaluationError)
    results_path, goals_path = out_dir / "results.csv", out_dir / "goals.csv"
    existing = (
        runs.latest_rows(read_results(results_path), ("trial",)) if results_path.is_file() else {}
    )
    done = {key[0] for key, row in existing.items() if not row.get("error")}
    pending = [trial for trial in range(trials) if trial not in done]
    replays = out_dir / "replays"
    tasks = [
        _TrialTask(
            settings=dataclasses.replace(template, trial=trial),
            record_html=str(replays / f"trial_{trial:03d}.html") if record else None,
            planner_factory=planner_factory,
        )
        for trial in pending
    ]
    new_rows = _run_tasks(tasks, out_dir, workers, progress, trials, trials - len(pending))

    latest = {
        key[0]: row for key, row in runs.latest_rows(read_results(results_path), ("trial",)).items()
    }
    requested = {trial: latest[trial] for trial in range(trials) if trial in latest}
    goals = trial_goals(requested, read_goals(goals_path) if goals_path.is_file() else [])
    summary = summarize_trials(list(requested.values()), goals)
    summary.update(
        {
            "requested_trials": trials,
            "skipped_done_trials": trials - len(pending),
            "new_trials": len(new_rows),
            "settings": settings,
            "results_csv": str(results_path),
            "goals_csv": str(goals_path),
            "wall_s": time.perf_counter() - started,
        }
    )
    summary = runs.json_safe(summary)
    atomic_write_json(out_dir / "summary.json", summary)
    return summary


def _resolve_deployment(
    deployment: str | None, config: str | os.PathLike | Mapping | None
) -> tuple[dict, FlightSafetyConfig | None]:
    """The checked ``FlightSafetyConfig`` overrides of ``--deployment-config`` as JSON
    values (the fields that differ from the preset; tuples as lists), and the resolved
    config (None for a planner without a deployment)."""
    if deployment is None:
        if config is not None:
            raise UavEvaluationError("--deployment-config applies to --planner lflh only")
        return {}, None
    try:
        resolved = flight_deployment(deployment, config)
    except ValueError as error:
        raise UavEvaluationError(str(error)) from None
    preset = FLIGHT_DEPLOYMENT_PRESETS[deployment]
    overrides = {
        field.name: list(value) if isinstance(value, tuple) else value
        for field in dataclasses.fields(resolved)
        if (value := getattr(resolved, field.name)) != getattr(preset, field.name)
    }
    return overrides, resolved


# --------------------------------------------------------------------------- command line


def format_summary(summary: dict) -> str:
    """The Table III cells, the counts, then (where known) the planning time per step and
    the branch shares."""
    ends = summary["ends"]
    first = f"{summary['trials']} trials: {summary['table_iii']}"
    second = (
        f"ends: {ends['collision']} collision, {ends['cap']} cap, {ends['error']} error; "
        f"goals reached {summary['goals_reached']} of {summary['goals_counted']} counted "
        f"({summary['goals_attempted']} attempted)"
    )
    lines = [first, second]
    planning = summary.get("planning_ms_per_step") or {}
    if planning.get("mean") is not None:
        lines.append(
            f"planning {planning['mean']:.2f} ± {planning['std']:.2f} ms CPU per 10 Hz step"
        )
    shares = summary.get("branch_shares") or {}
    for kind, what in (("steps", "planning steps"), ("distance", "distance")):
        parts = [
            f"{key.removeprefix(f'share_{kind}_')} {100.0 * value:.1f} %"
            for key, value in shares.items()
            if key.startswith(f"share_{kind}_") and value > 0.0
        ]
        if parts:
            lines.append(f"share of {what}: " + ", ".join(parts))
    return "\n".join(lines)


def run_uav_evaluate(args: argparse.Namespace) -> int:
    """Handler of ``lflh uav evaluate``."""
    out = Path(args.out)
    try:
        summary = evaluate_uav(
            planner=args.planner,
            forest=args.forest,
            trials=args.trials,
            seed=args.seed,
            out_dir=out,
            max_minutes=args.max_minutes,
            workers=args.workers,
            weights=args.weights,
            deployment=args.deployment,
            deployment_config=args.deployment_config,
            record=args.record,
            progress=not args.quiet,
        )
    except KeyboardInterrupt:
        print(
            f"lflh uav evaluate: interrupted; finished trials are in {out / 'results.csv'}, "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    if summary["skipped_done_trials"]:
        print(
            f"resumed: {summary['skipped_done_trials']} of {summary['requested_trials']} "
            f"trials were already in {out / 'results.csv'}"
        )
    print(format_summary(summary))
    for name in ("results.csv", "goals.csv", "summary.json"):
        print(f"wrote {out / name}")
    if args.record:
        print(f"wrote one self-contained Meshcat replay per trial under {out / 'replays'}")
    return 0


def add_evaluate_parser(uav_verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``evaluate`` to the ``lflh uav`` sub-verbs."""
    parser = uav_verbs.add_parser(
        "evaluate",
        help="trials in random forests until collision or the cap -> DIR/results.csv, "
        "goals.csv, summary.json (Table III)",
    )
    parser.add_argument(
        "--planner",
        required=True,
        choices=PLANNER_CHOICES,
        help="ego (Ego-Planner on its depth camera), lflh (the learned planner on its depth "
        "camera) or oracle (the true forest's shortest path: a harness check)",
    )
    parser.add_argument(
        "--weights",
        default=None,
        metavar="W",
        help="LfLH planner weights: a file or a shipped name (default quadrotor-2.0)",
    )
    parser.add_argument(
        "--deployment",
        default=None,
        choices=list(FLIGHT_DEPLOYMENT_PRESETS),
        help="how the LfLH planner is deployed: network (f_theta alone), authors (the "
        "paper's check, stop and turning arcs) or full (with f_theta's detours, the escape "
        f"from the margin and more recoveries; the default for --planner lflh: "
        f"{DEFAULT_FLIGHT_DEPLOYMENT})",
    )
    parser.add_argument(
        "--deployment-config",
        default=None,
        metavar="FILE",
        help="a .json or .toml table of FlightSafetyConfig fields overriding the preset",
    )
    parser.add_argument(
        "--forest",
        default="lflh",
        help=f"a preset {sorted(FOREST_PRESETS)} (trial k: seed S + k) or a forest .npz",
    )
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="S: trial k is seeded S + k")
    parser.add_argument(
        "--max-minutes", type=float, default=20.0, help="the cap, in simulated minutes"
    )
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--record",
        action="store_true",
        help="save a Meshcat replay of every trial as DIR/replays/trial_TTT.html",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run_uav_evaluate)
    return parser
