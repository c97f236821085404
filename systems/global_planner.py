"""The map-free global planner (occupancy grid from scans + periodic A*) as a Drake system."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from lflh_drake.dynamics import STATE_SIZE
from lflh_drake.navigation.costmap import OccupancyGrid, OccupancyGridConfig
from lflh_drake.navigation.global_planner import GlobalPlannerConfig, plan_path
from lflh_drake.robots import JACKAL, LidarConfig


@dataclass(frozen=True, eq=False)
class GlobalPlannerMemory:
    """The planner's per-episode state: the grid built so far and the current path.

    Attributes:
        grid: the occupancy grid (W).
        path: (N, 2) the latest global path (W, m).
        num_replans: replans so far.
        num_failures: replans that found no path (the previous path was kept).
    """

    grid: OccupancyGrid
    path: np.ndarray
    num_replans: int = 0
    num_failures: int = 0


class GlobalPlanner(LeafSystem):
    """Builds an occupancy grid from the LiDAR as the robot drives and replans to the goal.

    .. pydrake_system::

        name: GlobalPlanner
        input_ports:
        - scan
        - state
        output_ports:
        - global_path
        - costmap

    Input ports:
        scan: ``lidar.num_beams`` ranges (m), ordered right to left (``Lidar2D``'s scan).
        state: (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]) of the body B in W; only
            the pose is used.

    Output ports:
        global_path: (abstract) an (N, 2) np.ndarray in W (m), the robot's position at the
            last replan first and ``goal_xy`` last. Before the first replan it is
            ``goal_xy`` alone; when A* finds no path the previous path is kept, or, if
            there is none yet, the straight line from the robot to the goal.
        costmap: (abstract) the :class:`OccupancyGrid` built so far; read it, never
            change it.

    Abstract state: a :class:`GlobalPlannerMemory` (grid, path, counters). A fresh
    context starts with an empty (unknown) grid. Two periodic unrestricted updates, both
    starting at t = 0: every ``scan_period`` s the scan is integrated into the grid;
    every ``replan_period`` s A* plans from the robot to the goal on the grid (after the
    scan update when both fall at the same time).

    Parameters: ``goal_xy`` (W, m), ``lidar`` (beam geometry, mounting), ``grid``
    (extent, resolution, sensor model; BARN-sized by default), ``planner`` (A* settings).
    """

    def __init__(
        self,
        goal_xy: ArrayLike,
        lidar: LidarConfig = JACKAL.lidar,
        grid: OccupancyGridConfig | None = None,
        planner: GlobalPlannerConfig | None = None,
        replan_period: float = 0.2,
        scan_period: float = 0.04,
    ) -> None:
        super().__init__()
        goal_xy = np.asarray(goal_xy, dtype=np.float64)
        if goal_xy.shape != (2,) or not np.all(np.isfinite(goal_xy)):
            raise ValueError(f"goal_xy must be a finite (2,) point, got {goal_xy}")
        if not isinstance(lidar, LidarConfig):
            raise ValueError(f"lidar must be a LidarConfig, got {type(lidar).__name__}")
        if not (replan_period > 0.0 and scan_period > 0.0):
            raise ValueError(
                f"replan_period and scan_period must be > 0, got {replan_period}, {scan_period}"
            )
        self._goal_xy = goal_xy
        self._lidar = lidar
        self._grid_config = OccupancyGridConfig() if grid is None else grid
        self._planner_config = GlobalPlannerConfig() if planner is None else planner
        empty_grid = OccupancyGrid(self._grid_config)
        origin = empty_grid.origin
        extent = origin + np.array(empty_grid.shape) * empty_grid.resolution
        if np.any(goal_xy < origin) or np.any(goal_xy >= extent):
            raise ValueError(f"goal_xy {goal_xy} lies outside the grid [{origin}, {extent})")
        self._scan_port = self.DeclareVectorInputPort("scan", lidar.num_beams)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._memory_index = self.DeclareAbstractState(
            AbstractValue.Make(GlobalPlannerMemory(empty_grid, goal_xy[None, :].copy()))
        )
        # Declared in this order so that at a shared time the scan lands before the replan.
        self.DeclarePeriodicUnrestrictedUpdateEvent(scan_period, 0.0, self._integrate_scan)
        self.DeclarePeriodicUnrestrictedUpdateEvent(replan_period, 0.0, self._replan)
        state_ticket = {self.abstract_state_ticket(self._memory_index)}
        self.DeclareAbstractOutputPort(
            "global_path",
            lambda: AbstractValue.Make(np.zeros((0, 2))),
            self._calc_path,
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareAbstractOutputPort(
            "costmap",
            lambda: AbstractValue.Make(OccupancyGrid(self._grid_config)),
            self._calc_costmap,
            prerequisites_of_calc=state_ticket,
        )

    @property
    def goal_xy(self) -> np.ndarray:
        return self._goal_xy.copy()

    def memory(self, context: Context) -> GlobalPlannerMemory:
        """The planner's state in ``context`` (grid, path, replan counters)."""
        self.ValidateContext(context)
        return context.get_abstract_state(self._memory_index).get_value()

    def _integrate_scan(self, context: Context, state: State) -> None:
        # Read from ``state``: it already holds any update made earlier at this time.
        memory = state.get_abstract_state(self._memory_index).get_value()
        grid = memory.grid.copy()  # the context's grid is a value: never change it in place
        grid.update_from_scan(
            self._state_port.Eval(context)[:3], self._scan_port.Eval(context), self._lidar
        )
        state.get_mutable_abstract_state(self._memory_index).set_value(
            GlobalPlannerMemory(grid, memory.path, memory.num_replans, memory.num_failures)
        )

    def _replan(self, context: Context, state: State) -> None:
        memory = state.get_abstract_state(self._memory_index).get_value()
        robot_xy = self._state_port.Eval(context)[:2]
        path = plan_path(memory.grid, robot_xy, self._goal_xy, self._planner_config)
        failed = path is None
        if failed:
            # Keep the last planned path; before there is one, head straight for the goal.
            planned_before = memory.num_replans > memory.num_failures
            path = memory.path if planned_before else np.vstack([robot_xy, self._goal_xy])
        state.get_mutable_abstract_state(self._memory_index).set_value(
            GlobalPlannerMemory(
                memory.grid, path, memory.num_replans + 1, memory.num_failures + int(failed)
            )
        )

    def _calc_path(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self.memory(context).path)

    def _calc_costmap(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self.memory(context).grid)
