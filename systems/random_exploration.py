"""The random exploration policy pi_rand as a discrete-time Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from lflh_drake.exploration import ExplorationConfig, exploration_step
from lflh_drake.robots import JACKAL, JackalConfig


class RandomExploration(LeafSystem):
    """pi_rand: ramps the command toward random (v, omega) targets.

    .. pydrake_system::

        name: RandomExploration
        input_ports:
        - uniform_samples
        output_ports:
        - command

    Input ``uniform_samples``: two U[0, 1) numbers, e.g. from pydrake's ``RandomSource``
    with ``RandomDistribution.kUniform``; read when a new target is drawn, so the run is
    reproducible from the diagram's random seed.

    Discrete state (updated every ``config.period`` s): (v_cmd [m/s], omega_cmd [rad/s],
    v_target [m/s], omega_target [rad/s]), all zero initially, so the first tick draws a
    target. Output ``command``: (v_cmd, omega_cmd).

    Parameters: ``config`` (limits, ramp times, rate; see
    :class:`lflh_drake.exploration.ExplorationConfig`) and ``robot`` (acceleration
    limits that cap the increments).
    """

    def __init__(self, config: ExplorationConfig, robot: JackalConfig = JACKAL) -> None:
        super().__init__()
        self._config = config
        self._increments = config.increments(robot)
        self.DeclareVectorInputPort("uniform_samples", 2)
        state_index = self.DeclareDiscreteState(4)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "command",
            2,
            self._calc_command,
            prerequisites_of_calc={self.discrete_state_ticket(state_index)},
        )

    @property
    def config(self) -> ExplorationConfig:
        return self._config

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        value = context.get_discrete_state_vector().CopyToVector()
        uniforms = self.get_input_port(0).Eval(context)
        command, target = exploration_step(
            value[:2], value[2:], uniforms, self._increments, self._config
        )
        discrete_state.get_mutable_vector().SetFromVector(np.concatenate([command, target]))

    def _calc_command(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state_vector().CopyToVector()[:2])
