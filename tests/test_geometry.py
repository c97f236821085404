"""Ray casting, obstacle sets and distances against hand computations and invariants."""

import copy
import pickle

import numpy as np
import pytest

from lflh_drake import geometry
from lflh_drake.geometry import (
    Obstacles2D,
    add_range_noise,
    cast_rays,
    scan_from_pose,
    sensor_pose,
    signed_distance_to_obstacles,
)
from lflh_drake.robots import JACKAL, LidarConfig

BEAMS = JACKAL.lidar.beam_angles
RANGE_MIN, RANGE_MAX = 0.1, 30.0


def cast(p_WS, yaw_WS, centers, semi_axes, rotations=None, mask=None, beam_angles=BEAMS):
    return cast_rays(
        p_WS,
        yaw_WS,
        beam_angles,
        centers,
        semi_axes,
        rotations,
        mask,
        range_min=RANGE_MIN,
        range_max=RANGE_MAX,
    )


def reference_ranges(p_WS, yaw_WS, beam_angles, centers, semi_axes, rotations):
    """Textbook ray-ellipse intersection, one beam and one ellipse at a time."""
    ranges = []
    for theta in beam_angles:
        direction = np.array([np.cos(yaw_WS + theta), np.sin(yaw_WS + theta)])
        nearest = RANGE_MAX
        for center, (a, b), rotation in zip(centers, semi_axes, rotations, strict=True):
            R_WE = np.array(
                [[np.cos(rotation), -np.sin(rotation)], [np.sin(rotation), np.cos(rotation)]]
            )
            origin = R_WE.T @ (p_WS - center) / (a, b)
            step = R_WE.T @ direction / (a, b)
            qa, qb, qc = step @ step, 2.0 * origin @ step, origin @ origin - 1.0
            if qc < 0.0:
                return np.full(len(beam_angles), RANGE_MIN)
            discriminant = qb * qb - 4.0 * qa * qc
            if discriminant >= 0.0:
                root = (-qb - np.sqrt(discriminant)) / (2.0 * qa)
                if root > 0.0:
                    nearest = min(nearest, root)
        ranges.append(nearest)
    return np.clip(ranges, RANGE_MIN, RANGE_MAX)


def random_ellipses(rng, shape):
    centers = rng.uniform(-6.0, 6.0, (*shape, 2))
    semi_axes = rng.uniform(0.05, 1.5, (*shape, 2))
    rotations = rng.uniform(-np.pi, np.pi, shape)
    return centers, semi_axes, rotations


def beam_index(angle):
    return int(np.argmin(np.abs(BEAMS - angle)))


def disc_range(distance, radius, theta):
    """Range along a beam at theta to the line towards a disc's centre, by hand."""
    return distance * np.cos(theta) - np.sqrt(radius**2 - distance**2 * np.sin(theta) ** 2)


def test_disc_straight_ahead_hand_computation():
    # One beam along x: the disc's near side at d - r.
    ranges = cast_rays(
        [1.0, 2.0], 0.0, [0.0], [[5.0, 2.0]], [[0.5, 0.5]], range_min=0.1, range_max=30.0
    )
    np.testing.assert_allclose(ranges, [3.5], rtol=1e-12)


def test_disc_off_axis_beam_hand_computation():
    # A beam at angle theta to a disc's centre at distance d enters at
    # d cos(theta) - sqrt(r^2 - d^2 sin^2(theta)).
    d, r, theta = 4.0, 1.0, 0.2
    expected = d * np.cos(theta) - np.sqrt(r**2 - d**2 * np.sin(theta) ** 2)
    ranges = cast_rays(
        [0.0, 0.0], 0.3, [theta - 0.3], [[d, 0.0]], [[r, r]], range_min=0.1, range_max=30.0
    )
    np.testing.assert_allclose(ranges, [expected], rtol=1e-12)


def test_scan_from_pose_applies_sensor_offset():
    # 721 beams put one exactly at 0 rad. The sensor is 0.055 m ahead of the body origin.
    lidar = LidarConfig(num_beams=721)
    obstacles = Obstacles2D.discs([[0.0, 3.0]], 0.5)
    scan = scan_from_pose(np.array([0.0, 0.0, np.pi / 2]), lidar, obstacles)
    assert scan.shape == (721,)
    assert lidar.beam_angles[360] == 0.0
    np.testing.assert_allclose(scan[360], 3.0 - 0.5 - 0.055, rtol=1e-12)
    assert scan.min() == scan[360]


