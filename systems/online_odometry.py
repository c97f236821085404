"""The robot's own pose estimate: wheel-encoder speed and gyro yaw rate, dead-reckoned online."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from lflh_drake.robots import JACKAL, JACKAL_MULTIBODY, JackalMultibodyConfig, OdometryNoiseConfig
from lflh_drake.systems.jackal_multibody import WHEELS
from lflh_drake.wheel_odometry import (
    MEASUREMENT_SIZE,
    STATE_SIZE,
    check_fusion_config,
    dead_reckon_step,
    encoder_twist,
    measure_odometry,
)

# The readings the estimate uses: v_enc and the gyro's yaw rate (see the class docstring).
_USED_READINGS = [0, 2]


class OnlineOdometry(LeafSystem):
    """Odometry as a Jackal computes it: what the planners see instead of the truth.

    .. pydrake_system::

        name: OnlineOdometry
        input_ports:
        - state
        - wheel_rates
        - noise
        output_ports:
        - state

    Input ``state``: the true (x [m], y [m], yaw [rad], v [m/s], omega [rad/s]); the gyro
    reads its omega. Input ``wheel_rates``: the four wheel joints' rates (rad/s,
    :data:`~lflh_drake.systems.jackal_multibody.WHEELS` order), the plant's output of
    that name (``JackalMultibody``: the simulated wheels, slip included; ``JackalPlant``:
    the no-skid rates of its (v, omega)). Input ``noise``: three unit Gaussian samples (a
    ``RandomSource`` at ``noise.rate_hz``), one per reading.

    Every ``1 / noise.rate_hz`` s the robot reads (:func:`~lflh_drake.wheel_odometry.
    measure_odometry`) the encoders' ``v_enc = r (w_L + w_R) / 2`` and
    ``omega_enc = r (w_R - w_L) / s`` (side means, the diff-drive controller's separation
    s = track x multiplier of ``wheels``) and the gyro's yaw rate, each
    ``true * (1 + scale error) + white noise``, and dead-reckons v_enc with the gyro's yaw
    rate (:func:`~lflh_drake.wheel_odometry.dead_reckon_step`, one arc per sample), so the
    estimate drifts without bound, as on the robot.

    Why not fuse omega_enc too: on the multibody Jackal the wheel yaw rate is biased by
    the skid (13 % low on average in turns, 20 % RMS), so every weight an EKF gives it
    moves the yaw away from the gyro's. ``python benchmarks/bench_online_odometry.py``
    (60 s random drives, 4 seeds; mean final position / yaw error): this dead reckoning
    1.97 m / 0.263 rad, the EKF over (v_enc, omega_enc, omega_gyro) with the measured skid
    std 2.36 m / 0.317 rad (closer to this as its skid std grows, never better: 2.01 m /
    0.268 rad at 5 x), wheel-only odometry 10.3 m / 1.69 rad; this is also the cheapest
    (69 against 84 us per update). See the benchmark's docstring for the full table.

    Discrete state and output ``state``: the estimate (x, y, yaw, v_enc, omega_gyro) in
    the odometry frame, which coincides with W at initialization, yaw continuous
    (unwrapped); updated every ``1 / noise.rate_hz`` s.

    Parameter ``unit_scale_noise``: two standard-normal samples setting the scale errors
    of the encoders and of the gyro, ``unit_scale_noise * noise.encoder_scale_std``
    (:meth:`set_unit_scale_noise`).
    """

    def __init__(
        self,
        noise: OdometryNoiseConfig = JACKAL.odometry,
        wheels: JackalMultibodyConfig = JACKAL_MULTIBODY,
    ) -> None:
        super().__init__()
        check_fusion_config(noise)
        self._noise = noise
        self._wheels = wheels
        self._period = 1.0 / noise.rate_hz
        self._left = np.array([side > 0.0 for _, _, side in WHEELS])
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE)
        self._wheel_port = self.DeclareVectorInputPort("wheel_rates", len(WHEELS))
        self._noise_port = self.DeclareVectorInputPort("noise", MEASUREMENT_SIZE)
        self._scale_index = self.DeclareNumericParameter(BasicVector(np.zeros(2)))
        self._index = self.DeclareDiscreteState(STATE_SIZE)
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
        rates = self._wheel_port.Eval(context)
        twist = encoder_twist(
            rates[self._left],
            rates[~self._left],
            self._wheels.wheel_radius,
            self._wheels.wheel_separation,
        )
        readings = measure_odometry(
            twist,
            self._state_port.Eval(context)[4],
            self._noise_port.Eval(context),
            context.get_numeric_parameter(self._scale_index).value(),
            self._noise,
        )
        return readings[_USED_READINGS]

    def _initialize(self, context: Context, discrete_state: DiscreteValues) -> None:
        pose = self._state_port.Eval(context)[:3]
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate([pose, self._measured_velocity(context)])
        )

    def _integrate(self, context: Context, discrete_state: DiscreteValues) -> None:
        if context.get_time() == 0.0:  # the initialization already measured this instant
            return
        estimate = context.get_discrete_state(self._index).value()
        velocity = self._measured_velocity(context)
        pose = dead_reckon_step(estimate[:3], estimate[3:], velocity, self._period)
        discrete_state.get_mutable_vector(self._index).SetFromVector(
            np.concatenate([pose, velocity])
        )
