"""Depth images of :class:`~lflh_drake.geometry3d.Obstacles3D` by analytic ray casting.

One renderer serves the quadrotor's depth camera in closed loop (one 640 x 480 frame per
camera period in a forest of hundreds of pillars and thousands of ring capsules) and the
training-set synthesis (many small frames), so it is vectorised over pixels and culls
hard:

1. obstacles whose bounding vertical cylinder (``Obstacles3D.bounding_cylinders``) lies
   beyond the range or outside the view frustum (the four side planes of the pixel
   centres, the image plane, the far plane at ``range_max``) are dropped, by each
   cylinder's support function;
2. each remaining obstacle gets, in every image row its bounding box can cover, the
   interval of columns inside four planes through the camera that enclose it (a pillar:
   two vertical planes tangent to it and two tilted ones over its top and under its
   bottom; a capsule: two along its axis and two tangent to its end spheres; an
   ellipsoid: the square pyramid around its tangent cone), and a fifth beyond which the
   ground hides it. In the camera frame a plane through the camera is a linear
   inequality in the pixel's x coordinate, so this holds for any camera orientation;
3. the (pixel, obstacle) pairs of those intervals are intersected exactly (finite
   cylinder with caps, capsule, axis-aligned ellipsoid) in float32, with coefficients
   linear in the pixel's x coordinate per interval, and reduced to the nearest hit; the
   ground plane is intersected with every pixel.

Frames: W the world (z up), C the camera (x right, y down, z along the optical axis, as
Drake's). Pixel (row i, column j) looks along d_C = ((j + 0.5 - cx) / fx, (i + 0.5 - cy)
/ fy, 1) (VTK's and ``RgbdSensor``'s convention); because d_C has unit z, the ray
parameter of a hit is its depth along the optical axis. A camera inside an obstacle sees
nothing but it (every pixel 0).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
from pydrake.math import RigidTransform

from lflh_drake.geometry3d import Obstacles3D, sphere_clearance
from lflh_drake.robots import DepthCameraConfig

# Pairs intersected at once: some thirty float32 temporaries of this length stay in cache.
_MAX_PAIRS_PER_CHUNK = 1 << 15
# Widening (in the pixel's normalised x coordinate) of each per-row interval, so that a
# pixel exactly on a bounding plane is still tested; the exact test rejects the extras.
_SPAN_MARGIN = 1e-9
# Added to the parameter of a rejected hit: any such value is beyond range_max.
_MISS = np.float32(1e30)


def camera_pose(X_WB: RigidTransform, camera: DepthCameraConfig) -> RigidTransform:
    """X_WC = X_WB X_BC, the camera pose in W from the body pose."""
    return X_WB @ camera.X_BC


@lru_cache(maxsize=16)
def _pixel_grid(camera: DepthCameraConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised pixel coordinates u (W,), v (H,) and the rays d_C (3, H * W)."""
    u = (np.arange(camera.width) + 0.5 - camera.cx) / camera.fx
    v = (np.arange(camera.height) + 0.5 - camera.cy) / camera.fy
    rays = np.empty((3, camera.height, camera.width))
    rays[0], rays[1], rays[2] = u[None, :], v[:, None], 1.0
    for array in (u, v, rays):
        array.setflags(write=False)
    return u, v, rays.reshape(3, -1)


def pixel_rays(camera: DepthCameraConfig) -> np.ndarray:
    """(H, W, 3) ray of every pixel in C, scaled to unit z (so a hit's parameter is its
    depth)."""
    return _pixel_grid(camera)[2].reshape(3, camera.height, camera.width).transpose(1, 2, 0)


