"""Training-data synthesis (LfLH Alg. 1, lines 5-12): plans + learned hallucination -> scans.

For every plan p the hallucinator g_psi* samples ``sets_per_plan`` obstacle sets; each set
gets ``random_obstacles`` extra obstacles whose distance to the plan grows with its
velocity (centres within ``random_radius`` of the robot over +-135 deg, semi-axes
U[0.2, 0.5] m, kept out of a sector ahead of length |v| x ``random_keep_out_time``, as in
the authors' code); a set is dropped if any obstacle comes within ``clearance`` of p.

Two filters measure "within": ``filter="centre"`` (the authors') takes the distance from
p's centre line, ``filter="footprint"`` asks that no obstacle point lie in the robot's box
(``footprint``) padded by the clearance at any pose of p: the robot fits with that margin.
``random_clearance`` = (at rest, at ``random_clearance_speed``) lets the random obstacles
come closer than ``clearance`` where p is slow (linear in |v_0|, held above that speed);
None keeps ``clearance`` at every speed. :data:`SYNTHESIS_PRESETS` names the settings.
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

import argparse
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from lflh_drake.datasets.jackal import PLAN_DT, PLAN_LENGTH
from lflh_drake.footprint import contains_points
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
    clearance: float = 0.5  # m, measured as ``filter`` says
    filter: str = "centre"  # "centre": from the plan's centre line; "footprint": the box's
    footprint: tuple[float, float] = JACKAL.footprint  # m (length, width), filter="footprint"
    # m, the random obstacles' lower distance (at rest, at random_clearance_speed); None:
    # ``clearance`` at every speed (the authors').
    random_clearance: tuple[float, float] | None = None
    random_clearance_speed: float = 2.0  # m/s
    range_max: float = 2.5  # m, scans rendered and clipped to this (authors: 2.5 m)
    goal_distance: float = LOCAL_GOAL_DISTANCE  # m (the deployment's local goal)
    # The plan sample taken as the first action (v_1, omega_1): 0.1 s ahead, a control
    # period plus the plant's tracking lag. Measured on BARN worlds 0:300:30 (challenge),
    # 0.1 s gave success 0.6 / score 0.27 against 0.4 / 0.14 for 0.5 s ahead. A loop with
    # a sensor-to-wheel delay acts that much later (``--action-lead``).
    action_index: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.action_index, int) and 0 <= self.action_index < PLAN_LENGTH):
            raise ValueError(
                f"SynthesisConfig.action_index must be an integer in [0, {PLAN_LENGTH}), "
                f"got {self.action_index!r}"
            )
        if self.filter not in FILTERS:
            raise ValueError(
                f"SynthesisConfig.filter must be one of {FILTERS}, got {self.filter!r}"
            )
        if not self.clearance >= 0.0:
            raise ValueError(f"SynthesisConfig.clearance must be >= 0 m, got {self.clearance}")
        if self.random_clearance is not None and (
            len(self.random_clearance) != 2 or min(self.random_clearance) < 0.0
        ):
            raise ValueError(
                "SynthesisConfig.random_clearance must be None or (at rest, at speed) >= 0 m, "
                f"got {self.random_clearance}"
            )
        if not self.random_clearance_speed > 0.0:
            raise ValueError(
                "SynthesisConfig.random_clearance_speed must be > 0 m/s, "
                f"got {self.random_clearance_speed}"
            )

    def to_dict(self) -> dict:
        return asdict(self)


FILTERS = ("centre", "footprint")

SYNTHESIS_PRESETS: dict[str, SynthesisConfig] = {
    # The paper's and the authors' synthesis: 0.5 m of air around the centre line.
    "authors": SynthesisConfig(),
    # BARN's gaps: the outer box padded by 5 cm must fit, and random obstacles come to
    # 5 cm of it at rest, 0.3 m at 2 m/s (0.3 m past the box's side is about the
    # authors' 0.5 m from the centre line).
    "tight": SynthesisConfig(filter="footprint", clearance=0.05, random_clearance=(0.05, 0.3)),
}
"""Named synthesis settings (``lflh synthesize --synthesis``, ``lflh pipeline``)."""

# m, spacing of the points an ellipse's outline is tested at; the box is padded by half
# of it so the test never passes an ellipse that reaches the padded box between points.
_OUTLINE_SPACING = 0.01


def random_obstacle_clearance(config: SynthesisConfig, speed: float) -> float:
    """The random obstacles' lower distance (m) to a plan that starts at ``speed`` (m/s)."""
    if config.random_clearance is None:
        return config.clearance
    at_rest, at_speed = config.random_clearance
    return at_rest + (at_speed - at_rest) * min(abs(speed) / config.random_clearance_speed, 1.0)


def _ellipse_outline(obstacles: Obstacles2D, index: int, spacing: float) -> np.ndarray:
    """(n, 2) points on ellipse ``index``'s boundary, at most ``spacing`` apart (arc)."""
    a, b = obstacles.semi_axes[index]
    count = max(8, math.ceil(2.0 * math.pi * max(a, b) / spacing))
    angle = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    rotation = obstacles.rotations[index]
    local = np.stack([a * np.cos(angle), b * np.sin(angle)], axis=1)
    cos_rot, sin_rot = math.cos(rotation), math.sin(rotation)
    R = np.array([[cos_rot, -sin_rot], [sin_rot, cos_rot]])
    return obstacles.centers[index] + local @ R.T


