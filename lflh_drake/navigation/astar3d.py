"""A* on a 3D voxel grid, 26-connected, with a cap on expansions (Ego-Planner's dyn_a_star).

Step costs are the voxel-centre distances (1, sqrt 2, sqrt 3 voxels); the heuristic is the
exact 26-connected ("diagonal") distance times Ego-Planner's tie breaker 1.0001. Ego-Planner
stops its search after 0.2 s; a cap on expanded nodes bounds the cost here without timing.

The search is a numba kernel (:func:`_astar_kernel`, compiled once per machine into
numba's cache): flat arrays in, the path and the reached nodes out. Its heap orders
entries by (f, g, node), as the Python ``heapq`` loop it replaced did, and computes f with
the same float operations in the same order: the same paths (``tests/test_astar3d.py``
keeps that loop as the reference). Measured in one closed-loop trial on one core
(``benchmarks/bench_uav_closed_loop.py``), a search takes ~70 us, where the Python loop
took ~1 ms; the Python loop's cache of searches made on unchanged voxels cost more than
it saved with the kernel and went.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.navigation.voxel_map import VoxelMap

_SQRT2, _SQRT3 = math.sqrt(2.0), math.sqrt(3.0)
_TIE_BREAKER = 1.0001
# The heuristic's weights with the tie breaker folded in.
_W3, _W2 = _TIE_BREAKER * _SQRT3, _TIE_BREAKER * _SQRT2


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
    # The kernel does not check its indices: a free outer voxel would let it read and
    # write outside the arrays.
    for axis in range(3):
        if not (blocked.take(0, axis).all() and blocked.take(-1, axis).all()):
            raise ValueError(f"blocked's outer layer must be all True (not along axis {axis})")
    if max_expansions < 1:
        raise ValueError(f"max_expansions must be >= 1, got {max_expansions}")
    return _search(blocked, start, goal, max_expansions)


def _search(
    blocked: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    max_expansions: int,
) -> np.ndarray | None:
    """:func:`astar_search` with its arguments checked."""
    shape = blocked.shape
    # One read-only flat view, whatever the caller's array: one compiled specialisation.
    flat = np.ascontiguousarray(blocked).reshape(-1).view(np.uint8)
    flat.flags.writeable = False
    sy, sz = shape[1] * shape[2], shape[2]
    cost, parent = _workspace(flat.size)
    path = _astar_kernel(
        flat,
        sy,
        sz,
        int(start[0]) * sy + int(start[1]) * sz + int(start[2]),
        int(goal[0]) * sy + int(goal[1]) * sz + int(goal[2]),
        int(max_expansions),
        cost,
        parent,
    )
    return path if path.shape[0] else None


@functools.lru_cache(maxsize=4)
def _workspace(size: int) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's cost (all inf between searches: it resets what it reached) and
    parent arrays for grids of ``size`` voxels, allocated once (an Ego-Planner window has
    1.2 M voxels: filling fresh ones took longer than most searches)."""
    return np.full(size, np.inf), np.empty(size, dtype=np.int64)


