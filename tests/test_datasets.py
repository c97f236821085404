"""Cutting trajectories into plans, and the plans.npz schema and its validation."""

import numpy as np
import pytest

from lflh_drake.datasets import (
    PlanDataset,
    PlanFileError,
    cut_plans,
    load_plans,
    save_plans,
    to_first_pose_frame,
)


def _circle_trajectory(samples=400, dt=0.02, v=1.0, omega=0.8, yaw0=2.5):
    t = np.arange(samples) * dt
    yaw = yaw0 + omega * t
    radius = v / omega
    x = 3.0 + radius * (np.sin(yaw) - np.sin(yaw0))
    y = -1.0 - radius * (np.cos(yaw) - np.cos(yaw0))
    wrapped = np.angle(np.exp(1j * yaw))
    return np.stack([x, y, wrapped, np.full_like(t, v), np.full_like(t, omega)], axis=1)


def test_first_pose_frame_by_hand():
    # Robot at (1, 2) facing +y; a point 1 m further along +y is 1 m straight ahead.
    window = np.array([[1.0, 2.0, np.pi / 2, 0.5, 0.1], [1.0, 3.0, np.pi / 2 + 0.2, 0.5, 0.1]])
    plan = to_first_pose_frame(window)
    np.testing.assert_allclose(plan[0, :3], 0.0, atol=1e-12)
    np.testing.assert_allclose(plan[1, :3], [1.0, 0.0, 0.2], atol=1e-12)
    np.testing.assert_array_equal(plan[:, 3:], window[:, 3:])


def test_cut_plans_start_at_origin_overlap_and_stay_continuous():
    trajectory = _circle_trajectory()
    plans, starts = cut_plans(trajectory, plan_length=125, stride=25)
    assert plans.shape == (len(starts), 125, 5)
    np.testing.assert_array_equal(starts, np.arange(0, 400 - 125 + 1, 25))
    np.testing.assert_allclose(plans[:, 0, :3], 0.0, atol=1e-12)
    # Every window of a circle at constant speed looks the same in its own frame, with
    # yaw continuous even where the world-frame yaw wraps at +-pi.
    np.testing.assert_allclose(plans, np.broadcast_to(plans[0], plans.shape), atol=1e-9)
    np.testing.assert_allclose(plans[0, -1, 2], 0.8 * 124 * 0.02, rtol=1e-9)


def _dataset(plans):
    return PlanDataset(plans=plans, dt=0.02, max_speed=1.0, seed=4, settings={"a": 1})


def test_save_load_round_trip(tmp_path):
    plans, _ = cut_plans(_circle_trajectory())
    save_plans(tmp_path / "plans.npz", _dataset(plans))
    loaded = load_plans(tmp_path / "plans.npz")
    np.testing.assert_array_equal(loaded.plans, plans)
    assert (loaded.dt, loaded.max_speed, loaded.seed, loaded.settings) == (0.02, 1.0, 4, {"a": 1})
    assert [p.name for p in tmp_path.iterdir()] == ["plans.npz"]  # no temporary left behind


@pytest.mark.parametrize(
    "corrupt, message",
    [
        (lambda p: p[:, :, :4], "shape"),
        (lambda p: np.where(np.arange(5) == 3, np.nan, p), "NaN"),
        (lambda p: p + np.array([1.0, 0.0, 0.0, 0.0, 0.0]), "first pose"),
        (lambda p: p * np.array([1000.0, 1000.0, 1.0, 1.0, 1.0]), "metres"),
        (lambda p: p * np.array([1.0, 1.0, 1.0, 100.0, 1.0]), "m/s"),
    ],
)
def test_bad_plans_are_clear_errors(tmp_path, corrupt, message):
    plans, _ = cut_plans(_circle_trajectory())
    np.savez(tmp_path / "bad.npz", plans=corrupt(plans), dt=0.02)
    with pytest.raises(PlanFileError, match=message) as info:
        load_plans(tmp_path / "bad.npz")
    assert "bad.npz" in str(info.value)


def test_missing_key_and_missing_file(tmp_path):
    np.savez(tmp_path / "nodt.npz", plans=np.zeros((2, 125, 5)))
    with pytest.raises(PlanFileError, match="'dt'"):
        load_plans(tmp_path / "nodt.npz")
    with pytest.raises(PlanFileError, match="no such"):
        load_plans(tmp_path / "absent.npz")
