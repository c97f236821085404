"""Uniform cubic B-spline helpers against direct evaluation and finite differences."""

import numpy as np
import pytest
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.trajectories import BsplineTrajectory

from lflh_drake import bspline


def cox_de_boor_position(control_points: np.ndarray, knot_span: float, t: float) -> np.ndarray:
    """Position by the textbook segment formula, independent of sample_matrix."""
    segments = control_points.shape[0] - 3
    j = min(int(np.floor(t / knot_span)), segments - 1)
    s = t / knot_span - j
    weights = np.array(
        [(1 - s) ** 3, 3 * s**3 - 6 * s**2 + 4, -3 * s**3 + 3 * s**2 + 3 * s + 1, s**3]
    )
    return weights @ control_points[j : j + 4] / 6.0


@pytest.fixture
def spline() -> tuple[np.ndarray, float]:
    rng = np.random.default_rng(0)
    return rng.normal(size=(9, 3)), 0.3


def test_positions_match_segment_formula_and_drake(spline):
    control_points, knot_span = spline
    times = np.linspace(0.0, bspline.duration(9, knot_span), 41)
    positions = bspline.sample_matrix(times, 9, knot_span) @ control_points
    expected = np.array([cox_de_boor_position(control_points, knot_span, t) for t in times])
    np.testing.assert_allclose(positions, expected, atol=1e-12)
    basis = BsplineBasis(4, 9, KnotVectorType.kUniform, 0.0, bspline.duration(9, knot_span))
    drake = BsplineTrajectory(basis, [q.reshape(-1, 1) for q in control_points])
    np.testing.assert_allclose(positions, np.hstack([drake.value(t) for t in times]).T, atol=1e-12)


@pytest.mark.parametrize("derivative", [1, 2, 3])
def test_derivative_matrices_match_finite_differences(spline, derivative):
    control_points, knot_span = spline
    # Inside segments (the third derivative jumps at knots).
    times = np.array([0.05, 0.4, 0.77, 1.3, 1.75])
    h = 1e-4
    lower = bspline.sample_matrix(times - h, 9, knot_span, derivative - 1) @ control_points
    upper = bspline.sample_matrix(times + h, 9, knot_span, derivative - 1) @ control_points
    analytic = bspline.sample_matrix(times, 9, knot_span, derivative) @ control_points
    np.testing.assert_allclose(analytic, (upper - lower) / (2 * h), rtol=1e-6, atol=1e-6)


def test_start_control_points_reproduce_start_state():
    rng = np.random.default_rng(1)
    knot_span = 0.25
    start_state = rng.normal(size=(4, 3, 2))  # a batch of [p0, v0, a0]
    first_three = bspline.start_control_points(start_state, knot_span)
    for b in range(4):
        control_points = np.vstack([first_three[b], rng.normal(size=(3, 2))])
        at_zero = [
            bspline.sample_matrix(np.array([0.0]), 6, knot_span, k) @ control_points
            for k in range(3)
        ]
        np.testing.assert_allclose(np.vstack(at_zero), start_state[b], atol=1e-12)
    # Ego-Planner's formulas written out, e.g. Q1 = p0 - a0 dt^2 / 6.
    p0, v0, a0 = start_state[0]
    np.testing.assert_allclose(first_three[0, 0], p0 - v0 * knot_span + a0 * knot_span**2 / 3)
    np.testing.assert_allclose(first_three[0, 1], p0 - a0 * knot_span**2 / 6)
    np.testing.assert_allclose(first_three[0, 2], p0 + v0 * knot_span + a0 * knot_span**2 / 3)


def test_end_control_point_puts_the_end_at_the_goal(spline):
    control_points, knot_span = spline
    goal = np.array([1.0, -2.0, 0.5])
    control_points = control_points.copy()
    control_points[-1] = bspline.end_control_point(control_points[-3:-1], goal)
    end = bspline.sample_matrix(np.array([bspline.duration(9, knot_span)]), 9, knot_span)
    np.testing.assert_allclose(end @ control_points, goal[None], atol=1e-12)


def test_difference_matrix_gives_derivative_control_points(spline):
    control_points, knot_span = spline
    # The velocity of a cubic B-spline is a quadratic B-spline on the differences / dt, so
    # at a knot it is the mean of two neighbouring velocity control points.
    velocity_points = bspline.difference_matrix(9, 1) @ control_points / knot_span
    at_knot = bspline.sample_matrix(np.array([2 * knot_span]), 9, knot_span, 1) @ control_points
    np.testing.assert_allclose(at_knot[0], 0.5 * (velocity_points[2] + velocity_points[3]))
    jerk = bspline.difference_matrix(9, 3) @ control_points
    np.testing.assert_allclose(
        jerk[0],
        control_points[3] - 3 * control_points[2] + 3 * control_points[1] - control_points[0],
    )


def test_fit_recovers_a_spline_and_honours_the_pins(spline):
    control_points, knot_span = spline
    times = np.linspace(0.0, bspline.duration(9, knot_span), 60)
    positions = bspline.sample_matrix(times, 9, knot_span) @ control_points
    np.testing.assert_allclose(
        bspline.fit_control_points(times, positions, 9, knot_span), control_points, atol=1e-9
    )
    # Pinned to a different start and goal, the fit meets both exactly.
    start_state = np.array([[0.1, 0.0, 0.0], [1.0, 0.5, 0.0], [0.0, 0.0, 2.0]])
    goal = positions[-1] + 0.2
    pinned = bspline.fit_control_points(times, positions, 9, knot_span, start_state, goal)
    at_zero = np.vstack(
        [bspline.sample_matrix(times[:1], 9, knot_span, k) @ pinned for k in range(3)]
    )
    np.testing.assert_allclose(at_zero, start_state, atol=1e-12)
    np.testing.assert_allclose(
        bspline.sample_matrix(times[-1:], 9, knot_span) @ pinned, goal[None], atol=1e-12
    )


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="num_control_points"):
        bspline.sample_matrix(np.zeros(3), 3, 0.1)
    with pytest.raises(ValueError, match="knot_span"):
        bspline.sample_matrix(np.zeros(3), 5, -0.1)
    with pytest.raises(ValueError, match="times must lie"):
        bspline.sample_matrix(np.array([0.0, 0.5]), 5, 0.1)
    with pytest.raises(ValueError, match="start_state"):
        bspline.start_control_points(np.zeros((2, 2)), 0.1)
    with pytest.raises(ValueError, match="goal"):
        bspline.end_control_point(np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="positions"):
        bspline.fit_control_points(np.zeros(4), np.zeros((5, 2)), 5, 0.1)
