"""The learned LfLH planner f_theta as a discrete-time Drake system."""

from __future__ import annotations

import numpy as np
import torch
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from lflh_drake.models import resolve_model
from lflh_drake.planner.model import PlannerNetwork, load_planner, planner_inputs
from lflh_drake.planner.safety import SafetyConfig, safe_command
from lflh_drake.robots import JACKAL, JackalConfig


def local_goal_on_path(path_W: np.ndarray, X_WB: np.ndarray, lookahead: float) -> np.ndarray:
    """The first path point more than ``lookahead`` (m) from the robot, in the body frame
    (the path's last point if none is that far)."""
    offsets = np.asarray(path_W, dtype=float)[:, :2] - X_WB[:2]
    distances = np.linalg.norm(offsets, axis=1)
    # Start from the path point nearest the robot so points behind it are skipped.
    nearest = int(np.argmin(distances))
    beyond = np.nonzero(distances[nearest:] > lookahead)[0]
    offset = offsets[nearest + beyond[0]] if beyond.size else offsets[-1]
    cos_yaw, sin_yaw = np.cos(X_WB[2]), np.sin(X_WB[2])
    return np.array(
        [cos_yaw * offset[0] + sin_yaw * offset[1], -sin_yaw * offset[0] + cos_yaw * offset[1]]
    )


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

        Each update picks the local goal ``lookahead`` (1.5 m) ahead on the path; if the goal's
        bearing is more than 60 deg off, turns in place until it is within 10 deg; otherwise
        queries f_theta; then rolls the command forward with the plant's dynamics and tests
        the footprint against the scan (:mod:`lflh_drake.planner.safety`), recovering by
        slowing down, then turning in place (keeping the direction a recovery started with) or
    backing up. Discrete state: (v_cmd, omega_cmd, turning-in-place flag, recovery turn
    direction).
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
        state_index = self.DeclareDiscreteState(4)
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
        turning, recovery_direction = memory[2] > 0.5, memory[3]
        velocity = state[3:5]
        if len(path) == 0:
            discrete_state.get_mutable_vector().SetFromVector(np.zeros(4))
            return
        goal_B = local_goal_on_path(path, state[:3], self._lookahead)
        bearing = float(np.arctan2(goal_B[1], goal_B[0]))
        limit = self._safety.turn_in_place_until if turning else self._safety.turn_in_place_above
        turning = abs(bearing) > limit
        if turning:
            proposed = np.array([0.0, np.sign(bearing) * self._safety.recovery_turn_rate])
        else:
            with torch.no_grad():
                inputs = planner_inputs(
                    scan[None], goal_B[None], velocity[None], self._network.config
                )
                proposed = self._network(inputs)[0].numpy().astype(float)
        command, reason = safe_command(
            proposed, velocity, scan, goal_B, self._safety, self._robot, recovery_direction
        )
        recovery_direction = float(np.sign(command[1])) if reason == "turn" else 0.0
        discrete_state.get_mutable_vector().SetFromVector(
            [command[0], command[1], float(turning), recovery_direction]
        )

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state_vector().CopyToVector()[:2])
