"""The Clearpath Jackal as a continuous-time Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, ContinuousState, LeafSystem

from lflh_drake.dynamics import COMMAND_SIZE, STATE_SIZE, jackal_state_derivatives
from lflh_drake.jackal_multibody import wheel_speeds
from lflh_drake.robots import JACKAL, JACKAL_MULTIBODY, JackalConfig, JackalMultibodyConfig


class JackalPlant(LeafSystem):
    """Differential-drive Jackal: unicycle kinematics with rate-limited command tracking.

    .. pydrake_system::

        name: JackalPlant
        input_ports:
        - command
        output_ports:
        - state
        - pose
        - wheel_rates

    Input ``command``: (v_cmd [m/s], omega_cmd [rad/s]); clipped to the velocity limits.

    Continuous state and output ``state``: (x [m], y [m], yaw [rad], v [m/s],
    omega [rad/s]) of the body frame B in the world W. Output ``pose``: X_WB as
    (x [m], y [m], yaw [rad]). Output ``wheel_rates``: what the encoders of the four
    wheels would count (rad/s, ``JackalMultibody``'s order: front left, front right, rear
    left, rear right), as ``JackalMultibody`` has: this plant has no wheels, so they are
    the diff-drive controller's rates for (v, omega)
    (:func:`lflh_drake.jackal_multibody.wheel_speeds` with ``wheels``' radius and
    separation), which the encoder formula inverts exactly: no skid.

    Parameters: ``config`` (limits 2.0 m/s, 4.0 rad/s, 20 m/s^2, 25 rad/s^2 and the
    tracking time constant by default); the dynamics are
    :func:`lflh_drake.dynamics.jackal_state_derivatives`. ``wheels``: the wheel geometry
    of ``wheel_rates``.
    """

    def __init__(
        self, config: JackalConfig = JACKAL, wheels: JackalMultibodyConfig = JACKAL_MULTIBODY
    ) -> None:
        super().__init__()
        self._config = config
        self._wheels = wheels
        self.DeclareVectorInputPort("command", COMMAND_SIZE)
        state_index = self.DeclareContinuousState(STATE_SIZE)
        self.DeclareStateOutputPort("state", state_index)
        self.DeclareVectorOutputPort(
            "pose", 3, self._calc_pose, prerequisites_of_calc={self.xc_ticket()}
        )
        self.DeclareVectorOutputPort(
            "wheel_rates", 4, self._calc_wheel_rates, prerequisites_of_calc={self.xc_ticket()}
        )

    @property
    def config(self) -> JackalConfig:
        return self._config

    def DoCalcTimeDerivatives(self, context: Context, derivatives: ContinuousState) -> None:
        state = context.get_continuous_state_vector().CopyToVector()
        command = self.get_input_port(0).Eval(context)
        derivatives.get_mutable_vector().SetFromVector(
            jackal_state_derivatives(state, command, self._config)
        )

    def _calc_pose(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector()[:3])

    def _calc_wheel_rates(self, context: Context, output: BasicVector) -> None:
        velocity = context.get_continuous_state_vector().CopyToVector()[3:]
        left, right = wheel_speeds(
            velocity, self._wheels.wheel_radius, self._wheels.wheel_separation
        )
        output.SetFromVector([left, right, left, right])

    def set_initial_state(self, context: Context, state: np.ndarray) -> None:
        """Set (x, y, yaw, v, omega) in this system's (sub)context."""
        state = np.asarray(state, dtype=float)
        if state.shape != (STATE_SIZE,):
            raise ValueError(f"JackalPlant state must have shape (5,), got {state.shape}")
        context.SetContinuousState(state)
