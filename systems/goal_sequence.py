"""A fixed sequence of goals, each issued when the quadrotor reaches the one before, as a
Drake system (the goal manager of ``lflh uav evaluate``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, EventStatus, LeafSystem, State

from lflh_drake.se3_control import STATE_SIZE


@dataclass(frozen=True)
class GoalProgress:
    """Which goal is current: its ``index`` into the sequence, the simulation time (s)
    it was issued at and the body position p_W (m) it was issued from."""

    index: int
    issued_time: float
    issued_from: tuple[float, float, float]


class GoalSequence(LeafSystem):
    """Issues ``goals[0]``, then ``goals[k + 1]`` once the body is within ``tolerance`` of
    ``goals[k]``; after the last of a finite sequence it keeps the last.

    .. pydrake_system::

        name: GoalSequence
        input_ports:
        - state
        output_ports:
        - goal

    Input ``state``: QuadrotorPlant's 12-state (position p_W in the first three slots,
    m). Output ``goal``: the current goal p_W (m).

    Abstract state: a :class:`GoalProgress`, set at initialization (goal 0 issued from
    the body's position at t = 0) and checked every ``period`` s from t = 0: arrival is
    the body origin within ``tolerance`` (m, 3D) of the goal at a check.

    Parameters: ``goals`` in W (m): a (K, 3) array, or an unbounded sequence whose
    ``goals[k]`` is (3,) and always the same for the same k (e.g.
    :class:`lflh_drake.uav.paths.GoalDraws`, which draws them as they are needed);
    ``tolerance`` (m), ``period`` (s).
    """

    def __init__(self, goals: ArrayLike | Sequence, tolerance: float, period: float = 0.01) -> None:
        super().__init__()
        if isinstance(goals, np.ndarray | list | tuple):
            goals = np.array(goals, dtype=float)
            if goals.ndim != 2 or goals.shape[1] != 3 or len(goals) == 0:
                raise ValueError(f"goals must have shape (K >= 1, 3), got {goals.shape}")
            if not np.all(np.isfinite(goals)):
                raise ValueError("goals must be finite")
            goals.setflags(write=False)
            self._count = len(goals)
        else:
            self._count = None  # unbounded
        if not tolerance > 0.0 or not period > 0.0:
            raise ValueError(f"need tolerance > 0 and period > 0, got {tolerance}, {period}")
        self._goals = goals
        self._tolerance = float(tolerance)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._progress_index = self.DeclareAbstractState(
            AbstractValue.Make(GoalProgress(0, 0.0, (0.0, 0.0, 0.0)))
        )
        self.DeclareVectorOutputPort(
            "goal",
            3,
            self._calc_goal,
            prerequisites_of_calc={self.abstract_state_ticket(self._progress_index)},
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    @property
    def goals(self) -> np.ndarray | Sequence:
        """The sequence as given (a read-only (K, 3) array for a finite one)."""
        return self._goals

    def goal(self, index: int) -> np.ndarray:
        """(3,) goal ``index`` (m)."""
        return np.asarray(self._goals[index], dtype=float).reshape(3)

    @property
    def tolerance(self) -> float:
        return self._tolerance

    def progress(self, context: Context) -> GoalProgress:
        """The current :class:`GoalProgress` in this system's ``context``."""
        return context.get_abstract_state(self._progress_index).get_value()

    def _issue(self, state: State, index: int, time: float, p_W: np.ndarray) -> None:
        progress = GoalProgress(int(index), float(time), tuple(float(v) for v in p_W))
        state.get_mutable_abstract_state(self._progress_index).set_value(progress)

    def _initialize(self, context: Context, state: State) -> EventStatus:
        self._issue(state, 0, context.get_time(), self._state_port.Eval(context)[0:3])
        return EventStatus.Succeeded()

    def _update(self, context: Context, state: State) -> EventStatus:
        index = self.progress(context).index
        p_W = self._state_port.Eval(context)[0:3]
        arrived = np.linalg.norm(p_W - self.goal(index)) <= self._tolerance
        if arrived and (self._count is None or index + 1 < self._count):
            self._issue(state, index + 1, context.get_time(), p_W)
        return EventStatus.Succeeded()

    def _calc_goal(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.goal(self.progress(context).index))
