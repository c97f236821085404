"""Random goals in a forest, re-issued as the quadrotor nears them, as a Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiscreteValues,
    EventStatus,
    LeafSystem,
)

from lflh_drake.forests import Forest
from lflh_drake.se3_control import STATE_SIZE
from lflh_drake.uav.goals import GoalConfig, choose_goal, goal_is_done


class RandomGoals(LeafSystem):
    """Issues random goals in ``forest`` (:mod:`lflh_drake.uav.goals`): a new one when the
    quadrotor is within ``config.reach_tolerance`` of the current one or it timed out.

    .. pydrake_system::

        name: RandomGoals
        input_ports:
        - state
        - uniform_samples
        output_ports:
        - goal
        - issue

    Input ``state``: QuadrotorPlant's 12-state (position in the first three slots, m).
    Input ``uniform_samples``: 3 ``config.candidates`` U[0, 1) numbers (pydrake's
    ``RandomSource``), the candidate goals of a draw.

    Output ``goal``: the current goal p_W (m). Output ``issue``: (time it was issued [s],
    goals issued so far).

    Discrete state: the goal and the issue, set at initialization (a first goal; if no
    candidate is free the body's own position is held until the next check) and checked
    every ``config.period`` s. Before any goal is issued, ``goal`` is the one the
    initialization will issue, computed from the inputs: a planner that reads its goal in
    its own initialization event (simultaneous with this one) sees the same goal.

    Parameters: ``forest`` (bounds and obstacles for free goals), ``config``.
    """

    def __init__(self, forest: Forest, config: GoalConfig | None = None) -> None:
        super().__init__()
        self._forest = forest
        self._config = GoalConfig() if config is None else config
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._uniforms_port = self.DeclareVectorInputPort(
            "uniform_samples", 3 * self._config.candidates
        )
        self._goal_index = self.DeclareDiscreteState(3)
        self._issue_index = self.DeclareDiscreteState(2)
        self.DeclareVectorOutputPort(
            "goal",
            3,
            self._calc_goal,
            prerequisites_of_calc={
                self.discrete_state_ticket(self._goal_index),
                self.discrete_state_ticket(self._issue_index),
                self._state_port.ticket(),
                self._uniforms_port.ticket(),
            },
        )
        self.DeclareStateOutputPort("issue", self._issue_index)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._config.period, 0.0, self._update)

    @property
    def config(self) -> GoalConfig:
        return self._config

    def _choose(self, context: Context) -> np.ndarray | None:
        p_W = self._state_port.Eval(context)[0:3]
        return choose_goal(p_W, self._uniforms_port.Eval(context), self._forest, self._config)

    def _draw(self, context: Context, discrete_state: DiscreteValues, fallback: np.ndarray) -> None:
        goal = self._choose(context)
        if goal is None:
            discrete_state.set_value(self._goal_index, fallback)
            return
        count = context.get_discrete_state(self._issue_index).GetAtIndex(1)
        discrete_state.set_value(self._goal_index, goal)
        discrete_state.set_value(self._issue_index, [context.get_time(), count + 1.0])

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        self._draw(context, discrete_state, self._state_port.Eval(context)[0:3])
        return EventStatus.Succeeded()

    def _update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        goal = context.get_discrete_state(self._goal_index).CopyToVector()
        issued_at = context.get_discrete_state(self._issue_index).GetAtIndex(0)
        p_W = self._state_port.Eval(context)[0:3]
        if goal_is_done(p_W, goal, issued_at, context.get_time(), self._config):
            self._draw(context, discrete_state, goal)
        return EventStatus.Succeeded()

    def _calc_goal(self, context: Context, output: BasicVector) -> None:
        if context.get_discrete_state(self._issue_index).GetAtIndex(1) > 0.0:
            output.SetFromVector(context.get_discrete_state(self._goal_index).CopyToVector())
            return
        goal = self._choose(context)
        output.SetFromVector(self._state_port.Eval(context)[0:3] if goal is None else goal)