def test_sensor_pose_hand_computation():
    p_WS, yaw = sensor_pose(np.array([1.0, 2.0, np.pi / 2]), np.array([0.5, 0.1]))
    np.testing.assert_allclose(p_WS, [1.0 - 0.1, 2.0 + 0.5], atol=1e-15)
    assert yaw == np.pi / 2
    p_WS, yaw = sensor_pose(np.zeros((4, 3)), np.array([0.5, 0.0]))
    assert p_WS.shape == (4, 2) and yaw.shape == (4,)


def test_ellipse_with_equal_semi_axes_equals_disc():
    rng = np.random.default_rng(1)
    centers = rng.uniform(-5.0, 5.0, (12, 2))
    radii = rng.uniform(0.1, 1.0, 12)
    discs = Obstacles2D.discs(centers, radii)
    as_ellipses = Obstacles2D.ellipses(centers, np.stack([radii, radii], 1), rng.uniform(-3, 3, 12))
    p_WS = np.array([0.3, -0.2])
    np.testing.assert_allclose(
        cast(p_WS, 0.7, as_ellipses.centers, as_ellipses.semi_axes, as_ellipses.rotations),
        cast(p_WS, 0.7, discs.centers, discs.semi_axes, discs.rotations),
        rtol=1e-12,
    )


@pytest.mark.parametrize(
    "rotation, expected",
    [
        (0.0, 5.0 - 2.0),  # end-on: the tip of the long axis
        (np.pi / 2, 5.0 - 0.1),  # side-on: the flank
        # At 45 deg the x axis crosses where (x - 5)^2 / 2 (1/a^2 + 1/b^2) = 1.
        (np.pi / 4, 5.0 - np.sqrt(2.0 / (1.0 / 2.0**2 + 1.0 / 0.1**2))),
    ],
)
def test_rotated_thin_ellipse_hand_computation(rotation, expected):
    ranges = cast_rays(
        [0.0, 0.0],
        0.0,
        [0.0],
        [[5.0, 0.0]],
        [[2.0, 0.1]],
        [rotation],
        range_min=0.1,
        range_max=30.0,
    )
    np.testing.assert_allclose(ranges, [expected], rtol=1e-12)


def test_matches_reference_on_random_scenes():
    rng = np.random.default_rng(2)
    beams = np.linspace(-np.pi, np.pi, 61)
    for _ in range(20):
        centers, semi_axes, rotations = random_ellipses(rng, (6,))
        p_WS, yaw = rng.uniform(-6.0, 6.0, 2), rng.uniform(-7.0, 7.0)
        np.testing.assert_allclose(
            cast(p_WS, yaw, centers, semi_axes, rotations, beam_angles=beams),
            reference_ranges(p_WS, yaw, beams, centers, semi_axes, rotations),
            rtol=1e-10,
            atol=1e-12,
        )


def test_no_hit_returns_range_max():
    assert np.all(cast([0.0, 0.0], 0.0, np.zeros((0, 2)), np.zeros((0, 2))) == RANGE_MAX)
    # Beyond range_max, and behind the sensor (in the 90 deg blind spot).
    far_and_behind = np.array([[40.0, 0.0], [-3.0, 0.0]])
    ranges = cast([0.0, 0.0], 0.0, far_and_behind, np.full((2, 2), 0.5))
    assert np.all(ranges == RANGE_MAX)


def test_span_and_beam_order_right_to_left():
    obstacles = np.array([[0.0, 3.0], [0.0, -3.0], [3.0, 0.0]])  # left, right, ahead
    for k, angle in enumerate([np.pi / 2, -np.pi / 2, 0.0]):
        ranges = cast([0.0, 0.0], 0.0, obstacles[k : k + 1], [[0.3, 0.3]])
        hit = np.flatnonzero(ranges < RANGE_MAX)
        assert abs(beam_index(angle) - hit.mean()) < 1.0
        nearest = beam_index(angle)
        np.testing.assert_allclose(
            ranges[nearest], disc_range(3.0, 0.3, BEAMS[nearest] - angle), rtol=1e-12
        )
    # The left obstacle shows on high-index beams (beam 0 points 135 deg to the right).
    left = cast([0.0, 0.0], 0.0, obstacles[:1], [[0.3, 0.3]])
    assert np.all(np.flatnonzero(left < RANGE_MAX) > 500)
    # Obstacles just inside either end of the 270 deg span are seen by the end beams.
    at_ends = 3.0 * np.array([[np.cos(2.35), np.sin(2.35)], [np.cos(-2.35), np.sin(-2.35)]])
    ends = cast([0.0, 0.0], 0.0, at_ends, np.full((2, 2), 0.1))
    assert ends[0] < RANGE_MAX and ends[-1] < RANGE_MAX


