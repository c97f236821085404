"""A stand-in planner that ignores obstacles: minimum-jerk straight lines to the goal."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import STATE_SIZE, sample_reference
from lflh_drake.uav.references import minimum_jerk_to_point


class StraightLinePlanner(LeafSystem):
    """Flies straight at the goal: a new minimum-jerk flight from where the reference is
    each time the goal changes (:func:`lflh_drake.uav.references.minimum_jerk_to_point`).

    Sees no obstacles: it stands in for a real planner where the diagram, not the
    planning, is under test (it crashes into a forest as soon as a tree is in the way).

    .. pydrake_system::

        name: StraightLinePlanner
        input_ports:
        - state
        - goal
        output_ports:
        - reference

    Input ``state``: QuadrotorPlant's 12-state, read at initialization (the reference then
    holds the body's position). Input ``goal``: p_W (m).

    Output ``reference`` (abstract): a ``PiecewisePolynomial`` p_W (m) against absolute
    time, for the SE(3) controller.

    Abstract state: (goal planned for, reference), reset at every initialization and
    checked every ``period`` s.

    Parameters: ``quadrotor`` (max_velocity, max_acceleration), ``period`` (s).
    """

    def __init__(self, quadrotor: QuadrotorConfig = QUADROTOR, period: float = 0.1) -> None:
        super().__init__()
        self._quadrotor = quadrotor
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._goal_port = self.DeclareVectorInputPort("goal", 3)
        self._plan_index = self.DeclareAbstractState(
            AbstractValue.Make((np.full(3, np.nan), PiecewisePolynomial(np.zeros((3, 1)))))
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "reference",
            lambda: AbstractValue.Make(PiecewisePolynomial(np.zeros((3, 1)))),
            self._calc_reference,
            prerequisites_of_calc={self.abstract_state_ticket(self._plan_index)},
        )

    def _initialize(self, context: Context, state: State) -> EventStatus:
        p_W = self._state_port.Eval(context)[0:3]
        hold = PiecewisePolynomial(np.asarray(p_W, dtype=float).reshape(3, 1))
        state.get_mutable_abstract_state(self._plan_index).set_value((np.full(3, np.nan), hold))
        return EventStatus.Succeeded()

    def _update(self, context: Context, state: State) -> EventStatus:
        planned_for, reference = context.get_abstract_state(self._plan_index).get_value()
        goal = np.array(self._goal_port.Eval(context))
        if np.array_equal(goal, planned_for):
            return EventStatus.DidNothing()
        t = context.get_time()
        p, v, a, _ = sample_reference(reference, t)
        c = self._quadrotor
        flight = minimum_jerk_to_point(t, p, v, a, goal, c.max_velocity, c.max_acceleration)
        state.get_mutable_abstract_state(self._plan_index).set_value((goal, flight))
        return EventStatus.Succeeded()

    def _calc_reference(self, context: Context, output: AbstractValue) -> None:
        output.set_value(context.get_abstract_state(self._plan_index).get_value()[1])
