"""g_psi's encoder and the losses of Eqn. (1)-(2)."""

import math

import numpy as np
import pytest
import torch

from lflh_drake.geometry import Obstacles2D, signed_distance_to_obstacles
from lflh_drake.hallucination.losses import (
    collision_loss,
    cross_track_errors,
    ellipse_distances,
    obstacle_pair_distances,
    prior_loss,
    reconstruction_errors,
    size_prior_in_softplus_space,
)
from lflh_drake.hallucination.model import (
    HallucinationConfig,
    HallucinationEncoder,
    ObstacleDistribution,
)


def _plans(batch=4, length=125, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(length) * 0.02
    plans = np.zeros((batch, length, 5))
    for b in range(batch):
        v, omega = rng.uniform(0.5, 2.0), rng.uniform(-2.0, 2.0)
        yaw = omega * t
        plans[b, :, 0] = v / omega * np.sin(yaw)
        plans[b, :, 1] = v / omega * (1.0 - np.cos(yaw))
        plans[b, :, 2], plans[b, :, 3], plans[b, :, 4] = yaw, v, omega
    return torch.as_tensor(plans)


def test_encoder_shapes_and_positive_sizes():
    config = HallucinationConfig()
    encoder = HallucinationEncoder(config).double()
    distribution = encoder(_plans())
    assert distribution.center_mean.shape == (4, 10, 2)
    assert distribution.size_log_variance.shape == (4, 10, 2)
    centers, sizes = distribution.sample(torch.Generator().manual_seed(0))
    assert centers.shape == sizes.shape == (4, 10, 2)
    assert torch.all(sizes > 0)
    # At initialisation obstacles are prior-sized and stand in pairs either side of
    # anchor points along the plan, initial_lateral_offset away: a corridor.
    mean_sizes = torch.nn.functional.softplus(distribution.size_mean)
    np.testing.assert_allclose(mean_sizes.detach().numpy(), 0.3, atol=0.02)
    plans = _plans()
    anchors = plans[:, encoder.anchor_indices, :2]
    offsets = (distribution.center_mean - anchors).detach()
    np.testing.assert_allclose(
        torch.linalg.vector_norm(offsets, dim=-1).numpy(),
        config.initial_lateral_offset,
        atol=0.05,
    )
    heading = torch.stack(
        [
            torch.cos(plans[:, encoder.anchor_indices, 2]),
            torch.sin(plans[:, encoder.anchor_indices, 2]),
        ],
        dim=-1,
    )
    lateral = heading[..., 0] * offsets[..., 1] - heading[..., 1] * offsets[..., 0]
    np.testing.assert_allclose(
        torch.sign(lateral).numpy(), np.broadcast_to(encoder.sides.numpy(), (4, 10))
    )


def test_encoder_rejects_bad_shape():
    with pytest.raises(ValueError, match=r"\(B, 125, 5\)"):
        HallucinationEncoder().double()(torch.zeros(2, 100, 5, dtype=torch.float64))


def test_reparameterised_samples_follow_the_distribution():
    mean = torch.tensor([[[1.0, -2.0]]], dtype=torch.float64).expand(20000, 1, 2)
    distribution = ObstacleDistribution(
        center_mean=mean,
        center_log_variance=torch.full_like(mean, math.log(0.04)),
        size_mean=torch.zeros_like(mean),
        size_log_variance=torch.full_like(mean, -30.0),
    )
    centers, sizes = distribution.sample(torch.Generator().manual_seed(1))
    np.testing.assert_allclose(centers.mean(0).numpy(), [[1.0, -2.0]], atol=0.01)
    np.testing.assert_allclose(centers.std(0).numpy(), [[0.2, 0.2]], rtol=0.03)
    np.testing.assert_allclose(sizes.numpy(), math.log(2.0), rtol=1e-6)  # softplus(0)


def test_ellipse_distances_match_geometry():
    rng = np.random.default_rng(2)
    centers = rng.uniform(-2, 2, (5, 2))
    axes = rng.uniform(0.1, 0.8, (5, 2))
    points = rng.uniform(-3, 3, (50, 2))
    expected = signed_distance_to_obstacles(points, Obstacles2D.ellipses(centers, axes))
    got = ellipse_distances(
        torch.as_tensor(points)[None], torch.as_tensor(centers)[None], torch.as_tensor(axes)[None]
    )
    np.testing.assert_allclose(got[0].min(dim=1).values.numpy(), expected, rtol=1e-9)


def test_collision_loss_by_hand():
    # One disc of radius 0.2 at (1, 0); plan points at (0, 0) and (1, 0.5):
    # distances 0.8 and 0.3 -> only the second violates c = 0.5, by 0.2.
    points = torch.tensor([[[0.0, 0.0], [1.0, 0.5]]], dtype=torch.float64)
    centers = torch.tensor([[[1.0, 0.0]]], dtype=torch.float64)
    axes = torch.full((1, 1, 2), 0.2, dtype=torch.float64)
    loss = collision_loss(points, centers, axes, clearance=0.5, pair_weight=1.0)
    np.testing.assert_allclose(loss.numpy(), [0.04])
    # Two discs 0.6 m apart with radii 0.2: gap 0.2, violation 0.3, weighted by 2.
    centers = torch.tensor([[[5.0, 0.0], [5.6, 0.0]]], dtype=torch.float64)
    axes = torch.full((1, 2, 2), 0.2, dtype=torch.float64)
    np.testing.assert_allclose(obstacle_pair_distances(centers, axes)[0, 0, 1].item(), 0.2)
    loss = collision_loss(points, centers, axes, clearance=0.5, pair_weight=2.0)
    np.testing.assert_allclose(loss.numpy(), [2.0 * 0.09])


def test_prior_by_hand():
    config = HallucinationConfig(num_obstacles=1)
    plan_positions = torch.tensor([[[0.0, 0.0], [2.0, 0.0]]], dtype=torch.float64)
    # Fitted location prior: mean (1, 0), variance (2, 0) + the 0.25 m^2 floor.
    variance = torch.tensor([2.25, 0.25], dtype=torch.float64)
    size_mean, size_variance = size_prior_in_softplus_space(config)
    distribution = ObstacleDistribution(
        center_mean=torch.tensor([[[1.0, 0.0]]], dtype=torch.float64),
        center_log_variance=torch.full((1, 1, 2), -4.0, dtype=torch.float64),
        size_mean=torch.full((1, 1, 2), size_mean, dtype=torch.float64),
        size_log_variance=torch.full((1, 1, 2), math.log(size_variance), dtype=torch.float64),
    )
    at_mean = distribution.center_mean
    # Sizes at their prior: the KL vanishes and only the location NLL remains.
    expected = 0.5 * torch.log(2 * math.pi * variance).sum()
    np.testing.assert_allclose(
        prior_loss(distribution, at_mean, plan_positions, config).numpy(), expected.numpy()
    )
    moved = at_mean + torch.tensor([1.5, 0.5], dtype=torch.float64)
    expected_moved = expected + 0.5 * (1.5**2 / 2.25 + 0.5**2 / 0.25)
    np.testing.assert_allclose(
        prior_loss(distribution, moved, plan_positions, config).numpy(), expected_moved.numpy()
    )
    # The size prior maps back: softplus(mean) = 0.3 m, delta-method variance 0.0025 m^2.
    assert math.isclose(math.log1p(math.exp(size_mean)), 0.3, rel_tol=1e-12)


def test_reconstruction_and_cross_track_errors_by_hand():
    target = torch.zeros(1, 3, 2, dtype=torch.float64)
    estimate = target + torch.tensor([0.3, 0.4], dtype=torch.float64)
    # Summed over the three points: 3 x 0.25 m^2, plus weighted velocity errors.
    errors = reconstruction_errors(estimate, target, target, target, velocity_weight=1.0)
    np.testing.assert_allclose(errors.numpy(), [0.75])
    errors = reconstruction_errors(estimate, estimate, target, target, velocity_weight=2.0)
    np.testing.assert_allclose(errors.numpy(), [0.75 + 2.0 * 0.75])
    # Heading +x: the cross-track part is the y error; heading +y: the x error.
    yaw = torch.tensor([[0.0, math.pi / 2, math.pi / 2]], dtype=torch.float64)
    tangents = torch.stack([torch.cos(yaw), torch.sin(yaw)], dim=-1)
    np.testing.assert_allclose(
        cross_track_errors(estimate, target, tangents).numpy(),
        [[[0.0, 0.4], [0.3, 0.0], [0.3, 0.0]]],
        atol=1e-12,
    )
    # 3D: travel along (1, 1, 0)/sqrt(2); an error (1, 0, 2) keeps (0.5, -0.5, 2) normal.
    tangent = torch.tensor([[[1.0, 1.0, 0.0]]], dtype=torch.float64) / math.sqrt(2.0)
    error = torch.tensor([[[1.0, 0.0, 2.0]]], dtype=torch.float64)
    np.testing.assert_allclose(
        cross_track_errors(error, 0 * error, tangent).numpy(), [[[0.5, -0.5, 2.0]]], atol=1e-12
    )
