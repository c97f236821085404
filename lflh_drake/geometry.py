"""Planar geometry: elliptical obstacle sets, an analytic 2D LiDAR ray caster, distances.

One implementation serves the Drake LiDAR system (one scan per step against a BARN world
of ~300 discs) and the training-set renderer (batches of scans, each against its own
small set of hallucinated ellipses), so it is vectorised over scans, obstacles and beams.

Frames: W is the world, B the robot body, S the LiDAR (x forward, y left). A pose
``X_WB`` is passed as ``(x, y, yaw)``. Angles are in rad, lengths in m.

Every obstacle is an ellipse: a disc is an ellipse with equal semi-axes. Ray casting is
exact (ray-ellipse quadratic); the signed distance is exact for discs and an
approximation for other ellipses (see :func:`signed_distance_to_obstacles`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from lflh_drake.robots import LidarConfig

# (beam, obstacle) elements evaluated at once: about ten float64 temporaries of this
# length, ~80 MB, however large the batch.
_MAX_ELEMENTS_PER_CHUNK = 1 << 20
# Widening (rad) of each obstacle's angular window, so that a beam exactly on the window
# edge is still tested; a beam outside the true silhouette fails the exact test anyway.
_WINDOW_MARGIN = 1e-7


def _readonly_float_array(value: object) -> np.ndarray:
    array = np.array(value, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Obstacles2D:
    """A set of K planar elliptical obstacles in the world frame W.

    Attributes:
        centers: (K, 2) ellipse centres p_WC (m).
        semi_axes: (K, 2) semi-axes (a, b) along the ellipse's own x and y axes (m), > 0.
        rotations: (K,) angle of the ellipse's x axis from W's x axis (rad).

    Only plain arrays are held, so a set pickles and travels through a Drake
    ``AbstractValue`` port. The arrays are read-only copies: the set is a value.
    """

    centers: np.ndarray
    semi_axes: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        centers = _readonly_float_array(self.centers)
        semi_axes = _readonly_float_array(self.semi_axes)
        rotations = _readonly_float_array(self.rotations)
        if centers.ndim != 2 or centers.shape[1] != 2:
            raise ValueError(f"Obstacles2D.centers must have shape (K, 2), got {centers.shape}")
        num_obstacles = centers.shape[0]
        if semi_axes.shape != (num_obstacles, 2):
            raise ValueError(
                f"Obstacles2D.semi_axes must have shape ({num_obstacles}, 2) like centers, "
                f"got {semi_axes.shape}"
            )
        if rotations.shape != (num_obstacles,):
            raise ValueError(
                f"Obstacles2D.rotations must have shape ({num_obstacles},), got {rotations.shape}"
            )
        for name, array in (
            ("centers", centers),
            ("semi_axes", semi_axes),
            ("rotations", rotations),
        ):
            if not np.all(np.isfinite(array)):
                raise ValueError(f"Obstacles2D.{name} must be finite")
        if np.any(semi_axes <= 0.0):
            raise ValueError("Obstacles2D.semi_axes must be > 0")
        # Frozen dataclass: write the validated arrays past the frozen __setattr__.
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "semi_axes", semi_axes)
        object.__setattr__(self, "rotations", rotations)

    @classmethod
    def discs(cls, centers: np.ndarray, radii: float | np.ndarray) -> Obstacles2D:
        """Discs of centres (K, 2) and radii, a scalar or (K,) (m)."""
        centers = np.asarray(centers, dtype=np.float64)
        if centers.ndim != 2 or centers.shape[1] != 2:
            raise ValueError(f"centers must have shape (K, 2), got {centers.shape}")
        radii = np.asarray(radii, dtype=np.float64)
        if radii.ndim > 1 or (radii.ndim == 1 and radii.shape[0] != centers.shape[0]):
            raise ValueError(
                f"radii must be a scalar or have shape ({centers.shape[0]},), got {radii.shape}"
            )
        radii = np.broadcast_to(radii, (centers.shape[0],))
        return cls(centers, np.stack([radii, radii], axis=1), np.zeros(centers.shape[0]))

    @classmethod
    def ellipses(
        cls,
        centers: np.ndarray,
        semi_axes: np.ndarray,
        rotations: np.ndarray | None = None,
    ) -> Obstacles2D:
        """Ellipses of centres (K, 2), semi-axes (K, 2) and rotations (K,) (default 0)."""
        centers = np.asarray(centers, dtype=np.float64)
        if rotations is None:
            rotations = np.zeros(centers.shape[:1])
        return cls(centers, semi_axes, rotations)

    @classmethod
    def empty(cls) -> Obstacles2D:
        """A set with no obstacles: every beam returns range_max."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    @classmethod
    def concatenate(cls, obstacle_sets: Iterable[Obstacles2D]) -> Obstacles2D:
        """The union of several sets, in order."""
        obstacle_sets = list(obstacle_sets)
        if not all(isinstance(s, Obstacles2D) for s in obstacle_sets):
            raise ValueError("obstacle_sets must all be Obstacles2D")
        if not obstacle_sets:
            return cls.empty()
        return cls(
            np.concatenate([s.centers for s in obstacle_sets]),
            np.concatenate([s.semi_axes for s in obstacle_sets]),
            np.concatenate([s.rotations for s in obstacle_sets]),
        )

    def __len__(self) -> int:
        return self.centers.shape[0]

    def __reduce__(self) -> tuple[type, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        # Unpickling and copy.deepcopy (Drake's Value[object] clone) go through the
        # constructor, so copies are validated and read-only too.
        return (Obstacles2D, (self.centers, self.semi_axes, self.rotations))


def sensor_pose(X_WB: np.ndarray, p_BS: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position p_WS and yaw of a sensor S mounted at p_BS on a planar body B.

    Args:
        X_WB: body pose(s) (x, y, yaw), shape (3,) or (N, 3).
        p_BS: sensor origin in B (m), shape (2,). S is not rotated relative to B.

    Returns:
        p_WS of shape (2,) or (N, 2) and yaw_WS of shape () or (N,).
    """
    X_WB = np.asarray(X_WB, dtype=np.float64)
    if X_WB.shape[-1:] != (3,) or X_WB.ndim > 2:
        raise ValueError(f"X_WB must have shape (3,) or (N, 3), got {X_WB.shape}")
    p_BS = np.asarray(p_BS, dtype=np.float64)
    if p_BS.shape != (2,):
        raise ValueError(f"p_BS must have shape (2,), got {p_BS.shape}")
    yaw = X_WB[..., 2]
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    p_WS = X_WB[..., :2] + np.stack(
        [cos_yaw * p_BS[0] - sin_yaw * p_BS[1], sin_yaw * p_BS[0] + cos_yaw * p_BS[1]], axis=-1
    )
    return p_WS, yaw


def _validate_beam_angles(beam_angles: np.ndarray) -> np.ndarray:
    beam_angles = np.asarray(beam_angles, dtype=np.float64)
    if beam_angles.ndim != 1 or beam_angles.shape[0] < 1:
        raise ValueError(f"beam_angles must have shape (M,) with M >= 1, got {beam_angles.shape}")
    if not np.all(np.isfinite(beam_angles)):
        raise ValueError("beam_angles must be finite")
    # The angular-window search needs sorted beams covering at most one turn.
    if np.any(np.diff(beam_angles) <= 0.0):
        raise ValueError("beam_angles must be strictly increasing")
    if beam_angles[-1] - beam_angles[0] > 2.0 * np.pi + 1e-9:
        raise ValueError("beam_angles must span at most 2 pi")
    return beam_angles


def cast_rays(
    p_WS: np.ndarray,
    yaw_WS: float | np.ndarray,
    beam_angles: np.ndarray,
    centers: np.ndarray,
    semi_axes: np.ndarray,
    rotations: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    *,
    range_min: float,
    range_max: float,
) -> np.ndarray:
    """Ranges along planar LiDAR beams to the nearest elliptical obstacle.

    Beam ``j`` of scan ``b`` leaves the sensor origin ``p_WS[b]`` in the world direction
    ``yaw_WS[b] + beam_angles[j]``. Its range is the distance to the first crossing of an
    ellipse boundary, found exactly: in each ellipse's frame, scaled to the unit circle, the
    ray gives a quadratic in the (world) distance, whose smaller root is the hit.

    Obstacles are either shared by all scans, with shapes (K, 2), (K, 2), (K,), or given
    per scan, with shapes (B, K, 2), (B, K, 2), (B, K). ``mask`` ((K,) or (B, K), bool)
    marks the valid slots, so that per-scan sets of different sizes share one array;
    masked-out slots may hold any values (zeros included).

    Conventions:
        - A beam that hits nothing within ``range_max`` returns ``range_max``.
        - A sensor origin inside an obstacle, or on its boundary, returns ``range_min`` on
          every beam of that scan: the sensor is occluded, as by a body touching it.
        - All ranges are clipped to ``[range_min, range_max]``.

    Args:
        p_WS: sensor origin(s) in W (m), shape (2,) or (B, 2).
        yaw_WS: sensor heading(s) in W (rad), scalar or shape (B,).
        beam_angles: beam directions in the sensor frame (rad), shape (M,), strictly
            increasing, spanning at most 2 pi (e.g. ``LidarConfig.beam_angles``).
        centers: ellipse centres in W (m), shape (K, 2) or (B, K, 2).
        semi_axes: ellipse semi-axes (m), same shape as ``centers``, > 0 where valid.
        rotations: ellipse x-axis angles in W (rad), shape (K,) or (B, K); default 0.
        mask: valid obstacle slots, shape (K,) or (B, K); default all valid.
        range_min: shortest reportable range (m), >= 0.
        range_max: longest reportable range (m), > range_min.

    Returns:
        Ranges (m), shape (M,) if nothing is batched, else (B, M).
    """
    if not 0.0 <= range_min < range_max or not np.isfinite(range_max):
        raise ValueError(
            f"need 0 <= range_min < range_max < inf, got range_min={range_min}, "
            f"range_max={range_max}"
        )
    beam_angles = _validate_beam_angles(beam_angles)
    p_WS = np.asarray(p_WS, dtype=np.float64)
    yaw_WS = np.asarray(yaw_WS, dtype=np.float64)
    centers = np.asarray(centers, dtype=np.float64)
    semi_axes = np.asarray(semi_axes, dtype=np.float64)
    if p_WS.shape[-1:] != (2,) or p_WS.ndim > 2:
        raise ValueError(f"p_WS must have shape (2,) or (B, 2), got {p_WS.shape}")
    if yaw_WS.ndim > 1:
        raise ValueError(f"yaw_WS must be a scalar or have shape (B,), got {yaw_WS.shape}")
    if centers.shape[-1:] != (2,) or centers.ndim not in (2, 3):
        raise ValueError(f"centers must have shape (K, 2) or (B, K, 2), got {centers.shape}")
    per_scan_obstacles = centers.ndim == 3
    obstacle_shape = centers.shape[:-1]  # (K,) or (B, K)
    if semi_axes.shape != centers.shape:
        raise ValueError(
            f"semi_axes must have the shape of centers {centers.shape}, got {semi_axes.shape}"
        )
    if rotations is None:
        rotations = np.zeros(obstacle_shape)
    rotations = np.asarray(rotations, dtype=np.float64)
    if rotations.shape != obstacle_shape:
        raise ValueError(f"rotations must have shape {obstacle_shape}, got {rotations.shape}")
    num_obstacles = obstacle_shape[-1]
    if mask is not None:
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.ndim not in (1, 2) or mask.shape[-1] != num_obstacles:
            raise ValueError(
                f"mask must be bool with shape ({num_obstacles},) or (B, {num_obstacles}), "
                f"got {mask.dtype} {mask.shape}"
            )

    sizes = {
        name: array.shape[0]
        for name, array, is_batched in (
            ("p_WS", p_WS, p_WS.ndim == 2),
            ("yaw_WS", yaw_WS, yaw_WS.ndim == 1),
            ("centers", centers, per_scan_obstacles),
            ("mask", mask, mask is not None and mask.ndim == 2),
        )
        if is_batched
    }
    if len(set(sizes.values())) > 1:
        raise ValueError(f"batched arguments disagree on the batch size B: {sizes}")
    batched = bool(sizes)
    num_scans = next(iter(sizes.values())) if batched else 1

    for name, array in (("p_WS", p_WS), ("yaw_WS", yaw_WS)):
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} must be finite")
    valid = np.broadcast_to(
        np.ones(num_obstacles, dtype=bool) if mask is None else mask, (num_scans, num_obstacles)
    )
    # Obstacle arrays get a leading axis of 1 (shared) or B (per scan); a shared slot is
    # used if any scan keeps it. Unused slots are not checked: they may hold padding.
    num_obstacle_sets = num_scans if per_scan_obstacles else 1
    centers = centers.reshape(num_obstacle_sets, num_obstacles, 2)
    semi_axes = semi_axes.reshape(num_obstacle_sets, num_obstacles, 2)
    rotations = rotations.reshape(num_obstacle_sets, num_obstacles)
    used = valid if per_scan_obstacles else valid.any(axis=0, keepdims=True)
    for name, array in (("centers", centers), ("semi_axes", semi_axes), ("rotations", rotations)):
        if not np.all(np.isfinite(array[used])):
            raise ValueError(f"{name} must be finite in valid slots")
    if np.any(semi_axes[used] <= 0.0):
        raise ValueError("semi_axes must be > 0 in valid slots")

    ranges, sensor_inside = _cast_rays_windowed(
        np.broadcast_to(p_WS, (num_scans, 2)),
        np.broadcast_to(yaw_WS, (num_scans,)),
        beam_angles,
        centers,
        semi_axes,
        rotations,
        valid,
        range_max,
    )
    ranges[sensor_inside] = range_min
    np.clip(ranges, range_min, range_max, out=ranges)
    return ranges if batched else ranges[0]


def _cast_rays_windowed(
    p_WS: np.ndarray,
    yaw_WS: np.ndarray,
    beam_angles: np.ndarray,
    centers: np.ndarray,
    semi_axes: np.ndarray,
    rotations: np.ndarray,
    valid: np.ndarray,
    range_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Validated core of :func:`cast_rays`: (N, M) ranges and an (N,) sensor-inside flag.

    Shapes: p_WS (N, 2), yaw_WS (N,), centers and semi_axes (1 or N, K, 2), rotations
    (1 or N, K), valid (N, K). Misses read range_max; hits may exceed it.

    Each (scan, obstacle) pair is tested only on the beams inside the obstacle's exact
    angular silhouette seen from the sensor: a BARN cylinder 2 m away spans ~6 of 720
    beams, so the work is a small fraction of scans x obstacles x beams.
    """
    num_scans, num_obstacles = valid.shape
    num_beams = beam_angles.shape[0]
    ranges = np.full(num_scans * num_beams, range_max)

    scan_of_pair, slot_of_pair = np.nonzero(valid)
    if centers.shape[0] > 1:  # per-scan obstacles
        obstacle_row = scan_of_pair * num_obstacles + slot_of_pair
    else:
        obstacle_row = slot_of_pair
    semi_axes = semi_axes.reshape(-1, 2)[obstacle_row]
    p_CS_W = p_WS[scan_of_pair] - centers.reshape(-1, 2)[obstacle_row]  # centre C to sensor S
    # No hit can be nearer than the distance to the bounding circle.
    in_range = np.hypot(p_CS_W[:, 0], p_CS_W[:, 1]) - semi_axes.max(axis=1) < range_max
    if not in_range.all():
        scan_of_pair, obstacle_row = scan_of_pair[in_range], obstacle_row[in_range]
        semi_axes, p_CS_W = semi_axes[in_range], p_CS_W[in_range]

    # Express everything in the sensor frame S; psi is the ellipse's x axis in S.
    yaw = yaw_WS[scan_of_pair]
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    p_CS_S = np.stack(
        [
            cos_yaw * p_CS_W[:, 0] + sin_yaw * p_CS_W[:, 1],
            -sin_yaw * p_CS_W[:, 0] + cos_yaw * p_CS_W[:, 1],
        ],
        axis=1,
    )
    psi = rotations.reshape(-1)[obstacle_row] - yaw
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    inv_a2, inv_b2 = 1.0 / semi_axes[:, 0] ** 2, 1.0 / semi_axes[:, 1] ** 2
    # The ellipse is {p : (p - p_C)' Q (p - p_C) <= 1}, Q = R(psi) diag(1/a^2, 1/b^2) R(psi)'.
    q_xx = cos_psi**2 * inv_a2 + sin_psi**2 * inv_b2
    q_yy = sin_psi**2 * inv_a2 + cos_psi**2 * inv_b2
    q_xy = cos_psi * sin_psi * (inv_a2 - inv_b2)
    # Along the beam p_CS + t e (e a unit vector, t in m): A t^2 + 2 B t + C = 0 with
    # A = e'Qe, B = g.e, g = Q p_CS, and C = p_CS'Q p_CS - 1 (< 0: sensor inside).
    g_x = q_xx * p_CS_S[:, 0] + q_xy * p_CS_S[:, 1]
    g_y = q_xy * p_CS_S[:, 0] + q_yy * p_CS_S[:, 1]
    c_term = g_x * p_CS_S[:, 0] + g_y * p_CS_S[:, 1] - 1.0
    # On the boundary counts as inside: a sensor touching an obstacle is occluded.
    inside = c_term <= 0.0
    sensor_inside = np.zeros(num_scans, dtype=bool)
    sensor_inside[scan_of_pair[inside]] = True
    outside = ~inside
    scan_of_pair, semi_axes = scan_of_pair[outside], semi_axes[outside]
    q_xx, q_yy, q_xy = q_xx[outside], q_yy[outside], q_xy[outside]
    g_x, g_y, c_term = g_x[outside], g_y[outside], c_term[outside]

    # Silhouette: the beams with a real root, B^2 - A C = e'(g g' - C Q)e >= 0. With
    # M = g g' - C Q written as mu + rho cos(2 (theta - axis)), det M = -C det Q < 0, so
    # this is a double cone of half-width h, tan 2h = sqrt(-det M) / -mu; keep the half
    # facing the obstacle (B < 0 there).
    m_xx = g_x**2 - c_term * q_xx
    m_yy = g_y**2 - c_term * q_yy
    m_xy = g_x * g_y - c_term * q_xy
    axis = 0.5 * np.arctan2(2.0 * m_xy, m_xx - m_yy)
    axis = np.where(g_x * np.cos(axis) + g_y * np.sin(axis) < 0.0, axis, axis + np.pi)
    half_width = 0.5 * np.arctan2(
        np.sqrt(c_term) / (semi_axes[:, 0] * semi_axes[:, 1]), -0.5 * (m_xx + m_yy)
    )
    half_width += _WINDOW_MARGIN
    # The window [lo, lo + 2h] is placed in the turn starting at the first beam; the part
    # past that turn wraps to the first beams.
    first_angle = beam_angles[0]
    lo = first_angle + np.mod(axis - half_width - first_angle, 2.0 * np.pi)
    hi = lo + 2.0 * half_width
    window_start = np.searchsorted(beam_angles, lo, side="left")
    window_end = np.searchsorted(beam_angles, hi, side="right")
    wrapped_end = np.searchsorted(beam_angles, hi - 2.0 * np.pi, side="right")

    # One entry per contiguous run of beams: (pair, first beam, number of beams).
    pair_ids = np.arange(scan_of_pair.shape[0])
    entry_pair = np.concatenate([pair_ids, pair_ids])
    entry_start = np.concatenate([window_start, np.zeros_like(wrapped_end)])
    entry_count = np.concatenate([window_end - window_start, wrapped_end])
    nonempty = entry_count > 0
    entry_pair, entry_start, entry_count = (
        entry_pair[nonempty],
        entry_start[nonempty],
        entry_count[nonempty],
    )

    # A(theta) = q_mean + q_half_diff cos 2theta + q_xy sin 2theta.
    q_mean, q_half_diff = 0.5 * (q_xx + q_yy), 0.5 * (q_xx - q_yy)
    cos_beam, sin_beam = np.cos(beam_angles), np.sin(beam_angles)
    cos_2beam, sin_2beam = np.cos(2.0 * beam_angles), np.sin(2.0 * beam_angles)
    scan_offset = scan_of_pair * num_beams
    cumulative = np.cumsum(entry_count)
    total = int(cumulative[-1]) if cumulative.size else 0
    chunk_bounds = np.searchsorted(
        cumulative, np.arange(_MAX_ELEMENTS_PER_CHUNK, total, _MAX_ELEMENTS_PER_CHUNK)
    )
    for pair, start, count in zip(
        np.split(entry_pair, chunk_bounds),
        np.split(entry_start, chunk_bounds),
        np.split(entry_count, chunk_bounds),
        strict=True,
    ):
        # Expand the runs into (pair, beam) elements; np.repeat beats fancy indexing here.
        num_elements = int(count.sum())
        beam = np.repeat(start - (np.cumsum(count) - count), count) + np.arange(num_elements)
        a = (
            np.repeat(q_mean[pair], count)
            + np.repeat(q_half_diff[pair], count) * cos_2beam[beam]
            + np.repeat(q_xy[pair], count) * sin_2beam[beam]
        )
        b = (
            np.repeat(g_x[pair], count) * cos_beam[beam]
            + np.repeat(g_y[pair], count) * sin_beam[beam]
        )
        c = np.repeat(c_term[pair], count)
        discriminant = b * b - a * c
        # Smaller root C / (-B + sqrt(B^2 - A C)), free of cancellation near the surface;
        # -B > 0 inside the window. Only the window's margin can miss.
        with np.errstate(invalid="ignore"):
            distance = np.where(discriminant >= 0.0, c / (np.sqrt(discriminant) - b), np.inf)
        np.minimum.at(ranges, np.repeat(scan_offset[pair], count) + beam, distance)
    return ranges.reshape(num_scans, num_beams), sensor_inside


def add_range_noise(
    ranges: np.ndarray, standard_normal: np.ndarray, lidar: LidarConfig
) -> np.ndarray:
    """Ranges plus ``lidar.noise_std`` times unit Gaussian samples, clipped to the range.

    Beams without a return (at ``range_max``) stay at ``range_max``: there is no echo
    whose range could be noisy.

    Args:
        ranges: (..., num_beams) ranges (m), e.g. from :func:`cast_rays`.
        standard_normal: samples of N(0, 1), the same shape as ``ranges``.
        lidar: the sensor, for ``noise_std``, ``range_min`` and ``range_max``.
    """
    ranges = np.asarray(ranges, dtype=np.float64)
    standard_normal = np.asarray(standard_normal, dtype=np.float64)
    if standard_normal.shape != ranges.shape:
        raise ValueError(
            f"standard_normal must have the shape of ranges {ranges.shape}, "
            f"got {standard_normal.shape}"
        )
    noisy = np.clip(ranges + lidar.noise_std * standard_normal, lidar.range_min, lidar.range_max)
    return np.where(ranges >= lidar.range_max, lidar.range_max, noisy)


def scan_from_pose(
    X_WB: np.ndarray,
    lidar: LidarConfig,
    obstacles: Obstacles2D,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The scan(s) of ``lidar`` mounted on a body at pose(s) X_WB among ``obstacles``.

    Args:
        X_WB: body pose(s) (x, y, yaw) in W (m, rad), shape (3,) or (N, 3). The sensor
            sits at ``lidar.p_BS`` in B, looking along B's x axis.
        lidar: beam geometry, range limits and noise.
        obstacles: the world's obstacles.
        rng: if given (and ``lidar.noise_std > 0``), adds Gaussian range noise drawn from
            it; otherwise the scan is exact.

    Returns:
        Ranges (m), shape (num_beams,) or (N, num_beams), beams ordered right to left.
    """
    p_WS, yaw_WS = sensor_pose(X_WB, lidar.p_BS)
    ranges = cast_rays(
        p_WS,
        yaw_WS,
        lidar.beam_angles,
        obstacles.centers,
        obstacles.semi_axes,
        obstacles.rotations,
        range_min=lidar.range_min,
        range_max=lidar.range_max,
    )
    if rng is None or lidar.noise_std == 0.0:
        return ranges
    return add_range_noise(ranges, rng.standard_normal(ranges.shape), lidar)


def signed_distance_to_obstacles(points: np.ndarray, obstacles: Obstacles2D) -> np.ndarray:
    """Signed distance (m) from each point to the nearest obstacle, negative inside.

    Exact for discs. For an ellipse it is the first-order estimate f / |grad f| of
    f(q) = |diag(1/a, 1/b) q| - 1 (q the point in the ellipse frame): exact on the
    boundary and outside along the axes and, since f is convex, never more than the true
    distance outside (a conservative clearance). Elsewhere it falls short, more so with
    distance and aspect ratio (by up to ~17% at 2:1, ~36% at 3:1, within four major
    semi-axes of the centre); inside it estimates the penetration depth.

    Args:
        points: (N, 2) points in W (m).
        obstacles: the obstacles.

    Returns:
        (N,) signed distances; +inf if there are no obstacles.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {points.shape}")
    if len(obstacles) == 0:
        return np.full(points.shape[0], np.inf)
    p_CQ_W = points[:, None, :] - obstacles.centers[None, :, :]  # (N, K, 2)
    cos_rot, sin_rot = np.cos(obstacles.rotations), np.sin(obstacles.rotations)
    p_CQ_E = np.stack(
        [
            cos_rot * p_CQ_W[..., 0] + sin_rot * p_CQ_W[..., 1],
            -sin_rot * p_CQ_W[..., 0] + cos_rot * p_CQ_W[..., 1],
        ],
        axis=-1,
    )
    scaled_norm = np.linalg.norm(p_CQ_E / obstacles.semi_axes, axis=-1)
    gradient_norm = np.linalg.norm(p_CQ_E / obstacles.semi_axes**2, axis=-1)
    # At an ellipse's centre the gradient vanishes; the distance there is the minor axis.
    at_centre = gradient_norm == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        distance = np.where(
            at_centre,
            -obstacles.semi_axes.min(axis=1),
            scaled_norm * (scaled_norm - 1.0) / gradient_norm,
        )
    return distance.min(axis=1)
