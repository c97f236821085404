"""Noisy odometry and its GTSAM fusion: a numpy noise model, dead reckoning, a smoother.

Two odometry sources are recorded at ``OdometryNoiseConfig.rate_hz``:

* a pose feed (visual odometry / motion capture) reporting ``(x, y, yaw)`` of the body B in
  the world W with iid Gaussian noise; its yaw is reported wrapped to [-pi, pi);
* wheel encoders reporting body velocities ``(v, omega)`` with a constant per-run scale
  error and white noise, so their integral drifts.

``smooth_odometry`` fuses both in a GTSAM factor graph. Units are SI (m, s, rad); a
trajectory is an array of rows ``(x, y, yaw, v, omega)`` sampled every ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from lflh_drake.robots import OdometryNoiseConfig

# Floor on the per-step sigmas of an encoder between-factor (m, rad): the constant-twist
# step model itself is only approximate, and a zero sigma would make GTSAM treat the
# factor as a hard constraint.
_STEP_MODEL_STD = 1e-4


@dataclass(frozen=True)
class OdometryMeasurements:
    """What the odometry sensors report, one row per sample, ``dt`` seconds apart.

    Attributes:
        pose: (T, 3) pose-feed rows ``(x, y, yaw)`` of X_WB, yaw wrapped to [-pi, pi).
        velocity: (T, 2) encoder rows ``(v, omega)`` in the body frame.
        dt: sample period (s).
    """

    pose: np.ndarray
    velocity: np.ndarray
    dt: float

    def __post_init__(self) -> None:
        pose = _as_rows(self.pose, 3, "pose")
        velocity = _as_rows(self.velocity, 2, "velocity")
        if len(pose) != len(velocity):
            raise ValueError(
                f"pose and velocity need the same number of rows, got {len(pose)} and "
                f"{len(velocity)}"
            )
        if len(pose) < 2:
            raise ValueError(f"OdometryMeasurements needs at least 2 samples, got {len(pose)}")
        _check_positive(self.dt, "dt")
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "velocity", velocity)
        object.__setattr__(self, "dt", float(self.dt))


@dataclass(frozen=True)
class SmoothedTrajectory:
    """The smoother's estimate, one row per measurement sample.

    Attributes:
        poses: (T, 3) rows ``(x, y, yaw)`` of X_WB; yaw is unwrapped (continuous), starting
            in [-pi, pi), so a plan cut from it needs no wrap handling.
        velocities: (T, 2) body velocities ``(v, omega)``.
        encoder_scale_errors: (2,) estimated per-run scale errors ``(s_v, s_w)`` of the
            encoders (``v_meas = v * (1 + s_v)``); the velocities are corrected by them.
    """

    poses: np.ndarray
    velocities: np.ndarray
    encoder_scale_errors: np.ndarray


class OdometrySmoothingError(RuntimeError):
    """GTSAM failed to optimise the odometry factor graph."""


def apply_odometry_noise(
    truth: np.ndarray,
    unit_noise: np.ndarray,
    unit_scale_noise: np.ndarray,
    noise: OdometryNoiseConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The odometry noise model, given its standard-normal samples.

    Both this module's ``corrupt_odometry`` and a simulator's sensor system call this, so
    they agree on the formula while drawing the random numbers their own way.

    Args:
        truth: (T, 5) true rows ``(x, y, yaw, v, omega)``.
        unit_noise: (T, 5) standard-normal samples, one column per reported channel
            ``(x, y, yaw, v, omega)``.
        unit_scale_noise: (2,) standard-normal samples for the per-run encoder scale errors
            ``(s_v, s_w)``, held fixed for the whole run.
        noise: the noise magnitudes.

    Returns:
        ``(pose, velocity)``: (T, 3) pose feed with yaw wrapped to [-pi, pi), and (T, 2)
        encoder velocities ``v * (1 + s_v) + n_v``, ``omega * (1 + s_w) + n_w``.
    """
    truth = _as_rows(truth, 5, "truth")
    unit_noise = _as_rows(unit_noise, 5, "unit_noise")
    if len(unit_noise) != len(truth):
        raise ValueError(
            f"unit_noise must have the shape of truth {truth.shape}, got {unit_noise.shape}"
        )
    unit_scale_noise = np.asarray(unit_scale_noise, dtype=float)
    if unit_scale_noise.shape != (2,) or not np.all(np.isfinite(unit_scale_noise)):
        raise ValueError(
            f"unit_scale_noise must be a finite array of shape (2,), got {unit_scale_noise!r}"
        )
    _check_noise_config(noise, allow_zero=True)

    pose_std = np.array([noise.pose_position_std, noise.pose_position_std, noise.pose_yaw_std])
    pose = truth[:, :3] + unit_noise[:, :3] * pose_std
    pose[:, 2] = wrap_angle(pose[:, 2])
    scale_errors = unit_scale_noise * noise.encoder_scale_std
    white_std = np.array([noise.encoder_v_std, noise.encoder_omega_std])
    velocity = truth[:, 3:] * (1.0 + scale_errors) + unit_noise[:, 3:] * white_std
    return pose, velocity


