"""A* on the inflated voxel grid: 26-connected shortest paths, detours, clean failures."""

import math

import numpy as np
import pytest

from lflh_drake.navigation import astar3d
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


def test_a_wall_with_one_gap_gives_the_path_by_hand():
    # One layer of free voxels (z = 1), 5 x 3 in x and y; a wall at x = 3 but for y = 3.
    grid = np.ones((7, 5, 3), dtype=bool)
    grid[1:6, 1:4, 1] = False
    grid[3, 1:3, 1] = True
    path = astar_search(grid, (1, 1, 1), (5, 1, 1))
    # Through the gap on diagonals (4 sqrt 2 = 5.66 voxels); every other way is longer.
    expected = [(1, 1, 1), (2, 2, 1), (3, 3, 1), (4, 2, 1), (5, 1, 1)]
    np.testing.assert_array_equal(path, expected)
    assert path.dtype == np.int64


def test_between_two_gaps_of_equal_cost_the_lower_flat_index_wins_as_in_heapq():
    # The wall at x = 3 has gaps at y = 1 and y = 3: mirror images, equal f and g all the
    # way. Entries (f, g, node) compare as tuples, so (3, 1, 1), the lower flat index, is
    # expanded first and becomes the parent of (4, 2, 1).
    grid = np.ones((7, 5, 3), dtype=bool)
    grid[1:6, 1:4, 1] = False
    grid[3, 2, 1] = True
    path = astar_search(grid, (1, 2, 1), (5, 2, 1))
    np.testing.assert_array_equal(path, [(1, 2, 1), (2, 2, 1), (3, 1, 1), (4, 2, 1), (5, 2, 1)])
    np.testing.assert_array_equal(path, reference_search(grid, (1, 2, 1), (5, 2, 1), 20000))


def test_searches_leave_the_kernels_workspace_as_they_found_it():
    grid = empty_grid()
    grid[5, 1:10, 1:11] = True
    for cap in (5, 20000):  # ended by the cap, and by reaching the goal
        astar_search(grid, (2, 2, 2), (8, 2, 2), cap)
        assert np.all(astar3d._workspace(grid.size)[0] == np.inf)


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
    grid[5, 5, -1] = False  # a hole in the outer layer
    with pytest.raises(ValueError, match="outer layer must be all True"):
        astar_search(grid, (1, 1, 1), (4, 4, 4))


# -- the fast search against the plain loop it replaced -----------------------------------

_TIE = 1.0001
_REF_W3, _REF_W2 = _TIE * math.sqrt(3.0), _TIE * math.sqrt(2.0)


def reference_search(grid: np.ndarray, start, goal, max_expansions):
    """The Python A* loop before it was unrolled and compiled (commit f1a9774), verbatim
    but for names."""
    import heapq
    import itertools

    shape = grid.shape
    grid = grid.tobytes()
    sy, sz = shape[1] * shape[2], shape[2]
    start_flat = start[0] * sy + start[1] * sz + start[2]
    goal_flat = goal[0] * sy + goal[1] * sz + goal[2]
    if grid[start_flat] or grid[goal_flat]:
        return None
    closed = bytearray(grid)
    gx, gy, gz = goal
    neighbours = [
        (dx * sy + dy * sz + dz, dx, dy, dz, math.sqrt(dx * dx + dy * dy + dz * dz))
        for dx, dy, dz in itertools.product((-1, 0, 1), repeat=3)
        if (dx, dy, dz) != (0, 0, 0)
    ]
    low, mid, high = sorted(abs(s - g) for s, g in zip(start, goal, strict=True))
    h0 = _TIE * (math.sqrt(3.0) * low + math.sqrt(2.0) * (mid - low) + (high - mid))
    cost, parent = {start_flat: 0.0}, {start_flat: -1}
    heap = [(h0, 0.0, start_flat)]
    expansions = 0
    while heap:
        _, g, node = heapq.heappop(heap)
        if closed[node]:
            continue
        if node == goal_flat:
            path = []
            while node >= 0:
                path.append(np.unravel_index(node, shape))
                node = parent[node]
            return np.array(path[::-1], dtype=np.int64)
        closed[node] = 1
        expansions += 1
        if expansions > max_expansions:
            return None
        x, rest = divmod(node, sy)
        y, z = divmod(rest, sz)
        x, y, z = x - gx, y - gy, z - gz
        for offset, dx, dy, dz, step in neighbours:
            neighbour = node + offset
            if closed[neighbour]:
                continue
            tentative = g + step
            if tentative < cost.get(neighbour, math.inf):
                cost[neighbour] = tentative
                parent[neighbour] = node
                a, b, c = abs(x + dx), abs(y + dy), abs(z + dz)
                if a > b:
                    a, b = b, a
                if b > c:
                    b, c = c, b
                    if a > b:
                        a, b = b, a
                h = _REF_W3 * a + _REF_W2 * (b - a) + _TIE * (c - b)
                heapq.heappush(heap, (tentative + h, tentative, neighbour))
    return None


