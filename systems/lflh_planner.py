"""The learned LfLH planner f_theta as a discrete-time Drake system."""

from __future__ import annotations

import numpy as np
import torch
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from lflh_drake.models import resolve_model
from lflh_drake.navigation.costmap import OccupancyGrid
from lflh_drake.planner.model import PlannerNetwork, load_planner, planner_inputs
from lflh_drake.planner.safety import (
    SafetyConfig,
    blind_points_body,
    decide,
    local_goal_on_path,
    scan_points_body,
)
from lflh_drake.robots import JACKAL, JackalConfig

_COSTMAP_REACH = 1.0  # m: costmap cells farther than this cannot meet a checked footprint


class LfLHPlanner(LeafSystem):
    """Queries f_theta at 25 Hz and guards it with an HLSD-style safety check.

    .. pydrake_system::

        name: LfLHPlanner
        input_ports:
        - scan
        - state
        - global_path
        output_ports:
        - command

    Input ``scan``: 720 ranges (m; inf/NaN read as max range). Input ``state``:
    (x, y, yaw, v, omega) of the robot. Input ``global_path``: abstract (N, 2) world-frame
    path to the goal. Output ``command``: (v [m/s], omega [rad/s]), held between updates.

    Each update picks the local goal ``lookahead`` (1.5 m) ahead on the path, pulled
    back along it to the farthest point in sight; queries f_theta; rolls the command
    forward with the plant's dynamics and tests the footprint against the scan; and
    recovers from an unsafe command by slowing down, turning in place to face the goal
    or backing up (:func:`lflh_drake.planner.safety.decide`). It also turns in place
    when the goal's bearing is more than 60 deg off, until it is within 10 deg.
    Discrete state: (v_cmd [m/s], omega_cmd [rad/s], mode (0 drive, 1 face the goal,
    2 back up), x, y [m] where the current back-up began).
    """

    def __init__(
        self,
        network: PlannerNetwork,
        robot: JackalConfig = JACKAL,
        safety: SafetyConfig = SafetyConfig(),  # noqa: B008
        lookahead: float = 1.5,
        period: float | None = None,
    ) -> None:
        super().__init__()
        # A batch-1 query of the MLP is ~50x faster on one thread than on two.
        torch.set_num_threads(1)
        self._network = network.eval()
        self._robot = robot
        self._safety = safety
        self._lookahead = lookahead
        self.DeclareVectorInputPort("scan", robot.lidar.num_beams)
        self.DeclareVectorInputPort("state", 5)
        self.DeclareAbstractInputPort("global_path", AbstractValue.Make(np.zeros((0, 2))))
        self._costmap_port = self.DeclareAbstractInputPort(
            "costmap", AbstractValue.Make(OccupancyGrid())
        )
        state_index = self.DeclareDiscreteState(5)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period or 1.0 / robot.control_rate_hz, 0.0, self._update
        )
        self.DeclareVectorOutputPort(
            "command",
            2,
            self._calc_command,
            prerequisites_of_calc={self.discrete_state_ticket(state_index)},
        )

    @classmethod
    def from_weights(cls, name_or_path: str, **kwargs) -> LfLHPlanner:
        """A planner from a file or a shipped name (``jackal-2.0``)."""
        network, _ = load_planner(resolve_model(name_or_path, "planner"))
        return cls(network, **kwargs)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        scan = self.get_input_port(0).Eval(context)
        state = self.get_input_port(1).Eval(context)
        path = self.get_input_port(2).Eval(context)
        memory = context.get_discrete_state_vector().CopyToVector()
        if len(path) == 0:
            discrete_state.get_mutable_vector().SetFromVector(np.zeros(5))
            return
        points = scan_points_body(scan, self._robot)
        sight = self._safety.goal_sight_half_width
        goal_B = local_goal_on_path(path, state[:3], self._lookahead, points, sight)
        tracking_goal_B = local_goal_on_path(
            path, state[:3], self._safety.tracking_lookahead, points, sight
        )
        velocity = state[3:5]
        obstacles_B = points
        if self._costmap_port.HasValue(context):
            costmap = self._costmap_port.Eval(context)
            if not isinstance(costmap, OccupancyGrid):
                raise ValueError(f"costmap must be an OccupancyGrid, got {type(costmap).__name__}")
            nearby_W = costmap.occupied_points(
                state[:2] - _COSTMAP_REACH, state[:2] + _COSTMAP_REACH
            )
            obstacles_B = np.vstack([points, blind_points_body(nearby_W, state[:3], self._robot)])

        def propose() -> np.ndarray:
            with torch.no_grad():
                inputs = planner_inputs(
                    scan[None], goal_B[None], velocity[None], self._network.config
                )
                return self._network(inputs)[0].numpy().astype(float)

        decision = decide(
            int(round(memory[2])),
            memory[3:5],
            state[:3],
            velocity,
            obstacles_B,
            goal_B,
            propose,
            self._safety,
            self._robot,
            tracking_goal_B,
        )
        discrete_state.get_mutable_vector().SetFromVector(
            [*decision.command, float(decision.mode), *decision.backup_origin]
        )

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state_vector().CopyToVector()[:2])
