"""Wheel encoders and a gyro fused online, as a Jackal's ``robot_localization`` EKF does.

The robot measures, every ``1 / OdometryNoiseConfig.rate_hz`` s:

* the wheel encoders: the mean rate per side (w_L, w_R; rad/s, joint rates relative to
  the chassis), turned into ``v_enc = r (w_L + w_R) / 2`` and
  ``omega_enc = r (w_R - w_L) / s`` with the diff-drive controller's wheel separation
  ``s = track * wheel_separation_multiplier`` (:func:`encoder_twist`); on a skid-steer
  the wheels slip sideways in a turn, so omega_enc is wrong by a motion-dependent factor,
  which the multiplier only corrects on average;
* the gyro: the chassis' yaw rate.

Each reading is ``true * (1 + s) + n`` with white noise n and a per-run scale error s
(:func:`measure_odometry`): one scale for the encoders (a tyre radius error scales v_enc
and omega_enc alike), one for the gyro.

Two estimators of the pose in the odometry frame O (W at the start):

* :func:`dead_reckon_step`: v_enc and the gyro's yaw rate integrated sample by sample;
  what ``lflh_drake.systems.online_odometry`` runs in the ``--realism jackal`` loop;
* :func:`ekf_predict` and :func:`ekf_update`: an EKF over (x, y, yaw, v, omega) with a
  constant-velocity process model, fusing (v_enc, omega_enc, omega_gyro) with the
  variances of :func:`measurement_variances`, as ``robot_localization`` does.

On the multibody Jackal the EKF measured worse than the dead reckoning, because the
wheels' yaw rate is biased low in turns (``benchmarks/bench_online_odometry.py``; the
table is in its docstring). :func:`run_ekf` and :func:`dead_reckon` run them over
recorded rows. Units SI.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.odometry import integrate_encoders
from lflh_drake.robots import OdometryNoiseConfig

MEASUREMENT_SIZE = 3  # (v_enc, omega_enc, omega_gyro)
STATE_SIZE = 5  # (x, y, yaw, v, omega)
# H: v_enc reads v, both yaw rates read omega.
_H = np.zeros((MEASUREMENT_SIZE, STATE_SIZE))
_H[0, 3] = _H[1, 4] = _H[2, 4] = 1.0
# Floor on a measurement variance ((m/s)^2, (rad/s)^2): with noise-free sensors the two
# yaw-rate rows are identical and S = H P H^T + R would be singular.
_VARIANCE_FLOOR = 1e-8
# Initial variance of the speeds, before the first reading: uninformative.
INITIAL_VELOCITY_VARIANCE = 100.0
_NOISE_FIELDS = (
    "encoder_v_std",
    "encoder_omega_std",
    "encoder_scale_std",
    "gyro_omega_std",
    "wheel_skid_std",
)
_POSITIVE_FIELDS = ("rate_hz", "ekf_acceleration_density", "ekf_yaw_acceleration_density")


def check_fusion_config(noise: OdometryNoiseConfig) -> None:
    """Raise ValueError naming the first field of ``noise`` the online odometry cannot use."""
    for name in _NOISE_FIELDS:
        value = getattr(noise, name)
        if not (np.isfinite(value) and value >= 0.0):
            raise ValueError(f"noise.{name} must be a finite number >= 0, got {value!r}")
    for name in _POSITIVE_FIELDS:
        value = getattr(noise, name)
        if not (np.isfinite(value) and value > 0.0):
            raise ValueError(f"noise.{name} must be a finite number > 0, got {value!r}")


def encoder_twist(
    left_rates: ArrayLike, right_rates: ArrayLike, wheel_radius: float, wheel_separation: float
) -> np.ndarray:
    """(v_enc [m/s], omega_enc [rad/s]) from the wheel rates (rad/s) of each side.

    The rates of one side's wheels are averaged (the last axis), then
    ``v = r (w_L + w_R) / 2`` and ``omega = r (w_R - w_L) / s``: the inverse of
    :func:`lflh_drake.jackal_multibody.wheel_speeds` with the same separation ``s``.
    """
    left = np.mean(np.asarray(left_rates, dtype=float), axis=-1)
    right = np.mean(np.asarray(right_rates, dtype=float), axis=-1)
    return np.stack(
        [0.5 * wheel_radius * (left + right), wheel_radius * (right - left) / wheel_separation],
        axis=-1,
    )


def measure_odometry(
    encoder_twist_true: ArrayLike,
    gyro_rate_true: ArrayLike,
    unit_noise: ArrayLike,
    unit_scale_noise: ArrayLike,
    noise: OdometryNoiseConfig,
) -> np.ndarray:
    """The readings (v_enc, omega_enc, omega_gyro), given their standard-normal samples.

    Args:
        encoder_twist_true: (..., 2) noise-free :func:`encoder_twist` of the wheels.
        gyro_rate_true: (...) the chassis' true yaw rate (rad/s).
        unit_noise: (..., 3) standard-normal samples, one per reading.
        unit_scale_noise: (2,) standard-normal samples of this run's scale errors:
            the encoders' ``s_e = unit_scale_noise[0] * encoder_scale_std`` and the gyro's
            ``s_g = unit_scale_noise[1] * encoder_scale_std``.
        noise: white noise ``encoder_v_std``, ``encoder_omega_std``, ``gyro_omega_std``.

    Returns:
        (..., 3): ``(v_enc, omega_enc) (1 + s_e) + n`` and ``omega (1 + s_g) + n``.
    """
    scale_errors = np.asarray(unit_scale_noise, dtype=float) * noise.encoder_scale_std
    true_readings = np.concatenate(
        [
            np.asarray(encoder_twist_true, dtype=float) * (1.0 + scale_errors[0]),
            np.asarray(gyro_rate_true, dtype=float)[..., None] * (1.0 + scale_errors[1]),
        ],
        axis=-1,
    )
    white_std = np.array([noise.encoder_v_std, noise.encoder_omega_std, noise.gyro_omega_std])
    return true_readings + np.asarray(unit_noise, dtype=float) * white_std


def measurement_variances(readings: ArrayLike, noise: OdometryNoiseConfig) -> np.ndarray:
    """(3,) variances the EKF gives (v_enc, omega_enc, omega_gyro).

    Each is its white noise squared plus its scale error's, ``(encoder_scale_std * u)^2``
    for the reading u (a per-run bias, weighed as noise, as ``robot_localization`` weighs
    everything); omega_enc adds the skid's ``(wheel_skid_std * omega_enc)^2``.
    """
    readings = np.asarray(readings, dtype=float)
    relative = np.array(
        [
            noise.encoder_scale_std**2,
            noise.encoder_scale_std**2 + noise.wheel_skid_std**2,
            noise.encoder_scale_std**2,
        ]
    )
    white = np.array([noise.encoder_v_std, noise.encoder_omega_std, noise.gyro_omega_std]) ** 2
    return white + relative * readings**2 + _VARIANCE_FLOOR


def initial_estimate(pose: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance at the start: the pose known exactly (O = W there), the speeds
    unknown until the first reading."""
    mean = np.concatenate([np.asarray(pose, dtype=float), np.zeros(2)])
    covariance = np.diag([0.0, 0.0, 0.0, INITIAL_VELOCITY_VARIANCE, INITIAL_VELOCITY_VARIANCE])
    return mean, covariance