def random_grid(rng: np.random.Generator, shape, density: float) -> np.ndarray:
    """Random boxes (pillars, slabs, cubes) in a grid with a blocked outer layer."""
    grid = empty_grid(shape)
    for _ in range(int(density * 40)):
        low = rng.integers(0, shape)
        size = rng.integers(1, np.maximum(np.array(shape) // 2, 2))
        grid[tuple(slice(a, a + s) for a, s in zip(low, size, strict=True))] = True
    return grid


def random_free_voxel(rng: np.random.Generator, grid: np.ndarray) -> tuple[int, int, int]:
    free = np.argwhere(~grid)
    return tuple(int(c) for c in free[rng.integers(len(free))])


def test_the_search_gives_the_reference_loops_path_on_random_grids():
    rng = np.random.default_rng(7)
    outcomes = {"path": 0, "none": 0}
    for case in range(300):
        shape = tuple(int(s) for s in rng.integers(5, 24, 3))
        grid = random_grid(rng, shape, rng.uniform(0.0, 1.0))
        if (~grid).sum() < 2:
            continue
        start, goal = random_free_voxel(rng, grid), random_free_voxel(rng, grid)
        cap = int(rng.choice([3, 30, 300, 20000]))
        expected = reference_search(grid, start, goal, cap)
        got = astar_search(grid, start, goal, cap)
        if expected is None:
            assert got is None, case
            outcomes["none"] += 1
        else:
            np.testing.assert_array_equal(got, expected, err_msg=f"case {case}")
            outcomes["path"] += 1
    # Both kinds of outcome were compared, many times.
    assert outcomes["path"] > 100 and outcomes["none"] > 30


def test_on_an_open_grid_equal_costs_tie_as_the_reference():
    # No obstacles: many shortest paths of equal cost; the heap's tie breaking decides.
    grid = empty_grid((20, 20, 20))
    rng = np.random.default_rng(3)
    for _ in range(40):
        start, goal = random_free_voxel(rng, grid), random_free_voxel(rng, grid)
        np.testing.assert_array_equal(
            astar_search(grid, start, goal), reference_search(grid, start, goal, 20000)
        )


def test_on_a_voxel_maps_inflated_grid_the_search_gives_the_reference_loops_path():
    # The grid as the planner passes it (a read-only view of a whole window), pillars in it.
    voxel_map = VoxelMap(VoxelMapConfig(window_size=6.0, inflation=0.2), center=(0.35, -0.7))
    rng = np.random.default_rng(11)
    for x, y in rng.uniform(-3.0, 3.0, (12, 2)):
        z = np.arange(0.0, 2.5, 0.05)
        voxel_map.mark_occupied(np.column_stack([np.full_like(z, x), np.full_like(z, y), z]))
    grid = voxel_map.inflated
    outcomes = {"path": 0, "none": 0}
    for _ in range(30):
        start, goal = random_free_voxel(rng, grid), random_free_voxel(rng, grid)
        cap = int(rng.choice([30, 3000]))  # some end at the cap
        expected = reference_search(grid, start, goal, cap)
        got = astar_search(grid, start, goal, cap)
        if expected is None:
            assert got is None
            outcomes["none"] += 1
        else:
            np.testing.assert_array_equal(got, expected)
            outcomes["path"] += 1
    assert outcomes["path"] > 10 and outcomes["none"] > 0
