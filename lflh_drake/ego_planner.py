"""Ego-Planner as a differentiable decoder d(C_obst) of LfLH (paper Sec. III-B, IV-A).

Given the current state c_c = (p0, v0, a0), the goal c_g and K axis-aligned ellipses (2D)
or ellipsoids (3D), the decoder returns Ego-Planner's optimal uniform cubic B-spline, and
the exact gradient of a loss on that plan with respect to the obstacles, the state and the
goal. One formulation serves D = 2 and D = 3.

Problem (``EgoPlannerConfig`` holds every number; m, s):

    min_Q  ls Js + lc Jc + ld Jd          (ls, lc, ld = 1.0, 0.5, 0.1: Ego-Planner's)

- Q: n = num_segments + 3 control points over the plan's 2.48 s (125 samples at 0.02 s).
  Q0..Q2 are Ego-Planner's affine functions of (p0, v0, a0) and Q_{n-1} = 6 c_g - Q_{n-3}
  - 4 Q_{n-2} pins the end position (end velocity free). The n - 4 points in between are
  the unconstrained decision variables, so x* solves grad_x f(x*, p) = 0.
- Js = sum |Q[i+3] - 3 Q[i+2] + 3 Q[i+1] - Q[i]|^2 (Ego-Planner, no dt).
- Jc = sum over moving control points i and used obstacles j of
  softplus_h(clearance - d_ij)^2, h = ``hinge_smoothing``: an obstacle a few h short of
  the clearance still pulls, so its gradient is not zero.
- Jd = sum softplus(e(V_i, v_max))^2 / dt^2 + softplus(e(A_i, a_max))^2 over the velocity
  and acceleration control points, e(V, m) = (|V|^2 - m^2) / (2 m) ~ |V| - m near the
  limit (norms: the ground robot's limit is on speed, not per axis). The softplus is
  narrow (2 % of the limit) so that only excess is penalised: at 10 % its tail slowed the
  obstacle-free plans, and the Adam test below (16 plans, 12 segments) ended at 0.135
  instead of 0.098.

Without obstacles this is the smooth, nearly straight minimum-jerk plan (the warm start,
in closed form); only obstacles bend it.

The online planner (:class:`EgoPairSolver`, used by
:mod:`lflh_drake.navigation.ego_local_planner`) solves the same Js and Jd
(``_smoothness_cost``, ``_feasibility_cost``, ``_ego_cost``) with Ego-Planner's {p, v}-pair
term as Jc (:func:`pair_penalty`: c = clearance - (Q - p).v; 0 for c <= 0, c^3 up to the
clearance, then its C2 quadratic continuation), per-axis feasibility
(``feasibility_norm="axis"``), its first and last three control points pinned by the
start and end states, and any number of control points. With the pairs fixed it is
convex. The decoder's defaults are untouched by it.

Collision distance d_ij (``collision_model``):

- ``"anchor"`` (default), LfLH's convexified form: u = direction from the obstacle centre
  to the obstacle-free plan's control point i (the planner's own initial guess, as
  Ego-Planner takes its {p, v} pairs from the initial trajectory), anchor = the ellipse
  surface point along u; d_ij = <Q_i - anchor, u>. Linear in Q, so each solve is convex:
  one minimum, a positive definite Hessian, a smooth x*(p). Its blind spot: an obstacle
  centred on the obstacle-free plan pushes those control points along the plan, not
  sideways (u is undefined there, smoothed over 1e-3 m).
- ``"ellipse"``: the first-order distance to the scaled ellipse, (g - 1) / |grad g| with
  g = |(Q - c) / s| (exact for discs and on the axes). Closer to the true distance, but
  non-convex: the plan may pass either side, and x*(p) jumps between branches.
- ``"exact"``: the true Euclidean signed distance from Q_i to the ellipse
  (:func:`ellipse_signed_distance`, Newton's method on the nearest-point multiplier,
  unrolled so that CasADi differentiates it). Non-convex like ``"ellipse"``; no
  over- or under-statement of the gap for elongated obstacles.

Measured on 32 recorded 2 m/s plans, Adam (lr 0.05, 200 steps) on the centres and sizes
of 10 obstacles through :func:`ego_plan`, per-plan position RMSE after / before: anchor
mean 0.08 (median 0.07), no failed solve, 1.3 ms per plan and step; ellipse 0.23-0.26
(median 0.15-0.17), 30 of 6432 solves failed with sqpmethod (none with IPOPT, at 3.8 ms).
Both give gradients that match central differences to ~1e-9 (relative); the ellipse's
finite differences jump where a perturbation switches branch. Hence the default.

Other choices, measured on the same plans:

- Knot span 0.248 s (10 segments; Ego-Planner's 0.4 m / v_max * 1.2 = 0.24 s): a pinned
  least-squares spline fits the plans to 1.4 mm RMSE (0.9 mm at 0.207 s, 0.5 mm at
  0.155 s), far below the 0.38 m obstacle-free error, and the Adam test above gave the
  same ratio at 10, 12 and 14 segments (0.08, 0.10, 0.09) at 1.3, 1.7, 2.0 ms.
- a_max 6 m/s^2 rather than Ego-Planner's 3: the recorded plans' peak control-point
  acceleration has median 3.1, 90th percentile 4.6, 99th 5.9 m/s^2, so a_max = 3 would
  call half of them infeasible. (v_max stays at the Jackal's 2 m/s.)
- sqpmethod + qrqp, no convexification (the problem is convex): ~0.7 ms per 2D solve
  against ~2 ms for IPOPT. CasADi's "eigen-clip" stopped 1 solve in 256 after one step,
  and the default 3 line-search steps stopped others: hence ``max_iter_ls`` 30.
- After the solver, one Newton step with the exact Hessian takes |grad| from ~1e-10 to
  round-off; without it, finite differences through the ellipse model were off by 1e-3.
- Success = |grad_x f| < ``gradient_tolerance`` and a positive definite Hessian, checked
  here rather than read from the solver: it flags saddles, and a threaded map gives no
  per-sample status anyway.
- Batches (``num_threads`` 2): over runs of ``benchmarks/bench_ego_planner.py`` on 2
  shared cores, CasADi's ``map(B, "thread", 2)`` solved 1.7-2.4k 2D plans/s, a pool of
  two processes 1.0-2.1k and one core 1.0-1.3k. The map needs no worker processes, so
  it is the one used. Two CasADi 3.8.2 traps: a threaded map of the solver returned
  wrong plans for every sample unless B is a multiple of the thread count (so batches
  are padded), and it fails as a whole when one sample breaks down (the batch is then
  redone one sample at a time). IPOPT (MUMPS) is not thread-safe: it runs serially.
- CasADi's own reverse derivative of the solver (jtimes through the nlpsol call) agreed
  with the backward below to 5e-11 (relative) at 1.8 ms per sample for solve and
  derivative, against ~0.9 ms here.

Backward (implicit function theorem): with x* stored, the Hessian H_xx and the mixed
block H_xp come from one mapped CasADi function; dL/dp = (dL/dp)_direct - H_xp^T
H_xx^-1 dL/dx, ~0.1 ms per 2D plan. Failed samples get zero gradients and valid = False.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple, TypeVar

import casadi as ca
import numpy as np
import torch

from lflh_drake import bspline
from lflh_drake.datasets import PLAN_DT, PLAN_LENGTH
from lflh_drake.geometry import Obstacles2D
from lflh_drake.sx_jit import SxKernel

CollisionModel = Literal["anchor", "ellipse", "exact"]
COLLISION_MODELS = ("anchor", "ellipse", "exact")
SolverName = Literal["sqpmethod", "ipopt"]
FeasibilityNorm = Literal["speed", "axis"]

_DEFAULT_OBSTACLE_SLOTS = {2: 10, 3: 15}
# Relative scale of the smoothing inside norms (keeps sqrt and 1/x finite at a centre).
_NORM_EPSILON = 1e-3
_MAP_CACHE_SIZE = 12
T = TypeVar("T")  # an array of CasADi or torch, for formulas shared by both


@dataclass(frozen=True)
class EgoPlannerConfig:
    """The decoder's problem and solver settings; units m, s.

    The spline spans the plan's samples exactly, t in [0, (plan_samples - 1) plan_dt]
    (2.48 s for 125 samples at 0.02 s): its end is the plan's last point, the goal.
    """

    dim: int = 2
    num_obstacles: int | None = None  # K slots; None: 10 in 2D, 15 in 3D
    plan_samples: int = PLAN_LENGTH
    plan_dt: float = PLAN_DT  # s
    num_segments: int = 10  # knot span = horizon / num_segments = 0.248 s
    smoothness_weight: float = 1.0
    collision_weight: float = 0.5
    feasibility_weight: float = 0.1
    clearance: float = 0.5  # m
    max_velocity: float = 2.0  # m/s
    max_acceleration: float = 6.0  # m/s^2
    # Softplus width (m) of the collision hinge: obstacles within a few widths of the
    # clearance still pull on the plan.
    hinge_smoothing: float = 0.05
    # Softplus width of the velocity/acceleration hinges, as a fraction of the limit.
    feasibility_smoothing: float = 0.02
    collision_model: CollisionModel = "anchor"
    # "speed": hinges on |V| and |A| (the ground robot's limits); "axis": on each
    # coordinate, as Ego-Planner's code does (the quadrotor's planner).
    feasibility_norm: FeasibilityNorm = "speed"
    solver: SolverName = "sqpmethod"
    tolerance: float = 1e-12  # solver's stationarity tolerance
    # A solve succeeds when max |grad_x f(x*)| is below this and the Hessian is PD.
    gradient_tolerance: float = 1e-7
    max_iterations: int = 100
    num_threads: int = 2

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"EgoPlannerConfig.dim must be 2 or 3, got {self.dim}")
        if self.num_obstacles is None:
            object.__setattr__(self, "num_obstacles", _DEFAULT_OBSTACLE_SLOTS[self.dim])
        if self.num_obstacles < 1:
            raise ValueError(f"num_obstacles must be >= 1, got {self.num_obstacles}")
        if self.plan_samples < 2 or not self.plan_dt > 0.0:
            raise ValueError("need plan_samples >= 2 and plan_dt > 0")
        if self.num_segments < 2:
            raise ValueError(f"num_segments must be >= 2, got {self.num_segments}")
        for name in (
            "clearance",
            "max_velocity",
            "max_acceleration",
            "hinge_smoothing",
            "feasibility_smoothing",
            "tolerance",
            "gradient_tolerance",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"EgoPlannerConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("smoothness_weight", "collision_weight", "feasibility_weight"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"EgoPlannerConfig.{name} must be >= 0")
        if self.smoothness_weight == 0.0:
            raise ValueError("smoothness_weight must be > 0: it makes the problem well posed")
        if self.collision_model not in COLLISION_MODELS:
            raise ValueError(
                f"collision_model must be one of {COLLISION_MODELS}, got {self.collision_model!r}"
            )
        if self.feasibility_norm not in ("speed", "axis"):
            raise ValueError(
                f"feasibility_norm must be 'speed' or 'axis', got {self.feasibility_norm!r}"
            )
        if self.solver not in ("sqpmethod", "ipopt"):
            raise ValueError(f"solver must be 'sqpmethod' or 'ipopt', got {self.solver!r}")
        if self.max_iterations < 1 or self.num_threads < 1:
            raise ValueError("max_iterations and num_threads must be >= 1")

    @property
    def horizon(self) -> float:
        """Duration of the plan and the spline (s)."""
        return (self.plan_samples - 1) * self.plan_dt

    @property
    def knot_span(self) -> float:
        """B-spline knot span dt (s)."""
        return self.horizon / self.num_segments

    @property
    def num_control_points(self) -> int:
        return self.num_segments + 3

    @property
    def sample_times(self) -> np.ndarray:
        """Times (s) of the plan's samples, where positions and velocities are compared."""
        return np.arange(self.plan_samples) * self.plan_dt