def corrupt_odometry(
    truth: np.ndarray, noise: OdometryNoiseConfig, rng: np.random.Generator
) -> OdometryMeasurements:
    """Simulate both odometry sources from a true trajectory sampled at ``noise.rate_hz``.

    Args:
        truth: (T, 5) true rows ``(x, y, yaw, v, omega)``, T >= 2.
        noise: the noise magnitudes and the sample rate.
        rng: source of the noise; the scale errors are drawn first, then the white noise.
    """
    truth = _as_rows(truth, 5, "truth")
    _check_noise_config(noise, allow_zero=True)
    unit_scale_noise = rng.standard_normal(2)
    unit_noise = rng.standard_normal(truth.shape)
    pose, velocity = apply_odometry_noise(truth, unit_noise, unit_scale_noise, noise)
    return OdometryMeasurements(pose=pose, velocity=velocity, dt=1.0 / noise.rate_hz)


def integrate_encoders(
    velocity: np.ndarray, dt: float, initial_pose: np.ndarray
) -> np.ndarray:
    """Dead-reckon body velocities from ``initial_pose``.

    Between samples k and k+1 the robot is taken to follow the constant twist of the
    averaged velocities (trapezoidal rule), integrated exactly: a circular arc, or a straight
    line when omega is zero.

    Args:
        velocity: (T, 2) rows ``(v, omega)``.
        dt: sample period (s).
        initial_pose: (3,) pose ``(x, y, yaw)`` at sample 0.

    Returns:
        (T, 3) poses ``(x, y, yaw)``, yaw unwrapped (continuous) from ``initial_pose``'s yaw.
    """
    velocity = _as_rows(velocity, 2, "velocity")
    _check_positive(dt, "dt")
    initial_pose = np.asarray(initial_pose, dtype=float)
    if initial_pose.shape != (3,) or not np.all(np.isfinite(initial_pose)):
        raise ValueError(f"initial_pose must be a finite array of shape (3,), got {initial_pose!r}")

    steps = _encoder_steps(velocity, dt)
    yaw = initial_pose[2] + np.concatenate([[0.0], np.cumsum(steps[:, 2])])
    cos_yaw, sin_yaw = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    # Each step's translation is expressed in the body frame at its start; rotate into W.
    step_x = cos_yaw * steps[:, 0] - sin_yaw * steps[:, 1]
    step_y = sin_yaw * steps[:, 0] + cos_yaw * steps[:, 1]
    x = initial_pose[0] + np.concatenate([[0.0], np.cumsum(step_x)])
    y = initial_pose[1] + np.concatenate([[0.0], np.cumsum(step_y)])
    return np.column_stack([x, y, yaw])


def smooth_odometry(
    measurements: OdometryMeasurements, noise: OdometryNoiseConfig
) -> SmoothedTrajectory:
    """Fuse the pose feed and the encoders with a batch GTSAM smoother.

    TODO: design notes and measured figures.
    """
    _check_noise_config(noise, allow_zero=False)
    velocity = measurements.velocity
    dt = measurements.dt
    scale_errors, scale_error_std = _estimate_scale_errors(measurements, noise)
    corrected = velocity / (1.0 + scale_errors)
    steps = _encoder_steps(corrected, dt)
    step_sigmas = _step_sigmas(corrected, dt, noise, scale_error_std)
    poses = _optimise_pose_graph(measurements.pose, steps, step_sigmas, noise)
    velocities = corrected
    return SmoothedTrajectory(
        poses=poses, velocities=velocities, encoder_scale_errors=scale_errors
    )


