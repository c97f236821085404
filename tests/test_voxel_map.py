"""The local voxel map: depth fusion (hits, free space), inflation, scrolling, queries."""

import dataclasses
import itertools

import numpy as np
import pytest

from lflh_drake.navigation import voxel_map
from lflh_drake.navigation.voxel_map import CameraIntrinsics, VoxelMap, VoxelMapConfig

CAMERA = CameraIntrinsics(width=64, height=48, fx=38.7, fy=38.7, cx=32.1, cy=24.3)
# Camera at (0.05, 0.05, 1.05) looking along +Wx: Cx = -Wy, Cy = -Wz, Cz = +Wx.
R_WC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
P_WC = np.array([0.05, 0.05, 1.05])


def camera_pose(position: np.ndarray = P_WC) -> np.ndarray:
    X_WC = np.eye(4)
    X_WC[:3, :3], X_WC[:3, 3] = R_WC, position
    return X_WC


def wall_depth(distance: float) -> np.ndarray:
    """A wall normal to the optical axis: every pixel reads the same depth."""
    return np.full((CAMERA.height, CAMERA.width), distance, dtype=np.float32)


@pytest.fixture
def config() -> VoxelMapConfig:
    # A small window keeps the test fast; stride 1 on a 64 x 48 image.
    return VoxelMapConfig(window_size=8.0, stride=1, free_stride=1)


def test_a_wall_turns_occupied_after_six_hits_and_the_space_in_front_stays_free(config):
    dut = VoxelMap(config, center=(0.0, 0.0))
    # Wall plane at x = 3.0 m + 2.95 m ahead of the camera -> voxels x in [3.0, 3.1).
    for frame in range(6):
        assert not dut.occupied.any(), frame  # log-odds from -2.0 by 0.619 a hit
        dut.insert_depth(wall_depth(2.95), camera_pose(), CAMERA)
    occupied = np.argwhere(dut.occupied)
    assert occupied.size
    # All in one x slice: lattice index floor(3.0 / 0.1) = 30, window origin at -4 m.
    assert set(occupied[:, 0]) == {30 + 40}
    # The centre of the view is covered without holes (pixel spacing 0.08 m < 0.1 m).
    centre = dut.voxel_centers(
        dut.voxel_indices([[3.05, y, z] for y in (-0.5, 0.05, 0.5) for z in (0.6, 1.05, 1.5)])
    )
    assert dut.is_occupied(centre, inflated=False).all()
    # Between the camera and the wall nothing is occupied, inflated or not.
    ray = np.column_stack([np.linspace(0.1, 2.85, 50), np.full(50, 0.05), np.full(50, 1.05)])
    assert not dut.is_occupied(ray, inflated=False).any()
    assert not dut.is_occupied(ray[ray[:, 0] < 2.85], inflated=True).any()
    assert dut.is_occupied([[2.95, 0.05, 1.05]], inflated=True)[0]  # one voxel of inflation


def test_free_space_clears_a_stale_obstacle_in_two_misses(config):
    dut = VoxelMap(config, center=(0.0, 0.0))
    ghost = np.array([[1.55, 0.05, 1.05]])  # on the optical axis, 1.5 m ahead
    dut.mark_occupied(ghost)  # log-odds at the clamp ceiling, 2.197
    assert dut.is_occupied(ghost, inflated=False)[0]
    dut.insert_depth(wall_depth(2.95), camera_pose(), CAMERA)
    assert dut.is_occupied(ghost, inflated=False)[0]  # 2.197 - 0.619 = 1.578 > 1.386
    dut.insert_depth(wall_depth(2.95), camera_pose(), CAMERA)
    assert not dut.is_occupied(ghost, inflated=False)[0]  # 0.959
    assert not dut.is_occupied(ghost, inflated=True)[0]  # the inflation went with it


def test_pixels_with_no_return_clear_up_to_the_ray_length_and_mark_nothing(config):
    dut = VoxelMap(dataclasses.replace(config, window_size=12.0), center=(0.0, 0.0))
    near, far = np.array([[4.25, 0.05, 1.05]]), np.array([[4.85, 0.05, 1.05]])
    dut.mark_occupied(np.vstack([near, far]))
    for _ in range(3):
        dut.insert_depth(np.zeros((CAMERA.height, CAMERA.width), np.float32), camera_pose(), CAMERA)
    # max_ray_length 4.5 m: 4.2 m ahead is cleared, 4.8 m ahead is not reached.
    assert not dut.is_occupied(near, inflated=False)[0]
    assert dut.is_occupied(far, inflated=False)[0]
    assert dut.occupied.sum() == 1


