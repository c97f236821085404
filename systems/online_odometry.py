"""The robot's own pose estimate: wheel-encoder speed and gyro yaw rate, dead-reckoned online."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from lflh_drake.odometry import apply_odometry_noise, integrate_encoders
from lflh_drake.robots import JACKAL, OdometryNoiseConfig


class OnlineOdometry(LeafSystem):
    """Odometry as a Jackal computes it: what the planners see instead of the truth.

    .. pydrake_system::

        name: OnlineOdometry
        input_ports:
        - state
        - noise
        output_ports:
        - state

    Input ``state``: the true (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]). Input
    ``noise``: five unit Gaussian samples (a ``RandomSource`` at ``noise.rate_hz``); the
    last two perturb the measured speeds.

    Measurements (:func:`lflh_drake.odometry.apply_odometry_noise`): the speed v from the
    wheel encoders and the yaw rate omega from the gyro (as the Jackal's
    ``robot_localization`` EKF takes them), each ``true * (1 + s) + n`` with white noise n
    and a per-run scale error s. With velocity measurements only, an EKF's mean is their
    dead reckoning, which is what this system computes
    (:func:`lflh_drake.odometry.integrate_encoders`, one arc per sample), so the estimate
    drifts without bound, as on the robot.

    Discrete state and output ``state``: the estimate (x, y, yaw, v, omega) in the odometry
    frame, which coincides with W at initialization; updated every ``1 / noise.rate_hz`` s.

    Parameter ``unit_scale_noise``: two standard-normal samples setting the scale errors
    (s_v, s_w) = unit_scale_noise * encoder_scale_std (:meth:`set_unit_scale_noise`).
    """

    def __init__(self, noise: OdometryNoiseConfig = JACKAL.odometry) -> None:
        super().__init__()
        self._noise = noise
        self._period = 1.0 / noise.rate_hz
        self._state_port = self.DeclareVectorInputPort("state", 5)
        self._noise_port = self.DeclareVectorInputPort("noise", 5)
        self._scale_index = self.DeclareNumericParameter(BasicVector(np.zeros(2)))
        self._index = self.DeclareDiscreteState(5)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._integrate)
        self.DeclareStateOutputPort("state", self._index)

    @property
    def period(self) -> float:
        return self._period

    def set_unit_scale_noise(self, context: Context, unit_scale_noise: np.ndarray) -> None:
        """Set this run's two standard-normal scale samples (this system's context)."""
        values = np.asarray(unit_scale_noise, dtype=float)
        if values.shape != (2,) or not np.all(np.isfinite(values)):
            raise ValueError(f"unit_scale_noise must be 2 finite numbers, got {values!r}")
        context.get_mutable_numeric_parameter(self._scale_index).SetFromVector(values)

    def _measured_velocity(self, context: Context) -> np.ndarray:
        _, velocity = apply_odometry_noise(
            self._state_port.Eval(context)[None, :],
            self._noise_port.Eval(context)[None, :],
            context.get_numeric_parameter(self._scale_index).value(),
            self._noise,
        )
        return velocity[0]

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        pose = self._state_port.Eval(context)[:3]
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate([pose, self._measured_velocity(context)])
        )

    def _integrate(self, context: Context, discrete_state: DiscreteValues) -> None:
        estimate = context.get_discrete_state(self._index).value()
        velocity = self._measured_velocity(context)
        if context.get_time() == 0.0:  # the initialization already measured this instant
            pose = estimate[:3]
        else:
            pose = integrate_encoders(
                np.vstack([estimate[3:], velocity]), self._period, estimate[:3]
            )[-1]
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate([pose, velocity])
        )
