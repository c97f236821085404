"""Training-data synthesis (LfLH Alg. 1, lines 5-12): plans + learned hallucination -> scans.

For every plan p the hallucinator g_psi* samples ``sets_per_plan`` obstacle sets; each set
gets ``random_obstacles`` extra obstacles whose distance to the plan grows with its
velocity (centres within ``random_radius`` of the robot over +-135 deg, semi-axes
U[0.2, 0.5] m, kept out of a sector ahead of length |v| x ``random_keep_out_time``, as in
the authors' code); a set is dropped if any obstacle comes within ``clearance`` of p.
The scan the robot would have seen at p's start is rendered with the LiDAR's own ray
caster (``lflh_drake.geometry.scan_from_pose``).

Training-set schema (``DIR/training_set.npz``, written by ``lflh synthesize``):

==================  ==============  ======================================================
key                 shape           meaning
==================  ==============  ======================================================
``scans``           (S, 720) f4     ranges (m) from the plan's start pose, beams right to
                                    left
``local_goals``     (S, 2) f4       the first plan point more than ``goal_distance`` from
                                    the start, in the robot frame (m)
``velocities``      (S, 2) f4       current (v, omega) at the plan's start
``actions``         (S, 2) f4       the plan's first action (v_1, omega_1)
``plan_index``      (S,) i8         which plan each sample came from
``obstacle_centers`` (S, K, 2) f4   every obstacle of the set (robot frame)
``obstacle_semi_axes`` (S, K, 2) f4
``range_max``       ()              the range scans were rendered with
``settings``        () str          JSON of the synthesis settings
==================  ==============  ======================================================
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lflh_drake.geometry import Obstacles2D, scan_from_pose, signed_distance_to_obstacles
from lflh_drake.planner.local_goal import LOCAL_GOAL_DISTANCE, local_goal_on_path
from lflh_drake.robots import JACKAL, JackalConfig, LidarConfig


@dataclass(frozen=True)
class SynthesisConfig:
    """Settings of the synthesis; the paper's and the authors' values are the defaults."""

    sets_per_plan: int = 10
    random_obstacles: int = 5
    random_radius: float = 3.0  # m
    random_half_angle: float = np.deg2rad(135.0)  # rad
    random_semi_axes: tuple[float, float] = (0.2, 0.5)  # m
    random_keep_out_time: float = 1.0  # s: the sector ahead is |v| x this long
    random_keep_out_half_angle: float = np.deg2rad(60.0)  # rad
    random_attempts: int = 20
    clearance: float = 0.5  # m
    range_max: float = 2.5  # m, scans rendered and clipped to this (authors: 2.5 m)
    goal_distance: float = LOCAL_GOAL_DISTANCE  # m (the deployment's local goal)
    # The plan sample taken as the first action (v_1, omega_1): 0.1 s ahead, a control
    # period plus the plant's tracking lag. Measured on BARN worlds 0:300:30 (challenge),
    # 0.1 s gave success 0.6 / score 0.27 against 0.4 / 0.14 for 0.5 s ahead.
    action_index: int = 5

    def to_dict(self) -> dict:
        return asdict(self)


def plan_local_goal(plan: np.ndarray, distance: float) -> np.ndarray:
    """The local goal of a (N, 5) plan in its own (robot) frame: the deployment's
    :func:`~lflh_drake.planner.local_goal.local_goal_on_path` with the plan as the path and
    the robot at its start, so f_theta trains on the goal it is given at run time."""
    return local_goal_on_path(plan[:, :2], np.zeros(3), distance)


def sample_random_obstacles(
    plan: np.ndarray, config: SynthesisConfig, rng: np.random.Generator
) -> Obstacles2D:
    """Extra obstacles around the robot, kept out of the sector its speed will sweep and
    off the plan; fewer than asked if the attempts run out."""
    speed = abs(plan[0, 3])
    keep_out = speed * config.random_keep_out_time
    low, high = config.random_semi_axes
    centers, axes = [], []
    for _ in range(config.random_obstacles):
        for _ in range(config.random_attempts):
            radius = config.random_radius * np.sqrt(rng.uniform(0.04, 1.0))
            angle = rng.uniform(-config.random_half_angle, config.random_half_angle)
            semi_axes = rng.uniform(low, high, size=2)
            center = radius * np.array([np.cos(angle), np.sin(angle)])
            in_sector = (
                radius < keep_out + semi_axes.max()
                and abs(angle) < config.random_keep_out_half_angle
            )
            if in_sector:
                continue
            candidate = Obstacles2D.ellipses(center[None], semi_axes[None])
            if signed_distance_to_obstacles(plan[:, :2], candidate).min() >= config.clearance:
                centers.append(center)
                axes.append(semi_axes)
                break
    if not centers:
        return Obstacles2D.empty()
    return Obstacles2D.ellipses(np.array(centers), np.array(axes))


@dataclass
class SynthesisResult:
    scans: np.ndarray
    local_goals: np.ndarray
    velocities: np.ndarray
    actions: np.ndarray
    plan_index: np.ndarray
    obstacle_centers: np.ndarray
    obstacle_semi_axes: np.ndarray
    dropped_sets: int


def synthesize_plan(
    plan: np.ndarray,
    hallucinated_centers: np.ndarray,
    hallucinated_semi_axes: np.ndarray,
    config: SynthesisConfig,
    rng: np.random.Generator,
    robot: JackalConfig = JACKAL,
) -> list[tuple[np.ndarray, Obstacles2D]]:
    """Samples of one plan: (scan, obstacles) for each valid set.

    ``hallucinated_centers``/``semi_axes``: (sets, K, 2) sets sampled from g_psi.
    """
    lidar = LidarConfig(
        num_beams=robot.lidar.num_beams,
        angle_min=robot.lidar.angle_min,
        angle_max=robot.lidar.angle_max,
        range_min=robot.lidar.range_min,
        range_max=config.range_max,
        p_BS=robot.lidar.p_BS,
    )
    samples = []
    for centers, semi_axes in zip(hallucinated_centers, hallucinated_semi_axes, strict=True):
        hallucinated = Obstacles2D.ellipses(centers, semi_axes)
        if signed_distance_to_obstacles(plan[:, :2], hallucinated).min() < config.clearance:
            continue
        obstacles = Obstacles2D.concatenate(
            [hallucinated, sample_random_obstacles(plan, config, rng)]
        )
        samples.append((scan_from_pose(np.zeros(3), lidar, obstacles), obstacles))
    return samples
