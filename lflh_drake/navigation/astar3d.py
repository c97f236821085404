"""A* on a 3D voxel grid, 26-connected, with a cap on expansions (Ego-Planner's dyn_a_star).

Step costs are the voxel-centre distances (1, sqrt 2, sqrt 3 voxels); the heuristic is the
exact 26-connected ("diagonal") distance times Ego-Planner's tie breaker 1.0001. Ego-Planner
stops its search after 0.2 s; a cap on expanded nodes bounds the cost here without timing.

Fast ways, measured on one core on the closed loop's searches: the expansion loop is
generated per grid (strides), its 26 neighbours unrolled with their offsets and step
lengths as constants (~13 % less time than a loop over them; a table of the heuristic
saved no more). A :class:`SearchCache` remembers searches with the part of the grid
they read, in lattice coordinates: the replans of one obstacle search between the same
voxels while the map changes elsewhere (41 % of a closed loop's searches, 27 % of their
time). Every search gives the plain loop's path (``tests/test_astar3d.py`` keeps that
loop as the reference).
"""

from __future__ import annotations

import functools
import heapq
import itertools
import math
from collections import OrderedDict
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.navigation.voxel_map import VoxelMap

_SQRT2, _SQRT3 = math.sqrt(2.0), math.sqrt(3.0)
_TIE_BREAKER = 1.0001
# The heuristic's weights with the tie breaker folded in.
_W3, _W2 = _TIE_BREAKER * _SQRT3, _TIE_BREAKER * _SQRT2
_OFFSETS = tuple(d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0))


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
    return _search(blocked.tobytes(), shape, start, goal, max_expansions)[0]


def _search(
    grid: bytes,
    shape: tuple[int, int, int],
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    max_expansions: int,
) -> tuple[np.ndarray | None, dict[int, int]]:
    """:func:`astar_search` on the grid's bytes (C order), its arguments checked; also
    the flat indices of the nodes it reached (keys of the returned dict): every voxel it
    read lies within one voxel of them or is ``goal``."""
    sy, sz = shape[1] * shape[2], shape[2]
    start_flat = int(start[0]) * sy + int(start[1]) * sz + int(start[2])
    goal_flat = int(goal[0]) * sy + int(goal[1]) * sz + int(goal[2])
    if grid[start_flat] or grid[goal_flat]:
        return None, {start_flat: -1}
    gx, gy, gz = (int(c) for c in goal)
    h0 = _TIE_BREAKER * _diagonal_distance(
        int(start[0]) - gx, int(start[1]) - gy, int(start[2]) - gz
    )
    # Expanded nodes are marked blocked in a copy (one byte test per neighbour instead
    # of a byte test and a set lookup; the copy costs ~40 us for Ego-Planner's window).
    reached, parent = _expansion_loop(sy, sz)(
        bytearray(grid), start_flat, goal_flat, gx, gy, gz, h0, max_expansions
    )
    if reached is None:
        return None, parent
    return _unwind(parent, reached, sy, sz), parent


@functools.lru_cache(maxsize=8)
def _expansion_loop(sy: int, sz: int) -> Callable:
    """The search loop for a grid of strides (sy, sz, 1), its 26 neighbours unrolled
    with their flat offsets and step lengths as constants.

    ``loop(closed, start, goal, gx, gy, gz, h0, max_expansions)`` returns the goal (or
    None when the heap empties or the cap is hit) and the parent of every node reached.
    The heuristic is :func:`_diagonal_distance` times the tie breaker, as the same float
    operations in the same order.
    """
    axes = ("x", "y", "z")
    neighbours = []
    for offset_3d in _OFFSETS:
        dx, dy, dz = offset_3d
        offset = dx * sy + dy * sz + dz
        # |offset from the goal| along each axis: precomputed for the axes it keeps.
        a, b, c = (
            f"abs({axis} {'-' if d < 0 else '+'} 1)" if d else f"a{axis}"
            for axis, d in zip(axes, offset_3d, strict=True)
        )
        neighbours.append(
            f"""
        n = node {"+" if offset >= 0 else "-"} {abs(offset)}
        if not closed[n]:
            t = g + {math.sqrt(dx * dx + dy * dy + dz * dz)!r}
            if t < known(n, inf):
                cost[n] = t
                parent[n] = node
                a, b, c = {a}, {b}, {c}
                if a > b:
                    a, b = b, a
                if b > c:
                    b, c = c, b
                    if a > b:
                        a, b = b, a
                push(heap, (t + (W3 * a + W2 * (b - a) + TB * (c - b)), t, n))"""
        )
    source = f"""
def loop(closed, start, goal, gx, gy, gz, h0, max_expansions):
    cost = {{start: 0.0}}
    parent = {{start: -1}}
    heap = [(h0, 0.0, start)]
    pop, push, known, inf = heappop, heappush, cost.get, math.inf
    W3, W2, TB = {_W3!r}, {_W2!r}, {_TIE_BREAKER!r}
    expansions = 0
    while heap:
        _, g, node = pop(heap)
        if closed[node]:
            continue
        if node == goal:
            return node, parent
        closed[node] = 1
        expansions += 1
        if expansions > max_expansions:
            return None, parent
        x, rest = divmod(node, {sy})
        y, z = divmod(rest, {sz})
        x, y, z = x - gx, y - gy, z - gz  # offsets from the goal
        ax, ay, az = abs(x), abs(y), abs(z)
{"".join(neighbours)}
    return None, parent
"""
    namespace = {"heappop": heapq.heappop, "heappush": heapq.heappush, "math": math}
    exec(compile(source, f"<astar3d loop, strides {sy} {sz}>", "exec"), namespace)
    return namespace["loop"]


