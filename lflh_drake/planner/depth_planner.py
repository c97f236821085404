"""The quadrotor's learned planner f_theta (LfLH Sec. IV-B): depth image, local goal and
current velocities -> the whole 2.5 s plan as a uniform cubic B-spline.

Frame P (the plan frame): gravity-aligned, origin at the body's current position, x along
the body's heading (yaw), z up; the frame every plan of ``lflh uav collect`` is stored in.
Inputs and outputs are in P; the camera is the body's (``DepthCameraConfig``), so its
attitude in P is the body's tilt with zero yaw.

Network (four convolutions, three fully connected layers as the authors'):

    depth (B, 1, h, w) m --conv x4 (stride 2, LeakyReLU)--> features
    [features, goal / d_goal, v / v_max, omega / omega_scale] --FC--FC--FC--> outputs

Output: the B-spline's control points Q (B, n, 3) in P, knot span ``knot_span`` (s),
covering (n - 3) knot_span = the plan's duration. The first three control points are
pinned by the current state, Ego-Planner's start (``lflh_drake.bspline.start_matrix``):
p(0) = 0 and v(0) = the input velocity exactly, so a new plan continues the flight without
a jump; the start acceleration a(0) is the network's (it is not an input). The rest are
predicted as velocity control points V_k = (Q_{k+1} - Q_k) / knot_span in units of
``max_speed``: outputs of order one whatever the plan's length.

Depth preprocessing (:func:`depth_network_input`, the one used by synthesis and
deployment): an image of the camera preset ``camera_preset`` (m, 0 = no return) has its
non-returns and everything beyond ``max_depth`` set to ``max_depth``, is cropped by
``crop`` pixels and min-pooled by ``pool`` (each block keeps its nearest depth, so a thin
pillar does not vanish as in averaging).

The local goal (:func:`quadrotor_local_goal`, one definition): the point ``lookahead``
along a path from the body, or the path's end if it is shorter. Deployment passes the
straight line to the global goal; synthesis the straight line to the goal the recorded
flight was heading for (the plan itself where the plans file has no goals), so f_theta
trains on the input it gets in flight, and the image has to explain why the plan leaves
that line. (Trained on goals along the plan, i.e. its end, the planner knew where its
plan went without the image: in closed loop its network branch flew 12 % of the steps,
against 38 % with flight goals; 2 trials, ``lflh`` forest, preliminary g_psi.) The
default lookahead ``QUADROTOR_LOCAL_GOAL_DISTANCE`` = 5 m is the distance a plan covers
at the maximum speed (2 m/s x 2.5 s).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from lflh_drake import bspline
from lflh_drake.datasets.quadrotor import PLAN_DT, PLAN_LENGTH
from lflh_drake.io import atomic_torch_save, load_torch_artefact
from lflh_drake.robots import QUADROTOR, DepthCameraConfig

DEPTH_PLANNER_FORMAT = "lflh-depth-planner-v1"
PLAN_DURATION = (PLAN_LENGTH - 1) * PLAN_DT  # s, 2.495
QUADROTOR_LOCAL_GOAL_DISTANCE = QUADROTOR.max_velocity * 2.5  # m


class DepthPlannerFileError(ValueError):
    """A depth planner file of another kind or configuration."""


class DepthImageSizeError(ValueError):
    """A depth image that is not of the camera or the network input the planner expects."""


@dataclass(frozen=True)
class DepthPlannerConfig:
    """Inputs, architecture and plan representation of the depth planner f_theta."""

    camera_preset: str = "160x120"  # DepthCameraConfig.preset the images come from
    crop: tuple[int, int, int, int] = (0, 0, 0, 0)  # pixels cut (top, bottom, left, right)
    pool: int = 2  # min-pooling block (pixels) after the crop
    max_depth: float = 5.0  # m, no return and farther read as this
    channels: tuple[int, int, int, int] = (16, 32, 64, 64)
    kernels: tuple[int, int, int, int] = (5, 3, 3, 3)
    hidden: tuple[int, int] = (256, 256)
    num_control_points: int = 13  # 10 segments, as the 3D Ego-Planner decoder
    knot_span: float = PLAN_DURATION / 10  # s
    max_speed: float = QUADROTOR.max_velocity  # m/s, scale of the velocity control points
    max_acceleration: float = QUADROTOR.max_acceleration  # m/s^2, scale of a(0)
    angular_velocity_scale: float = 1.0  # rad/s
    local_goal_distance: float = QUADROTOR_LOCAL_GOAL_DISTANCE  # m

    def __post_init__(self) -> None:
        camera = self.camera  # raises on an unknown preset
        if len(self.crop) != 4 or min(self.crop) < 0:
            raise ValueError(f"DepthPlannerConfig.crop must be 4 pixels >= 0, got {self.crop}")
        top, bottom, left, right = self.crop
        height, width = camera.height - top - bottom, camera.width - left - right
        if self.pool < 1 or height < self.pool or width < self.pool:
            raise ValueError(
                f"DepthPlannerConfig: crop {self.crop} and pool {self.pool} leave no image "
                f"of the {camera.width} x {camera.height} camera"
            )
        if height % self.pool or width % self.pool:
            raise ValueError(
                f"DepthPlannerConfig: the cropped {width} x {height} image is not a whole "
                f"number of {self.pool}-pixel blocks"
            )
        if len(self.channels) != 4 or len(self.kernels) != 4 or len(self.hidden) != 2:
            raise ValueError("DepthPlannerConfig needs 4 channels, 4 kernels and 2 hidden sizes")
        bspline.duration(self.num_control_points, self.knot_span)  # validates both
        for name in ("max_depth", "max_speed", "max_acceleration", "angular_velocity_scale"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"DepthPlannerConfig.{name} must be > 0")
        if not self.local_goal_distance > 0.0:
            raise ValueError("DepthPlannerConfig.local_goal_distance must be > 0")

    @property
    def camera(self) -> DepthCameraConfig:
        """The camera the planner's images come from."""
        return DepthCameraConfig.preset(self.camera_preset)

    @property
    def input_shape(self) -> tuple[int, int]:
        """(h, w) of the network's depth input."""
        top, bottom, left, right = self.crop
        camera = self.camera
        return (
            (camera.height - top - bottom) // self.pool,
            (camera.width - left - right) // self.pool,
        )

    @property
    def duration(self) -> float:
        """Time (s) the output spline covers."""
        return bspline.duration(self.num_control_points, self.knot_span)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> DepthPlannerConfig:
        values = dict(values)
        for key in ("crop", "channels", "kernels", "hidden"):
            if key in values:
                values[key] = tuple(values[key])
        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"DepthPlannerConfig: unknown field(s) {sorted(unknown)}")
        return cls(**values)


