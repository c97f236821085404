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
# factor as a hard constraint. Floors of 1e-5 to 3e-4 gave the same accuracy.
_STEP_MODEL_STD = 1e-4
# Window over which pose-feed and encoder displacements are compared to estimate the
# encoder scale errors (see smooth_odometry for the windows measured).
_SCALE_WINDOW_S = 0.5
# Largest half-width of the velocity smoother; the risk estimate picks at most this.
_MAX_VELOCITY_HALF_WIDTH_S = 0.5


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


def integrate_encoders(velocity: np.ndarray, dt: float, initial_pose: np.ndarray) -> np.ndarray:
    """Dead-reckon body velocities from ``initial_pose``.

    Between samples k and k+1 the robot is taken to follow a constant twist, the mean of a
    cubic through the four nearest velocity samples, integrated exactly: a circular arc, or
    a straight line when omega is zero. Constant velocities are therefore integrated
    exactly.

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

    Steps:

    1. Estimate the per-run encoder scale errors by regressing pose-feed displacements over
       0.5 s windows on dead-reckoned ones (yaw first, then translation), with the config's
       ``encoder_scale_std`` as a Gaussian prior; divide them out of the encoder readings.
    2. Build a NonlinearFactorGraph over one Pose2 per sample: a PriorFactorPose2 from every
       pose-feed sample (the config's sigmas) and a BetweenFactorPose2 per step from the
       corrected encoders (see ``_step_sigmas``); start from the raw pose feed and run
       LevenbergMarquardtOptimizer on the whole run at once.
    3. Velocities: the corrected encoders, smoothed per channel by a centred local
       quadratic fit whose half-width (0 to 0.5 s) minimises Stein's unbiased risk estimate
       under the config's encoder white noise, so it adapts to how sharply the robot moves.

    Measured with the default config on 60 s, 50 Hz random drives (6 seeds, mean RMSE; a
    "smooth" drive blends random (v, omega) knots every 1 s, a "sharp" one every 0.25 s):

    ========================== ================ ================ ===================
    source                     position (m)     yaw (rad)        v, omega (/s)
    ========================== ================ ================ ===================
    pose feed                  0.042            0.017            --
    dead-reckoned encoders     0.7 - 4.9        0.02 - 0.5       0.027, 0.050
    smoother, no scale term    0.011 / 0.009    0.008 / 0.007    --
    ... prior scale std        0.007 / 0.006    0.005 / 0.005    --
    ... estimated scale (used) 0.0034 / 0.0034  0.0021 / 0.0023  --
    scale-corrected encoders   --               --               0.020, 0.030
    velocities returned        --               --               0.007, 0.010 smooth
                                                                 0.011, 0.019 sharp
    ========================== ================ ================ ===================

    (``a / b`` = smooth / sharp drive.) Scale windows of 0.25 / 0.5 / 1 / 2 / 4 s gave a
    position RMSE of 3.9 / 3.6 / 3.6 / 4.2 / 5.2 mm (4 seeds, smooth). A fixed centred
    difference of neighbouring smoothed poses was best at +-3 samples on the smooth drive
    (0.008, 0.012) but worse than the raw encoders on the sharp one (0.028, 0.083), hence
    the risk-chosen width. 10 min (30 000 poses) take 1.2-1.8 s in one batch (LM
    converges in a few iterations on this chain), so there is no windowing.

    Args:
        measurements: the recorded odometry.
        noise: the noise magnitudes the smoother weighs the sources by; the pose-feed stds
            must be positive.

    Raises:
        ValueError: for a config the smoother cannot weigh with.
        OdometrySmoothingError: when GTSAM fails or returns a non-finite estimate.
    """
    _check_noise_config(noise, allow_zero=False)
    scale_errors, scale_error_stds = _estimate_scale_errors(measurements, noise)
    corrected = measurements.velocity / (1.0 + scale_errors)
    dt = measurements.dt
    poses = _optimise_pose_graph(
        measurements.pose,
        _encoder_steps(corrected, dt),
        _step_sigmas(corrected, dt, noise, scale_error_stds),
        noise,
    )
    white_stds = np.array([noise.encoder_v_std, noise.encoder_omega_std]) / (1.0 + scale_errors)
    max_half_width = int(round(_MAX_VELOCITY_HALF_WIDTH_S / dt))
    velocities = np.column_stack(
        [
            _smooth_white_noise(corrected[:, channel], white_stds[channel], max_half_width)
            for channel in range(2)
        ]
    )
    return SmoothedTrajectory(poses=poses, velocities=velocities, encoder_scale_errors=scale_errors)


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

    The mean velocity over each interval comes from the cubic through the four nearest
    samples, ``(-u[k-1] + 13 u[k] + 13 u[k+1] - u[k+2]) / 24`` (the trapezoid at the two
    end intervals): with noise-free encoders it cut the 60 s dead-reckoned yaw error from
    3.6e-4 to 1.2e-4 rad on a sharp drive. The step is the exponential map of that twist:
    for ``phi = omega dt`` the arc gives ``dx = v dt sin(phi) / phi`` and
    ``dy = v dt (1 - cos(phi)) / phi``, written with ``np.sinc`` so that a straight step
    (phi = 0) needs no special case.
    """
    mean_velocity = 0.5 * (velocity[:-1] + velocity[1:])
    if len(velocity) >= 4:
        mean_velocity[1:-1] = (
            -velocity[:-3] + 13.0 * velocity[1:-2] + 13.0 * velocity[2:-1] - velocity[3:]
        ) / 24.0
    distance = mean_velocity[:, 0] * dt
    phi = mean_velocity[:, 1] * dt
    half_sinc = np.sinc(phi / (2.0 * np.pi))  # sin(phi/2) / (phi/2)
    dx = distance * np.sinc(phi / np.pi)
    dy = distance * 0.5 * phi * half_sinc**2  # (1 - cos phi) / phi = (phi/2) sinc(phi/2)^2
    return np.column_stack([dx, dy, phi])


def _estimate_scale_errors(
    measurements: OdometryMeasurements, noise: OdometryNoiseConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Per-run encoder scale errors ``(s_v, s_w)`` and their posterior stds.

    Over consecutive windows the true motion is the encoders' divided by ``1 + s``: the
    heading change exactly, and the translation too once the heading is corrected (a
    unicycle path's translation is linear in v for a fixed omega profile). So each gain
    ``g = 1 / (1 + s)`` is a linear regression of pose-feed displacements on dead-reckoned
    ones, with the pose-feed noise of both window ends (plus the encoder white noise over
    a window) as residual variance and ``N(1, encoder_scale_std^2)`` as prior.
    """
    feed, velocity, dt = measurements.pose, measurements.velocity, measurements.dt
    window = max(1, int(round(_SCALE_WINDOW_S / dt)))
    window_ends = np.arange(0, len(feed), window)
    prior_variance = noise.encoder_scale_std**2

    dead_reckoned = integrate_encoders(velocity, dt, feed[0])
    encoder_turns = np.diff(dead_reckoned[window_ends, 2])
    feed_turns = np.diff(np.unwrap(feed[:, 2])[window_ends])
    turn_variance = 2.0 * noise.pose_yaw_std**2 + window * (noise.encoder_omega_std * dt) ** 2
    omega_gain, omega_gain_variance = _gain_posterior(
        encoder_turns, feed_turns, turn_variance, prior_variance
    )

    dead_reckoned = integrate_encoders(velocity * np.array([1.0, omega_gain]), dt, feed[0])
    encoder_moves = _window_translations(dead_reckoned, window_ends)
    feed_moves = _window_translations(feed, window_ends)
    # The feed's yaw noise rotates its displacement, adding noise across it.
    move_variance = (
        2.0 * noise.pose_position_std**2
        + window * (noise.encoder_v_std * dt) ** 2
        + noise.pose_yaw_std**2 * np.sum(encoder_moves**2, axis=1, keepdims=True)
    )
    v_gain, v_gain_variance = _gain_posterior(
        encoder_moves, feed_moves, move_variance, prior_variance
    )

    gains = np.array([v_gain, omega_gain])
    # s = 1/g - 1 has ds/dg = -1/g^2, close to -1 for g near 1.
    stds = np.sqrt([v_gain_variance, omega_gain_variance]) / gains**2
    return 1.0 / gains - 1.0, stds