def test_window_wraps_past_one_turn():
    # A full-turn scanner with beams at both -pi and pi: an obstacle straight behind
    # straddles the end of the beam list and must be seen by the first and last beams.
    beams = np.linspace(-np.pi, np.pi, 361)
    ranges = cast([0.0, 0.0], 0.0, [[-3.0, 0.0]], [[0.5, 0.5]], beam_angles=beams)
    np.testing.assert_allclose(ranges[[0, -1]], [2.5, 2.5], rtol=1e-12)
    assert ranges[1] < RANGE_MAX and ranges[-2] < RANGE_MAX
    assert np.all(ranges[20:-20] == RANGE_MAX)


def test_batched_equals_loop_of_single_scans():
    rng = np.random.default_rng(3)
    p_WS, yaw = rng.uniform(-4.0, 4.0, (7, 2)), rng.uniform(-4.0, 4.0, 7)
    shared = random_ellipses(rng, (9,))
    batched = cast(p_WS, yaw, *shared)
    assert batched.shape == (7, len(BEAMS))
    for b in range(7):
        np.testing.assert_array_equal(batched[b], cast(p_WS[b], yaw[b], *shared))
    per_scan = random_ellipses(rng, (7, 4))
    batched = cast(p_WS, yaw, *per_scan)
    for b in range(7):
        single = cast(p_WS[b], yaw[b], *(array[b] for array in per_scan))
        np.testing.assert_array_equal(batched[b], single)


def test_per_scan_obstacles_with_mask_ignore_padding():
    rng = np.random.default_rng(4)
    centers, semi_axes, rotations = random_ellipses(rng, (5, 6))
    mask = rng.random((5, 6)) < 0.5
    # Padding slots may hold anything, zeros and NaN included.
    centers[~mask], semi_axes[~mask], rotations[~mask] = np.nan, 0.0, np.nan
    p_WS, yaw = rng.uniform(-4.0, 4.0, (5, 2)), rng.uniform(-4.0, 4.0, 5)
    ranges = cast(p_WS, yaw, centers, semi_axes, rotations, mask)
    for b in range(5):
        keep = mask[b]
        expected = cast(p_WS[b], yaw[b], centers[b, keep], semi_axes[b, keep], rotations[b, keep])
        np.testing.assert_array_equal(ranges[b], expected)


def test_shared_obstacles_with_per_scan_mask():
    centers, semi_axes = np.array([[2.0, 0.0], [4.0, 0.0]]), np.full((2, 2), 0.5)
    mask = np.array([[True, True], [False, True], [False, False]])
    ranges = cast([0.0, 0.0], 0.0, centers, semi_axes, mask=mask)
    ahead = beam_index(0.0)
    theta = BEAMS[ahead]
    np.testing.assert_allclose(
        ranges[:, ahead],
        [disc_range(2.0, 0.5, theta), disc_range(4.0, 0.5, theta), RANGE_MAX],
        rtol=1e-12,
    )


def test_sensor_inside_obstacle_returns_range_min():
    ranges = cast([0.1, 0.0], 0.0, [[0.0, 0.0], [5.0, 0.0]], [[1.0, 0.3], [0.5, 0.5]])
    assert np.all(ranges == RANGE_MIN)
    # Only the scan whose origin is inside is blinded.
    batched = cast([[0.1, 0.0], [-3.0, 0.0]], [0.0, 0.0], [[0.0, 0.0]], [[1.0, 1.0]])
    assert np.all(batched[0] == RANGE_MIN)
    ahead = beam_index(0.0)
    np.testing.assert_allclose(batched[1, ahead], disc_range(3.0, 1.0, BEAMS[ahead]), rtol=1e-12)