def depth_network_input(
    depth: np.ndarray | torch.Tensor, config: DepthPlannerConfig
) -> torch.Tensor:
    """Camera depth images (H, W), (B, H, W) or (B, 1, H, W) in m (0 = no return) ->
    the network's input (B, 1, h, w) float32 in m: no return and beyond ``max_depth`` read
    ``max_depth``, then ``crop`` and ``pool`` (block minimum). A wrong size is a
    :class:`DepthImageSizeError` naming the camera's."""
    camera = config.camera
    image = torch.as_tensor(depth, dtype=torch.float32)
    expected = (camera.height, camera.width)
    if image.ndim == 2:
        image = image[None, None]
    elif image.ndim == 3:
        image = image[:, None]
    if image.ndim != 4 or image.shape[1] != 1 or tuple(image.shape[2:]) != expected:
        raise DepthImageSizeError(
            f"depth image of shape {tuple(depth.shape)}: expected (H, W), (B, H, W) or "
            f"(B, 1, H, W) with H, W = {expected[0]}, {expected[1]} (camera preset "
            f"{config.camera_preset!r})"
        )
    image = torch.nan_to_num(image, nan=0.0, posinf=0.0, neginf=0.0)
    image = torch.where((image <= 0.0) | (image > config.max_depth), config.max_depth, image)
    top, bottom, left, right = config.crop
    image = image[:, :, top : image.shape[2] - bottom, left : image.shape[3] - right]
    if config.pool > 1:
        image = -functional.max_pool2d(-image, config.pool)
    return image.contiguous()


