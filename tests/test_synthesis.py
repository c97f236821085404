"""Training-data synthesis: the clearance filter, random obstacles, rendered scans."""

from dataclasses import replace

import numpy as np
import pytest

from lflh_drake.geometry import Obstacles2D, scan_from_pose, signed_distance_to_obstacles
from lflh_drake.robots import JACKAL, LidarConfig
from lflh_drake.synthesis import (
    SYNTHESIS_PRESETS,
    SynthesisConfig,
    action_index_for_lead,
    clear_of_plan,
    footprint_hits,
    plan_local_goal,
    random_obstacle_clearance,
    sample_random_obstacles,
    synthesis_config_from_args,
    synthesize_plan,
)


def _straight_plan(speed=1.0):
    t = np.arange(125) * 0.02
    plan = np.zeros((125, 5))
    plan[:, 0], plan[:, 3] = speed * t, speed
    return plan


def test_local_goal_is_the_first_point_far_enough_along_the_plan():
    plan = _straight_plan(1.0)  # 0.02 m per sample
    goal = plan_local_goal(plan, 1.5)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(plan[:, :2], axis=0).T))])
    np.testing.assert_allclose(goal, plan[np.flatnonzero(arc >= 1.5)[0], :2])
    assert 1.5 - 1e-9 <= goal[0] <= 1.52 + 1e-9 and goal[1] == 0.0
    np.testing.assert_allclose(plan_local_goal(plan, 10.0), plan[-1, :2])


def test_filter_drops_sets_that_come_within_the_clearance():
    plan = _straight_plan()
    config = SynthesisConfig(random_obstacles=0)
    rng = np.random.default_rng(0)
    # Set 0: discs 0.8 m either side (surface 0.5 m away); set 1: one disc on the plan.
    centers = np.array([[[1.0, 0.81], [1.0, -0.81]], [[1.0, 0.81], [1.2, 0.1]]])
    semi_axes = np.full((2, 2, 2), 0.3)
    samples = synthesize_plan(plan, centers, semi_axes, config, rng)
    assert len(samples) == 1
    scan, obstacles = samples[0]
    np.testing.assert_allclose(obstacles.centers, centers[0])
    assert signed_distance_to_obstacles(plan[:, :2], obstacles).min() >= config.clearance
    # The scan is the LiDAR's rendering from the plan's start, clipped to range_max.
    lidar = LidarConfig(range_max=config.range_max)
    np.testing.assert_allclose(scan, scan_from_pose(np.zeros(3), lidar, obstacles))
    assert scan.max() <= config.range_max and scan.shape == (JACKAL.lidar.num_beams,)


def test_random_obstacles_keep_clear_of_the_plan_and_the_sector_ahead():
    config = SynthesisConfig()
    rng = np.random.default_rng(1)
    for speed in (0.5, 2.0):
        plan = _straight_plan(speed)
        for _ in range(20):
            extra = sample_random_obstacles(plan, config, rng)
            assert len(extra) <= config.random_obstacles
            if len(extra) == 0:
                continue
            assert signed_distance_to_obstacles(plan[:, :2], extra).min() >= config.clearance
            radius = np.linalg.norm(extra.centers, axis=1)
            angle = np.abs(np.arctan2(extra.centers[:, 1], extra.centers[:, 0]))
            in_sector = (radius < speed * 1.0 + extra.semi_axes.max(axis=1)) & (
                angle < config.random_keep_out_half_angle
            )
            assert not in_sector.any()
            assert np.all(radius <= config.random_radius + 1e-9)
            assert np.all(angle <= config.random_half_angle + 1e-9)


def test_random_obstacles_distance_grows_with_speed():
    config = SynthesisConfig()
    rng = np.random.default_rng(2)
    nearest = {}
    for speed in (0.2, 2.0):
        plan = _straight_plan(speed)
        ahead = []
        for _ in range(200):
            extra = sample_random_obstacles(plan, config, rng)
            front = np.abs(np.arctan2(extra.centers[:, 1], extra.centers[:, 0])) < np.deg2rad(30)
            ahead.extend(np.linalg.norm(extra.centers[front], axis=1))
        nearest[speed] = np.percentile(ahead, 5)
    assert nearest[2.0] > nearest[0.2] + 0.5
    assert isinstance(Obstacles2D.empty(), Obstacles2D)