def _gain_posterior(
    regressor: np.ndarray,
    observed: np.ndarray,
    residual_variance: float | np.ndarray,
    prior_variance: float,
) -> tuple[float, float]:
    """Mean and variance of g in ``observed = g * regressor + noise``, prior g ~ N(1, var).

    A zero prior variance (scale errors ruled out) pins g to 1.
    """
    if prior_variance == 0.0:
        return 1.0, 0.0
    information = np.sum(regressor**2 / residual_variance) + 1.0 / prior_variance
    mean = (np.sum(regressor * observed / residual_variance) + 1.0 / prior_variance) / information
    return float(mean), float(1.0 / information)


def _window_translations(poses: np.ndarray, window_ends: np.ndarray) -> np.ndarray:
    """Translation from each window start to the next, in the body frame at its start."""
    step = poses[window_ends[1:], :2] - poses[window_ends[:-1], :2]
    cos_yaw, sin_yaw = np.cos(poses[window_ends[:-1], 2]), np.sin(poses[window_ends[:-1], 2])
    return np.column_stack(
        [cos_yaw * step[:, 0] + sin_yaw * step[:, 1], -sin_yaw * step[:, 0] + cos_yaw * step[:, 1]]
    )


def _step_sigmas(
    velocity: np.ndarray, dt: float, noise: OdometryNoiseConfig, scale_error_stds: np.ndarray
) -> np.ndarray:
    """(T-1, 3) sigmas of the encoder steps ``(dx, dy, dyaw)``.

    White noise: ``encoder_std * dt`` per step. The steps share samples, but their sum over
    n steps weighs each sample about once, so this gives the right variance over a horizon.
    Scale: the remaining uncertainty of the estimated scale error, ``std * |u| * dt``,
    treated as independent per step. It is really one bias, but after the estimate it is a
    few tenths of a percent and the priors correct what it leaves; subtracting the estimate
    halved the position and yaw errors against using the prior ``encoder_scale_std`` here
    (see ``smooth_odometry``). Across the robot a unicycle does not move: its sigma is the
    model floor alone.
    """
    mean_velocity = np.abs(0.5 * (velocity[:-1] + velocity[1:]))
    white = np.array([noise.encoder_v_std, noise.encoder_omega_std]) * dt
    scale = scale_error_stds * mean_velocity * dt
    along_and_turn = np.sqrt(white**2 + scale**2 + _STEP_MODEL_STD**2)
    lateral = np.full(len(mean_velocity), _STEP_MODEL_STD)
    return np.column_stack([along_and_turn[:, 0], lateral, along_and_turn[:, 1]])


