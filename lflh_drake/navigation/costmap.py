"""An occupancy grid built from LiDAR scans as the robot drives, and distance transforms.

In the BARN evaluation the robot has no map: the grid starts unknown and every scan marks
the cells its beams end in as occupied and the cells they cross as free (log-odds, as a
ROS costmap's obstacle layer with ray-trace clearing). Unknown cells count as free for
planning.

Grid frame: cell ``(ix, iy)`` covers ``[x_min + ix res, x_min + (ix + 1) res)`` along W's
x and likewise along y; arrays are indexed ``[ix, iy]``. Lengths in m, angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from lflh_drake.geometry import sensor_pose
from lflh_drake.robots import LidarConfig

# Beams this close to range_max count as "no return".
_NO_RETURN_MARGIN = 1e-6  # m


def distance_transform(occupied: np.ndarray, resolution: float, max_distance: float) -> np.ndarray:
    """Euclidean distance (m) from every cell centre to the nearest occupied cell centre.

    Exact (not a chamfer approximation) up to ``max_distance``; farther cells, and all
    cells of a grid with nothing occupied, read ``max_distance``. Cells outside the array
    count as free. Separable: a 1D nearest-occupied pass along axis 0, then a minimum over
    the offsets along axis 1 that can still beat the cap, so the cost is
    O(cells * max_distance / resolution).

    Args:
        occupied: (nx, ny) bool grid.
        resolution: cell size (m), > 0.
        max_distance: cap (m), >= 0.
    """
    occupied = np.asarray(occupied)
    if occupied.dtype != np.bool_ or occupied.ndim != 2:
        raise ValueError(f"occupied must be a 2D bool array, got {occupied.dtype} {occupied.shape}")
    if not resolution > 0.0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    if not max_distance >= 0.0:
        raise ValueError(f"max_distance must be >= 0, got {max_distance}")
    num_x = occupied.shape[0]
    cap = int(np.ceil(max_distance / resolution))
    far = num_x + cap + 1  # farther than any cap, in cells
    index = np.arange(num_x)[:, None]
    # Pass 1: distance (cells) to the nearest occupied cell in the same column.
    previous = np.maximum.accumulate(np.where(occupied, index, -far), axis=0)
    following = np.minimum.accumulate(np.where(occupied, index, 2 * far)[::-1], axis=0)[::-1]
    column = np.minimum(np.minimum(index - previous, following - index), cap + 1)
    # Pass 2: D^2(i, j) = min_k (j - k)^2 + column^2(i, k); only |j - k| <= cap matters,
    # and only rows with a column value within the cap can change. Squared cell counts
    # are small integers, exact in float32 (half the memory traffic of float64).
    squared = column.astype(np.float32) ** 2
    rows = np.flatnonzero(np.any(column <= cap, axis=1))
    if rows.size:
        row_squared = squared[rows]
        best = row_squared.copy()
        shifted = np.empty_like(row_squared)
        for offset in range(1, min(cap, occupied.shape[1] - 1) + 1):
            np.add(row_squared[:, :-offset], offset * offset, out=shifted[:, :-offset])
            np.minimum(best[:, offset:], shifted[:, :-offset], out=best[:, offset:])
            np.add(row_squared[:, offset:], offset * offset, out=shifted[:, offset:])
            np.minimum(best[:, :-offset], shifted[:, offset:], out=best[:, :-offset])
        squared[rows] = best
    return np.minimum(np.sqrt(squared.astype(np.float64)) * resolution, max_distance)


def scan_endpoints(
    X_WB: ArrayLike, ranges: ArrayLike, lidar: LidarConfig
) -> tuple[np.ndarray, np.ndarray]:
    """World positions of a scan's beam ends and which beams returned an echo.

    Args:
        X_WB: body pose (x, y, yaw) in W, shape (3,).
        ranges: (num_beams,) ranges (m), beams ordered right to left.
        lidar: the sensor (beam angles, range limits, mounting p_BS).

    Returns:
        p_WE: (num_beams, 2) beam end points in W (m).
        hit: (num_beams,) bool, True where the beam hit something (range_min < range <
            range_max); a beam at range_min means the sensor is inside an obstacle.
    """
    X_WB = np.asarray(X_WB, dtype=np.float64)
    ranges = np.asarray(ranges, dtype=np.float64)
    if X_WB.shape != (3,) or not np.all(np.isfinite(X_WB)):
        raise ValueError(f"X_WB must be a finite (3,) pose, got {X_WB}")
    if ranges.shape != (lidar.num_beams,):
        raise ValueError(f"ranges must have shape ({lidar.num_beams},), got {ranges.shape}")
    if not np.all(np.isfinite(ranges)):
        raise ValueError("ranges must be finite")
    p_WS, yaw_WS = sensor_pose(X_WB, lidar.p_BS)
    angles = yaw_WS + lidar.beam_angles
    p_WE = p_WS + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    hit = (ranges > lidar.range_min) & (ranges < lidar.range_max - _NO_RETURN_MARGIN)
    return p_WE, hit


@dataclass(frozen=True)
class OccupancyGridConfig:
    """Extent, resolution and sensor model of an :class:`OccupancyGrid`.

    The default extent covers a BARN world with its start box and goal:
    x in [-6, 2] m, y in [-1, 15] m, at 0.05 m (160 x 320 cells). Each scan adds
    ``hit_log_odds`` to the cells beams end in and ``miss_log_odds`` to the cells they
    cross (once per cell and scan; a cell hit in the same scan is not cleared), clamped to
    ``log_odds_limits``; a cell is occupied when its log-odds exceed 0. The asymmetry
    (one hit outweighs two misses) keeps thin BARN cylinders from being cleared by beams
    that graze them. Free space is traced only ``free_space_range`` m along each beam.
    """

    x_range: tuple[float, float] = (-6.0, 2.0)  # m
    y_range: tuple[float, float] = (-1.0, 15.0)  # m
    resolution: float = 0.05  # m
    hit_log_odds: float = 0.85  # p = 0.7
    miss_log_odds: float = -0.4  # p = 0.4
    log_odds_limits: tuple[float, float] = (-2.0, 3.5)
    free_space_range: float = 5.0  # m

    def __post_init__(self) -> None:
        if not self.resolution > 0.0:
            raise ValueError(f"OccupancyGridConfig.resolution must be > 0, got {self.resolution}")
        for name in ("x_range", "y_range"):
            low, high = getattr(self, name)
            if not (np.isfinite(low) and np.isfinite(high) and high - low >= self.resolution):
                raise ValueError(
                    f"OccupancyGridConfig.{name} must be finite with at least one cell, "
                    f"got {(low, high)}"
                )
        if not (self.hit_log_odds > 0.0 and self.miss_log_odds < 0.0):
            raise ValueError("OccupancyGridConfig needs hit_log_odds > 0 > miss_log_odds")
        low, high = self.log_odds_limits
        if not low < 0.0 < high:
            raise ValueError(
                f"OccupancyGridConfig.log_odds_limits must bracket 0, got {self.log_odds_limits}"
            )
        if not self.free_space_range >= 0.0:
            raise ValueError("OccupancyGridConfig.free_space_range must be >= 0")

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny) cells; the upper bounds are rounded to whole cells."""
        return (
            int(round((self.x_range[1] - self.x_range[0]) / self.resolution)),
            int(round((self.y_range[1] - self.y_range[0]) / self.resolution)),
        )