@dataclass(frozen=True, eq=False)
class EgoPlanSolution:
    """A batch of B decoded plans.

    Attributes:
        control_points: (B, n, D) B-spline control points (m), knot span ``knot_span``.
        positions: (B, T, D) positions at the plan's sample times (m).
        velocities: (B, T, D) velocities at the plan's sample times (m/s).
        success: (B,) the solver reached a stationary point (max |grad| below
            ``gradient_tolerance``) whose Hessian is positive definite: a strict local
            minimum, where the implicit-function gradients are exact. A failed sample
            holds the obstacle-free warm start instead, finite by construction.
        iterations: (B,) solver iterations; -1 where unknown: a threaded CasADi map
            (``num_threads`` > 1 with sqpmethod) reports no per-sample statistics.
        cost: (B,) objective at the returned control points.
        knot_span: dt (s) of the spline.
    """

    control_points: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    success: np.ndarray
    iterations: np.ndarray
    cost: np.ndarray
    knot_span: float

    def __len__(self) -> int:
        return self.control_points.shape[0]


@dataclass(frozen=True, eq=False)
class EllipsoidObstacles:
    """K axis-aligned ellipses (D = 2) or ellipsoids (D = 3): the decoder's C_obst.

    Attributes:
        centers: (K, D) centres (m), in the frame of the plan.
        semi_axes: (K, D) semi-axes along the frame's axes (m), > 0 where used.
        mask: (K,) bool, True for an obstacle, False for an unused slot (its centre and
            semi-axes may hold anything finite). Defaults to all True.

    Plain read-only arrays: the set pickles and travels through a Drake abstract port.
    """

    centers: np.ndarray
    semi_axes: np.ndarray
    mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        centers = np.array(self.centers, dtype=np.float64)
        if centers.ndim != 2 or centers.shape[1] not in (2, 3):
            raise ValueError(f"centers must have shape (K, 2) or (K, 3), got {centers.shape}")
        semi_axes = _check_array(self.semi_axes, "semi_axes", centers.shape)
        centers = _check_array(centers, "centers", centers.shape)
        mask = np.ones(centers.shape[0], dtype=bool) if self.mask is None else self.mask
        mask = np.array(mask)
        if mask.shape != centers.shape[:1] or mask.dtype != bool:
            raise ValueError(
                f"mask must be a bool array of shape ({centers.shape[0]},), "
                f"got {mask.dtype} {mask.shape}"
            )
        if np.any(semi_axes[mask] <= 0.0):
            raise ValueError("semi_axes of used obstacles must be > 0")
        for name, array in (("centers", centers), ("semi_axes", semi_axes), ("mask", mask)):
            array.setflags(write=False)
            # Frozen dataclass: store the validated copies past the frozen __setattr__.
            object.__setattr__(self, name, array)

    @classmethod
    def empty(cls, dim: int = 2) -> EllipsoidObstacles:
        """No obstacles."""
        return cls(np.zeros((0, dim)), np.zeros((0, dim)))

    @classmethod
    def from_obstacles_2d(cls, obstacles: Obstacles2D) -> EllipsoidObstacles:
        """The same ellipses as an :class:`Obstacles2D` set, which must be unrotated."""
        if not isinstance(obstacles, Obstacles2D):
            raise ValueError(f"obstacles must be an Obstacles2D, got {type(obstacles).__name__}")
        if np.any(obstacles.rotations != 0.0):
            raise ValueError("the decoder's obstacles are axis-aligned: rotations must be 0")
        return cls(obstacles.centers, obstacles.semi_axes)

    @property
    def dim(self) -> int:
        return self.centers.shape[1]

    def __len__(self) -> int:
        return self.centers.shape[0]

    def __reduce__(self) -> tuple[type, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        # Copies (pickle, Drake's Value[object] clone) go through the validating constructor.
        return (EllipsoidObstacles, (self.centers, self.semi_axes, self.mask))


class PlanTargets(NamedTuple):
    """Decoder inputs and reconstruction targets cut from recorded plans (D = 2 or 3)."""

    start_state: np.ndarray  # (n, 3, D): p0 (m), v0 (m/s), a0 (m/s^2)
    goal: np.ndarray  # (n, D): the plan's last position (m)
    positions: np.ndarray  # (n, N, D) (m)
    velocities: np.ndarray  # (n, N, D) (m/s)


def plan_targets(
    plans: np.ndarray, dt: float = PLAN_DT, acceleration_samples: int = 9
) -> PlanTargets:
    """Turn plans into decoder inputs and targets.

    2D plans (n, N, 5) of (x, y, yaw, v, omega): the velocity vector is v (cos yaw,
    sin yaw). The start acceleration is the tangential part dv/dt, the slope of a
    least-squares line through the first ``acceleration_samples`` speeds (a single
    difference of smoothed odometry is noisy), plus the normal part v omega at the first
    sample, which needs no differencing.

    3D plans (n, N, 9) of position, velocity, acceleration (the quadrotor's): the start
    state is the first row as recorded, the goal the last position.
    """
    plans = np.asarray(plans, dtype=np.float64)
    if plans.ndim == 3 and plans.shape[2] == 9 and plans.shape[1] >= 2:
        start_state = plans[:, 0].reshape(-1, 3, 3).copy()
        return PlanTargets(
            start_state, plans[:, -1, :3].copy(), plans[:, :, :3].copy(), plans[:, :, 3:6].copy()
        )
    if plans.ndim != 3 or plans.shape[2] != 5 or plans.shape[1] < 2:
        raise ValueError(
            f"plans must have shape (n, N, 5) with columns x, y, yaw, v, omega, or (n, N, 9) "
            f"with position, velocity, acceleration, got {plans.shape}"
        )
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a positive time step in s, got {dt}")
    if not 2 <= acceleration_samples <= plans.shape[1]:
        raise ValueError(
            f"acceleration_samples must be in [2, {plans.shape[1]}], got {acceleration_samples}"
        )
    yaw, speed, omega = plans[:, :, 2], plans[:, :, 3], plans[:, :, 4]
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    velocities = speed[..., None] * heading
    times = np.arange(acceleration_samples) * dt
    centred = times - times.mean()
    tangential = (speed[:, :acceleration_samples] @ centred) / (centred @ centred)
    normal = speed[:, 0] * omega[:, 0]
    left = np.stack([-heading[:, 0, 1], heading[:, 0, 0]], axis=-1)
    acceleration = tangential[:, None] * heading[:, 0] + normal[:, None] * left
    start_state = np.stack([plans[:, 0, :2], velocities[:, 0], acceleration], axis=1)
    return PlanTargets(start_state, plans[:, -1, :2].copy(), plans[:, :, :2].copy(), velocities)


# Newton steps of :func:`ellipse_signed_distance`: from its start, 8 reach round-off
# outside any axis-aligned ellipse up to 5:1 (measured against 60 steps); 10 also inside,
# except within ~0.2 minor semi-axes of the centre (deep in a collision).
EXACT_DISTANCE_ITERATIONS = 10


def ellipse_signed_distance(
    offset: Sequence[T],
    semi_axes: Sequence[T],
    sqrt: Callable[[T], T],
    maximum: Callable[[T, T], T],
    iterations: int = EXACT_DISTANCE_ITERATIONS,
) -> T:
    """True signed Euclidean distance (m) from points to an axis-aligned ellipse(oid).

    One formula for CasADi (the decoder's ``"exact"`` collision model) and torch (the
    hallucination losses and metrics): ``offset`` and ``semi_axes`` are the D coordinates of
    the point minus the centre and of the semi-axes s (m), as arrays of either library
    that broadcast; ``sqrt`` and ``maximum`` are that library's elementwise functions.

    The nearest surface point is x_i = s_i^2 q_i / (t + s_i^2), where t solves
    F(t) = sum (s_i q_i / (t + s_i^2))^2 - 1 = 0 on t > -min s_i^2. There F is convex and
    decreasing, so Newton's method from a start with F >= 0 (t0 = max_i s_i |q_i| - s_i^2,
    exact on the axes and for circles) rises monotonically to the root. Deep inside, near
    the major axis (the medial axis), the root hugs the pole and the start may lie right
    of it; there the steps are kept right of the pole, and the distance is finite and
    negative but only approximate. The distance
    |q - x| = |t| |q / (t + s^2)| carries t's sign: negative inside. q_i^2 is smoothed by
    (1e-4 s_i)^2 / D, so the centre is finite (the distance there is off by ~1e-8 s).
    """
    dim = len(offset)
    squares = [q**2 + (1e-4 * s) ** 2 / dim for q, s in zip(offset, semi_axes, strict=True)]
    axes2 = [s**2 for s in semi_axes]
    t = None
    for q2, s, s2 in zip(squares, semi_axes, axes2, strict=True):
        on_axis = s * sqrt(q2) - s2
        t = on_axis if t is None else maximum(t, on_axis)
    pole = None
    for s2 in axes2:
        pole = -s2 if pole is None else maximum(pole, -s2)
    t = maximum(t, (1.0 - 1e-3) * pole)  # strictly right of the pole
    for _ in range(iterations):
        terms = [s2 * q2 / (t + s2) ** 2 for q2, s2 in zip(squares, axes2, strict=True)]
        value = sum(terms) - 1.0
        slope = -2.0 * sum(term / (t + s2) for term, s2 in zip(terms, axes2, strict=True))
        # Deep inside, near the major axis, the start can lie right of the root, and a
        # step from there may pass the pole: it stops halfway to it (never binding outside).
        t = maximum(t - value / slope, 0.5 * (t + pole))
    return t * sqrt(sum(q2 / (t + s2) ** 2 for q2, s2 in zip(squares, axes2, strict=True)))


def _smooth_hinge(z: ca.SX, width: float) -> ca.SX:
    # softplus: > 0 everywhere, so an obstacle short of the clearance still pulls. Written
    # with fmax/fabs so that exp never overflows (IPOPT/SQP iterates can stray far).
    scaled = z / width
    return width * (ca.fmax(scaled, 0.0) + ca.log1p(ca.exp(-ca.fabs(scaled))))


# -- the cost terms, shared by the decoder (EgoPlanner) and the online planner ----------


def _smoothness_cost(control: ca.SX) -> ca.SX:
    """Js = sum |Q[i+3] - 3 Q[i+2] + 3 Q[i+1] - Q[i]|^2 of control points (n, D) (no dt)."""
    n = control.shape[0]
    return ca.sumsqr(ca.mtimes(ca.DM(bspline.difference_matrix(n, 3)), control))


def _feasibility_cost(control: ca.SX, dt: float | ca.SX, config: EgoPlannerConfig) -> ca.SX:
    """Jd: squared smooth hinges on the velocity and acceleration control points.

    ``feasibility_norm`` "speed" bounds |V| and |A| (the ground robot); "axis" bounds each
    coordinate as Ego-Planner's code does. Velocity hinges are weighed by 1 / dt^2 as
    Ego-Planner does, so both terms have similar magnitudes.
    """
    n = control.shape[0]
    velocity = ca.mtimes(ca.DM(bspline.difference_matrix(n, 1)), control) / dt
    acceleration = ca.mtimes(ca.DM(bspline.difference_matrix(n, 2)), control) / dt**2
    v_max, a_max = config.max_velocity, config.max_acceleration
    v_width = config.feasibility_smoothing * v_max
    a_width = config.feasibility_smoothing * a_max
    if config.feasibility_norm == "axis":
        # |x| - limit: the kink at x = 0 lies ~50 widths below the hinge's knee.
        return ca.sumsqr(_smooth_hinge(ca.fabs(velocity) - v_max, v_width)) / dt**2 + ca.sumsqr(
            _smooth_hinge(ca.fabs(acceleration) - a_max, a_width)
        )
    # (|v|^2 - v_max^2) / (2 v_max) ~ |v| - v_max near the limit, smooth at v = 0.
    velocity_excess = (ca.sum2(velocity**2) - v_max**2) / (2.0 * v_max)
    acceleration_excess = (ca.sum2(acceleration**2) - a_max**2) / (2.0 * a_max)
    return ca.sumsqr(_smooth_hinge(velocity_excess, v_width)) / dt**2 + ca.sumsqr(
        _smooth_hinge(acceleration_excess, a_width)
    )


def _ego_cost(
    config: EgoPlannerConfig,
    smoothness: ca.SX,
    collision: ca.SX,
    feasibility: ca.SX,
    collision_weight: float | ca.SX | None = None,
) -> ca.SX:
    """ls Js + lc Jc + ld Jd; ``collision_weight`` overrides lc (the planner doubles it)."""
    lc = config.collision_weight if collision_weight is None else collision_weight
    return (
        config.smoothness_weight * smoothness
        + lc * collision
        + config.feasibility_weight * feasibility
    )


def pair_penalty(c: ca.SX | ca.DM | float, clearance: float) -> ca.SX | ca.DM:
    """Ego-Planner's penalty of one {p, v} pair, c = clearance - (Q - p).v (m^3).

    0 for c <= 0, c^3 up to c = clearance (sf), then 3 sf c^2 - 3 sf^2 c + sf^3: the
    quadratic continues the cubic with equal value, slope and curvature at sf, so the
    penalty is C2 and convex in c, and convex in Q (c is affine in Q).
    """
    sf = clearance
    quadratic = 3.0 * sf * c**2 - 3.0 * sf**2 * c + sf**3
    return ca.if_else(c > sf, quadratic, ca.fmax(c, 0.0) ** 3)


def pair_collision_cost(
    points: ca.SX,
    pair_points: list[ca.SX],
    pair_directions: list[ca.SX],
    pair_mask: list[ca.SX],
    clearance: float,
) -> ca.SX:
    """Jc = sum_i sum_k mask_ik pair_penalty(clearance - (Q_i - p_ik).v_ik).

    Args:
        points: (m, D) control points Q_i.
        pair_points, pair_directions: per pair slot k, (m, D) base points p_ik (on the
            obstacle's surface, m) and unit directions v_ik (out of the obstacle).
        pair_mask: per slot k, (m, 1) 1 where control point i has a pair in slot k.
    """
    cost = 0
    for base, direction, used in zip(pair_points, pair_directions, pair_mask, strict=True):
        c = clearance - ca.sum2((points - base) * direction)
        cost = cost + ca.dot(used, pair_penalty(c, clearance))
    return cost


def _check_array(value: object, name: str, shape: tuple[int | str, ...]) -> np.ndarray:
    """Float64 copy of ``value``; ValueError naming ``name`` unless its shape matches."""
    array = np.array(value, dtype=np.float64)
    expected = "(" + ", ".join(str(s) for s in shape) + ")"
    if array.ndim != len(shape) or any(
        isinstance(s, int) and s != a for s, a in zip(shape, array.shape, strict=True)
    ):
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array


class EgoPlanner:
    """Batched Ego-Planner solves and their implicit-function-theorem gradients.

    Decision variables: the free control points Q_3 .. Q_{n-2} (n - 4 points of D
    coordinates). Q_0 .. Q_2 are affine in the start state and Q_{n-1} = 6 g - Q_{n-3}
    - 4 Q_{n-2} pins the end to the goal g, so the problem is unconstrained and smooth:
    x* satisfies grad_x f(x*, p) = 0 and dx*/dp = -H_xx^-1 H_xp.
    """

    def __init__(self, config: EgoPlannerConfig | None = None) -> None:
        config = EgoPlannerConfig() if config is None else config
        if not isinstance(config, EgoPlannerConfig):
            raise ValueError(f"config must be an EgoPlannerConfig, got {type(config).__name__}")
        self._config = config
        dim, n = config.dim, config.num_control_points
        self._num_free = n - 4
        # Q = free_map @ X + fixed_map @ [p0, v0, a0, g]   (rows: control points).
        free_map = np.zeros((n, self._num_free))
        free_map[3 : n - 1] = np.eye(self._num_free)
        free_map[n - 1] = -free_map[n - 3] - 4.0 * free_map[n - 2]
        fixed_map = np.zeros((n, 4))
        fixed_map[:3, :3] = bspline.start_matrix(config.knot_span)
        fixed_map[n - 1] = -fixed_map[n - 3] - 4.0 * fixed_map[n - 2]
        fixed_map[n - 1, 3] += 6.0
        self._free_map, self._fixed_map = free_map, fixed_map
        # Obstacle-free, feasibility-free optimum (a least-squares problem): X = warm @ S.
        jerk = bspline.difference_matrix(n, 3)
        jerk_free, jerk_fixed = jerk @ free_map, jerk @ fixed_map
        self._warm_map = -np.linalg.solve(jerk_free.T @ jerk_free, jerk_free.T @ jerk_fixed)
        self._reference_map = free_map @ self._warm_map + fixed_map
        times = config.sample_times
        self._position_sampler = bspline.sample_matrix(times, n, config.knot_span, 0)
        self._velocity_sampler = bspline.sample_matrix(times, n, config.knot_span, 1)
        self._num_differentiable = 4 * dim + 2 * config.num_obstacles * dim
        self._build_functions()
        self._mapped: dict[tuple[str, int], ca.Function] = {}

    @property
    def config(self) -> EgoPlannerConfig:
        return self._config

    # -- problem -------------------------------------------------------------------------

    def _build_functions(self) -> None:
        config = self._config
        dim, num_obstacles, n = config.dim, config.num_obstacles, config.num_control_points
        dt = config.knot_span
        x = ca.SX.sym("x", self._num_free * dim)
        differentiable = ca.SX.sym("p", self._num_differentiable)
        mask = ca.SX.sym("mask", num_obstacles)
        # CasADi reshapes column-major: reshape(v, D, rows).T reads v row by row.
        free = ca.reshape(x, dim, self._num_free).T
        state = ca.reshape(differentiable[: 4 * dim], dim, 4).T
        obstacle_block = num_obstacles * dim
        centers = ca.reshape(
            differentiable[4 * dim : 4 * dim + obstacle_block], dim, num_obstacles
        ).T
        semi_axes = ca.reshape(differentiable[4 * dim + obstacle_block :], dim, num_obstacles).T
        control = ca.mtimes(ca.DM(self._free_map), free) + ca.mtimes(ca.DM(self._fixed_map), state)

        smoothness = _smoothness_cost(control)

        # Collision at the control points that move with x (Q_3 .. Q_{n-1}): by the convex
        # hull property they bound the curve. Q_0 .. Q_2 are fixed by the start.
        points = control[3:, :]
        references = ca.mtimes(ca.DM(self._reference_map[3:]), state)
        num_points = n - 3
        collision = 0
        for j in range(num_obstacles):
            center = ca.repmat(centers[j, :], num_points, 1)
            axes = ca.repmat(semi_axes[j, :], num_points, 1)
            # Isotropic stand-in for the smoothing term, so both ratios below stay finite.
            isotropic = _NORM_EPSILON**2 * ca.sum2(1.0 / semi_axes[j, :] ** 2) / dim
            if config.collision_model == "anchor":
                offset = references - center
                length = ca.sqrt(ca.sum2(offset**2) + _NORM_EPSILON**2)
                radius = length / ca.sqrt(ca.sum2((offset / axes) ** 2) + isotropic)
                distance = ca.sum2((points - center) * offset) / length - radius
            elif config.collision_model == "ellipse":
                scaled = (points - center) / axes
                level = ca.sqrt(ca.sum2(scaled**2) + _NORM_EPSILON**2)
                gradient_norm = ca.sqrt(ca.sum2((scaled / axes) ** 2) + isotropic)
                distance = (level - 1.0) * level / gradient_norm
            else:
                distance = ellipse_signed_distance(
                    [points[:, i] - centers[j, i] for i in range(dim)],
                    [semi_axes[j, i] for i in range(dim)],
                    ca.sqrt,
                    ca.fmax,
                )
            penetration = _smooth_hinge(config.clearance - distance, config.hinge_smoothing)
            collision = collision + mask[j] * ca.sumsqr(penetration)

        cost = _ego_cost(config, smoothness, collision, _feasibility_cost(control, dt, config))
        parameters = ca.vertcat(differentiable, mask)
        hessian, gradient = ca.hessian(cost, x)
        self._evaluate = ca.Function("ego_evaluate", [x, parameters], [cost, gradient, hessian])
        self._sensitivity = ca.Function(
            "ego_sensitivity",
            [x, parameters],
            [hessian, ca.jacobian(gradient, differentiable)],
        )
        nlp = {"x": x, "p": parameters, "f": cost}
        if config.solver == "ipopt":
            options = {
                "print_time": False,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.tol": config.tolerance,
                "ipopt.max_iter": config.max_iterations,
            }
        else:
            options = {
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False},
                "print_time": False,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "tol_du": config.tolerance,
                "tol_pr": config.tolerance,
                "max_iter": config.max_iterations,
                # The default 3 backtracks stop some solves after one step.
                "max_iter_ls": 30,
                "error_on_fail": False,
            }
            if config.collision_model in ("ellipse", "exact"):
                # Non-convex: reflect negative Hessian eigenvalues into a descent step.
                options["convexify_strategy"] = "eigen-reflect"
        self._solver = ca.nlpsol("ego_planner", config.solver, nlp, options)

    # -- inputs --------------------------------------------------------------------------

    def _validate(
        self,
        start_state: np.ndarray,
        goal: np.ndarray,
        centers: np.ndarray,
        semi_axes: np.ndarray,
        mask: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """Checked float64 inputs, obstacle slots padded to K with masked-out entries."""
        dim, slots = self._config.dim, self._config.num_obstacles
        start_state = _check_array(start_state, "start_state", ("B", 3, dim))
        batch = start_state.shape[0]
        if batch == 0:
            raise ValueError("start_state holds no problems: need B >= 1")
        goal = _check_array(goal, "goal", (batch, dim))
        centers = _check_array(centers, "centers", (batch, "K", dim))
        count = centers.shape[1]
        if count > slots:
            raise ValueError(f"centers has {count} obstacles; this planner has {slots} slots")
        semi_axes = _check_array(semi_axes, "semi_axes", (batch, count, dim))
        mask = _check_array(mask, "mask", (batch, count))
        if not np.all((mask == 0.0) | (mask == 1.0)):
            raise ValueError("mask must hold only 0 (unused slot) and 1 (obstacle)")
        used = mask.astype(bool)
        if np.any(semi_axes[used] <= 0.0):
            raise ValueError("semi_axes of used obstacles must be > 0")
        # Unused slots get a harmless unit obstacle at the origin; their mask zeroes them.
        centers = np.where(used[..., None], centers, 0.0)
        semi_axes = np.where(used[..., None], semi_axes, 1.0)
        pad = slots - count
        centers = np.pad(centers, ((0, 0), (0, pad), (0, 0)))
        semi_axes = np.pad(semi_axes, ((0, 0), (0, pad), (0, 0)), constant_values=1.0)
        mask = np.pad(mask, ((0, 0), (0, pad)))
        return start_state, goal, centers, semi_axes, mask

    @staticmethod
    def _pack(
        start_state: np.ndarray,
        goal: np.ndarray,
        centers: np.ndarray,
        semi_axes: np.ndarray,
        mask: np.ndarray,
    ) -> np.ndarray:
        batch = start_state.shape[0]
        return np.concatenate(
            [
                start_state.reshape(batch, -1),
                goal,
                centers.reshape(batch, -1),
                semi_axes.reshape(batch, -1),
                mask,
            ],
            axis=1,
        )

    def _control_points(
        self, free: np.ndarray, start_state: np.ndarray, goal: np.ndarray
    ) -> np.ndarray:
        """Control points (B, n, D) from free points (B, n - 4, D) and the pinned ends."""
        state = np.concatenate([start_state, goal[:, None, :]], axis=1)
        return self._free_map @ free + self._fixed_map @ state

    # -- public API ----------------------------------------------------------------------

    def no_obstacle_control_points(self, start_state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Minimum-jerk control points (B, n, D) for the start states and goals.

        The solve's warm start, and the reference points of the anchor collision model.
        """
        dim = self._config.dim
        start_state = _check_array(start_state, "start_state", ("B", 3, dim))
        goal = _check_array(goal, "goal", (start_state.shape[0], dim))
        state = np.concatenate([start_state, goal[:, None, :]], axis=1)
        return self._reference_map @ state

    def sample(self, control_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (B, T, D) of splines (B, n, D) at the plan's times."""
        n, dim = self._config.num_control_points, self._config.dim
        control_points = _check_array(control_points, "control_points", ("B", n, dim))
        return self._position_sampler @ control_points, self._velocity_sampler @ control_points

    def solve(
        self,
        start_state: np.ndarray,
        goal: np.ndarray,
        centers: np.ndarray,
        semi_axes: np.ndarray,
        mask: np.ndarray,
    ) -> EgoPlanSolution:
        """Solve B problems.

        Args:
            start_state: (B, 3, D) rows p0 (m), v0 (m/s), a0 (m/s^2).
            goal: (B, D) end position (m).
            centers: (B, K', D) obstacle centres (m), K' <= ``config.num_obstacles``.
            semi_axes: (B, K', D) axis-aligned semi-axes (m), > 0 where used.
            mask: (B, K') 1 for an obstacle, 0 for an unused slot.
        """
        inputs = self._validate(start_state, goal, centers, semi_axes, mask)
        start_state, goal = inputs[0], inputs[1]
        batch, dim = start_state.shape[0], self._config.dim
        parameters = self._pack(*inputs)
        state = np.concatenate([start_state, goal[:, None, :]], axis=1)
        warm = (self._warm_map @ state).reshape(batch, -1)
        free, iterations = self._run_solver(warm, parameters)
        finite = np.all(np.isfinite(free), axis=1)
        free = np.where(finite[:, None], free, warm)
        _, gradient, hessian = self._call("evaluate", self._evaluate, free, parameters)
        # One Newton step polishes |grad| from the solver's ~1e-10 to round-off, so the
        # outputs are the exact x*(p) that the implicit-function gradients differentiate.
        newton = finite & _positive_definite(hessian)
        if newton.any():
            free[newton] -= np.linalg.solve(hessian[newton], gradient[newton])[..., 0]
        cost, gradient, hessian = self._call("evaluate", self._evaluate, free, parameters)
        success = (
            finite
            & np.all(np.abs(gradient[..., 0]) <= self._config.gradient_tolerance, axis=1)
            & _positive_definite(hessian)
        )
        if not success.all():
            # Report failures at the warm start: finite, and honest about what it is.
            free = np.where(success[:, None], free, warm)
            cost = self._call("evaluate", self._evaluate, free, parameters)[0]
        control_points = self._control_points(
            free.reshape(batch, self._num_free, dim), start_state, goal
        )
        positions, velocities = self.sample(control_points)
        return EgoPlanSolution(
            control_points=control_points,
            positions=positions,
            velocities=velocities,
            success=success,
            iterations=iterations,
            cost=cost.reshape(batch),
            knot_span=self._config.knot_span,
        )

    def input_gradients(
        self,
        solution: EgoPlanSolution,
        start_state: np.ndarray,
        goal: np.ndarray,
        centers: np.ndarray,
        semi_axes: np.ndarray,
        mask: np.ndarray,
        grad_positions: np.ndarray,
        grad_velocities: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Vector-Jacobian product through the solve (implicit function theorem).

        Given dL/d positions and dL/d velocities (B, T, D) of ``solution`` (solved from the
        same inputs), return dL/d start_state (B, 3, D), goal (B, D), centers and semi_axes
        (B, K', D). Failed samples get zero gradients.
        """
        inputs = self._validate(start_state, goal, centers, semi_axes, mask)
        count = np.shape(centers)[1]  # K' before padding to the planner's slots
        batch, dim, slots = inputs[0].shape[0], self._config.dim, self._config.num_obstacles
        samples = self._config.plan_samples
        if len(solution) != batch:
            raise ValueError(f"solution holds {len(solution)} plans, the inputs {batch}")
        grad_positions = _check_array(grad_positions, "grad_positions", (batch, samples, dim))
        grad_velocities = _check_array(grad_velocities, "grad_velocities", (batch, samples, dim))
        parameters = self._pack(*inputs)
        # dL/dQ of the (linear) sampling, then split into the free points and the pins.
        grad_control = (
            self._position_sampler.T @ grad_positions + self._velocity_sampler.T @ grad_velocities
        )
        grad_free = (self._free_map.T @ grad_control).reshape(batch, -1)
        grad_state = self._fixed_map.T @ grad_control  # (B, 4, D): p0, v0, a0, g
        free = solution.control_points[:, 3 : self._config.num_control_points - 1].reshape(
            batch, -1
        )
        hessian, mixed = self._call("sensitivity", self._sensitivity, free, parameters)
        ok = solution.success
        adjoint = np.zeros_like(grad_free)
        if ok.any():
            adjoint[ok] = np.linalg.solve(hessian[ok], grad_free[ok][..., None])[..., 0]
        grad_parameters = -np.einsum("bxp,bx->bp", mixed, adjoint)
        grad_parameters[:, : 4 * dim] += grad_state.reshape(batch, -1)
        grad_parameters[~ok] = 0.0
        block = slots * dim
        grad_start = grad_parameters[:, : 3 * dim].reshape(batch, 3, dim)
        grad_goal = grad_parameters[:, 3 * dim : 4 * dim]
        grad_centers = grad_parameters[:, 4 * dim : 4 * dim + block].reshape(batch, slots, dim)
        grad_axes = grad_parameters[:, 4 * dim + block :].reshape(batch, slots, dim)
        # Unused slots do not enter the cost: their zero gradients come out of the mask.
        return grad_start, grad_goal, grad_centers[:, :count], grad_axes[:, :count]

    # -- evaluation ----------------------------------------------------------------------

    def _map(self, name: str, function: ca.Function, batch: int) -> ca.Function:
        """``function`` mapped over ``batch`` samples on ``num_threads`` threads, cached."""
        key = (name, batch)
        if key not in self._mapped:
            # Building a map costs up to ~0.2 s (B = 1000): keep the few batch sizes in use.
            if len(self._mapped) >= _MAP_CACHE_SIZE:
                del self._mapped[next(iter(self._mapped))]
            self._mapped[key] = function.map(batch, "thread", self._config.num_threads)
        return self._mapped[key]

    def _call(
        self, name: str, function: ca.Function, free: np.ndarray, parameters: np.ndarray
    ) -> list[np.ndarray]:
        """Evaluate ``function(x, p)`` on every sample; each output as (B, rows, cols)."""
        batch = free.shape[0]
        free, parameters = self._pad(free), self._pad(parameters)
        padded = free.shape[0]
        stacked = []
        for output in self._map(name, function, padded)(free.T, parameters.T):
            array = np.asarray(output)  # (rows, cols * B): sample b in columns b*cols..
            array = array.reshape(array.shape[0], padded, -1).transpose(1, 0, 2)
            stacked.append(array[:batch])
        return stacked

    def _pad(self, rows: np.ndarray) -> np.ndarray:
        """Repeat the last row up to a multiple of ``num_threads`` rows.

        CasADi 3.8.2's threaded map of an nlpsol returned wrong solutions for every
        sample when B was not a multiple of the thread count (measured: B = 5, 9, 15 on
        2 threads); with whole multiples it matched the serial map bit for bit.
        """
        threads = self._config.num_threads
        missing = -rows.shape[0] % threads
        return np.concatenate([rows, np.repeat(rows[-1:], missing, axis=0)]) if missing else rows

    def _run_solver(
        self, warm: np.ndarray, parameters: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve each sample from ``warm``: x (B, nx), NaN rows where the solver broke
        down, and iteration counts (B,), -1 where the solver does not report them."""
        batch = warm.shape[0]
        # IPOPT's MUMPS is not thread-safe (casadi#3456): IPOPT solves run one by one.
        if self._config.num_threads > 1 and self._config.solver == "sqpmethod":
            padded_warm, padded_parameters = self._pad(warm), self._pad(parameters)
            solver = self._map("solver", self._solver, padded_warm.shape[0])
            try:
                result = solver(x0=padded_warm.T, p=padded_parameters.T)
                # A map reports no per-sample statistics.
                return np.asarray(result["x"]).T[:batch].copy(), np.full(batch, -1)
            except RuntimeError:
                pass  # one broken sample fails the whole map: redo them one by one
        free = np.full_like(warm, np.nan)
        iterations = np.full(batch, -1)
        for b in range(batch):
            try:
                result = self._solver(x0=warm[b], p=parameters[b])
            except RuntimeError:
                continue  # an evaluation error inside CasADi; solve() marks it failed
            free[b] = np.asarray(result["x"]).ravel()
            try:
                iterations[b] = self._solver.stats()["iter_count"]
            except RuntimeError:
                pass  # CasADi cannot always build stats after a failed line search
        return free, iterations


class _PairFunctions(NamedTuple):
    """One pair problem's Functions: (x, p) -> (f, g, H) and (f, g), both also compiled
    (:mod:`lflh_drake.sx_jit`), and (H, g) -> -H^-1 g."""

    derivatives: ca.Function
    evaluate: ca.Function
    step: ca.Function
    derivatives_kernel: SxKernel
    evaluate_kernel: SxKernel


# (config, pair slots, n) -> the pair problems built so far.
_PAIR_FUNCTIONS: dict[tuple[EgoPlannerConfig, int, int], _PairFunctions] = {}


@dataclass(frozen=True, eq=False)
class PairSolution:
    """One solve of :class:`EgoPairSolver`.

    Attributes:
        control_points: (n, D) control points (m); the pinned first and last three as given.
        knot_span: dt (s).
        success: the solver reported convergence. The control points are finite either way
            (the warm start where the solver broke down); a caller checks the plan against
            its map and limits before flying it, as Ego-Planner does.
        iterations: SQP iterations.
        cost: objective at ``control_points``.
    """

    control_points: np.ndarray
    knot_span: float
    success: bool
    iterations: int
    cost: float


class EgoPairSolver:
    """Ego-Planner's rebound problem: one spline among {p, v} pairs, both ends pinned.

    The same cost as :class:`EgoPlanner` (``_smoothness_cost``, ``_feasibility_cost``,
    ``_ego_cost``) with Ego-Planner's pair term as Jc:

        min over Q_3 .. Q_{n-4}:  ls Js + lc sum_ik pair_penalty(sf - (Q_i - p_ik).v_ik) + ld Jd

    Q_0 .. Q_2 (start position, velocity, acceleration) and Q_{n-3} .. Q_{n-1} (end state)
    are given, as in Ego-Planner's optimiser. With the pairs fixed every term is convex and
    C2, and Js is positive definite on the free points, so there is one minimum; Newton's
    method with the exact Hessian and a backtracking (Armijo) line search reaches it in a
    few steps, until the gradient's largest entry is below ``config.tolerance``. The cost,
    gradient and Hessian come from one SX Function compiled to machine code
    (:mod:`lflh_drake.sx_jit`: for 16 free points ~9 us, where CasADi's interpreter spent
    ~105 us, with the same bits), the Newton step from CasADi's sparse LDL^T of the banded
    Hessian, and the line search runs in numpy; CasADi's ``sqpmethod`` with ``qrqp`` spent
    ~0.3 ms a step on its QP and bookkeeping alone. A Hessian that is numerically not
    positive definite (no descent) falls back to a dense solve with a shifted Hessian. The
    knot span and lc are parameters (time re-allocation stretches the knots, a colliding
    result doubles lc), so one set of Functions per number of control points n serves
    every solve; they are built on first use (~40 ms, plus ~0.5 s of compiling for 16
    free points the first time on a machine, ~0.1 s from sx_jit's cache after) and cached
    for the process.

    Pairs are given per control point in ``pair_slots`` slots; only the free points'
    pairs enter (Ego-Planner's distance cost runs over the same points).
    """

    def __init__(self, config: EgoPlannerConfig, pair_slots: int = 4) -> None:
        if not isinstance(config, EgoPlannerConfig):
            raise ValueError(f"config must be an EgoPlannerConfig, got {type(config).__name__}")
        if int(pair_slots) != pair_slots or pair_slots < 1:
            raise ValueError(f"pair_slots must be an integer >= 1, got {pair_slots}")
        self._config = config
        self._slots = int(pair_slots)
        self._buffers: dict[int, _NewtonBuffers] = {}

    @property
    def config(self) -> EgoPlannerConfig:
        return self._config

    @property
    def pair_slots(self) -> int:
        return self._slots

    def _build(self, n: int) -> _PairFunctions:
        config, dim, slots = self._config, self._config.dim, self._slots
        free_count = n - 6
        x = ca.SX.sym("x", free_count * dim)
        pins = ca.SX.sym("pins", 6 * dim)
        knot_span = ca.SX.sym("dt")
        collision_weight = ca.SX.sym("lc")
        block = free_count * dim
        bases = [ca.SX.sym(f"p{k}", block) for k in range(slots)]
        directions = [ca.SX.sym(f"v{k}", block) for k in range(slots)]
        masks = [ca.SX.sym(f"m{k}", free_count) for k in range(slots)]

        def rows(v: ca.SX, count: int) -> ca.SX:
            # CasADi reshapes column-major: reshape(v, D, rows).T reads v row by row.
            return ca.reshape(v, dim, count).T

        pinned = rows(pins, 6)
        free = rows(x, free_count)
        control = ca.vertcat(pinned[:3, :], free, pinned[3:, :])
        collision = pair_collision_cost(
            free,
            [rows(b, free_count) for b in bases],
            [rows(v, free_count) for v in directions],
            masks,
            config.clearance,
        )
        cost = _ego_cost(
            config,
            _smoothness_cost(control),
            collision,
            _feasibility_cost(control, knot_span, config),
            collision_weight,
        )
        parameters = ca.vertcat(pins, knot_span, collision_weight, *bases, *directions, *masks)
        hessian, gradient = ca.hessian(cost, x)
        derivatives = ca.Function("ego_pairs_fgh", [x, parameters], [cost, gradient, hessian])
        evaluate = ca.Function("ego_pairs_evaluate", [x, parameters], [cost, gradient])
        # The Newton step by CasADi's sparse LDL^T (the Hessian is banded: ~1/10 of it is
        # non-zero): ~2 x cheaper than numpy's dense solve of it.
        h_mx = ca.MX.sym("h", hessian.sparsity())
        g_mx = ca.MX.sym("g", x.shape[0])
        step = ca.Function("ego_pairs_step", [h_mx, g_mx], [-ca.solve(h_mx, g_mx, "ldl")])
        return _PairFunctions(
            derivatives, evaluate, step, SxKernel(derivatives), SxKernel(evaluate)
        )

    def prepare(self, counts: Iterable[int]) -> None:
        """Build the Functions for these numbers of control points now (see the class)."""
        for n in counts:
            if int(n) != n or n < 7:
                raise ValueError(f"numbers of control points must be integers >= 7, got {n}")
            self._functions_for(int(n))

    def _functions_for(self, n: int) -> _PairFunctions:
        # Shared by every solver of this process with the same settings: a flight's
        # planner is rebuilt with each diagram, the Functions need not be.
        key = (self._config, self._slots, n)
        if key not in _PAIR_FUNCTIONS:
            _PAIR_FUNCTIONS[key] = self._build(n)
        return _PAIR_FUNCTIONS[key]

    def _pack(
        self,
        control_points: np.ndarray,
        knot_span: float,
        pair_points: np.ndarray,
        pair_directions: np.ndarray,
        pair_mask: np.ndarray,
        collision_weight: float | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        dim, slots = self._config.dim, self._slots
        control_points = _check_array(control_points, "control_points", ("n", dim))
        n = control_points.shape[0]
        if n < 7:
            raise ValueError(f"control_points must hold n >= 7 points (one free), got {n}")
        if not np.isfinite(knot_span) or knot_span <= 0.0:
            raise ValueError(f"knot_span must be a positive time in s, got {knot_span}")
        pair_points = _check_array(pair_points, "pair_points", (n, slots, dim))
        pair_directions = _check_array(pair_directions, "pair_directions", (n, slots, dim))
        pair_mask = _check_array(pair_mask, "pair_mask", (n, slots))
        lc = self._config.collision_weight if collision_weight is None else collision_weight
        if not lc >= 0.0:
            raise ValueError(f"collision_weight must be >= 0, got {lc}")
        free = slice(3, n - 3)
        pins = np.concatenate([control_points[:3], control_points[n - 3 :]]).ravel()
        parameters = np.concatenate(
            [
                pins,
                [knot_span, lc],
                pair_points[free].transpose(1, 0, 2).ravel(),
                pair_directions[free].transpose(1, 0, 2).ravel(),
                pair_mask[free].T.ravel(),
            ]
        )
        return control_points[free].ravel(), parameters

    def evaluate(
        self,
        control_points: np.ndarray,
        knot_span: float,
        pair_points: np.ndarray,
        pair_directions: np.ndarray,
        pair_mask: np.ndarray,
        collision_weight: float | None = None,
    ) -> tuple[float, np.ndarray]:
        """The cost and its gradient (n - 6, D) with respect to the free control points."""
        x, parameters = self._pack(
            control_points, knot_span, pair_points, pair_directions, pair_mask, collision_weight
        )
        n = control_points.shape[0]
        cost, gradient = self._functions_for(n).evaluate(x, parameters)
        return float(cost), np.asarray(gradient).reshape(n - 6, self._config.dim)

    def solve(
        self,
        control_points: np.ndarray,
        knot_span: float,
        pair_points: np.ndarray,
        pair_directions: np.ndarray,
        pair_mask: np.ndarray,
        collision_weight: float | None = None,
    ) -> PairSolution:
        """Optimise the free control points of ``control_points`` (n, D), the warm start.

        Args:
            control_points: (n, D), n >= 7: the first and last three are pinned, the rest
                is the initial guess (m).
            knot_span: dt (s).
            pair_points, pair_directions: (n, pair_slots, D) base points (m) and unit
                directions of each control point's pairs.
            pair_mask: (n, pair_slots) 1 for a pair, 0 for an empty slot.
            collision_weight: lc; None for ``config.collision_weight``.
        """
        x, parameters = self._pack(
            control_points, knot_span, pair_points, pair_directions, pair_mask, collision_weight
        )
        n, dim = control_points.shape[0], self._config.dim
        buffers = self._buffers.get(n)
        if buffers is None:
            buffers = self._buffers[n] = _NewtonBuffers(self._functions_for(n))
        try:
            free, cost, success, iterations = self._minimise(buffers, x, parameters)
        except RuntimeError:
            # An evaluation error inside CasADi: report the warm start as failed.
            free, success, iterations = x, False, 0
            cost = buffers.cost(x, parameters)
        solved = np.array(control_points, dtype=np.float64)
        solved[3 : n - 3] = free.reshape(n - 6, dim)
        return PairSolution(solved, float(knot_span), success, iterations, cost)

    # Armijo's sufficient-decrease fraction and the most step halvings per Newton step.
    _ARMIJO = 1e-4
    _MAX_HALVINGS = 30

    def _minimise(
        self, buffers: _NewtonBuffers, x: np.ndarray, parameters: np.ndarray
    ) -> tuple[np.ndarray, float, bool, int]:
        """Damped Newton on the (smooth, convex) cost: (x, cost, converged, iterations).

        Converged when the gradient's largest entry is <= ``config.tolerance``. The full
        step is taken when it decreases the cost enough (Armijo) or when the decrease it
        promises is below the cost's rounding; otherwise it is halved. A step that no
        halving makes decrease the cost, or that leads to a non-finite gradient, ends the
        search unconverged at the last good iterate.
        """
        tolerance = self._config.tolerance
        cost, gradient, step, hessian = buffers.newton(x, parameters)
        if not np.isfinite(cost):
            raise RuntimeError("the pair cost is not finite at the warm start")
        for iteration in range(self._config.max_iterations):
            if np.abs(gradient).max() <= tolerance:
                return x, cost, True, iteration
            slope = float(gradient @ step)
            if not slope < 0.0:  # not a descent direction (or not finite): H is not PD
                step = self._newton_step(buffers.dense(hessian), gradient)
                slope = float(gradient @ step)
                if not slope < 0.0:
                    return x, cost, False, iteration
            trial = x + step
            trial_cost, trial_gradient, trial_step, trial_hessian = buffers.newton(
                trial, parameters
            )
            negligible = -slope < 1e-13 * (1.0 + abs(cost))
            if not (trial_cost <= cost + self._ARMIJO * slope or negligible):
                t = 0.5
                for _ in range(self._MAX_HALVINGS):
                    trial = x + t * step
                    # NaN fails the test too, and the step halves again.
                    if buffers.cost(trial, parameters) <= cost + self._ARMIJO * t * slope:
                        break
                    t *= 0.5
                else:
                    return x, cost, False, iteration
                trial_cost, trial_gradient, trial_step, trial_hessian = buffers.newton(
                    trial, parameters
                )
            if not (np.isfinite(trial_cost) and np.all(np.isfinite(trial_gradient))):
                return x, cost, False, iteration
            x, cost, gradient = trial, trial_cost, trial_gradient
            step, hessian = trial_step, trial_hessian
        converged = bool(np.abs(gradient).max() <= tolerance)
        return x, cost, converged, self._config.max_iterations

    @staticmethod
    def _newton_step(hessian: np.ndarray, gradient: np.ndarray) -> np.ndarray:
        """The fallback step: -H^-1 g by a dense solve, or where that is no descent
        direction (H not numerically positive definite), with H shifted by a growing
        multiple of the identity."""
        try:
            step = np.linalg.solve(hessian, -gradient)
            if gradient @ step < 0.0:
                return step
        except np.linalg.LinAlgError:
            pass
        scale = max(float(np.abs(np.diag(hessian)).max()), 1e-12)
        identity = np.eye(hessian.shape[0])
        shift = 1e-10 * scale
        for _ in range(40):
            try:
                np.linalg.cholesky(hessian + shift * identity)
            except np.linalg.LinAlgError:
                shift *= 4.0
                continue
            return np.linalg.solve(hessian + shift * identity, -gradient)
        return -gradient / scale


class _NewtonBuffers:
    """The pair solver's Functions evaluated on numpy memory: the compiled derivatives and
    CasADi's ``buffer`` for the step, no conversion of arguments and results (a plain call
    spent ~200 us converting ~500 parameters and a dense Hessian)."""

    def __init__(self, functions: _PairFunctions) -> None:
        size = functions.derivatives.nnz_in(0)
        self._x = np.zeros(size)
        self._p = np.zeros(functions.derivatives.nnz_in(1))
        self._f = np.zeros(1)
        self._g = np.zeros(size)
        self._h = np.zeros(functions.derivatives.nnz_out(2))
        self._step = np.zeros(size)
        self._scratch = np.zeros(size)
        self._derivatives = functions.derivatives_kernel.bind(
            [self._x, self._p], [self._f, self._g, self._h]
        )
        self._cost = functions.evaluate_kernel.bind([self._x, self._p], [self._f, self._scratch])
        self._step_buffer, self._step_eval = functions.step.buffer()
        self._step_buffer.set_arg(0, memoryview(self._h))
        self._step_buffer.set_arg(1, memoryview(self._g))
        self._step_buffer.set_res(0, memoryview(self._step))
        # The Hessian's nonzeros (column by column) into a C-ordered array as its
        # transpose: as the dense column-major copy CasADi wrote into it before.
        rows, columns = functions.derivatives.sparsity_out(2).get_triplet()
        self._dense_index = (np.asarray(columns), np.asarray(rows))
        self._size = size

    def newton(
        self, x: np.ndarray, parameters: np.ndarray
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Cost, gradient, Newton step -H^-1 g and the Hessian's nonzeros at x (copies)."""
        self._x[:], self._p[:] = x, parameters
        self._derivatives()
        self._step_eval()
        return float(self._f[0]), self._g.copy(), self._step.copy(), self._h.copy()

    def dense(self, nonzeros: np.ndarray) -> np.ndarray:
        """The (size, size) Hessian of its nonzeros from :meth:`newton`."""
        hessian = np.zeros((self._size, self._size))
        hessian[self._dense_index] = nonzeros
        return hessian

    def cost(self, x: np.ndarray, parameters: np.ndarray) -> float:
        self._x[:], self._p[:] = x, parameters
        self._cost()
        return float(self._f[0])


def _positive_definite(hessian: np.ndarray) -> np.ndarray:
    """(B,) whether each symmetric (B, n, n) matrix is finite and positive definite."""
    result = np.zeros(hessian.shape[0], dtype=bool)
    finite = np.all(np.isfinite(hessian), axis=(1, 2))
    if finite.any():
        eigenvalues = np.linalg.eigvalsh(hessian[finite])
        # Relative test: the smallest eigenvalue must stand out of round-off.
        scale = np.maximum(np.abs(eigenvalues).max(axis=1), 1.0)
        result[finite] = eigenvalues[:, 0] > 1e-10 * scale
    return result


class _EgoPlanFunction(torch.autograd.Function):
    """Forward: batch solve. Backward: implicit-function-theorem vector-Jacobian product."""

    @staticmethod
    def forward(
        ctx: torch.autograd.function.FunctionCtx,
        planner: EgoPlanner,
        start_state: torch.Tensor,
        goal: torch.Tensor,
        centers: torch.Tensor,
        semi_axes: torch.Tensor,
        mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        arrays = [
            t.detach().cpu().numpy().astype(np.float64)
            for t in (start_state, goal, centers, semi_axes, mask)
        ]
        solution = planner.solve(*arrays)
        ctx.planner, ctx.arrays, ctx.solution = planner, arrays, solution
        ctx.input_dtypes = [t.dtype for t in (start_state, goal, centers, semi_axes)]
        like = {"dtype": start_state.dtype, "device": start_state.device}
        valid = torch.from_numpy(solution.success).to(start_state.device)
        ctx.mark_non_differentiable(valid)
        return (
            torch.from_numpy(solution.positions).to(**like),
            torch.from_numpy(solution.velocities).to(**like),
            valid,
        )

    @staticmethod
    def backward(
        ctx: torch.autograd.function.FunctionCtx,
        grad_positions: torch.Tensor,
        grad_velocities: torch.Tensor,
        _grad_valid: torch.Tensor,
    ) -> tuple[torch.Tensor | None, ...]:
        gradients = ctx.planner.input_gradients(
            ctx.solution,
            *ctx.arrays,
            grad_positions.detach().cpu().numpy().astype(np.float64),
            grad_velocities.detach().cpu().numpy().astype(np.float64),
        )
        grad_start, grad_goal, grad_centers, grad_axes = (
            torch.from_numpy(g).to(dtype=dtype, device=grad_positions.device)
            for g, dtype in zip(gradients, ctx.input_dtypes, strict=True)
        )
        return None, grad_start, grad_goal, grad_centers, grad_axes, None


def ego_plan(
    planner: EgoPlanner,
    start_state: torch.Tensor,
    goal: torch.Tensor,
    centers: torch.Tensor,
    semi_axes: torch.Tensor,
    mask: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Differentiable decoder: (positions (B, T, D), velocities (B, T, D), valid (B,)).

    Shapes as in :meth:`EgoPlanner.solve`; the solve runs in float64 and the outputs come
    back in the dtype and device of ``start_state``. Gradients flow to ``start_state``,
    ``goal``, ``centers`` and ``semi_axes`` (not ``mask``); a sample with ``valid`` False
    (failed solve) has zero gradients, so mask it out of the loss and count it.
    """
    return _EgoPlanFunction.apply(planner, start_state, goal, centers, semi_axes, mask)