def _optimise_pose_graph(
    feed: np.ndarray, steps: np.ndarray, step_sigmas: np.ndarray, noise: OdometryNoiseConfig
) -> np.ndarray:
    """Levenberg-Marquardt over a Pose2 chain: a prior per feed pose, a between per step.

    Returns (T, 3) poses with yaw unwrapped from sample 0's yaw in [-pi, pi).
    """
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(
        np.array([noise.pose_position_std, noise.pose_position_std, noise.pose_yaw_std])
    )
    for key, (x, y, yaw) in enumerate(feed):
        feed_pose = gtsam.Pose2(x, y, yaw)
        graph.add(gtsam.PriorFactorPose2(key, feed_pose, prior_noise))
        initial.insert(key, feed_pose)
    for key, ((dx, dy, dyaw), sigmas) in enumerate(zip(steps, step_sigmas, strict=True)):
        step_noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        graph.add(gtsam.BetweenFactorPose2(key, key + 1, gtsam.Pose2(dx, dy, dyaw), step_noise))

    try:
        optimizer = gtsam.LevenbergMarquardtOptimizer(
            graph, initial, gtsam.LevenbergMarquardtParams()
        )
        result = optimizer.optimize()
    except RuntimeError as error:
        raise OdometrySmoothingError(
            f"GTSAM's Levenberg-Marquardt failed on the {len(feed)}-pose odometry graph: {error}"
        ) from error
    # GTSAM returns a non-finite graph silently (error nan, initial values unchanged).
    if not np.isfinite(optimizer.error()):
        raise OdometrySmoothingError(
            f"GTSAM's Levenberg-Marquardt ended with a non-finite error ({optimizer.error()}) "
            f"on the {len(feed)}-pose odometry graph"
        )
    poses = np.array([_pose2_row(result.atPose2(key)) for key in range(len(feed))])
    poses[:, 2] = np.unwrap(wrap_angle(poses[:, 2]))
    return poses


def _pose2_row(pose: gtsam.Pose2) -> tuple[float, float, float]:
    return pose.x(), pose.y(), pose.theta()


def _smooth_white_noise(signal: np.ndarray, noise_std: float, max_half_width: int) -> np.ndarray:
    """Centred local quadratic fit of ``signal``, its half-width chosen by Stein's risk.

    For a linear smoother ``S`` of samples with white noise ``sigma``, Stein's unbiased
    risk estimate of the squared error is ``|S y - y|^2 + 2 sigma^2 trace(S) - T sigma^2``;
    the half-width minimising it is used (keeping the samples, ``S = I``, is the baseline).
    With no noise nothing is smoothed.
    """
    if noise_std == 0.0:
        return signal.copy()
    best_risk, best_fit = 2.0 * noise_std**2 * len(signal), signal.copy()
    # A quadratic through 3 samples reproduces them, so the first real smoothing is +-2.
    for half_width in range(2, min(max_half_width, (len(signal) - 1) // 2) + 1):
        fit, trace = _local_quadratic_fit(signal, half_width)
        risk = np.sum((fit - signal) ** 2) + 2.0 * noise_std**2 * trace
        if risk < best_risk:
            best_risk, best_fit = risk, fit
    return best_fit


def _local_quadratic_fit(signal: np.ndarray, half_width: int) -> tuple[np.ndarray, float]:
    """Each sample replaced by a quadratic least-squares fit over +-half_width samples.

    Returns the fit and the trace of the smoother matrix. Windows are clipped at the ends
    (the fit is then evaluated off-centre). Needs ``len(signal) >= 2 * half_width + 1``.
    """
    length = len(signal)
    kernel = _quadratic_fit_weights(np.arange(-half_width, half_width + 1))
    fit = np.convolve(signal, kernel[::-1], mode="same")
    trace = kernel[half_width] * (length - 2 * half_width)
    for k in [*range(half_width), *range(length - half_width, length)]:
        first, last = max(0, k - half_width), min(length - 1, k + half_width)
        weights = _quadratic_fit_weights(np.arange(first, last + 1) - k)
        fit[k] = weights @ signal[first : last + 1]
        trace += weights[k - first]
    return fit, float(trace)


def _quadratic_fit_weights(offsets: np.ndarray) -> np.ndarray:
    """Weights giving a least-squares quadratic's value at offset 0 from samples at offsets."""
    vandermonde = np.vander(offsets.astype(float), 3, increasing=True)
    return np.linalg.pinv(vandermonde)[0]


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