def quadrotor_local_goal(
    path_P: np.ndarray, lookahead: float = QUADROTOR_LOCAL_GOAL_DISTANCE
) -> np.ndarray:
    """(3,) the local goal in P: the point ``lookahead`` (m) along the polyline
    ``path_P`` (N, 3), which starts at the body, or its last point if it is shorter.

    Deployment passes ``[0, goal_P]``, the straight line to the global goal expressed in
    P; synthesis the same line to the recorded flight's goal (or the plan's positions).
    """
    path_P = np.asarray(path_P, dtype=float)
    if path_P.ndim != 2 or path_P.shape[1] != 3 or len(path_P) < 1:
        raise ValueError(f"quadrotor_local_goal: path must have shape (N, 3), got {path_P.shape}")
    steps = np.linalg.norm(np.diff(path_P, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    if along[-1] <= lookahead:
        return path_P[-1].copy()
    i = int(np.searchsorted(along, lookahead, side="right")) - 1
    fraction = (lookahead - along[i]) / steps[i]
    return path_P[i] + fraction * (path_P[i + 1] - path_P[i])


def spline_samples(
    control_points: torch.Tensor, times: np.ndarray, knot_span: float, derivative: int = 0
) -> torch.Tensor:
    """(B, n, 3) control points -> (B, T, 3) the spline's ``derivative`` at ``times`` (s)."""
    matrix = bspline.sample_matrix(times, control_points.shape[-2], knot_span, derivative)
    return torch.as_tensor(matrix, dtype=control_points.dtype) @ control_points


def _conv_size(size: int, kernel: int) -> int:
    return (size + 2 * (kernel // 2) - kernel) // 2 + 1


class DepthPlanner(nn.Module):
    """f_theta: (depth (B, 1, h, w) m, goal (B, 3) m, v (B, 3) m/s, omega (B, 3) rad/s),
    all in P, -> control points (B, n, 3) in P (knot span ``config.knot_span``)."""

    def __init__(self, config: DepthPlannerConfig = DepthPlannerConfig()) -> None:  # noqa: B008
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        height, width = config.input_shape
        channels = 1
        for out, kernel in zip(config.channels, config.kernels, strict=True):
            layers += [nn.Conv2d(channels, out, kernel, stride=2, padding=kernel // 2)]
            layers += [nn.LeakyReLU()]
            channels, height, width = out, _conv_size(height, kernel), _conv_size(width, kernel)
        self.convolutions = nn.Sequential(*layers, nn.Flatten())
        n = config.num_control_points
        first, second = config.hidden
        self.head = nn.Sequential(
            nn.Linear(channels * height * width + 9, first),
            nn.LeakyReLU(),
            nn.Linear(first, second),
            nn.LeakyReLU(),
            nn.Linear(second, 3 * (n - 2)),  # a(0) and n - 3 velocity control points
        )
        # Q0..Q2 = start @ [p0, v0, a0] with p0 = 0.
        start = torch.as_tensor(bspline.start_matrix(config.knot_span), dtype=torch.float32)
        self.register_buffer("start", start, persistent=False)

    def forward(
        self,
        depth: torch.Tensor,
        goal: torch.Tensor,
        velocity: torch.Tensor,
        angular_velocity: torch.Tensor,
    ) -> torch.Tensor:
        c = self.config
        expected = c.input_shape
        if depth.ndim != 4 or depth.shape[1] != 1 or tuple(depth.shape[2:]) != expected:
            raise DepthImageSizeError(
                f"DepthPlanner: depth input of shape {tuple(depth.shape)}, expected "
                f"(B, 1, {expected[0]}, {expected[1]}) from depth_network_input"
            )
        batch = depth.shape[0]
        for name, value in (("goal", goal), ("velocity", velocity), ("omega", angular_velocity)):
            if tuple(value.shape) != (batch, 3):
                raise ValueError(f"DepthPlanner: {name} must have shape ({batch}, 3)")
        features = self.convolutions(depth / c.max_depth)
        state = torch.cat(
            [
                goal / c.local_goal_distance,
                velocity / c.max_speed,
                angular_velocity / c.angular_velocity_scale,
            ],
            dim=1,
        )
        out = self.head(torch.cat([features, state], dim=1)).reshape(batch, -1, 3)
        acceleration = c.max_acceleration * out[:, 0]
        start_state = torch.stack([torch.zeros_like(velocity), velocity, acceleration], dim=1)
        first = self.start @ start_state  # (B, 3, 3)
        steps = c.knot_span * c.max_speed * out[:, 1:]  # Q_{k+1} - Q_k, k = 2 .. n - 2
        rest = first[:, 2:3] + torch.cumsum(steps, dim=1)
        return torch.cat([first, rest], dim=1)


def save_depth_planner(path: str | os.PathLike, planner: DepthPlanner, provenance: dict) -> None:
    atomic_torch_save(
        Path(path),
        {
            "format": DEPTH_PLANNER_FORMAT,
            "config": planner.config.to_dict(),
            "state_dict": planner.state_dict(),
            "provenance": provenance,
        },
    )


def is_depth_planner_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a torch file in the depth planner's format (nothing else is
    checked: :func:`load_depth_planner` does that)."""
    try:
        payload = torch.load(path, weights_only=False, map_location="cpu")
    except Exception:  # noqa: BLE001 - torch raises many types for a foreign file
        return False
    return isinstance(payload, dict) and payload.get("format") == DEPTH_PLANNER_FORMAT


def load_depth_planner(
    path: str | os.PathLike, expected: DepthPlannerConfig | None = None
) -> tuple[DepthPlanner, dict]:
    """Load a depth planner file (eval mode) and its provenance. Another kind of file, or
    one whose configuration differs from ``expected`` (when given), is a
    :class:`DepthPlannerFileError` naming the fields."""
    payload = load_torch_artefact(
        path, DEPTH_PLANNER_FORMAT, "depth planner", DepthPlannerFileError
    )
    try:
        config = DepthPlannerConfig.from_dict(payload["config"])
    except (TypeError, ValueError) as error:
        raise DepthPlannerFileError(f"{path}: stored configuration is invalid ({error})") from error
    if expected is not None and config != expected:
        differing = [
            f"{f.name}={getattr(config, f.name)!r} (expected {getattr(expected, f.name)!r})"
            for f in fields(config)
            if getattr(config, f.name) != getattr(expected, f.name)
        ]
        raise DepthPlannerFileError(
            f"{path}: a depth planner of another configuration: {', '.join(differing)}"
        )
    planner = DepthPlanner(config)
    try:
        planner.load_state_dict(payload["state_dict"])
    except RuntimeError as error:
        raise DepthPlannerFileError(
            f"{path}: weights do not fit the depth planner architecture stored with them ({error})"
        ) from error
    planner.eval()
    return planner, payload.get("provenance", {})
