"""Odometry noise model, dead reckoning and the GTSAM smoother against a known truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lflh_drake import odometry
from lflh_drake.odometry import (
    OdometryMeasurements,
    OdometrySmoothingError,
    apply_odometry_noise,
    corrupt_odometry,
    integrate_encoders,
    smooth_odometry,
    trajectory_errors,
    velocity_errors,
)
from lflh_drake.robots import OdometryNoiseConfig

NOISE = OdometryNoiseConfig()
NO_NOISE = OdometryNoiseConfig(
    pose_position_std=0.0,
    pose_yaw_std=0.0,
    encoder_v_std=0.0,
    encoder_omega_std=0.0,
    encoder_scale_std=0.0,
)
DT = 1.0 / NOISE.rate_hz


def random_drive(duration_s: float, seed: int, knot_spacing_s: float = 0.5) -> np.ndarray:
    """(T, 5) truth rows (x, y, yaw, v, omega) of a smooth random unicycle drive at 50 Hz.

    v in [0, 2] m/s and omega in [-3, 3] rad/s are drawn every ``knot_spacing_s`` and blended
    with a raised cosine (peak accelerations ~6 m/s^2 and ~19 rad/s^2, inside the
    Jackal's limits). The pose is integrated with 1 ms midpoint steps, far finer than the
    20 ms samples, so it does not share the smoother's step model.
    """
    rng = np.random.default_rng(seed)
    knot_count = int(np.ceil(duration_s / knot_spacing_s)) + 2
    v_knots = rng.uniform(0.0, 2.0, knot_count)
    omega_knots = rng.uniform(-3.0, 3.0, knot_count)

    def velocity_at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        knot = np.floor(t / knot_spacing_s).astype(int)
        blend = 0.5 - 0.5 * np.cos(np.pi * (t / knot_spacing_s - knot))
        v = v_knots[knot] + (v_knots[knot + 1] - v_knots[knot]) * blend
        omega = omega_knots[knot] + (omega_knots[knot + 1] - omega_knots[knot]) * blend
        return v, omega

    substeps = 20
    sample_count = int(round(duration_s / DT))
    h = DT / substeps
    v, omega = velocity_at((np.arange(sample_count * substeps) + 0.5) * h)
    yaw = 0.3 + np.concatenate([[0.0], np.cumsum(omega * h)])
    mid_yaw = 0.5 * (yaw[:-1] + yaw[1:])
    x = 1.0 + np.concatenate([[0.0], np.cumsum(v * np.cos(mid_yaw) * h)])
    y = -2.0 + np.concatenate([[0.0], np.cumsum(v * np.sin(mid_yaw) * h)])
    samples = np.arange(sample_count) * substeps
    v_samples, omega_samples = velocity_at(np.arange(sample_count) * DT)
    return np.column_stack([x[samples], y[samples], yaw[samples], v_samples, omega_samples])


@pytest.fixture(scope="module")
def drive() -> np.ndarray:
    truth = random_drive(60.0, seed=3)
    # The drive must wind past +-pi so that yaw wrapping is exercised.
    assert np.ptp(truth[:, 2]) > 2.0 * np.pi
    return truth


@pytest.fixture(scope="module")
def noisy_run(drive: np.ndarray):
    rng = np.random.default_rng(1003)
    unit_scale_noise = rng.standard_normal(2)
    pose, velocity = apply_odometry_noise(
        drive, rng.standard_normal(drive.shape), unit_scale_noise, NOISE
    )
    measurements = OdometryMeasurements(pose=pose, velocity=velocity, dt=DT)
    true_scale_errors = unit_scale_noise * NOISE.encoder_scale_std
    return measurements, smooth_odometry(measurements, NOISE), true_scale_errors


def test_smoother_beats_pose_feed_and_encoders(drive, noisy_run):
    measurements, smoothed, _ = noisy_run
    truth_poses, truth_velocities = drive[:, :3], drive[:, 3:]
    dead_reckoned = integrate_encoders(measurements.velocity, DT, measurements.pose[0])
    feed = trajectory_errors(measurements.pose, truth_poses)
    encoders = trajectory_errors(dead_reckoned, truth_poses)
    fused = trajectory_errors(smoothed.poses, truth_poses)
    raw_velocity = velocity_errors(measurements.velocity, truth_velocities)
    fused_velocity = velocity_errors(smoothed.velocities, truth_velocities)
    print(
        f"\nposition RMSE m: feed {feed['position_rmse']:.4f}  encoders "
        f"{encoders['position_rmse']:.4f}  smoothed {fused['position_rmse']:.4f}"
        f"\nyaw RMSE rad:    feed {feed['yaw_rmse']:.4f}  encoders {encoders['yaw_rmse']:.4f}"
        f"  smoothed {fused['yaw_rmse']:.4f}"
        f"\nv RMSE m/s:      encoders {raw_velocity['v_rmse']:.4f}  smoothed "
        f"{fused_velocity['v_rmse']:.4f}"
        f"\nomega RMSE rad/s: encoders {raw_velocity['omega_rmse']:.4f}  smoothed "
        f"{fused_velocity['omega_rmse']:.4f}"
    )
    # Margins: over 10 seeds the worst ratios were 0.10 / 0.025 (position against feed /
    # encoders), 0.15 / 0.13 (yaw) and 0.41 / 0.51 (v / omega against raw encoders).
    for source in (feed, encoders):
        assert fused["position_rmse"] < 0.25 * source["position_rmse"]
        assert fused["yaw_rmse"] < 0.25 * source["yaw_rmse"]
    assert fused_velocity["v_rmse"] < 0.7 * raw_velocity["v_rmse"]
    assert fused_velocity["omega_rmse"] < 0.7 * raw_velocity["omega_rmse"]


def test_smoother_estimates_encoder_scale_errors(noisy_run):
    _, smoothed, true_scale_errors = noisy_run
    print(f"\nscale errors: true {true_scale_errors}  estimated {smoothed.encoder_scale_errors}")
    # The prior std is 0.02; over 10 seeds the estimate was never off by more than 0.006.
    np.testing.assert_allclose(smoothed.encoder_scale_errors, true_scale_errors, atol=0.01)


def test_smoothed_yaw_is_continuous(noisy_run):
    measurements, smoothed, _ = noisy_run
    assert np.abs(np.diff(measurements.pose[:, 2])).max() > np.pi  # the feed wraps
    assert np.abs(np.diff(smoothed.poses[:, 2])).max() < 0.1
    assert -np.pi <= smoothed.poses[0, 2] < np.pi


def test_noise_free_measurements_give_back_the_truth(drive):
    measurements = corrupt_odometry(drive, NO_NOISE, np.random.default_rng(0))
    np.testing.assert_array_equal(measurements.velocity, drive[:, 3:])

    smoothed = smooth_odometry(measurements, NOISE)
    # Unwrapped yaw is compared without wrapping: it must follow the truth's windings.
    np.testing.assert_allclose(smoothed.poses, drive[:, :3], rtol=0.0, atol=5e-4)
    np.testing.assert_allclose(smoothed.encoder_scale_errors, 0.0, atol=1e-4)
    # Smoothing against the configured white noise may only bend the truth a little.
    errors = velocity_errors(smoothed.velocities, drive[:, 3:])
    assert errors["v_rmse"] < 0.3 * NOISE.encoder_v_std
    assert errors["omega_rmse"] < 0.3 * NOISE.encoder_omega_std

    exact_encoders = dataclasses.replace(NOISE, encoder_v_std=0.0, encoder_omega_std=0.0)
    smoothed = smooth_odometry(measurements, exact_encoders)
    np.testing.assert_allclose(smoothed.velocities, drive[:, 3:], rtol=0.0, atol=1e-4)


def test_integrate_encoders_follows_a_circle():
    v, omega, yaw_0 = 1.2, 0.8, 0.3
    t = np.arange(400) * DT
    velocity = np.tile([v, omega], (len(t), 1))
    poses = integrate_encoders(velocity, DT, np.array([1.0, -2.0, yaw_0]))
    radius = v / omega
    expected = np.column_stack(
        [
            1.0 + radius * (np.sin(yaw_0 + omega * t) - np.sin(yaw_0)),
            -2.0 - radius * (np.cos(yaw_0 + omega * t) - np.cos(yaw_0)),
            yaw_0 + omega * t,  # unwrapped: 8 s at 0.8 rad/s passes pi
        ]
    )
    np.testing.assert_allclose(poses, expected, rtol=0.0, atol=1e-10)


def test_integrate_encoders_drives_straight_without_turning():
    poses = integrate_encoders(np.tile([1.5, 0.0], (51, 1)), DT, np.array([0.0, 0.0, np.pi / 2]))
    np.testing.assert_allclose(poses[-1], [0.0, 1.5, np.pi / 2], atol=1e-12)


def test_apply_odometry_noise_formula():
    truth = np.array([[1.0, 2.0, 3.13, 1.5, -2.0], [0.0, 0.0, -3.13, 0.0, 0.0]])
    pose, velocity = apply_odometry_noise(truth, np.ones((2, 5)), np.array([1.0, -2.0]), NOISE)
    yaw = np.array([3.13, -3.13]) + NOISE.pose_yaw_std
    np.testing.assert_allclose(pose[:, :2], truth[:, :2] + NOISE.pose_position_std)
    np.testing.assert_allclose(pose[:, 2], (yaw + np.pi) % (2 * np.pi) - np.pi)
    assert pose[0, 2] < -np.pi + 0.1  # 3.13 + 1 deg wrapped to just above -pi
    scale = 1.0 + np.array([1.0, -2.0]) * NOISE.encoder_scale_std
    white = np.array([NOISE.encoder_v_std, NOISE.encoder_omega_std])
    np.testing.assert_allclose(velocity, truth[:, 3:] * scale + white)


def test_corrupt_odometry_noise_has_the_configured_spread(drive):
    measurements = corrupt_odometry(drive, NOISE, np.random.default_rng(7))
    assert measurements.dt == pytest.approx(DT)
    position_noise = measurements.pose[:, :2] - drive[:, :2]
    yaw_noise = odometry.wrap_angle(measurements.pose[:, 2] - drive[:, 2])
    np.testing.assert_allclose(position_noise.std(axis=0), NOISE.pose_position_std, rtol=0.1)
    assert yaw_noise.std() == pytest.approx(NOISE.pose_yaw_std, rel=0.1)
    # Regressing the readings on the truth separates the per-run scale from the white noise.
    for channel, white_std in ((3, NOISE.encoder_v_std), (4, NOISE.encoder_omega_std)):
        true, read = drive[:, channel], measurements.velocity[:, channel - 3]
        gain = true @ read / (true @ true)
        assert abs(gain - 1.0) < 4.0 * NOISE.encoder_scale_std
        assert (read - gain * true).std() == pytest.approx(white_std, rel=0.1)


def test_trajectory_errors_are_wrap_aware():
    truth = np.array([[0.0, 0.0, 3.1], [1.0, 1.0, -3.1]])
    estimate = truth + np.array([[3.0, 4.0, 0.1], [0.0, 0.0, -0.1]])
    estimate[0, 2] -= 2.0 * np.pi
    errors = trajectory_errors(estimate, truth)
    assert errors["position_rmse"] == pytest.approx(np.sqrt(25.0 / 2.0))
    assert errors["yaw_rmse"] == pytest.approx(0.1)


def test_velocity_errors_per_channel():
    errors = velocity_errors(np.array([[1.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 0.5], [0.0, 0.5]]))
    assert errors == pytest.approx({"v_rmse": 1.0, "omega_rmse": 0.5})


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: OdometryMeasurements(np.zeros((5, 2)), np.zeros((5, 2)), DT), r"pose.*\(T, 3\)"),
        (lambda: OdometryMeasurements(np.zeros((5, 3)), np.zeros(5), DT), r"velocity.*\(T, 2\)"),
        (lambda: OdometryMeasurements(np.zeros((5, 3)), np.zeros((4, 2)), DT), "same number"),
        (lambda: OdometryMeasurements(np.zeros((1, 3)), np.zeros((1, 2)), DT), "at least 2"),
        (lambda: OdometryMeasurements(np.zeros((5, 3)), np.zeros((5, 2)), 0.0), "dt"),
        (
            lambda: OdometryMeasurements(np.full((5, 3), np.nan), np.zeros((5, 2)), DT),
            "pose must be finite",
        ),
        (lambda: integrate_encoders(np.zeros((5, 3)), DT, np.zeros(3)), r"velocity.*\(T, 2\)"),
        (lambda: integrate_encoders(np.zeros((5, 2)), DT, np.zeros(2)), r"initial_pose.*\(3,\)"),
        (lambda: corrupt_odometry(np.zeros((5, 4)), NOISE, np.random.default_rng()), "truth"),
        (
            lambda: apply_odometry_noise(np.zeros((5, 5)), np.zeros((4, 5)), np.zeros(2), NOISE),
            "unit_noise",
        ),
        (
            lambda: apply_odometry_noise(np.zeros((5, 5)), np.zeros((5, 5)), np.zeros(3), NOISE),
            r"unit_scale_noise.*\(2,\)",
        ),
        (
            lambda: apply_odometry_noise(
                np.zeros((5, 5)),
                np.zeros((5, 5)),
                np.zeros(2),
                dataclasses.replace(NOISE, encoder_v_std=-1.0),
            ),
            "encoder_v_std",
        ),
        (lambda: trajectory_errors(np.zeros((5, 3)), np.zeros((4, 3))), "same shape"),
        (lambda: velocity_errors(np.zeros((5, 3)), np.zeros((5, 3))), r"\(T, 2\)"),
    ],
)
def test_bad_input_raises_value_error(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_smoother_needs_positive_pose_feed_sigmas(noisy_run):
    measurements, _, _ = noisy_run
    with pytest.raises(ValueError, match="pose_position_std"):
        smooth_odometry(measurements, dataclasses.replace(NOISE, pose_position_std=0.0))


class _FailingOptimizer:
    def __init__(self, *args, **kwargs) -> None:
        pass

    def optimize(self):
        raise RuntimeError("Indeterminant linear system detected")


class _NonFiniteOptimizer(_FailingOptimizer):
    def optimize(self):
        return None

    def error(self) -> float:
        return float("nan")


@pytest.mark.parametrize("optimizer", [_FailingOptimizer, _NonFiniteOptimizer])
def test_optimiser_failures_become_smoothing_errors(monkeypatch, optimizer):
    monkeypatch.setattr(odometry.gtsam, "LevenbergMarquardtOptimizer", optimizer)
    measurements = corrupt_odometry(random_drive(2.0, seed=0), NOISE, np.random.default_rng(0))
    with pytest.raises(OdometrySmoothingError, match="Levenberg-Marquardt"):
        smooth_odometry(measurements, NOISE)
