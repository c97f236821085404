"""Signed clearance to the 3D obstacles and their bounding cylinders, by hand."""

import numpy as np
import pytest

from lflh_drake.geometry3d import Obstacles3D, ring_capsules, sphere_clearance

NO_CYLINDERS, NO_CAPSULES, NO_ELLIPSOIDS = np.zeros((0, 5)), np.zeros((0, 7)), np.zeros((0, 6))


def only_cylinder(row) -> Obstacles3D:
    return Obstacles3D([row], NO_CAPSULES, NO_ELLIPSOIDS)


def only_capsule(row) -> Obstacles3D:
    return Obstacles3D(NO_CYLINDERS, [row], NO_ELLIPSOIDS)


def only_ellipsoid(row) -> Obstacles3D:
    return Obstacles3D(NO_CYLINDERS, NO_CAPSULES, [row])


def ellipsoid_surface(row, count: int = 400) -> np.ndarray:
    """A dense grid of points on an ellipsoid's surface."""
    theta, phi = np.meshgrid(np.linspace(0, np.pi, count), np.linspace(0, 2 * np.pi, 2 * count))
    unit = np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1
    )
    return (np.asarray(row[:3]) + unit * np.asarray(row[3:])).reshape(-1, 3)


def test_cylinder_side_cap_rim_and_inside():
    obstacles = only_cylinder([0.0, 0.0, 1.0, 0.0, 2.0])
    points = [[3, 0, 1], [0, 0, 5], [2, 0, 3], [0.5, 0, 1], [0, 0, 1.9], [0, -1, -0.5]]
    expected = [2.0, 3.0, np.sqrt(2.0), -0.5, -0.1, 0.5]
    np.testing.assert_allclose(sphere_clearance(np.array(points, float), obstacles), expected)


def test_capsule_side_ends_and_inside():
    obstacles = only_capsule([0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.5])
    points = [[1, 1, 0], [-1, 0, 0], [3, 0, 1], [1, 0.2, 0], [1, 0, -0.5]]
    expected = [0.5, 0.5, np.sqrt(2.0) - 0.5, -0.3, 0.0]
    np.testing.assert_allclose(
        sphere_clearance(np.array(points, float), obstacles), expected, atol=1e-15
    )


def test_ground_and_the_nearest_obstacle_wins():
    obstacles = Obstacles3D(
        [[5.0, 0.0, 0.5, 0.0, 3.0]], [[0.0, 0.0, 3.0, 0.0, 1.0, 3.0, 0.1]], NO_ELLIPSOIDS, 0.0
    )
    points = np.array([[0.0, -5.0, 0.4], [4.0, 0.0, 1.0], [0.0, 0.5, 2.5]])
    np.testing.assert_allclose(sphere_clearance(points, obstacles), [0.4, 0.5, 0.4])
    assert np.all(sphere_clearance(points, Obstacles3D.empty()) == np.inf)


def test_ellipsoid_on_its_axes_and_as_a_sphere():
    sphere = only_ellipsoid([1.0, 2.0, 3.0, 0.7, 0.7, 0.7])
    rng = np.random.default_rng(0)
    points = rng.uniform(-3, 5, (50, 3))
    np.testing.assert_allclose(
        sphere_clearance(points, sphere), np.linalg.norm(points - [1, 2, 3], axis=1) - 0.7
    )
    prolate = only_ellipsoid([0.0, 0.0, 0.0, 2.0, 1.0, 0.5])
    np.testing.assert_allclose(
        sphere_clearance(np.array([[5.0, 0, 0], [0, -4.0, 0], [0, 0, 1.5]]), prolate),
        [3.0, 3.0, 1.0],
    )


