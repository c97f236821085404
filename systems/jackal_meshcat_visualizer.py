"""Draws the Jackal (and optional cylinder obstacles) in Meshcat, recordable to HTML."""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, Rgba
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import Context, EventStatus, LeafSystem

from lflh_drake.robots import JACKAL, JackalConfig

_CHASSIS_HEIGHT = 0.18  # m, drawn only
_WHEEL_RADIUS = 0.098  # m, drawn only


class JackalMeshcatVisualizer(LeafSystem):
    """Publishes the Jackal's pose to Meshcat at a fixed rate.

    .. pydrake_system::

        name: JackalMeshcatVisualizer
        input_ports:
        - pose

    Input ``pose``: X_WB as (x [m], y [m], yaw [rad]).

    Parameters: ``meshcat``, ``publish_period`` (s), ``config`` (the footprint drawn),
    ``cylinders_xy`` (K, 2) and ``cylinder_radius`` (m) for static obstacles. The robot is
    drawn from boxes and cylinders (no meshes are downloaded). Between
    ``meshcat.StartRecording()`` and ``PublishRecording()`` every publish is a frame of
    the animation, so ``meshcat.StaticHtml()`` gives a self-contained replay.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        publish_period: float = 0.04,
        config: JackalConfig = JACKAL,
        cylinders_xy: np.ndarray | None = None,
        cylinder_radius: float = 0.075,
        prefix: str = "lflh",
    ) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._robot_path = f"/{prefix}/jackal"
        self.DeclareVectorInputPort("pose", 3)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        self._draw_robot(config)
        if cylinders_xy is not None:
            self._draw_cylinders(f"/{prefix}/obstacles", np.asarray(cylinders_xy), cylinder_radius)

    def _draw_robot(self, config: JackalConfig) -> None:
        length, width = config.footprint
        self._meshcat.SetObject(
            f"{self._robot_path}/chassis",
            Box(length, width * 0.75, _CHASSIS_HEIGHT),
            Rgba(0.95, 0.75, 0.1, 1.0),
        )
        self._meshcat.SetTransform(
            f"{self._robot_path}/chassis",
            RigidTransform([0.0, 0.0, _WHEEL_RADIUS + 0.02]),
        )
        # A dark nose marks the heading.
        self._meshcat.SetObject(
            f"{self._robot_path}/nose", Box(0.06, width * 0.5, 0.05), Rgba(0.1, 0.1, 0.1, 1.0)
        )
        self._meshcat.SetTransform(
            f"{self._robot_path}/nose",
            RigidTransform([length / 2.0, 0.0, _WHEEL_RADIUS + _CHASSIS_HEIGHT / 2.0 + 0.02]),
        )
        wheel_axis = RollPitchYaw(np.pi / 2.0, 0.0, 0.0)
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)]):
            path = f"{self._robot_path}/wheel_{i}"
            self._meshcat.SetObject(path, Cylinder(_WHEEL_RADIUS, 0.05), Rgba(0.1, 0.1, 0.1, 1))
            self._meshcat.SetTransform(
                path,
                RigidTransform(
                    wheel_axis, [sx * length * 0.3, sy * (width / 2 - 0.025), _WHEEL_RADIUS]
                ),
            )

    def _draw_cylinders(self, path: str, centers: np.ndarray, radius: float) -> None:
        if centers.ndim != 2 or centers.shape[1] != 2:
            raise ValueError(f"cylinders_xy must have shape (K, 2), got {centers.shape}")
        height = 0.5
        for i, (x, y) in enumerate(centers):
            self._meshcat.SetObject(
                f"{path}/{i}", Cylinder(radius, height), Rgba(0.45, 0.45, 0.5, 1.0)
            )
            self._meshcat.SetTransform(f"{path}/{i}", RigidTransform([x, y, height / 2.0]))

    def _publish(self, context: Context) -> EventStatus:
        x, y, yaw = self.get_input_port(0).Eval(context)
        self._meshcat.SetTransform(
            self._robot_path,
            RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [x, y, 0.0]),
            context.get_time(),
        )
        return EventStatus.Succeeded()