def trajectory_errors(estimate_poses: np.ndarray, truth_poses: np.ndarray) -> dict[str, float]:
    """Root-mean-square pose errors of an estimate against the truth.

    Args:
        estimate_poses: (T, 3) rows ``(x, y, yaw)``; yaw wrapped or unwrapped.
        truth_poses: (T, 3) rows ``(x, y, yaw)``; yaw wrapped or unwrapped.

    Returns:
        ``position_rmse`` (m, of the Euclidean position error) and ``yaw_rmse`` (rad, of the
        wrapped yaw difference).
    """
    estimate_poses = _as_rows(estimate_poses, 3, "estimate_poses")
    truth_poses = _as_rows(truth_poses, 3, "truth_poses")
    _check_same_shape(estimate_poses, truth_poses, "estimate_poses", "truth_poses")
    position_error = np.linalg.norm(estimate_poses[:, :2] - truth_poses[:, :2], axis=1)
    yaw_error = wrap_angle(estimate_poses[:, 2] - truth_poses[:, 2])
    return {
        "position_rmse": float(np.sqrt(np.mean(position_error**2))),
        "yaw_rmse": float(np.sqrt(np.mean(yaw_error**2))),
    }


def velocity_errors(
    estimate_velocities: np.ndarray, truth_velocities: np.ndarray
) -> dict[str, float]:
    """Root-mean-square errors ``v_rmse`` (m/s) and ``omega_rmse`` (rad/s) of (T, 2) rows."""
    estimate_velocities = _as_rows(estimate_velocities, 2, "estimate_velocities")
    truth_velocities = _as_rows(truth_velocities, 2, "truth_velocities")
    _check_same_shape(
        estimate_velocities, truth_velocities, "estimate_velocities", "truth_velocities"
    )
    rmse = np.sqrt(np.mean((estimate_velocities - truth_velocities) ** 2, axis=0))
    return {"v_rmse": float(rmse[0]), "omega_rmse": float(rmse[1])}


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def _encoder_steps(velocity: np.ndarray, dt: float) -> np.ndarray:
    """(T-1, 3) body-frame motions ``(dx, dy, dyaw)`` from sample k to k+1.

    The exponential map of the averaged twist: for ``phi = omega * dt`` the arc gives
    ``dx = v dt sin(phi) / phi`` and ``dy = v dt (1 - cos(phi)) / phi``, written with
    ``np.sinc`` so that a straight step (phi = 0) needs no special case.
    """
    mean_velocity = 0.5 * (velocity[:-1] + velocity[1:])
    distance = mean_velocity[:, 0] * dt
    phi = mean_velocity[:, 1] * dt
    half_sinc = np.sinc(phi / (2.0 * np.pi))  # sin(phi/2) / (phi/2)
    dx = distance * np.sinc(phi / np.pi)
    dy = distance * 0.5 * phi * half_sinc**2  # (1 - cos phi) / phi = (phi/2) sinc(phi/2)^2
    return np.column_stack([dx, dy, phi])


_SCALE_WINDOW_S = 1.0
_USE_SCALE = True