def test_ellipsoid_distance_outside_against_dense_surface_samples():
    row = [0.5, -0.2, 1.0, 1.5, 0.4, 0.8]
    obstacles = only_ellipsoid(row)
    rng = np.random.default_rng(1)
    points = np.asarray(row[:3]) + rng.uniform(-3, 3, (40, 3))
    points = points[np.sum(((points - row[:3]) / row[3:]) ** 2, axis=1) > 1.0]
    surface = ellipsoid_surface(row)
    brute = np.array([np.linalg.norm(surface - p, axis=1).min() for p in points])
    clearance = sphere_clearance(points, obstacles)
    # Samples are ~1 cm apart: the true distance is at most the sampled one and close to it.
    assert np.all(clearance <= brute + 1e-12)
    np.testing.assert_allclose(clearance, brute, atol=2e-4)


def test_ellipsoid_inside_is_a_negative_bound_of_the_depth():
    row = [0.0, 0.0, 0.0, 1.5, 0.4, 0.8]
    rng = np.random.default_rng(2)
    points = rng.uniform(-1, 1, (200, 3)) * row[3:]
    points = points[np.sum((points / row[3:]) ** 2, axis=1) < 1.0]
    surface = ellipsoid_surface(row)
    depth = np.array([np.linalg.norm(surface - p, axis=1).min() for p in points])
    clearance = sphere_clearance(points, only_ellipsoid(row))
    assert np.all(clearance < 0.0)
    assert np.all(clearance >= -depth - 1e-12)


def test_clearance_is_one_lipschitz_with_unit_gradient_outside():
    rng = np.random.default_rng(3)
    obstacles = Obstacles3D(
        [[0.0, 0.0, 0.5, 0.0, 2.0]],
        ring_capsules(np.array([3.0, 0.0, 1.5]), 0.4, 0.9, 0.8, 0.05),
        [[-3.0, 1.0, 1.0, 1.2, 0.5, 0.7]],
    )
    points = rng.uniform([-5, -3, 0], [5, 3, 3], (300, 3))
    points = points[sphere_clearance(points, obstacles) > 0.05]
    step = 1e-6
    gradient = np.stack(
        [
            (
                sphere_clearance(points + step * e, obstacles)
                - sphere_clearance(points - step * e, obstacles)
            )
            / (2 * step)
            for e in np.eye(3)
        ],
        axis=1,
    )
    np.testing.assert_allclose(np.linalg.norm(gradient, axis=1), 1.0, atol=1e-4)


def test_bounding_cylinders_contain_every_kind():
    rng = np.random.default_rng(4)
    capsules = np.column_stack([rng.uniform(-2, 2, (20, 6)), rng.uniform(0.05, 0.3, 20)])
    ellipsoids = np.column_stack([rng.uniform(-2, 2, (20, 3)), rng.uniform(0.1, 1.0, (20, 3))])
    cylinders = np.array([[1.0, 2.0, 0.3, -0.5, 2.0]])
    obstacles = Obstacles3D(cylinders, capsules, ellipsoids)
    bounds = obstacles.bounding_cylinders
    assert bounds.shape == (41, 5)
    np.testing.assert_array_equal(bounds[0], cylinders[0])
    for k, row in enumerate(capsules):
        # Points on the capsule's surface: along the axis, then out by the radius.
        s = rng.uniform(0, 1, 500)[:, None]
        normal = rng.normal(size=(500, 3))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        points = row[:3] + s * (row[3:6] - row[:3]) + row[6] * normal
        inside_bounds(points, bounds[1 + k])
    for k, row in enumerate(ellipsoids):
        inside_bounds(ellipsoid_surface(row, 40), bounds[21 + k])


def inside_bounds(points: np.ndarray, bound: np.ndarray) -> None:
    radial = np.hypot(points[:, 0] - bound[0], points[:, 1] - bound[1])
    assert np.all(radial <= bound[2] + 1e-12)
    assert np.all((points[:, 2] >= bound[3] - 1e-12) & (points[:, 2] <= bound[4] + 1e-12))


def test_bad_points_shape():
    with pytest.raises(ValueError, match=r"\(P, 3\)"):
        sphere_clearance(np.zeros(3), Obstacles3D.empty())
