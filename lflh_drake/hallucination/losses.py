"""The losses of Eqn. (1)-(2): reconstruction, prior and collision regularisers.

    loss = l(p, d(C_obst)) + lambda_prior * l_prior + lambda_collision * l_collision

- reconstruction l: squared error of positions and linear velocities between the plan p
  and the decoder's re-plan among the sampled obstacles, summed over the plan's points and
  averaged over plans (failed solves masked out). The paper's "mean squared error" leaves
  the reduction open; summing over points, as the authors' code does, keeps l the leading
  term beside the regularisers at the paper's weights (with a mean over points the prior
  dominated and the reconstruction did not improve in 20 epochs on 2.0 m/s plans);
- prior: the negative log-likelihood of the sampled centres under a normal fitted to the
  plan's positions (as the authors' code; a KL term would also reward wide centre
  distributions, whose samples then break the clearance), plus the KL divergence of each
  size Gaussian from the size prior (mean 0.3 m, variance 0.0025 m^2, mapped to the
  pre-softplus variable by the delta method);
- collision: sum of max(c - d, 0)^2 over obstacle/plan-point pairs and obstacle pairs.

Distances to axis-aligned ellipses (2D) and ellipsoids (3D) use the first-order estimate
f / |grad f| of f(q) = |q / s| - 1, the same formula as
``lflh_drake.geometry.signed_distance_to_obstacles`` (a test ties the two): exact for
discs and spheres and on the boundary, conservative outside.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional

from lflh_drake.hallucination.model import HallucinationConfig, ObstacleDistribution

# Straight plans have ~zero lateral spread; the fitted location prior keeps this floor.
LOCATION_PRIOR_VARIANCE_FLOOR = 0.25  # m^2


def ellipse_distances(
    points: torch.Tensor, centers: torch.Tensor, semi_axes: torch.Tensor
) -> torch.Tensor:
    """Signed distance estimates (B, N, K) from points (B, N, D) to ellipses (B, K, D)."""
    offsets = points[:, :, None, :] - centers[:, None, :, :]
    scaled = offsets / semi_axes[:, None, :, :]
    scaled_norm = torch.linalg.vector_norm(scaled, dim=-1).clamp_min(1e-9)
    gradient_norm = torch.linalg.vector_norm(scaled / semi_axes[:, None], dim=-1).clamp_min(1e-12)
    return scaled_norm * (scaled_norm - 1.0) / gradient_norm


def obstacle_pair_distances(centers: torch.Tensor, semi_axes: torch.Tensor) -> torch.Tensor:
    """Gap (B, K, K) between ellipses along the line joining their centres."""
    offsets = centers[:, :, None, :] - centers[:, None, :, :]
    length = torch.linalg.vector_norm(offsets, dim=-1)
    direction = offsets / length.clamp_min(1e-9)[..., None]

    def radius_along(sizes: torch.Tensor) -> torch.Tensor:
        return 1.0 / torch.linalg.vector_norm(direction / sizes, dim=-1).clamp_min(1e-9)

    return length - radius_along(semi_axes[:, :, None]) - radius_along(semi_axes[:, None, :])


def collision_loss(
    plan_positions: torch.Tensor,
    centers: torch.Tensor,
    semi_axes: torch.Tensor,
    clearance: float,
    pair_weight: float,
) -> torch.Tensor:
    """(B,) sum of squared clearance violations, plan-obstacle plus weighted pairs."""
    plan_term = functional.relu(clearance - ellipse_distances(plan_positions, centers, semi_axes))
    loss = plan_term.pow(2).sum(dim=(1, 2))
    if pair_weight > 0.0 and centers.shape[1] > 1:
        k = centers.shape[1]
        upper = torch.triu(torch.ones(k, k, dtype=torch.bool), diagonal=1)
        gaps = obstacle_pair_distances(centers, semi_axes)[:, upper]
        loss = loss + pair_weight * functional.relu(clearance - gaps).pow(2).sum(dim=1)
    return loss


def _gaussian_kl(
    mean: torch.Tensor, log_variance: torch.Tensor, prior_mean: torch.Tensor, prior_variance
) -> torch.Tensor:
    variance = torch.exp(log_variance)
    return 0.5 * (
        torch.log(prior_variance)
        - log_variance
        + (variance + (mean - prior_mean) ** 2) / prior_variance
        - 1.0
    )


def size_prior_in_softplus_space(config: HallucinationConfig) -> tuple[float, float]:
    """(mean, variance) of the pre-softplus size whose softplus has the size prior."""
    mean = math.log(math.expm1(config.size_prior_mean))
    slope = 1.0 / (1.0 + math.exp(-mean))  # softplus' derivative at the mean
    return mean, config.size_prior_variance / slope**2


def prior_loss(
    distribution: ObstacleDistribution,
    centers: torch.Tensor,
    plan_positions: torch.Tensor,
    config: HallucinationConfig,
) -> torch.Tensor:
    """(B,) location NLL of the sampled ``centers`` plus the size KL, summed over obstacles."""
    location_mean = plan_positions.mean(dim=1, keepdim=True)
    location_variance = plan_positions.var(dim=1, keepdim=True) + LOCATION_PRIOR_VARIANCE_FLOOR
    location = 0.5 * (
        (centers - location_mean) ** 2 / location_variance
        + torch.log(2.0 * math.pi * location_variance)
    )
    size_mean, size_variance = size_prior_in_softplus_space(config)
    size = _gaussian_kl(
        distribution.size_mean,
        distribution.size_log_variance,
        torch.tensor(size_mean, dtype=plan_positions.dtype),
        torch.tensor(size_variance, dtype=plan_positions.dtype),
    )
    return location.sum(dim=(1, 2)) + size.sum(dim=(1, 2))


def reconstruction_errors(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    target_positions: torch.Tensor,
    target_velocities: torch.Tensor,
    velocity_weight: float = 1.0,
) -> torch.Tensor:
    """(B,) squared error per plan of positions plus weighted velocities, summed over points."""
    position_error = (positions - target_positions).pow(2).sum(dim=(-1, -2))
    velocity_error = (velocities - target_velocities).pow(2).sum(dim=(-1, -2))
    return position_error + velocity_weight * velocity_error


def cross_track_errors(
    positions: torch.Tensor, target_positions: torch.Tensor, tangents: torch.Tensor
) -> torch.Tensor:
    """(B, N, D) position error normal to the plan's unit direction of travel ``tangents``
    (B, N, D): the error of the path's shape, without its timing along the path."""
    error = positions - target_positions
    return error - (error * tangents).sum(dim=-1, keepdim=True) * tangents
