"""The quadrotor plant with rotor limits (and optionally its Meshcat drawing) in a diagram.

``pydrake.examples.QuadrotorPlant`` is a C++ LeafSystem (12 states, 4 propeller forces,
no limits); :func:`add_quadrotor` puts a ``Saturation`` of the propeller forces in front
of it, so whatever drives the quadrotor (the SE(3) controller, a planner in a test) meets
the same per-rotor limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.examples import QuadrotorPlant
from pydrake.geometry import Meshcat
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Saturation

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import NUM_ROTORS
from lflh_drake.systems.quadrotor_meshcat_visualizer import QuadrotorMeshcatVisualizer


@dataclass(frozen=True)
class QuadrotorHandles:
    """What :func:`add_quadrotor` added: the plant, the rotor saturation and (with a
    Meshcat) the visualizer. Connect a controller to ``propeller_force_input`` and read
    ``state_output`` (QuadrotorPlant's 12-state)."""

    plant: QuadrotorPlant
    saturation: Saturation
    visualizer: QuadrotorMeshcatVisualizer | None

    @property
    def propeller_force_input(self) -> InputPort:
        return self.saturation.get_input_port()

    @property
    def state_output(self) -> OutputPort:
        return self.plant.get_output_port(0)


def make_quadrotor_plant(config: QuadrotorConfig = QUADROTOR) -> QuadrotorPlant:
    """A QuadrotorPlant with ``config``'s mass, arm, inertia, kF and kM.

    Raises ValueError if ``config.gravity`` differs from the plant's fixed g.
    """
    plant = QuadrotorPlant(
        config.mass,
        config.arm_length,
        config.inertia_matrix,
        config.thrust_coefficient,
        config.moment_coefficient,
    )
    if not np.isclose(plant.g(), config.gravity):
        raise ValueError(
            f"QuadrotorConfig.gravity must equal QuadrotorPlant's g = {plant.g()}, "
            f"got {config.gravity}"
        )
    return plant


def add_quadrotor(
    builder: DiagramBuilder,
    config: QuadrotorConfig = QUADROTOR,
    meshcat: Meshcat | None = None,
    publish_period: float = 0.04,
) -> QuadrotorHandles:
    """Add the plant behind a saturation of its propeller forces to ``builder``.

    The saturation clips each rotor to [min_rotor_force, max_rotor_force] (0 to 2.5 x
    hover by default). With ``meshcat``, a :class:`QuadrotorMeshcatVisualizer` draws the
    body every ``publish_period`` s.
    """
    plant = builder.AddNamedSystem("quadrotor", make_quadrotor_plant(config))
    saturation = builder.AddNamedSystem(
        "rotor_saturation",
        Saturation(
            np.full(NUM_ROTORS, config.min_rotor_force),
            np.full(NUM_ROTORS, config.max_rotor_force),
        ),
    )
    builder.Connect(saturation.get_output_port(), plant.get_input_port(0))
    visualizer = None
    if meshcat is not None:
        visualizer = builder.AddNamedSystem(
            "quadrotor_visualizer",
            QuadrotorMeshcatVisualizer(meshcat, publish_period, config),
        )
        builder.Connect(plant.get_output_port(0), visualizer.get_input_port())
    return QuadrotorHandles(plant, saturation, visualizer)
