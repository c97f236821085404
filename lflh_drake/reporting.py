"""Tables and figures of closed-loop BARN results: the LfLH paper's Table I and Fig. 5.

Reads the ``results.csv`` files that ``lflh evaluate`` writes, one per planner and dataset,
each described by a spec ``{"label": "LfLH 2.0", "path": ".../results.csv"}`` (optional
``"method"`` and ``"dataset"``; by default the label splits at its last space into method
"LfLH" and dataset "2.0"). The numbers come from :mod:`lflh_drake.metrics`, so the
notebook and ``summary.json`` agree.

- :func:`table_one`: methods x datasets, mean +- std traversal time of the successful
  runs, infinity where the planner fails most runs (Table I);
  :func:`table_markdown` renders it, or the success rate or BARN score in the same layout.
- :func:`summary_markdown`: one line per result set (runs, rates, time, BARN score).
- :func:`plot_per_world_times`: per-world mean traversal time, worlds ordered by the
  reference method's (DWA's) time, log y axis, a fitted trend line per method (Fig. 5).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lflh_drake.evaluation import latest_rows, read_results
from lflh_drake.io import atomic_savefig, atomic_write_text
from lflh_drake.metrics import (
    TimeEntry,
    per_world_mean_time,
    run_succeeded,
    summarize_runs,
    traversal_time_entry,
)

# The paper's colours (Fig. 5): DWA red, LfH orange, HLSD yellow, LfLH green.
METHOD_COLOURS = {"DWA": "tab:red", "LfH": "tab:orange", "HLSD": "gold", "LfLH": "tab:green"}


@dataclass(frozen=True)
class ResultSet:
    """The runs of one planner on one dataset (one ``results.csv``)."""

    label: str
    method: str
    dataset: str
    path: Path
    rows: list[dict] = field(repr=False)  # one per (world, trial); errors are failures
    time_limit: float | None = None  # s, from the evaluation's settings when known

    @property
    def summary(self) -> dict:
        return summarize_runs(self.rows)

    @property
    def time_entry(self) -> TimeEntry:
        successes = [run_succeeded(row) for row in self.rows]
        return traversal_time_entry(
            successes,
            [
                row["time_s"] if ok else math.nan
                for row, ok in zip(self.rows, successes, strict=True)
            ],
        )


def split_label(label: str) -> tuple[str, str]:
    """``"LfLH 2.0"`` -> ``("LfLH", "2.0")``; a label without a space has dataset ``""``."""
    method, _, dataset = label.strip().rpartition(" ")
    return (method, dataset) if method else (dataset, "")


def results_from_environment(default: Sequence[dict], variable: str = "LFLH_RESULTS") -> list:
    """The specs in the JSON list ``$variable`` if set, else ``default``."""
    text = os.environ.get(variable)
    return json.loads(text) if text else list(default)


def load_result_sets(specs: Iterable[dict], base_dir: str | os.PathLike = ".") -> list[ResultSet]:
    """Read each spec's ``results.csv`` (relative paths from ``base_dir``).

    Keeps the latest row of each (world, trial); a run that ended in an error stays, as
    a failure. The time limit is read from the ``settings.json`` beside the file, if any.
    """
    sets = []
    for spec in specs:
        path = Path(spec["path"])
        if not path.is_absolute():
            path = Path(base_dir) / path
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no results file for {spec['label']!r}")
        rows = list(latest_rows(read_results(path)).values())
        method, dataset = split_label(spec["label"])
        sets.append(
            ResultSet(
                label=spec["label"],
                method=spec.get("method", method),
                dataset=str(spec.get("dataset", dataset)),
                path=path,
                rows=rows,
                time_limit=_time_limit(path.parent),
            )
        )
    return sets


def _time_limit(folder: Path) -> float | None:
    settings = folder / "settings.json"
    if not settings.is_file():
        return None
    try:
        return float(json.loads(settings.read_text())["time_limit"])
    except (ValueError, KeyError, TypeError):
        return None


# --------------------------------------------------------------------------- tables


def _ordered(values: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(values))


def _dataset_order(datasets: Iterable[str]) -> list[str]:
    """Numeric datasets ("0.4", "1.0", "2.0") ascending, else in order of appearance."""
    datasets = _ordered(datasets)
    try:
        return sorted(datasets, key=float)
    except ValueError:
        return datasets


def table_one(result_sets: Sequence[ResultSet]) -> dict[str, dict[str, TimeEntry]]:
    """Table I: ``{method: {dataset: TimeEntry}}`` in order of first appearance."""
    table: dict[str, dict[str, TimeEntry]] = {}
    for result_set in result_sets:
        table.setdefault(result_set.method, {})[result_set.dataset] = result_set.time_entry
    return table


def table_markdown(result_sets: Sequence[ResultSet], value: str = "time") -> str:
    """Methods x datasets as a Markdown table.

    ``value``: ``"time"`` (Table I: mean ± std s, ∞ where most runs fail),
    ``"success"`` (success rate) or ``"score"`` (BARN score). Missing cells read "-".
    """
    if value not in ("time", "success", "score"):
        raise ValueError(f"value must be 'time', 'success' or 'score', got {value!r}")
    methods = _ordered(s.method for s in result_sets)
    datasets = _dataset_order(s.dataset for s in result_sets)
    cells = {(s.method, s.dataset): s for s in result_sets}
    lines = [
        "| " + " | ".join(["method", *datasets]) + " |",
        "|" + "---|" * (len(datasets) + 1),
    ]
    for method in methods:
        row = [method]
        for dataset in datasets:
            result_set = cells.get((method, dataset))
            row.append("-" if result_set is None else _cell(result_set, value))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _cell(result_set: ResultSet, value: str) -> str:
    if value == "time":
        return result_set.time_entry.format()
    summary = result_set.summary
    number = summary["success_rate"] if value == "success" else summary["barn_score"]
    return "-" if number is None else f"{number:.3f}"


def summary_markdown(result_sets: Sequence[ResultSet]) -> str:
    """One row per result set: runs, worlds, success / collision / timeout rates, time
    over successes (Table I entry) and BARN score."""
    header = "| label | runs | worlds | success | collision | timeout | time (s) | BARN score |"
    lines = [header, "|---|---|---|---|---|---|---|---|"]
    for result_set in result_sets:
        s = result_set.summary

        def rate(key: str, s: dict = s) -> str:
            return "-" if s[key] is None else f"{s[key]:.3f}"

        lines.append(
            f"| {result_set.label} | {s['runs']} | {s['worlds']} | {rate('success_rate')} "
            f"| {rate('collision_rate')} | {rate('timeout_rate')} | {s['paper_time']} "
            f"| {rate('barn_score')} |"
        )
    return "\n".join(lines) + "\n"


def save_tables(result_sets: Sequence[ResultSet], path: str | os.PathLike) -> Path:
    """Write Table I, the success-rate and BARN-score tables and the summary to one
    Markdown file (atomically)."""
    text = "\n".join(
        [
            "## Table I: traversal time (mean ± std over successful runs; ∞: most runs fail)",
            "",
            table_markdown(result_sets, "time"),
            "## Success rate",
            "",
            table_markdown(result_sets, "success"),
            "## BARN score (mean over worlds of the mean over runs)",
            "",
            table_markdown(result_sets, "score"),
            "## Per result set",
            "",
            summary_markdown(result_sets),
        ]
    )
    atomic_write_text(path, text)
    return Path(path)


# --------------------------------------------------------------------------- Fig. 5


def world_order(reference: ResultSet, others: Sequence[ResultSet] = ()) -> list[int]:
    """Worlds by increasing mean time of ``reference``; worlds it never solved (and
    worlds only ``others`` ran) last, by index."""
    times = per_world_mean_time(reference.rows)
    solved = sorted((w for w, t in times.items() if not math.isnan(t)), key=lambda w: times[w])
    rest = {w for s in [reference, *others] for w in per_world_mean_time(s.rows)} - set(solved)
    return solved + sorted(rest)


def trend_line(ranks: np.ndarray, times: np.ndarray) -> tuple[float, float] | None:
    """Least-squares line ``time = slope * rank + intercept``; None under two points."""
    finite = np.isfinite(times)
    if finite.sum() < 2:
        return None
    slope, intercept = np.polyfit(ranks[finite], times[finite], 1)
    return float(slope), float(intercept)


def plot_per_world_times(
    result_sets: Sequence[ResultSet],
    reference: str | None = None,
    time_cap: float | None = None,
    ax=None,
):
    """Fig. 5: per-world mean traversal time of each result set, log y axis.

    Args:
        reference: label of the set whose times order the worlds (default: the first
            whose method is DWA, else the first set).
        time_cap: where worlds without a successful run are drawn (crosses, left out of
            the trend); default the sets' time limit, else the longest time seen.

    Returns:
        The matplotlib Figure.
    """
    import matplotlib.pyplot as plt
    from matplotlib import ticker

    if not result_sets:
        raise ValueError("no result sets to plot")
    by_label = {s.label: s for s in result_sets}
    if reference is None:
        reference = next((s.label for s in result_sets if s.method == "DWA"), result_sets[0].label)
    if reference not in by_label:
        raise ValueError(f"reference {reference!r} is not one of {list(by_label)}")
    order = world_order(by_label[reference], result_sets)
    rank_of = {world: rank for rank, world in enumerate(order)}
    per_world = {s.label: per_world_mean_time(s.rows) for s in result_sets}
    if time_cap is None:
        limits = [s.time_limit for s in result_sets if s.time_limit is not None]
        seen = [t for times in per_world.values() for t in times.values() if math.isfinite(t)]
        time_cap = max(limits) if limits else (max(seen) if seen else 1.0)

    if ax is None:
        figure, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    else:
        figure = ax.figure
    ranks_all = np.arange(len(order), dtype=float)
    used_colours: set[str] = set()
    for index, result_set in enumerate(result_sets):
        colour = METHOD_COLOURS.get(result_set.method, f"C{index}")
        # A second dataset of one method, or a fallback that another set already took.
        spare = (f"C{(index + k) % 10}" for k in range(4, 14))
        while colour in used_colours:
            colour = next(spare)
        used_colours.add(colour)
        times = per_world[result_set.label]
        worlds = [w for w in order if w in times]
        ranks = np.array([rank_of[w] for w in worlds], dtype=float)
        values = np.array([times[w] for w in worlds], dtype=float)
        solved = np.isfinite(values)
        ax.scatter(
            ranks[solved], values[solved], s=10, color=colour, alpha=0.7, label=result_set.label
        )
        if (~solved).any():
            ax.scatter(
                ranks[~solved],
                np.full((~solved).sum(), time_cap),
                s=14,
                marker="x",
                color=colour,
                alpha=0.7,
            )
        line = trend_line(ranks, values)
        if line is not None:
            fitted = line[0] * ranks_all + line[1]
            visible = fitted > 0  # a log axis cannot show a trend below zero
            ax.plot(
                ranks_all[visible],
                fitted[visible],
                color=colour,
                linewidth=2,
                label=f"{result_set.label}: least-squares trend line",
            )
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(ticker.FuncFormatter(_minor_log_label))
    # Name the worlds on the axis (every k-th where there are many).
    every = max(1, math.ceil(len(order) / 30))
    ax.set_xticks(ranks_all[::every], [str(w) for w in order[::every]], fontsize=7)
    if every > 1 or len(order) > 12:
        ax.tick_params(axis="x", labelrotation=90)
    ax.set_xlabel(f"BARN world index, ordered by {reference}'s mean traversal time")
    ax.set_ylabel("mean traversal time (s)")
    ax.set_title(f"Per-world traversal time (x: no successful run, drawn at {time_cap:g} s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return figure


def _minor_log_label(value: float, _position: int) -> str:
    """Label the 2 and 5 minor ticks of a log axis (e.g. 20, 50), leave the rest blank."""
    leading = value / 10 ** math.floor(math.log10(value) + 1e-9)
    return f"{value:g}" if round(leading) in (2, 5) and abs(leading - round(leading)) < 1e-6 else ""


def save_figure(figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Save ``figure`` atomically (format from the suffix)."""
    atomic_savefig(figure, path, dpi=dpi)
    return Path(path)
