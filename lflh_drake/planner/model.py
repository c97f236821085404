"""The learned local planner f_theta (LfLH Sec. IV-A): scan, local goal, velocity -> action.

A fully connected network with two hidden layers of 256 units. Inputs, all in the robot
frame: the 720 ranges clipped to ``range_max`` and divided by it, the unit vector to the
local goal, and the current (v, omega) divided by the robot's limits; output: the first
action (v_1, omega_1) in m/s and rad/s.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lflh_drake.io import atomic_torch_save, load_torch_artefact
from lflh_drake.robots import JACKAL

PLANNER_FORMAT = "lflh-planner-v1"


class PlannerFileError(ValueError):
    """A planner file of another kind or architecture."""


@dataclass(frozen=True)
class PlannerConfig:
    num_beams: int = 720
    range_max: float = 2.5  # m, ranges beyond read as this (as in synthesis)
    hidden: tuple[int, int] = (256, 256)
    max_linear_velocity: float = JACKAL.max_linear_velocity
    max_angular_velocity: float = JACKAL.max_angular_velocity

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> PlannerConfig:
        values = dict(values)
        values["hidden"] = tuple(values["hidden"])
        return cls(**values)


def planner_inputs(
    scans: np.ndarray | torch.Tensor,
    local_goals: np.ndarray | torch.Tensor,
    velocities: np.ndarray | torch.Tensor,
    config: PlannerConfig,
) -> torch.Tensor:
    """(S, 720), (S, 2), (S, 2) -> (S, 724) network inputs; inf/NaN ranges read as max."""
    scans = torch.as_tensor(scans, dtype=torch.float32)
    scans = torch.nan_to_num(scans, nan=config.range_max, posinf=config.range_max)
    scans = scans.clamp(0.0, config.range_max) / config.range_max
    goals = torch.as_tensor(local_goals, dtype=torch.float32)
    goals = goals / torch.linalg.vector_norm(goals, dim=-1, keepdim=True).clamp_min(1e-6)
    limits = torch.tensor([config.max_linear_velocity, config.max_angular_velocity])
    velocities = torch.as_tensor(velocities, dtype=torch.float32) / limits
    return torch.cat([scans, goals, velocities], dim=-1)


def mirror(
    scans: torch.Tensor, local_goals: torch.Tensor, velocities: torch.Tensor, actions: torch.Tensor
) -> tuple[torch.Tensor, ...]:
    """The left-right mirror image of samples: the scan reversed (beams are symmetric about
    the heading), goal y and every omega negated."""
    flip = torch.tensor([1.0, -1.0])
    return scans.flip(-1), local_goals * flip, velocities * flip, actions * flip


class PlannerNetwork(nn.Module):
    def __init__(self, config: PlannerConfig = PlannerConfig()) -> None:  # noqa: B008
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        width = config.num_beams + 4
        for hidden in config.hidden:
            layers += [nn.Linear(width, hidden), nn.LeakyReLU()]
            width = hidden
        layers.append(nn.Linear(width, 2))
        self.layers = nn.Sequential(*layers)
        limits = torch.tensor([config.max_linear_velocity, config.max_angular_velocity])
        self.register_buffer("limits", limits)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(S, 724) inputs -> (S, 2) actions (m/s, rad/s), bounded by the limits."""
        return torch.tanh(self.layers(inputs)) * self.limits


def save_planner(path: str | os.PathLike, network: PlannerNetwork, provenance: dict) -> None:
    atomic_torch_save(
        Path(path),
        {
            "format": PLANNER_FORMAT,
            "config": network.config.to_dict(),
            "state_dict": network.state_dict(),
            "provenance": provenance,
        },
    )


def load_planner(path: str | os.PathLike) -> tuple[PlannerNetwork, dict]:
    """Load a planner file; a file of another kind or architecture is a clear error."""
    payload = load_torch_artefact(path, PLANNER_FORMAT, "planner", PlannerFileError)
    network = PlannerNetwork(PlannerConfig.from_dict(payload["config"]))
    try:
        network.load_state_dict(payload["state_dict"])
    except RuntimeError as error:
        raise PlannerFileError(
            f"{path}: weights do not fit the planner architecture stored with them ({error})"
        ) from error
    network.eval()
    return network, payload.get("provenance", {})
