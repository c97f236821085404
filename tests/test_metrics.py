"""BARN scores, traversal clocks and summaries against hand computations."""

import math

import numpy as np
import pytest

from lflh_drake.metrics import (
    barn_score,
    clock_start_time,
    first_crossing_time,
    path_length,
    per_world_mean_time,
    summarize_runs,
    traversal_time_entry,
)

# --------------------------------------------------------------------------- score


def test_score_is_half_within_twice_the_optimal_time():
    assert barn_score(True, 7.0, optimal_time=5.0) == 0.5  # T = 1.4 OT -> clipped to 2 OT
    assert barn_score(True, 10.0, optimal_time=5.0) == 0.5  # exactly 2 OT


def test_score_between_the_clips_is_ot_over_t():
    assert barn_score(True, 20.0, optimal_time=5.0) == pytest.approx(0.25)
    assert barn_score(True, 25.0, optimal_time=5.0) == pytest.approx(0.2)


def test_score_is_an_eighth_past_eight_optimal_times():
    assert barn_score(True, 40.0, optimal_time=5.0) == pytest.approx(0.125)
    assert barn_score(True, 99.0, optimal_time=5.0) == pytest.approx(0.125)


def test_failed_runs_score_zero_whatever_their_time():
    assert barn_score(False, 7.0, optimal_time=5.0) == 0.0
    assert barn_score(False, math.nan, optimal_time=5.0) == 0.0


def test_2022_rules_clip_at_four_optimal_times():
    assert barn_score(True, 7.0, optimal_time=5.0, clip_low=4.0) == pytest.approx(0.25)


def test_score_rejects_bad_input():
    with pytest.raises(ValueError, match="optimal_time"):
        barn_score(True, 7.0, optimal_time=0.0)
    with pytest.raises(ValueError, match="finite time"):
        barn_score(True, math.nan, optimal_time=5.0)


# --------------------------------------------------------------------------- clocks


def test_clock_starts_when_the_robot_has_moved_a_tenth_of_a_metre():
    # At rest for 1 s, then 1 m/s along y: 0.1 m is reached at t = 1.1 s.
    times = np.arange(0.0, 2.0, 0.02)
    y = np.maximum(times - 1.0, 0.0)
    positions = np.stack([np.full_like(y, -2.25), 3.0 + y], axis=1)
    assert clock_start_time(times, positions) == pytest.approx(1.1)


def test_clock_never_starts_for_a_robot_at_rest():
    times = np.arange(0.0, 1.0, 0.1)
    assert math.isnan(clock_start_time(times, np.zeros((10, 2))))


def test_crossing_is_interpolated_between_samples():
    assert first_crossing_time([0.0, 1.0], [0.0, 4.0], 1.0, rising=True) == pytest.approx(0.25)
    assert first_crossing_time([0.0, 2.0], [3.0, 1.0], 2.0, rising=False) == pytest.approx(1.0)
    assert math.isnan(first_crossing_time([0.0, 1.0], [0.0, 0.5], 1.0, rising=True))


def test_path_length_of_a_right_angle():
    assert path_length([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]) == pytest.approx(7.0)
    assert path_length([[1.0, 1.0]]) == 0.0


# --------------------------------------------------------------------------- Table I


def test_table_entry_is_mean_and_population_std_of_successes():
    entry = traversal_time_entry([True, True, False], [6.0, 10.0, math.nan])
    assert (entry.mean, entry.std) == pytest.approx((8.0, 2.0))
    assert entry.success_rate == pytest.approx(2 / 3)
    assert entry.format() == "8.0 ± 2.0"


def test_table_entry_is_infinite_when_most_runs_fail():
    entry = traversal_time_entry([True, False, False], [6.0, math.nan, math.nan])
    assert entry.is_infinite and entry.format() == "∞"
    # Exactly half failed is not "most".
    assert not traversal_time_entry([True, False], [6.0, math.nan]).is_infinite


def test_table_entry_without_runs_is_a_dash():
    assert traversal_time_entry([], []).format() == "-"


# --------------------------------------------------------------------------- summaries


def _run(world, success, time_s=math.nan, score=0.0, collision=False, timeout=False, error=""):
    return {
        "world": world,
        "success": success,
        "collision": collision,
        "timeout": timeout,
        "time_s": time_s,
        "score": score,
        "error": error,
    }


def test_summary_by_hand():
    runs = [
        _run(0, True, 10.0, 0.5),
        _run(0, True, 20.0, 0.3),
        _run(1, False, 3.0, 0.0, collision=True),
        _run(1, True, 30.0, 0.2),
        _run(2, False, 100.0, 0.0, timeout=True),
        _run(2, None, error="RuntimeError: boom"),  # a failure with score 0
    ]
    summary = summarize_runs(runs)
    assert summary["runs"] == 6 and summary["valid_runs"] == 5 and summary["errors"] == 1
    assert summary["successes"] == 3 and summary["collisions"] == 1 and summary["timeouts"] == 1
    assert summary["worlds"] == 3
    assert summary["success_rate"] == pytest.approx(0.5)
    assert summary["collision_rate"] == pytest.approx(1 / 6)
    assert summary["error_rate"] == pytest.approx(1 / 6)
    assert summary["time_mean_s"] == pytest.approx(20.0)
    assert summary["time_std_s"] == pytest.approx(np.std([10.0, 20.0, 30.0]))
    # Mean over worlds of the mean over runs: (0.4 + 0.1 + (0.0 + 0.0) / 2) / 3.
    assert summary["barn_score"] == pytest.approx(0.5 / 3)
    assert summary["paper_time"] == "20.0 ± 8.2"


def test_a_world_whose_runs_all_errored_stays_in_the_denominator():
    summary = summarize_runs([_run(0, None, error="x"), _run(1, True, 10.0, 0.5)])
    assert summary["worlds"] == 2 and summary["errors"] == 1
    assert summary["success_rate"] == 0.5 and summary["barn_score"] == pytest.approx(0.25)
    # Most runs errored: the Table I cell is infinite, as for any failure.
    summary = summarize_runs(
        [_run(0, None, error="x"), _run(0, None, error="y"), _run(1, True, 9.0)]
    )
    assert summary["paper_time_infinite"] and summary["success_rate"] == pytest.approx(1 / 3)
    assert per_world_mean_time([_run(0, None, error="x")]) == {
        0: pytest.approx(math.nan, nan_ok=True)
    }


def test_summary_means_the_branch_shares():
    runs = [
        {**_run(0, True, 10.0, 0.5), "share_steps_network": 0.8, "share_steps_turn": 0.2},
        {**_run(1, True, 10.0, 0.5), "share_steps_network": 0.6, "share_steps_turn": math.nan},
    ]
    shares = summarize_runs(runs)["branch_shares"]
    assert shares == {"share_steps_network": pytest.approx(0.7), "share_steps_turn": 0.2}


def test_summary_of_no_runs_has_no_rates():
    summary = summarize_runs([])
    assert summary["success_rate"] is None and summary["barn_score"] is None


def test_per_world_mean_time_uses_successes_only():
    runs = [_run(0, True, 10.0), _run(0, False, 2.0), _run(0, True, 12.0), _run(1, False, 5.0)]
    times = per_world_mean_time(runs)
    assert times[0] == pytest.approx(11.0) and math.isnan(times[1])