def _estimate_scale_errors(
    measurements: OdometryMeasurements, noise: OdometryNoiseConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Per-run encoder scale errors ``(s_v, s_w)`` and their posterior stds."""
    feed, velocity, dt = measurements.pose, measurements.velocity, measurements.dt
    if not _USE_SCALE:
        return np.zeros(2), np.full(2, noise.encoder_scale_std)
    window = max(1, int(round(_SCALE_WINDOW_S / dt)))
    ends = np.arange(0, len(feed), window)
    prior_var = noise.encoder_scale_std**2
    # yaw: feed_dyaw = g_w * enc_dyaw + e
    feed_yaw = np.unwrap(feed[:, 2])
    enc = integrate_encoders(velocity, dt, feed[0])
    enc_dyaw = np.diff(enc[ends, 2])
    feed_dyaw = np.diff(feed_yaw[ends])
    e_var = 2 * noise.pose_yaw_std**2 + window * (noise.encoder_omega_std * dt) ** 2
    g_w, g_w_var = _gain_posterior(enc_dyaw, feed_dyaw, e_var, prior_var)
    corrected = velocity * np.array([1.0, g_w])
    enc = integrate_encoders(corrected, dt, feed[0])
    enc_dp = _relative_translations(enc, ends)
    feed_dp = _relative_translations(feed, ends)
    e_var = (
        2 * noise.pose_position_std**2
        + window * (noise.encoder_v_std * dt) ** 2
        + noise.pose_yaw_std**2 * np.sum(enc_dp**2, axis=1, keepdims=True)
    )
    g_v, g_v_var = _gain_posterior(enc_dp, feed_dp, e_var, prior_var)
    gains = np.array([g_v, g_w])
    return 1.0 / gains - 1.0, np.sqrt([g_v_var, g_w_var])


def _gain_posterior(x, y, e_var, prior_var):
    info = np.sum(x**2 / e_var) + 1.0 / prior_var
    mean = (np.sum(x * y / e_var) + 1.0 / prior_var) / info
    return mean, 1.0 / info


def _relative_translations(poses, ends):
    dp = poses[ends[1:], :2] - poses[ends[:-1], :2]
    yaw = poses[ends[:-1], 2]
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack([c * dp[:, 0] + s * dp[:, 1], -s * dp[:, 0] + c * dp[:, 1]])


def _step_sigmas(
    velocity: np.ndarray, dt: float, noise: OdometryNoiseConfig, scale_std: float
) -> np.ndarray:
    """(T-1, 3) sigmas of the encoder steps ``(dx, dy, dyaw)``."""
    mean_velocity = 0.5 * (velocity[:-1] + velocity[1:])
    white = np.array([noise.encoder_v_std, noise.encoder_omega_std]) * dt
    scale = scale_std * np.abs(mean_velocity) * dt
    along = np.sqrt(white[0] ** 2 + scale[:, 0] ** 2 + _STEP_MODEL_STD**2)
    turn = np.sqrt(white[1] ** 2 + scale[:, 1] ** 2 + _STEP_MODEL_STD**2)
    lateral = np.full_like(along, _STEP_MODEL_STD)
    return np.column_stack([along, lateral, turn])


def _optimise_pose_graph(
    feed: np.ndarray, steps: np.ndarray, step_sigmas: np.ndarray, noise: OdometryNoiseConfig
) -> np.ndarray:
    """Levenberg-Marquardt over a Pose2 chain: a prior per feed pose, a between per step."""
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([noise.pose_position_std, noise.pose_position_std, noise.pose_yaw_std])
    )
    for k, (x, y, yaw) in enumerate(feed):
        feed_pose = gtsam.Pose2(x, y, yaw)
        graph.add(gtsam.PriorFactorPose2(k, feed_pose, prior_noise))
        initial.insert(k, feed_pose)
    for k, ((dx, dy, dyaw), sigmas) in enumerate(zip(steps, step_sigmas, strict=True)):
        graph.add(
            gtsam.BetweenFactorPose2(
                k, k + 1, gtsam.Pose2(dx, dy, dyaw), gtsam.noiseModel.Diagonal.Sigmas(sigmas)
            )
        )
    params = gtsam.LevenbergMarquardtParams()
    try:
        result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    except RuntimeError as error:
        raise OdometrySmoothingError(f"GTSAM could not smooth the odometry: {error}") from error
    poses = np.array([[p.x(), p.y(), p.theta()] for p in (result.atPose2(k) for k in range(len(feed)))])
    poses[:, 2] = np.unwrap(poses[:, 2])
    return poses


def _as_rows(array: np.ndarray, columns: int, name: str) -> np.ndarray:
    """``array`` as a finite float (T, columns) array, else a ValueError naming it."""
    rows = np.asarray(array, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != columns:
        raise ValueError(f"{name} must have shape (T, {columns}), got {rows.shape}")
    if not np.all(np.isfinite(rows)):
        raise ValueError(f"{name} must be finite")
    return rows


def _check_same_shape(a: np.ndarray, b: np.ndarray, name_a: str, name_b: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"{name_a} and {name_b} need the same shape, got {a.shape} and {b.shape}")


def _check_positive(value: float, name: str) -> None:
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _check_noise_config(noise: OdometryNoiseConfig, allow_zero: bool) -> None:
    """Reject a config the noise model or the smoother cannot use."""
    _check_positive(noise.rate_hz, "noise.rate_hz")
    for name in (
        "pose_position_std",
        "pose_yaw_std",
        "encoder_v_std",
        "encoder_omega_std",
        "encoder_scale_std",
    ):
        value = getattr(noise, name)
        if not np.isfinite(value) or value < 0.0:
            raise ValueError(f"noise.{name} must be a finite number >= 0, got {value!r}")
        # The smoother weighs the pose feed by its sigmas, so they must be positive there.
        if not allow_zero and name.startswith("pose") and value == 0.0:
            raise ValueError(f"noise.{name} must be > 0 to weigh the pose feed, got 0")
