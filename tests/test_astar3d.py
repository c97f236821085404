"""A* on the inflated voxel grid: 26-connected shortest paths, detours, clean failures."""

import math

import numpy as np
import pytest

from lflh_drake.navigation.astar3d import astar_path, astar_search
from lflh_drake.navigation.voxel_map import VoxelMap, VoxelMapConfig


def empty_grid(shape: tuple[int, int, int] = (12, 12, 12)) -> np.ndarray:
    grid = np.zeros(shape, dtype=bool)
    grid[[0, -1]] = grid[:, [0, -1]] = grid[:, :, [0, -1]] = True
    return grid


def step_lengths(path: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(path, axis=0), axis=1)


def test_free_space_path_is_the_26_connected_shortest():
    path = astar_search(empty_grid(), (1, 1, 1), (4, 2, 7))
    assert tuple(path[0]) == (1, 1, 1) and tuple(path[-1]) == (4, 2, 7)
    assert np.abs(np.diff(path, axis=0)).max() == 1
    # |d| = (3, 1, 6): one sqrt(3) step, two sqrt(2) steps, three straight ones.
    assert step_lengths(path).sum() == pytest.approx(math.sqrt(3) + 2 * math.sqrt(2) + 3)


def pillar_map(center=(2.0, 0.0), radius: float = 0.4) -> VoxelMap:
    voxel_map = VoxelMap(VoxelMapConfig(window_size=12.0), center=(0.0, 0.0))
    x, y, z = np.meshgrid(
        np.arange(-1.0, 1.0, 0.05), np.arange(-1.0, 1.0, 0.05), np.arange(0.0, 2.9, 0.05)
    )
    points = np.column_stack([x.ravel() + center[0], y.ravel() + center[1], z.ravel()])
    inside = np.hypot(points[:, 0] - center[0], points[:, 1] - center[1]) < radius
    voxel_map.mark_occupied(points[inside])
    return voxel_map


def test_path_goes_around_a_pillar_through_free_voxels():
    voxel_map = pillar_map()
    # Voxel centres (z from the ground at -0.01 m), so the path ends exactly there.
    start, goal = np.array([0.05, 0.05, 1.04]), np.array([4.05, 0.05, 1.04])
    path = astar_path(voxel_map, start, goal)
    assert path is not None
    np.testing.assert_allclose(path[0], start, atol=1e-9)
    np.testing.assert_allclose(path[-1], goal, atol=1e-9)
    assert not voxel_map.is_occupied(path).any()
    # Clear of the pillar's surface by the inflation (voxel centres: within half a voxel).
    assert np.hypot(path[:, 0] - 2.0, path[:, 1]).min() >= 0.4 + 0.1 - 0.05
    steps = step_lengths(path)
    assert np.all(steps <= math.sqrt(3) * 0.1 + 1e-9)
    # Longer than the blocked straight line, but only by the detour around the pillar.
    assert 4.0 < steps.sum() < 4.8


def test_an_end_inside_an_obstacle_is_moved_toward_the_other_end():
    voxel_map = pillar_map()
    path = astar_path(voxel_map, [0.05, 0.05, 1.04], [2.05, 0.05, 1.04])  # goal in the pillar
    assert path is not None
    assert not voxel_map.is_occupied(path).any()
    assert 1.3 < path[-1, 0] < 1.6 and abs(path[-1, 1] - 0.05) < 1e-9


def test_an_enclosed_goal_fails_cleanly():
    grid = empty_grid()
    grid[5:10, 5:10, 5:10] = True
    grid[6:9, 6:9, 6:9] = False  # a hollow box around (7, 7, 7)
    assert astar_search(grid, (2, 2, 2), (7, 7, 7)) is None
    # Opening one wall lets the search in.
    grid[7, 7, 5] = False
    assert astar_search(grid, (2, 2, 2), (7, 7, 7)) is not None


def test_the_expansion_cap_ends_the_search():
    grid = empty_grid((30, 30, 30))
    assert astar_search(grid, (1, 1, 1), (28, 28, 28), max_expansions=10) is None
    assert astar_search(grid, (1, 1, 1), (28, 28, 28)) is not None


def test_bad_inputs_raise_clear_errors():
    grid = empty_grid()
    with pytest.raises(ValueError, match="start"):
        astar_search(grid, (0, 1, 1), (4, 4, 4))
    with pytest.raises(ValueError, match="3D bool grid"):
        astar_search(grid.astype(int), (1, 1, 1), (4, 4, 4))
    assert astar_search(grid, (1, 1, 1), (0 + 1, 1, 1)) is not None  # start == goal
