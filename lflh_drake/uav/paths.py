"""The quadrotor's body sphere in a forest: swept collision checks, the free space of the
flight-altitude plane, shortest paths and reachable goals (the ``lflh uav evaluate`` rules).

Collision. The body is a sphere of radius r about the body origin; it collides when the
distance from its centre to a pillar, ring tube or the ground is <= r. Between two
samples of the flight :func:`first_contact_on_segment` checks the whole straight segment,
not just its ends: the distance is 1-Lipschitz along the segment, so an interval whose
end distances d_a, d_b and length L satisfy (d_a + d_b - L) / 2 > r is clear, and any
other interval is halved until that holds, a point of it is within r, or it is shorter
than ``tolerance`` (then no point of it is more than tolerance / 2 inside r: a graze
shallower than that can go unseen). :class:`ForestClearance` answers the distance queries
from the obstacles near the body, rebuilt as it moves.

Shortest paths. The harness flies at one altitude z_f (the start's, 1 m), so the
shortest path l_i of SPL is found in the horizontal plane z = z_f, among the obstacles'
cross-sections inflated by r (:func:`flight_plane`). A cell of the grid (resolution h,
default 0.05 m) is free when the 3D distance from its centre to every obstacle exceeds
r + h / sqrt(2) + s / 2, with s = h / 4 the spacing at which segments are sampled. Then
every point of a free cell is clear by more than r + s / 2, so a segment whose samples
(spacing <= s) all lie in free cells is collision-free for the sphere: it is
*certified*. A* runs over certified moves to the cells (dx, dy) with max(|dx|, |dy|)
<= 3 (32 directions, at most 18.4 deg apart, so in open space a grid path is at most
1 / cos(9.2 deg) = 1.013 times the straight line), and its path is then shortened by
string pulling with certified shortcuts (:func:`shortest_path`). Error bound:

- l_i is the length of a certified path, so it is never below the true shortest path
  in the plane;
- in open space string pulling makes it the straight line (exact to rounding);
- around obstacles it is long by the extra inflation h / sqrt(2) + h / 8 (0.042 m at
  h = 0.05 m) times the angle turned around each obstacle, plus the grid's choice of
  route (within the 1.3 % of the move set): +0.9 % around one 3 m pillar
  (tests/test_uav_evaluation.py).

A quadrotor that changes altitude (over a low pillar, through a ring) can fly shorter
than l_i; SPL's max(p_i, l_i) takes care of that.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.forests.forest import Forest, distance_to_obstacles, random_free_point

# Segment samples per grid cell in line-of-sight checks (s = h / 4).
_SAMPLES_PER_CELL = 4
# A* moves to every cell (dx, dy) with max(|dx|, |dy|) <= _MOVE_REACH and gcd 1: 32
# directions at most 18.4 deg apart.
_MOVE_REACH = 3
# Largest number of segment samples checked at once in string pulling.
_MAX_SIGHT_SAMPLES = 1 << 20

Clearance = Callable[[np.ndarray], np.ndarray]


# --------------------------------------------------------------------------- collision


class SegmentCheck(NamedTuple):
    """What :func:`first_contact_on_segment` found: ``fraction`` in [0, 1] along the
    segment of the first evaluated point within the radius (None: the segment is clear),
    the smallest clearance evaluated and the clearance at the segment's end (m)."""

    fraction: float | None
    min_clearance: float
    end_clearance: float


