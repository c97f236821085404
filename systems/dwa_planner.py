"""The DWA local planner (the BARN baseline) as a discrete-time Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from lflh_drake.dynamics import COMMAND_SIZE, STATE_SIZE
from lflh_drake.navigation.costmap import OccupancyGrid
from lflh_drake.navigation.dwa import (
    DwaConfig,
    DwaMemory,
    dwa_step,
    field_half_size,
    gather_obstacle_points,
)
from lflh_drake.robots import JACKAL, JackalConfig


class DwaPlanner(LeafSystem):
    """DWA following the global path among the obstacles the LiDAR (and costmap) show.

    .. pydrake_system::

        name: DwaPlanner
        input_ports:
        - scan
        - state
        - global_path
        - costmap (optional)
        output_ports:
        - command

    Input ports:
        scan: ``robot.lidar.num_beams`` ranges (m), ordered right to left.
        state: (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]) of the body B in W.
        global_path: (abstract) an (N, 2) np.ndarray in W (m), N >= 1, ending at the goal
            (``GlobalPlanner``'s ``global_path``).
        costmap: (abstract) an :class:`OccupancyGrid`; its occupied cells near the robot
            join the scan's echoes as obstacles, so that obstacles behind the 270 deg
            field of view are remembered when backing up. Unconnected: the scan only.

    Output port:
        command: (v [m/s], omega [rad/s]), held between control steps.

    Discrete state (updated every ``1 / config.control_rate_hz`` s from t = 0): the
    command (2) followed by a :class:`lflh_drake.navigation.dwa.DwaMemory` vector (6:
    recovery mode, its time left, turn direction, stuck-detector anchor x, y and time),
    zero command and no recovery initially.

    The scan, state and global path ports (and ``command``) are the contract every
    local planner of the closed loop follows, the learned one included.

    Parameters: ``config`` (a :class:`DwaConfig`, e.g. ``DWA_PRESETS["barn"]``) and
    ``robot`` (limits, footprint and LiDAR geometry).
    """

    def __init__(self, config: DwaConfig, robot: JackalConfig = JACKAL) -> None:
        super().__init__()
        if not isinstance(config, DwaConfig):
            raise ValueError(f"config must be a DwaConfig, got {type(config).__name__}")
        if not isinstance(robot, JackalConfig):
            raise ValueError(f"robot must be a JackalConfig, got {type(robot).__name__}")
        self._config = config
        self._robot = robot
        self._half_size = field_half_size(config, robot)
        self._scan_port = self.DeclareVectorInputPort("scan", robot.lidar.num_beams)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._path_port = self.DeclareAbstractInputPort(
            "global_path", AbstractValue.Make(np.zeros((0, 2)))
        )
        self._costmap_port = self.DeclareAbstractInputPort(
            "costmap", AbstractValue.Make(OccupancyGrid())
        )
        initial = np.concatenate([np.zeros(COMMAND_SIZE), DwaMemory().to_vector()])
        state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(config.control_period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "command",
            COMMAND_SIZE,
            self._calc_command,
            prerequisites_of_calc={self.discrete_state_ticket(state_index)},
        )

    @property
    def config(self) -> DwaConfig:
        return self._config

    def memory(self, context: Context) -> DwaMemory:
        """The recovery / stuck-detector memory in ``context``."""
        self.ValidateContext(context)
        return DwaMemory.from_vector(context.get_discrete_state_vector().value()[COMMAND_SIZE:])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        state = self._state_port.Eval(context)
        path = self._path_port.Eval(context)
        costmap = None
        if self._costmap_port.HasValue(context):
            costmap = self._costmap_port.Eval(context)
            if not isinstance(costmap, OccupancyGrid):
                raise ValueError(f"costmap must be an OccupancyGrid, got {type(costmap).__name__}")
        points = gather_obstacle_points(
            state[:3], self._scan_port.Eval(context), self._robot.lidar, costmap, self._half_size
        )
        decision = dwa_step(state, points, path, self.memory(context), self._config, self._robot)
        discrete_state.get_mutable_vector().SetFromVector(
            np.concatenate([decision.command, decision.memory.to_vector()])
        )

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state_vector().value()[:COMMAND_SIZE])
