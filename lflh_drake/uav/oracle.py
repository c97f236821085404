"""An oracle planner for the quadrotor: the true forest's shortest path, flown smoothly.

It is no baseline (it sees the whole forest, not a camera): it exercises the evaluation
harness with a planner that should reach nearly every goal, and bounds what a planner can
score. A plan is the path of :func:`lflh_drake.uav.paths.shortest_path` in the flight
plane of the sphere radius plus a safety margin (where the goal is reachable in it; else
in planes of smaller margins, down to none), resampled every ``spacing`` m and timed by
a trapezoidal speed profile (``speed``, ``acceleration``) from the current reference
speed down to rest at the goal; a C2 cubic spline through those timed points is the
reference (its corners are rounded, which the margin absorbs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.uav.paths import FlightPlane, shortest_path


@dataclass(frozen=True)
class OracleConfig:
    """Flight of the oracle planner (m, m/s, m/s^2, s)."""

    margins: tuple[float, ...] = (0.15, 0.0)  # added to the sphere radius, tried in turn
    speed: float = 1.5  # cruise speed along the path
    acceleration: float = 1.0  # along the path, speeding up and braking
    spacing: float = 0.25  # between the spline's knots along the path
    check_period: float = 0.1  # how often the goal input is checked for a change

    def __post_init__(self) -> None:
        for name in ("speed", "acceleration", "spacing", "check_period"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"OracleConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.margins or min(self.margins) < 0.0:
            raise ValueError(
                f"OracleConfig.margins must be >= 0 (one at least), got {self.margins}"
            )


def resample_polyline(points: ArrayLike, spacing: float) -> np.ndarray:
    """(M, D) points along the polyline (N, D), its ends kept, at most ``spacing`` apart
    and evenly spaced within each of its segments."""
    points = np.asarray(points, dtype=float)
    pieces = [points[:1]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        count = max(int(math.ceil(np.linalg.norm(b - a) / spacing)), 1)
        fractions = np.arange(1, count + 1) / count
        pieces.append(a + fractions[:, None] * (b - a))
    return np.vstack(pieces)


def trapezoid_times(
    arc_length: np.ndarray, start_speed: float, speed: float, acceleration: float
) -> np.ndarray:
    """Times (s, from 0) at the arc lengths (N,) (m, increasing from 0) of a profile
    that moves from ``start_speed`` toward ``speed`` and brakes to rest at the end, both
    at ``acceleration``; each step takes 2 ds / (v_k + v_k+1)."""
    total = arc_length[-1]
    start_speed = min(max(start_speed, 0.0), speed)
    v = np.minimum.reduce(
        [
            np.full(arc_length.shape, speed),
            np.sqrt(start_speed**2 + 2.0 * acceleration * arc_length),
            np.sqrt(2.0 * acceleration * np.maximum(total - arc_length, 0.0)),
        ]
    )
    steps = np.diff(arc_length)
    mean_speed = 0.5 * (v[:-1] + v[1:])
    return np.concatenate([[0.0], np.cumsum(steps / np.maximum(mean_speed, 1e-9))])


def oracle_reference(
    planes: Sequence[FlightPlane],
    p_W: ArrayLike,
    v_W: ArrayLike,
    goal_W: ArrayLike,
    time: float,
    config: OracleConfig,
) -> PiecewisePolynomial:
    """The reference (p_W against absolute time from ``time``) from p_W (3,) moving at
    v_W (3,) to rest at ``goal_W`` along the shortest path in the first of ``planes``
    where the goal is reachable from p_W; a point held at p_W if there is none (or the
    goal is already there)."""
    p_W = np.asarray(p_W, dtype=float).reshape(3)
    v_W = np.asarray(v_W, dtype=float).reshape(3)
    goal = np.asarray(goal_W, dtype=float).reshape(3)
    length = math.inf
    for plane in planes:
        reachable = plane.reachable_from(plane.nearest_free_centre(p_W))
        cell = plane.cell_of(goal)
        if np.all((cell >= 0) & (cell < reachable.shape)) and reachable[cell[0], cell[1]]:
            length, path = shortest_path(plane, p_W, goal, reachable)
            break
    if not math.isfinite(length) or length < config.spacing:
        return PiecewisePolynomial(p_W.reshape(3, 1))
    points = resample_polyline(path, config.spacing)
    points[0], points[-1] = p_W, goal
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    direction = (points[1] - points[0]) / max(arc[1], 1e-9)
    start_speed = float(max(v_W @ direction, 0.0))
    times = time + trapezoid_times(arc, start_speed, config.speed, config.acceleration)
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, points.T, v_W.reshape(3, 1), np.zeros((3, 1))
    )