def first_contact_on_segment(
    clearance: Clearance,
    p_start: ArrayLike,
    p_end: ArrayLike,
    radius: float,
    tolerance: float = 1e-3,
    start_clearance: float | None = None,
) -> SegmentCheck:
    """Where the sphere swept from ``p_start`` to ``p_end`` (W, m) first touches.

    Args:
        clearance: distances (K,) from points (K, 3) to the nearest obstacle, 1-Lipschitz
            (e.g. :class:`ForestClearance`); a lower bound of the distance is also fine.
        radius: the sphere's radius r (m).
        tolerance: intervals shorter than this (m) are not split further.
        start_clearance: ``clearance`` at ``p_start`` if already known (saves a query).

    Returns:
        A :class:`SegmentCheck`.
    """
    a = np.asarray(p_start, dtype=float).reshape(3)
    b = np.asarray(p_end, dtype=float).reshape(3)
    length = float(np.linalg.norm(b - a))
    d_a = float(clearance(a[None])[0]) if start_clearance is None else float(start_clearance)
    d_b = float(clearance(b[None])[0]) if length > 0.0 else d_a
    if d_a <= radius:
        return SegmentCheck(0.0, min(d_a, d_b), d_b)
    smallest = min(d_a, d_b)
    first = 1.0 if d_b <= radius else None
    # Intervals (s_low, s_high, d_low, d_high), the leftmost on top: every interval on
    # the stack lies to the right of the one being split.
    stack = [(0.0, 1.0, d_a, d_b)]
    while stack:
        s_low, s_high, d_low, d_high = stack.pop()
        span = (s_high - s_low) * length
        if 0.5 * (d_low + d_high - span) > radius or span < tolerance:
            continue
        s_mid = 0.5 * (s_low + s_high)
        d_mid = float(clearance((a + s_mid * (b - a))[None])[0])
        smallest = min(smallest, d_mid)
        if d_mid <= radius:
            # A contact at s_mid: an earlier one can only lie in [s_low, s_mid].
            first = s_mid
            stack = [(s_low, s_mid, d_low, d_mid)]
        else:
            stack += [(s_mid, s_high, d_mid, d_high), (s_low, s_mid, d_low, d_mid)]
    return SegmentCheck(first, smallest, d_b)


class SweptSphereCheck:
    """Follows the body centre sample by sample and reports the first contact of its
    sphere, checking each segment between samples (:func:`first_contact_on_segment`).

    A segment is passed without a query while the path length since the last query stays
    below that query's clearance minus the radius: the distance is 1-Lipschitz, so no
    point of the path can be closer. Queries are therefore dense only near obstacles.
    """

    def __init__(self, clearance: Clearance, radius: float, tolerance: float = 1e-3) -> None:
        self._clearance = clearance
        self._radius = float(radius)
        self._tolerance = float(tolerance)
        self._previous: np.ndarray | None = None
        self._anchor_clearance = math.inf  # at the last queried point
        self._travelled = 0.0  # path length since then
        self.min_clearance = math.inf  # smallest clearance queried (m)
        self.queries = 0  # segments that needed queries

    def advance(self, p_W: ArrayLike) -> float | None:
        """Move the centre to ``p_W`` (3,); the fraction along the segment from the
        previous position of the first contact, or None (0.0 for the first position if
        it is already in contact)."""
        p = np.asarray(p_W, dtype=float).reshape(3)
        previous, self._previous = self._previous, p.copy()
        if previous is None:
            start = float(self._clearance(p[None])[0])
            self.min_clearance = min(self.min_clearance, start)
            self._anchor_clearance, self._travelled = start, 0.0
            return 0.0 if start <= self._radius else None
        step = float(np.linalg.norm(p - previous))
        if self._travelled + step < self._anchor_clearance - self._radius:
            self._travelled += step
            return None
        self.queries += 1
        known = self._anchor_clearance if self._travelled == 0.0 else None
        check = first_contact_on_segment(
            self._clearance, previous, p, self._radius, self._tolerance, known
        )
        self.min_clearance = min(self.min_clearance, check.min_clearance)
        self._anchor_clearance, self._travelled = check.end_clearance, 0.0
        return check.fraction


