"""Learned hallucination in 3D (the quadrotor): decoder gradients, training, bad input."""

import csv
import dataclasses
import json
import math
import re

import numpy as np
import pytest
import torch

from lflh_drake.cli import main
from lflh_drake.datasets import (
    QuadrotorPlanDataset,
    load_quadrotor_plans,
    save_quadrotor_plans,
)
from lflh_drake.ego_planner import EgoPlanner, ego_plan, plan_targets
from lflh_drake.hallucination.losses import reconstruction_errors
from lflh_drake.hallucination.model import (
    HallucinationEncoder,
    ObstacleDistribution,
    plan_tangents,
)
from lflh_drake.hallucination.sampling import sample_obstacle_sets
from lflh_drake.hallucination.setups import (
    QUADROTOR_DECODER,
    QUADROTOR_MODEL,
    SETUPS,
    ConfigurationMismatchError,
    model_plans,
)
from lflh_drake.hallucination.training import (
    CheckpointError,
    Hallucinator,
    TrainingConfig,
    evaluate_hallucinator,
    load_hallucinator,
    train_hallucinator,
)
from lflh_drake.models.cards import read_model_card


def turning_flights(count: int, seed: int = 0) -> np.ndarray:
    """(count, 500, 9) plans at 0.005 s that fly straight, then turn and climb or sink:
    the obstacle-free decoder cuts the corner, so obstacles have something to explain."""
    rng = np.random.default_rng(seed)
    dt, steps = 0.005, 500
    t = np.arange(steps) * dt
    plans = np.zeros((count, steps, 9))
    for n in range(count):
        speed, turn_at = rng.uniform(1.2, 1.9), rng.uniform(0.3, 1.2)
        turn_rate, climb = rng.uniform(0.6, 1.2) * rng.choice([-1, 1]), rng.uniform(-0.5, 0.5)
        ramp = np.clip((t - turn_at) / 0.5, 0.0, 1.0)  # the turn and climb ease in
        yaw = np.cumsum(turn_rate * ramp) * dt
        velocity = np.stack([speed * np.cos(yaw), speed * np.sin(yaw), climb * ramp], axis=-1)
        positions = np.concatenate([np.zeros((1, 3)), np.cumsum(velocity[:-1] * dt, axis=0)])
        plans[n, :, :3], plans[n, :, 3:6] = positions, velocity
        plans[n, :, 6:9] = np.gradient(velocity, dt, axis=0)
    return plans


@pytest.fixture(scope="module")
def quadrotor_plans_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("uav") / "plans.npz"
    plans = turning_flights(80)
    save_quadrotor_plans(path, QuadrotorPlanDataset(plans, 0.005, 2.0, 3, "ego"))
    return path


@pytest.fixture(scope="module")
def jackal_plans_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("jackal") / "plans.npz"
    t = np.arange(125) * 0.02
    plans = np.zeros((24, 125, 5))
    plans[:, :, 0], plans[:, :, 3] = 1.5 * t, 1.5
    np.savez(path, plans=plans, dt=0.02, robot="jackal")
    return path


def test_the_plans_file_picks_the_3d_setup():
    model, decoder = SETUPS["quadrotor"].model, SETUPS["quadrotor"].decoder
    assert (model.dim, model.num_obstacles, model.robot) == (3, 15, "quadrotor")
    assert (model.clearance, model.size_prior_mean, model.size_prior_variance) == (0.6, 0.6, 0.2)
    assert (model.lambda_prior, model.lambda_collision) == (0.5, 5.0)
    assert (decoder.dim, decoder.num_obstacles, decoder.feasibility_norm) == (3, 15, "axis")
    assert (decoder.max_velocity, decoder.max_acceleration) == (2.0, 3.0)
    weights = (decoder.smoothness_weight, decoder.collision_weight, decoder.feasibility_weight)
    assert weights == (1.0, 0.5, 0.1)
    # 500 points at 0.005 s -> every 4th: 125 points at 0.02 s, the decoder's samples.
    recorded = turning_flights(2)
    kept = model_plans(recorded, model)
    assert kept.shape == (2, decoder.plan_samples, 9)
    np.testing.assert_array_equal(kept[:, -1], recorded[:, 496])
    assert decoder.plan_dt == pytest.approx(4 * 0.005)
    targets = plan_targets(kept)
    np.testing.assert_array_equal(targets.start_state[:, 2], recorded[:, 0, 6:9])
    np.testing.assert_array_equal(targets.goal, recorded[:, 496, :3])


