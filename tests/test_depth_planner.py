"""The quadrotor's depth planner f_theta: preprocessing, local goal, pinned start, files,
and a tiny behaviour-cloning run."""

import csv
import json

import numpy as np
import pytest
import torch

from lflh_drake import bspline
from lflh_drake.models import MODELS_DIR_ENV, resolve_model, ship_model
from lflh_drake.planner.depth_planner import (
    DepthImageSizeError,
    DepthPlanner,
    DepthPlannerConfig,
    DepthPlannerFileError,
    depth_network_input,
    load_depth_planner,
    quadrotor_local_goal,
    save_depth_planner,
    spline_samples,
)
from lflh_drake.planner.depth_training import (
    DepthPlannerTrainingConfig,
    DepthTrainingSetError,
    _Batches,
    held_out_errors,
    load_depth_training_set,
    split_plans,
    train_depth_planner,
)
from lflh_drake.planner.model import PlannerNetwork, save_planner

# A small camera keeps the tiny training run quick: 64 x 48 -> 32 x 24 inputs.
SMALL = DepthPlannerConfig(camera_preset="64x48", channels=(4, 8, 8, 8), hidden=(32, 32))


def test_network_input_fills_non_returns_and_keeps_the_nearest_depth_per_block():
    config = DepthPlannerConfig()  # 160 x 120, pool 2, max depth 5 m
    depth = np.full((120, 160), 3.0, dtype=np.float32)
    depth[10, 21] = 1.25  # one near pixel in block (5, 10)
    depth[0:2, 0:2] = 0.0  # no return
    depth[2:4, 0:2] = 7.0  # beyond max_depth
    depth[4:6, 0:2] = np.nan
    image = depth_network_input(depth, config)
    assert image.shape == (1, 1, 60, 80) and image.dtype == torch.float32
    assert image[0, 0, 5, 10] == pytest.approx(1.25)
    assert image[0, 0, 0, 0] == pytest.approx(5.0)
    assert image[0, 0, 1, 0] == pytest.approx(5.0)
    assert image[0, 0, 2, 0] == pytest.approx(5.0)  # NaN reads as no return
    assert image[0, 0, 5, 11] == pytest.approx(3.0)
    batch = depth_network_input(np.stack([depth, depth]), config)
    assert batch.shape == (2, 1, 60, 80)


def test_crop_cuts_before_pooling():
    config = DepthPlannerConfig(crop=(0, 0, 20, 20), pool=2)  # 120 x 120 -> 60 x 60
    depth = np.full((120, 160), 4.0)
    depth[:, 20] = 1.0  # first kept column
    depth[:, 19] = 0.5  # cut
    image = depth_network_input(depth, config)
    assert image.shape == (1, 1, 60, 60) == (1, 1, *config.input_shape)
    assert torch.all(image[0, 0, :, 0] == 1.0) and image.min() == 1.0


def test_wrong_image_sizes_are_clear_errors():
    config = DepthPlannerConfig()
    with pytest.raises(DepthImageSizeError, match=r"H, W = 120, 160.*'160x120'"):
        depth_network_input(np.zeros((48, 64)), config)
    with pytest.raises(DepthImageSizeError, match="expected"):
        depth_network_input(np.zeros((2, 3, 120, 160)), config)
    planner = DepthPlanner(SMALL)
    state = torch.zeros(1, 3)
    with pytest.raises(DepthImageSizeError, match=r"\(B, 1, 24, 32\)"):
        planner(torch.zeros(1, 1, 60, 80), state, state, state)
    with pytest.raises(ValueError, match="crop"):
        DepthPlannerConfig(crop=(0, 0, 0, 1))  # 159 columns: not whole 2-pixel blocks