class ForestClearance:
    """Distances from points to the forest's obstacles and ground, from a local subset.

    Keeps the pillars and rings that come within ``cache_radius`` (m) of a centre and
    re-centres on the query when it is more than ``recenter_distance`` (m) away. Returns
    min(distance to the subset, cache_radius - |p - centre|): exact wherever the
    distance is below cache_radius - recenter_distance, a lower bound elsewhere, so the
    collision check stays conservative. 0 inside an obstacle (like
    :func:`~lflh_drake.forests.distance_to_obstacles`).
    """

    def __init__(
        self, forest: Forest, cache_radius: float = 4.0, recenter_distance: float = 1.0
    ) -> None:
        if not cache_radius > recenter_distance > 0.0:
            raise ValueError(
                f"need cache_radius > recenter_distance > 0, got {cache_radius}, "
                f"{recenter_distance}"
            )
        self._forest = forest
        self._cache_radius = float(cache_radius)
        self._recenter_distance = float(recenter_distance)
        rings = forest.rings
        self._ring_reach = rings[:, 4:6].max(axis=1) + rings[:, 6] if len(rings) else np.zeros(0)
        self._centre = np.full(3, np.inf)
        self._local = forest

    def _recenter(self, centre: np.ndarray) -> None:
        forest = self._forest
        pillars, rings = forest.pillars, forest.rings
        horizontal = np.hypot(pillars[:, 0] - centre[0], pillars[:, 1] - centre[1])
        near_pillars = horizontal - pillars[:, 2] < self._cache_radius
        near_rings = (
            np.linalg.norm(rings[:, :3] - centre, axis=1) - self._ring_reach < self._cache_radius
        )
        self._local = Forest(
            pillars=pillars[near_pillars],
            rings=rings[near_rings],
            bounds=forest.bounds,
            start=forest.start,
            ground_z=forest.ground_z,
            source=forest.source,
        )
        self._centre = centre.copy()

    def __call__(self, points_W: np.ndarray) -> np.ndarray:
        points = np.asarray(points_W, dtype=float).reshape(-1, 3)
        offset = np.linalg.norm(points - self._centre, axis=1)
        if np.any(offset > self._recenter_distance):
            self._recenter(points.mean(axis=0))
            offset = np.linalg.norm(points - self._centre, axis=1)
        bound = self._cache_radius - offset
        return np.minimum(distance_to_obstacles(self._local, points), bound)


# --------------------------------------------------------------------------- flight plane