def floor_depth() -> np.ndarray:
    """The ground z = 0 seen by the level camera at 1.05 m: rows below the horizon read
    1.05 / v (v = (i + 0.5 - cy) / fy), the others nothing."""
    v = (np.arange(CAMERA.height) + 0.5 - CAMERA.cy) / CAMERA.fy
    depth = np.where(v > 0.0, 1.05 / np.where(v > 0.0, v, 1.0), 0.0)
    return np.repeat(depth[:, None], CAMERA.width, axis=1).astype(np.float32)


def test_a_hit_wins_over_misses_in_the_same_frame(config):
    # Grazing rays to far floor points cross voxels that hold nearer floor points: with
    # hits first, each of those voxels still counts one hit a frame and turns occupied
    # after exactly six frames.
    dut = VoxelMap(dataclasses.replace(config, z_min=-0.5), center=(0.0, 0.0))
    depth = floor_depth()
    for _ in range(6):
        dut.insert_depth(depth, camera_pose(), CAMERA)
    v = (np.arange(CAMERA.height) + 0.5 - CAMERA.cy) / CAMERA.fy
    u = (np.arange(CAMERA.width) + 0.5 - CAMERA.cx) / CAMERA.fx
    d = depth.astype(np.float64)
    ray_length = d * np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2)
    seen = (d >= 0.2) & (ray_length <= 4.5)
    points = (R_WC @ np.stack([u[None, :] * d, v[:, None] * d, d])[:, seen]).T + P_WC
    expected = np.unique(dut.voxel_indices(points), axis=0) - dut.padding
    expected = expected[np.all((expected >= 0) & (expected < dut.shape), axis=1)]
    assert len(expected) > 100
    occupied = np.argwhere(dut.occupied)
    np.testing.assert_array_equal(np.unique(occupied, axis=0), expected)


def dilate_by_hand(occupied: np.ndarray, radius: int) -> np.ndarray:
    result = np.zeros_like(occupied)
    for i, j, k in np.argwhere(occupied):
        result[
            max(i - radius, 0) : i + radius + 1,
            max(j - radius, 0) : j + radius + 1,
            max(k - radius, 0) : k + radius + 1,
        ] = True
    return result


def between_ground_and_ceiling(dut: VoxelMap, grid: np.ndarray | None = None) -> np.ndarray:
    """The window's layers that the ground's and the ceiling's inflation leave alone, of
    ``dut.inflated`` or of a window-sized ``grid``."""
    r = dut.config.inflation_voxels
    if grid is None:
        b = dut.padding
        grid = dut.inflated[b:-b, b:-b, b:-b]
    return grid[:, :, r : grid.shape[2] - r]


def test_inflation_is_the_cube_of_ceil_inflation_over_resolution(config):
    dut = VoxelMap(config, center=(0.0, 0.0))
    assert config.inflation_voxels == 1  # 0.099 m at 0.1 m: Ego-Planner's one voxel
    dut.mark_occupied([[1.05, 1.05, 1.05]])
    b = dut.padding
    interior = between_ground_and_ceiling(dut)
    assert interior.sum() == 27
    i, j, k = dut.voxel_indices([[1.05, 1.05, 1.05]])[0] - b - [0, 0, 1]
    assert interior[i - 1 : i + 2, j - 1 : j + 2, k - 1 : k + 2].all()
    # The border reads inflated (A* stays in the window), the padded arrays' outer layer.
    assert dut.inflated[0].all() and dut.inflated[:, :, -1].all()
    wide = VoxelMap(VoxelMapConfig(window_size=8.0, inflation=0.25), center=(0.0, 0.0))
    wide.mark_occupied([[1.05, 1.05, 1.05]])
    assert wide.config.inflation_voxels == 3
    assert between_ground_and_ceiling(wide).sum() == 7**3


@pytest.mark.parametrize("inflation", [0.099, 0.25])
@pytest.mark.parametrize("scatter_limit", [0, 10**12])
def test_incremental_inflation_equals_dilation_from_scratch(
    config, inflation, scatter_limit, monkeypatch
):
    # Both ways of setting the cubes of voxels turned occupied (bounding-box dilation,
    # voxel by voxel); the moving wall frees voxels behind it.
    monkeypatch.setattr(voxel_map, "_SCATTER_LIMIT", scatter_limit)
    config = dataclasses.replace(config, inflation=inflation)
    dut = VoxelMap(config, center=(0.0, 0.0))
    rng = np.random.default_rng(0)
    # Obstacles on both sides of the optical axis, some of them in the camera's way.
    dut.mark_occupied(rng.uniform([0.5, -1.0, 0.5], [4.0, 1.0, 1.6], (60, 3)))
    freed = 0
    for distance in (2.95, 3.45, 2.45):
        for _ in range(4):
            freed += dut.insert_depth(wall_depth(distance), camera_pose(), CAMERA).became_free
    assert freed > 0
    expected = dilate_by_hand(dut.occupied, config.inflation_voxels)
    np.testing.assert_array_equal(
        between_ground_and_ceiling(dut), between_ground_and_ceiling(dut, expected)
    )
    assert expected.sum() > 27  # the wall and the surviving obstacles