def test_3d_decoder_gradients_match_finite_differences():
    """d recon / d (obstacles, start, goal) through the quadrotor's decoder, against
    central differences: obstacles that bend the plan, the per-axis limits active."""
    planner = EgoPlanner(dataclasses.replace(QUADROTOR_DECODER, num_obstacles=4))
    plans = model_plans(turning_flights(2, seed=4), QUADROTOR_MODEL)
    targets = plan_targets(plans)
    start = targets.start_state.copy()
    start[:, 1] = [1.95, 0.4, -0.3]  # the x velocity at the axis limit's softplus knee
    reference = planner.no_obstacle_control_points(start, targets.goal)
    rng = np.random.default_rng(1)
    # Obstacles 0.8-1.0 m off the obstacle-free plan's control points: inside the 1.2 m
    # decoder clearance, so they push.
    picks = reference[:, [4, 6, 8, 10]]
    offsets = rng.normal(size=picks.shape)
    offsets /= np.linalg.norm(offsets, axis=-1, keepdims=True)
    semi_axes = rng.uniform(0.3, 0.7, picks.shape)
    centers = picks + offsets * (semi_axes + rng.uniform(0.8, 1.0, picks.shape[:2] + (1,)))
    mask = np.ones(centers.shape[:2])
    target_p = torch.as_tensor(targets.positions)
    target_v = torch.as_tensor(targets.velocities)

    def loss(start_state, goal, c, s):
        positions, velocities, valid = ego_plan(planner, start_state, goal, c, s, mask_t)
        assert bool(valid.all())
        return reconstruction_errors(positions, velocities, target_p, target_v).sum()

    mask_t = torch.as_tensor(mask)
    inputs = [
        torch.tensor(a, requires_grad=True) for a in (start, targets.goal, centers, semi_axes)
    ]
    value = loss(*inputs)
    analytic = torch.autograd.grad(value, inputs)
    solution = planner.solve(start, targets.goal, centers, semi_axes, mask)
    assert np.any(solution.positions[..., 1] != planner.sample(reference)[0][..., 1])
    step = 1e-6
    for k, (array, gradient) in enumerate(zip(inputs, analytic, strict=True)):
        numeric = np.zeros(array.shape)
        for index in np.ndindex(array.shape):
            shifted = []
            for sign in (1.0, -1.0):
                arrays = [a.detach().clone() for a in inputs]
                arrays[k][index] += sign * step
                with torch.no_grad():
                    shifted.append(float(loss(*arrays)))
            numeric[index] = (shifted[0] - shifted[1]) / (2 * step)
        scale = np.abs(numeric).max()
        assert scale > 1e-3, k  # every input moves the loss
        np.testing.assert_allclose(gradient.numpy(), numeric, rtol=0, atol=1e-5 * scale)