def _rotation_and_origin(X_WC: RigidTransform | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(X_WC, RigidTransform):
        return X_WC.rotation().matrix(), X_WC.translation()
    X_WC = np.asarray(X_WC, dtype=float)
    if X_WC.shape != (4, 4):
        raise ValueError(f"X_WC must be a RigidTransform or a (4, 4) matrix, got {X_WC.shape}")
    return X_WC[:3, :3], X_WC[:3, 3]


def render_depth(
    X_WC: RigidTransform | np.ndarray, camera: DepthCameraConfig, obstacles: Obstacles3D
) -> np.ndarray:
    """The depth image (H, W) float32 (m) of ``obstacles`` seen from the camera pose X_WC.

    Each pixel holds the depth along the optical axis of the nearest surface on its ray,
    where that lies in [camera.range_min, camera.range_max], and 0 elsewhere (nothing
    there, too far, too near, or the camera inside an obstacle or below the ground).
    Computed in float32: depths are exact to ~1e-5 m, and a pixel whose ray passes within
    a few micrometres of a silhouette may fall on either side of it.
    """
    R_WC, p_WC = _rotation_and_origin(X_WC)
    depth = _nearest_hits(R_WC, p_WC, camera, obstacles)
    depth[~((depth >= camera.range_min) & (depth <= camera.range_max))] = 0.0
    return depth.reshape(camera.height, camera.width)


def _nearest_hits(
    R_WC: np.ndarray, p_WC: np.ndarray, camera: DepthCameraConfig, obstacles: Obstacles3D
) -> np.ndarray:
    """float32 depth of the nearest hit of every pixel (H * W,), >= _MISS or NaN where
    none; all 0 if the camera is inside an obstacle."""
    u, v, _ = _pixel_grid(camera)
    size = camera.height * camera.width
    # Ray of row i, column j in W: rows[i] + u[j] * R_WC[:, 0] (unit depth).
    rows = v[:, None] * R_WC[:, 1] + R_WC[:, 2]
    if obstacles.ground_z is None:
        depth = np.full(size, np.inf, dtype=np.float32)
    else:
        height = obstacles.ground_z - p_WC[2]
        if height >= 0.0:
            return np.zeros(size, dtype=np.float32)
        dz = rows[:, 2:3] + u[None, :] * R_WC[2, 0]
        # Rays that do not point down get a huge positive parameter (inf in float32).
        depth = (height / np.minimum(dz, -1e-30)).astype(np.float32).ravel()

    bounds = obstacles.bounding_cylinders
    reach = camera.range_max * _max_ray_length(camera) + bounds[:, 2]
    candidates = np.flatnonzero(
        (bounds[:, 0] - p_WC[0]) ** 2 + (bounds[:, 1] - p_WC[1]) ** 2 <= reach * reach
    )
    visible = candidates[_in_frustum(bounds[candidates], R_WC, p_WC, u, v, camera.range_max)]
    if len(visible) == 0:
        return depth
    near = visible[_contains(bounds[visible], p_WC)]
    if len(near) and sphere_clearance(p_WC[None], _subset(obstacles, near)).min() < 0.0:
        return np.zeros(size, dtype=np.float32)

    # Planes, row ranges and column spans of every kind at once (they differ only in
    # their planes), then each kind's pixels with its own kernel.
    kinds, all_normals, all_bounds = [], [], []
    kind_start = 0
    for table, planes, coefficients, kernel in _kinds(obstacles):
        lo, hi = np.searchsorted(visible, [kind_start, kind_start + len(table)])
        rows_of_kind = table[visible[lo:hi] - kind_start]
        kind_start += len(table)
        if len(rows_of_kind) == 0:
            continue
        kinds.append((rows_of_kind, coefficients, kernel))
        all_normals.append(planes(rows_of_kind, p_WC))
        all_bounds.append(bounds[visible[lo:hi]])
    if not kinds:
        return depth
    normals = np.concatenate(all_normals)
    bounds_visible = np.concatenate(all_bounds)
    if obstacles.ground_z is not None:
        normals = np.concatenate(
            [normals, _ground_occlusion(bounds_visible, R_WC, p_WC, height)], axis=1
        )
    first_row, last_row = _row_ranges(bounds_visible, R_WC, p_WC, camera)
    obstacle, row, first, lengths = _column_spans(normals, first_row, last_row, R_WC, u, v, camera)
    # Spans come ordered by obstacle, so each kind's are one run of them.
    ends = np.cumsum([len(rows_of_kind) for rows_of_kind, _, _ in kinds])
    cuts = np.searchsorted(obstacle, ends)
    start_obstacle, start_span = 0, 0
    for (rows_of_kind, coefficients, kernel), end_obstacle, cut in zip(
        kinds, ends, cuts, strict=True
    ):
        spans = slice(start_span, cut)
        if cut > start_span:
            _reduce_spans(
                depth,
                row[spans] * camera.width + first[spans],
                u[first[spans]],
                lengths[spans],
                np.float32(1.0 / camera.fx),
                coefficients(
                    rows_of_kind,
                    rows[row[spans]],
                    R_WC[:, 0],
                    p_WC,
                    index=obstacle[spans] - start_obstacle,
                ),
                kernel,
            )
        start_obstacle, start_span = end_obstacle, cut
    return depth


def _reduce_spans(
    depth: np.ndarray,
    pixel_starts: np.ndarray,
    u_starts: np.ndarray,
    lengths: np.ndarray,
    u_step: np.float32,
    span_values: tuple,
    kernel: Callable[..., np.ndarray],
) -> None:
    """depth = fmin(depth, hits) over the pixels of spans (runs of ``lengths`` pixels in
    a row from ``pixel_starts``), the kernel evaluated at each pixel's u with its span's
    coefficients (scalars are shared), a chunk of spans at a time, in float32."""
    shared = [np.float32(x) if np.ndim(x) == 0 else None for x in span_values]
    per_span = np.array([x for x in span_values if np.ndim(x)], dtype=np.float32)
    ends = np.cumsum(lengths)
    cuts = np.searchsorted(ends, np.arange(_MAX_PAIRS_PER_CHUNK, ends[-1], _MAX_PAIRS_PER_CHUNK))
    for chunk in np.split(np.arange(len(lengths)), cuts):
        if len(chunk) == 0:
            continue
        count = lengths[chunk]
        offsets = np.cumsum(count) - count
        within = np.arange(offsets[-1] + count[-1], dtype=np.int32) - np.repeat(
            offsets.astype(np.int32), count
        )
        pixels = np.repeat(pixel_starts[chunk], count) + within
        pair_u = np.repeat(u_starts[chunk].astype(np.float32), count)
        pair_u += within.astype(np.float32) * u_step
        repeated = iter(np.repeat(per_span[:, chunk], count, axis=1))
        values = [next(repeated) if x is None else x for x in shared]
        np.fmin.at(depth, pixels, kernel(pair_u, *values))


def _kinds(obstacles: Obstacles3D) -> tuple:
    """(table, planes, coefficients, kernel) of each kind, in bounding-cylinder order."""
    return (
        (obstacles.cylinders, _cylinder_planes, _cylinder_coefficients, _cylinder_kernel),
        (obstacles.capsules, _capsule_planes, _capsule_coefficients, _capsule_kernel),
        (obstacles.ellipsoids, _ellipsoid_planes, _ellipsoid_coefficients, _ellipsoid_kernel),
    )


@lru_cache(maxsize=16)
def _max_ray_length(camera: DepthCameraConfig) -> float:
    """The longest pixel ray at unit depth (a corner's)."""
    return float(np.linalg.norm(_pixel_grid(camera)[2], axis=0).max())


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products along the last axis (of length 3), broadcasting."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the last axis (of length 3), broadcasting (np.cross's axis
    handling costs ~20 us a call here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _unit(x: np.ndarray, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x / |x| and |x| along the last axis; ``fallback`` where x = 0."""
    norm = np.sqrt(_dot(x, x))
    unit = np.where(norm[..., None] > 0.0, x / np.where(norm > 0.0, norm, 1.0)[..., None], fallback)
    return unit, norm


# Each kind intersects in an orthonormal frame of its own around the camera, so that the
# discriminants are sums and products of small well-scaled numbers (what keeps float32
# exact to ~1e-5 m); a ray d = d0 + u d1 has linear components in that frame. Coefficient
# functions take obstacle rows (..., n), d0 (..., 3), d1 (3,) and the camera position p
# (..., 3), all broadcasting: the renderer passes one span per image row (u is then the
# pixel's), cast_rays_3d rays x obstacles with d1 = 0. With ``index`` the rows are each
# obstacle once (p one point) and ``index`` picks an obstacle per ray: the frames are
# built once per obstacle, not once per span. Kernels return the ray parameter of the
# first hit from outside, or a value >= _MISS or NaN where there is none.


def _components(d0: np.ndarray, d1: np.ndarray, axes: list[np.ndarray]) -> list[np.ndarray]:
    """(d0 . e, d1 . e) for each axis e: the linear components of the rays."""
    return [x for e in axes for x in (_dot(d0, e), _dot(d1, e))]


def _cylinder_coefficients(
    cylinders: np.ndarray,
    d0: np.ndarray,
    d1: np.ndarray,
    p: np.ndarray,
    index: np.ndarray | None = None,
) -> tuple:
    """Coefficients of :func:`_cylinder_kernel`: e1 points from the axis to the camera
    (horizontal), e2 = z x e1."""
    offset = np.zeros(np.broadcast_shapes(cylinders.shape[:-1] + (3,), p.shape))
    offset[..., 0] = p[..., 0] - cylinders[..., 0]
    offset[..., 1] = p[..., 1] - cylinders[..., 1]
    e1, distance = _unit(offset, np.array([1.0, 0.0, 0.0]))
    e2 = np.stack([-e1[..., 1], e1[..., 0], np.zeros(e1.shape[:-1])], axis=-1)
    low, high = cylinders[..., 3] - p[..., 2], cylinders[..., 4] - p[..., 2]
    cap = np.where(high < 0.0, high, np.where(low > 0.0, low, np.nan))
    r_sq = cylinders[..., 2] ** 2
    if index is not None:
        e1, e2, distance, r_sq, low, high, cap = (
            x[index] for x in (e1, e2, distance, r_sq, low, high, cap)
        )
    return (*_components(d0, d1, [e1, e2]), d0[..., 2], d1[2], distance, r_sq, low, high, cap)


def _cylinder_kernel(u, a0, a1, b0, b1, z0, z1, distance, r_sq, low, high, cap):  # noqa: ANN001, ANN202
    """First hit on finite vertical cylinders: the ray's horizontal components a (toward
    the camera), b and its vertical one z, the camera's horizontal ``distance`` from the
    axis, r^2, the ends ``low``, ``high`` and the ``cap`` facing the camera (NaN if none)
    relative to the camera's height."""
    a = a0 + u * a1
    b = b0 + u * b1
    z = z0 + u * z1
    horizontal_sq = a * a + b * b
    miss = distance * b
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-distance * a - np.sqrt(horizontal_sq * r_sq - miss * miss)) / horizontal_sq
        height = t * z
        side = np.maximum(t, 0.0) + _MISS * ~((t >= 0.0) & (height >= low) & (height <= high))
        t = cap / z
        along, across = distance + t * a, t * b
        on_cap = (t >= 0.0) & (along * along + across * across <= r_sq)
    return np.fmin(side, np.maximum(t, 0.0) + _MISS * ~on_cap)