def _outline_distance(poses, obstacles, footprint):
    """Smallest exact box-to-outline distance (m) over the poses (P, 3): 600 points per
    ellipse, each measured to the box at every pose as footprint.disc_distances does."""
    angle = np.linspace(0.0, 2 * np.pi, 600, endpoint=False)
    cos_yaw, sin_yaw = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    nearest = np.inf
    for centre, (a, b) in zip(obstacles.centers, obstacles.semi_axes, strict=True):
        outline = centre + np.stack([a * np.cos(angle), b * np.sin(angle)], axis=1)
        offset = outline[None] - poses[:, None, :2]
        along = cos_yaw * offset[..., 0] + sin_yaw * offset[..., 1]
        across = -sin_yaw * offset[..., 0] + cos_yaw * offset[..., 1]
        excess = np.stack([np.abs(along), np.abs(across)], -1) - 0.5 * np.asarray(footprint)
        gap = np.linalg.norm(np.maximum(excess, 0.0), axis=-1) + np.minimum(excess.max(-1), 0)
        nearest = min(nearest, gap.min())
    return nearest


def test_footprint_filter_on_hand_computed_gaps():
    config = SYNTHESIS_PRESETS["tight"]
    half_width = 0.5 * config.footprint[1]
    straight = _straight_plan(1.0)
    for gap, kept in ((config.clearance + 0.01, True), (config.clearance - 0.002, False)):
        disc = Obstacles2D.discs(np.array([[1.0, half_width + 0.3 + gap]]), 0.3)
        assert clear_of_plan(straight, disc, config, config.clearance) is kept
    # Turning in place through 90 deg: the padded box's corner sweeps a circle of radius
    # its half-diagonal; a disc on that circle 1 cm inside is hit, 1 cm outside is not.
    spin = np.zeros((125, 5))
    spin[:, 2] = np.linspace(0.0, np.pi / 2, 125)
    corner = np.hypot(*(0.5 * np.asarray(config.footprint) + config.clearance))
    direction = np.array([np.cos(np.deg2rad(80)), np.sin(np.deg2rad(80))])
    for offset, kept in ((0.01, True), (-0.01, False)):
        disc = Obstacles2D.discs(((corner + 0.2 + offset) * direction)[None], 0.2)
        assert clear_of_plan(spin, disc, config, config.clearance) is kept
        # The centre line is the origin alone: it keeps both at 0.3 m, the sweep unseen.
        assert clear_of_plan(spin, disc, SynthesisConfig(), 0.3)
    # A disc that covers the whole box is hit although its outline never enters it.
    assert footprint_hits(spin[:, :3], Obstacles2D.discs(np.zeros((1, 2)), 2.0), (0.5, 0.4), 0.0)


def test_footprint_filter_keeps_every_obstacle_outside_the_swept_box_and_margin():
    config = SYNTHESIS_PRESETS["tight"]
    rng = np.random.default_rng(3)
    t = np.arange(125) * 0.02
    plan = np.zeros((125, 5))  # an arc: v = 0.8 m/s, omega = 1 rad/s
    plan[:, 2] = t
    plan[:, 0], plan[:, 1] = 0.8 * np.sin(t), 0.8 * (1 - np.cos(t))
    plan[:, 3], plan[:, 4] = 0.8, 1.0
    centers = rng.uniform(-0.5, 2.0, size=(30, 4, 2))
    semi_axes = rng.uniform(0.1, 0.4, size=(30, 4, 2))
    samples = synthesize_plan(plan, centers, semi_axes, replace(config, random_obstacles=0), rng)
    assert 0 < len(samples) < 30  # the filter both keeps and drops sets here
    for _, obstacles in samples:
        assert _outline_distance(plan[:, :3], obstacles, config.footprint) > config.clearance
    # Every dropped set has an ellipse within the margin of some box (not dropped for less).
    kept = {tuple(o.centers.ravel()) for _, o in samples}
    for set_centers, set_axes in zip(centers, semi_axes, strict=True):
        if tuple(set_centers.ravel()) not in kept:
            dropped = Obstacles2D.ellipses(set_centers, set_axes)
            distance = _outline_distance(plan[:, :3], dropped, config.footprint)
            assert distance <= config.clearance + 0.01


