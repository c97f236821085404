"""The hallucination function g_psi: an encoder from a motion plan to obstacle distributions.

As in LfLH (Sec. IV-A) the encoder is three 1D convolutions over the plan's time axis and
a fully connected head. For each of K obstacles (10 for the Jackal) it outputs a Gaussian
over the obstacle's centre and a Gaussian over its (pre-softplus) semi-axes:

    centre    = mu_c + sigma_c * eps,          eps ~ N(0, I)
    semi-axes = softplus(mu_s + sigma_s * eps) (axis-aligned ellipses)

sampled with the reparameterisation trick so that gradients flow into psi. Plans come in
the frame of their first pose (``lflh_drake.datasets``). One encoder serves both robots;
``HallucinationConfig.dim`` picks the plan columns (:func:`plan_features`):

- D = 2 (Jackal, (B, N, 5) plans x, y, yaw, v, omega): channels x, y, v cos(yaw),
  v sin(yaw) and omega;
- D = 3 (quadrotor, (B, N, 9) plans of position, velocity, acceleration): the nine columns
  as they are, K = 15 axis-aligned ellipsoids.

The centre means are predicted as offsets (along-track, cross-track[, up]) from anchor
points spread evenly along the plan, one obstacle either side of each anchor, and the head is
initialised so that they start as a corridor just outside the clearance (the shape of
LfH's most constrained hallucination). Measured on 2.0 m/s plans, centres predicted
relative to the plan's mean position instead started with most obstacles out of the
decoder's reach or on the plan, and the reconstruction did not improve in 20 epochs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional

# Plan columns (and encoder input channels) by dimension.
PLAN_CHANNELS = {2: 5, 3: 9}


@dataclass(frozen=True)
class HallucinationConfig:
    """Architecture and loss settings of g_psi; the paper's values are the defaults."""

    num_obstacles: int = 10
    dim: int = 2
    plan_length: int = 125  # points the encoder and the loss see
    # Which robot's plans files this model reads, and every how many recorded points it
    # keeps (the quadrotor's 500 points at 0.005 s become 125 at 0.02 s).
    robot: str = "jackal"
    plan_stride: int = 1
    channels: tuple[int, int, int] = (16, 32, 64)
    kernels: tuple[int, int, int] = (5, 5, 3)
    hidden: int = 256
    # Loss (Eqn. 1-2): recon + lambda_prior * prior + lambda_collision * collision.
    lambda_prior: float = 0.3
    lambda_collision: float = 2.0
    clearance: float = 0.5  # m, c in the collision loss and the validity check
    # The collision loss acts from c + margin: a squared hinge has no slope at its threshold,
    # so without a margin the optimum leaves obstacles just inside c.
    collision_margin: float = 0.15  # m
    # lambda_collision grows linearly to this multiple by the last epoch (the authors'
    # code ramped the repulsion up over training).
    collision_ramp: float = 25.0
    pair_collision_weight: float = 1.0  # relative weight of obstacle-obstacle terms
    size_prior_mean: float = 0.3  # m
    size_prior_variance: float = 0.0025  # m^2
    velocity_weight: float = 1.0  # weight of velocity errors in the reconstruction loss
    initial_log_variance: float = -4.0
    # Obstacles start in pairs either side of anchor points spread along the plan, this far
    # (m) from the plan: their surfaces just outside the clearance, like a corridor.
    initial_lateral_offset: float = 0.9
    # Sampled sizes keep the surface facing the plan in place (ObstacleDistribution).
    surface_anchored: bool = False
    # None: c is measured from the plan's centre line. (length, width) (m, 2D only): c is
    # the gap from the robot's box at each pose of the plan, in the collision regulariser
    # and the validity check (the robot fits with c to spare).
    footprint: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.dim not in PLAN_CHANNELS:
            raise ValueError(f"HallucinationConfig.dim must be 2 or 3, got {self.dim}")
        if self.num_obstacles < 1 or self.plan_stride < 1:
            raise ValueError("num_obstacles and plan_stride must be >= 1")
        if self.footprint is not None:
            footprint = tuple(float(x) for x in self.footprint)
            if self.dim != 2 or len(footprint) != 2 or min(footprint) <= 0.0:
                raise ValueError(
                    "HallucinationConfig.footprint must be None or (length, width) > 0 m "
                    f"of a 2D robot, got {self.footprint} with dim = {self.dim}"
                )
            object.__setattr__(self, "footprint", footprint)

    @property
    def plan_columns(self) -> int:
        """Columns of the plans this model reads: 5 (x, y, yaw, v, omega) or 9 (p, v, a)."""
        return PLAN_CHANNELS[self.dim]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> HallucinationConfig:
        known = {k: v for k, v in values.items() if k in cls.__dataclass_fields__}
        for key in ("channels", "kernels", "footprint"):
            if known.get(key) is not None:
                known[key] = tuple(known[key])
        return cls(**known)