@dataclass(frozen=True, eq=False)
class FlightPlane:
    """The free space of the body sphere in the plane z = ``altitude``, on a grid.

    Cell (i, j) has centre ``origin + (i + 0.5, j + 0.5) * resolution`` (x, y in W, m);
    ``free[i, j]`` is True when that centre at ``altitude`` is farther than
    ``threshold`` = radius + resolution / sqrt(2) + resolution / 8 from every obstacle
    and the ground (the module docstring shows why that certifies segments).
    """

    free: np.ndarray  # (nx, ny) bool
    origin: np.ndarray  # (2,) m, lower corner of cell (0, 0)
    resolution: float  # m
    altitude: float  # m
    radius: float  # m, the body sphere

    @property
    def threshold(self) -> float:
        return self.radius + self.resolution / math.sqrt(2.0) + self.sample_spacing / 2.0

    @property
    def sample_spacing(self) -> float:
        """Spacing (m) of the samples of a segment in line-of-sight checks."""
        return self.resolution / _SAMPLES_PER_CELL

    def cell_of(self, p_W: ArrayLike) -> np.ndarray:
        """(..., 2) integer cells of points (..., >= 2) (x, y used); may lie outside."""
        xy = np.asarray(p_W, dtype=float)[..., :2]
        return np.floor((xy - self.origin) / self.resolution).astype(np.int64)

    def centre_of(self, cells: ArrayLike) -> np.ndarray:
        """(..., 2) centres (m) of cells (..., 2)."""
        return self.origin + (np.asarray(cells, dtype=float) + 0.5) * self.resolution

    def is_free(self, p_W: ArrayLike) -> np.ndarray:
        """Whether each point's (x, y) lies in a free cell (False outside the grid)."""
        cells = self.cell_of(p_W)
        inside = np.all((cells >= 0) & (cells < self.free.shape), axis=-1)
        clipped = np.clip(cells, 0, np.array(self.free.shape) - 1)
        return inside & self.free[clipped[..., 0], clipped[..., 1]]

    def segment_is_clear(self, p_start: ArrayLike, p_end: ArrayLike) -> bool:
        """Whether every sample of the segment (spacing <= sample_spacing) is in a free
        cell, which certifies the whole segment in this plane."""
        return bool(self._clear_from(np.asarray(p_start)[:2], np.asarray(p_end)[None, :2])[0])

    def _clear_from(self, start_xy: np.ndarray, ends_xy: np.ndarray) -> np.ndarray:
        """(K,) whether each segment start -> ends[k] is clear."""
        lengths = np.hypot(*(ends_xy - start_xy).T)
        counts = np.ceil(lengths / self.sample_spacing).astype(np.int64) + 1
        clear = np.zeros(len(ends_xy), dtype=bool)
        first = 0
        while first < len(ends_xy):
            # Segments in chunks of at most _MAX_SIGHT_SAMPLES samples (one at least).
            budget = np.cumsum(counts[first:]) <= _MAX_SIGHT_SAMPLES
            last = first + max(int(np.count_nonzero(budget)), 1)
            chunk = counts[first:last]
            index = np.repeat(np.arange(first, last), chunk)
            offsets = np.cumsum(chunk) - chunk
            step = np.arange(len(index)) - np.repeat(offsets, chunk)
            fraction = step / np.maximum(counts[index] - 1, 1)
            points = start_xy + fraction[:, None] * (ends_xy[index] - start_xy)
            clear[first:last] = np.logical_and.reduceat(self.is_free(points), offsets)
            first = last
        return clear

    @cached_property
    def _moves(self) -> tuple[int, list[tuple[int, float, bytes]]]:
        """A*'s moves on the grid padded by _MOVE_REACH blocked cells: its row width and,
        per direction, the flat index step, the length (cells) and, as bytes over flat
        indices, whether the move from that cell is certified (every sample of the
        centre-to-centre segment in a free cell)."""
        reach = _MOVE_REACH
        nx, ny = self.free.shape
        width = ny + 2 * reach
        padded = np.zeros((nx + 2 * reach, width), dtype=bool)
        padded[reach:-reach, reach:-reach] = self.free
        flat = padded.ravel()
        moves = []
        for dx in range(-reach, reach + 1):
            for dy in range(-reach, reach + 1):
                if (dx, dy) == (0, 0) or math.gcd(dx, dy) != 1:
                    continue
                length = math.hypot(dx, dy)
                fractions = np.linspace(0.0, 1.0, math.ceil(length * _SAMPLES_PER_CELL) + 1)
                cells = np.unique(np.floor(0.5 + fractions[:, None] * [dx, dy]), axis=0)
                certified = flat.copy()
                # The padding keeps every offset of an interior cell inside the array, so
                # the wrap-around of np.roll only touches padding cells, never expanded.
                for ox, oy in cells.astype(int):
                    certified &= np.roll(flat, -(ox * width + oy))
                moves.append((dx * width + dy, length, certified.tobytes()))
        return width, moves

    def grid_path(
        self, start_cell: tuple[int, int], goal_cell: tuple[int, int]
    ) -> list[tuple[int, int]] | None:
        """Shortest path of certified moves (:data:`_MOVE_REACH` neighbourhood) between
        two free cells, as cells from start to goal; None if there is none.

        A* with the Euclidean heuristic (admissible and consistent for these moves)."""
        for name, cell in (("start", start_cell), ("goal", goal_cell)):
            inside = 0 <= cell[0] < self.free.shape[0] and 0 <= cell[1] < self.free.shape[1]
            if not (inside and self.free[cell]):
                raise ValueError(f"grid_path: {name} cell {cell} is not a free cell")
        width, moves = self._moves
        reach = _MOVE_REACH
        start = (start_cell[0] + reach) * width + start_cell[1] + reach
        goal = (goal_cell[0] + reach) * width + goal_cell[1] + reach
        goal_x, goal_y = divmod(goal, width)
        best = {start: 0.0}
        parent = {start: -1}
        closed = set()
        frontier = [(0.0, 0.0, start)]
        push, pop, hypot = heapq.heappush, heapq.heappop, math.hypot
        while frontier:
            _, cost, index = pop(frontier)
            if index in closed:
                continue
            if index == goal:
                path = []
                while index != -1:
                    path.append((index // width - reach, index % width - reach))
                    index = parent[index]
                return path[::-1]
            closed.add(index)
            for step, length, certified in moves:
                if not certified[index]:
                    continue
                neighbour = index + step
                new_cost = cost + length
                if new_cost < best.get(neighbour, math.inf):
                    best[neighbour] = new_cost
                    parent[neighbour] = index
                    x, y = divmod(neighbour, width)
                    push(frontier, (new_cost + hypot(x - goal_x, y - goal_y), new_cost, neighbour))
        return None

    def nearest_free_centre(self, p_W: ArrayLike) -> np.ndarray:
        """(3,) the centre of the free cell nearest p_W (at p_W's height): p_W's own cell
        if it is free. Raises ValueError if no cell is free."""
        p = np.asarray(p_W, dtype=float).reshape(3)
        if self.is_free(p):
            return np.array([*self.centre_of(self.cell_of(p)), p[2]])
        return np.array([*self.centre_of(_nearest_free_cell(self, p, self.free)), p[2]])

    def reachable_from(self, p_W: ArrayLike) -> np.ndarray:
        """(nx, ny) bool: the free cells 8-connected to the cell of ``p_W``."""
        cell = self.cell_of(p_W)
        if not self.is_free(p_W):
            raise ValueError(f"point {np.asarray(p_W).tolist()} is not in a free cell")
        nx, ny = self.free.shape
        # Breadth-first search over flat indices of a grid padded with blocked cells.
        width = ny + 2
        passable = np.zeros((nx + 2, width), dtype=bool)
        passable[1:-1, 1:-1] = self.free
        passable = passable.ravel()
        offsets = np.array(
            [dx * width + dy for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]
        )
        seen = np.zeros_like(passable)
        frontier = np.array([(cell[0] + 1) * width + cell[1] + 1])
        seen[frontier] = True
        while frontier.size:
            # np.unique by sorting (numpy 2.4's hash-based unique is ~40 x slower here).
            neighbours = np.sort((frontier[:, None] + offsets[None, :]).ravel())
            neighbours = neighbours[np.r_[True, neighbours[1:] != neighbours[:-1]]]
            neighbours = neighbours[passable[neighbours] & ~seen[neighbours]]
            seen[neighbours] = True
            frontier = neighbours
        return seen.reshape(nx + 2, width)[1:-1, 1:-1]


def flight_plane(
    forest: Forest,
    altitude: float,
    radius: float,
    resolution: float = 0.05,
    padding: float = 2.0,
) -> FlightPlane:
    """The :class:`FlightPlane` of ``forest`` at ``altitude`` (m) for a sphere of
    ``radius`` (m), covering its bounds plus ``padding`` (m) on each side.

    Exact per cell: a pillar's cross-section at the altitude is a disc (shrunk where the
    sphere passes near its top), a ring capsule's is found by the point-segment distance
    in a window around it. Raises ValueError when the plane is within the threshold of
    the ground.
    """
    if not resolution > 0.0 or not radius > 0.0:
        raise ValueError(f"need resolution > 0 and radius > 0, got {resolution}, {radius}")
    x_min, x_max, y_min, y_max, _ = forest.bounds
    origin = np.array([x_min - padding, y_min - padding])
    shape = (
        int(math.ceil((x_max - x_min + 2 * padding) / resolution)),
        int(math.ceil((y_max - y_min + 2 * padding) / resolution)),
    )
    plane = FlightPlane(np.ones(shape, dtype=bool), origin, float(resolution), altitude, radius)
    threshold = plane.threshold
    if altitude - forest.ground_z <= threshold:
        raise ValueError(
            f"flight altitude {altitude} m is within {threshold:.3f} m of the ground "
            f"({forest.ground_z} m)"
        )
    free = plane.free
    centres_x = origin[0] + (np.arange(shape[0]) + 0.5) * resolution
    centres_y = origin[1] + (np.arange(shape[1]) + 0.5) * resolution

    def window(low_xy: np.ndarray, high_xy: np.ndarray) -> tuple[slice, slice] | None:
        low = np.maximum(np.floor((low_xy - origin) / resolution).astype(int), 0)
        high = np.minimum(np.ceil((high_xy - origin) / resolution).astype(int) + 1, shape)
        if np.any(high <= low):
            return None
        return slice(low[0], high[0]), slice(low[1], high[1])

    for x, y, pillar_radius, z_min, z_max in forest.pillars:
        vertical = max(z_min - altitude, altitude - z_max, 0.0)
        if vertical > threshold:
            continue
        reach = pillar_radius + math.sqrt(threshold**2 - vertical**2)
        cells = window(np.array([x - reach, y - reach]), np.array([x + reach, y + reach]))
        if cells is None:
            continue
        dx = centres_x[cells[0], None] - x
        dy = centres_y[None, cells[1]] - y
        free[cells] &= dx * dx + dy * dy > reach * reach
    for capsule in forest.obstacles.capsules:
        a, b, reach = capsule[0:3], capsule[3:6], capsule[6] + threshold
        if min(a[2], b[2]) - reach > altitude or max(a[2], b[2]) + reach < altitude:
            continue
        cells = window(np.minimum(a[:2], b[:2]) - reach, np.maximum(a[:2], b[:2]) + reach)
        if cells is None:
            continue
        gx, gy = np.meshgrid(centres_x[cells[0]], centres_y[cells[1]], indexing="ij")
        offset = np.stack([gx - a[0], gy - a[1], np.full(gx.shape, altitude - a[2])], axis=-1)
        along = b - a
        s = np.clip(offset @ along / max(float(along @ along), 1e-300), 0.0, 1.0)
        distance = np.linalg.norm(offset - s[..., None] * along, axis=-1)
        free[cells] &= distance > reach
    free.setflags(write=False)
    return plane


# --------------------------------------------------------------------------- paths


def _nearest_free_cell(plane: FlightPlane, p_W: np.ndarray, mask: np.ndarray) -> np.ndarray:
    cells = np.argwhere(mask)
    if cells.size == 0:
        raise ValueError("the flight plane has no free cell")
    return cells[np.argmin(np.sum((plane.centre_of(cells) - p_W[:2]) ** 2, axis=1))]


def _pull_string(plane: FlightPlane, points: np.ndarray) -> np.ndarray:
    """Greedy shortcuts: from each kept point, jump to the farthest point in clear sight."""
    kept = [0]
    while kept[-1] < len(points) - 1:
        anchor = kept[-1]
        ahead = points[anchor + 1 :]
        clear = plane._clear_from(points[anchor], ahead)
        # The next point is always in sight (the path's own edges are certified).
        kept.append(anchor + 1 + int(np.flatnonzero(clear)[-1]) if clear.any() else anchor + 1)
    return points[kept]


def truncate_at_ball(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """The polyline (N, 3) up to where it first comes within ``radius`` of ``centre``
    (the whole polyline if it never does; its first point alone if that is inside)."""
    for k in range(len(points) - 1):
        a, b = points[k], points[k + 1]
        along, offset = b - a, a - centre
        # |offset + t along|^2 = radius^2: the entry is the smaller root in [0, 1].
        qa, qb = along @ along, 2.0 * offset @ along
        qc = offset @ offset - radius * radius
        if qc <= 0.0:
            return points[: k + 1]
        discriminant = qb * qb - 4.0 * qa * qc
        if qa > 0.0 and discriminant >= 0.0:
            t = (-qb - math.sqrt(discriminant)) / (2.0 * qa)
            if 0.0 <= t <= 1.0:
                return np.vstack([points[: k + 1], a + t * along])
    return points


def shortest_path(
    plane: FlightPlane,
    start_W: ArrayLike,
    goal_W: ArrayLike,
    reachable: np.ndarray | None = None,
    stop_within: float = 0.0,
) -> tuple[float, np.ndarray]:
    """Length (m) and polyline (N, 3) of a short collision-free path for the sphere from
    ``start_W`` to ``goal_W`` (3,) in ``plane``, ending where it first comes within
    ``stop_within`` (m) of the goal; ``inf`` and an empty array if there is none.

    A point in a free cell is joined to its cell's centre (certified: the cell is clear);
    a point outside every free cell (off the plane's free space) is joined to the nearest
    free cell of ``reachable`` (default: every free cell) by a straight, uncertified
    step. The 8-connected A* path between the cells is shortened by string pulling
    (certified in the plane) and lifted linearly from the start's height to the goal's.
    """
    start = np.asarray(start_W, dtype=float).reshape(3)
    goal = np.asarray(goal_W, dtype=float).reshape(3)
    mask = plane.free if reachable is None else reachable
    cells = []
    for point in (start, goal):
        cell = plane.cell_of(point)
        inside = np.all((cell >= 0) & (cell < mask.shape))
        if not (inside and mask[cell[0], cell[1]]):
            cell = _nearest_free_cell(plane, point, mask)
        cells.append((int(cell[0]), int(cell[1])))
    path_cells = plane.grid_path(cells[0], cells[1])
    if path_cells is None:
        return math.inf, np.zeros((0, 3))
    planar = _pull_string(plane, np.vstack([start[:2], plane.centre_of(path_cells), goal[:2]]))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(planar, axis=0).T))])
    heights = start[2] + (goal[2] - start[2]) * arc / max(arc[-1], 1e-12)
    points = np.column_stack([planar, heights])
    if stop_within > 0.0:
        points = truncate_at_ball(points, goal, stop_within)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()), points


