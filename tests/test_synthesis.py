"""Training-data synthesis: the clearance filter, random obstacles, rendered scans."""

import numpy as np

from lflh_drake.geometry import Obstacles2D, scan_from_pose, signed_distance_to_obstacles
from lflh_drake.robots import JACKAL, LidarConfig
from lflh_drake.synthesis import (
    SynthesisConfig,
    plan_local_goal,
    sample_random_obstacles,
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
