"""The depth camera: its configuration, the analytic renderer against hand cases, against
the brute-force caster and Drake's own VTK RgbdSensor, depth to points, and the
DepthCamera system."""

from dataclasses import replace

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from lflh_drake.depth_rendering import (
    add_depth_noise,
    camera_pose,
    cast_rays_3d,
    depth_to_points,
    pixel_rays,
    render_depth,
)
from lflh_drake.geometry3d import Obstacles3D, ring_capsules, sphere_clearance
from lflh_drake.robots import DEPTH_CAMERA_PRESETS, DepthCameraConfig
from lflh_drake.systems.depth_camera import DepthCamera

# 9 x 7 pixels, the centre pixel (3, 4) looking exactly along the optical axis.
SMALL = DepthCameraConfig(width=9, height=7, fx=5.0, fy=5.0, cx=4.5, cy=3.5)
CENTRE = (3, 4)
NO_CYLINDERS, NO_CAPSULES, NO_ELLIPSOIDS = np.zeros((0, 5)), np.zeros((0, 7)), np.zeros((0, 6))


def level_camera(p_WB, yaw: float = 0.0, camera: DepthCameraConfig = SMALL) -> RigidTransform:
    """X_WC of the default forward camera on a level body at p_WB."""
    return camera_pose(RigidTransform(RollPitchYaw(0.0, 0.0, yaw), p_WB), camera)


def down_camera(p_WB, camera: DepthCameraConfig = SMALL) -> RigidTransform:
    """X_WC of the forward camera on a body pitched nose-down by 90 deg."""
    return camera_pose(RigidTransform(RollPitchYaw(0.0, np.pi / 2, 0.0), p_WB), camera)