def plan_features(plans: torch.Tensor) -> torch.Tensor:
    """(B, N, C) plans -> (B, C, N) encoder input channels.

    C = 5, (x, y, yaw, v, omega): x, y, v cos(yaw), v sin(yaw), omega. C = 9, (p, v, a) in
    the gravity-aligned first-pose frame: the columns themselves (Cartesian already).
    """
    if plans.shape[-1] == PLAN_CHANNELS[3]:
        return plans.transpose(1, 2)
    x, y, yaw, v, omega = plans.unbind(-1)
    return torch.stack([x, y, v * torch.cos(yaw), v * torch.sin(yaw), omega], dim=1)


def plan_positions(plans: torch.Tensor) -> torch.Tensor:
    """(B, N, D) positions of (B, N, 5) or (B, N, 9) plans."""
    return plans[..., :3] if plans.shape[-1] == PLAN_CHANNELS[3] else plans[..., :2]


# Below this speed (m/s) the direction of travel falls back to the first pose's heading.
_SLOW_SPEED = 1e-3


def plan_headings(plans: torch.Tensor) -> torch.Tensor:
    """(B, N, 2) horizontal unit direction of travel: (cos yaw, sin yaw) of a Jackal plan;
    the horizontal velocity's direction for a quadrotor (+x, the heading at the first
    pose, while hovering)."""
    if plans.shape[-1] != PLAN_CHANNELS[3]:
        yaw = plans[..., 2]
        return torch.stack([torch.cos(yaw), torch.sin(yaw)], dim=-1)
    horizontal = plans[..., 3:5] + torch.tensor([_SLOW_SPEED, 0.0], dtype=plans.dtype)
    return horizontal / torch.linalg.vector_norm(horizontal, dim=-1, keepdim=True)


def plan_tangents(plans: torch.Tensor) -> torch.Tensor:
    """(B, N, D) unit direction of travel: the heading in 2D, the velocity's direction in
    3D (the heading while hovering); cross-track errors are normal to it."""
    if plans.shape[-1] != PLAN_CHANNELS[3]:
        return plan_headings(plans)
    heading = torch.cat([plan_headings(plans), torch.zeros_like(plans[..., :1])], dim=-1)
    velocity = plans[..., 3:6]
    speed = torch.linalg.vector_norm(velocity, dim=-1, keepdim=True)
    return torch.where(speed > _SLOW_SPEED, velocity / speed.clamp_min(_SLOW_SPEED), heading)