def test_hits_nearer_than_range_min_are_clipped():
    ranges = cast_rays(
        [0.0, 0.0], 0.0, [0.0], [[0.55, 0.0]], [[0.5, 0.5]], range_min=0.1, range_max=30.0
    )
    np.testing.assert_array_equal(ranges, [0.1])


def test_nearest_of_overlapping_obstacles_wins():
    ranges = cast_rays(
        [0.0, 0.0],
        0.0,
        [0.0],
        [[5.0, 0.0], [3.0, 0.0], [4.0, 0.0]],
        [[0.5, 0.5], [0.5, 0.5], [0.2, 2.0]],
        range_min=0.1,
        range_max=30.0,
    )
    np.testing.assert_allclose(ranges, [2.5], rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"p_WS": np.zeros(3)}, "p_WS"),
        ({"yaw_WS": np.zeros((2, 2))}, "yaw_WS"),
        ({"beam_angles": np.zeros((2, 2))}, "beam_angles"),
        ({"beam_angles": np.array([0.0, 0.0])}, "beam_angles"),
        ({"beam_angles": np.linspace(0.0, 7.0, 5)}, "beam_angles"),
        ({"centers": np.zeros((3, 3))}, "centers"),
        ({"semi_axes": np.ones((2, 2))}, "semi_axes"),
        ({"semi_axes": np.zeros((3, 2))}, "semi_axes"),
        ({"rotations": np.zeros(2)}, "rotations"),
        ({"mask": np.ones(3)}, "mask"),
        ({"mask": np.ones(4, dtype=bool)}, "mask"),
        ({"p_WS": np.zeros((4, 2)), "yaw_WS": np.zeros(5)}, "batch size"),
        ({"p_WS": np.array([np.nan, 0.0])}, "p_WS"),
        ({"range_min": 2.0, "range_max": 1.0}, "range_min"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(kwargs, name):
    arguments = {
        "p_WS": np.zeros(2),
        "yaw_WS": 0.0,
        "beam_angles": BEAMS,
        "centers": np.ones((3, 2)),
        "semi_axes": np.ones((3, 2)),
        "rotations": np.zeros(3),
        "mask": None,
        "range_min": 0.1,
        "range_max": 30.0,
    }
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=name):
        cast_rays(**arguments)


def test_obstacle_set_constructors_and_concatenate():
    discs = Obstacles2D.discs([[1.0, 2.0], [3.0, 4.0]], [0.5, 0.25])
    np.testing.assert_array_equal(discs.semi_axes, [[0.5, 0.5], [0.25, 0.25]])
    np.testing.assert_array_equal(discs.rotations, [0.0, 0.0])
    ellipses = Obstacles2D.ellipses([[0.0, 0.0]], [[2.0, 1.0]], [0.3])
    union = Obstacles2D.concatenate([discs, ellipses, Obstacles2D.empty()])
    assert len(union) == 3 and len(Obstacles2D.empty()) == 0
    np.testing.assert_array_equal(union.rotations, [0.0, 0.0, 0.3])
    assert len(Obstacles2D.concatenate([])) == 0
    with pytest.raises(ValueError):
        union.centers[0, 0] = 1.0  # read-only


def test_obstacle_set_survives_pickle_and_deepcopy():
    obstacles = Obstacles2D.ellipses([[1.0, 2.0]], [[2.0, 1.0]], [0.3])
    for copied in (pickle.loads(pickle.dumps(obstacles)), copy.deepcopy(obstacles)):
        np.testing.assert_array_equal(copied.centers, obstacles.centers)
        np.testing.assert_array_equal(copied.semi_axes, obstacles.semi_axes)
        np.testing.assert_array_equal(copied.rotations, obstacles.rotations)
        assert not copied.centers.flags.writeable


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: Obstacles2D.discs(np.zeros(2), 0.5), "centers"),
        (lambda: Obstacles2D.discs(np.zeros((2, 2)), [0.5, 0.5, 0.5]), "radii"),
        (lambda: Obstacles2D.discs(np.zeros((2, 2)), -0.5), "semi_axes"),
        (lambda: Obstacles2D.ellipses(np.zeros((2, 2)), np.ones((3, 2))), "semi_axes"),
        (lambda: Obstacles2D.ellipses(np.zeros((2, 2)), np.ones((2, 2)), [0.0]), "rotations"),
        (lambda: Obstacles2D.discs([[np.inf, 0.0]], 0.5), "centers"),
        (lambda: Obstacles2D.concatenate([np.zeros((2, 2))]), "obstacle_sets"),
    ],
)
def test_bad_obstacle_sets_raise_value_error(make, name):
    with pytest.raises(ValueError, match=name):
        make()