def u_v(camera: DepthCameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates of the pixel centres, by the documented convention."""
    u = (np.arange(camera.width) + 0.5 - camera.cx) / camera.fx
    v = (np.arange(camera.height) + 0.5 - camera.cy) / camera.fy
    return u, v


def random_scene(seed: int, ground: bool = True) -> Obstacles3D:
    """Pillars, rings and ellipsoids around the origin (camera positions 1.5 m up)."""
    rng = np.random.default_rng(seed)
    count = 60
    cylinders = np.column_stack(
        [
            rng.uniform(-8, 8, (count, 2)),
            rng.uniform(0.2, 0.6, count),
            np.full(count, -0.5),
            rng.uniform(0.3, 3.0, count),
        ]
    )
    rings = [
        ring_capsules(
            np.array([*rng.uniform(-8, 8, 2), rng.uniform(0.8, 2.0)]),
            rng.uniform(-np.pi, np.pi),
            0.9,
            0.8,
            0.05,
        )
        for _ in range(15)
    ]
    ellipsoids = np.column_stack(
        [rng.uniform(-8, 8, (15, 2)), rng.uniform(0.5, 2.5, 15), rng.uniform(0.1, 0.8, (15, 3))]
    )
    return Obstacles3D(cylinders, np.vstack(rings), ellipsoids, 0.0 if ground else None)


def free_poses(obstacles: Obstacles3D, count: int, seed: int) -> list[RigidTransform]:
    """Tilted body poses 1.5 m up and clear of every obstacle."""
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < count:
        p = np.array([*rng.uniform(-4, 4, 2), 1.5])
        if sphere_clearance(p[None], obstacles)[0] > 0.2:
            rpy = RollPitchYaw(*rng.uniform(-0.4, 0.4, 2), rng.uniform(-np.pi, np.pi))
            poses.append(RigidTransform(rpy, p))
    return poses


# --- configuration -------------------------------------------------------------------


def test_default_camera_is_ego_planners():
    camera = DepthCameraConfig()
    assert (camera.width, camera.height) == (640, 480)
    np.testing.assert_allclose([camera.fx, camera.fy], 387.23, atol=0.01)
    np.testing.assert_allclose([camera.cx, camera.cy], [321.05, 243.45], atol=0.01)
    assert (camera.range_min, camera.range_max, camera.rate_hz) == (0.1, 5.0, 30.0)
    assert camera.noise_std == 0.0
    # Forward-facing in Drake's convention: Cz = Bx, Cx = -By, Cy = -Bz.
    R_BC = camera.X_BC.rotation().matrix()
    np.testing.assert_allclose(R_BC, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-15)
    horizontal, vertical = camera.field_of_view
    assert np.degrees(horizontal) == pytest.approx(79.2, abs=0.1)
    assert np.degrees(vertical) == pytest.approx(63.6, abs=0.1)


@pytest.mark.parametrize("name", sorted(DEPTH_CAMERA_PRESETS))
def test_presets_keep_the_field_of_view(name):
    full = DepthCameraConfig()
    camera = DepthCameraConfig.preset(name)
    factor = DEPTH_CAMERA_PRESETS[name]
    assert (camera.width, camera.height) == (round(640 * factor), round(480 * factor))
    np.testing.assert_allclose(camera.field_of_view, full.field_of_view, rtol=1e-12)


def test_scaled_pixel_looks_through_the_centre_of_its_block():
    full, quarter = DepthCameraConfig(), DepthCameraConfig().scaled(0.25)
    blocks = pixel_rays(full).reshape(120, 4, 160, 4, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(pixel_rays(quarter), blocks, atol=1e-12)


def test_strided_camera_is_every_kth_pixel():
    full = DepthCameraConfig()
    strided = full.strided(4)
    assert (strided.width, strided.height) == (160, 120)
    np.testing.assert_allclose(pixel_rays(strided), pixel_rays(full)[::4, ::4], atol=1e-12)
    odd = full.strided(3)
    assert (odd.width, odd.height) == (214, 160)
    np.testing.assert_allclose(pixel_rays(odd), pixel_rays(full)[::3, ::3], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"fx": -1.0}, "fx, fy > 0"),
        ({"range_min": 5.0, "range_max": 1.0}, "range_min < range_max"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"noise_std": -0.1}, "noise_std"),
        ({"p_BC": (0.0, 1.0)}, "p_BC"),
        ({"cx": np.nan}, "finite"),
    ],
)
def test_bad_camera_configs_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DepthCameraConfig(**kwargs)


def test_bad_scaling_and_presets_are_rejected():
    with pytest.raises(ValueError, match="whole image size"):
        DepthCameraConfig().scaled(0.33)
    with pytest.raises(ValueError, match="unknown depth camera preset"):
        DepthCameraConfig.preset("100x100")
    with pytest.raises(ValueError, match="stride"):
        DepthCameraConfig().strided(0)


# --- hand cases ----------------------------------------------------------------------


def test_camera_looking_down_at_the_ground_reads_its_height_everywhere():
    depth = render_depth(down_camera([1.0, 2.0, 2.0]), SMALL, Obstacles3D.empty(ground_z=0.0))
    assert depth.shape == (7, 9) and depth.dtype == np.float32
    np.testing.assert_allclose(depth, 2.0, atol=1e-6)


def test_ground_depth_per_row_from_a_level_camera():
    camera = DepthCameraConfig(width=6, height=40, fx=20.0, fy=20.0, cx=3.0, cy=20.0)
    height = 1.5
    depth = render_depth(
        level_camera([0.0, 0.0, height], camera=camera), camera, Obstacles3D.empty(ground_z=0.0)
    )
    _, v = u_v(camera)
    # Row i's rays drop v_i per unit depth (Cy points down), whatever the column.
    expected = np.where(v > 0.0, height / np.where(v > 0.0, v, 1.0), 0.0)
    expected[(expected < camera.range_min) | (expected > camera.range_max)] = 0.0
    assert (expected > 0).sum() > 5 and (expected == 0).sum() > 20  # both cases are seen
    np.testing.assert_allclose(depth, np.repeat(expected[:, None], 6, axis=1), rtol=1e-6)


def test_cylinder_straight_ahead():
    distance, radius = 3.0, 0.5
    obstacles = Obstacles3D([[distance, 0.0, radius, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    depth = render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, obstacles)
    assert depth[CENTRE] == pytest.approx(distance - radius, abs=1e-6)
    # The centre row: the ray (1, -u) t meets the circle where
    # (1 + u^2) t^2 - 2 D t + D^2 - r^2 = 0.
    u, _ = u_v(SMALL)
    disc = distance**2 - (1 + u**2) * (distance**2 - radius**2)
    expected = np.where(disc >= 0, (distance - np.sqrt(np.maximum(disc, 0))) / (1 + u**2), 0.0)
    assert 0 < (expected > 0).sum() < SMALL.width
    np.testing.assert_allclose(depth[3], expected, atol=1e-5)


def test_pillar_top_cap_seen_from_above():
    # A wide pillar whose top is 1.2 m below a downward camera: the centre reads 1.2 m,
    # the pixels past its rim the ground 1.2 + 1.0 m down.
    obstacles = Obstacles3D([[0.0, 0.0, 0.3, -1.0, 1.0]], NO_CAPSULES, NO_ELLIPSOIDS, 0.0)
    depth = render_depth(down_camera([0.0, 0.0, 2.2]), SMALL, obstacles)
    assert depth[CENTRE] == pytest.approx(1.2, abs=1e-6)
    assert depth[0, 0] == pytest.approx(2.2, abs=1e-6)


def test_ellipsoid_ahead():
    distance, semi_axes = 2.5, np.array([0.4, 0.7, 0.3])
    obstacles = Obstacles3D(NO_CYLINDERS, NO_CAPSULES, [[distance, 0.0, 1.5, *semi_axes]])
    depth = render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, obstacles)
    assert depth[CENTRE] == pytest.approx(distance - semi_axes[0], abs=1e-6)
    # Centre row: ((t - D) / ax)^2 + (u t / ay)^2 = 1.
    u, _ = u_v(SMALL)
    a = 1 / semi_axes[0] ** 2 + u**2 / semi_axes[1] ** 2
    b = -2 * distance / semi_axes[0] ** 2
    c = distance**2 / semi_axes[0] ** 2 - 1
    disc = b * b - 4 * a * c
    expected = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
    assert 0 < (expected > 0).sum() < SMALL.width
    np.testing.assert_allclose(depth[3], expected, atol=1e-5)


def test_capsules_side_and_end():
    radius = 0.1
    across = Obstacles3D(NO_CYLINDERS, [[2.0, -3.0, 1.5, 2.0, 3.0, 1.5, radius]], NO_ELLIPSOIDS)
    depth = render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, across)
    assert depth[CENTRE] == pytest.approx(2.0 - radius, abs=1e-6)
    # A horizontal tube across the view fills the centre row and nothing far above it.
    assert np.all(depth[3] > 0) and np.all(depth[0] == 0)
    # Pointing at the camera: its near end sphere.
    along = Obstacles3D(NO_CYLINDERS, [[1.5, 0.0, 1.5, 4.0, 0.0, 1.5, radius]], NO_ELLIPSOIDS)
    depth = render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, along)
    assert depth[CENTRE] == pytest.approx(1.5 - radius, abs=1e-6)


def test_out_of_range_reads_zero_and_a_too_near_object_still_occludes():
    far = Obstacles3D([[6.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    assert np.all(render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, far) == 0)
    near_and_behind = Obstacles3D(
        [[3.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, [[0.15, 0.0, 1.5, 0.1, 1.0, 1.0]]
    )
    depth = render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, near_and_behind)
    assert depth[CENTRE] == 0.0  # the ellipsoid's face at 0.05 m < range_min hides the pillar
    without_near = Obstacles3D([[3.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    assert render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, without_near)[CENTRE] > 0


def test_camera_inside_an_obstacle_or_under_ground_sees_nothing():
    pillar = Obstacles3D([[0.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    assert np.all(render_depth(level_camera([0.1, 0.0, 1.5]), SMALL, pillar) == 0)
    ground = Obstacles3D.empty(ground_z=2.0)
    assert np.all(render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, ground) == 0)


def test_yaw_turns_the_view():
    obstacles = Obstacles3D([[0.0, 3.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    assert np.all(render_depth(level_camera([0.0, 0.0, 1.5]), SMALL, obstacles) == 0)
    depth = render_depth(level_camera([0.0, 0.0, 1.5], yaw=np.pi / 2), SMALL, obstacles)
    assert depth[CENTRE] == pytest.approx(2.5, abs=1e-6)


# --- the culled renderer against the brute-force caster and the surfaces ------------


def test_render_depth_matches_brute_force_casting_in_a_cluttered_scene():
    obstacles = random_scene(0)
    camera = DepthCameraConfig.preset("64x48")
    for X_WB in free_poses(obstacles, 6, seed=1):
        X_WC = camera_pose(X_WB, camera)
        depth = render_depth(X_WC, camera, obstacles)
        rays = pixel_rays(camera).reshape(-1, 3) @ X_WC.rotation().matrix().T
        t = cast_rays_3d(np.tile(X_WC.translation(), (len(rays), 1)), rays, obstacles)
        expected = np.where((t >= camera.range_min) & (t <= camera.range_max), t, 0.0)
        assert (expected > 0).mean() > 0.3
        np.testing.assert_allclose(depth.ravel(), expected, atol=1e-4)


def test_cast_hits_lie_on_surfaces_and_nothing_is_crossed_before():
    obstacles = random_scene(2, ground=False)
    rng = np.random.default_rng(3)
    origins = np.column_stack([rng.uniform(-4, 4, (150, 2)), rng.uniform(0.5, 2.5, 150)])
    origins = origins[sphere_clearance(origins, obstacles) > 0.05]
    directions = rng.normal(size=origins.shape)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    t = cast_rays_3d(origins, directions, obstacles, max_range=8.0)
    hit = np.isfinite(t)
    assert 0.2 < hit.mean() < 0.9
    surface = origins[hit] + t[hit, None] * directions[hit]
    np.testing.assert_allclose(sphere_clearance(surface, obstacles), 0.0, atol=1e-7)
    # Points every <= 2.7 cm before the hit (or up to max_range) are all outside.
    reach = np.where(hit, t, 8.0)
    fractions = np.linspace(0.0, 1.0, 300, endpoint=False)[1:]
    samples = (
        origins[:, None] + (fractions[None, :, None] * reach[:, None, None]) * directions[:, None]
    )
    assert sphere_clearance(samples.reshape(-1, 3), obstacles).min() > -1e-9


def test_cast_rays_3d_from_inside_and_bad_shapes():
    pillar = Obstacles3D([[0.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    t = cast_rays_3d([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]], [[1.0, 0, 0], [-1.0, 0, 0]], pillar)
    np.testing.assert_allclose(t, [0.0, 1.5])
    with pytest.raises(ValueError, match="shape"):
        cast_rays_3d(np.zeros((2, 3)), np.zeros((3, 3)), pillar)


# --- depth to points, noise ----------------------------------------------------------


def test_depth_to_points_lie_on_the_surfaces():
    obstacles = random_scene(4)
    camera = DepthCameraConfig.preset("160x120")
    X_WC = camera_pose(free_poses(obstacles, 1, seed=5)[0], camera)
    depth = render_depth(X_WC, camera, obstacles)
    points = depth_to_points(depth, camera, X_WC)
    assert points.shape == (3, np.count_nonzero(depth))
    np.testing.assert_allclose(sphere_clearance(points.T, obstacles), 0.0, atol=2e-5)
    # Depth along the optical axis of each point is the pixel's value.
    p_C = X_WC.inverse().multiply(points)
    np.testing.assert_allclose(p_C[2], depth[depth > 0], rtol=1e-6)


def test_depth_to_points_stride_and_invalid_depth():
    camera = DepthCameraConfig.preset("160x120")
    obstacles = random_scene(6)
    X_WC = camera_pose(free_poses(obstacles, 1, seed=7)[0], camera)
    depth = render_depth(X_WC, camera, obstacles)
    strided = depth_to_points(depth, camera, X_WC, stride=4)
    assert strided.shape[1] == np.count_nonzero(depth[::4, ::4])
    # The same points as the strided camera's own frame.
    coarse = camera.strided(4)
    np.testing.assert_allclose(
        strided, depth_to_points(render_depth(X_WC, coarse, obstacles), coarse, X_WC), atol=1e-5
    )
    filled = depth_to_points(depth, camera, X_WC, stride=4, invalid_depth=5.1)
    assert filled.shape[1] == depth[::4, ::4].size
    p_C = X_WC.inverse().multiply(filled)
    np.testing.assert_allclose(p_C[2][depth[::4, ::4].ravel() == 0], 5.1)
    with pytest.raises(ValueError, match="shape"):
        depth_to_points(depth[:-1], camera, X_WC)
    with pytest.raises(ValueError, match="stride"):
        depth_to_points(depth, camera, X_WC, stride=0)


def test_depth_noise_keeps_zeros_and_has_its_std():
    camera = DepthCameraConfig(noise_std=0.01)
    depth = np.where(np.arange(640 * 480).reshape(480, 640) % 3 == 0, 0.0, 2.0).astype(np.float32)
    noisy = add_depth_noise(depth, camera, np.random.default_rng(0))
    assert noisy.dtype == np.float32
    assert np.all(noisy[depth == 0] == 0)
    assert np.std(noisy[depth > 0] - 2.0) == pytest.approx(0.01, rel=0.02)
    np.testing.assert_array_equal(noisy, add_depth_noise(depth, camera, np.random.default_rng(0)))


# --- Drake's VTK renderer ------------------------------------------------------------


def vtk_depth(camera: DepthCameraConfig, X_WC: RigidTransform, cylinders: np.ndarray) -> np.ndarray:
    """RgbdSensor's depth of vertical cylinders on a ground (a thin large box: VTK draws a
    HalfSpace as a 100 m square), 0 outside the range as ours."""
    from pydrake.geometry import (
        Box,
        ClippingRange,
        Cylinder,
        DepthRange,
        DepthRenderCamera,
        GeometryInstance,
        MakeRenderEngineVtk,
        PerceptionProperties,
        RenderCameraCore,
        RenderEngineVtkParams,
        RenderLabel,
        SceneGraph,
    )
    from pydrake.systems.sensors import CameraInfo, RgbdSensor

    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    source = scene_graph.RegisterSource("scene")
    shapes = [
        (Cylinder(r, z1 - z0), RigidTransform([x, y, 0.5 * (z0 + z1)]))
        for x, y, r, z0, z1 in cylinders
    ]
    shapes.append((Box(200.0, 200.0, 1.0), RigidTransform([0.0, 0.0, -0.5])))
    for k, (shape, X_WG) in enumerate(shapes):
        geometry = scene_graph.RegisterAnchoredGeometry(
            source, GeometryInstance(X_WG, shape, f"g{k}")
        )
        properties = PerceptionProperties()
        properties.AddProperty("label", "id", RenderLabel(1))
        scene_graph.AssignRole(source, geometry, properties)
    info = CameraInfo(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
    core = RenderCameraCore("vtk", info, ClippingRange(0.05, 50.0), RigidTransform())
    sensor = builder.AddSystem(
        RgbdSensor(
            scene_graph.model_inspector().world_frame_id(),
            X_WC,
            DepthRenderCamera(core, DepthRange(camera.range_min, camera.range_max)),
            show_window=False,
        )
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    image = sensor.depth_image_32F_output_port().Eval(sensor.GetMyContextFromRoot(context))
    depth = np.array(image.data).reshape(camera.height, camera.width)
    return np.where(np.isfinite(depth), depth, 0.0)  # too far: inf; too near: 0


def edge_pixels(depth: np.ndarray, within: int) -> np.ndarray:
    """Pixels within ``within`` px of a silhouette: a neighbour more than 10 % nearer or
    farther (the ground's depth changes by < 4 % a row within range) or a hit/miss edge."""
    padded = np.pad(depth, 1, mode="edge")
    edge = np.zeros(depth.shape, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            other = padded[1 + di : 1 + di + depth.shape[0], 1 + dj : 1 + dj + depth.shape[1]]
            jump = np.abs(other - depth) > 0.1 * np.minimum(other, depth)
            edge |= jump | ((other > 0) != (depth > 0))
    for _ in range(within):
        padded = np.pad(edge, 1)
        edge = (
            padded[1:-1, 1:-1]
            | padded[:-2, 1:-1]
            | padded[2:, 1:-1]
            | padded[1:-1, :-2]
            | padded[1:-1, 2:]
        )
    return edge


def test_matches_drakes_vtk_rgbd_sensor_away_from_edges():
    camera = DepthCameraConfig.preset("160x120")
    cylinders = np.array(
        [
            [3.0, 0.3, 0.4, 0.0, 2.5],
            [4.5, -1.2, 0.5, 0.0, 1.2],
            [2.2, 1.4, 0.3, 0.0, 3.0],
            [1.6, -0.6, 0.25, 0.0, 1.0],
            [4.2, 1.5, 0.6, 0.0, 3.0],
        ]
    )
    obstacles = Obstacles3D(cylinders, NO_CAPSULES, NO_ELLIPSOIDS, 0.0)
    X_WC = camera_pose(RigidTransform(RollPitchYaw(0.05, 0.1, 0.08), [0.0, 0.0, 1.4]), camera)
    ours = render_depth(X_WC, camera, obstacles)
    theirs = vtk_depth(camera, X_WC, cylinders)
    interior = ~edge_pixels(ours, within=2)
    assert interior.mean() > 0.7 and (ours[interior] > 0).mean() > 0.5
    assert np.mean((ours > 0)[interior] == (theirs > 0)[interior]) > 0.999
    both = interior & (ours > 0) & (theirs > 0)
    error = np.abs(ours[both] - theirs[both])
    assert np.median(error) < 0.005 and np.percentile(error, 95) < 0.005


# --- the DepthCamera system ----------------------------------------------------------

SCENE = Obstacles3D(
    [[3.0, 0.0, 0.5, 0.0, 3.0], [2.0, 2.0, 0.3, 0.0, 1.0]], NO_CAPSULES, NO_ELLIPSOIDS, 0.0
)
CAMERA = DepthCameraConfig.preset("64x48")


def body_state(x: float, yaw: float = 0.0) -> np.ndarray:
    state = np.zeros(12)
    state[[0, 2, 5]] = x, 1.5, yaw
    return state


def test_ports_names_and_types():
    dut = DepthCamera(CAMERA, SCENE)
    assert [dut.get_input_port(i).get_name() for i in range(2)] == ["state", "X_WB"]
    assert dut.get_input_port(0).size() == 12
    assert dut.get_input_port(1).get_data_type() == PortDataType.kAbstractValued
    assert [dut.get_output_port(i).get_name() for i in range(2)] == ["depth_image", "X_WC"]
    assert all(
        dut.get_output_port(i).get_data_type() == PortDataType.kAbstractValued for i in range(2)
    )
    assert dut.camera == CAMERA


def test_frame_from_state_or_pose_matches_render_depth():
    X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, 0.3), [0.2, -0.1, 1.5])
    expected = render_depth(camera_pose(X_WB, CAMERA), CAMERA, SCENE)
    assert np.count_nonzero(expected) > 100
    for port, value in (
        ("state", np.r_[0.2, -0.1, 1.5, 0.0, 0.0, 0.3, np.zeros(6)]),
        ("X_WB", AbstractValue.Make(X_WB)),
    ):
        dut = DepthCamera(CAMERA, SCENE)
        simulator = Simulator(dut)
        dut.GetInputPort(port).FixValue(simulator.get_mutable_context(), value)
        simulator.Initialize()
        context = simulator.get_context()
        image = dut.GetOutputPort("depth_image").Eval(context)
        assert isinstance(image, np.ndarray) and image.shape == (48, 64)
        np.testing.assert_array_equal(image, expected)
        X_WC = dut.GetOutputPort("X_WC").Eval(context)
        assert X_WC.IsNearlyEqualTo(camera_pose(X_WB, CAMERA), 1e-12)