def _unwind(parent: dict[int, int], node: int, sy: int, sz: int) -> np.ndarray:
    path = []
    while node >= 0:
        path.append(node)
        node = parent[node]
    flat = np.array(path[::-1], dtype=np.int64)
    x, rest = np.divmod(flat, sy)
    y, z = np.divmod(rest, sz)
    return np.stack([x, y, z], axis=1)


class SearchCache:
    """Recent searches of :func:`astar_path`, each with the part of the grid it read.

    A search's path depends only on its ends, its cap and the voxels it read (those
    within one voxel of the nodes it reached): when these are the same, so is the path.
    Entries are kept in lattice coordinates (the window's x and y origin added), as the
    search is the same wherever the window lies, and the grid's box is compared voxel by
    voxel before an entry is used. Least recently used entries go first once their boxes
    and paths take more than ``max_bytes``.
    """

    def __init__(self, max_bytes: int = 16_000_000) -> None:
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self._max_bytes = max_bytes
        self._bytes = 0
        self._entries: OrderedDict[tuple, tuple] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def lookup(
        self, key: tuple, grid: np.ndarray, shift: np.ndarray
    ) -> tuple[bool, np.ndarray | None]:
        """(found, path in grid indices) for ``key`` on ``grid``, whose index i is lattice
        index i + ``shift``."""
        entry = self._entries.get(key)
        if entry is not None:
            low, high, box, path = entry
            low, high = low - shift, high - shift
            if np.all(low >= 0) and np.all(high <= grid.shape):
                window = tuple(slice(a, b) for a, b in zip(low, high, strict=True))
                if np.array_equal(grid[window], box):
                    self._entries.move_to_end(key)
                    self.hits += 1
                    return True, None if path is None else path - shift
        self.misses += 1
        return False, None

    def store(
        self,
        key: tuple,
        grid: np.ndarray,
        shift: np.ndarray,
        reached: dict[int, int],
        goal: tuple[int, int, int],
        path: np.ndarray | None,
    ) -> None:
        """Remember a search on ``grid`` (index i is lattice index i + ``shift``) that
        reached the flat indices ``reached`` and gave ``path``."""
        flat = np.fromiter(reached, dtype=np.int64, count=len(reached))
        nodes = np.stack(np.unravel_index(flat, grid.shape), axis=1)
        low = np.minimum(nodes.min(axis=0) - 1, goal).clip(0)
        high = np.minimum(np.maximum(nodes.max(axis=0) + 2, np.add(goal, 1)), grid.shape)
        box = grid[tuple(slice(a, b) for a, b in zip(low, high, strict=True))].copy()
        path = None if path is None else path + shift
        size = box.nbytes + (0 if path is None else path.nbytes)
        if size > self._max_bytes:
            return
        if key in self._entries:
            self._forget(key)
        self._entries[key] = (low + shift, high + shift, box, path)
        self._bytes += size
        while self._bytes > self._max_bytes:
            self._forget(next(iter(self._entries)))

    def _forget(self, key: tuple) -> None:
        _, _, box, path = self._entries.pop(key)
        self._bytes -= box.nbytes + (0 if path is None else path.nbytes)


def astar_path(
    voxel_map: VoxelMap,
    start: ArrayLike,
    goal: ArrayLike,
    max_expansions: int = 20000,
    cache: SearchCache | None = None,
) -> np.ndarray | None:
    """A* between two points of W on ``voxel_map``'s inflated grid.

    As Ego-Planner does, an end that lies in an inflated voxel is moved toward the other
    end, a voxel at a time, until it is free. Returns (L, 3) voxel centres in W from
    (near) ``start`` to (near) ``goal``, or None when either end is outside the window,
    the ends cannot be freed, or the search fails. With ``cache``, a search already
    made on the same voxels is not made again (the same result).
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
    if cache is None:
        path = _search(voxel_map.inflated_bytes(), shape, ends[0], ends[1], max_expansions)[0]
    else:
        shift = np.array([*voxel_map.lattice_origin, 0])
        key = (shape, max_expansions, *(np.add(ends, shift).ravel().tolist()))
        found, path = cache.lookup(key, blocked, shift)
        if not found:
            path, reached = _search(
                voxel_map.inflated_bytes(), shape, ends[0], ends[1], max_expansions
            )
            cache.store(key, blocked, shift, reached, ends[1], path)
    return None if path is None else voxel_map.voxel_centers(path)
