"""Ego-Planner's replanning state machine (its ``ego_replan_fsm``), without Drake.

One :class:`EgoReplanFsm` flies one goal at a time on its own perception:

- :meth:`~EgoReplanFsm.fuse` (camera rate): a depth frame into the voxel map, the map
  recentred on the body; while flying, the current trajectory is checked against the map
  and replanned at once if it collides; if no new plan is found and the collision is less
  than ``emergency_time`` ahead, an emergency stop.
- :meth:`~EgoReplanFsm.replan` (10 Hz): a new plan from the current trajectory's state
  toward the local target (Ego-Planner's planFromCurrentTraj: from the trajectory, then a
  fresh quintic, then a quintic through a random detour; then, our addition, the A* path
  to the local target as the initial guess), or, for a new goal and after
  an emergency stop once the body is slower than ``stop_speed``, from the odometry.
  A failed replan keeps the current trajectory (unless it collides within
  ``emergency_time``); a breakdown inside the solver is a logged emergency stop, never an
  exception. Within ``no_replan_distance`` of the goal nothing is replanned; when the
  trajectory that ends at the goal is over, the goal is reached.

The trajectory is always defined: before the first plan and after reaching the goal it
holds a point. Modes are :class:`PlannerMode`. Units m, s; frame W.
"""

from __future__ import annotations

import logging
import time as _time
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.navigation.astar3d import astar_path
from lflh_drake.navigation.ego_local_planner import (
    EgoLocalPlanner,
    EgoLocalPlannerConfig,
    LocalPlan,
    first_collision,
    local_target,
    stopping_control_points,
)
from lflh_drake.navigation.voxel_map import CameraIntrinsics, VoxelMap

_LOG = logging.getLogger(__name__)


class PlannerMode(IntEnum):
    """Ego-Planner's FSM states (its INIT and SEQUENTIAL_START have no use here)."""

    WAIT_GOAL = 0  # no goal: hold
    NEW_TRAJECTORY = 1  # a new goal: plan from the odometry
    FLYING = 2  # following the trajectory, replanning
    EMERGENCY_STOP = 3  # braking; plans again from the odometry once slow
    GOAL_REACHED = 4


@dataclass
class ComponentTimes:
    """CPU time (s, this thread's: other processes' load does not count) spent so far, by
    component, and how often each ran."""

    fusion: float = 0.0
    check: float = 0.0
    replan: float = 0.0
    fusions: int = 0
    checks: int = 0
    replans: int = 0


def hold_plan(position: ArrayLike, time: float) -> LocalPlan:
    """A trajectory that stays at ``position`` from ``time`` on (7 equal control points)."""
    control = np.repeat(np.asarray(position, dtype=np.float64).reshape(1, 3), 7, axis=0)
    return LocalPlan(control, 0.1, float(time), True, "hold")


