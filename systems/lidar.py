"""A planar scanning LiDAR as a Drake system."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from lflh_drake.geometry import Obstacles2D, add_range_noise, scan_from_pose
from lflh_drake.robots import JACKAL, LidarConfig


class Lidar2D(LeafSystem):
    """A 2D LiDAR on a planar body, ray cast analytically against elliptical obstacles.

    .. pydrake_system::

        name: Lidar2D
        input_ports:
        - pose
        - obstacles (optional)
        - noise (optional)
        output_ports:
        - scan

    Input ports:
        pose: X_WB = (x, y, yaw) of the body B in the world W (m, m, rad).
        obstacles: an :class:`Obstacles2D` (abstract). If unconnected, the ``obstacles``
            parameter is used.
        noise: ``num_beams`` unit Gaussian samples (e.g. from a ``RandomSource``), scaled
            by ``lidar.noise_std`` and added to the beams that return; if unconnected, the
            scan is exact.

    Output ports:
        scan: ``num_beams`` ranges (m) in [range_min, range_max], ordered right to left:
            beam 0 points at ``lidar.angle_min`` (-135 deg on the Jackal) and the last at
            ``lidar.angle_max``, angles in the sensor frame S (x forward, y left). A beam
            without a return reads range_max; a sensor inside an obstacle reads range_min
            on every beam.

    Parameters:
        obstacles: the default obstacle set (abstract), set at construction or with
            :meth:`SetObstacles`.

    The sensor S sits at ``lidar.p_BS`` in B, axes aligned with B. The scan is computed on
    demand from the inputs, without state; sample it at ``lidar.rate_hz`` outside (a
    ``ZeroOrderHold``, or the ``RandomSource`` period for the noise).
    """

    def __init__(self, lidar: LidarConfig = JACKAL.lidar, obstacles: Obstacles2D | None = None):
        super().__init__()
        if not isinstance(lidar, LidarConfig):
            raise ValueError(f"lidar must be a LidarConfig, got {type(lidar).__name__}")
        if obstacles is None:
            obstacles = Obstacles2D.empty()
        if not isinstance(obstacles, Obstacles2D):
            raise ValueError(f"obstacles must be an Obstacles2D, got {type(obstacles).__name__}")
        self._lidar = lidar
        self._pose_port = self.DeclareVectorInputPort("pose", 3)
        self._obstacles_port = self.DeclareAbstractInputPort(
            "obstacles", AbstractValue.Make(Obstacles2D.empty())
        )
        self._noise_port = self.DeclareVectorInputPort("noise", lidar.num_beams)
        self._obstacles_parameter = self.DeclareAbstractParameter(AbstractValue.Make(obstacles))
        self.DeclareVectorOutputPort("scan", lidar.num_beams, self._calc_scan)

    @property
    def lidar(self) -> LidarConfig:
        """The sensor's configuration."""
        return self._lidar

    def SetObstacles(self, context: Context, obstacles: Obstacles2D) -> None:
        """Replaces the ``obstacles`` parameter in ``context`` (e.g. a new world)."""
        if not isinstance(obstacles, Obstacles2D):
            raise ValueError(f"obstacles must be an Obstacles2D, got {type(obstacles).__name__}")
        self.ValidateContext(context)
        context.get_mutable_abstract_parameter(self._obstacles_parameter).set_value(obstacles)

    def _obstacles(self, context: Context) -> Obstacles2D:
        if self._obstacles_port.HasValue(context):
            return self._obstacles_port.Eval(context)
        return context.get_abstract_parameter(self._obstacles_parameter).get_value()

    def _calc_scan(self, context: Context, output: BasicVector) -> None:
        lidar = self._lidar
        obstacles = self._obstacles(context)
        ranges = scan_from_pose(self._pose_port.Eval(context), lidar, obstacles)
        if self._noise_port.HasValue(context):
            ranges = add_range_noise(ranges, self._noise_port.Eval(context), lidar)
        output.SetFromVector(ranges)