def test_the_inflated_map_keeps_the_inflation_off_the_ground_and_the_ceiling(config):
    config = dataclasses.replace(config, inflation=0.25)  # 3 voxels
    dut = VoxelMap(config, center=(0.0, 0.0))
    heights = np.array([-0.05, 0.0, 0.28, 0.30, 1.5, 2.58, 2.60, 2.85, 2.95])
    points = np.column_stack([np.full(9, 0.55), np.full(9, -0.35), heights])
    # Layers 0-2 (z < 0.29) and 26-28 (z >= 2.59) of [-0.01, 2.89) are blocked.
    expected = [True, True, True, False, False, False, True, True, True]
    np.testing.assert_array_equal(dut.is_occupied(points), expected)
    raw = (heights < -0.01) | (heights >= 2.89)  # below the ground, at or over the ceiling
    np.testing.assert_array_equal(dut.is_occupied(points, inflated=False), raw)
    assert between_ground_and_ceiling(dut).sum() == 0


def test_scrolling_keeps_what_stays_in_the_window(config):
    dut = VoxelMap(config, center=(0.0, 0.0))
    kept, lost = np.array([[1.05, 1.05, 1.05]]), np.array([[-3.55, 0.05, 1.05]])
    dut.mark_occupied(np.vstack([kept, lost]))
    assert not dut.recenter((0.9, 0.0))  # within recenter_distance: no scroll
    assert dut.recenter((1.5, 0.3))
    np.testing.assert_allclose(dut.center, [1.5, 0.3], atol=0.051)
    assert dut.is_occupied(kept, inflated=False)[0]
    assert dut.is_occupied(kept + [0.1, 0.0, 0.0])[0]  # its inflation moved with it
    assert not dut.is_occupied(lost)[0]  # left the window: unknown, free
    assert dut.occupied.sum() == 1
    expected = dilate_by_hand(dut.occupied, 1)
    np.testing.assert_array_equal(
        between_ground_and_ceiling(dut), between_ground_and_ceiling(dut, expected)
    )


def test_queries_outside_the_window(config):
    dut = VoxelMap(config, center=(0.0, 0.0))
    points = [[10.0, 0.0, 1.0], [0.0, 0.0, -0.5], [0.0, 0.0, 2.95], [0.0, 0.0, 1.0]]
    # Outside in x/y: unknown (free); below the ground or above the ceiling: occupied.
    np.testing.assert_array_equal(dut.is_occupied(points), [False, True, True, False])


def test_bad_inputs_raise_clear_errors(config):
    dut = VoxelMap(config)
    with pytest.raises(ValueError, match=r"depth must have shape \(48, 64\)"):
        dut.insert_depth(np.zeros((48, 63)), camera_pose(), CAMERA)
    with pytest.raises(ValueError, match="X_WC"):
        dut.insert_depth(wall_depth(1.0), np.eye(3), CAMERA)
    with pytest.raises(ValueError, match="free_stride"):
        VoxelMapConfig(stride=4, free_stride=6)
    with pytest.raises(ValueError, match="probability_hit"):
        VoxelMapConfig(probability_hit=1.2)
    with pytest.raises(ValueError, match="lacks fx"):
        CameraIntrinsics.of(type("Camera", (), {"width": 4, "height": 3})())
    for name, value in itertools.product(("resolution", "window_size"), (0.0, -1.0)):
        with pytest.raises(ValueError, match=name):
            VoxelMapConfig(**{name: value})


@pytest.mark.parametrize("inflation", [0.0, 0.099, 0.25])
def test_scrolling_moves_the_inflation_as_dilating_from_scratch_would(config, inflation):
    config = dataclasses.replace(config, inflation=inflation)
    dut = VoxelMap(config, center=(0.0, 0.0))
    rng = np.random.default_rng(1)
    dut.mark_occupied(rng.uniform([-4.0, -4.0, -0.1], [4.0, 4.0, 3.0], (400, 3)))

    # Steps along x, y and both, either way, and one past the window (a fresh map).
    def check() -> None:
        expected = voxel_map._dilate(dut._occupied, config.inflation_voxels) | dut._border
        np.testing.assert_array_equal(dut.inflated, expected)

    for center in [(1.2, 0.0), (1.2, -1.7), (-0.3, 0.4), (2.0, 3.0), (-9.0, 0.0)]:
        assert dut.recenter(center)
        check()
        dut.mark_occupied(rng.uniform([-4.0, -4.0, 0.0], [4.0, 4.0, 2.9], (50, 3)) + [*center, 0])
        check()