def test_tiny_3d_training_reduces_held_out_reconstruction(quadrotor_plans_file, tmp_path):
    """Four epochs on 64 flights: the held-out 16 are re-planned far closer to their
    recorded paths than by the untrained g_psi, whose corridor squeezes them."""
    training = TrainingConfig(epochs=4, batch_size=16, learning_rate=3e-3, held_out_fraction=0.2)
    held_out = dataclasses.replace(
        load_quadrotor_plans(quadrotor_plans_file), plans=turning_flights(80)[-16:]
    )
    torch.manual_seed(training.seed)  # the initial weights train_hallucinator starts from
    untrained = Hallucinator(
        HallucinationEncoder(QUADROTOR_MODEL).double().eval(), QUADROTOR_DECODER, {}
    )
    before = evaluate_hallucinator(untrained, held_out)["recon_rmse_m"]
    out = train_hallucinator(quadrotor_plans_file, tmp_path, training=training, progress=False)
    with open(tmp_path / "log.csv") as handle:
        rows = [row for row in csv.DictReader(handle) if row["split"] == "held_out"]
    assert [int(row["epoch"]) for row in rows] == [0, 1, 2, 3]
    hallucinator = load_hallucinator(out)
    after = evaluate_hallucinator(hallucinator, held_out)["recon_rmse_m"]
    assert after < 0.5 * before, (before, after)
    assert hallucinator.encoder.config == QUADROTOR_MODEL
    assert hallucinator.decoder_config == QUADROTOR_DECODER
    card = read_model_card(out.with_suffix(".json"))
    assert card["settings"]["model"]["robot"] == "quadrotor"