def test_local_goal_is_the_point_lookahead_along_the_path():
    straight = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    np.testing.assert_allclose(quadrotor_local_goal(straight, 5.0), [5.0, 0.0, 0.0])
    bent = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    np.testing.assert_allclose(quadrotor_local_goal(bent, 5.0), [3.0, 2.0, 0.0])
    short = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(quadrotor_local_goal(short, 5.0), [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        quadrotor_local_goal(np.zeros((4, 2)))


def test_output_spline_starts_at_the_body_with_its_velocity():
    torch.manual_seed(1)
    planner = DepthPlanner(SMALL)
    velocity = torch.tensor([[1.5, -0.3, 0.2], [0.0, 0.0, 0.0]])
    depth = torch.rand(2, 1, 24, 32) * 5.0
    control_points = planner(depth, torch.randn(2, 3), velocity, torch.randn(2, 3))
    assert control_points.shape == (2, SMALL.num_control_points, 3)
    start = np.array([0.0])
    dt = SMALL.knot_span
    positions = spline_samples(control_points, start, dt)[:, 0]
    velocities = spline_samples(control_points, start, dt, derivative=1)[:, 0]
    torch.testing.assert_close(positions, torch.zeros(2, 3), atol=1e-6, rtol=0)
    torch.testing.assert_close(velocities, velocity, atol=1e-5, rtol=0)
    # The spline covers the whole 2.495 s plan.
    assert SMALL.duration == pytest.approx(bspline.duration(13, dt)) == pytest.approx(2.495)


def test_files_round_trip_and_other_files_are_clear_errors(tmp_path):
    torch.manual_seed(2)
    planner = DepthPlanner(SMALL)
    path = tmp_path / "planner.pt"
    save_depth_planner(path, planner, {"note": "test"})
    loaded, provenance = load_depth_planner(path, expected=SMALL)
    assert provenance == {"note": "test"} and loaded.config == SMALL
    inputs = (torch.rand(1, 1, 24, 32), torch.randn(1, 3), torch.randn(1, 3), torch.randn(1, 3))
    torch.testing.assert_close(loaded(*inputs), planner.eval()(*inputs))
    with pytest.raises(DepthPlannerFileError, match=r"camera_preset='64x48' \(expected '160x120'"):
        load_depth_planner(path, expected=DepthPlannerConfig())
    jackal = tmp_path / "jackal.pt"
    save_planner(jackal, PlannerNetwork(), {})
    with pytest.raises(DepthPlannerFileError, match="not an lflh depth planner"):
        load_depth_planner(jackal)


def _write_training_set(path, plans=12, sets=4, seed=0):
    """A training set in the schema of lflh uav synthesize: straight plans at random
    velocities whose speed is written in the image (a wall nearer the faster the plan), so
    the image and the velocity both predict the plan."""
    rng = np.random.default_rng(seed)
    times = np.arange(0, 500, 5) * 0.005
    velocities_0 = rng.uniform(-1.5, 1.5, (plans, 3)) * [1.0, 1.0, 0.3] + [1.0, 0.0, 0.0]
    accelerations = rng.uniform(-0.5, 0.5, (plans, 3))
    positions = (
        velocities_0[:, None] * times[:, None] + 0.5 * accelerations[:, None] * times[:, None] ** 2
    )
    velocities = velocities_0[:, None] + accelerations[:, None] * times[:, None]
    plan_index = np.repeat(np.arange(plans), sets)
    depth = np.full((len(plan_index), *SMALL.input_shape), 5.0)
    wall = 4.5 - accelerations[plan_index, 0] * 2.0
    depth[:, :, :16] = wall[:, None, None] + rng.normal(0, 0.05, (len(plan_index), 24, 16))
    settings = {"synthesis": {"planner": SMALL.to_dict()}}
    np.savez(
        path / "training_set.npz",
        depth=depth.astype(np.float16),
        local_goals=positions[plan_index, -1].astype(np.float32),
        velocities=velocities_0[plan_index].astype(np.float32),
        angular_velocities=rng.normal(0, 0.1, (len(plan_index), 3)).astype(np.float32),
        plan_index=plan_index,
        plan_times=times,
        plan_positions=positions.astype(np.float32),
        plan_velocities=velocities.astype(np.float32),
        settings=np.array(json.dumps(settings)),
    )


def _rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_tiny_training_lowers_held_out_loss_and_resume_continues_exactly(tmp_path, monkeypatch):
    _write_training_set(tmp_path)
    training = DepthPlannerTrainingConfig(
        epochs=4, batch_size=8, learning_rate=3e-3, held_out_fraction=0.25
    )
    data = load_depth_training_set(tmp_path)
    held_out = split_plans(data.plan_index, training.held_out_fraction)
    assert np.unique(data.plan_index[held_out]).tolist() == [9, 10, 11]
    torch.manual_seed(training.seed)  # the untrained network train_depth_planner starts from
    untrained_loss, *_ = _Batches(data, np.flatnonzero(held_out), SMALL).evaluate(
        DepthPlanner(SMALL), training
    )

    out = train_depth_planner(tmp_path, tmp_path / "full.pt", training, progress=False)
    rows = _rows(tmp_path / "full.csv")
    assert [int(r["epoch"]) for r in rows] == list(range(4))
    final = float(rows[-1]["held_out_loss"])
    assert final < 0.5 * untrained_loss and final < float(rows[0]["held_out_loss"])
    card = json.loads((tmp_path / "full.json").read_text())
    assert card["kind"] == "planner" and card["epochs"] == 4
    assert card["loss_curve"]["held_out"]["last"]["loss"] == pytest.approx(final)
    load_depth_planner(out, expected=SMALL)
    # The command's card lets lflh models ship take it as a planner.
    monkeypatch.setenv(MODELS_DIR_ENV, str(tmp_path / "models"))
    (tmp_path / "models").mkdir()
    weights, _ = ship_model("planner", out, "quadrotor-test")
    assert resolve_model("quadrotor-test", "planner") == weights
    load_depth_planner(weights, expected=SMALL)

    # Two epochs, then a resume to four: the same log as one run of four.
    short = DepthPlannerTrainingConfig(**{**training.__dict__, "epochs": 2})
    train_depth_planner(tmp_path, tmp_path / "part.pt", short, progress=False)
    train_depth_planner(tmp_path, tmp_path / "part.pt", training, resume=True, progress=False)
    resumed = _rows(tmp_path / "part.csv")
    assert len(resumed) == 4
    for a, b in zip(resumed, rows, strict=True):
        assert float(a["held_out_loss"]) == pytest.approx(float(b["held_out_loss"]), rel=1e-4)
    assert len(json.loads((tmp_path / "part.json").read_text())["sessions"]) == 2
    other = DepthPlannerTrainingConfig(**{**training.__dict__, "depth_noise_std": 0.1})
    with pytest.raises(DepthTrainingSetError, match="another configuration"):
        train_depth_planner(tmp_path, tmp_path / "part.pt", other, resume=True, progress=False)


def test_training_set_errors_name_file_and_key(tmp_path):
    with pytest.raises(DepthTrainingSetError, match="run lflh uav synthesize"):
        load_depth_training_set(tmp_path)
    _write_training_set(tmp_path, plans=3, sets=1)
    with np.load(tmp_path / "training_set.npz") as archive:
        arrays = dict(archive)
    arrays["velocities"] = arrays["velocities"][:, :2]
    np.savez(tmp_path / "training_set.npz", **arrays)
    with pytest.raises(DepthTrainingSetError, match=r"'velocities' has shape \(3, 2\), expected"):
        load_depth_training_set(tmp_path)


def test_held_out_errors_with_the_image_blanked(tmp_path):
    _write_training_set(tmp_path)
    data = load_depth_training_set(tmp_path)
    training = DepthPlannerTrainingConfig(held_out_fraction=0.25)
    torch.manual_seed(0)
    network = DepthPlanner(SMALL)
    held_out = np.flatnonzero(split_plans(data.plan_index, training.held_out_fraction))
    expected = _Batches(data, held_out, SMALL).evaluate(network, training)
    assert held_out_errors(network, data, training) == pytest.approx(expected)
    # A network that looks changes its plans without the image ...
    assert held_out_errors(network, data, training, blank_image=True)[1] != pytest.approx(
        expected[1]
    )
    # ... one whose output ignores every input does not.
    with torch.no_grad():
        network.head[-1].weight.zero_()
    constant = held_out_errors(network, data, training)
    assert held_out_errors(network, data, training, blank_image=True) == pytest.approx(constant)
