"""Test-only planners with the closed-loop port contract, and tiny world sets.

Importable by name (``tests/`` is on ``sys.path`` under pytest), so spawned evaluation
workers can unpickle the factories below.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from lflh_drake.worlds.barn import WorldSet, load_world_set


class PurePursuitPlanner(LeafSystem):
    """Drives at ``speed`` towards the last point of the global path (direct feedthrough).

    .. pydrake_system::

        name: PurePursuitPlanner
        input_ports:
        - scan
        - state
        - global_path
        output_ports:
        - command
    """

    def __init__(self, speed: float = 2.0, heading_gain: float = 3.0) -> None:
        super().__init__()
        self._speed = speed
        self._gain = heading_gain
        self.DeclareVectorInputPort("scan", 720)
        self.DeclareVectorInputPort("state", 5)
        self.DeclareAbstractInputPort("global_path", AbstractValue.Make(np.zeros((0, 2))))
        self.DeclareVectorOutputPort("command", 2, self._calc_command)
        self.queries = 0

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        self.queries += 1
        self.get_input_port(0).Eval(context)  # read the scan like a real planner
        x, y, yaw = self.get_input_port(1).Eval(context)[:3]
        path = self.get_input_port(2).Eval(context)
        target = path[-1]
        error = math.atan2(target[1] - y, target[0] - x) - yaw
        error = math.atan2(math.sin(error), math.cos(error))
        output.SetFromVector([self._speed * max(math.cos(error), 0.0), self._gain * error])


class StandStillPlanner(LeafSystem):
    """Always commands (0, 0), from a discrete state (no direct feedthrough)."""

    def __init__(self) -> None:
        super().__init__()
        self.DeclareVectorInputPort("scan", 720)
        self.DeclareVectorInputPort("state", 5)
        self.DeclareAbstractInputPort("global_path", AbstractValue.Make(np.zeros((0, 2))))
        state = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(0.04, 0.0, self._update)
        self.DeclareStateOutputPort("command", state)

    def _update(self, context: Context, discrete_state) -> None:
        discrete_state.set_value(np.zeros(2))


class StraightLineGlobalPlanner(LeafSystem):
    """Global path = the straight segment from the robot to the goal."""

    def __init__(self, goal_xy: np.ndarray) -> None:
        super().__init__()
        self._goal = np.asarray(goal_xy, dtype=float)
        self.DeclareVectorInputPort("scan", 720)
        self.DeclareVectorInputPort("state", 5)
        self.DeclareAbstractOutputPort(
            "global_path", lambda: AbstractValue.Make(np.zeros((0, 2))), self._calc_path
        )

    def _calc_path(self, context: Context, output: AbstractValue) -> None:
        xy = self.get_input_port(1).Eval(context)[:2]
        output.set_value(np.vstack([xy, self._goal]))


def make_pure_pursuit() -> PurePursuitPlanner:
    return PurePursuitPlanner()


def make_straight_line_global_planner(goal_xy: np.ndarray) -> StraightLineGlobalPlanner:
    return StraightLineGlobalPlanner(goal_xy)


def world_set_with_cylinders(cylinders_by_world: list[np.ndarray]) -> WorldSet:
    """Bundled BARN worlds 0.. with their cylinders replaced (grids and OT kept)."""
    bundled = load_world_set()
    count = len(cylinders_by_world)
    arrays = {
        k: v[:count] if v.ndim and v.shape[0] == len(bundled) else v
        for k, v in bundled.arrays().items()
    }
    cylinders = [np.asarray(c, dtype=float).reshape(-1, 2) for c in cylinders_by_world]
    arrays["cylinders_xy"] = np.concatenate(cylinders) if cylinders else np.zeros((0, 2))
    arrays["cylinder_offsets"] = np.concatenate([[0], np.cumsum([len(c) for c in cylinders])])
    return WorldSet(**arrays, source="test worlds")