def ekf_predict(
    mean: np.ndarray, covariance: np.ndarray, dt: float, noise: OdometryNoiseConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate the estimate by ``dt`` with the constant-velocity model.

    The pose follows the estimated twist exactly (an arc, as :func:`integrate_encoders`), so a
    constant twist is propagated without error. The process noise is white acceleration
    along the heading (density ``q_a = ekf_acceleration_density^2``) and in yaw (``q_alpha``):
    per axis the discretised ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` over (position, speed),
    whose cross term moves the pose by half a step's speed correction at the next update,
    so that noise-free readings integrate as the trapezoid rule does.
    """
    x, y, yaw, v, omega = mean
    phi = omega * dt
    mid_yaw = yaw + 0.5 * phi
    cos_mid, sin_mid = np.cos(mid_yaw), np.sin(mid_yaw)
    # The arc's chord: length v dt sinc(phi / 2), along the mid-step heading.
    chord = v * dt * np.sinc(phi / (2.0 * np.pi))
    jacobian = np.eye(STATE_SIZE)
    jacobian[0, 2] = -chord * sin_mid
    jacobian[1, 2] = chord * cos_mid
    jacobian[0, 3], jacobian[1, 3] = cos_mid * dt, sin_mid * dt
    # midpoint rule for the arc's turn: error O(dt^3)
    jacobian[0, 4], jacobian[1, 4] = -0.5 * v * dt**2 * sin_mid, 0.5 * v * dt**2 * cos_mid
    jacobian[2, 4] = dt
    process = np.zeros((STATE_SIZE, STATE_SIZE))
    heading = np.array([cos_mid, sin_mid])
    q_a = noise.ekf_acceleration_density**2
    q_alpha = noise.ekf_yaw_acceleration_density**2
    process[:2, :2] = q_a * dt**3 / 3.0 * np.outer(heading, heading)
    process[:2, 3] = process[3, :2] = q_a * dt**2 / 2.0 * heading
    process[3, 3] = q_a * dt
    process[2, 2] = q_alpha * dt**3 / 3.0
    process[2, 4] = process[4, 2] = q_alpha * dt**2 / 2.0
    process[4, 4] = q_alpha * dt
    predicted = np.array([x + chord * cos_mid, y + chord * sin_mid, yaw + phi, v, omega])
    return predicted, jacobian @ covariance @ jacobian.T + process


def ekf_update(
    mean: np.ndarray, covariance: np.ndarray, readings: ArrayLike, noise: OdometryNoiseConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse one set of readings (v_enc, omega_enc, omega_gyro) into the estimate.

    The readings are linear in z (v_enc = v, omega_enc = omega_gyro = omega), so this is
    the Kalman update, with the covariance in Joseph form (stays symmetric positive
    semi-definite).
    """
    readings = np.asarray(readings, dtype=float)
    variances = np.diag(measurement_variances(readings, noise))
    gain = np.linalg.solve(_H @ covariance @ _H.T + variances, _H @ covariance).T
    mean = mean + gain @ (readings - _H @ mean)
    keep = np.eye(STATE_SIZE) - gain @ _H
    covariance = keep @ covariance @ keep.T + gain @ variances @ gain.T
    return mean, 0.5 * (covariance + covariance.T)


def run_ekf(
    readings: ArrayLike, dt: float, initial_pose: ArrayLike, noise: OdometryNoiseConfig
) -> np.ndarray:
    """(T, 5) EKF estimates for (T, 3) readings ``dt`` apart, the first at ``initial_pose``."""
    readings = np.asarray(readings, dtype=float)
    mean, covariance = ekf_update(*initial_estimate(initial_pose), readings[0], noise)
    rows = [mean]
    for reading in readings[1:]:
        mean, covariance = ekf_update(*ekf_predict(mean, covariance, dt, noise), reading, noise)
        rows.append(mean)
    return np.array(rows)


def dead_reckon_step(
    pose: ArrayLike, previous_velocity: ArrayLike, velocity: ArrayLike, dt: float
) -> np.ndarray:
    """The pose ``dt`` after ``pose``: an arc at the mean of the step's two (v, omega)
    samples (the trapezoid rule), as a robot that only knows the past can integrate."""
    return integrate_encoders(np.vstack([previous_velocity, velocity]), dt, pose)[-1]


def dead_reckon(velocity: ArrayLike, dt: float, initial_pose: ArrayLike) -> np.ndarray:
    """(T, 3) poses from (T, 2) rows (v, omega), :func:`dead_reckon_step` by step."""
    velocity = np.asarray(velocity, dtype=float)
    poses = [np.asarray(initial_pose, dtype=float)]
    for k in range(1, len(velocity)):
        poses.append(dead_reckon_step(poses[-1], velocity[k - 1], velocity[k], dt))
    return np.array(poses)
