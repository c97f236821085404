"""Episode monitors: footprint collision, goal and timeout checks for closed-loop runs.

The geometric checks are plain functions; :class:`EpisodeMonitor` combines them into the
callable that ``Simulator.set_monitor`` calls after every simulator step, and stops the
run (``EventStatus.ReachedTermination``) on the first of collision, goal or timeout.

Frames: W the world, B the robot body (x forward, y left, origin at the footprint's
centre). ``X_WB`` is (x, y, yaw) in m, m, rad.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.systems.framework import Context, EventStatus, System

from lflh_drake.footprint import min_disc_distance
from lflh_drake.metrics import CLOCK_START_DISTANCE, interpolate_crossing


def footprint_clearance(
    X_WB: ArrayLike,
    footprint: tuple[float, float],
    centers: ArrayLike,
    radii: float | ArrayLike,
) -> float:
    """Smallest signed footprint-disc distance (m); +inf without discs."""
    return min_disc_distance(X_WB, footprint, centers, radii)


def in_collision(
    X_WB: ArrayLike,
    footprint: tuple[float, float],
    centers: ArrayLike,
    radii: float | ArrayLike,
) -> bool:
    """Whether the footprint touches or overlaps any disc (any contact is a collision)."""
    return footprint_clearance(X_WB, footprint, centers, radii) <= 0.0


def goal_reached(p_WB: ArrayLike, goal_xy: ArrayLike, tolerance: float) -> bool:
    """Whether the body origin lies within ``tolerance`` (m) of the goal."""
    offset = np.asarray(p_WB, dtype=float)[:2] - np.asarray(goal_xy, dtype=float)
    return bool(np.hypot(*offset) <= tolerance)


def timed_out(time_s: float, clock_start_s: float, time_limit: float) -> bool:
    """Whether the run has used up ``time_limit`` (s).

    The limit counts from the traversal clock's start (the robot has moved 0.1 m); a
    robot that has not started within ``time_limit`` of the episode's start times out
    too (``clock_start_s`` NaN).
    """
    origin = 0.0 if math.isnan(clock_start_s) else clock_start_s
    return time_s - origin >= time_limit


@dataclass
class EpisodeOutcome:
    """What an :class:`EpisodeMonitor` saw. Times in s of simulated time."""

    reason: str | None = None  # "collision", "goal", "timeout"; None while running
    end_time: float = math.nan  # goal: interpolated arrival; else the step that ended it
    clock_start_time: float = math.nan  # robot 0.1 m from its start (interpolated)
    min_clearance: float = math.inf  # m, smallest footprint-disc distance seen
    goal_distance: float = math.nan  # m, body origin to goal at the end
    steps: int = 0  # monitor calls (simulator steps)

    @property
    def success(self) -> bool:
        return self.reason == "goal"

    @property
    def traversal_time(self) -> float:
        """end_time - clock_start_time (s); NaN if the clock never started."""
        return self.end_time - self.clock_start_time


class EpisodeMonitor:
    """``Simulator.set_monitor`` callable: stops on collision, goal or timeout.

    Reads the pose of ``plant`` (a system whose continuous state starts with x, y, yaw,
    e.g. ``JackalPlant``) from the root context after each step. The collision check is
    exact (box footprint vs discs); the goal crossing and the traversal clock start are
    interpolated between steps, so their times do not depend on the step size. Checks run
    in the order collision, goal, timeout: a step that both touches a cylinder and enters
    the goal region is a collision.

    For a plant without that continuous state (the multibody Jackal), ``pose`` reads X_WB
    from the root context; ``contact`` decides collisions instead of the footprint
    clearance (it gets the root context and the exact 2D clearance, which is still what
    ``min_clearance`` records).
    """

    def __init__(
        self,
        plant: System,
        footprint: tuple[float, float],
        disc_centers: ArrayLike,
        disc_radius: float,
        goal_xy: ArrayLike,
        goal_tolerance: float,
        time_limit: float,
        clock_start_distance: float = CLOCK_START_DISTANCE,
        pose: Callable[[Context], np.ndarray] | None = None,
        contact: Callable[[Context, float], bool] | None = None,
    ) -> None:
        if not time_limit > 0.0:
            raise ValueError(f"time_limit must be > 0, got {time_limit}")
        if not goal_tolerance > 0.0:
            raise ValueError(f"goal_tolerance must be > 0, got {goal_tolerance}")
        self._plant = plant
        self._footprint = tuple(float(v) for v in footprint)
        self._centers = np.asarray(disc_centers, dtype=float).reshape(-1, 2)
        self._radius = float(disc_radius)
        self._goal_xy = np.asarray(goal_xy, dtype=float).reshape(2)
        self._tolerance = float(goal_tolerance)
        self._time_limit = float(time_limit)
        self._clock_start_distance = float(clock_start_distance)
        self._pose = pose
        self._contact = contact
        self.reset()

    def reset(self) -> None:
        """Forget the previous episode."""
        self.outcome = EpisodeOutcome()
        self._start_xy: np.ndarray | None = None
        self._previous: tuple[float, float, float] | None = None  # t, moved, goal distance

    @property
    def time_limit(self) -> float:
        return self._time_limit

    def clearance(self, X_WB: np.ndarray) -> float:
        """Smallest footprint-disc distance (m) at X_WB (exact; +inf without discs)."""
        return footprint_clearance(X_WB, self._footprint, self._centers, self._radius)

    def __call__(self, root_context: Context) -> EventStatus:
        if self._pose is None:
            context = self._plant.GetMyContextFromRoot(root_context)
            X_WB = context.get_continuous_state_vector().CopyToVector()[:3]
        else:
            X_WB = np.asarray(self._pose(root_context), dtype=float)[:3]
        time = root_context.get_time()
        outcome = self.outcome
        outcome.steps += 1
        if self._start_xy is None:
            self._start_xy = X_WB[:2].copy()
        moved = float(np.hypot(*(X_WB[:2] - self._start_xy)))
        goal_distance = float(np.hypot(*(X_WB[:2] - self._goal_xy)))
        previous, self._previous = self._previous, (time, moved, goal_distance)
        outcome.goal_distance = goal_distance

        if math.isnan(outcome.clock_start_time) and moved >= self._clock_start_distance:
            outcome.clock_start_time = (
                time
                if previous is None
                else interpolate_crossing(
                    previous[0], previous[1], time, moved, self._clock_start_distance
                )
            )
        clearance = self.clearance(X_WB)
        outcome.min_clearance = min(outcome.min_clearance, clearance)
        touching = (
            clearance <= 0.0 if self._contact is None else self._contact(root_context, clearance)
        )
        if touching:
            return self._terminate("collision", time)
        if goal_distance <= self._tolerance:
            arrival = (
                time
                if previous is None
                else interpolate_crossing(
                    previous[0], -previous[2], time, -goal_distance, -self._tolerance
                )
            )
            return self._terminate("goal", arrival)
        if timed_out(time, outcome.clock_start_time, self._time_limit):
            origin = 0.0 if math.isnan(outcome.clock_start_time) else outcome.clock_start_time
            return self._terminate("timeout", origin + self._time_limit)
        return EventStatus.Succeeded()

    def _terminate(self, reason: str, end_time: float) -> EventStatus:
        self.outcome.reason = reason
        self.outcome.end_time = float(end_time)
        return EventStatus.ReachedTermination(self._plant, reason)