@numba.njit(cache=True)
def _astar_kernel(
    blocked: np.ndarray,
    sy: int,
    sz: int,
    start: int,
    goal: int,
    max_expansions: int,
    cost: np.ndarray,
    parent: np.ndarray,
) -> np.ndarray:
    """A* on the flat grid ``blocked`` (uint8, C order, strides (sy, sz, 1), outer layer
    blocked) from flat index ``start`` to ``goal``.

    ``cost`` (float64, all inf) and ``parent`` (int64) are workspaces of the grid's size;
    ``cost`` is all inf again on return, an expanded node's cost is -1 meanwhile (its
    "closed" mark: no new cost is below it). Returns the path's (L, 3) voxel indices (L =
    0 when the goal is not reached within ``max_expansions``).
    """
    # Every push follows an expansion's improvement of a neighbour (or is the start).
    capacity = 26 * min(max_expansions, blocked.size) + 1
    reached = np.empty(capacity, dtype=np.int64)  # the nodes whose cost to reset
    reached[0] = start
    n_reached = 1
    found = False
    if not (blocked[start] or blocked[goal]):
        gx, gy, gz = goal // sy, goal % sy // sz, goal % sz
        a, b, c = abs(start // sy - gx), abs(start % sy // sz - gy), abs(start % sz - gz)
        a, b, c = _sorted3(a, b, c)
        h0 = _TIE_BREAKER * (_SQRT3 * a + _SQRT2 * (b - a) + (c - b))
        # A binary min-heap of (f, g, node), compared as tuples: no two entries are equal
        # (a node is pushed again only with a lower g), so any heap pops them in the same
        # order as Python's heapq.
        heap_f = np.empty(capacity)
        heap_g = np.empty(capacity)
        heap_n = np.empty(capacity, dtype=np.int64)
        heap_f[0], heap_g[0], heap_n[0] = h0, 0.0, start
        size = 1
        cost[start] = 0.0
        parent[start] = -1
        expansions = 0
        while size > 0:
            g, node = heap_g[0], heap_n[0]
            size -= 1
            f, gl, nl = heap_f[size], heap_g[size], heap_n[size]
            i = 0
            while True:  # sift the last entry down from the root
                child = 2 * i + 1
                if child >= size:
                    break
                right = child + 1
                if right < size and (
                    heap_f[right] < heap_f[child]
                    or (
                        heap_f[right] == heap_f[child]
                        and (
                            heap_g[right] < heap_g[child]
                            or (heap_g[right] == heap_g[child] and heap_n[right] < heap_n[child])
                        )
                    )
                ):
                    child = right
                if heap_f[child] < f or (
                    heap_f[child] == f
                    and (heap_g[child] < gl or (heap_g[child] == gl and heap_n[child] < nl))
                ):
                    heap_f[i], heap_g[i], heap_n[i] = heap_f[child], heap_g[child], heap_n[child]
                    i = child
                else:
                    break
            heap_f[i], heap_g[i], heap_n[i] = f, gl, nl
            if cost[node] < 0.0:  # expanded already
                continue
            if node == goal:
                found = True
                break
            cost[node] = -1.0
            expansions += 1
            if expansions > max_expansions:
                break
            # The node's offsets from the goal.
            x, y, z = node // sy - gx, node % sy // sz - gy, node % sz - gz
            for dx in range(-1, 2):
                for dy in range(-1, 2):
                    for dz in range(-1, 2):
                        moves = abs(dx) + abs(dy) + abs(dz)
                        if moves == 0:
                            continue
                        n = node + dx * sy + dy * sz + dz
                        if blocked[n]:
                            continue
                        step = 1.0 if moves == 1 else (_SQRT2 if moves == 2 else _SQRT3)
                        t = g + step
                        if not t < cost[n]:
                            continue
                        if cost[n] == np.inf:
                            reached[n_reached] = n
                            n_reached += 1
                        cost[n] = t
                        parent[n] = node
                        a, b, c = _sorted3(abs(x + dx), abs(y + dy), abs(z + dz))
                        f = t + (_W3 * a + _W2 * (b - a) + _TIE_BREAKER * (c - b))
                        i = size  # sift the new entry up
                        size += 1
                        while i > 0:
                            up = (i - 1) // 2
                            if heap_f[up] < f or (
                                heap_f[up] == f
                                and (heap_g[up] < t or (heap_g[up] == t and heap_n[up] < n))
                            ):
                                break
                            heap_f[i], heap_g[i], heap_n[i] = heap_f[up], heap_g[up], heap_n[up]
                            i = up
                        heap_f[i], heap_g[i], heap_n[i] = f, t, n
    length = 0
    if found:
        node = goal
        while node >= 0:
            length += 1
            node = parent[node]
    path = np.empty((length, 3), dtype=np.int64)
    node = goal
    for k in range(length - 1, -1, -1):
        path[k, 0], path[k, 1], path[k, 2] = node // sy, node % sy // sz, node % sz
        node = parent[node]
    for k in range(n_reached):
        cost[reached[k]] = np.inf
    return path


@numba.njit(cache=True)
def _sorted3(a: int, b: int, c: int) -> tuple[int, int, int]:
    """``a, b, c`` in ascending order (the unrolled loop's three compares)."""
    if a > b:
        a, b = b, a
    if b > c:
        b, c = c, b
        if a > b:
            a, b = b, a
    return a, b, c


def astar_path(
    voxel_map: VoxelMap,
    start: ArrayLike,
    goal: ArrayLike,
    max_expansions: int = 20000,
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
    path = _search(blocked, ends[0], ends[1], max_expansions)
    return None if path is None else voxel_map.voxel_centers(path)