class OccupancyGrid:
    """A log-odds occupancy grid in the world frame W, updated from LiDAR scans.

    The grid is mutable (:meth:`update_from_scan`, :meth:`mark_occupied`); take a
    :meth:`copy` before changing one that others hold.

    Attributes:
        config: extent, resolution and sensor model.
        log_odds: (nx, ny) float array, 0 = unknown, > 0 occupied, < 0 free.
    """

    def __init__(self, config: OccupancyGridConfig | None = None) -> None:
        self.config = OccupancyGridConfig() if config is None else config
        if not isinstance(self.config, OccupancyGridConfig):
            raise ValueError(f"config must be an OccupancyGridConfig, got {type(config).__name__}")
        self.log_odds = np.zeros(self.config.shape)

    @property
    def resolution(self) -> float:
        return self.config.resolution

    @property
    def origin(self) -> np.ndarray:
        """Lower corner (x_min, y_min) of cell (0, 0) in W (m)."""
        return np.array([self.config.x_range[0], self.config.y_range[0]])

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape

    def copy(self) -> OccupancyGrid:
        grid = OccupancyGrid(self.config)
        grid.log_odds = self.log_odds.copy()
        return grid

    def world_to_cell(self, points: ArrayLike) -> np.ndarray:
        """(..., 2) points in W -> (..., 2) int cells (ix, iy); may lie outside the grid."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim == 0 or points.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2), got {points.shape}")
        return np.floor((points - self.origin) / self.resolution).astype(np.int64)

    def cell_to_world(self, cells: ArrayLike) -> np.ndarray:
        """(..., 2) cells (ix, iy) -> (..., 2) cell centres in W (m)."""
        cells = np.asarray(cells)
        if cells.ndim == 0 or cells.shape[-1] != 2:
            raise ValueError(f"cells must have shape (..., 2), got {cells.shape}")
        return self.origin + (cells + 0.5) * self.resolution

    def in_bounds(self, cells: np.ndarray) -> np.ndarray:
        """(..., 2) int cells -> (...) bool, True inside the grid."""
        num_x, num_y = self.shape
        return (
            (cells[..., 0] >= 0)
            & (cells[..., 0] < num_x)
            & (cells[..., 1] >= 0)
            & (cells[..., 1] < num_y)
        )

    def occupied(self) -> np.ndarray:
        """(nx, ny) bool: log-odds above 0. Unknown cells are not occupied."""
        return self.log_odds > 0.0

    def distance(self, max_distance: float) -> np.ndarray:
        """(nx, ny) distance (m) from each cell centre to the nearest occupied cell centre,
        capped at ``max_distance`` (see :func:`distance_transform`)."""
        return distance_transform(self.occupied(), self.resolution, max_distance)

    def inflated(self, radius: float) -> np.ndarray:
        """(nx, ny) bool: cells whose centre lies within ``radius`` (m) of an occupied cell's
        centre (occupied cells included). BARN's ROS costmap inflates by 0.30 m."""
        if not radius >= 0.0:
            raise ValueError(f"radius must be >= 0, got {radius}")
        # Cap one cell beyond the radius so that "far" never compares equal to it; the
        # tolerance keeps cells exactly at the radius (3 * 0.1 > 0.3 in floating point).
        return self.distance(radius + self.resolution) <= radius + 1e-9

    def is_free(self, points: ArrayLike) -> np.ndarray:
        """(..., 2) points in W -> (...) bool: not in an occupied cell. Unknown cells and
        points outside the grid are free (the robot has no map)."""
        cells = self.world_to_cell(points)
        inside = self.in_bounds(cells)
        free = np.ones(cells.shape[:-1], dtype=bool)
        free[inside] = ~self.occupied()[cells[inside][:, 0], cells[inside][:, 1]]
        return free

    def occupied_points(self, lower: ArrayLike, upper: ArrayLike) -> np.ndarray:
        """(K, 2) centres (m) of the occupied cells whose centre lies in the box
        [lower, upper] (W, m)."""
        lower = np.asarray(lower, dtype=np.float64)
        upper = np.asarray(upper, dtype=np.float64)
        if lower.shape != (2,) or upper.shape != (2,):
            raise ValueError(
                f"lower and upper must have shape (2,), got {lower.shape}, {upper.shape}"
            )
        lower_cell = np.clip(self.world_to_cell(lower), 0, np.array(self.shape) - 1)
        upper_cell = np.clip(self.world_to_cell(upper), 0, np.array(self.shape) - 1)
        window = self.occupied()[
            lower_cell[0] : upper_cell[0] + 1, lower_cell[1] : upper_cell[1] + 1
        ]
        centres = self.cell_to_world(np.argwhere(window) + lower_cell)
        keep = np.all((centres >= lower) & (centres <= upper), axis=1)
        return centres[keep]

    def mark_occupied(self, points: ArrayLike) -> None:
        """Sets the cells holding ``points`` ((K, 2), W) to the occupied limit, e.g. to seed
        known obstacles. Points outside the grid are ignored."""
        cells = self.world_to_cell(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        cells = cells[self.in_bounds(cells)]
        self.log_odds[cells[:, 0], cells[:, 1]] = self.config.log_odds_limits[1]

    def update_from_scan(self, X_WB: ArrayLike, ranges: ArrayLike, lidar: LidarConfig) -> None:
        """Integrates one scan taken at body pose X_WB (3,): cells where beams end with an
        echo become more occupied, cells the beams cross (up to ``free_space_range``) more
        free. Beams are traced by sampling every ``resolution`` m, all beams at once."""
        p_WE, hit = scan_endpoints(X_WB, ranges, lidar)
        config = self.config
        resolution = config.resolution
        p_WS, _ = sensor_pose(np.asarray(X_WB, dtype=np.float64), lidar.p_BS)
        ranges = np.asarray(ranges, dtype=np.float64)
        # Stop free tracing half a cell short of a hit, so the hit cell is not crossed.
        traced = np.minimum(
            np.where(hit, ranges - 0.5 * resolution, ranges), config.free_space_range
        )
        num_steps = int(np.ceil(traced.max(initial=0.0) / resolution)) + 1
        distances = np.arange(num_steps) * resolution  # (T,) m along each beam
        along = distances[None, :] < traced[:, None]  # (M, T)
        # Work in cell units: sample = sensor + distance * direction, divided by resolution.
        sensor_cells = (p_WS - self.origin) / resolution
        directions = (p_WE - p_WS) / (np.maximum(ranges, 1e-12)[:, None] * resolution)
        crossed = self._flat_mask(
            (sensor_cells[0] + directions[:, :1] * distances)[along],
            (sensor_cells[1] + directions[:, 1:] * distances)[along],
        )
        end_cells = (p_WE[hit] - self.origin) / resolution
        ended = self._flat_mask(end_cells[:, 0], end_cells[:, 1])
        crossed &= ~ended  # marking wins over clearing within one scan
        log_odds = self.log_odds.reshape(-1)  # a view: updates land in self.log_odds
        log_odds[crossed] += config.miss_log_odds
        log_odds[ended] += config.hit_log_odds
        np.clip(log_odds, *config.log_odds_limits, out=log_odds)

    def _flat_mask(self, cell_x: np.ndarray, cell_y: np.ndarray) -> np.ndarray:
        """(nx * ny,) bool, True for the cells holding the points (in cell units)."""
        num_x, num_y = self.shape
        ix = np.floor(cell_x).astype(np.int64)
        iy = np.floor(cell_y).astype(np.int64)
        inside = (ix >= 0) & (ix < num_x) & (iy >= 0) & (iy < num_y)
        mask = np.zeros(num_x * num_y, dtype=bool)
        mask[ix[inside] * num_y + iy[inside]] = True
        return mask
