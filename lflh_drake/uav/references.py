"""Reference trajectories for the SE(3) controller: cubic Hermite splines through sampled
positions and velocities, and the straight-line minimum-jerk flight to a point.

The controller's ``reference`` input is a pydrake ``Trajectory`` of p_W (3 rows) against
absolute simulation time; both builders here return ``PiecewisePolynomial``s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pydrake.trajectories import PiecewisePolynomial

# Duration of a rest-to-rest minimum-jerk move over distance d: peak speed 15/8 d/T,
# peak acceleration 10 / sqrt(3) d/T^2.
_PEAK_SPEED_FACTOR = 15.0 / 8.0
_PEAK_ACCELERATION_FACTOR = 10.0 / np.sqrt(3.0)


def hermite_reference(times: ArrayLike, p_W: ArrayLike, v_W: ArrayLike) -> PiecewisePolynomial:
    """The cubic Hermite spline through positions p_W (K, 3) with velocities v_W (K, 3)
    at ``times`` (K,), increasing.

    Where each step of p is the trapezoid of v (p_{i+1} - p_i = h (v_i + v_{i+1}) / 2),
    the cubic of each interval is a parabola: v is then linear between the knots, so |v|
    never exceeds its value at a knot and |a| = |v_{i+1} - v_i| / h.
    """
    return PiecewisePolynomial.CubicHermite(
        np.asarray(times, dtype=float),
        np.asarray(p_W, dtype=float).T,
        np.asarray(v_W, dtype=float).T,
    )


def _quintic_coefficients(
    p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray, duration: float
) -> np.ndarray:
    """(6, 3) coefficients c_k of p(s) = sum c_k s^k, s in [0, T], from (p0, v0, a0) to
    (p1, 0, 0): the minimum-jerk polynomial with those boundary conditions."""
    T = duration
    delta = p1 - p0 - v0 * T - 0.5 * a0 * T**2
    # Solve for c3, c4, c5 from p(T) = p1, p'(T) = 0, p''(T) = 0.
    matrix = np.array(
        [[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]]
    )
    rhs = np.stack([delta, -v0 - a0 * T, -a0])
    high = np.linalg.solve(matrix, rhs)
    return np.vstack([p0, v0, 0.5 * a0, high])


def _evaluate(coefficients: np.ndarray, s: np.ndarray, order: int) -> np.ndarray:
    """The ``order``-th derivative of the polynomial at s (K,), shape (K, 3)."""
    powers = np.arange(6)
    factors = np.ones(6)
    for k in range(order):
        factors = factors * np.maximum(powers - k, 0)
    exponents = np.maximum(powers - order, 0)
    return (
        factors[:, None, None]
        * coefficients[:, None, :]
        * s[None, :, None] ** exponents[:, None, None]
    ).sum(0)


def minimum_jerk_to_point(
    t0: float,
    p0: ArrayLike,
    v0: ArrayLike,
    a0: ArrayLike,
    p1: ArrayLike,
    max_speed: float,
    max_acceleration: float,
    knot_period: float = 0.05,
) -> PiecewisePolynomial:
    """The quintic minimum-jerk flight from (p0, v0, a0) at time t0 to rest at p1.

    Its duration is the shortest, on a 10 % grid from the rest-to-rest estimate, whose
    speed and acceleration (sampled at every knot and between) stay within the limits
    (the start state must respect them). Returned as a Hermite spline through the
    quintic's positions and velocities every ``knot_period`` s.
    """
    p0, v0, a0, p1 = (np.asarray(x, dtype=float).reshape(3) for x in (p0, v0, a0, p1))
    distance = float(np.linalg.norm(p1 - p0))
    duration = max(
        _PEAK_SPEED_FACTOR * distance / max_speed,
        np.sqrt(_PEAK_ACCELERATION_FACTOR * distance / max_acceleration),
        2.0 * float(np.linalg.norm(v0)) / max_acceleration,
        knot_period,
    )
    for _ in range(60):
        knots = max(int(np.ceil(duration / knot_period)), 1)
        duration = knots * knot_period
        coefficients = _quintic_coefficients(p0, v0, a0, p1, duration)
        dense = np.linspace(0.0, duration, 4 * knots + 1)
        speed = np.linalg.norm(_evaluate(coefficients, dense, 1), axis=1).max()
        acceleration = np.linalg.norm(_evaluate(coefficients, dense, 2), axis=1).max()
        if speed <= max_speed and acceleration <= max_acceleration:
            break
        duration *= 1.1
    s = np.linspace(0.0, duration, knots + 1)
    return hermite_reference(t0 + s, _evaluate(coefficients, s, 0), _evaluate(coefficients, s, 1))
