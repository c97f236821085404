"""Uniform cubic B-splines as linear maps of their control points.

A uniform cubic B-spline with control points Q_0 .. Q_{n-1} (each a point in R^D) and knot
span ``dt`` (s) runs for (n - 3) dt seconds. On segment j (t in [j dt, (j + 1) dt],
s = t / dt - j in [0, 1]) it is

    p(t) = [1, s, s^2, s^3] M [Q_j, Q_{j+1}, Q_{j+2}, Q_{j+3}]^T,

with M the basis matrix below. Position, velocity and acceleration at fixed times are
therefore fixed linear maps of Q: every sampler here returns such a matrix (rows: times,
columns: control points), so callers precompute it once and apply it with ``@`` to a numpy
(n, D) array or with ``casadi.mtimes`` to a symbolic one.

Ego-Planner (Zhou et al. 2020) pins the first three control points to the start state
(position p0, velocity v0, acceleration a0):

    Q0 = p0 - v0 dt + a0 dt^2 / 3,  Q1 = p0 - a0 dt^2 / 6,  Q2 = p0 + v0 dt + a0 dt^2 / 3,

which follows from p(0) = (Q0 + 4 Q1 + Q2) / 6, v(0) = (Q2 - Q0) / (2 dt) and
a(0) = (Q0 - 2 Q1 + Q2) / dt^2. The end position is p(T) = (Q_{n-3} + 4 Q_{n-2} + Q_{n-1})
/ 6, so pinning it to a goal g eliminates Q_{n-1} = 6 g - Q_{n-3} - 4 Q_{n-2}.

Units: times in s, positions in m; velocities m/s, accelerations m/s^2.
"""

from __future__ import annotations

import numpy as np

# p(s) = [1, s, s^2, s^3] @ BASIS @ [Q_j, .., Q_{j+3}] on one segment.
BASIS = (
    np.array(
        [
            [1.0, 4.0, 1.0, 0.0],
            [-3.0, 0.0, 3.0, 0.0],
            [3.0, -6.0, 3.0, 0.0],
            [-1.0, 3.0, -3.0, 1.0],
        ]
    )
    / 6.0
)


def _check_spline(num_control_points: int, knot_span: float) -> None:
    if int(num_control_points) != num_control_points or num_control_points < 4:
        raise ValueError(f"num_control_points must be an integer >= 4, got {num_control_points}")
    if not np.isfinite(knot_span) or knot_span <= 0.0:
        raise ValueError(f"knot_span must be a positive time in s, got {knot_span}")


def duration(num_control_points: int, knot_span: float) -> float:
    """Time (s) covered by a uniform cubic B-spline with these control points."""
    _check_spline(num_control_points, knot_span)
    return (num_control_points - 3) * knot_span


def sample_matrix(
    times: np.ndarray, num_control_points: int, knot_span: float, derivative: int = 0
) -> np.ndarray:
    """Matrix S (len(times), n) with S @ Q the spline's ``derivative``-th derivative at ``times``.

    Args:
        times: sample times (s), shape (T,), within [0, (n - 3) knot_span] (the end time is
            evaluated on the last segment at s = 1).
        num_control_points: n >= 4.
        knot_span: dt (s).
        derivative: 0 position, 1 velocity, 2 acceleration, 3 jerk.
    """
    _check_spline(num_control_points, knot_span)
    if derivative not in (0, 1, 2, 3):
        raise ValueError(f"derivative must be 0, 1, 2 or 3, got {derivative}")
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1:
        raise ValueError(f"times must have shape (T,), got {times.shape}")
    segments = num_control_points - 3
    end = segments * knot_span
    tolerance = 1e-9 * max(1.0, end)
    if np.any(times < -tolerance) or np.any(times > end + tolerance):
        raise ValueError(f"times must lie in [0, {end:.6g}] s, got [{times.min()}, {times.max()}]")
    scaled = np.clip(times / knot_span, 0.0, segments)
    segment = np.minimum(np.floor(scaled).astype(int), segments - 1)
    s = scaled - segment
    # d^k/ds^k of the monomials [1, s, s^2, s^3], then the chain rule ds/dt = 1 / dt.
    ones, zeros = np.ones_like(s), np.zeros_like(s)
    monomials = {
        0: [ones, s, s**2, s**3],
        1: [zeros, ones, 2.0 * s, 3.0 * s**2],
        2: [zeros, zeros, 2.0 * ones, 6.0 * s],
        3: [zeros, zeros, zeros, 6.0 * ones],
    }[derivative]
    weights = np.stack(monomials, axis=1) @ BASIS / knot_span**derivative
    matrix = np.zeros((times.shape[0], num_control_points))
    rows = np.arange(times.shape[0])
    for offset in range(4):
        matrix[rows, segment + offset] = weights[:, offset]
    return matrix


