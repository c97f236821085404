"""The open-space collection diagram and ``lflh collect``."""

import json

import numpy as np
import pytest

from lflh_drake.cli import main
from lflh_drake.datasets import load_plans
from lflh_drake.diagrams.open_space_collection import (
    CollectionSettings,
    build_open_space_collection,
    run_collection,
)
from lflh_drake.exploration import exploration_preset


def test_diagram_exports_state_and_scan():
    diagram, handles = build_open_space_collection(CollectionSettings(), np.zeros(2))
    assert diagram.GetOutputPort("state").size() == 5
    assert diagram.GetOutputPort("scan").size() == 720
    context = diagram.CreateDefaultContext()
    # Open space: every beam reads max range.
    np.testing.assert_array_equal(diagram.GetOutputPort("scan").Eval(context), 30.0)
    assert handles.plant.GetOutputPort("state").size() == 5


@pytest.fixture(scope="module")
def short_run():
    return run_collection(CollectionSettings(max_speed=2.0, minutes=0.25, seed=11, stride=50))


def test_short_collection_has_the_documented_schema(short_run):
    dataset = short_run
    samples = 15 * 50 + 1
    assert dataset.plans.shape == ((samples - 125) // 50 + 1, 125, 5)
    assert dataset.truth_plans.shape == dataset.plans.shape
    assert dataset.trajectory.shape == dataset.truth_trajectory.shape == (samples, 5)
    np.testing.assert_allclose(dataset.plans[:, 0, :3], 0.0, atol=1e-12)
    np.testing.assert_allclose(dataset.start_times, np.arange(len(dataset)) * 50 * 0.02)
    assert dataset.dt == 0.02 and dataset.max_speed == 2.0 and dataset.seed == 11
    config = exploration_preset(2.0)
    assert np.abs(dataset.truth_plans[..., 3]).max() <= config.max_linear_velocity + 1e-6
    assert np.abs(dataset.truth_plans[..., 4]).max() <= config.max_angular_velocity + 1e-6


def test_plans_are_cut_from_odometry_close_to_the_truth(short_run):
    # The plans come from the smoothed odometry, not the truth, yet stay close to it.
    error = np.abs(short_run.plans[..., :2] - short_run.truth_plans[..., :2])
    assert 0.0 < error.max() < 0.3
    speed_error = np.sqrt(np.mean((short_run.plans[..., 3] - short_run.truth_plans[..., 3]) ** 2))
    assert speed_error < 0.05


def test_plan_velocities_are_consistent_with_plan_positions(short_run):
    # Arc length of each plan's positions equals the integral of its v (to 5 %).
    plans = short_run.plans
    arc = np.linalg.norm(np.diff(plans[..., :2], axis=1), axis=2).sum(axis=1)
    integral = np.abs(plans[:, :-1, 3]).sum(axis=1) * 0.02
    moving = integral > 0.5
    np.testing.assert_allclose(arc[moving], integral[moving], rtol=0.05)


def test_cli_collect_writes_files_and_same_seed_same_file(tmp_path, capsys):
    args = ["collect", "--max-speed", "1.0", "--minutes", "0.1", "--seed", "3", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--no-plot"]) == 0
    a = np.load(tmp_path / "a" / "plans.npz")
    b = np.load(tmp_path / "b" / "plans.npz")
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert {"plans", "dt", "max_speed", "seed", "settings"} <= set(a.files)
    assert a["plans"].dtype == np.float64 and a["plans"].shape[1:] == (125, 5)
    settings = json.loads(str(a["settings"]))
    assert settings["max_speed"] == 1.0 and settings["seed"] == 3
    assert (tmp_path / "a" / "plans.png").stat().st_size > 10_000
    assert not (tmp_path / "b" / "plans.png").exists()
    assert load_plans(tmp_path / "a" / "plans.npz").seed == 3
    assert "wrote" in capsys.readouterr().out


def test_cli_collect_other_seed_differs(tmp_path):
    base = ["collect", "--max-speed", "1.0", "--minutes", "0.1", "--quiet", "--no-plot"]
    main([*base, "--seed", "3", "--out", str(tmp_path / "a")])
    main([*base, "--seed", "4", "--out", str(tmp_path / "b")])
    a, b = (np.load(tmp_path / d / "plans.npz")["plans"] for d in "ab")
    assert np.abs(a - b).max() > 0.1


def test_cli_collect_record_writes_self_contained_html(tmp_path):
    args = ["collect", "--max-speed", "0.4", "--minutes", "0.05", "--quiet", "--no-plot"]
    assert main([*args, "--record", "--out", str(tmp_path)]) == 0
    html = (tmp_path / "collection.html").read_text()
    assert html.startswith("<") and "animation" in html.lower() and len(html) > 100_000


def test_cli_rejects_bad_options(capsys):
    assert main(["collect", "--max-speed", "1.0", "--minutes", "-1", "--out", "x"]) == 2
    assert "minutes" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["collect", "--max-speed", "3.0", "--out", "x"])


def test_smoothed_trajectory_beats_both_raw_sources_in_the_diagram(short_run):
    from lflh_drake.odometry import integrate_encoders, trajectory_errors, velocity_errors

    truth = short_run.truth_trajectory
    feed = trajectory_errors(short_run.odometry_pose, truth[:, :3])
    encoders = trajectory_errors(
        integrate_encoders(short_run.odometry_velocity, 0.02, truth[0, :3]), truth[:, :3]
    )
    smoothed = trajectory_errors(short_run.trajectory[:, :3], truth[:, :3])
    for key in ("position_rmse", "yaw_rmse"):
        assert smoothed[key] < 0.5 * min(feed[key], encoders[key]), key
    raw_speed = velocity_errors(short_run.odometry_velocity, truth[:, 3:])
    smoothed_speed = velocity_errors(short_run.trajectory[:, 3:], truth[:, 3:])
    assert smoothed_speed["v_rmse"] < raw_speed["v_rmse"]
    assert smoothed_speed["omega_rmse"] < raw_speed["omega_rmse"]


def test_multibody_collection_records_what_the_multibody_jackal_does(short_run, tmp_path):
    # The policy is open loop, so both robots get the same commands (same seed); the
    # multibody one lags them (ramps, motors) and slips, so its truth differs but follows.
    argv = ["collect", "--max-speed", "2.0", "--minutes", "0.25", "--seed", "11"]
    argv += ["--stride", "50", "--plant", "multibody", "--no-plot", "--quiet"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    multibody = load_plans(tmp_path / "plans.npz")
    assert multibody.settings["plant"] == "multibody" and "multibody" in multibody.settings
    assert short_run.settings["plant"] == "kinematic" and "multibody" not in short_run.settings
    speed_gap = np.abs(multibody.truth_trajectory[:, 3] - short_run.truth_trajectory[:, 3])
    assert 0.02 < speed_gap.max() < 0.3
    assert np.abs(multibody.truth_trajectory[:, 3]).max() <= 2.0 + 0.05
    # plans are still the smoothed odometry of that robot, close to its truth
    assert np.abs(multibody.plans[..., :2] - multibody.truth_plans[..., :2]).max() < 0.3
    with pytest.raises(ValueError, match="plant"):
        CollectionSettings(plant="wheeled")
