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

# Ray-obstacle pairs evaluated at once; bounds the temporaries to a few tens of MB.
_MAX_ELEMENTS_PER_CHUNK = 1 << 20
# Widening (rad) of each obstacle's angular window, so that a beam exactly on the window
# edge is still tested; a beam outside the true silhouette fails the exact test anyway.
_WINDOW_MARGIN = 1e-9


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
    ``AbstractValue`` port. The arrays are read-only: the set is a value, not a buffer.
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
        - A sensor origin strictly inside an obstacle returns ``range_min`` on every beam
          of that scan: the sensor is occluded, as it would be by a body touching it.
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
    """Validated core of :func:`cast_rays`: (N, M) ranges and an (N,) inside flag.

    Shapes: p_WS (N, 2), yaw_WS (N,), centers and semi_axes (1 or N, K, 2), rotations
    (1 or N, K), valid (N, K). Misses read range_max; hits may exceed it.

    Each (scan, obstacle) pair is tested only against the beams inside the angular window
    of the obstacle's bounding circle, seen from the sensor: a BARN cylinder 2 m away spans
    ~6 of 720 beams, so the work is a small fraction of scans x obstacles x beams.
    """
    num_scans, num_obstacles = valid.shape
    num_beams = beam_angles.shape[0]
    ranges = np.full(num_scans * num_beams, range_max)
    sensor_inside = np.zeros(num_scans, dtype=bool)

    scan_of_pair, slot_of_pair = np.nonzero(valid)
    per_scan_obstacles = centers.shape[0] > 1
    obstacle_row = (
        scan_of_pair * num_obstacles + slot_of_pair if per_scan_obstacles else slot_of_pair
    )
    semi_axes = semi_axes.reshape(-1, 2)[obstacle_row]
    # Sensor origin S relative to the ellipse centre C, in W.
    p_CS_W = p_WS[scan_of_pair] - centers.reshape(-1, 2)[obstacle_row]
    distance = np.hypot(p_CS_W[:, 0], p_CS_W[:, 1])
    bounding_radius = semi_axes.max(axis=1)
    in_range = distance - bounding_radius < range_max
    scan_of_pair = scan_of_pair[in_range]
    obstacle_row = obstacle_row[in_range]
    semi_axes = semi_axes[in_range]
    p_CS_W = p_CS_W[in_range]
    distance = distance[in_range]
    bounding_radius = bounding_radius[in_range]
    yaw = yaw_WS[scan_of_pair]

    # Sensor in the ellipse frame E, scaled so that the ellipse is the unit circle.
    rotation = rotations.reshape(-1)[obstacle_row]
    cos_rot, sin_rot = np.cos(rotation), np.sin(rotation)
    p_CS_E = np.stack(
        [
            cos_rot * p_CS_W[:, 0] + sin_rot * p_CS_W[:, 1],
            -sin_rot * p_CS_W[:, 0] + cos_rot * p_CS_W[:, 1],
        ],
        axis=1,
    )
    inverse_axes_squared = 1.0 / semi_axes**2
    # |q + t e|^2 = 1 in scaled coordinates is A t^2 + 2 Bh t + C = 0 with, for the beam
    # direction e (a unit vector in S), A = e' Q_S e and Bh = g_S . e, where Q_S is the
    # ellipse's quadratic form and g_S = Q_S p_CS, both expressed in S.
    constant_term = np.sum(p_CS_E**2 * inverse_axes_squared, axis=1) - 1.0
    sensor_inside[scan_of_pair[constant_term < 0.0]] = True
    outside = constant_term >= 0.0
    g_E = p_CS_E * inverse_axes_squared
    psi = rotation - yaw  # ellipse x axis in S
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    g_S = np.stack(
        [cos_psi * g_E[:, 0] - sin_psi * g_E[:, 1], sin_psi * g_E[:, 0] + cos_psi * g_E[:, 1]],
        axis=1,
    )
    q_xx = cos_psi**2 * inverse_axes_squared[:, 0] + sin_psi**2 * inverse_axes_squared[:, 1]
    q_yy = sin_psi**2 * inverse_axes_squared[:, 0] + cos_psi**2 * inverse_axes_squared[:, 1]
    q_xy = cos_psi * sin_psi * (inverse_axes_squared[:, 0] - inverse_axes_squared[:, 1])

    # Angular window [lo, lo + 2 half] of the bounding circle, in the beam angles' turn.
    # A sensor inside the bounding circle (but outside the ellipse) tests every beam.
    first_angle = beam_angles[0]
    full_window = distance <= bounding_radius
    half_width = np.arcsin(np.minimum(bounding_radius / np.maximum(distance, 1e-300), 1.0))
    bearing = np.arctan2(-p_CS_W[:, 1], -p_CS_W[:, 0]) - yaw
    lo = first_angle + np.mod(bearing - half_width - _WINDOW_MARGIN - first_angle, 2.0 * np.pi)
    hi = lo + 2.0 * (half_width + _WINDOW_MARGIN)
    window_start = np.where(full_window, 0, np.searchsorted(beam_angles, lo, side="left"))
    window_end = np.where(full_window, num_beams, np.searchsorted(beam_angles, hi, side="right"))
    # The part of the window past one turn wraps to the first beams.
    wrapped_end = np.where(
        full_window, 0, np.searchsorted(beam_angles, hi - 2.0 * np.pi, side="right")
    )

    num_pairs = scan_of_pair.shape[0]
    pair_ids = np.arange(num_pairs)
    entry_pair = np.concatenate([pair_ids, pair_ids])
    entry_start = np.concatenate([window_start, np.zeros(num_pairs, dtype=np.intp)])
    entry_count = np.concatenate([window_end - window_start, wrapped_end])
    keep = (entry_count > 0) & np.concatenate([outside, outside])
    entry_pair, entry_start, entry_count = entry_pair[keep], entry_start[keep], entry_count[keep]

    cos_beam, sin_beam = np.cos(beam_angles), np.sin(beam_angles)
    cumulative = np.cumsum(entry_count)
    total = int(cumulative[-1]) if cumulative.size else 0
    chunk_bounds = np.searchsorted(
        cumulative, np.arange(_MAX_ELEMENTS_PER_CHUNK, total, _MAX_ELEMENTS_PER_CHUNK)
    )
    for entries in np.split(np.arange(entry_pair.shape[0]), chunk_bounds):
        counts = entry_count[entries]
        pair = entry_pair[entries]
        num_elements = int(counts.sum())
        element_pair = np.repeat(pair, counts)
        offsets = np.cumsum(counts) - counts
        beam = np.repeat(entry_start[entries] - offsets, counts) + np.arange(num_elements)
        c, s = cos_beam[beam], sin_beam[beam]
        a = (
            q_xx[element_pair] * c * c
            + 2.0 * q_xy[element_pair] * c * s
            + q_yy[element_pair] * s * s
        )
        b = g_S[element_pair, 0] * c + g_S[element_pair, 1] * s
        cc = constant_term[element_pair]
        discriminant = b * b - a * cc
        hit = (b < 0.0) & (discriminant >= 0.0)
        # Smaller root C / (-Bh + sqrt(Bh^2 - A C)): no cancellation near the surface.
        t = cc[hit] / (np.sqrt(discriminant[hit]) - b[hit])
        np.minimum.at(ranges, scan_of_pair[element_pair[hit]] * num_beams + beam[hit], t)
    return ranges.reshape(num_scans, num_beams), sensor_inside