def difference_matrix(num_control_points: int, order: int) -> np.ndarray:
    """Matrix (n - order, n) of ``order``-th forward differences of the control points.

    Divided by knot_span**order, these are the control points of the spline's derivative
    (velocity: order 1, acceleration: 2); order 3 gives Ego-Planner's jerk residuals
    Q[i+3] - 3 Q[i+2] + 3 Q[i+1] - Q[i].
    """
    if order < 1 or order >= num_control_points:
        raise ValueError(f"order must be in [1, {num_control_points - 1}], got {order}")
    return np.diff(np.eye(num_control_points), n=order, axis=0)


def start_matrix(knot_span: float) -> np.ndarray:
    """Matrix (3, 3) with [Q0, Q1, Q2] = M @ [p0, v0, a0] (Ego-Planner's start points)."""
    _check_spline(4, knot_span)
    dt = knot_span
    return np.array(
        [
            [1.0, -dt, dt**2 / 3.0],
            [1.0, 0.0, -(dt**2) / 6.0],
            [1.0, dt, dt**2 / 3.0],
        ]
    )


def start_control_points(start_state: np.ndarray, knot_span: float) -> np.ndarray:
    """First three control points (..., 3, D) from start states (..., 3, D) = [p0, v0, a0]."""
    start_state = np.asarray(start_state, dtype=np.float64)
    if start_state.ndim < 2 or start_state.shape[-2] != 3:
        raise ValueError(
            f"start_state must have shape (..., 3, D) holding p0, v0, a0, got {start_state.shape}"
        )
    return start_matrix(knot_span) @ start_state


def end_control_point(second_to_last_two: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Q_{n-1} that puts the spline's end at ``goal``: 6 g - Q_{n-3} - 4 Q_{n-2}.

    Args:
        second_to_last_two: (..., 2, D) control points [Q_{n-3}, Q_{n-2}].
        goal: (..., D) end position (m).
    """
    pair = np.asarray(second_to_last_two, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    if pair.ndim < 2 or pair.shape[-2] != 2 or goal.shape != pair.shape[:-2] + pair.shape[-1:]:
        raise ValueError(
            "second_to_last_two must have shape (..., 2, D) and goal (..., D), got "
            f"{pair.shape} and {goal.shape}"
        )
    return 6.0 * goal - pair[..., 0, :] - 4.0 * pair[..., 1, :]


def fit_control_points(
    times: np.ndarray,
    positions: np.ndarray,
    num_control_points: int,
    knot_span: float,
    start_state: np.ndarray | None = None,
    goal: np.ndarray | None = None,
) -> np.ndarray:
    """Least-squares control points (n, D) whose spline passes closest to ``positions``.

    Args:
        times: (T,) sample times (s).
        positions: (T, D) sampled positions (m).
        num_control_points, knot_span: the spline.
        start_state: optional (3, D) [p0, v0, a0]; pins Q0..Q2 exactly.
        goal: optional (D,) end position; pins p(T) exactly (Q_{n-1} eliminated).

    With both pins this is the best any Ego-Planner-style plan with the same start, goal
    and knots can do: the floor under a decoder's reconstruction error.
    """
    times = np.asarray(times, dtype=np.float64)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[0] != times.shape[0]:
        raise ValueError(
            f"positions must have shape ({times.shape[0]}, D) like times, got {positions.shape}"
        )
    n, dim = num_control_points, positions.shape[1]
    sampler = sample_matrix(times, n, knot_span)
    # Q = free_map @ z + fixed: z holds the unpinned control points.
    free_map = np.eye(n)
    fixed = np.zeros((n, dim))
    first_free, last_free = 0, n
    if start_state is not None:
        start_state = np.asarray(start_state, dtype=np.float64)
        if start_state.shape != (3, dim):
            raise ValueError(f"start_state must have shape (3, {dim}), got {start_state.shape}")
        fixed[:3] = start_control_points(start_state, knot_span)
        first_free = 3
    if goal is not None:
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (dim,):
            raise ValueError(f"goal must have shape ({dim},), got {goal.shape}")
        # Q_{n-1} = 6 g - Q_{n-3} - 4 Q_{n-2}.
        free_map[n - 1] = -free_map[n - 3] - 4.0 * free_map[n - 2]
        fixed[n - 1] = 6.0 * goal - fixed[n - 3] - 4.0 * fixed[n - 2]
        last_free = n - 1
    if last_free - first_free < 1:
        raise ValueError("no free control points left to fit")
    free_map = free_map[:, first_free:last_free]
    design = sampler @ free_map
    free, *_ = np.linalg.lstsq(design, positions - sampler @ fixed, rcond=None)
    return free_map @ free + fixed