def footprint_hits(
    poses: np.ndarray,
    obstacles: Obstacles2D,
    footprint: tuple[float, float],
    margin: float,
) -> np.ndarray:
    """(K,) whether each ellipse comes within ``margin`` of the box swept along ``poses``.

    The swept box is the footprint padded by ``margin`` on every side at each pose (x, y,
    yaw) of ``poses`` (P, 3), as the safety check pads it (a plan's poses are 0.02 s
    apart: at most 4 cm at 2 m/s). An ellipse hits if its outline
    (points :data:`_OUTLINE_SPACING` apart, the box padded by half of that more) enters a
    box or a box's centre lies inside it (the ellipse covers the box). Conservative: it
    may flag an ellipse up to half the spacing farther than ``margin``, never miss one.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    padding = margin + 0.5 * _OUTLINE_SPACING
    reach = math.hypot(*(0.5 * np.asarray(footprint, dtype=float) + padding))
    hits = np.zeros(len(obstacles), dtype=bool)
    for k in range(len(obstacles)):
        near = (
            np.hypot(*(poses[:, :2] - obstacles.centers[k]).T)
            <= reach + obstacles.semi_axes[k].max()
        )
        if not near.any():
            continue
        single = Obstacles2D(
            obstacles.centers[k : k + 1],
            obstacles.semi_axes[k : k + 1],
            obstacles.rotations[k : k + 1],
        )
        covered = signed_distance_to_obstacles(poses[near, :2], single) <= 0.0
        outline = _ellipse_outline(obstacles, k, _OUTLINE_SPACING)
        hits[k] = covered.any() or contains_points(outline, poses[near], footprint, padding).any()
    return hits


def clear_of_plan(
    plan: np.ndarray, obstacles: Obstacles2D, config: SynthesisConfig, clearance: float
) -> bool:
    """Whether every obstacle keeps ``clearance`` (m) from the (N, 5) plan, measured as
    ``config.filter`` says (centre line or swept footprint)."""
    if len(obstacles) == 0:
        return True
    if config.filter == "footprint":
        return not footprint_hits(plan[:, :3], obstacles, config.footprint, clearance).any()
    return bool(signed_distance_to_obstacles(plan[:, :2], obstacles).min() >= clearance)


def add_synthesis_arguments(parser: argparse.ArgumentParser) -> None:
    """``--synthesis PRESET`` and the flags that override its filter and clearances."""
    parser.add_argument(
        "--synthesis",
        default="authors",
        choices=list(SYNTHESIS_PRESETS),
        help="synthesis settings: authors (0.5 m from the centre line) or tight (default authors)",
    )
    parser.add_argument(
        "--synthesis-filter",
        default=None,
        choices=FILTERS,
        help="measure obstacle distance from the plan's centre line or its swept footprint",
    )
    parser.add_argument(
        "--synthesis-clearance", type=float, default=None, metavar="M", help="filter distance"
    )
    parser.add_argument(
        "--random-clearance",
        type=float,
        nargs=2,
        default=None,
        metavar=("AT_REST", "AT_SPEED"),
        help="random obstacles' lower distance (m) at rest and at 2 m/s",
    )
    parser.add_argument(
        "--action-lead",
        type=float,
        default=None,
        metavar="S",
        help=f"how far along the plan its action is taken (s, a multiple of {PLAN_DT:g}; "
        "default 0.1): a control period plus the plant's lag, plus the loop's delay",
    )


def action_index_for_lead(lead: float) -> int:
    """The plan sample ``lead`` seconds after its start; a multiple of the plan's dt."""
    index = round(lead / PLAN_DT) if math.isfinite(lead) else -1
    if not (abs(index * PLAN_DT - lead) < 1e-9 and index >= 0):
        raise ValueError(f"--action-lead must be a multiple of {PLAN_DT:g} s >= 0, got {lead}")
    if index >= PLAN_LENGTH:
        raise ValueError(
            f"--action-lead must be shorter than a plan ({PLAN_LENGTH * PLAN_DT:g} s), got {lead}"
        )
    return index


def synthesis_config_from_args(args: argparse.Namespace, **fields: object) -> SynthesisConfig:
    """The preset ``args.synthesis`` with the flags of :func:`add_synthesis_arguments`
    and ``fields`` (e.g. sets_per_plan) replaced."""
    overrides = {
        "filter": args.synthesis_filter,
        "clearance": args.synthesis_clearance,
        "random_clearance": None if args.random_clearance is None else tuple(args.random_clearance),
        "action_index": (
            None if args.action_lead is None else action_index_for_lead(args.action_lead)
        ),
    }
    overrides = {name: value for name, value in overrides.items() if value is not None}
    return replace(SYNTHESIS_PRESETS[args.synthesis], **overrides, **fields)


def plan_local_goal(plan: np.ndarray, distance: float) -> np.ndarray:
    """The local goal of a (N, 5) plan in its own (robot) frame: the deployment's
    :func:`~lflh_drake.planner.local_goal.local_goal_on_path` with the plan as the path and
    the robot at its start, so f_theta trains on the goal it is given at run time."""
    return local_goal_on_path(plan[:, :2], np.zeros(3), distance)


def sample_random_obstacles(
    plan: np.ndarray, config: SynthesisConfig, rng: np.random.Generator
) -> Obstacles2D:
    """Extra obstacles around the robot, kept out of the sector its speed will sweep and
    :func:`random_obstacle_clearance` off the plan; fewer than asked if the attempts run
    out."""
    speed = abs(plan[0, 3])
    keep_out = speed * config.random_keep_out_time
    clearance = random_obstacle_clearance(config, speed)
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
            if clear_of_plan(plan, candidate, config, clearance):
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
        if not clear_of_plan(plan, hallucinated, config, config.clearance):
            continue
        obstacles = Obstacles2D.concatenate(
            [hallucinated, sample_random_obstacles(plan, config, rng)]
        )
        samples.append((scan_from_pose(np.zeros(3), lidar, obstacles), obstacles))
    return samples
