"""The occupancy grid: distance transform, inflation, and integrating LiDAR scans."""

import numpy as np
import pytest

from lflh_drake.navigation.costmap import (
    OccupancyGrid,
    OccupancyGridConfig,
    distance_transform,
    scan_endpoints,
)
from lflh_drake.robots import JACKAL, LidarConfig

LIDAR = JACKAL.lidar


def brute_force_distance(occupied, resolution, cap):
    cells = np.argwhere(occupied)
    grid = np.stack(np.meshgrid(*map(np.arange, occupied.shape), indexing="ij"), axis=-1)
    if cells.size == 0:
        return np.full(occupied.shape, cap)
    squared = np.sum((grid[:, :, None, :] - cells[None, None]) ** 2, axis=-1).min(axis=-1)
    return np.minimum(np.sqrt(squared) * resolution, cap)


def test_distance_transform_by_hand():
    occupied = np.zeros((10, 12), dtype=bool)
    occupied[2, 3] = True
    distance = distance_transform(occupied, 0.1, 1.0)
    assert distance[2, 3] == 0.0
    assert distance[2, 6] == pytest.approx(0.3)  # three cells along y
    assert distance[5, 7] == pytest.approx(0.5)  # a 3-4-5 triangle
    assert distance[9, 11] == pytest.approx(1.0)  # sqrt(49 + 64) cells, capped at 1 m


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distance_transform_is_exact_up_to_the_cap(seed):
    rng = np.random.default_rng(seed)
    occupied = rng.random((37, 29)) < 0.02
    np.testing.assert_allclose(
        distance_transform(occupied, 0.05, 0.6), brute_force_distance(occupied, 0.05, 0.6)
    )


def test_distance_transform_of_an_empty_grid_reads_the_cap():
    np.testing.assert_array_equal(
        distance_transform(np.zeros((4, 5), dtype=bool), 0.1, 0.7), np.full((4, 5), 0.7)
    )


def test_distance_transform_rejects_bad_input():
    with pytest.raises(ValueError, match="occupied"):
        distance_transform(np.zeros((3, 3)), 0.1, 1.0)
    with pytest.raises(ValueError, match="resolution"):
        distance_transform(np.zeros((3, 3), dtype=bool), 0.0, 1.0)


def test_default_grid_covers_barn():
    grid = OccupancyGrid()
    assert grid.shape == (160, 320)
    np.testing.assert_allclose(grid.origin, [-6.0, -1.0])
    # Start, goal and both ends of the field fall inside.
    cells = grid.world_to_cell([[-2.25, 3.0], [-2.25, 13.0], [-4.5, 5.1], [0.0, 9.6]])
    assert np.all(grid.in_bounds(cells))


def test_cells_and_world_points_round_trip():
    grid = OccupancyGrid()
    cells = grid.world_to_cell([[-6.0, -1.0], [-5.951, -0.949], [1.999, 14.999]])
    np.testing.assert_array_equal(cells, [[0, 0], [0, 1], [159, 319]])
    np.testing.assert_allclose(
        grid.cell_to_world([[0, 0], [3, 4]]), [[-5.975, -0.975], [-5.825, -0.775]]
    )
    centres = grid.cell_to_world(np.array([[10, 20], [100, 300]]))
    np.testing.assert_array_equal(grid.world_to_cell(centres), [[10, 20], [100, 300]])


def test_inflation_radius_by_hand():
    grid = OccupancyGrid(
        OccupancyGridConfig(x_range=(0.0, 2.0), y_range=(0.0, 2.0), resolution=0.1)
    )
    grid.mark_occupied([[1.05, 1.05]])  # the centre of cell (10, 10)
    inflated = grid.inflated(0.3)
    # Cells whose centre lies within 3 cells: the 29 lattice points of a radius-3 disc.
    assert inflated.sum() == 29
    assert inflated[13, 10] and inflated[10, 7] and not inflated[13, 11]
    assert inflated[12, 12] and not inflated[13, 13]  # sqrt(8) < 3 < sqrt(18)


def test_is_free_counts_unknown_and_outside_as_free():
    grid = OccupancyGrid()
    grid.mark_occupied([[0.0, 5.0]])
    np.testing.assert_array_equal(
        grid.is_free([[0.0, 5.0], [0.1, 5.0], [-20.0, 5.0]]), [False, True, True]
    )


def test_occupied_points_in_a_box():
    grid = OccupancyGrid()
    grid.mark_occupied([[0.01, 5.01], [1.01, 5.01], [-3.0, 2.0]])
    points = grid.occupied_points([-0.5, 4.5], [0.5, 5.5])
    np.testing.assert_allclose(points, [[0.025, 5.025]])


def wall_scan(lidar: LidarConfig, distance: float) -> np.ndarray:
    """A wall across x = distance in the sensor frame, seen by the beams within +-45 deg."""
    angles = lidar.beam_angles
    ranges = np.full(lidar.num_beams, lidar.range_max)
    front = np.abs(angles) < np.pi / 4
    ranges[front] = distance / np.cos(angles[front])
    return ranges


