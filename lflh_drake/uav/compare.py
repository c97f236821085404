"""Table III and the survival plot from ``lflh uav evaluate`` folders: ``lflh uav compare``.

Two ways to call it:

- ``lflh uav compare --results ego=DIR1 lflh=DIR2 [...] --out DIR`` reads finished
  evaluation folders (each with ``results.csv`` and ``goals.csv``; the latest row of each
  trial counts, as in ``lflh uav evaluate``'s summary);
- ``lflh uav compare --trials K --seed S --workers N --out DIR`` first runs
  ``lflh uav evaluate`` for Ego-Planner and the LfLH planner (``--weights``) on the same
  forests and seeds, into ``DIR/ego`` and ``DIR/lflh`` (resumable, like ``lflh compare``
  for the Jackal), then reads them.

Either way it prints Table III (survival time and distance, mean ± population std over
the trials that did not raise; SPL over every counted goal; the planner's CPU time per
10 Hz planning step, mean ± std over the trials) and writes ``DIR/table_iii.md`` and
``DIR/survival.png``: the fraction of trials still flying against simulated time, one
curve per planner (a trial that reached the cap flies to the end of the plot).
``analysis/uav_results.ipynb`` renders the same from the same functions.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lflh_drake import runs
from lflh_drake.forests import FOREST_PRESETS
from lflh_drake.uav.evaluation import (
    read_goals,
    read_results,
    summarize_trials,
    trial_goals,
)
from lflh_drake.uav.safety import FLIGHT_DEPLOYMENT_PRESETS

# The paper's Table III (10 trials; field notes sec. 8), printed beside ours.
PAPER_TABLE_III = {
    "Ego-Planner": {"time": (101.99, 62.83), "distance": (174.15, 106.74), "spl": 0.74},
    "LfLH": {"time": (192.87, 161.37), "distance": (213.07, 172.98), "spl": 0.56},
}
COMPARED_PLANNERS = ("ego", "lflh")  # what the running mode flies, in this order


class UavCompareError(ValueError):
    """Bad ``lflh uav compare`` input (a results folder, a label): a one-line message."""


@dataclass
class UavResultSet:
    """One planner's trials: ``rows`` (the latest results row of each trial), their goal
    rows, the Table III ``summary`` (:func:`~lflh_drake.uav.evaluation.summarize_trials`)
    and the cap (s; None if the folder's ``settings.json`` does not say)."""

    label: str
    folder: Path
    rows: list[dict]
    goals: dict[int, list[dict]]
    summary: dict
    cap_s: float | None = None
    settings: dict = field(default_factory=dict)


def load_result_set(label: str, folder: str | os.PathLike) -> UavResultSet:
    """Read one ``lflh uav evaluate`` folder (``results.csv``, ``goals.csv``,
    ``settings.json`` if present)."""
    import json

    folder = Path(folder)
    results_path, goals_path = folder / "results.csv", folder / "goals.csv"
    if not results_path.is_file():
        raise UavCompareError(f"{results_path}: no results file for {label!r}")
    latest = runs.latest_rows(read_results(results_path), ("trial",))
    if not latest:
        raise UavCompareError(f"{results_path}: no trial rows for {label!r}")
    rows = [latest[key] for key in sorted(latest)]
    by_trial = {row["trial"]: row for row in rows}
    goals = trial_goals(by_trial, read_goals(goals_path) if goals_path.is_file() else [])
    settings: dict = {}
    settings_path = folder / "settings.json"
    if settings_path.is_file():
        try:
            settings = json.loads(settings_path.read_text())
        except json.JSONDecodeError as error:
            raise UavCompareError(f"{settings_path}: not JSON ({error})") from None
    minutes = settings.get("max_minutes")
    cap_s = 60.0 * float(minutes) if isinstance(minutes, int | float) else None
    return UavResultSet(label, folder, rows, goals, summarize_trials(rows, goals), cap_s, settings)


def load_result_sets(specs: Iterable[tuple[str, str | os.PathLike]]) -> list[UavResultSet]:
    """:func:`load_result_set` of each (label, folder); labels must differ."""
    sets = [load_result_set(label, folder) for label, folder in specs]
    labels = [s.label for s in sets]
    if len(set(labels)) != len(labels):
        raise UavCompareError(f"labels must differ, got {labels}")
    if not sets:
        raise UavCompareError("no results folders given")
    return sets


def parse_result_specs(items: Sequence[str]) -> list[tuple[str, str]]:
    """``["ego=DIR1", "lflh=DIR2"]`` -> [(label, folder), ...]."""
    specs = []
    for item in items:
        label, sep, folder = item.partition("=")
        if not sep or not label.strip() or not folder.strip():
            raise UavCompareError(f"--results {item!r}: expected LABEL=DIR, e.g. ego=out/ego")
        specs.append((label.strip(), folder.strip()))
    return specs


# --------------------------------------------------------------------------- table


def _cell(stats: dict, digits: int = 2) -> str:
    if not stats or stats.get("mean") is None:
        return "-"
    return f"{stats['mean']:.{digits}f} ± {stats['std']:.{digits}f}"


def table_iii_rows(sets: Sequence[UavResultSet]) -> list[list[str]]:
    """Table III as rows of text cells: a header (metric, then each label), survival time
    (s), survival distance (m), SPL, planning time per step (ms), goals reached of those
    counted, trials (collision / cap / error), the shares of distance and steps flown on
    f_theta's own plans (:func:`f_theta_share`)."""
    header = ["metric", *(s.label for s in sets)]

    def spl(summary: dict) -> str:
        value = summary["spl"]
        return "-" if value is None or not math.isfinite(value) else f"{value:.2f}"

    def ends(summary: dict) -> str:
        e = summary["ends"]
        return f"{summary['trials']} ({e['collision']} / {e['cap']} / {e['error']})"

    return [
        header,
        ["Survival Time (s)", *(_cell(s.summary["survival_time_s"]) for s in sets)],
        ["Survival Distance (m)", *(_cell(s.summary["survival_distance_m"]) for s in sets)],
        ["SPL", *(spl(s.summary) for s in sets)],
        [
            "Planning time per step (ms CPU)",
            *(_cell(s.summary.get("planning_ms_per_step") or {}, 3) for s in sets),
        ],
        # Surviving by hovering is not navigating: the goals say which planner flew.
        [
            "Goals reached / counted",
            *(f"{s.summary['goals_reached']} / {s.summary['goals_counted']}" for s in sets),
        ],
        ["Trials (collision / cap / error)", *(ends(s.summary) for s in sets)],
        # What flew: f_theta's own plans, or the deployment's recoveries (lflh rows).
        [
            "f_theta's plans: share of distance / steps",
            *(_f_theta_cell(s.rows) for s in sets),
        ],
    ]


F_THETA_BRANCHES = ("network", "detour")
"""The branches (``FlightBranch`` labels) that fly f_theta's own plans."""


def f_theta_share(rows: Sequence[dict], kind: str = "distance") -> float | None:
    """Mean over the trials (error rows left out) of the share of ``kind`` ("distance" or
    "steps") flown on f_theta's plans (:data:`F_THETA_BRANCHES`); None when the rows
    have no branch shares (Ego-Planner's)."""
    values = []
    for row in rows:
        if row.get("error"):
            continue
        cells = [row.get(f"share_{kind}_{branch}") for branch in F_THETA_BRANCHES]
        known = [c for c in cells if isinstance(c, float) and math.isfinite(c)]
        if known:
            values.append(sum(known))
    return float(np.mean(values)) if values else None


def _f_theta_cell(rows: Sequence[dict]) -> str:
    distance, steps = f_theta_share(rows, "distance"), f_theta_share(rows, "steps")
    if distance is None or steps is None:
        return "-"
    return f"{distance:.2f} / {steps:.2f}"


def table_iii_markdown(sets: Sequence[UavResultSet]) -> str:
    """Table III as a Markdown table (plus the paper's for reference)."""
    rows = table_iii_rows(sets)
    lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    lines += ["| " + " | ".join(row) + " |" for row in rows[1:]]
    lines += ["", _paper_line(), *_relative_lines(sets)]
    return "\n".join(lines) + "\n"


def format_table_iii(sets: Sequence[UavResultSet]) -> str:
    """Table III as aligned plain text (what ``lflh uav compare`` prints)."""
    rows = table_iii_rows(sets)
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = [
        "  ".join(
            cell.ljust(width) if k == 0 else cell.rjust(width)
            for k, (cell, width) in enumerate(zip(row, widths, strict=True))
        )
        for row in rows
    ]
    return "\n".join(["Table III", *lines, _paper_line(), *_relative_lines(sets)])


def _paper_line() -> str:
    parts = [
        f"{name} {v['time'][0]:.2f} ± {v['time'][1]:.2f} s, "
        f"{v['distance'][0]:.2f} ± {v['distance'][1]:.2f} m, SPL {v['spl']:.2f}"
        for name, v in PAPER_TABLE_III.items()
    ]
    return "paper (10 trials): " + "; ".join(parts)


def _relative_lines(sets: Sequence[UavResultSet]) -> list[str]:
    """Each later set against the first: survival time and distance ratios (with a cap,
    time alone cannot tell planners that both reach it apart) and planning cost ratio."""
    if len(sets) < 2:
        return []
    base = sets[0]
    lines = []
    for other in sets[1:]:
        parts = []
        time_ratio = _ratio(other.summary["survival_time_s"], base.summary["survival_time_s"])
        if time_ratio is not None:
            parts.append(f"survival time {time_ratio:.2f} x {base.label}'s")
        distance_ratio = _ratio(
            other.summary["survival_distance_m"], base.summary["survival_distance_m"]
        )
        if distance_ratio is not None:
            parts.append(f"distance {distance_ratio:.2f} x")
        cost_ratio = _ratio(
            base.summary.get("planning_ms_per_step") or {},
            other.summary.get("planning_ms_per_step") or {},
        )
        if cost_ratio is not None:
            parts.append(f"planning {cost_ratio:.1f} x cheaper per step than {base.label}")
        if parts:
            lines.append(f"{other.label}: " + ", ".join(parts))
    return lines


def _ratio(numerator: dict, denominator: dict) -> float | None:
    top, bottom = numerator.get("mean"), denominator.get("mean")
    if top is None or bottom is None or not bottom > 0.0:
        return None
    return top / bottom


# --------------------------------------------------------------------------- survival


def survival_curve(rows: Sequence[dict], end_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(times, fractions) of the step curve "fraction of trials still flying" over
    [0, ``end_time``]: each trial that did not raise flies until its ``survival_time_s``
    if it collided, and throughout if the cap ended it. The curve drops at each
    collision (fractions[k] holds from times[k] on)."""
    flown = [row for row in rows if not row.get("error")]
    if not flown:
        return np.array([0.0, end_time]), np.array([math.nan, math.nan])
    crashes = np.sort(
        [row["survival_time_s"] for row in flown if row.get("end") == "collision"]
    ).astype(float)
    crashes = crashes[crashes <= end_time]
    times = np.concatenate([[0.0], crashes, [end_time]])
    still = len(flown) - np.arange(len(crashes) + 1)
    fractions = np.concatenate([still, still[-1:]]) / len(flown)
    return times, fractions


def plot_survival(sets: Sequence[UavResultSet]):  # noqa: ANN201 - a matplotlib Figure
    """The fraction of trials still flying against time, one step curve per set."""
    from matplotlib.figure import Figure

    end_time = max(
        [s.cap_s for s in sets if s.cap_s]
        + [row["survival_time_s"] for s in sets for row in s.rows if not row.get("error")]
        + [1.0]
    )
    figure = Figure(figsize=(6.4, 4.0))
    axes = figure.add_subplot()
    # Curves that coincide (every trial reached the cap) stay apart by their line styles.
    styles = ("-", "--", ":", "-.")
    for index, result_set in enumerate(sets):
        times, fractions = survival_curve(result_set.rows, end_time)
        flown = sum(not row.get("error") for row in result_set.rows)
        axes.step(
            times,
            fractions,
            where="post",
            linestyle=styles[index % len(styles)],
            linewidth=2.0,
            label=f"{result_set.label} ({flown} trials)",
        )
    axes.set_xlabel("simulated time (s)")
    axes.set_ylabel("fraction of trials still flying")
    axes.set_xlim(0.0, end_time)
    axes.set_ylim(-0.02, 1.02)
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    return figure


def save_outputs(sets: Sequence[UavResultSet], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``table_iii.md`` and ``survival.png`` into ``out_dir`` (atomically)."""
    from lflh_drake.io import atomic_savefig, atomic_write_text

    out_dir = Path(out_dir)
    table, figure_path = out_dir / "table_iii.md", out_dir / "survival.png"
    atomic_write_text(table, "# Table III\n\n" + table_iii_markdown(sets))
    atomic_savefig(plot_survival(sets), figure_path, dpi=150)
    return [table, figure_path]


# --------------------------------------------------------------------------- command line


def run_uav_compare(args: argparse.Namespace) -> int:
    """Handler of ``lflh uav compare``."""
    out = Path(args.out)
    if args.results:
        if args.trials is not None:
            raise UavCompareError("give either --results or --trials (to run the planners)")
        specs = parse_result_specs(args.results)
    else:
        if args.trials is None:
            raise UavCompareError("give --results LABEL=DIR ... or --trials K to run ego and lflh")
        from lflh_drake.uav.evaluation import evaluate_uav

        specs = []
        for planner in COMPARED_PLANNERS:
            folder = out / planner
            evaluate_uav(
                planner=planner,
                forest=args.forest,
                trials=args.trials,
                seed=args.seed,
                out_dir=folder,
                max_minutes=args.max_minutes,
                workers=args.workers,
                weights=args.weights if planner == "lflh" else None,
                deployment=args.deployment if planner == "lflh" else None,
                progress=not args.quiet,
            )
            specs.append((planner, folder))
    sets = load_result_sets(specs)
    print(format_table_iii(sets))
    for path in save_outputs(sets, out):
        print(f"wrote {path}")
    return 0


def add_compare_parser(uav_verbs: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``compare`` to the ``lflh uav`` sub-verbs."""
    parser = uav_verbs.add_parser(
        "compare",
        help="Table III and the survival plot from evaluation folders (--results), or run "
        "ego and lflh on the same forests and seeds first (--trials)",
    )
    parser.add_argument(
        "--results",
        nargs="+",
        metavar="LABEL=DIR",
        help="finished `lflh uav evaluate` folders, e.g. ego=out/ego lflh=out/lflh",
    )
    parser.add_argument(
        "--trials",
        type=int,
        default=None,
        help="run ego and lflh for K trials into DIR/ego, DIR/lflh",
    )
    parser.add_argument("--seed", type=int, default=0, help="S: trial k is seeded S + k")
    parser.add_argument(
        "--deployment",
        default=None,
        choices=list(FLIGHT_DEPLOYMENT_PRESETS),
        help="with --trials: the LfLH planner's deployment preset (default full)",
    )
    parser.add_argument(
        "--forest",
        default="lflh",
        help=f"a preset {sorted(FOREST_PRESETS)} or a forest .npz (with --trials)",
    )
    parser.add_argument(
        "--weights", default=None, help="the LfLH planner's (default quadrotor-2.0)"
    )
    parser.add_argument("--max-minutes", type=float, default=20.0, help="the cap per trial")
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(func=run_uav_compare)
    return parser