def _capsule_frame(capsules: np.ndarray, p: np.ndarray) -> tuple:
    """e0 along each axis a -> b, e1 from the axis toward the camera, e2 = e0 x e1, and
    the camera at (along, across, 0) from a; the axis length."""
    start = capsules[..., 0:3]
    e0, length = _unit(capsules[..., 3:6] - start, np.array([0.0, 0.0, 1.0]))
    pa = p - start
    along = _dot(pa, e0)
    helper = np.where(np.abs(e0[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    fallback = _cross(e0, helper)
    fallback /= np.sqrt(_dot(fallback, fallback))[..., None]
    e1, across = _unit(pa - along[..., None] * e0, fallback)
    return e0, e1, _cross(e0, e1), along, across, length


def _capsule_coefficients(
    capsules: np.ndarray,
    d0: np.ndarray,
    d1: np.ndarray,
    p: np.ndarray,
    index: np.ndarray | None = None,
) -> tuple:
    """Coefficients of :func:`_capsule_kernel`, in :func:`_capsule_frame`."""
    frame = (*_capsule_frame(capsules, p), capsules[..., 6] ** 2)
    if index is not None:
        frame = tuple(x[index] for x in frame)
    e0, e1, e2, along, across, length, r_sq = frame
    return (*_components(d0, d1, [e0, e1, e2]), along, across, length, r_sq)


def _capsule_kernel(u, a0, a1, b0, b1, c0, c1, along, across, length, r_sq):  # noqa: ANN001, ANN202
    """First hit on capsules: the nearest of the side of the finite cylinder around the
    axis and the spheres at its ends. The ray's components are a (along the axis), b
    (toward the camera), c; the camera is at (along, across, 0) from the start point."""
    a = a0 + u * a1
    b = b0 + u * b1
    c = c0 + u * c1
    c_sq = c * c
    radial_sq = b * b + c_sq
    miss = across * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-across * b - np.sqrt(radial_sq * r_sq - miss * miss)) / radial_sq
        axial = along + t * a
        hits = np.maximum(t, 0.0) + _MISS * ~((t >= 0.0) & (axial >= 0.0) & (axial <= length))
        d_sq = radial_sq + a * a
        for end in (along, along - length):
            # |(camera - centre) x d|^2 in the frame, then the sphere's near root.
            cross = end * b - across * a
            miss_sq = (across * across + end * end) * c_sq + cross * cross
            t = (-(end * a + across * b) - np.sqrt(d_sq * r_sq - miss_sq)) / d_sq
            hits = np.fmin(hits, t + _MISS * (t < 0.0))
    return hits


def _ellipsoid_frame(ellipsoids: np.ndarray, p: np.ndarray) -> tuple:
    """With each axis scaled by 1 / semi-axis: e0 from the centre toward the camera, e1,
    e2 completing it, and the camera's distance from the centre."""
    inverse = 1.0 / ellipsoids[..., 3:6]
    e0, distance = _unit((p - ellipsoids[..., 0:3]) * inverse, np.array([0.0, 0.0, 1.0]))
    helper = np.where(np.abs(e0[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    e1 = _cross(e0, helper)
    e1 /= np.sqrt(_dot(e1, e1))[..., None]
    return e0, e1, _cross(e0, e1), distance


def _ellipsoid_coefficients(
    ellipsoids: np.ndarray,
    d0: np.ndarray,
    d1: np.ndarray,
    p: np.ndarray,
    index: np.ndarray | None = None,
) -> tuple:
    """Coefficients of :func:`_ellipsoid_kernel`, in :func:`_ellipsoid_frame`: the scaled
    ray d / semi-axes has components (d / semi-axes) . e = d . (e / semi-axes)."""
    inverse = 1.0 / ellipsoids[..., 3:6]
    e0, e1, e2, distance = _ellipsoid_frame(ellipsoids, p)
    frame = (*(e * inverse for e in (e0, e1, e2)), distance)
    if index is not None:
        frame = tuple(x[index] for x in frame)
    return (*_components(d0, d1, list(frame[:3])), frame[3])


def _ellipsoid_kernel(u, a0, a1, b0, b1, c0, c1, distance):  # noqa: ANN001, ANN202
    """First hit on ellipsoids: the scaled ray's components a (toward the camera), b, c
    and the scaled camera's ``distance`` from the centre."""
    a = a0 + u * a1
    perpendicular_sq = (b0 + u * b1) ** 2 + (c0 + u * c1) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled_sq = a * a + perpendicular_sq
        disc = scaled_sq - distance * distance * perpendicular_sq
        t = (-distance * a - np.sqrt(disc)) / scaled_sq
    return t + _MISS * (t < 0.0)


def _subset(obstacles: Obstacles3D, indices: np.ndarray) -> Obstacles3D:
    """The obstacles at ``indices`` into the bounding-cylinder order, without ground."""
    n, m = len(obstacles.cylinders), len(obstacles.capsules)
    return Obstacles3D(
        obstacles.cylinders[indices[indices < n]],
        obstacles.capsules[indices[(indices >= n) & (indices < n + m)] - n],
        obstacles.ellipsoids[indices[indices >= n + m] - n - m],
    )


def _contains(bounds: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Which bounding cylinders contain the point p."""
    return (np.hypot(bounds[:, 0] - p[0], bounds[:, 1] - p[1]) <= bounds[:, 2]) & (
        (bounds[:, 3] <= p[2]) & (p[2] <= bounds[:, 4])
    )


def _support(bounds: np.ndarray, p: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """max over each bounding cylinder of normal . (x - p)."""
    centre = normal[0] * (bounds[:, 0] - p[0]) + normal[1] * (bounds[:, 1] - p[1])
    vertical = np.maximum(normal[2] * (bounds[:, 3] - p[2]), normal[2] * (bounds[:, 4] - p[2]))
    return centre + bounds[:, 2] * np.hypot(normal[0], normal[1]) + vertical


def _in_frustum(
    bounds: np.ndarray,
    R_WC: np.ndarray,
    p_WC: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    range_max: float,
) -> np.ndarray:
    """Which bounding cylinders reach into the pixels' frustum up to depth range_max."""
    # Inward normals in C: u >= u[0], u <= u[-1], v >= v[0], v <= v[-1], depth >= 0.
    sides = np.array(
        [[1.0, 0.0, -u[0]], [-1.0, 0.0, u[-1]], [0.0, 1.0, -v[0]], [0.0, -1.0, v[-1]], [0, 0, 1]]
    )
    keep = np.ones(len(bounds), dtype=bool)
    for normal_C in sides:
        keep &= _support(bounds, p_WC, R_WC @ normal_C) >= 0.0
    # min depth = -max(-depth) <= range_max
    keep &= -_support(bounds, p_WC, -R_WC[:, 2]) <= range_max
    return keep


# Bounding planes: four planes through the camera per obstacle, normals n (K, 4, 3) in W
# such that every point x of the obstacle has n . (x - p) >= 0 (a zero normal bounds
# nothing). The rays between them are the only ones that can hit it.


def _cylinder_planes(cylinders: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Two vertical planes tangent to each cylinder's sides and two tilted ones through
    the horizontal line perpendicular to it, touching its top and bottom rims."""
    offset = cylinders[:, :2] - p[:2]
    distance = np.hypot(offset[:, 0], offset[:, 1])
    radius = cylinders[:, 2]
    apart = distance > radius  # else the camera is over or under it: no planes
    safe = np.where(apart, distance, 1.0)
    tx, ty = offset[:, 0] / safe, offset[:, 1] / safe  # toward the axis
    half_angle = np.arcsin(np.where(apart, radius / safe, 0.0))
    s, c = np.sin(half_angle), np.cos(half_angle)
    zeros = np.zeros(len(cylinders))
    normals = [
        # n = sin(h) toward -+ cos(h) (z x toward)
        np.column_stack([s * tx + c * ty, s * ty - c * tx, zeros]),
        np.column_stack([s * tx - c * ty, s * ty + c * tx, zeros]),
    ]
    top, bottom = cylinders[:, 4] - p[2], cylinders[:, 3] - p[2]
    near, far = np.where(apart, distance - radius, 1.0), distance + radius
    top_angle = np.arctan2(top, np.where(top >= 0.0, near, far))
    bottom_angle = np.arctan2(bottom, np.where(bottom >= 0.0, far, near))
    for angle, sign in ((top_angle, 1.0), (bottom_angle, -1.0)):
        s, c = sign * np.sin(angle), sign * np.cos(angle)
        normals.append(np.column_stack([s * tx, s * ty, -c]))
    return np.stack(normals, axis=1) * apart[:, None, None]


def _capsule_planes(capsules: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Two planes along the axis tangent to the capsule's cylinder, and two across it
    tangent to its end spheres (the capsule's outline in the plane of axis and camera)."""
    e0, e1, e2, along, across, length = _capsule_frame(capsules, p)
    radius = capsules[:, 6]
    apart = across > radius
    half_angle = np.arcsin(np.where(apart, radius / np.where(apart, across, 1.0), 0.0))
    s, c = np.sin(half_angle)[:, None], np.cos(half_angle)[:, None]
    wedge = [(-s * e1 - c * e2) * apart[:, None], (-s * e1 + c * e2) * apart[:, None]]
    # In the plane (e0, e1) the camera is at (along, across), the end centres at (0, 0)
    # and (length, 0): the tangent lines from the camera to the two end circles.
    middle = np.column_stack([0.5 * length - along, -across])
    middle /= np.maximum(np.hypot(middle[:, 0], middle[:, 1]), 1e-300)[:, None]
    normal_to_middle = np.column_stack([-middle[:, 1], middle[:, 0]])
    lows, highs = [], []
    for end in (0.0, 1.0):
        x, y = end * length - along, -across
        angle = np.arctan2(middle[:, 0] * y - middle[:, 1] * x, middle[:, 0] * x + middle[:, 1] * y)
        spread = np.arcsin(np.minimum(radius / np.maximum(np.hypot(x, y), 1e-300), 1.0))
        lows.append(angle - spread)
        highs.append(angle + spread)
    low, high = np.minimum(*lows), np.maximum(*highs)
    bounded = (high - low < np.pi)[:, None]
    axial = []
    for n in (
        -np.sin(low)[:, None] * middle + np.cos(low)[:, None] * normal_to_middle,
        np.sin(high)[:, None] * middle - np.cos(high)[:, None] * normal_to_middle,
    ):
        axial.append((n[:, 0:1] * e0 + n[:, 1:2] * e1) * bounded)
    return np.stack(wedge + axial, axis=1)


def _ellipsoid_planes(ellipsoids: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The square pyramid around each ellipsoid's tangent cone: with each axis scaled by
    1 / semi-axis it is a unit sphere, and planes stay planes (normals scale by it too)."""
    inverse = 1.0 / ellipsoids[:, 3:6]
    e0, e1, e2, distance = _ellipsoid_frame(ellipsoids, p)
    s = (1.0 / np.maximum(distance, 1.0))[:, None]  # sine of the cone's half angle
    c = np.sqrt(1.0 - s * s)
    normals = [-s * e0 - c * e1, -s * e0 + c * e1, -s * e0 - c * e2, -s * e0 + c * e2]
    return np.stack(normals, axis=1) * inverse[:, None, :]


def _ground_occlusion(
    bounds: np.ndarray, R_WC: np.ndarray, p_WC: np.ndarray, height: float
) -> np.ndarray:
    """(K, 1, 3) a plane per obstacle past which the ground hides it: a unit-depth ray d
    meets the ground (``height`` below the camera, < 0) at depth height / d_z, before the
    obstacle's least depth D if d_z < height / D, i.e. unless (z - height / D f) . d >= 0
    (f the optical axis, f . d = 1)."""
    least_depth = -_support(bounds, p_WC, -R_WC[:, 2])
    ahead = least_depth > 0.0
    limit = np.where(ahead, height / np.where(ahead, least_depth, 1.0), 0.0)
    normals = np.array([0.0, 0.0, 1.0]) - limit[:, None] * R_WC[:, 2]
    return (normals * ahead[:, None])[:, None, :]


def _row_ranges(
    bounds: np.ndarray, R_WC: np.ndarray, p_WC: np.ndarray, camera: DepthCameraConfig
) -> tuple[np.ndarray, np.ndarray]:
    """First and one-past-last image row (K,) each bounding cylinder can cover: between
    the rows of its bounding box's corners where all of them lie in front of the camera,
    else every row."""
    x = bounds[:, 0:1] + np.array([-1.0, 1.0, -1.0, 1.0])[None, :] * bounds[:, 2:3]
    y = bounds[:, 1:2] + np.array([-1.0, -1.0, 1.0, 1.0])[None, :] * bounds[:, 2:3]
    corners = np.stack(
        [
            np.concatenate([x, x], axis=1),
            np.concatenate([y, y], axis=1),
            np.repeat(bounds[:, 3:5], 4, axis=1),
        ],
        axis=-1,
    )  # (K, 8, 3)
    p_C = (corners - p_WC) @ R_WC  # (K, 8, 3) in C
    in_front = p_C[..., 2].min(axis=1) > 1e-9
    v = p_C[..., 1] / np.where(in_front[:, None], p_C[..., 2], 1.0)
    first = np.where(in_front, np.ceil(v.min(axis=1) * camera.fy + camera.cy - 0.5), 0)
    last = np.where(
        in_front, np.floor(v.max(axis=1) * camera.fy + camera.cy - 0.5) + 1, camera.height
    )
    return (
        np.clip(first, 0, camera.height).astype(np.int64),
        np.clip(last, 0, camera.height).astype(np.int64),
    )


def _column_spans(
    normals_W: np.ndarray,
    first_row: np.ndarray,
    last_row: np.ndarray,
    R_WC: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    camera: DepthCameraConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The non-empty runs of pixels, in rows first_row[k] to last_row[k] - 1 of each
    obstacle k, whose rays lie on the inner side of all its planes through the camera
    (normals ``normals_W`` (K, n, 3)): obstacle, row, first column and length of each.

    In C the ray of row i is (u, v[i], 1), so each plane is a linear inequality in u.
    """
    count = np.maximum(last_row - first_row, 0)
    obstacle = np.repeat(np.arange(len(count)), count)
    row = np.repeat(first_row - (np.cumsum(count) - count), count) + np.arange(count.sum())
    # Each plane's normal in C per span row, (3, n, rows): one gather for all planes.
    m = (normals_W @ R_WC).transpose(2, 1, 0)[:, :, obstacle]
    # The plane bounds u from below where m_x > 0, from above where m_x < 0; NaN marks
    # the other side, which fmax / fmin skip.
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / m[0]
    below = np.where(m[0] > 0.0, inverse, np.nan)
    above = np.where(m[0] < 0.0, inverse, np.nan)
    rest = m[1] * v[row] + m[2]  # m . d = m_x u + rest, (n, rows)
    low = np.fmax(np.fmax.reduce(-rest * below, axis=0), u[0]) - _SPAN_MARGIN
    high = np.fmin(np.fmin.reduce(-rest * above, axis=0), u[-1]) + _SPAN_MARGIN
    blocked = np.any((m[0] == 0.0) & (rest < 0.0), axis=0)
    high[blocked] = -np.inf
    first = np.clip(np.ceil(low * camera.fx + camera.cx - 0.5), 0, camera.width)
    last = np.clip(np.floor(high * camera.fx + camera.cx - 0.5) + 1.0, 0, camera.width)
    lengths = (last - first).astype(np.int64)
    some = lengths > 0
    return obstacle[some], row[some], first[some].astype(np.int64), lengths[some]


def cast_rays_3d(
    origins: np.ndarray,
    directions: np.ndarray,
    obstacles: Obstacles3D,
    max_range: float = np.inf,
) -> np.ndarray:
    """Ray parameter t (P,) of the first hit of rays origins + t directions (P, 3 each) on
    ``obstacles`` with 0 <= t <= max_range; inf where none, 0 from inside an obstacle.

    With unit directions t is the range; with the camera's unit-depth rays it is the
    depth. Every ray is tested against every obstacle whose bounding cylinder the rays'
    bounding box reaches (no per-pixel culling): the reference ``render_depth`` is
    checked against, and the tool for scattered rays.
    """
    origins = np.asarray(origins, dtype=float)
    directions = np.asarray(directions, dtype=float)
    if origins.ndim != 2 or origins.shape[1] != 3 or directions.shape != origins.shape:
        raise ValueError(
            "cast_rays_3d: origins and directions must both have shape (P, 3), got "
            f"{origins.shape} and {directions.shape}"
        )
    if not max_range > 0.0:
        raise ValueError(f"cast_rays_3d: max_range must be > 0, got {max_range}")
    hits = np.full(len(origins), np.inf)
    if len(origins) == 0:
        return hits
    if obstacles.ground_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (obstacles.ground_z - origins[:, 2]) / directions[:, 2]
        hits = np.where(t >= 0.0, t, np.inf)
    reach = np.linalg.norm(directions, axis=1).max() * min(max_range, 1e300)
    low, high = origins.min(axis=0) - reach, origins.max(axis=0) + reach
    bounds = obstacles.bounding_cylinders
    near = (
        (bounds[:, 0] + bounds[:, 2] >= low[0])
        & (bounds[:, 0] - bounds[:, 2] <= high[0])
        & (bounds[:, 1] + bounds[:, 2] >= low[1])
        & (bounds[:, 1] - bounds[:, 2] <= high[1])
        & (bounds[:, 4] >= low[2])
        & (bounds[:, 3] <= high[2])
    )
    subset = _subset(obstacles, np.flatnonzero(near))
    no_u = np.zeros(3)
    for table, _, coefficients, kernel in _kinds(subset):
        if len(table) == 0:
            continue
        chunk = max(1, _MAX_PAIRS_PER_CHUNK // len(table))
        for start in range(0, len(origins), chunk):
            part = slice(start, start + chunk)
            values = coefficients(
                table[None], directions[part, None, :], no_u, origins[part, None, :]
            )
            nearest = np.fmin.reduce(kernel(0.0, *values), axis=1)
            hits[part] = np.fmin(hits[part], nearest)
    hits[(hits > max_range) | (hits >= _MISS)] = np.inf
    solid = Obstacles3D(subset.cylinders, subset.capsules, subset.ellipsoids, obstacles.ground_z)
    hits[sphere_clearance(origins, solid) < 0.0] = 0.0
    return hits


def depth_to_points(
    depth: np.ndarray,
    camera: DepthCameraConfig,
    X_WC: RigidTransform | np.ndarray,
    stride: int = 1,
    invalid_depth: float | None = None,
) -> np.ndarray:
    """World points p_W (3, P) of the pixels of ``depth`` at every ``stride``-th row and
    column (rows and columns 0, stride, 2 stride, ...), in row-major pixel order.

    Pixels that read 0 are left out, or, with ``invalid_depth``, placed at that depth along
    their rays (Ego-Planner's mapping puts them just beyond its ray length to clear free
    space). The rows of the result are contiguous x, y and z arrays, the layout the
    occupancy mapping fuses fastest.
    """
    depth = np.asarray(depth)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(
            f"depth_to_points: depth must have shape ({camera.height}, {camera.width}), "
            f"got {depth.shape}"
        )
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"depth_to_points: stride must be an integer >= 1, got {stride!r}")
    R_WC, p_WC = _rotation_and_origin(X_WC)
    u, v, _ = _pixel_grid(camera)
    sampled = depth[::stride, ::stride].astype(np.float64)
    if invalid_depth is None:
        rows, columns = np.nonzero(sampled > 0.0)
        z_C = sampled[rows, columns]
    else:
        rows, columns = np.divmod(np.arange(sampled.size), sampled.shape[1])
        z_C = np.where(sampled > 0.0, sampled, float(invalid_depth)).ravel()
    p_C = np.stack([u[::stride][columns] * z_C, v[::stride][rows] * z_C, z_C])
    return R_WC @ p_C + p_WC[:, None]


def add_depth_noise(
    depth: np.ndarray, camera: DepthCameraConfig, rng: np.random.Generator
) -> np.ndarray:
    """``depth`` plus N(0, camera.noise_std^2) on the pixels that return; a noisy value
    outside [range_min, range_max] reads 0, as it would on the sensor."""
    if camera.noise_std == 0.0:
        return depth
    noisy = depth + (camera.noise_std * rng.standard_normal(depth.shape)).astype(depth.dtype)
    noisy[(depth == 0.0) | (noisy < camera.range_min) | (noisy > camera.range_max)] = 0.0
    return noisy
