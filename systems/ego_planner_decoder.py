"""The LfLH decoder (Ego-Planner) as a Drake system."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import BsplineBasis, KnotVectorType
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer
from pydrake.trajectories import BsplineTrajectory

from lflh_drake.ego_planner import EgoPlanner, EgoPlannerConfig, EllipsoidObstacles


@dataclass(frozen=True, eq=False)
class EgoTrajectory:
    """One decoded plan: a uniform cubic B-spline and its samples at the plan's times.

    Attributes:
        control_points: (n, D) control points (m); the spline runs over
            [0, (n - 3) knot_span] s.
        knot_span: dt (s).
        positions: (T, D) positions at t = 0, plan_dt, .. (m).
        velocities: (T, D) velocities at the same times (m/s).
        success: whether the solve reached a strict local minimum; if not, the
            trajectory is the obstacle-free warm start.
    """

    control_points: np.ndarray
    knot_span: float
    positions: np.ndarray
    velocities: np.ndarray
    success: bool

    def to_bspline_trajectory(self) -> BsplineTrajectory:
        """The same curve as a Drake :class:`BsplineTrajectory` (value(t) is a (D, 1))."""
        num_control_points = self.control_points.shape[0]
        duration = (num_control_points - 3) * self.knot_span
        # kUniform puts knots at (i - 3) dt: the valid interval is exactly [0, duration].
        basis = BsplineBasis(4, num_control_points, KnotVectorType.kUniform, 0.0, duration)
        return BsplineTrajectory(basis, [q.reshape(-1, 1) for q in self.control_points])


class EgoPlannerDecoder(LeafSystem):
    """Ego-Planner from the current state to a goal among ellipse/ellipsoid obstacles.

    .. pydrake_system::

        name: EgoPlannerDecoder
        input_ports:
        - start_state
        - goal
        - obstacles (optional)
        output_ports:
        - trajectory
        - positions

    Input ports:
        start_state: 3 D values (p0 [m], v0 [m/s], a0 [m/s^2]), each a D-vector, in the
            plan's frame (for LfLH the robot's frame at t = 0).
        goal: D values, the end position (m).
        obstacles: an :class:`EllipsoidObstacles` (abstract) of at most
            ``config.num_obstacles`` obstacles; unconnected, the plan has no obstacles.

    Output ports:
        trajectory: an :class:`EgoTrajectory` (abstract): the B-spline, its samples and
            the solve's success flag.
        positions: T D values, the positions at t = 0, plan_dt, .. flattened point by
            point (x0, y0, x1, y1, .. in 2D) (m).

    Parameters: ``config``, an :class:`EgoPlannerConfig` (dimension D, obstacle slots,
    weights, clearance 0.5 m, limits 2 m/s and 6 m/s^2, 125 samples at 0.02 s by
    default).

    Both outputs come from one solve per change of the inputs (a cache entry), by the
    same :class:`lflh_drake.ego_planner.EgoPlanner` the training loop uses (B = 1).
    There is no state.
    """

    def __init__(self, config: EgoPlannerConfig | None = None) -> None:
        super().__init__()
        self._planner = EgoPlanner(config)
        config = self._planner.config
        self._dim = config.dim
        self._start_state_port = self.DeclareVectorInputPort("start_state", 3 * config.dim)
        self._goal_port = self.DeclareVectorInputPort("goal", config.dim)
        self._obstacles_port = self.DeclareAbstractInputPort(
            "obstacles", AbstractValue.Make(EllipsoidObstacles.empty(config.dim))
        )
        n, samples = config.num_control_points, config.plan_samples
        model = EgoTrajectory(
            control_points=np.zeros((n, config.dim)),
            knot_span=config.knot_span,
            positions=np.zeros((samples, config.dim)),
            velocities=np.zeros((samples, config.dim)),
            success=False,
        )
        self._solution = self.DeclareCacheEntry(
            "Ego-Planner solve",
            ValueProducer(allocate=AbstractValue.Make(model).Clone, calc=self._calc_solution),
            {self.all_input_ports_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "trajectory",
            AbstractValue.Make(model).Clone,
            self._calc_trajectory,
            {self._solution.ticket()},
        )
        self.DeclareVectorOutputPort(
            "positions",
            samples * config.dim,
            self._calc_positions,
            {self._solution.ticket()},
        )

    @property
    def planner(self) -> EgoPlanner:
        return self._planner

    def _calc_solution(self, context: Context, value: AbstractValue) -> None:
        obstacles = (
            self._obstacles_port.Eval(context)
            if self._obstacles_port.HasValue(context)
            else EllipsoidObstacles.empty(self._dim)
        )
        if not isinstance(obstacles, EllipsoidObstacles) or obstacles.dim != self._dim:
            raise ValueError(
                f"the obstacles input must be an EllipsoidObstacles of dimension {self._dim}"
            )
        start_state = self._start_state_port.Eval(context).reshape(1, 3, self._dim)
        goal = self._goal_port.Eval(context).reshape(1, self._dim)
        solution = self._planner.solve(
            start_state,
            goal,
            obstacles.centers[None],
            obstacles.semi_axes[None],
            obstacles.mask[None].astype(np.float64),
        )
        value.set_value(
            EgoTrajectory(
                control_points=solution.control_points[0],
                knot_span=solution.knot_span,
                positions=solution.positions[0],
                velocities=solution.velocities[0],
                success=bool(solution.success[0]),
            )
        )

    def _calc_trajectory(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self._solution.Eval(context))

    def _calc_positions(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._solution.Eval(context).positions.reshape(-1))
