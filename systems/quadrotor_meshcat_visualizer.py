"""Draws the quadrotor in Meshcat from boxes and cylinders, recordable to HTML."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from lflh_drake.robots import QUADROTOR, QuadrotorConfig
from lflh_drake.se3_control import STATE_SIZE, pose_from_state

_BODY_SIZE = (0.10, 0.10, 0.04)  # m, drawn only
_ARM_WIDTH = 0.02  # m, drawn only
_ROTOR_RADIUS = 0.06  # m, drawn only
_ROTOR_THICKNESS = 0.01  # m, drawn only


class QuadrotorMeshcatVisualizer(LeafSystem):
    """Publishes the quadrotor's pose X_WB to Meshcat at a fixed rate.

    .. pydrake_system::

        name: QuadrotorMeshcatVisualizer
        input_ports:
        - state

    Input ``state``: QuadrotorPlant's 12-state (x y z [m], roll pitch yaw [rad], their
    time derivatives).

    Parameters: ``meshcat``, ``publish_period`` (s), ``config`` (arm length and the
    collision sphere), ``show_collision_sphere``. The body is a box with two crossed arms
    and four rotor discs in the "+" layout; rotor 0 (on +Bx, the front) is red. No meshes
    are downloaded (Drake's ``QuadrotorGeometry`` would). Between
    ``meshcat.StartRecording()`` and ``PublishRecording()`` every publish is a frame of
    the animation.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        publish_period: float = 0.04,
        config: QuadrotorConfig = QUADROTOR,
        show_collision_sphere: bool = False,
        prefix: str = "lflh",
    ) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._robot_path = f"/{prefix}/quadrotor"
        self.DeclareVectorInputPort("state", STATE_SIZE)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        self._draw_robot(config, show_collision_sphere)

    def _draw_robot(self, config: QuadrotorConfig, show_collision_sphere: bool) -> None:
        dark = Rgba(0.15, 0.15, 0.15, 1.0)
        arm = config.arm_length
        self._meshcat.SetObject(f"{self._robot_path}/body", Box(*_BODY_SIZE), dark)
        self._meshcat.SetObject(f"{self._robot_path}/arm_x", Box(2 * arm, _ARM_WIDTH, 0.01), dark)
        self._meshcat.SetObject(f"{self._robot_path}/arm_y", Box(_ARM_WIDTH, 2 * arm, 0.01), dark)
        # Rotor i sits at angle i * 90 deg about Bz: 0 on +Bx, 1 on +By, 2 on -Bx, 3 on -By.
        for i in range(4):
            path = f"{self._robot_path}/rotor_{i}"
            color = Rgba(0.85, 0.1, 0.1, 0.8) if i == 0 else Rgba(0.2, 0.45, 0.85, 0.8)
            self._meshcat.SetObject(path, Cylinder(_ROTOR_RADIUS, _ROTOR_THICKNESS), color)
            angle = i * np.pi / 2.0
            self._meshcat.SetTransform(
                path, RigidTransform([arm * np.cos(angle), arm * np.sin(angle), 0.02])
            )
        if show_collision_sphere:
            self._meshcat.SetObject(
                f"{self._robot_path}/collision_sphere",
                Sphere(config.collision_radius),
                Rgba(0.9, 0.6, 0.1, 0.2),
            )

    def _publish(self, context: Context) -> EventStatus:
        self._meshcat.SetTransform(
            self._robot_path,
            pose_from_state(self.get_input_port(0).Eval(context)),
            context.get_time(),
        )
        return EventStatus.Succeeded()