def test_frames_are_taken_at_the_camera_rate_and_held_between():
    builder = DiagramBuilder()
    dut = builder.AddSystem(DepthCamera(CAMERA, SCENE))
    # The body slides along x at 1 m/s.
    motion = PiecewisePolynomial.FirstOrderHold(
        [0.0, 1.0], np.column_stack([body_state(0.0), body_state(1.0)])
    )
    source = builder.AddSystem(TrajectorySource(motion))
    builder.Connect(source.get_output_port(), dut.GetInputPort("state"))
    simulator = Simulator(builder.Build())
    context = dut.GetMyContextFromRoot(simulator.get_mutable_context())
    simulator.AdvanceTo(0.05)  # frames at 0 and 1/30 s; the next at 2/30 s
    X_WC = dut.GetOutputPort("X_WC").Eval(context)
    assert X_WC.translation()[0] == pytest.approx(1.0 / 30.0, abs=1e-9)
    X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, 0.0), [1.0 / 30.0, 0.0, 1.5])
    np.testing.assert_array_equal(
        dut.GetOutputPort("depth_image").Eval(context),
        render_depth(camera_pose(X_WB, CAMERA), CAMERA, SCENE),
    )


def test_noise_is_reproducible_per_seed_and_frame():
    camera = replace(CAMERA, noise_std=0.01)
    clean = render_depth(camera_pose(RigidTransform([0.0, 0.0, 1.5]), camera), camera, SCENE)

    def frames(seed: int) -> list[np.ndarray]:
        builder = DiagramBuilder()
        dut = builder.AddSystem(DepthCamera(camera, SCENE, seed=seed))
        source = builder.AddSystem(ConstantVectorSource(body_state(0.0)))
        builder.Connect(source.get_output_port(), dut.GetInputPort("state"))
        simulator = Simulator(builder.Build())
        context = dut.GetMyContextFromRoot(simulator.get_mutable_context())
        images = []
        for time in (0.0, 0.04):
            simulator.AdvanceTo(time)
            images.append(np.array(dut.GetOutputPort("depth_image").Eval(context)))
        return images

    first, second = frames(seed=3)
    np.testing.assert_array_equal(first[clean == 0], 0.0)
    assert 0.005 < np.std((first - clean)[clean > 0]) < 0.02
    assert not np.array_equal(first, second)  # a new frame, new noise
    again = frames(seed=3)
    np.testing.assert_array_equal(first, again[0])
    np.testing.assert_array_equal(second, again[1])
    assert not np.array_equal(first, frames(seed=4)[0])