# --------------------------------------------------------------------------- goals


class GoalDraws:
    """The harness's goals, drawn as they are needed: ``draws[k]`` is goal k (3,).

    Goal k lies at the plane's altitude, at least ``min_separation`` (m, horizontally)
    from goal k - 1 (goal 0 from ``start_W``), farther than ``clearance`` (m) from every
    obstacle (:func:`~lflh_drake.forests.random_free_point`) and in the free space of
    ``plane`` reachable from the start. Goals are drawn in order from one generator, so
    ``draws[k]`` depends on ``seed`` and k only, not on when it was asked for.
    """

    def __init__(
        self,
        forest: Forest,
        plane: FlightPlane,
        start_W: ArrayLike,
        seed: int | np.random.SeedSequence,
        min_separation: float = 20.0,
        clearance: float = 0.5,
        max_draws: int = 1000,
    ) -> None:
        self._forest = forest
        self._plane = plane
        self._start = np.asarray(start_W, dtype=float).reshape(3)
        self._reachable = plane.reachable_from(self._start)
        self._rng = np.random.default_rng(seed)
        self._min_separation = float(min_separation)
        self._clearance = float(clearance)
        self._max_draws = int(max_draws)
        self._goals: list[np.ndarray] = []

    @property
    def reachable(self) -> np.ndarray:
        """(nx, ny) the plane's free cells reachable from the start."""
        return self._reachable

    @property
    def drawn(self) -> np.ndarray:
        """(k, 3) the goals drawn so far."""
        return np.array(self._goals).reshape(-1, 3)

    def __getitem__(self, index: int) -> np.ndarray:
        if index < 0:
            raise IndexError(f"goal index {index} < 0")
        while len(self._goals) <= index:
            self._goals.append(self._draw(len(self._goals)))
        return self._goals[index]

    def _draw(self, index: int) -> np.ndarray:
        previous = self._goals[-1] if self._goals else self._start
        for _ in range(self._max_draws):
            goal = random_free_point(
                self._forest,
                self._rng,
                self._clearance,
                self._plane.altitude,
                away_from=previous,
                min_separation=self._min_separation,
            )
            cell = self._plane.cell_of(goal)
            inside = np.all((cell >= 0) & (cell < self._reachable.shape))
            if inside and self._reachable[cell[0], cell[1]]:
                goal.setflags(write=False)
                return goal
        raise ValueError(
            f"goal {index}: no reachable point {self._min_separation} m from the previous "
            f"goal in {self._max_draws} draws in {self._forest!r}"
        )