def test_scan_endpoints_world_frame_by_hand():
    # Body at (1, 2) facing +y: the sensor sits 0.055 m further along +y.
    X_WB = np.array([1.0, 2.0, np.pi / 2])
    ranges = np.full(LIDAR.num_beams, LIDAR.range_max)
    ranges[0] = 2.0  # beam 0 points -135 deg from the heading
    ranges[-1] = LIDAR.range_min  # the sensor inside an obstacle: not a hit
    p_WE, hit = scan_endpoints(X_WB, ranges, LIDAR)
    angle = np.pi / 2 - 3 * np.pi / 4
    np.testing.assert_allclose(p_WE[0], [1.0 + 2.0 * np.cos(angle), 2.055 + 2.0 * np.sin(angle)])
    assert hit[0] and not hit[-1] and not hit[1]


def test_wall_scan_marks_the_wall_occupied_and_the_space_before_it_free():
    grid = OccupancyGrid()
    X_WB = np.array([-2.0, 3.0, 0.0])  # facing +x; the sensor at x = -1.945
    grid.update_from_scan(X_WB, wall_scan(LIDAR, 1.5), LIDAR)
    occupied = grid.occupied()
    wall_x = -1.945 + 1.5
    # The wall's cells from y = 2 to 4 (inside the +-45 deg cone) are occupied ...
    wall_cells = grid.world_to_cell(np.stack([np.full(30, wall_x), np.linspace(2.0, 4.0, 30)], 1))
    assert np.all(occupied[wall_cells[:, 0], wall_cells[:, 1]])
    # ... and nothing else is.
    assert np.all(np.abs(grid.cell_to_world(np.argwhere(occupied))[:, 0] - wall_x) < 0.05)
    # Along the heading, the cells between the sensor and the wall are free ...
    before = grid.world_to_cell(
        np.stack([np.linspace(-1.9, wall_x - 0.1, 20), np.full(20, 3.0)], 1)
    )
    assert np.all(grid.log_odds[before[:, 0], before[:, 1]] == pytest.approx(-0.4))
    # ... and those behind it still unknown.
    behind = grid.world_to_cell([[wall_x + 0.2, 3.0], [wall_x + 1.0, 3.0]])
    np.testing.assert_array_equal(grid.log_odds[behind[:, 0], behind[:, 1]], 0.0)


def test_beams_without_return_clear_only_up_to_the_free_space_range():
    config = OccupancyGridConfig(free_space_range=2.0)
    grid = OccupancyGrid(config)
    grid.update_from_scan(np.array([-2.0, 3.0, 0.0]), np.full(LIDAR.num_beams, 30.0), LIDAR)
    assert not grid.occupied().any()
    free_near, unknown_far = grid.world_to_cell([[-0.1, 3.0], [0.2, 3.0]])  # 1.84, 2.15 m
    assert grid.log_odds[tuple(free_near)] < 0.0
    assert grid.log_odds[tuple(unknown_far)] == 0.0


def test_repeated_scans_saturate_and_hits_outweigh_grazing_misses():
    grid = OccupancyGrid()
    X_WB = np.array([-2.0, 3.0, 0.0])
    for _ in range(10):
        grid.update_from_scan(X_WB, wall_scan(LIDAR, 1.5), LIDAR)
    assert grid.log_odds.max() == pytest.approx(3.5)
    assert grid.log_odds.min() == pytest.approx(-2.0)
    # A saturated cell needs more than twice as many misses as hits to clear:
    # 3.5 - 8 * 0.4 > 0 while a single hit takes an unknown cell to occupied.
    config = grid.config
    assert config.log_odds_limits[1] + 8 * config.miss_log_odds > 0.0


def test_update_rejects_bad_scans():
    grid = OccupancyGrid()
    with pytest.raises(ValueError, match="ranges must have shape"):
        grid.update_from_scan(np.zeros(3), np.ones(10), LIDAR)
    bad = np.ones(LIDAR.num_beams)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="ranges must be finite"):
        grid.update_from_scan(np.zeros(3), bad, LIDAR)
    with pytest.raises(ValueError, match="X_WB"):
        grid.update_from_scan(np.zeros(2), np.ones(LIDAR.num_beams), LIDAR)


def test_copy_is_independent():
    grid = OccupancyGrid()
    copy = grid.copy()
    copy.mark_occupied([[0.0, 5.0]])
    assert copy.occupied().sum() == 1 and grid.occupied().sum() == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"resolution": 0.0}, "resolution"),
        ({"x_range": (1.0, 1.0)}, "x_range"),
        ({"hit_log_odds": -1.0}, "hit_log_odds"),
        ({"log_odds_limits": (0.5, 2.0)}, "log_odds_limits"),
        ({"free_space_range": -1.0}, "free_space_range"),
    ],
)
def test_grid_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OccupancyGridConfig(**kwargs)
