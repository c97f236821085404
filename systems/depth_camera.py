"""A forward-facing depth camera on the quadrotor as a Drake system."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import Context, LeafSystem, State

from lflh_drake.depth_rendering import add_depth_noise, camera_pose, render_depth
from lflh_drake.geometry3d import Obstacles3D
from lflh_drake.robots import DepthCameraConfig

# QuadrotorPlant's state: x y z, roll pitch yaw, then their time derivatives.
STATE_SIZE = 12


class DepthCamera(LeafSystem):
    """A depth camera rigidly mounted on a body, rendered analytically at its frame rate.

    .. pydrake_system::

        name: DepthCamera
        input_ports:
        - state (optional)
        - X_WB (optional)
        output_ports:
        - depth_image
        - X_WC

    Input ports (connect exactly one):
        state: the body's 12-state as ``pydrake.examples.QuadrotorPlant`` outputs it
            (x, y, z [m], roll, pitch, yaw [rad], then their rates); X_WB is
            ``RigidTransform(RollPitchYaw(roll, pitch, yaw), (x, y, z))``.
        X_WB: the body pose B in W (abstract ``RigidTransform``).

    Output ports:
        depth_image: the latest frame, an (H, W) float32 numpy array of depths along the
            optical axis (m), 0 where nothing is within [range_min, range_max] (see
            :func:`lflh_drake.depth_rendering.render_depth`); plain numpy, so that mapping
            code consumes it without conversion.
        X_WC: the camera pose in W when that frame was taken (abstract ``RigidTransform``),
            what :func:`~lflh_drake.depth_rendering.depth_to_points` needs.

    State: the frame and its X_WC (abstract), rendered at initialization and then every
    1 / camera.rate_hz s by a periodic unrestricted update, so that a frame is rendered
    once per camera period whatever the integrator does, and holds between frames as a
    real camera's does.

    Parameters:
        camera: a :class:`~lflh_drake.robots.DepthCameraConfig` (intrinsics, range, rate,
            noise, mounting X_BC), fixed at construction.
        obstacles: the :class:`~lflh_drake.geometry3d.Obstacles3D` rendered (abstract
            parameter): set at construction or per context with :meth:`SetObstacles`.
        seed: frame k's noise (if camera.noise_std > 0) is drawn from
            ``np.random.default_rng([seed, k])``, so a frame does not depend on how often
            or in which order anything was evaluated.
    """

    def __init__(
        self,
        camera: DepthCameraConfig | None = None,
        obstacles: Obstacles3D | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        camera = DepthCameraConfig() if camera is None else camera
        if not isinstance(camera, DepthCameraConfig):
            raise ValueError(f"camera must be a DepthCameraConfig, got {type(camera).__name__}")
        obstacles = Obstacles3D.empty() if obstacles is None else obstacles
        _check_obstacles(obstacles)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self._camera = camera
        self._seed = int(seed)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._pose_port = self.DeclareAbstractInputPort(
            "X_WB", AbstractValue.Make(RigidTransform())
        )
        self._obstacles_parameter = self.DeclareAbstractParameter(AbstractValue.Make(obstacles))
        self._image_state = self.DeclareAbstractState(AbstractValue.Make(self._blank_image()))
        self._pose_state = self.DeclareAbstractState(AbstractValue.Make(RigidTransform()))
        self.DeclareStateOutputPort("depth_image", self._image_state)
        self.DeclareStateOutputPort("X_WC", self._pose_state)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._take_frame)
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / camera.rate_hz, 0.0, self._take_frame)

    @property
    def camera(self) -> DepthCameraConfig:
        """The camera's configuration."""
        return self._camera

    def SetObstacles(self, context: Context, obstacles: Obstacles3D) -> None:
        """Replaces the ``obstacles`` parameter in ``context`` (e.g. a new forest)."""
        _check_obstacles(obstacles)
        self.ValidateContext(context)
        context.get_mutable_abstract_parameter(self._obstacles_parameter).set_value(obstacles)

    def _blank_image(self) -> np.ndarray:
        image = np.zeros((self._camera.height, self._camera.width), dtype=np.float32)
        image.setflags(write=False)
        return image

    def _body_pose(self, context: Context) -> RigidTransform:
        has_state, has_pose = self._state_port.HasValue(context), self._pose_port.HasValue(context)
        if has_state == has_pose:
            raise RuntimeError(
                "DepthCamera needs exactly one of its input ports 'state' and 'X_WB' "
                f"connected (state: {has_state}, X_WB: {has_pose})"
            )
        if has_pose:
            return self._pose_port.Eval(context)
        state = self._state_port.Eval(context)
        return RigidTransform(RollPitchYaw(state[3:6]), state[0:3])

    def _take_frame(self, context: Context, state: State) -> None:
        camera = self._camera
        X_WC = camera_pose(self._body_pose(context), camera)
        obstacles = context.get_abstract_parameter(self._obstacles_parameter).get_value()
        image = render_depth(X_WC, camera, obstacles)
        if camera.noise_std > 0.0:
            frame = round(context.get_time() * camera.rate_hz)
            image = add_depth_noise(image, camera, np.random.default_rng([self._seed, frame]))
        image.setflags(write=False)
        state.get_mutable_abstract_state(self._image_state).set_value(image)
        state.get_mutable_abstract_state(self._pose_state).set_value(X_WC)


def _check_obstacles(obstacles: object) -> None:
    if not isinstance(obstacles, Obstacles3D):
        raise ValueError(f"obstacles must be an Obstacles3D, got {type(obstacles).__name__}")
