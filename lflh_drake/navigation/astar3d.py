"""A* on a 3D voxel grid, 26-connected, with a cap on expansions (Ego-Planner's dyn_a_star).

Step costs are the voxel-centre distances (1, sqrt 2, sqrt 3 voxels); the heuristic is the
exact 26-connected ("diagonal") distance times Ego-Planner's tie breaker 1.0001. Ego-Planner
stops its search after 0.2 s; a cap on expanded nodes bounds the cost here without timing
(~7 us per expansion in Python, field notes sec. 10).
"""

from __future__ import annotations

import functools
import heapq
import itertools
import math

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.navigation.voxel_map import VoxelMap

_SQRT2, _SQRT3 = math.sqrt(2.0), math.sqrt(3.0)
_TIE_BREAKER = 1.0001
# The heuristic's weights with the tie breaker folded in.
_W3, _W2 = _TIE_BREAKER * _SQRT3, _TIE_BREAKER * _SQRT2


def _diagonal_distance(dx: int, dy: int, dz: int) -> float:
    """Shortest 26-connected distance (voxels) for offsets |dx|, |dy|, |dz|."""
    low, mid, high = sorted((abs(dx), abs(dy), abs(dz)))
    return _SQRT3 * low + _SQRT2 * (mid - low) + (high - mid)


def astar_search(
    blocked: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    max_expansions: int = 20000,
) -> np.ndarray | None:
    """Shortest 26-connected path of free voxels from ``start`` to ``goal``.

    Args:
        blocked: (nx, ny, nz) bool grid, True where a voxel may not be entered. Its outer
            layer must be blocked (a :class:`VoxelMap`'s inflated grid is), so that no
            neighbour lies outside the array.
        start, goal: voxel indices, both free.
        max_expansions: give up after expanding this many nodes.

    Returns:
        (L, 3) int voxel indices from ``start`` to ``goal``, or None when the goal cannot
        be reached within the cap (enclosed, or too far around).
    """
    blocked = np.asarray(blocked)
    if blocked.ndim != 3 or blocked.dtype != np.bool_:
        raise ValueError(f"blocked must be a 3D bool grid, got {blocked.dtype} {blocked.shape}")
    shape = blocked.shape
    for name, point in (("start", start), ("goal", goal)):
        if len(point) != 3 or not all(
            0 < int(c) < s - 1 for c, s in zip(point, shape, strict=True)
        ):
            raise ValueError(
                f"{name} {tuple(point)} must lie inside the grid's outer layer {shape}"
            )
    if max_expansions < 1:
        raise ValueError(f"max_expansions must be >= 1, got {max_expansions}")
    return _search(blocked.tobytes(), shape, start, goal, max_expansions)


def _search(
    grid: bytes,
    shape: tuple[int, int, int],
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    max_expansions: int,
) -> np.ndarray | None:
    """:func:`astar_search` on the grid's bytes (C order), its arguments checked."""
    sy, sz = shape[1] * shape[2], shape[2]
    start_flat = int(start[0]) * sy + int(start[1]) * sz + int(start[2])
    goal_flat = int(goal[0]) * sy + int(goal[1]) * sz + int(goal[2])
    if grid[start_flat] or grid[goal_flat]:
        return None
    # Expanded nodes are marked blocked in a copy (one byte test per neighbour instead
    # of a byte test and a set lookup; the copy costs ~40 us for Ego-Planner's window).
    closed = bytearray(grid)
    gx, gy, gz = (int(c) for c in goal)
    neighbours = _neighbours(sy, sz)
    cost = {start_flat: 0.0}
    parent = {start_flat: -1}
    sx0, sy0, sz0 = (int(c) for c in start)
    heap = [(_TIE_BREAKER * _diagonal_distance(sx0 - gx, sy0 - gy, sz0 - gz), 0.0, start_flat)]
    pop, push, known, inf = heapq.heappop, heapq.heappush, cost.get, math.inf
    expansions = 0
    while heap:
        _, g, node = pop(heap)
        if closed[node]:
            continue
        if node == goal_flat:
            return _unwind(parent, node, sy, sz)
        closed[node] = 1
        expansions += 1
        if expansions > max_expansions:
            return None
        x, rest = divmod(node, sy)
        y, z = divmod(rest, sz)
        x, y, z = x - gx, y - gy, z - gz  # offsets from the goal
        for offset, dx, dy, dz, step in neighbours:
            neighbour = node + offset
            if closed[neighbour]:
                continue
            tentative = g + step
            if tentative < known(neighbour, inf):
                cost[neighbour] = tentative
                parent[neighbour] = node
                # _diagonal_distance, inlined: this loop is the search's cost.
                a, b, c = abs(x + dx), abs(y + dy), abs(z + dz)
                if a > b:
                    a, b = b, a
                if b > c:
                    b, c = c, b
                    if a > b:
                        a, b = b, a
                h = _W3 * a + _W2 * (b - a) + _TIE_BREAKER * (c - b)
                push(heap, (tentative + h, tentative, neighbour))
    return None


@functools.lru_cache(maxsize=8)
def _neighbours(sy: int, sz: int) -> tuple[tuple[int, int, int, int, float], ...]:
    """(flat offset, dx, dy, dz, step length) of the 26 neighbours, for strides sy, sz."""
    return tuple(
        (dx * sy + dy * sz + dz, dx, dy, dz, math.sqrt(dx * dx + dy * dy + dz * dz))
        for dx, dy, dz in itertools.product((-1, 0, 1), repeat=3)
        if (dx, dy, dz) != (0, 0, 0)
    )


def _unwind(parent: dict[int, int], node: int, sy: int, sz: int) -> np.ndarray:
    path = []
    while node >= 0:
        path.append(node)
        node = parent[node]
    flat = np.array(path[::-1], dtype=np.int64)
    x, rest = np.divmod(flat, sy)
    y, z = np.divmod(rest, sz)
    return np.stack([x, y, z], axis=1)


def astar_path(
    voxel_map: VoxelMap, start: ArrayLike, goal: ArrayLike, max_expansions: int = 20000
) -> np.ndarray | None:
    """A* between two points of W on ``voxel_map``'s inflated grid.

    As Ego-Planner does, an end that lies in an inflated voxel is moved toward the other
    end, a voxel at a time, until it is free. Returns (L, 3) voxel centres in W from
    (near) ``start`` to (near) ``goal``, or None when either end is outside the window,
    the ends cannot be freed, or the search fails.
    """
    start = np.asarray(start, dtype=np.float64).reshape(3)
    goal = np.asarray(goal, dtype=np.float64).reshape(3)
    blocked = voxel_map.inflated
    shape = blocked.shape
    inside = voxel_map.padding
    ends = []
    for point, other in ((start, goal), (goal, start)):
        gap = np.linalg.norm(other - point)
        step = (other - point) / gap * voxel_map.resolution if gap > 0.0 else np.zeros(3)
        for _ in range(int(gap / voxel_map.resolution) + 1):
            index = voxel_map.voxel_indices(point)[0]
            if not all(inside <= c < s - inside for c, s in zip(index, shape, strict=True)):
                return None
            if not blocked[tuple(index)]:
                break
            point = point + step
        else:
            return None
        ends.append(tuple(int(c) for c in index))
    path = _search(voxel_map.inflated_bytes(), shape, ends[0], ends[1], max_expansions)
    return None if path is None else voxel_map.voxel_centers(path)
