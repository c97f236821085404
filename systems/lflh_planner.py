"""The learned LfLH planner f_theta as a discrete-time Drake system."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from lflh_drake.models import resolve_model
from lflh_drake.navigation.costmap import OccupancyGrid
from lflh_drake.planner.local_goal import local_goal_on_path
from lflh_drake.planner.model import PlannerNetwork, load_planner, planner_inputs
from lflh_drake.planner.safety import (
    Branch,
    DeploymentState,
    SafetyConfig,
    blind_points_body,
    decide,
    scan_points_body,
)
from lflh_drake.robots import JACKAL, JackalConfig

_COSTMAP_REACH = 1.0  # m: costmap cells farther than this cannot meet a checked footprint


@dataclass(frozen=True)
class PlannerMemory:
    """The planner's abstract state: the command held until the next update, the branch
    that chose it, and the deployment state machine's memory."""

    command: np.ndarray = field(default_factory=lambda: np.zeros(2))
    branch: Branch = Branch.NO_PATH
    deployment: DeploymentState = field(default_factory=DeploymentState)


class LfLHPlanner(LeafSystem):
    """Queries f_theta at 25 Hz and guards it with an HLSD-style safety check.

    .. pydrake_system::

        name: LfLHPlanner
        input_ports:
        - scan
        - state
        - global_path
        - costmap (optional)
        output_ports:
        - command
        - branch

    Input ``scan``: 720 ranges (m; inf/NaN read as max range). Input ``state``:
    (x, y, yaw, v, omega) of the robot. Input ``global_path``: abstract (N, 2) world-frame
    path to the goal. Optional input ``costmap``: an abstract
    :class:`~lflh_drake.navigation.costmap.OccupancyGrid` whose cells behind the LiDAR
    join the check. Output ``command``: (v [m/s], omega [rad/s]); output ``branch``: the
    :class:`~lflh_drake.planner.safety.Branch` that chose it (as a float); both held
    between updates.

    Each update picks the local goal on the path
    (:func:`~lflh_drake.planner.local_goal.local_goal_on_path`), queries f_theta and
    passes its command through the deployment logic of ``safety``
    (:func:`lflh_drake.planner.safety.decide`; presets in
    :data:`~lflh_drake.planner.safety.DEPLOYMENT_PRESETS`). Abstract state:
    :class:`PlannerMemory`.
    """

    def __init__(
        self,
        network: PlannerNetwork,
        robot: JackalConfig = JACKAL,
        safety: SafetyConfig = SafetyConfig(),  # noqa: B008
        period: float | None = None,
    ) -> None:
        super().__init__()
        # A batch-1 query of the MLP is ~50x faster on one thread than on two.
        torch.set_num_threads(1)
        self._network = network.eval()
        self._robot = robot
        self._safety = safety
        self.DeclareVectorInputPort("scan", robot.lidar.num_beams)
        self.DeclareVectorInputPort("state", 5)
        self.DeclareAbstractInputPort("global_path", AbstractValue.Make(np.zeros((0, 2))))
        self._costmap_port = self.DeclareAbstractInputPort(
            "costmap", AbstractValue.Make(OccupancyGrid())
        )
        self._memory_index = self.DeclareAbstractState(AbstractValue.Make(PlannerMemory()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period or 1.0 / robot.control_rate_hz, 0.0, self._update
        )
        memory_ticket = {self.abstract_state_ticket(self._memory_index)}
        self.DeclareVectorOutputPort(
            "command", 2, self._calc_command, prerequisites_of_calc=memory_ticket
        )
        self.DeclareVectorOutputPort(
            "branch", 1, self._calc_branch, prerequisites_of_calc=memory_ticket
        )

    @classmethod
    def from_weights(cls, name_or_path: str, **kwargs) -> LfLHPlanner:
        """A planner from a file or a shipped name (``jackal-2.0``)."""
        network, _ = load_planner(resolve_model(name_or_path, "planner"))
        return cls(network, **kwargs)

    @property
    def safety(self) -> SafetyConfig:
        return self._safety

    def memory(self, context: Context) -> PlannerMemory:
        """The planner's current :class:`PlannerMemory` in ``context``."""
        return context.get_abstract_state(self._memory_index).get_value()

    def _update(self, context: Context, state: State) -> None:
        state.get_mutable_abstract_state(self._memory_index).set_value(self._decide(context))

    def _decide(self, context: Context) -> PlannerMemory:
        scan = self.get_input_port(0).Eval(context)
        X_WB_and_velocity = self.get_input_port(1).Eval(context)
        path = self.get_input_port(2).Eval(context)
        previous = self.memory(context)
        if len(path) == 0:
            return PlannerMemory(np.zeros(2), Branch.NO_PATH, previous.deployment)
        safety = self._safety
        X_WB, velocity = X_WB_and_velocity[:3], X_WB_and_velocity[3:5]
        points = scan_points_body(scan, self._robot)
        sight = safety.goal_sight_half_width
        goal_B = local_goal_on_path(path, X_WB, safety.local_goal_distance, points, sight)
        tracking_goal_B = local_goal_on_path(path, X_WB, safety.tracking_lookahead, points, sight)
        obstacles_B = points
        if safety.check and safety.costmap_behind_lidar and self._costmap_port.HasValue(context):
            costmap = self._costmap_port.Eval(context)
            if not isinstance(costmap, OccupancyGrid):
                raise ValueError(f"costmap must be an OccupancyGrid, got {type(costmap).__name__}")
            nearby_W = costmap.occupied_points(X_WB[:2] - _COSTMAP_REACH, X_WB[:2] + _COSTMAP_REACH)
            obstacles_B = np.vstack([points, blind_points_body(nearby_W, X_WB, self._robot)])

        def propose() -> np.ndarray:
            with torch.no_grad():
                inputs = planner_inputs(
                    scan[None], goal_B[None], velocity[None], self._network.config
                )
                return self._network(inputs)[0].numpy().astype(float)

        decision = decide(
            previous.deployment,
            X_WB,
            velocity,
            obstacles_B,
            goal_B,
            propose,
            safety,
            self._robot,
            tracking_goal_B,
        )
        return PlannerMemory(decision.command, decision.branch, decision.state)

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.memory(context).command)

    def _calc_branch(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([float(self.memory(context).branch)])
