"""The hallucination function g_psi: an encoder from a motion plan to obstacle distributions.

As in LfLH (Sec. IV-A) the encoder is three 1D convolutions over the plan's time axis and
a fully connected head. For each of K obstacles (10 for the Jackal) it outputs a Gaussian
over the obstacle's centre and a Gaussian over its (pre-softplus) semi-axes:

    centre    = mu_c + sigma_c * eps,          eps ~ N(0, I)
    semi-axes = softplus(mu_s + sigma_s * eps) (axis-aligned ellipses)

sampled with the reparameterisation trick so that gradients flow into psi. Plans come in
the frame of their first pose (``lflh_drake.datasets``); the input channels are x, y,
v cos(yaw), v sin(yaw) and omega.

The centre means are predicted as offsets (along-track, cross-track) from anchor points
spread evenly along the plan, one obstacle either side of each anchor, and the head is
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


@dataclass(frozen=True)
class HallucinationConfig:
    """Architecture and loss settings of g_psi; the paper's values are the defaults."""

    num_obstacles: int = 10
    dim: int = 2
    plan_length: int = 125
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

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> HallucinationConfig:
        known = {k: v for k, v in values.items() if k in cls.__dataclass_fields__}
        for key in ("channels", "kernels"):
            if key in known:
                known[key] = tuple(known[key])
        return cls(**known)


def plan_features(plans: torch.Tensor) -> torch.Tensor:
    """(B, N, 5) plans (x, y, yaw, v, omega) -> (B, 5, N) encoder input channels."""
    x, y, yaw, v, omega = plans.unbind(-1)
    features = torch.stack([x, y, v * torch.cos(yaw), v * torch.sin(yaw), omega], dim=1)
    return features


@dataclass
class ObstacleDistribution:
    """Per-obstacle Gaussians, each tensor (B, K, D)."""

    center_mean: torch.Tensor
    center_log_variance: torch.Tensor
    size_mean: torch.Tensor  # pre-softplus
    size_log_variance: torch.Tensor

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
        return centers, sizes

    def detach(self) -> ObstacleDistribution:
        return ObstacleDistribution(
            *(
                t.detach()
                for t in (
                    self.center_mean,
                    self.center_log_variance,
                    self.size_mean,
                    self.size_log_variance,
                )
            )
        )


def _conv_output_length(length: int, kernel: int) -> int:
    return (length - kernel) // 2 + 1


class HallucinationEncoder(nn.Module):
    """g_psi: (B, N, 5) plans -> :class:`ObstacleDistribution` of K obstacles."""

    def __init__(self, config: HallucinationConfig = HallucinationConfig()) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        in_channels, length = 5, config.plan_length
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
        """Centres from (along-track, cross-track[, up]) offsets at the anchor points."""
        anchors = plans[:, self.anchor_indices]
        cos_yaw, sin_yaw = torch.cos(anchors[..., 2]), torch.sin(anchors[..., 2])
        planar = torch.stack(
            [
                anchors[..., 0] + cos_yaw * offsets[..., 0] - sin_yaw * offsets[..., 1],
                anchors[..., 1] + sin_yaw * offsets[..., 0] + cos_yaw * offsets[..., 1],
            ],
            dim=-1,
        )
        return torch.cat([planar, offsets[..., 2:]], dim=-1)

    def forward(self, plans: torch.Tensor) -> ObstacleDistribution:
        if plans.ndim != 3 or plans.shape[1:] != (self.config.plan_length, 5):
            raise ValueError(
                f"plans must have shape (B, {self.config.plan_length}, 5), got {tuple(plans.shape)}"
            )
        raw = self.head(self.convolutions(plan_features(plans)))
        raw = raw.view(-1, self.config.num_obstacles, 4, self.config.dim)
        return ObstacleDistribution(
            center_mean=self._anchored_centers(plans, raw[:, :, 0]),
            center_log_variance=raw[:, :, 1].clamp(-12.0, 4.0),
            size_mean=raw[:, :, 2],
            size_log_variance=raw[:, :, 3].clamp(-12.0, 4.0),
        )
