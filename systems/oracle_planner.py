"""The oracle planner of the quadrotor (true forest, shortest path) as a Drake system."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.forests import Forest
from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import STATE_SIZE, sample_reference
from lflh_drake.uav.oracle import OracleConfig, oracle_reference
from lflh_drake.uav.paths import flight_plane


@dataclass(frozen=True)
class _Plan:
    goal: tuple[float, float, float]
    trajectory: PiecewisePolynomial


class OraclePlanner(LeafSystem):
    """Flies the shortest path of the true forest to each goal (a harness check, not a
    baseline: it has no camera).

    .. pydrake_system::

        name: OraclePlanner
        input_ports:
        - state
        - goal
        output_ports:
        - reference

    Input ``state``: QuadrotorPlant's 12-state (p_W first, m). Input ``goal``: (3,) the
    goal p_W (m). Output ``reference`` (abstract): a ``PiecewisePolynomial`` of p_W (3
    rows) against absolute simulation time, :func:`lflh_drake.uav.oracle.oracle_reference`.

    It has the contract of the quadrotor's planners (state, goal in; reference out) except
    ``depth_image``, which it does not need. Abstract state: the goal planned for and its
    trajectory, planned at initialization from the body at rest and again, from where the
    reference is then, whenever the goal input changes (checked every
    ``config.check_period`` s).

    Parameters: ``forest`` (planned around at the start's altitude with the sphere radius
    of ``robot`` plus each of ``config.margins`` in turn), ``robot``, ``config``,
    ``altitude`` (m; default the start's).
    """

    def __init__(
        self,
        forest: Forest,
        robot: QuadrotorConfig = QUADROTOR,
        config: OracleConfig | None = None,
        altitude: float | None = None,
    ) -> None:
        super().__init__()
        self._config = OracleConfig() if config is None else config
        altitude = float(forest.start[2]) if altitude is None else float(altitude)
        self._planes = [
            flight_plane(forest, altitude, robot.collision_radius + margin)
            for margin in self._config.margins
        ]
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._goal_port = self.DeclareVectorInputPort("goal", 3)
        hold = PiecewisePolynomial(np.zeros((3, 1)))
        self._plan_index = self.DeclareAbstractState(
            AbstractValue.Make(_Plan((np.nan, np.nan, np.nan), hold))
        )
        self.DeclareAbstractOutputPort(
            "reference",
            lambda: AbstractValue.Make(hold),
            self._calc_reference,
            prerequisites_of_calc={self.abstract_state_ticket(self._plan_index)},
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._config.check_period, 0.0, self._check)

    def _plan(self, context: Context, state: State, p_W: np.ndarray, v_W: np.ndarray) -> None:
        goal = self._goal_port.Eval(context)
        trajectory = oracle_reference(
            self._planes, p_W, v_W, goal, context.get_time(), self._config
        )
        plan = _Plan(tuple(float(g) for g in goal), trajectory)
        state.get_mutable_abstract_state(self._plan_index).set_value(plan)

    def _initialize(self, context: Context, state: State) -> EventStatus:
        self._plan(context, state, self._state_port.Eval(context)[0:3], np.zeros(3))
        return EventStatus.Succeeded()

    def _check(self, context: Context, state: State) -> EventStatus:
        plan = context.get_abstract_state(self._plan_index).get_value()
        if np.array_equal(self._goal_port.Eval(context), plan.goal):
            return EventStatus.Succeeded()
        p_d, v_d, _, _ = sample_reference(plan.trajectory, context.get_time())
        self._plan(context, state, p_d, v_d)
        return EventStatus.Succeeded()

    def _calc_reference(self, context: Context, output: AbstractValue) -> None:
        output.set_value(context.get_abstract_state(self._plan_index).get_value().trajectory)
