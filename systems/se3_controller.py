"""The geometric SE(3) tracking controller of the quadrotor as a discrete Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, DiscreteValues, EventStatus, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import (
    NUM_ROTORS,
    STATE_SIZE,
    FlatReference,
    kinematics_from_state,
    reference_position,
    rotor_forces_from_wrench,
    sample_reference,
    se3_tracking_control,
    yaw_toward_flight_direction,
)


class Se3Controller(LeafSystem):
    """Lee et al.'s geometric tracking controller with yaw toward the flight direction.

    .. pydrake_system::

        name: Se3Controller
        input_ports:
        - state
        - reference
        output_ports:
        - propeller_force
        - yaw_reference

    Input ``state``: QuadrotorPlant's 12-state (x y z [m], roll pitch yaw [rad], their
    time derivatives [m/s, rad/s]). Input ``reference`` (abstract): a
    ``pydrake.trajectories.Trajectory`` of 3 rows, the position p_W (m) against absolute
    simulation time (a ``PiecewisePolynomial`` or an Ego-Planner ``BsplineTrajectory``);
    before its start its first point is held at rest, after its end its last point.

    Output ``propeller_force``: the four rotors' forces (N with kF = 1), within
    [min_rotor_force, max_rotor_force], held between updates. Output ``yaw_reference``:
    (yaw_d [rad], yaw_rate_d [rad/s]) in force since the last update.

    Discrete state, updated every ``config.control_period`` s (0.01 s by default) from
    t = 0: the propeller forces and the yaw reference. At initialization the yaw
    reference is the body's yaw, so the first turn starts from where the body points.

    Parameters: ``config``, a :class:`QuadrotorConfig` (mass, inertia, rotor layout and
    limits, gains, yaw behaviour). The numerics are
    :func:`lflh_drake.se3_control.se3_tracking_control` and
    :func:`~lflh_drake.se3_control.rotor_forces_from_wrench`.
    """

    def __init__(self, config: QuadrotorConfig = QUADROTOR) -> None:
        super().__init__()
        self._config = config
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._reference_port = self.DeclareAbstractInputPort(
            "reference", AbstractValue.Make(PiecewisePolynomial(np.zeros((3, 1))))
        )
        self._force_index = self.DeclareDiscreteState(np.full(NUM_ROTORS, config.hover_rotor_force))
        self._yaw_index = self.DeclareDiscreteState(2)
        self.DeclareStateOutputPort("propeller_force", self._force_index)
        self.DeclareStateOutputPort("yaw_reference", self._yaw_index)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(config.control_period, 0.0, self._update)

    @property
    def config(self) -> QuadrotorConfig:
        return self._config

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        yaw = self._state_port.Eval(context)[5]
        discrete_state.set_value(self._yaw_index, [yaw, 0.0])
        return EventStatus.Succeeded()

    def _update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        c = self._config
        t = context.get_time()
        trajectory = self._reference_port.Eval(context)
        p_d, v_d, a_d, j_d = sample_reference(trajectory, t)
        ahead = reference_position(trajectory, t + c.yaw_lookahead)
        last_yaw = context.get_discrete_state(self._yaw_index).GetAtIndex(0)
        yaw, yaw_rate = yaw_toward_flight_direction(last_yaw, ahead - p_d, c.control_period, c)
        thrust, moment = se3_tracking_control(
            kinematics_from_state(self._state_port.Eval(context)),
            FlatReference(p_d, v_d, a_d, j_d, yaw, yaw_rate),
            c,
        )
        discrete_state.set_value(self._force_index, rotor_forces_from_wrench(thrust, moment, c))
        discrete_state.set_value(self._yaw_index, [yaw, yaw_rate])
        return EventStatus.Succeeded()
