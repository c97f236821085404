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
  With ``HallucinationConfig.footprint`` set, d of an obstacle and a plan point is the gap
  between the ellipse and the robot's box at that pose (:func:`footprint_gaps`), so that
  c asks for room beside the robot, not beside its centre line.

Distances to axis-aligned ellipses (2D) and ellipsoids (3D) use the first-order estimate
f / |grad f| of f(q) = |q / s| - 1, the same formula as
``lflh_drake.geometry.signed_distance_to_obstacles`` (a test ties the two): exact for
discs and spheres and on the boundary, conservative outside.
:func:`exact_ellipse_distances` gives the true Euclidean distance (the decoder's
``"exact"`` collision model, one formula in :func:`lflh_drake.ego_planner.ellipse_signed_distance`);
the footprint gap and the metrics of :mod:`lflh_drake.hallucination.training` use it.
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional

from lflh_drake.ego_planner import ellipse_signed_distance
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


def exact_ellipse_distances(
    points: torch.Tensor, centers: torch.Tensor, semi_axes: torch.Tensor
) -> torch.Tensor:
    """True signed distances (B, N, K) (m) from points (B, N, D) to ellipses (B, K, D)."""
    offsets = points[:, :, None, :] - centers[:, None, :, :]
    axes = semi_axes[:, None, :, :].expand_as(offsets)
    return ellipse_signed_distance(
        list(offsets.unbind(-1)), list(axes.unbind(-1)), torch.sqrt, torch.maximum
    )


def footprint_gaps(
    poses: torch.Tensor,
    footprint: tuple[float, float],
    centers: torch.Tensor,
    semi_axes: torch.Tensor,
) -> torch.Tensor:
    """Signed gaps (B, N, K) (m) between the robot's box at poses (B, N, 3) (x, y, yaw) and
    2D ellipses (B, K, 2); negative where they overlap.

    Two convex sets apart are nearest either at a corner of the box (its true distance to
    the ellipse) or at a face: there the ellipse's nearest point is its extreme point
    against the face's normal n, c - S^2 n / |S n|, at the box's signed distance (as
    :func:`lflh_drake.footprint.disc_distances`, which is >= the face's gap where that
    point does not lie over the face). The smaller of the 4 + 4 candidates is the exact
    gap; in an overlap it is negative (a corner inside the ellipse or an extreme point
    inside the box)."""
    half = 0.5 * torch.as_tensor(footprint, dtype=poses.dtype)
    cos_yaw, sin_yaw = torch.cos(poses[..., 2]), torch.sin(poses[..., 2])
    heading = torch.stack([cos_yaw, sin_yaw], dim=-1)  # (B, N, 2)
    left = torch.stack([-sin_yaw, cos_yaw], dim=-1)
    signs = torch.tensor([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]], dtype=poses.dtype)
    corners = (
        poses[:, :, None, :2]
        + (signs[:, :1] * half[0])[None, None] * heading[:, :, None]
        + (signs[:, 1:] * half[1])[None, None] * left[:, :, None]
    )  # (B, N, 4, 2)
    batch, count = poses.shape[:2]
    corner_gaps = exact_ellipse_distances(corners.reshape(batch, 4 * count, 2), centers, semi_axes)
    corner_gaps = corner_gaps.reshape(batch, count, 4, -1).amin(dim=2)
    normals = torch.stack([heading, -heading, left, -left], dim=2)  # (B, N, 4, 2)
    scaled = semi_axes[:, None, :, None, :] * normals[:, :, None]  # (B, N, K, 4, 2)
    extreme = centers[:, None, :, None, :] - semi_axes[:, None, :, None, :] * scaled / (
        torch.linalg.vector_norm(scaled, dim=-1, keepdim=True)
    )
    offsets = extreme - poses[:, :, None, None, :2]
    along = (offsets * heading[:, :, None, None]).sum(-1).abs() - half[0]
    across = (offsets * left[:, :, None, None]).sum(-1).abs() - half[1]
    # The 1e-18 keeps sqrt's slope finite on the box's faces (the gap is off by 1e-9 m).
    outside = torch.sqrt(functional.relu(along) ** 2 + functional.relu(across) ** 2 + 1e-18)
    face_gaps = (outside + torch.maximum(along, across).clamp_max(0.0)).amin(dim=-1)
    return torch.minimum(corner_gaps, face_gaps)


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
    footprint: tuple[float, float] | None = None,
) -> torch.Tensor:
    """(B,) sum of squared clearance violations, plan-obstacle plus weighted pairs.

    ``plan_positions`` (B, N, D) are the plan's points; with ``footprint`` (length, width)
    they are its poses (B, N, 3), and the plan-obstacle distance is the box's gap
    (:func:`footprint_gaps`)."""
    if footprint is None:
        distances = ellipse_distances(plan_positions, centers, semi_axes)
    else:
        distances = footprint_gaps(plan_positions, footprint, centers, semi_axes)
    plan_term = functional.relu(clearance - distances)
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
