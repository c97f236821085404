"""Navigation metrics: the BARN Challenge score, traversal clocks and result summaries.

Plain functions over numbers and arrays, shared by the closed-loop diagram (one run), the
``lflh evaluate`` command (a results table) and the analysis notebook (Table I, Fig. 5).

BARN Challenge (current rules): a run's score is ``success * OT / clip(T, 2 OT, 8 OT)``,
with OT the world's optimal time (reference path length / 2 m/s) and T the traversal time,
whose clock starts when the robot has moved 0.1 m from its start; the maximum is 0.5.
The final score is the mean over worlds of the mean over each world's runs (the 2022-23
rules clipped at 4 OT instead: ``clip_low=4.0``, maximum 0.25).

LfLH paper (Table I): mean +- std traversal time over all trials, reported as infinity
when the planner fails most trials.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

CLOCK_START_DISTANCE = 0.1  # m the robot moves before the traversal clock starts
SCORE_CLIP_LOW = 2.0  # T is clipped to [2 OT, 8 OT] (2022-23 rules: 4 OT)
SCORE_CLIP_HIGH = 8.0


def barn_score(
    success: bool,
    time_s: float,
    optimal_time: float,
    clip_low: float = SCORE_CLIP_LOW,
    clip_high: float = SCORE_CLIP_HIGH,
) -> float:
    """One run's BARN Challenge score ``success * OT / clip(T, clip_low OT, clip_high OT)``.

    A failed run scores 0 whatever its time; a successful run needs a finite ``time_s``.
    """
    if not optimal_time > 0.0:
        raise ValueError(f"optimal_time must be > 0, got {optimal_time}")
    if not 0.0 < clip_low <= clip_high:
        raise ValueError(f"need 0 < clip_low <= clip_high, got {clip_low}, {clip_high}")
    if not success:
        return 0.0
    if not np.isfinite(time_s) or time_s < 0.0:
        raise ValueError(f"a successful run needs a finite time >= 0, got {time_s}")
    clipped = min(max(time_s, clip_low * optimal_time), clip_high * optimal_time)
    return float(optimal_time / clipped)


def clock_start_time(
    times: ArrayLike, positions_xy: ArrayLike, distance: float = CLOCK_START_DISTANCE
) -> float:
    """When the robot first is ``distance`` (m) from its first position; NaN if never.

    ``times`` (T,) s, ``positions_xy`` (T, 2) m. The crossing is interpolated linearly
    between the samples around it.
    """
    times = np.asarray(times, dtype=float)
    positions_xy = np.asarray(positions_xy, dtype=float)
    if (
        positions_xy.ndim != 2
        or positions_xy.shape[1] != 2
        or times.shape != positions_xy.shape[:1]
    ):
        raise ValueError(
            f"need times (T,) and positions_xy (T, 2), got {times.shape}, {positions_xy.shape}"
        )
    if times.size == 0:
        return math.nan
    moved = np.linalg.norm(positions_xy - positions_xy[0], axis=1)
    return first_crossing_time(times, moved, distance, rising=True)


def first_crossing_time(times: ArrayLike, values: ArrayLike, level: float, rising: bool) -> float:
    """First time ``values`` reach ``level`` (rising: from below), interpolated; NaN if never."""
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    reached = values >= level if rising else values <= level
    hits = np.flatnonzero(reached)
    if hits.size == 0:
        return math.nan
    i = int(hits[0])
    if i == 0:
        return float(times[0])
    return interpolate_crossing(times[i - 1], values[i - 1], times[i], values[i], level)


def interpolate_crossing(t0: float, value0: float, t1: float, value1: float, level: float) -> float:
    """Time at which a linear ramp from (t0, value0) to (t1, value1) passes ``level``."""
    if value1 == value0:
        return float(t1)
    fraction = min(max((level - value0) / (value1 - value0), 0.0), 1.0)
    return float(t0 + fraction * (t1 - t0))


def path_length(positions_xy: ArrayLike) -> float:
    """Length (m) of the polyline through ``positions_xy`` (T, 2)."""
    positions_xy = np.asarray(positions_xy, dtype=float)
    if positions_xy.ndim != 2 or positions_xy.shape[1] != 2:
        raise ValueError(f"positions_xy must have shape (T, 2), got {positions_xy.shape}")
    if positions_xy.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(positions_xy, axis=0), axis=1).sum())


def success_weighted_path_length(
    success: ArrayLike, shortest: ArrayLike, flown: ArrayLike
) -> float:
    """SPL (Anderson et al. 2018): (1/K) sum_i S_i l_i / max(p_i, l_i) over K attempts.

    ``success`` (K,) 0/1, ``shortest`` (K,) the shortest path l_i (m; > 0 and finite
    where S_i = 1, ignored elsewhere), ``flown`` (K,) the path flown p_i (m, >= 0). A
    flight shorter than l_i (a shortcut l_i's search did not allow) scores 1, not more.
    NaN for K = 0.
    """
    success = np.asarray(success, dtype=bool).reshape(-1)
    shortest = np.asarray(shortest, dtype=float).reshape(-1)
    flown = np.asarray(flown, dtype=float).reshape(-1)
    if not success.shape == shortest.shape == flown.shape:
        raise ValueError(
            f"need success, shortest and flown of one length, got {success.shape}, "
            f"{shortest.shape}, {flown.shape}"
        )
    if success.size == 0:
        return math.nan
    reached = shortest[success]
    if not np.all(np.isfinite(reached) & (reached > 0.0)):
        raise ValueError("a successful attempt needs a finite shortest path > 0")
    if not np.all(flown >= 0.0):
        raise ValueError("flown path lengths must be >= 0")
    ratios = reached / np.maximum(flown[success], reached)
    return float(ratios.sum() / success.size)


# --------------------------------------------------------------------------- summaries


class TimeEntry(NamedTuple):
    """A Table I cell: mean and std of traversal time (s), or infinite when most runs fail."""

    mean: float
    std: float
    success_rate: float
    runs: int

    @property
    def is_infinite(self) -> bool:
        return math.isinf(self.mean)

    def format(self, digits: int = 1) -> str:
        """``"8.1 ± 5.4"``, or ``"∞"`` (and ``"-"`` for no runs)."""
        if self.runs == 0:
            return "-"
        if self.is_infinite:
            return "∞"
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"


def traversal_time_entry(
    successes: ArrayLike, times_s: ArrayLike, majority: float = 0.5
) -> TimeEntry:
    """The paper's Table I entry: mean +- std (population std) of the successful runs' times.

    Reported as infinity (mean = std = inf) when the failed fraction exceeds ``majority``
    ("fails in most of the trials"); an exact half still gets a number.
    """
    successes = np.asarray(successes, dtype=bool)
    times_s = np.asarray(times_s, dtype=float)
    if successes.shape != times_s.shape or successes.ndim != 1:
        raise ValueError(
            f"successes and times_s must be 1D of one length, got {successes.shape}, "
            f"{times_s.shape}"
        )
    runs = int(successes.size)
    if runs == 0:
        return TimeEntry(math.nan, math.nan, math.nan, 0)
    rate = float(successes.mean())
    if 1.0 - rate > majority:
        return TimeEntry(math.inf, math.inf, rate, runs)
    successful = times_s[successes]
    if not np.isfinite(successful).all():
        raise ValueError("every successful run needs a finite time")
    return TimeEntry(float(successful.mean()), float(successful.std()), rate, runs)


def run_succeeded(run: Mapping) -> bool:
    """Whether a run record is a success: a run whose simulation raised never is."""
    return not run.get("error") and bool(run.get("success"))


def summarize_runs(runs: Iterable[Mapping]) -> dict:
    """Summary of run records (mappings with ``world``, ``success``, ``collision``,
    ``timeout``, ``time_s``, ``score`` and optionally ``error`` and ``share_*`` columns).

    Every run counts: one with an ``error`` (the simulation itself failed) is a failure
    with score 0 in every rate and in the BARN score, so a world whose runs all errored
    stays in the denominator. Returns a JSON-ready dict: ``runs``, ``valid_runs`` (runs
    without error), ``errors``, ``successes``, ``collisions``, ``timeouts``, ``worlds``,
    ``success_rate``, ``collision_rate``, ``timeout_rate``, ``error_rate``,
    ``time_mean_s`` / ``time_std_s`` (over successes, population std; None without
    successes), ``barn_score`` (mean over worlds of the mean score over the world's runs),
    ``paper_time`` (the Table I entry as text), ``paper_time_infinite``, and
    ``branch_shares``: the mean of each ``share_*`` column over the runs that have it.
    """
    runs = list(runs)
    count = len(runs)
    successes = np.array([run_succeeded(run) for run in runs], dtype=bool)
    times = np.array(
        [float(run["time_s"]) if ok else math.nan for run, ok in zip(runs, successes, strict=True)],
        dtype=float,
    )
    scores_by_world: dict[int, list[float]] = defaultdict(list)
    for run, ok in zip(runs, successes, strict=True):
        scores_by_world[int(run["world"])].append(float(run["score"]) if ok else 0.0)
    errors = sum(bool(run.get("error")) for run in runs)

    def outcome_count(key: str) -> int:
        return sum(bool(run.get(key)) and not run.get("error") for run in runs)

    def rate(number: int) -> float | None:
        return number / count if count else None

    entry = traversal_time_entry(successes, times)
    successful_times = times[successes]
    collisions, timeouts = outcome_count("collision"), outcome_count("timeout")
    return {
        "runs": count,
        "valid_runs": count - errors,
        "errors": errors,
        "successes": int(successes.sum()),
        "collisions": collisions,
        "timeouts": timeouts,
        "worlds": len(scores_by_world),
        "success_rate": rate(int(successes.sum())),
        "collision_rate": rate(collisions),
        "timeout_rate": rate(timeouts),
        "error_rate": rate(errors),
        "time_mean_s": float(successful_times.mean()) if successful_times.size else None,
        "time_std_s": float(successful_times.std()) if successful_times.size else None,
        "barn_score": (
            float(np.mean([np.mean(s) for s in scores_by_world.values()]))
            if scores_by_world
            else None
        ),
        "paper_time": entry.format(),
        "paper_time_infinite": bool(entry.is_infinite),
        "branch_shares": mean_shares(runs),
    }


def mean_shares(runs: Iterable[Mapping]) -> dict[str, float]:
    """Mean of each ``share_*`` column over the runs where it is a number."""
    values: dict[str, list[float]] = defaultdict(list)
    for run in runs:
        for key, value in run.items():
            if key.startswith("share_") and isinstance(value, float) and math.isfinite(value):
                values[key].append(value)
    return {key: float(np.mean(v)) for key, v in values.items()}


def per_world_mean_time(runs: Iterable[Mapping]) -> dict[int, float]:
    """Mean traversal time (s) of each world's successful runs; NaN where none succeeded
    (a run that ended in an error is a failure)."""
    times: dict[int, list[float]] = defaultdict(list)
    for run in runs:
        world_times = times[int(run["world"])]
        if run_succeeded(run):
            world_times.append(float(run["time_s"]))
    return {world: float(np.mean(t)) if t else math.nan for world, t in sorted(times.items())}
