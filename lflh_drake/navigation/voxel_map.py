"""A local 3D occupancy grid fused from depth images, as Ego-Planner's ``grid_map`` does it.

Each frame, the depth image's pixels (every ``stride``-th row and column) become points in
W. A voxel that holds a point is hit; voxels that rays cross on the way to their end are
missed. Each voxel gets at most one log-odds update per frame (+log(p_hit / (1 - p_hit))
for a hit, which wins over misses in the same frame; -log(p_miss / ...) for a miss),
clamped to [log-odds(p_min), log-odds(p_max)], and is occupied above log-odds(p_occ). With
Ego-Planner's numbers (0.65, 0.35, 0.12, 0.90, 0.80) an unseen voxel turns occupied after
6 hits. Pixels with no return (depth 0), beyond ``max_depth`` or with rays longer than
``max_ray_length`` clear free space up to ``max_ray_length`` and mark nothing.
Unknown counts as free, as in Ego-Planner; the planner inflates obstacles by
``ceil(inflation / resolution)`` voxels in a cube (Ego-Planner: 0.099 m -> 1 voxel).

Fast ways, measured on one core (field notes sec. 10): points are kept as separate x, y, z
arrays; free space is sampled along rays merged by their end voxel (the rays of
neighbouring pixels that end in one voxel cross nearly the same voxels), and a miss only
touches voxels that were hit before (a miss on a voxel at the floor of the clamp changes
nothing); inflation is kept up to date incrementally from the voxels whose occupancy
flipped, and recomputed by an OR of shifted slices only when the window scrolls.

Frames: W (z up). The window covers ``window_size`` m in x and y around the point it was
last centred on, and the fixed heights [z_min, z_max) of Ego-Planner's ground and virtual
ceiling; it scrolls by whole voxels when the robot is more than ``recenter_distance``
from its centre (what leaves the window is forgotten, as Ego-Planner clears outside its
local range). Voxel (i, j, k) of the lattice covers [i res, (i + 1) res) x [j res, ..) x
[z_min + k res, ..). Queries outside the window in x or y read unknown (free); below z_min
or above z_max they read occupied, and the inflated map also blocks the inflation's width
above the ground and below the ceiling (the body must keep off them as off obstacles; our
addition, for a body-sized inflation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

# Free-space rays are sampled in this many groups of similar length.
_FREE_SPACE_BUCKETS = 3
# Voxels turned occupied set their inflation cubes voxel by voxel below this many
# (voxel, neighbour) pairs, and by re-dilating their bounding box above it (the two cost
# the same, ~0.6 ms, at about 600 voxels of a 3-voxel inflation spread over 5 m).
_SCATTER_LIMIT = 200_000


def _dilate(grid: np.ndarray, r: int) -> np.ndarray:
    """``grid`` (3D bool) dilated by the cube of half width r voxels (separable OR of
    shifted slices; nothing enters from beyond the edges)."""
    dilated = grid.copy()
    for axis in range(3):
        source = dilated.copy()
        for step in range(1, r + 1):
            ahead = [slice(None)] * 3
            behind = [slice(None)] * 3
            ahead[axis], behind[axis] = slice(step, None), slice(None, -step)
            dilated[tuple(ahead)] |= source[tuple(behind)]
            dilated[tuple(behind)] |= source[tuple(ahead)]
    return dilated


def _unique(values: np.ndarray) -> np.ndarray:
    """``np.unique`` of a 1D integer array, by sorting: numpy 2.4's hash-based unique
    took ~230 us for 1200 voxel indices, 40 times a sort."""
    ordered = np.sort(values)
    return ordered[_first_of_runs(ordered)]


def _first_of_runs(ordered: np.ndarray) -> np.ndarray:
    """Mask of the first element of each run of equal values in a sorted 1D array."""
    first = np.ones(ordered.size, dtype=bool)
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    return first


def _log_odds(probability: float) -> float:
    return float(np.log(probability / (1.0 - probability)))


@dataclass(frozen=True)
class VoxelMapConfig:
    """Grid, window and sensor model (m; probabilities in (0, 1)). Ego-Planner's defaults."""

    resolution: float = 0.1
    window_size: float = 16.0  # x and y extent of the local window
    z_min: float = -0.01  # Ego-Planner's ground_height
    z_max: float = 2.9  # Ego-Planner's virtual_ceil_height
    recenter_distance: float = 1.0
    inflation: float = 0.099
    probability_hit: float = 0.65
    probability_miss: float = 0.35
    probability_min: float = 0.12
    probability_max: float = 0.90
    probability_occupancy: float = 0.80
    min_depth: float = 0.2  # depth_filter_mindist: closer pixels are dropped
    max_depth: float = 5.0  # depth_filter_maxdist: farther pixels count as no return
    max_ray_length: float = 4.5
    stride: int = 4  # pixels: every stride-th row and column
    # Free space from every free_stride-th pixel (a multiple of stride): misses matter
    # only where hits were wrong, and sampling rays is most of the fusion's cost.
    free_stride: int = 8

    def __post_init__(self) -> None:
        for name in (
            "resolution",
            "window_size",
            "recenter_distance",
            "min_depth",
            "max_depth",
            "max_ray_length",
        ):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"VoxelMapConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.inflation >= 0.0:
            raise ValueError(f"VoxelMapConfig.inflation must be >= 0, got {self.inflation}")
        if not self.z_max > self.z_min:
            raise ValueError(f"VoxelMapConfig needs z_max > z_min, got {self.z_min}, {self.z_max}")
        for name in (
            "probability_hit",
            "probability_miss",
            "probability_min",
            "probability_max",
            "probability_occupancy",
        ):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"VoxelMapConfig.{name} must be in (0, 1)")
        if not self.probability_min < self.probability_occupancy < self.probability_max:
            raise ValueError("VoxelMapConfig needs probability_min < _occupancy < _max")
        if self.probability_hit <= 0.5 or self.probability_miss >= 0.5:
            raise ValueError("VoxelMapConfig needs probability_hit > 0.5 > probability_miss")
        if self.stride < 1 or self.free_stride < self.stride or self.free_stride % self.stride:
            raise ValueError(
                "VoxelMapConfig.stride must be >= 1 and free_stride a multiple of it, got "
                f"{self.stride}, {self.free_stride}"
            )
        if self.recenter_distance > self.window_size / 4.0:
            raise ValueError("VoxelMapConfig.recenter_distance must be <= window_size / 4")

    @property
    def inflation_voxels(self) -> int:
        """Half width of the inflation cube, in voxels."""
        return int(np.ceil(self.inflation / self.resolution - 1e-9))

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels of the window along x, y, z."""
        horizontal = int(round(self.window_size / self.resolution))
        # Whole voxels between the ground and the ceiling: the window's top is <= z_max.
        vertical = int(np.floor((self.z_max - self.z_min) / self.resolution + 1e-9))
        return horizontal, horizontal, vertical


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (pixels) of a depth image: pixel (i, j) looks along
    ((j + 0.5 - cx) / fx, (i + 0.5 - cy) / fy, 1) in the camera frame C (x right, y down,
    z forward), depth along C's z (m)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def of(cls, camera: object) -> CameraIntrinsics:
        """The intrinsics of any object with width, height, fx, fy, cx and cy."""
        try:
            return cls(
                int(camera.width),
                int(camera.height),
                float(camera.fx),
                float(camera.fy),
                float(camera.cx),
                float(camera.cy),
            )
        except AttributeError as error:
            raise ValueError(
                f"camera must have width, height, fx, fy, cx, cy; {type(camera).__name__} "
                f"lacks {error.name}"
            ) from None


@dataclass(frozen=True, eq=False)
class _PixelRays:
    """Subsampled pixels: their (row, column) slices and ray slopes in C (z = 1)."""

    rows: slice
    columns: slice
    slope_x: np.ndarray  # (P,) x / z
    slope_y: np.ndarray  # (P,) y / z
    length_per_depth: np.ndarray  # (P,) ray length per unit depth


def _pixel_rays(camera: CameraIntrinsics, stride: int) -> _PixelRays:
    rows, columns = slice(stride // 2, None, stride), slice(stride // 2, None, stride)
    i = np.arange(camera.height)[rows]
    j = np.arange(camera.width)[columns]
    slope_x = np.broadcast_to((j + 0.5 - camera.cx) / camera.fx, (i.size, j.size)).ravel()
    slope_y = np.broadcast_to(((i + 0.5 - camera.cy) / camera.fy)[:, None], (i.size, j.size))
    slope_y = slope_y.ravel()
    return _PixelRays(rows, columns, slope_x, slope_y, np.sqrt(slope_x**2 + slope_y**2 + 1.0))


@dataclass(frozen=True)
class FusionStats:
    """What one frame did: points in the window, rays for free space (before and after
    merging by end voxel), ray samples in previously hit voxels, voxels that flipped."""

    hit_points: int
    free_rays: int
    merged_rays: int
    missed_samples: int
    became_occupied: int
    became_free: int


class VoxelMap:
    """The local occupancy grid. See the module docstring for the model and frames.

    Arrays carry a border of ``inflation_voxels`` (at least 1) voxels around the window
    so that neighbourhoods need no bounds checks; the border is never occupied and reads
    inflated (A* stays inside the window), and so do the ``inflation_voxels`` lowest and
    highest layers of the window (the ground and the ceiling, inflated).
    """

    def __init__(
        self, config: VoxelMapConfig | None = None, center: ArrayLike = (0.0, 0.0)
    ) -> None:
        config = VoxelMapConfig() if config is None else config
        if not isinstance(config, VoxelMapConfig):
            raise ValueError(f"config must be a VoxelMapConfig, got {type(config).__name__}")
        self._config = config
        self._res = config.resolution
        self._pad = max(config.inflation_voxels, 1)
        self._shape = config.shape
        padded = tuple(s + 2 * self._pad for s in self._shape)
        self._padded_shape = padded
        self._strides = np.array([padded[1] * padded[2], padded[2], 1])
        self._log_hit = _log_odds(config.probability_hit)
        self._log_miss = _log_odds(config.probability_miss)
        self._log_min = _log_odds(config.probability_min)
        self._log_max = _log_odds(config.probability_max)
        self._log_occupied = _log_odds(config.probability_occupancy)
        # Ego-Planner starts voxels just under the clamp floor ("unknown").
        self._log_unknown = self._log_min - 0.01
        self._log_odds = np.full(padded, self._log_unknown, dtype=np.float32)
        self._occupied = np.zeros(padded, dtype=bool)
        self._hit_now = np.zeros(padded, dtype=bool)  # scratch, all False between frames
        self._border = np.ones(padded, dtype=bool)
        p = self._pad
        self._border[p:-p, p:-p, p:-p] = False
        # The ground and the ceiling are obstacles too: the inflated grid blocks the
        # inflation's width of layers above the one and below the other.
        r = config.inflation_voxels
        self._border[:, :, : p + r] = True
        self._border[:, :, padded[2] - p - r :] = True
        self._inflated = self._border.copy()
        r = config.inflation_voxels
        offsets = np.stack(
            np.meshgrid(*[np.arange(-r, r + 1)] * 3, indexing="ij"), axis=-1
        ).reshape(-1, 3)
        self._neighbour_offsets = offsets @ self._strides
        self._rays: dict[tuple[CameraIntrinsics, int], _PixelRays] = {}
        self._origin = np.zeros(2, dtype=np.int64)  # lattice index of the window's first voxel
        self.recenter(center, force=True)

    # -- geometry ------------------------------------------------------------------------

    @property
    def config(self) -> VoxelMapConfig:
        return self._config

    @property
    def resolution(self) -> float:
        return self._res

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels of the window (without the border)."""
        return self._shape

    @property
    def origin(self) -> np.ndarray:
        """W position (m) of the window's lower corner (x, y, z_min)."""
        return np.array([*(self._origin * self._res), self._config.z_min])

    @property
    def lattice_origin(self) -> tuple[int, int]:
        """Lattice index (x, y) of the window's first voxel: padded index i in x is
        lattice voxel i - padding + lattice_origin[0] (covering [i res, (i + 1) res))."""
        return int(self._origin[0]), int(self._origin[1])

    @property
    def center(self) -> np.ndarray:
        """W position (m) of the window's centre in x and y."""
        return (self._origin + np.array(self._shape[:2]) / 2.0) * self._res

    @property
    def padding(self) -> int:
        """Border voxels on each side of the arrays."""
        return self._pad

    @property
    def inflated(self) -> np.ndarray:
        """(nx + 2 b, ny + 2 b, nz + 2 b) bool: occupied voxels dilated by the inflation
        cube, border b = :attr:`padding` True, and the inflation's width of layers over
        the ground and under the ceiling. Read-only view; A* searches on it."""
        view = self._inflated.view()
        view.setflags(write=False)
        return view

    @property
    def occupied(self) -> np.ndarray:
        """(nx, ny, nz) bool: voxels above the occupancy threshold (window only, a copy)."""
        p = self._pad
        return self._occupied[p:-p, p:-p, p:-p].copy()

    @property
    def log_odds(self) -> np.ndarray:
        """(nx, ny, nz) float32 log-odds of the window (a copy)."""
        p = self._pad
        return self._log_odds[p:-p, p:-p, p:-p].copy()

    def voxel_indices(self, points: ArrayLike) -> np.ndarray:
        """(N, 3) int padded-array indices of points (N, 3) in W (may lie outside)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lattice = np.floor((points - np.array([0.0, 0.0, self._config.z_min])) / self._res).astype(
            np.int64
        )
        lattice[:, :2] -= self._origin
        return lattice + self._pad

    def voxel_centers(self, indices: ArrayLike) -> np.ndarray:
        """W centres (N, 3) of padded-array indices (N, 3)."""
        indices = np.asarray(indices, dtype=np.float64).reshape(-1, 3) - self._pad
        return self.origin + (indices + 0.5) * self._res

    def flat_indices(self, indices: np.ndarray) -> np.ndarray:
        return indices @ self._strides

    def is_occupied(self, points: ArrayLike, inflated: bool = True) -> np.ndarray:
        """(N,) bool for points (N, 3) in W: inflated (default) or raw occupancy.

        Outside the window in x or y: False (unknown is free). Below z_min or at/above
        z_max: True (ground and ceiling).
        """
        indices = self.voxel_indices(points)
        p, (nx, ny, nz) = self._pad, self._shape
        inside_xy = ((indices[:, 0] >= p) & (indices[:, 0] < nx + p) & (indices[:, 1] >= p)) & (
            indices[:, 1] < ny + p
        )
        outside_z = (indices[:, 2] < p) | (indices[:, 2] >= nz + p)
        result = outside_z.copy()
        check = inside_xy & ~outside_z
        grid = self._inflated if inflated else self._occupied
        result[check] = grid.ravel()[self.flat_indices(indices[check])]
        return result

    def recenter(self, center: ArrayLike, force: bool = False) -> bool:
        """Scroll the window to centre on ``center`` (x, y) if it is more than
        ``recenter_distance`` off (or ``force``). Returns whether it moved."""
        center = np.asarray(center, dtype=np.float64)[:2]
        if not np.all(np.isfinite(center)):
            raise ValueError(f"center must be finite, got {center}")
        if not force and np.max(np.abs(center - self.center)) <= self._config.recenter_distance:
            return False
        new_origin = (
            np.floor(center / self._res + 0.5).astype(np.int64) - np.array(self._shape[:2]) // 2
        )
        shift = new_origin - self._origin
        self._origin = new_origin
        nx, ny = self._shape[:2]
        if force or abs(int(shift[0])) >= nx or abs(int(shift[1])) >= ny:
            self._log_odds.fill(self._log_unknown)
            self._occupied.fill(False)
            self._reinflate()
            return True
        self._log_odds = self._shifted(self._log_odds, shift, self._log_unknown)
        self._occupied = self._shifted(self._occupied, shift, False)
        # The inflation moves with the occupancy except within its width of the new
        # window's edges (obstacles that left the window no longer count) and of the old
        # window's edges (what entered may lie next to kept obstacles): those slabs are
        # re-derived (~1 ms, where dilating the whole window took ~10 ms).
        self._inflated = self._shifted(self._inflated, shift, False) | self._border
        r = self._config.inflation_voxels
        for axis, size in enumerate((nx, ny)):
            step = int(shift[axis])
            edges = [0, size] + ([size - step] if step > 0 else [-step] if step < 0 else [])
            for edge in edges:
                low, high = np.zeros(3, dtype=np.int64), np.array(self._padded_shape)
                low[axis], high[axis] = edge + self._pad - r, edge + self._pad + r
                self._redilate_region(low, high, r)
        return True

    def _shifted(self, array: np.ndarray, shift: np.ndarray, fill: object) -> np.ndarray:
        """Window contents moved by -shift voxels in x, y; what enters is ``fill``."""
        p = self._pad
        interior = array[p:-p, p:-p]
        result = np.full_like(array, fill)
        target = result[p:-p, p:-p]
        nx, ny = interior.shape[:2]
        sx, sy = int(shift[0]), int(shift[1])
        if abs(sx) < nx and abs(sy) < ny:
            source = interior[max(sx, 0) : nx + min(sx, 0), max(sy, 0) : ny + min(sy, 0)]
            target[max(-sx, 0) : nx + min(-sx, 0), max(-sy, 0) : ny + min(-sy, 0)] = source
        return result

    def _reinflate(self) -> None:
        """Inflated grid from scratch: a separable dilation by OR of shifted slices."""
        self._inflated = _dilate(self._occupied, self._config.inflation_voxels) | self._border

    # -- fusion --------------------------------------------------------------------------

    def _rays_for(self, camera: CameraIntrinsics, stride: int) -> _PixelRays:
        key = (camera, stride)
        if key not in self._rays:
            self._rays[key] = _pixel_rays(camera, stride)
        return self._rays[key]

    def insert_depth(
        self, depth: np.ndarray, X_WC: np.ndarray, camera: CameraIntrinsics
    ) -> FusionStats:
        """Fuse one depth image taken from camera pose ``X_WC``.

        Args:
            depth: (height, width) float depth along C's z (m), 0 where nothing returned.
            X_WC: (4, 4) pose of the camera frame C in W (C: x right, y down, z forward).
            camera: the image's intrinsics.
        """
        depth = np.asarray(depth)
        if depth.shape != (camera.height, camera.width):
            raise ValueError(
                f"depth must have shape ({camera.height}, {camera.width}), got {depth.shape}"
            )
        X_WC = np.asarray(X_WC, dtype=np.float64)
        if X_WC.shape != (4, 4) or not np.all(np.isfinite(X_WC)):
            raise ValueError(f"X_WC must be a finite (4, 4) pose, got shape {X_WC.shape}")
        R, p_WC = X_WC[:3, :3], X_WC[:3, 3]
        hits = self._hit_voxels(depth, R, p_WC, camera)
        missed, free_rays, merged_rays = self._missed_voxels(depth, R, p_WC, camera)
        return self._update(hits, missed, free_rays, merged_rays)

    def _hit_voxels(
        self, depth: np.ndarray, R: np.ndarray, p_WC: np.ndarray, camera: CameraIntrinsics
    ) -> np.ndarray:
        """Flat indices (with repeats) of the voxels holding this frame's points."""
        config = self._config
        rays = self._rays_for(camera, config.stride)
        d = depth[rays.rows, rays.columns].ravel().astype(np.float64)
        valid = (d >= config.min_depth) & (d <= config.max_depth)
        valid &= d * rays.length_per_depth <= config.max_ray_length
        d = d[valid]
        sx, sy = rays.slope_x[valid] * d, rays.slope_y[valid] * d
        return self._flat_in_window(
            R[0, 0] * sx + R[0, 1] * sy + R[0, 2] * d + p_WC[0],
            R[1, 0] * sx + R[1, 1] * sy + R[1, 2] * d + p_WC[1],
            R[2, 0] * sx + R[2, 1] * sy + R[2, 2] * d + p_WC[2],
        )

    def _flat_in_window(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Flat padded indices of the W points (x, y, z) inside the window."""
        res, p, (nx, ny, nz) = self._res, self._pad, self._shape
        i = np.floor(x / res).astype(np.int64) - self._origin[0]
        j = np.floor(y / res).astype(np.int64) - self._origin[1]
        k = np.floor((z - self._config.z_min) / res).astype(np.int64)
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (k >= 0) & (k < nz)
        s = self._strides
        return (i[inside] + p) * s[0] + (j[inside] + p) * s[1] + (k[inside] + p)

    def _missed_voxels(
        self, depth: np.ndarray, R: np.ndarray, p_WC: np.ndarray, camera: CameraIntrinsics
    ) -> tuple[np.ndarray, int, int]:
        """Flat indices of voxels crossed by this frame's rays and hit before (repeats),
        the number of rays and the number left after merging."""
        config = self._config
        res = self._res
        rays = self._rays_for(camera, config.free_stride)
        d = depth[rays.rows, rays.columns].ravel().astype(np.float64)
        keep = (d == 0.0) | (d >= config.min_depth)
        d, per_depth = d[keep], rays.length_per_depth[keep]
        # Unit ray directions in W.
        ux, uy = rays.slope_x[keep] / per_depth, rays.slope_y[keep] / per_depth
        uz = 1.0 / per_depth
        wx = R[0, 0] * ux + R[0, 1] * uy + R[0, 2] * uz
        wy = R[1, 0] * ux + R[1, 1] * uy + R[1, 2] * uz
        wz = R[2, 0] * ux + R[2, 1] * uy + R[2, 2] * uz
        length = d * per_depth
        far = (d == 0.0) | (d > config.max_depth) | (length > config.max_ray_length)
        length = np.where(far, config.max_ray_length, length)
        # Stop rays at the window's faces (slab method; the camera is inside).
        lower, upper = self.origin, self.origin + np.array(self._shape) * res
        for w, origin, low, high in zip((wx, wy, wz), p_WC, lower, upper, strict=True):
            with np.errstate(divide="ignore"):
                exit_distance = np.where(w > 0.0, (high - origin) / w, (low - origin) / w)
            length = np.minimum(length, np.where(w == 0.0, np.inf, exit_distance) - 1e-9)
        length = np.maximum(length, 0.0)
        # Merge rays that end in the same voxel: they cross nearly the same voxels.
        end_voxels = [
            np.floor((origin + w * length - low) / res).astype(np.int64)
            for w, origin, low in zip((wx, wy, wz), p_WC, lower, strict=True)
        ]
        nx, ny, nz = self._shape
        i, j, k = (np.clip(e, -1, n) + 1 for e, n in zip(end_voxels, (nx, ny, nz), strict=True))
        # np.unique(..., return_index=True), by a stable sort (see _unique).
        keys = (i * (ny + 2) + j) * (nz + 2) + k
        order = np.argsort(keys, kind="stable")
        first = order[_first_of_runs(keys[order])]
        wx, wy, wz, length = wx[first], wy[first], wz[first], length[first]
        # Samples every resolution from the camera, short of the ray's end voxel, in
        # padded voxel units (all inside the window after the clipping above, so > 0 and
        # truncation is floor). float32 and rays bucketed by length: this is the fusion's
        # cost (the window's coordinates stay far inside float32's exact range).
        steps_per_ray = length / res - 0.5
        order = np.argsort(steps_per_ray)
        directions = np.stack([wx, wy, wz]).astype(np.float32)
        start = ((p_WC - lower) / res + self._pad).astype(np.float32)
        strides = self._strides.astype(np.int32)
        pieces = []
        for bucket in np.array_split(order, _FREE_SPACE_BUCKETS):
            if bucket.size == 0:
                continue
            steps = np.arange(int(np.ceil(steps_per_ray[bucket[-1]])) + 1, dtype=np.float32)
            steps += np.float32(0.5)
            inside = steps < steps_per_ray[bucket][:, None]
            flat = np.zeros(inside.shape, dtype=np.int32)
            for axis in range(3):
                coordinate = np.multiply.outer(directions[axis, bucket], steps)
                coordinate += start[axis]
                flat += coordinate.astype(np.int32) * strides[axis]
            pieces.append(flat[inside])
        candidates = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.int32)
        # Only voxels above the clamp floor change with a miss.
        missed = candidates[self._log_odds.ravel()[candidates] > self._log_min]
        return missed, int(keep.sum()), int(length.size)

    def _update(
        self, hits: np.ndarray, missed: np.ndarray, free_rays: int, merged_rays: int
    ) -> FusionStats:
        # Index arrays hold repeats: a gather-then-scatter applies one update per voxel.
        log_odds = self._log_odds.ravel()
        occupied = self._occupied.ravel()
        hit_now = self._hit_now.ravel()
        hit_now[hits] = True
        # A hit this frame wins over misses (Ego-Planner: hits >= misses -> hit).
        missed = missed[~hit_now[missed]]
        hit_now[hits] = False
        log_odds[hits] = np.minimum(log_odds[hits] + self._log_hit, self._log_max)
        log_odds[missed] = np.maximum(log_odds[missed] + self._log_miss, self._log_min)
        touched = np.concatenate([hits, missed])
        now = log_odds[touched] > self._log_occupied
        before = occupied[touched]
        occupied[touched] = now
        became_occupied = _unique(touched[now & ~before])
        became_free = _unique(touched[before & ~now])
        self._inflate_incrementally(became_occupied, became_free)
        return FusionStats(
            hit_points=int(hits.size),
            free_rays=free_rays,
            merged_rays=merged_rays,
            missed_samples=int(missed.size),
            became_occupied=int(became_occupied.size),
            became_free=int(became_free.size),
        )

    def _inflate_incrementally(self, became_occupied: np.ndarray, became_free: np.ndarray) -> None:
        """Keep the inflated grid exact after the given voxels (flat indices) flipped.

        A voxel turned occupied sets its cube (voxel by voxel, or by a dilation of the
        flipped voxels' bounding box when there are many); around freed voxels the
        inflation is re-derived from the occupancy over their bounding box (measured on
        one core: 0.4 ms for 5 freed voxels spread over 5 m, where checking each
        neighbour's own cube took 2 ms, and 20 times that for 60).
        """
        r = self._config.inflation_voxels
        if became_free.size:
            self._redilate_box(became_free, r)
        if became_occupied.size:
            if became_occupied.size * self._neighbour_offsets.size < _SCATTER_LIMIT:
                inflated = self._inflated.ravel()
                inflated[(became_occupied[:, None] + self._neighbour_offsets).ravel()] = True
            else:
                self._redilate_box(became_occupied, r)

    def _redilate_box(self, flat: np.ndarray, r: int) -> None:
        """Re-derive the inflated grid over the bounding box of voxels ``flat`` widened by
        r, from the occupancy widened by 2 r (clipped to the arrays)."""
        index = np.stack(np.unravel_index(flat, self._padded_shape))
        self._redilate_region(index.min(axis=1) - r, index.max(axis=1) + r + 1, r)

    def _redilate_region(self, low: np.ndarray, high: np.ndarray, r: int) -> None:
        """Re-derive the inflated grid over the box [low, high) of padded indices (clipped
        to the arrays) from the occupancy widened by r."""
        shape = np.array(self._padded_shape)
        inner_low = np.clip(low, 0, shape)
        inner_high = np.clip(high, 0, shape)
        if np.any(inner_high <= inner_low):
            return
        outer_low = np.maximum(inner_low - r, 0)
        outer_high = np.minimum(inner_high + r, shape)
        outer = tuple(slice(a, b) for a, b in zip(outer_low, outer_high, strict=True))
        inner = tuple(slice(a, b) for a, b in zip(inner_low, inner_high, strict=True))
        within = tuple(
            slice(a - o, b - o) for a, b, o in zip(inner_low, inner_high, outer_low, strict=True)
        )
        dilated = _dilate(self._occupied[outer], r)[within]
        self._inflated[inner] = dilated | self._border[inner]

    def mark_occupied(self, points: ArrayLike) -> None:
        """Set the voxels holding ``points`` (N, 3) in W to the clamp ceiling (synthetic
        maps and tests); points outside the window are ignored."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        flat = self._flat_in_window(points[:, 0], points[:, 1], points[:, 2])
        log_odds, occupied = self._log_odds.ravel(), self._occupied.ravel()
        log_odds[flat] = self._log_max
        fresh = _unique(flat[~occupied[flat]])
        occupied[flat] = True
        self._inflate_incrementally(fresh, np.zeros(0, dtype=np.int64))
