"""Noisy odometry sources: a pose feed and wheel encoders."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from lflh_drake.odometry import apply_odometry_noise
from lflh_drake.robots import JACKAL, OdometryNoiseConfig


class OdometrySensors(LeafSystem):
    """The odometry the robot records, not the simulator's truth.

    .. pydrake_system::

        name: OdometrySensors
        input_ports:
        - state
        - noise
        output_ports:
        - pose_measurement
        - velocity_measurement

    Input ``state``: the true (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]).
    Input ``noise``: five unit Gaussian samples, e.g. from pydrake's ``RandomSource``
    sampled at the sensors' rate (its period makes the noise sample-and-hold).

    Output ``pose_measurement``: the pose feed (visual odometry / motion capture),
    (x, y, yaw) + N(0, diag(pose_position_std^2, pose_position_std^2, pose_yaw_std^2)).
    Output ``velocity_measurement``: wheel-encoder body velocities,
    (v (1 + s_v), omega (1 + s_w)) + N(0, diag(encoder_v_std^2, encoder_omega_std^2)).

    Parameters: ``noise`` (stds, see :class:`lflh_drake.robots.OdometryNoiseConfig`) and
    ``unit_scale_noise``, two standard-normal samples drawn once per run that set the
    constant encoder scale errors (s_v, s_w) = unit_scale_noise * encoder_scale_std. The
    formula is :func:`lflh_drake.odometry.apply_odometry_noise`.
    """

    def __init__(
        self,
        noise: OdometryNoiseConfig = JACKAL.odometry,
        unit_scale_noise: np.ndarray = (0.0, 0.0),
    ) -> None:
        super().__init__()
        self._noise = noise
        self._unit_scale_noise = np.asarray(unit_scale_noise, dtype=float)
        if self._unit_scale_noise.shape != (2,):
            raise ValueError(
                f"unit_scale_noise must have shape (2,), got {self._unit_scale_noise.shape}"
            )
        self.DeclareVectorInputPort("state", 5)
        self.DeclareVectorInputPort("noise", 5)
        self.DeclareVectorOutputPort("pose_measurement", 3, self._calc_pose)
        self.DeclareVectorOutputPort("velocity_measurement", 2, self._calc_velocity)

    def _measure(self, context: Context) -> np.ndarray:
        truth = self.get_input_port(0).Eval(context)[None, :]
        unit_noise = self.get_input_port(1).Eval(context)[None, :]
        pose, velocity = apply_odometry_noise(
            truth, unit_noise, self._unit_scale_noise, self._noise
        )
        return np.concatenate([pose[0], velocity[0]])

    def _calc_pose(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._measure(context)[:3])

    def _calc_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._measure(context)[3:])
