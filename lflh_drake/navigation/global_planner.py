"""A* on the occupancy grid: the global path that DWA and the learned planner follow.

The search runs on a coarser copy of the grid (0.1 m by default) whose cells carry the
distance to the nearest occupied fine cell: cells nearer than ``lethal_radius`` are
impassable, and a soft cost that rises toward that radius keeps paths in the middle of
gaps (as the inflation layer of a ROS costmap does for navfn). Unknown cells are free.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.navigation.costmap import OccupancyGrid

_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class GlobalPlannerConfig:
    """A* settings.

    A step into a cell at distance d (m) from the nearest obstacle costs its length times
    ``1 + cost_weight * ((cost_radius - d) / (cost_radius - lethal_radius))^2`` for
    ``lethal_radius <= d < cost_radius``, times 1 beyond; cells with d < lethal_radius are
    impassable. The default lethal radius is the Jackal's inscribed radius (half its
    0.43 m width) plus a few cm.

    Attributes:
        resolution: planning cell size (m), an integer multiple of the grid's.
        lethal_radius: clearance (m) below which a cell centre is impassable.
        cost_radius: clearance (m) beyond which cells cost their length only.
        cost_weight: soft cost at the lethal radius, relative to free space.
        smoothing_window: points of the moving average that smooths the cell path (odd;
            1 keeps the raw 8-connected path).
    """

    resolution: float = 0.1
    lethal_radius: float = 0.25
    cost_radius: float = 0.6
    cost_weight: float = 4.0
    smoothing_window: int = 5

    def __post_init__(self) -> None:
        if not self.resolution > 0.0:
            raise ValueError(f"GlobalPlannerConfig.resolution must be > 0, got {self.resolution}")
        if not 0.0 <= self.lethal_radius < self.cost_radius:
            raise ValueError(
                "GlobalPlannerConfig needs 0 <= lethal_radius < cost_radius, got "
                f"{self.lethal_radius}, {self.cost_radius}"
            )
        if not self.cost_weight >= 0.0:
            raise ValueError(
                f"GlobalPlannerConfig.cost_weight must be >= 0, got {self.cost_weight}"
            )
        if self.smoothing_window < 1 or self.smoothing_window % 2 == 0:
            raise ValueError(
                f"GlobalPlannerConfig.smoothing_window must be odd and >= 1, "
                f"got {self.smoothing_window}"
            )


def cost_multipliers(grid: OccupancyGrid, config: GlobalPlannerConfig) -> np.ndarray:
    """(nx', ny') per-metre cost of each planning cell: >= 1, +inf where impassable.

    Planning cell (i, j) covers fine cells [f i, f (i + 1)) x [f j, f (j + 1)),
    f = config.resolution / grid.resolution; its clearance is the smallest of theirs,
    within half a fine cell's diagonal of the clearance at its centre.
    """
    ratio = config.resolution / grid.resolution
    factor = int(round(ratio))
    if factor < 1 or abs(ratio - factor) > 1e-9:
        raise ValueError(
            f"config.resolution ({config.resolution}) must be an integer multiple of the "
            f"grid's ({grid.resolution})"
        )
    fine = grid.distance(config.cost_radius)
    num_x, num_y = -(-fine.shape[0] // factor), -(-fine.shape[1] // factor)
    padded = np.full((num_x * factor, num_y * factor), config.cost_radius)
    padded[: fine.shape[0], : fine.shape[1]] = fine
    clearance = padded.reshape(num_x, factor, num_y, factor).min(axis=(1, 3))
    closeness = (config.cost_radius - clearance) / (config.cost_radius - config.lethal_radius)
    multipliers = 1.0 + config.cost_weight * np.clip(closeness, 0.0, 1.0) ** 2
    multipliers[clearance < config.lethal_radius] = np.inf
    return multipliers


def astar(
    multipliers: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> list[tuple[int, int]] | None:
    """Cheapest 8-connected path between two cells, or None if the goal is unreachable.

    Each step costs its length (1 or sqrt 2 cells) times the multiplier of the cell it
    enters; the octile-distance heuristic is admissible since multipliers are >= 1.

    Args:
        multipliers: (nx, ny) per-cell cost >= 1, +inf for impassable cells.
        start, goal: (ix, iy) passable cells.

    Returns:
        The cells from start to goal inclusive.
    """
    multipliers = np.asarray(multipliers, dtype=np.float64)
    if multipliers.ndim != 2 or np.any(multipliers < 1.0):
        raise ValueError("multipliers must be a 2D array of values >= 1 (inf = impassable)")
    num_x, num_y = multipliers.shape
    for name, cell in (("start", start), ("goal", goal)):
        if not (0 <= cell[0] < num_x and 0 <= cell[1] < num_y):
            raise ValueError(f"{name} {cell} lies outside the {num_x} x {num_y} grid")
        if not np.isfinite(multipliers[cell]):
            raise ValueError(f"{name} {cell} is impassable")
    # A border of impassable cells removes bounds checks; flat lists are fastest in Python.
    width = num_y + 2
    padded = np.full((num_x + 2, width), np.inf)
    padded[1:-1, 1:-1] = multipliers
    cost = padded.ravel().tolist()
    neighbours = [
        (dx * width + dy, _SQRT2 if dx and dy else 1.0)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        if (dx, dy) != (0, 0)
    ]
    start_index = (start[0] + 1) * width + start[1] + 1
    goal_index = (goal[0] + 1) * width + goal[1] + 1
    goal_x, goal_y = goal[0] + 1, goal[1] + 1

    def heuristic(index: int) -> float:
        dx = abs(index // width - goal_x)
        dy = abs(index % width - goal_y)
        # Octile distance, nudged up 0.1% to break ties toward the goal.
        return 1.001 * (dx + dy + (_SQRT2 - 2.0) * min(dx, dy))

    best = {start_index: 0.0}
    parent = {start_index: -1}
    closed = set()
    frontier = [(heuristic(start_index), 0.0, start_index)]
    push, pop = heapq.heappush, heapq.heappop
    while frontier:
        _, cost_so_far, index = pop(frontier)
        if index in closed:
            continue
        if index == goal_index:
            path = []
            while index != -1:
                path.append((index // width - 1, index % width - 1))
                index = parent[index]
            return path[::-1]
        closed.add(index)
        for offset, length in neighbours:
            neighbour = index + offset
            new_cost = cost_so_far + length * cost[neighbour]
            if new_cost < best.get(neighbour, math.inf):
                best[neighbour] = new_cost
                parent[neighbour] = index
                push(frontier, (new_cost + heuristic(neighbour), new_cost, neighbour))
    return None


def _nearest_passable(multipliers: np.ndarray, cell: np.ndarray) -> tuple[int, int] | None:
    passable = np.argwhere(np.isfinite(multipliers))
    if passable.size == 0:
        return None
    nearest = passable[np.argmin(np.sum((passable - cell) ** 2, axis=1))]
    return int(nearest[0]), int(nearest[1])


def plan_path(
    grid: OccupancyGrid,
    start_xy: ArrayLike,
    goal_xy: ArrayLike,
    config: GlobalPlannerConfig | None = None,
) -> np.ndarray | None:
    """A path from ``start_xy`` to ``goal_xy`` (W, m) around the grid's obstacles.

    A start or goal inside the lethal zone (or occupied) is searched from the nearest
    passable cell instead. Points outside the grid raise ValueError.

    Returns:
        (N, 2) world-frame points, N >= 2: ``start_xy`` first, then planning-cell centres
        (moving-average smoothed, each kept out of the lethal zone), ``goal_xy`` last; or
        None if no path exists.
    """
    config = GlobalPlannerConfig() if config is None else config
    start_xy = np.asarray(start_xy, dtype=np.float64)
    goal_xy = np.asarray(goal_xy, dtype=np.float64)
    multipliers = cost_multipliers(grid, config)
    cells = []
    for name, point in (("start_xy", start_xy), ("goal_xy", goal_xy)):
        if point.shape != (2,) or not np.all(np.isfinite(point)):
            raise ValueError(f"{name} must be a finite (2,) point, got {point}")
        cell = np.floor((point - grid.origin) / config.resolution).astype(np.int64)
        if not (0 <= cell[0] < multipliers.shape[0] and 0 <= cell[1] < multipliers.shape[1]):
            raise ValueError(f"{name} {point} lies outside the grid")
        passable = (
            (int(cell[0]), int(cell[1]))
            if np.isfinite(multipliers[cell[0], cell[1]])
            else _nearest_passable(multipliers, cell)
        )
        if passable is None:
            return None
        cells.append(passable)
    path_cells = astar(multipliers, cells[0], cells[1])
    if path_cells is None:
        return None
    centres = grid.origin + (np.asarray(path_cells, dtype=np.float64) + 0.5) * config.resolution
    centres = _smooth(centres, multipliers, grid.origin, config)
    # The cell centres at either end are replaced by the exact points.
    return np.vstack([start_xy, centres[1:-1], goal_xy])


def _smooth(
    points: np.ndarray, multipliers: np.ndarray, origin: np.ndarray, config: GlobalPlannerConfig
) -> np.ndarray:
    half = config.smoothing_window // 2
    if half == 0 or points.shape[0] <= 2:
        return points
    # Edge padding keeps the ends in place and the average unbiased near them.
    padded = np.pad(points, ((half, half), (0, 0)), mode="edge")
    kernel = np.ones(config.smoothing_window) / config.smoothing_window
    smoothed = np.stack(
        [np.convolve(padded[:, axis], kernel, mode="valid") for axis in range(2)], axis=1
    )
    # Averaging cuts corners: keep the raw point wherever the smoothed one is impassable.
    cells = np.floor((smoothed - origin) / config.resolution).astype(np.int64)
    cells = np.clip(cells, 0, np.array(multipliers.shape) - 1)
    impassable = ~np.isfinite(multipliers[cells[:, 0], cells[:, 1]])
    smoothed[impassable] = points[impassable]
    smoothed[[0, -1]] = points[[0, -1]]
    return smoothed


def path_ahead(path: ArrayLike, p_W: ArrayLike, lookahead: float) -> np.ndarray:
    """The stretch of ``path`` from its vertex nearest ``p_W`` to ``lookahead`` m further.

    Args:
        path: (N, 2) polyline in W (m), N >= 1.
        p_W: (2,) robot position in W (m).
        lookahead: distance along the path (m), >= 0.

    Returns:
        (K, 2) points, K >= 1: path vertices from the nearest one on, ending at the point
        ``lookahead`` m along (interpolated), or at the path's last point if less remains.
    """
    path = np.asarray(path, dtype=np.float64)
    p_W = np.asarray(p_W, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 1:
        raise ValueError(f"path must have shape (N, 2) with N >= 1, got {path.shape}")
    if p_W.shape != (2,):
        raise ValueError(f"p_W must have shape (2,), got {p_W.shape}")
    if not lookahead >= 0.0:
        raise ValueError(f"lookahead must be >= 0, got {lookahead}")
    nearest = int(np.argmin(np.sum((path - p_W) ** 2, axis=1)))
    remaining = path[nearest:]
    segment_lengths = np.linalg.norm(np.diff(remaining, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(segment_lengths)])
    if arc[-1] <= lookahead:
        return remaining.copy()
    segment = int(np.searchsorted(arc, lookahead, side="right")) - 1
    fraction = (lookahead - arc[segment]) / segment_lengths[segment]
    end = remaining[segment] + fraction * (remaining[segment + 1] - remaining[segment])
    return np.vstack([remaining[: segment + 1], end])


def local_goal(path: ArrayLike, p_W: ArrayLike, lookahead: float) -> np.ndarray:
    """(2,) the point ``lookahead`` m along ``path`` past its vertex nearest ``p_W`` (the
    goal if less remains); see :func:`path_ahead`."""
    return path_ahead(path, p_W, lookahead)[-1]