def test_range_noise_scales_unit_samples_and_spares_no_returns():
    lidar = LidarConfig(num_beams=4, noise_std=0.01)
    ranges = np.array([1.0, 0.1, 5.0, 30.0])
    noisy = add_range_noise(ranges, np.array([1.0, -2.0, -3.0, 0.5]), lidar)
    np.testing.assert_allclose(noisy, [1.01, 0.1, 4.97, 30.0], rtol=1e-12)
    with pytest.raises(ValueError, match="standard_normal"):
        add_range_noise(ranges, np.zeros(3), lidar)


def test_scan_from_pose_noise_comes_from_rng():
    lidar = LidarConfig(noise_std=0.01)
    obstacles = Obstacles2D.discs([[3.0, 0.0]], 1.0)
    X_WB = np.array([0.0, 0.0, 0.0])
    exact = scan_from_pose(X_WB, lidar, obstacles)
    noisy = scan_from_pose(X_WB, lidar, obstacles, np.random.default_rng(5))
    samples = np.random.default_rng(5).standard_normal(lidar.num_beams)
    np.testing.assert_array_equal(noisy, add_range_noise(exact, samples, lidar))
    assert np.any(noisy != exact)


def test_signed_distance_to_discs_is_exact():
    obstacles = Obstacles2D.discs([[0.0, 0.0], [10.0, 0.0]], [1.0, 2.0])
    points = np.array([[3.0, 4.0], [0.5, 0.0], [0.0, 0.0], [7.0, 0.0]])
    np.testing.assert_allclose(
        signed_distance_to_obstacles(points, obstacles), [4.0, -0.5, -1.0, 1.0], rtol=1e-12
    )
    assert np.all(signed_distance_to_obstacles(points, Obstacles2D.empty()) == np.inf)
    with pytest.raises(ValueError, match="points"):
        signed_distance_to_obstacles(np.zeros(2), obstacles)


def test_signed_distance_to_ellipse_exact_on_axes_and_conservative_outside():
    obstacles = Obstacles2D.ellipses([[1.0, 1.0]], [[3.0, 1.0]], [np.pi / 2])
    # The long axis points along W's y: vertices at (1, 4) and (1, -2), flanks at x = 0, 2.
    on_axes = np.array([[1.0, 6.0], [1.0, -3.0], [4.0, 1.0], [1.0, 1.0]])
    np.testing.assert_allclose(
        signed_distance_to_obstacles(on_axes, obstacles), [2.0, 1.0, 2.0, -1.0], rtol=1e-12
    )
    # Outside, the estimate never exceeds the distance to any boundary point.
    rng = np.random.default_rng(6)
    points = rng.uniform(-8.0, 10.0, (400, 2))
    angles = np.linspace(0.0, 2.0 * np.pi, 20000)
    boundary = np.stack([1.0 - np.sin(angles), 1.0 + 3.0 * np.cos(angles)], axis=1)
    sampled = np.linalg.norm(points[:, None] - boundary[None], axis=2).min(axis=1)
    estimate = signed_distance_to_obstacles(points, obstacles)
    outside = estimate > 0.0
    assert outside.sum() > 300
    assert np.all(estimate[outside] <= sampled[outside] + 1e-12)


def test_chunked_evaluation_matches_one_chunk(monkeypatch):
    rng = np.random.default_rng(7)
    p_WS, yaw = rng.uniform(-4.0, 4.0, (6, 2)), rng.uniform(-4.0, 4.0, 6)
    per_scan = random_ellipses(rng, (6, 5))
    whole = cast(p_WS, yaw, *per_scan)
    # Chunks of 7 elements split runs of beams and scans across chunks.
    monkeypatch.setattr(geometry, "_MAX_ELEMENTS_PER_CHUNK", 7)
    np.testing.assert_array_equal(cast(p_WS, yaw, *per_scan), whole)