def test_cli_trains_and_evaluates_3d_plans(quadrotor_plans_file, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["hallucinate", "train", "--plans", str(quadrotor_plans_file), "--out", str(out)]
    assert main([*args, "--epochs", "1", "--max-plans", "40", "--quiet"]) == 0
    for name in ("hallucinator.pt", "hallucinator.json", "hallucinations.png"):
        assert (out / name).is_file(), name
    assert "meshcat" in (out / "hallucinations.html").read_text().lower()
    metrics_path = tmp_path / "metrics.json"
    eval_args = ["hallucinate", "eval", "--hallucinator", str(out / "hallucinator.pt")]
    eval_args += ["--plans", str(quadrotor_plans_file), "--out", str(metrics_path)]
    assert main([*eval_args, "--max-plans", "10", "--quiet", "--no-plot"]) == 0
    metrics = json.loads(metrics_path.read_text())
    for key in (
        "recon_rmse_m",
        "no_obstacle_rmse_m",
        "recon_cross_track_rmse_m",
        "no_obstacle_cross_track_rmse_m",
        "valid_fraction",
    ):
        assert np.isfinite(metrics[key]) and metrics[key] >= 0.0, key
    assert metrics["n_plans"] == 10
    assert metrics["recon_cross_track_rmse_m"] <= metrics["recon_rmse_m"] + 1e-12
    capsys.readouterr()


def test_cross_track_is_normal_to_the_3d_direction_of_travel():
    plans = torch.as_tensor(turning_flights(3, seed=2))
    tangents = plan_tangents(plans)
    velocity = plans[..., 3:6]
    np.testing.assert_allclose(torch.linalg.vector_norm(tangents, dim=-1).numpy(), 1.0)
    np.testing.assert_allclose(
        torch.linalg.cross(tangents, velocity, dim=-1).numpy(), 0.0, atol=1e-12
    )
    hover = torch.zeros(1, 4, 9, dtype=torch.float64)
    np.testing.assert_allclose(plan_tangents(hover).numpy(), [[[1.0, 0.0, 0.0]] * 4])


def test_sample_obstacle_sets_in_the_plan_frame():
    encoder = HallucinationEncoder(QUADROTOR_MODEL).double().eval()
    hallucinator = Hallucinator(encoder, QUADROTOR_DECODER, {})
    plans = turning_flights(3, seed=1)
    centers, semi_axes = sample_obstacle_sets(hallucinator, plans, 5, np.random.default_rng(7))
    assert centers.shape == semi_axes.shape == (3, 5, 15, 3)
    assert np.all(semi_axes > 0.0)
    again = sample_obstacle_sets(hallucinator, plans, 5, np.random.default_rng(7))
    np.testing.assert_array_equal(centers, again[0])
    assert not np.array_equal(centers[:, 0], centers[:, 1])  # independent sets
    # The untrained head places each obstacle ~initial_lateral_offset beside its anchor
    # point on the plan, level with it: in the plan's own frame.
    anchors = model_plans(plans, QUADROTOR_MODEL)[:, encoder.anchor_indices.numpy(), :3]
    distance = np.linalg.norm(centers - anchors[:, None], axis=-1)
    assert abs(np.mean(distance) - QUADROTOR_MODEL.initial_lateral_offset) < 0.1
    assert np.all(np.abs(distance - QUADROTOR_MODEL.initial_lateral_offset) < 0.8)
    with pytest.raises(ConfigurationMismatchError, match=r"expects 3D quadrotor plans"):
        sample_obstacle_sets(hallucinator, np.zeros((2, 125, 5)), 1, np.random.default_rng(0))


def test_2d_and_3d_mismatches_are_refused(
    quadrotor_plans_file, jackal_plans_file, tmp_path, capsys
):
    tiny = TrainingConfig(epochs=1, batch_size=8, max_plans=16)
    jackal_run = tmp_path / "jackal"
    train_hallucinator(jackal_plans_file, jackal_run, training=tiny, progress=False)
    # A 2D checkpoint resumed on 3D plans.
    with pytest.raises(CheckpointError, match=r"checkpoint of a 2D jackal.*3D quadrotor"):
        train_hallucinator(
            quadrotor_plans_file, jackal_run, training=tiny, resume=True, progress=False
        )
    # A 2D model configuration given 3D plans.
    with pytest.raises(ConfigurationMismatchError, match=r"3D quadrotor plans.*2D jackal"):
        train_hallucinator(
            quadrotor_plans_file,
            tmp_path / "x",
            SETUPS["jackal"].model,
            training=tiny,
            progress=False,
        )
    # A 3D hallucinator evaluated on 2D plans (and the reverse), through the CLI.
    quadrotor_run = tmp_path / "quadrotor"
    train_hallucinator(quadrotor_plans_file, quadrotor_run, training=tiny, progress=False)
    for model, plans, message in (
        (quadrotor_run, jackal_plans_file, "holds 2D Jackal plans .* a 3D quadrotor"),
        (jackal_run, quadrotor_plans_file, "holds 3D quadrotor plans .* a 2D jackal"),
    ):
        capsys.readouterr()
        args = ["hallucinate", "eval", "--hallucinator", str(model / "hallucinator.pt")]
        args += ["--plans", str(plans), "--out", str(tmp_path / "m.json"), "--quiet"]
        assert main(args) == 2
        error = capsys.readouterr().err
        assert re.search(message, error), error
        assert str(plans) in error
    assert not (tmp_path / "m.json").exists()


def test_sampled_sizes_keep_the_surface_facing_the_plan():
    # Plan along x; an obstacle centred 1 m to its side (+y) with mean semi-axes 0.5 m and
    # wide size noise: every sample's centre moves along +y by s_y - 0.5, so its surface
    # stays 0.5 m from the plan, while the sizes themselves vary.
    count = 2000
    plan_points = torch.zeros(count, 61, 3, dtype=torch.float64)
    plan_points[:, :, 0] = torch.linspace(-2.0, 4.0, 61)  # through (1, 0, 0)
    mean = torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64).expand(count, 1, 3)
    distribution = ObstacleDistribution(
        center_mean=mean,
        center_log_variance=torch.full_like(mean, -30.0),
        size_mean=torch.full_like(mean, math.log(math.expm1(0.5))),
        size_log_variance=torch.full_like(mean, math.log(0.3)),
        plan_points=plan_points,
    )
    centers, sizes = distribution.sample(torch.Generator().manual_seed(3))
    assert sizes[..., 1].std() > 0.1
    np.testing.assert_allclose(centers[..., 1] - sizes[..., 1], 0.5, atol=1e-5)
    np.testing.assert_allclose(centers[..., [0, 2]], mean[..., [0, 2]], atol=1e-5)
    # The mean set is the Gaussians' mean, as without the shift.
    mean_centers, _ = distribution.sample(deterministic=True)
    np.testing.assert_array_equal(mean_centers, mean)
