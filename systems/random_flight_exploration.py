"""Random exploration of the quadrotor in open space as a discrete-time Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, DiscreteValues, EventStatus, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import STATE_SIZE
from lflh_drake.uav.exploration import (
    FlightExplorationConfig,
    exploration_tick,
    initial_exploration_state,
    rollout_exploration,
)
from lflh_drake.uav.references import hermite_reference


class RandomFlightExploration(LeafSystem):
    """The 3D pi_rand: a reference that ramps toward random speed, turn-rate and climb
    targets (:mod:`lflh_drake.uav.exploration`).

    .. pydrake_system::

        name: RandomFlightExploration
        input_ports:
        - state
        - uniform_samples
        output_ports:
        - reference

    Input ``state``: QuadrotorPlant's 12-state, read only at initialization (the reference
    starts at rest at the body's position, heading along its yaw). Input
    ``uniform_samples``: three U[0, 1) numbers (pydrake's ``RandomSource`` with
    ``kUniform``), read when new targets are drawn, so the flight is reproducible from
    the diagram's random seed.

    Output ``reference`` (abstract): a ``PiecewisePolynomial`` p_W (m) against absolute
    time from the last tick to ``config.horizon`` s after it, for the SE(3) controller.

    Discrete state (updated every ``config.period`` s from t = 0): the tick time (s) and
    the policy's state (p_W [m], heading [rad], command and target (h [m/s], omega
    [rad/s], v_z [m/s])), reset at every initialization.

    Parameters: ``config`` (limits, ramps, altitude band, timing) and ``quadrotor``, whose
    max_velocity and max_acceleration bound the config's speed and acceleration budget.
    """

    def __init__(
        self,
        config: FlightExplorationConfig | None = None,
        quadrotor: QuadrotorConfig = QUADROTOR,
    ) -> None:
        super().__init__()
        config = FlightExplorationConfig() if config is None else config
        if config.max_speed > quadrotor.max_velocity + 1e-12:
            raise ValueError(
                f"exploration max_speed {config.max_speed} m/s exceeds the quadrotor's "
                f"max_velocity {quadrotor.max_velocity} m/s"
            )
        if config.acceleration_budget > quadrotor.max_acceleration + 1e-12:
            raise ValueError(
                f"exploration acceleration_budget {config.acceleration_budget} m/s^2 exceeds "
                f"the quadrotor's max_acceleration {quadrotor.max_acceleration} m/s^2"
            )
        self._config = config
        knots = int(round(config.horizon / config.knot_period))
        self._tau = np.arange(knots + 1) * config.knot_period
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._uniforms_port = self.DeclareVectorInputPort("uniform_samples", 3)
        # [tick time, policy state (10,)]
        self._state_index = self.DeclareDiscreteState(11)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "reference",
            lambda: AbstractValue.Make(PiecewisePolynomial(np.zeros((3, 1)))),
            self._calc_reference,
            prerequisites_of_calc={self.discrete_state_ticket(self._state_index)},
        )

    @property
    def config(self) -> FlightExplorationConfig:
        return self._config

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        body = self._state_port.Eval(context)
        policy = initial_exploration_state(
            body[0:3], body[5], self._uniforms_port.Eval(context), self._config
        )
        discrete_state.set_value(self._state_index, np.concatenate([[context.get_time()], policy]))
        return EventStatus.Succeeded()

    def _update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        value = context.get_discrete_state(self._state_index).CopyToVector()
        now = context.get_time()
        policy = exploration_tick(
            value[1:], now - value[0], self._uniforms_port.Eval(context), self._config
        )
        discrete_state.set_value(self._state_index, np.concatenate([[now], policy]))
        return EventStatus.Succeeded()

    def _calc_reference(self, context: Context, output: AbstractValue) -> None:
        value = context.get_discrete_state(self._state_index).CopyToVector()
        p_W, v_W, _ = rollout_exploration(value[1:], self._tau, self._config)
        output.set_value(hermite_reference(value[0] + self._tau, p_W, v_W))