@dataclass
class EgoReplanFsm:
    """The per-flight state of Ego-Planner: map, trajectory, mode, goal and counters.

    Attributes:
        planner: the replan algorithm (shareable between flights: it holds only the
            CasADi Functions).
        map: the local voxel map.
        trajectory: the plan being flown (absolute time).
        mode: the FSM state.
        goal, global_start: the global path is the segment global_start -> goal.
        num_replans, num_failures, num_emergency_stops: counters.
        last_reason: the last replan's outcome ("ok" or why it failed).
        times: wall time per component.
    """

    planner: EgoLocalPlanner
    map: VoxelMap
    trajectory: LocalPlan
    mode: PlannerMode = PlannerMode.WAIT_GOAL
    goal: np.ndarray | None = None
    global_start: np.ndarray | None = None
    num_replans: int = 0
    num_failures: int = 0
    num_emergency_stops: int = 0
    last_reason: str = ""
    times: ComponentTimes = field(default_factory=ComponentTimes)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    consecutive_failures: int = 0

    @classmethod
    def create(
        cls, planner: EgoLocalPlanner, position: ArrayLike, time: float = 0.0, seed: int = 0
    ) -> EgoReplanFsm:
        """A fresh flight at rest at ``position``: an empty map centred there, holding."""
        position = np.asarray(position, dtype=np.float64).reshape(3)
        voxel_map = VoxelMap(planner.config.voxel_map, center=position[:2])
        return cls(planner, voxel_map, hold_plan(position, time), rng=np.random.default_rng(seed))

    @property
    def config(self) -> EgoLocalPlannerConfig:
        return self.planner.config

    @property
    def emergency(self) -> bool:
        return self.mode == PlannerMode.EMERGENCY_STOP

    def set_goal(self, goal: ArrayLike, position: ArrayLike) -> None:
        """A new global goal: the global path runs from ``position`` to it."""
        goal = np.asarray(goal, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be a finite (3,) point in W, got {goal}")
        self.goal = goal
        self.global_start = np.asarray(position, dtype=np.float64).reshape(3).copy()
        self.mode = PlannerMode.NEW_TRAJECTORY

    # -- perception ----------------------------------------------------------------------

    def fuse(
        self,
        depth: np.ndarray,
        X_WC: np.ndarray,
        camera: CameraIntrinsics,
        time: float,
        position: ArrayLike,
        velocity: ArrayLike,
    ) -> None:
        """Fuse a frame, recentre the map, and react if the trajectory now collides."""
        started = _time.thread_time()
        self.map.recenter(np.asarray(position)[:2])
        self.map.insert_depth(depth, X_WC, camera)
        self.times.fusion += _time.thread_time() - started
        self.times.fusions += 1
        if self.mode != PlannerMode.FLYING:
            return
        if self.collision_time(time) is not None:
            self._react(self._replan_from_trajectory(time), time, position, velocity)

    def collision_time(self, time: float) -> float | None:
        """Absolute time of the first point of the trajectory from ``time`` to the end of
        its checked fraction that collides (:func:`~lflh_drake.navigation.
        ego_local_planner.first_collision`: inside the inflated map, unless it is leaving
        it), or None."""
        started = _time.thread_time()
        plan = self.trajectory
        end = plan.start_time + plan.duration * self.config.checked_fraction
        result = None
        if end > time:
            length = float(np.linalg.norm(np.diff(plan.control_points, axis=0), axis=1).sum())
            count = max(int(np.ceil(length / (0.5 * self.map.resolution))), 2)
            times = np.linspace(time, end, count)
            result = first_collision(self.map, plan.sample(times), times, self.config.escape_time)
        self.times.check += _time.thread_time() - started
        self.times.checks += 1
        return result

    # -- planning ------------------------------------------------------------------------

    def replan(self, time: float, position: ArrayLike, velocity: ArrayLike) -> None:
        """The 10 Hz replanning tick (see the module docstring)."""
        position = np.asarray(position, dtype=np.float64).reshape(3)
        velocity = np.asarray(velocity, dtype=np.float64).reshape(3)
        if self.mode in (PlannerMode.WAIT_GOAL, PlannerMode.GOAL_REACHED):
            return
        if self.mode == PlannerMode.EMERGENCY_STOP:
            if np.linalg.norm(velocity) < self.config.stop_speed:
                self._replan_from_odometry(time, position, velocity)
            return
        if self.mode == PlannerMode.NEW_TRAJECTORY:
            self._replan_from_odometry(time, position, velocity)
            return
        plan = self.trajectory
        at_goal = np.linalg.norm(plan.control_points[-1] - self.goal) < 1e-6
        if at_goal and time >= plan.end_time:
            self.mode = PlannerMode.GOAL_REACHED
            return
        if np.linalg.norm(self.goal - position) < self.config.no_replan_distance:
            return
        self._react(self._replan_from_trajectory(time), time, position, velocity)

    def _target(self, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return local_target(position, self.global_start, self.goal, self.config)

    def _attempt(
        self,
        time: float,
        start_state: np.ndarray,
        previous: LocalPlan | None,
        random_detours: int,
    ) -> str:
        """Ego-Planner's sequence of tries; installs the first plan that succeeds.

        The tries: from ``previous`` (if given), a fresh quintic, ``random_detours``
        quintics through random detours, and last (not Ego-Planner's) the A* path to the
        local target as the initial guess: from close in front of an obstacle, or out of
        a pocket of the inflated map, a quintic's pairs cannot bend the curve enough.
        Returns "ok", "failed" (keep flying the current trajectory unless it collides
        soon), or "solver error" when a try broke down inside the solver (stop).
        """
        target, target_velocity = self._target(start_state[0])
        tries: list[dict] = []
        if previous is not None:
            tries.append(dict(previous=previous))
        tries.append({})
        for _ in range(random_detours):
            tries.append(dict(waypoint=self._random_waypoint(start_state[0], target)))
        tries.append(dict(guide=None))  # the A* path, searched only if it comes to that
        started = _time.thread_time()
        outcome = "failed"
        for options in tries:
            if "guide" in options:
                options["guide"] = astar_path(
                    self.map,
                    start_state[0],
                    target,
                    self.config.astar_max_expansions,
                )
                if options["guide"] is None:
                    continue
            plan = self.planner.plan(
                self.map, start_state, target, target_velocity, time, **options
            )
            self.num_replans += 1
            self.last_reason = plan.reason
            if plan.success:
                self.trajectory = plan
                self.mode = PlannerMode.FLYING
                self.consecutive_failures = 0
                outcome = "ok"
                break
            self.num_failures += 1
            if plan.reason.startswith("solver error"):
                outcome = "solver error"
        else:
            self.consecutive_failures += 1
        self.times.replan += _time.thread_time() - started
        self.times.replans += 1
        return outcome

    def _random_waypoint(self, start: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Ego-Planner's random detour: the midpoint shifted sideways and up or down, more
        the more replans have failed in a row."""
        chord = target - start
        length = float(np.linalg.norm(chord))
        horizontal = np.cross(chord, [0.0, 0.0, 1.0])
        if np.linalg.norm(horizontal) < 1e-9:
            horizontal = np.array([1.0, 0.0, 0.0])
        horizontal /= np.linalg.norm(horizontal)
        vertical = np.cross(chord, horizontal)
        vertical /= max(np.linalg.norm(vertical), 1e-9)
        growth = -0.978 / (self.consecutive_failures + 0.989) + 0.989
        shift = self.rng.uniform(-0.5, 0.5, 2) * length * growth
        return (start + target) / 2.0 + shift[0] * 0.8 * horizontal + shift[1] * 0.4 * vertical

    def _replan_from_trajectory(self, time: float) -> str:
        plan = self.trajectory
        start_state = plan.state(time)
        usable = time < plan.end_time - plan.knot_span
        return self._attempt(time, start_state, plan if usable else None, random_detours=1)

    def _replan_from_odometry(
        self, time: float, position: np.ndarray, velocity: np.ndarray
    ) -> None:
        start_state = np.stack([position, velocity, np.zeros(3)])
        if self._attempt(time, start_state, None, random_detours=2) == "solver error":
            self._emergency_stop(time, position, velocity, self.last_reason)

    def _react(self, outcome: str, time: float, position: ArrayLike, velocity: ArrayLike) -> None:
        """After a replan of the flown trajectory: stop if the solver broke down or the
        kept trajectory collides within ``emergency_time``."""
        if outcome == "ok":
            return
        if outcome == "solver error":
            self._emergency_stop(time, position, velocity, self.last_reason)
            return
        hit = self.collision_time(time)
        if hit is not None and hit - time < self.config.emergency_time:
            self._emergency_stop(time, position, velocity, f"collision in {hit - time:.2f} s")

    def _emergency_stop(
        self, time: float, position: ArrayLike, velocity: ArrayLike, reason: str
    ) -> None:
        _LOG.warning("Ego-Planner emergency stop at t = %.2f s: %s", time, reason)
        control = stopping_control_points(position, velocity, self.config)
        self.trajectory = LocalPlan(control, 0.1, float(time), True, "stop")
        self.mode = PlannerMode.EMERGENCY_STOP
        self.num_emergency_stops += 1