def test_set_obstacles_changes_the_scene():
    dut = DepthCamera(CAMERA, SCENE)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("state").FixValue(context, body_state(0.0))
    dut.SetObstacles(context, Obstacles3D.empty())
    simulator.Initialize()
    assert np.all(dut.GetOutputPort("depth_image").Eval(context) == 0)


def test_needs_exactly_one_pose_input_and_valid_arguments():
    dut = DepthCamera(CAMERA, SCENE)
    simulator = Simulator(dut)
    with pytest.raises(RuntimeError, match="exactly one"):
        simulator.Initialize()
    context = simulator.get_mutable_context()
    dut.GetInputPort("state").FixValue(context, body_state(0.0))
    dut.GetInputPort("X_WB").FixValue(context, AbstractValue.Make(RigidTransform()))
    with pytest.raises(RuntimeError, match="exactly one"):
        simulator.Initialize()
    with pytest.raises(ValueError, match="DepthCameraConfig"):
        DepthCamera(camera="640x480")
    with pytest.raises(ValueError, match="Obstacles3D"):
        DepthCamera(CAMERA, obstacles=np.zeros((1, 5)))
    with pytest.raises(ValueError, match="seed"):
        DepthCamera(CAMERA, SCENE, seed=-1)


def test_cast_rays_3d_misses_read_inf():
    pillar = Obstacles3D([[3.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS)
    t = cast_rays_3d([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]], [[1.0, 0, 0], [0, 1.0, 0]], pillar)
    np.testing.assert_allclose(t, [2.5, np.inf])
    assert cast_rays_3d([[0.0, 0.0, 1.0]], [[1.0, 0, 0]], pillar, max_range=2.0)[0] == np.inf


def test_pose_as_a_matrix_renders_the_same():
    X_WC = level_camera([0.0, 0.3, 1.5], yaw=0.2)
    obstacles = Obstacles3D([[3.0, 0.0, 0.5, 0.0, 3.0]], NO_CAPSULES, NO_ELLIPSOIDS, 0.0)
    np.testing.assert_array_equal(
        render_depth(X_WC.GetAsMatrix4(), SMALL, obstacles), render_depth(X_WC, SMALL, obstacles)
    )
    with pytest.raises(ValueError, match="X_WC"):
        render_depth(np.eye(3), SMALL, obstacles)