def test_random_obstacles_reach_the_configured_distance_at_low_speed():
    config = SYNTHESIS_PRESETS["tight"]
    rng = np.random.default_rng(4)
    for speed in (0.1, 2.0):
        plan = _straight_plan(speed)
        lower = random_obstacle_clearance(config, speed)
        half_diagonal = np.hypot(*config.footprint) / 2
        nearest = []
        for _ in range(150):
            extra = sample_random_obstacles(plan, config, rng)
            for k in range(len(extra)):
                # Measured exactly only where a lower bound leaves it within 5 cm of `lower`.
                bound = np.hypot(*(plan[:, :2] - extra.centers[k]).T).min()
                if bound - extra.semi_axes[k].max() - half_diagonal > lower + 0.05:
                    continue
                single = Obstacles2D.ellipses(extra.centers[k : k + 1], extra.semi_axes[k : k + 1])
                nearest.append(_outline_distance(plan[:, :3], single, config.footprint))
        nearest = np.array(nearest)
        assert nearest.min() > lower  # as configured: never closer ...
        assert nearest.min() < lower + 0.03  # ... and the range's lower end is reached
    np.testing.assert_allclose(random_obstacle_clearance(config, 0.1), 0.05 + 0.25 * 0.05)
    np.testing.assert_allclose(random_obstacle_clearance(config, 3.0), 0.3)
    assert random_obstacle_clearance(SynthesisConfig(), 0.1) == SynthesisConfig().clearance


def test_synthesis_flags_pick_a_preset_and_override_it():
    from lflh_drake.cli import build_parser

    base = ["synthesize", "--plans", "p.npz", "--hallucinator", "jackal-2.0", "--out", "o"]
    args = build_parser().parse_args(base)
    assert synthesis_config_from_args(args) == SYNTHESIS_PRESETS["authors"] == SynthesisConfig()
    args = build_parser().parse_args(
        [*base, "--synthesis", "tight", "--random-clearance", "0.1", "0.4"]
    )
    config = synthesis_config_from_args(args, sets_per_plan=3)
    assert (config.filter, config.clearance) == ("footprint", 0.05)
    assert config.random_clearance == (0.1, 0.4) and config.sets_per_plan == 3
    assert config.to_dict()["random_clearance"] == (0.1, 0.4)  # recorded in the settings
    pipeline = build_parser().parse_args(
        ["pipeline", "--max-speed", "2.0", "--out", "o", "--synthesis-filter", "footprint"]
    )
    assert synthesis_config_from_args(pipeline).filter == "footprint"
    with pytest.raises(ValueError, match="filter"):
        SynthesisConfig(filter="box")
    with pytest.raises(ValueError, match="random_clearance"):
        SynthesisConfig(random_clearance=(-0.1, 0.3))


def test_action_lead_picks_the_plan_sample_that_many_seconds_ahead():
    from lflh_drake.cli import build_parser

    assert action_index_for_lead(0.1) == SynthesisConfig().action_index == 5
    assert action_index_for_lead(0.2) == 10 and action_index_for_lead(0.0) == 0
    for bad in (0.03, -0.02, 2.5, float("nan")):
        with pytest.raises(ValueError, match="--action-lead"):
            action_index_for_lead(bad)
    with pytest.raises(ValueError, match="action_index"):
        SynthesisConfig(action_index=125)
    base = ["synthesize", "--plans", "p.npz", "--hallucinator", "jackal-2.0", "--out", "o"]
    args = build_parser().parse_args([*base, "--action-lead", "0.2"])
    assert synthesis_config_from_args(args).action_index == 10


def test_training_set_actions_are_the_plans_samples_at_the_lead(tmp_path):
    from lflh_drake.datasets import save_plans
    from lflh_drake.diagrams.hallucination_synthesis import synthesize_training_set
    from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
    from lflh_drake.models import resolve_model

    dataset = run_collection(CollectionSettings(max_speed=2.0, minutes=0.2, seed=5, stride=50))
    plans_path = tmp_path / "plans.npz"
    save_plans(plans_path, dataset)
    config = SynthesisConfig(sets_per_plan=1, action_index=action_index_for_lead(0.2))
    out = synthesize_training_set(
        plans_path, resolve_model("jackal-2.0", "hallucinator"), tmp_path / "set", config, workers=1
    )
    training_set = np.load(out)
    chosen = dataset.plans[training_set["plan_index"]]
    np.testing.assert_allclose(training_set["actions"], chosen[:, 10, 3:5], rtol=1e-6)
    np.testing.assert_allclose(training_set["velocities"], chosen[:, 0, 3:5], rtol=1e-6)
    # a lead that differs from the default changes the labels wherever the plan accelerates
    assert np.abs(chosen[:, 10, 3:5] - chosen[:, 5, 3:5]).max() > 1e-3