@dataclass
class ObstacleDistribution:
    """Per-obstacle Gaussians, each tensor (B, K, D).

    With ``plan_points`` (B, N, D), the plan's positions, a sampled obstacle keeps the
    surface it turns to the plan where its mean size would have it: its centre moves
    along d, the unit direction from the nearest plan point, by r(s) - r(s_mean), r the
    radius along d. Size noise then changes an obstacle's far side, not how close it comes.
    """

    center_mean: torch.Tensor
    center_log_variance: torch.Tensor
    size_mean: torch.Tensor  # pre-softplus
    size_log_variance: torch.Tensor
    plan_points: torch.Tensor | None = None

    def sample(
        self, generator: torch.Generator | None = None, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised (centres, semi-axes), each (B, K, D); the means if deterministic."""
        if deterministic:
            return self.center_mean, functional.softplus(self.size_mean)
        eps_center = torch.randn(
            self.center_mean.shape, generator=generator, dtype=self.center_mean.dtype
        )
        eps_size = torch.randn(
            self.size_mean.shape, generator=generator, dtype=self.size_mean.dtype
        )
        centers = self.center_mean + torch.exp(0.5 * self.center_log_variance) * eps_center
        sizes = functional.softplus(
            self.size_mean + torch.exp(0.5 * self.size_log_variance) * eps_size
        )
        if self.plan_points is not None:
            centers = centers + self._surface_shift(centers, sizes)
        return centers, sizes

    def _surface_shift(self, centers: torch.Tensor, sizes: torch.Tensor) -> torch.Tensor:
        """(B, K, D) d (r(sizes) - r(mean sizes)); see the class docstring."""
        gaps = centers[:, :, None, :] - self.plan_points[:, None, :, :]  # (B, K, N, D)
        nearest = torch.linalg.vector_norm(gaps, dim=-1).argmin(dim=-1)
        offset = torch.gather(gaps, 2, nearest[..., None, None].expand(-1, -1, 1, gaps.shape[-1]))
        offset = offset[:, :, 0]
        direction = offset / torch.sqrt((offset**2).sum(-1, keepdim=True) + 1e-6)

        def radius(semi_axes: torch.Tensor) -> torch.Tensor:
            return 1.0 / torch.linalg.vector_norm(direction / semi_axes, dim=-1, keepdim=True)

        return direction * (radius(sizes) - radius(functional.softplus(self.size_mean)))


def _conv_output_length(length: int, kernel: int) -> int:
    return (length - kernel) // 2 + 1


class HallucinationEncoder(nn.Module):
    """g_psi: (B, N, C) plans -> :class:`ObstacleDistribution` of K obstacles in D dims.

    C = ``config.plan_columns`` (5 in 2D, 9 in 3D), N = ``config.plan_length``.
    """

    def __init__(self, config: HallucinationConfig = HallucinationConfig()) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        in_channels, length = config.plan_columns, config.plan_length
        for out_channels, kernel in zip(config.channels, config.kernels, strict=True):
            layers += [nn.Conv1d(in_channels, out_channels, kernel, stride=2), nn.LeakyReLU()]
            in_channels, length = out_channels, _conv_output_length(length, kernel)
        if length < 1:
            raise ValueError(f"plan_length {config.plan_length} is too short for the encoder")
        self.convolutions = nn.Sequential(*layers)
        # Obstacle k is placed relative to plan point anchor_indices[k], on side sides[k].
        pairs = (config.num_obstacles + 1) // 2
        anchors = ((torch.arange(pairs) + 0.5) * (config.plan_length / pairs)).long()
        self.register_buffer("anchor_indices", anchors.repeat_interleave(2)[: config.num_obstacles])
        self.register_buffer(
            "sides", torch.tensor([1.0, -1.0]).repeat(pairs)[: config.num_obstacles]
        )
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(in_channels * length, config.hidden),
            nn.LeakyReLU(),
            nn.Linear(config.hidden, config.num_obstacles * config.dim * 4),
        )
        # Start from small location offsets, prior-sized obstacles and narrow spreads.
        final = self.head[-1]
        nn.init.normal_(final.weight, std=1e-3)
        bias = torch.zeros(config.num_obstacles, 4, config.dim)
        bias[:, 0, 1] = config.initial_lateral_offset * self.sides
        bias[:, 1] = config.initial_log_variance
        bias[:, 2] = math.log(math.expm1(config.size_prior_mean))
        bias[:, 3] = config.initial_log_variance
        with torch.no_grad():
            final.bias.copy_(bias.flatten())

    def _anchored_centers(self, plans: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
        """Centres from (along-track, cross-track[, up]) offsets at the anchor points.

        Along- and cross-track are horizontal (the heading at the anchor); up is z, so a
        quadrotor's obstacles start level with it.
        """
        anchors = plans[:, self.anchor_indices]
        cos_yaw, sin_yaw = plan_headings(anchors).unbind(-1)
        planar = torch.stack(
            [
                anchors[..., 0] + cos_yaw * offsets[..., 0] - sin_yaw * offsets[..., 1],
                anchors[..., 1] + sin_yaw * offsets[..., 0] + cos_yaw * offsets[..., 1],
            ],
            dim=-1,
        )
        return torch.cat([planar, plan_positions(anchors)[..., 2:] + offsets[..., 2:]], dim=-1)

    def forward(self, plans: torch.Tensor) -> ObstacleDistribution:
        expected = (self.config.plan_length, self.config.plan_columns)
        if plans.ndim != 3 or plans.shape[1:] != expected:
            raise ValueError(
                f"plans must have shape (B, {expected[0]}, {expected[1]}) for this "
                f"{self.config.dim}D ({self.config.robot}) hallucinator, got {tuple(plans.shape)}"
            )
        raw = self.head(self.convolutions(plan_features(plans)))
        raw = raw.view(-1, self.config.num_obstacles, 4, self.config.dim)
        return ObstacleDistribution(
            center_mean=self._anchored_centers(plans, raw[:, :, 0]),
            center_log_variance=raw[:, :, 1].clamp(-12.0, 4.0),
            size_mean=raw[:, :, 2],
            size_log_variance=raw[:, :, 3].clamp(-12.0, 4.0),
            plan_points=plan_positions(plans) if self.config.surface_anchored else None,
        )
