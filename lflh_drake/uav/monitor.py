"""The evaluation's flight monitor: collision of the body sphere, goals and distances.

:class:`FlightMonitor` is the callable that ``Simulator.set_monitor`` calls after every
simulator step. It moves a :class:`~lflh_drake.uav.paths.SweptSphereCheck` along the
body origin, so a contact anywhere on the segment between two steps counts (the segment
is the chord of the flown arc: at 100 Hz and 10 m/s^2 the arc strays at most
a dt^2 / 8 = 0.1 mm from it), and stops the run (``EventStatus.ReachedTermination``) at
the first one. It also splits the flown distance among the goals of a
:class:`~lflh_drake.systems.goal_sequence.GoalSequence`: a step belongs to the goal that
is current at its end (the sequence switches at update times, which are step
boundaries).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import Context, EventStatus, System

from lflh_drake.systems.goal_sequence import GoalSequence
from lflh_drake.uav.paths import SweptSphereCheck


@dataclass
class GoalAttempt:
    """One goal of a flight: where and when it was issued, how it ended.

    ``outcome`` is ``"reached"``, ``"collision"`` (the body collided on the way),
    ``"cap"`` (the time cap ended the flight first) or ``""`` while flying. Times in s
    of simulated time, distances in m.
    """

    index: int
    goal: np.ndarray  # (3,) m
    issued_time: float
    issued_from: np.ndarray  # (3,) m, the body position when it was issued
    end_time: float = math.nan
    flown: float = 0.0  # m, path length from issue to end
    outcome: str = ""

    @property
    def success(self) -> bool:
        return self.outcome == "reached"

    @property
    def counted(self) -> bool:
        """Whether the goal counts in SPL: reached, or failed by a collision (a goal the
        cap cut short was neither)."""
        return self.outcome in ("reached", "collision")


@dataclass
class FlightOutcome:
    """What a :class:`FlightMonitor` saw of one flight."""

    end: str | None = None  # "collision" or "cap"; None while flying
    end_time: float = math.nan  # s: the interpolated contact, or the cap
    distance: float = 0.0  # m flown until the end
    attempts: list[GoalAttempt] = field(default_factory=list)
    collision_point: np.ndarray | None = None  # (3,) body origin at the contact
    min_clearance: float = math.inf  # m, the smallest centre-obstacle distance queried
    steps: int = 0  # monitor calls
    clearance_queries: int = 0  # steps whose segment needed distance queries

    @property
    def goals_reached(self) -> int:
        return sum(attempt.success for attempt in self.attempts)


class FlightMonitor:
    """``Simulator.set_monitor`` callable: stops at the first contact of the body sphere.

    Reads the position of ``plant`` (QuadrotorPlant: p_W in its first three states) and
    the :class:`GoalSequence` progress from the root context after each step. Call
    :meth:`finish` after the simulation to close the open goal.
    """

    def __init__(self, plant: System, goals: GoalSequence, sweep: SweptSphereCheck) -> None:
        self._plant = plant
        self._goals = goals
        self._sweep = sweep
        self.outcome = FlightOutcome()
        self._previous: tuple[float, np.ndarray] | None = None

    def __call__(self, root_context: Context) -> EventStatus:
        time = root_context.get_time()
        state = self._plant.GetMyContextFromRoot(root_context).get_continuous_state_vector()
        p_W = state.CopyToVector()[0:3]
        if not np.all(np.isfinite(p_W)):
            raise RuntimeError(f"the quadrotor's state is not finite at t = {time:.3f} s")
        outcome = self.outcome
        outcome.steps += 1
        progress = self._goals.progress(self._goals.GetMyContextFromRoot(root_context))
        attempts = outcome.attempts
        while not attempts or attempts[-1].index < progress.index:
            if attempts:
                attempts[-1].outcome = "reached"
                attempts[-1].end_time = progress.issued_time
            index = attempts[-1].index + 1 if attempts else progress.index
            attempts.append(
                GoalAttempt(
                    index=index,
                    goal=self._goals.goal(index),
                    issued_time=progress.issued_time,
                    issued_from=np.array(progress.issued_from),
                )
            )
        previous, self._previous = self._previous, (time, p_W.copy())
        contact = self._sweep.advance(p_W)
        outcome.min_clearance = self._sweep.min_clearance
        outcome.clearance_queries = self._sweep.queries
        if previous is None:
            if contact is not None:
                return self._collide(time, p_W, 0.0)
            return EventStatus.Succeeded()
        step = float(np.linalg.norm(p_W - previous[1]))
        if contact is not None:
            p_contact = previous[1] + contact * (p_W - previous[1])
            t_contact = previous[0] + contact * (time - previous[0])
            return self._collide(t_contact, p_contact, contact * step)
        outcome.distance += step
        attempts[-1].flown += step
        return EventStatus.Succeeded()

    def _collide(self, time: float, p_W: np.ndarray, step: float) -> EventStatus:
        outcome = self.outcome
        outcome.distance += step
        outcome.end, outcome.end_time = "collision", float(time)
        outcome.collision_point = np.array(p_W, dtype=float)
        attempt = outcome.attempts[-1]
        attempt.flown += step
        attempt.outcome, attempt.end_time = "collision", float(time)
        return EventStatus.ReachedTermination(self._plant, "collision")

    def finish(self, time: float) -> FlightOutcome:
        """Close the flight at ``time`` (s): without a collision, the cap ended it."""
        outcome = self.outcome
        if outcome.end is None:
            outcome.end, outcome.end_time = "cap", float(time)
            if outcome.attempts and not outcome.attempts[-1].outcome:
                outcome.attempts[-1].outcome = "cap"
                outcome.attempts[-1].end_time = float(time)
        return outcome
