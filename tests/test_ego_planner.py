"""Ego-Planner decoder: boundary conditions, obstacle avoidance, exact IFT gradients."""

import pickle

import numpy as np
import pytest
import torch

from lflh_drake import bspline
from lflh_drake.ego_planner import (
    EgoPlanner,
    EgoPlannerConfig,
    EllipsoidObstacles,
    ego_plan,
    plan_targets,
)
from lflh_drake.geometry import Obstacles2D


@pytest.fixture(scope="module")
def planner_2d() -> EgoPlanner:
    return EgoPlanner(EgoPlannerConfig(dim=2, num_threads=1))


@pytest.fixture(scope="module")
def planner_3d() -> EgoPlanner:
    return EgoPlanner(EgoPlannerConfig(dim=3, num_threads=1))


def straight_start(batch: int, dim: int, speed: float = 1.2) -> np.ndarray:
    start = np.zeros((batch, 3, dim))
    start[:, 1, 0] = speed
    return start


def no_obstacles(planner: EgoPlanner, batch: int) -> tuple[np.ndarray, ...]:
    shape = (batch, planner.config.num_obstacles, planner.config.dim)
    return np.zeros(shape), np.ones(shape), np.zeros(shape[:2])


def distance_to_segment(points: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distance of points (T, D) to the segment from the origin to ``end``."""
    along = np.clip(points @ end / (end @ end), 0.0, 1.0)
    return np.linalg.norm(points - along[:, None] * end, axis=1)


def test_no_obstacle_plan_meets_start_state_and_goal(planner_2d):
    rng = np.random.default_rng(0)
    start = straight_start(5, 2) + np.concatenate(
        [np.zeros((5, 1, 2)), rng.normal(0.0, 0.5, (5, 2, 2))], axis=1
    )
    goal = np.column_stack([rng.uniform(1.0, 3.0, 5), rng.normal(0.0, 0.5, 5)])
    solution = planner_2d.solve(start, goal, *no_obstacles(planner_2d, 5))
    assert solution.success.all()
    config = planner_2d.config
    acceleration = (
        bspline.sample_matrix(np.zeros(1), config.num_control_points, config.knot_span, 2)
        @ solution.control_points
    )
    np.testing.assert_allclose(solution.positions[:, 0], start[:, 0], atol=1e-12)
    np.testing.assert_allclose(solution.velocities[:, 0], start[:, 1], atol=1e-12)
    np.testing.assert_allclose(acceleration[:, 0], start[:, 2], atol=1e-9)
    np.testing.assert_allclose(solution.positions[:, -1], goal, atol=1e-12)
    assert solution.positions.shape == (5, 125, 2) and solution.velocities.shape == (5, 125, 2)


def test_no_obstacle_plan_is_straight_towards_a_straight_goal(planner_2d):
    start = straight_start(2, 2)
    goal = np.array([[3.0, 0.0], [3.0, 3.0 * np.tan(np.deg2rad(5.0))]])
    solution = planner_2d.solve(start, goal, *no_obstacles(planner_2d, 2))
    assert solution.success.all()
    np.testing.assert_allclose(solution.positions[0, :, 1], 0.0, atol=1e-12)
    # 5 degrees off the initial heading: one gentle bend, no overshoot, within 0.1 m of
    # the chord (a start along x must first fall below it).
    lateral = solution.positions[1, :, 1]
    assert np.all(np.diff(lateral) >= 0.0) and lateral.max() <= goal[1, 1] + 1e-12
    assert np.all(np.diff(solution.positions[1, :, 0]) > 0.0)
    assert distance_to_segment(solution.positions[1], goal[1]).max() < 0.1
    # Within the limits the feasibility hinges are flat, so this is the minimum-jerk plan.
    np.testing.assert_allclose(
        solution.control_points, planner_2d.no_obstacle_control_points(start, goal), atol=1e-6
    )


def test_an_obstacle_on_the_line_bends_the_plan_to_about_the_clearance(planner_2d):
    start, goal = straight_start(1, 2, speed=1.5), np.array([[3.0, 0.0]])
    # Slightly above the line, so the plan has a side to go to: below.
    centers = np.array([[[1.5, 0.05]]])
    semi_axes = np.full((1, 1, 2), 0.3)
    straight = planner_2d.solve(start, goal, centers, semi_axes, np.zeros((1, 1)))
    bent = planner_2d.solve(start, goal, centers, semi_axes, np.ones((1, 1)))
    assert bent.success.all()
    surface_distance = np.linalg.norm(bent.positions[0] - centers[0, 0], axis=1).min() - 0.3
    assert np.linalg.norm(straight.positions[0] - centers[0, 0], axis=1).min() < 0.3
    assert 0.3 < surface_distance < 0.6  # clearance 0.5 m at the control points
    assert bent.positions[0, 62, 1] < -0.5
    np.testing.assert_allclose(bent.positions[0, -1], goal[0], atol=1e-12)


def test_masked_and_padded_slots_change_nothing(planner_2d):
    start, goal = straight_start(1, 2), np.array([[2.5, 0.0]])
    free = planner_2d.solve(start, goal, *no_obstacles(planner_2d, 1))
    # One masked-out obstacle right on the path, given as 1 of the 10 slots.
    masked = planner_2d.solve(start, goal, np.array([[[1.0, 0.0]]]), np.zeros((1, 1, 2)), [[0]])
    np.testing.assert_allclose(masked.control_points, free.control_points, atol=1e-12)
    assert masked.success.all()


def random_problem(dim: int, batch: int, slots: int, seed: int) -> tuple[np.ndarray, ...]:
    """Start states, goals and obstacles, some across the plan, some short of it."""
    rng = np.random.default_rng(seed)
    start = straight_start(batch, dim, speed=1.5)
    start[:, 1:] += rng.normal(0.0, 0.3, (batch, 2, dim))
    goal = np.zeros((batch, dim))
    goal[:, 0] = 3.0
    goal[:, 1:] = rng.normal(0.0, 0.3, (batch, dim - 1))
    centers = np.zeros((batch, slots, dim))
    centers[..., 0] = rng.uniform(0.5, 2.5, (batch, slots))
    centers[..., 1:] = rng.uniform(-1.2, 1.2, (batch, slots, dim - 1))
    semi_axes = rng.uniform(0.2, 0.4, (batch, slots, dim))
    mask = np.ones((batch, slots))
    mask[:, -1] = 0.0
    return start, goal, centers, semi_axes, mask


def finite_difference_gradients(planner, inputs, weights, step=1e-6):
    """Central differences of L = <W_p, positions> + <W_v, velocities> per input entry."""

    def loss(arrays):
        solution = planner.solve(*arrays)
        assert solution.success.all()
        return np.sum(weights[0] * solution.positions, axis=(1, 2)) + np.sum(
            weights[1] * solution.velocities, axis=(1, 2)
        )

    gradients = []
    for k in range(4):  # start_state, goal, centers, semi_axes (samples are independent)
        gradient = np.zeros_like(inputs[k])
        for index in np.ndindex(inputs[k].shape[1:]):
            entry = (slice(None), *index)
            shifted = [list(inputs), list(inputs)]
            for sign, arrays in zip((1.0, -1.0), shifted, strict=True):
                arrays[k] = inputs[k].copy()
                arrays[k][entry] += sign * step
            gradient[entry] = (loss(shifted[0]) - loss(shifted[1])) / (2 * step)
        gradients.append(gradient)
    return gradients


@pytest.mark.parametrize("dim", [2, 3])
def test_ift_gradients_match_finite_differences(planner_2d, planner_3d, dim):
    planner = planner_2d if dim == 2 else planner_3d
    inputs = random_problem(dim, batch=2, slots=planner.config.num_obstacles, seed=dim)
    rng = np.random.default_rng(10 + dim)
    weights = rng.normal(size=(2, 2, 125, dim))
    solution = planner.solve(*inputs)
    assert solution.success.all()
    analytic = planner.input_gradients(solution, *inputs, weights[0], weights[1])
    numeric = finite_difference_gradients(planner, inputs, weights)
    for name, a, n in zip(
        ("start", "goal", "centers", "semi_axes"), analytic, numeric, strict=True
    ):
        scale = np.abs(n).max()
        assert np.abs(a - n).max() < 1e-6 * scale, name
    # The masked slot gets exactly zero; the others, touching the plan or not, do not.
    assert np.all(analytic[2][:, -1] == 0.0)


def test_obstacles_short_of_the_clearance_still_get_exact_gradients(planner_2d):
    start, goal = straight_start(1, 2, speed=1.5), np.array([[3.0, 0.0]])
    # Discs of radius 0.3 whose clearance zone (0.8 m) ends 0.05 m and 0.15 m short of the
    # obstacle-free straight plan: the hinge argument is negative, yet the softplus pulls.
    centers = np.array([[[1.0, 0.85], [2.0, -0.95]]])
    semi_axes = np.full((1, 2, 2), 0.3)
    mask = np.ones((1, 2))
    inputs = (start, goal, centers, semi_axes, mask)
    reference = planner_2d.no_obstacle_control_points(start, goal)
    assert np.abs(reference[..., 1]).max() < 1e-12  # the straight plan is y = 0
    weights = np.zeros((2, 1, 125, 2))
    weights[0, :, :, 1] = 1.0  # L = sum of lateral positions
    solution = planner_2d.solve(*inputs)
    analytic = planner_2d.input_gradients(solution, *inputs, weights[0], weights[1])
    numeric = finite_difference_gradients(planner_2d, inputs, weights)
    assert np.all(np.abs(analytic[2][0, :, 1]) > 1e-4)
    np.testing.assert_allclose(analytic[2], numeric[2], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(analytic[3], numeric[3], rtol=1e-6, atol=1e-9)


def test_torch_function_passes_gradcheck():
    planner = EgoPlanner(EgoPlannerConfig(num_obstacles=3, num_threads=1))
    start, goal, centers, semi_axes, mask = random_problem(2, batch=2, slots=3, seed=5)
    tensors = [torch.tensor(a, requires_grad=True) for a in (start, goal, centers, semi_axes)]

    def decoder(*args):
        positions, velocities, _ = ego_plan(planner, *args, torch.tensor(mask))
        return positions, velocities

    assert torch.autograd.gradcheck(decoder, tensors, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_torch_function_keeps_float32_and_zeroes_failed_samples():
    # Two iterations cannot converge with an obstacle in the way: a failed solve.
    planner = EgoPlanner(EgoPlannerConfig(num_obstacles=2, max_iterations=2, num_threads=1))
    start = torch.tensor(straight_start(2, 2, speed=1.5), dtype=torch.float32)
    goal = torch.tensor([[3.0, 0.0], [3.0, 0.0]])
    centers = torch.tensor([[[1.5, 0.1], [0.0, 0.0]], [[1.5, 3.0], [0.0, 0.0]]])
    centers.requires_grad_(True)
    semi_axes = torch.full((2, 2, 2), 0.3, requires_grad=True)
    mask = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    positions, velocities, valid = ego_plan(planner, start, goal, centers, semi_axes, mask)
    assert positions.dtype == torch.float32 and velocities.dtype == torch.float32
    assert valid.tolist() == [False, True]
    assert torch.isfinite(positions).all()
    # The failed sample returns the obstacle-free plan.
    free = planner.no_obstacle_control_points(start[:1].double().numpy(), goal[:1].numpy())
    np.testing.assert_allclose(positions[0].detach().numpy(), planner.sample(free)[0][0], atol=1e-5)
    (positions.sum() + velocities.sum()).backward()
    assert centers.grad.dtype == torch.float32 and semi_axes.grad.dtype == torch.float32
    assert torch.all(centers.grad[0] == 0.0) and torch.all(semi_axes.grad[0] == 0.0)
    assert torch.isfinite(centers.grad).all()


def test_a_saddle_is_reported_as_failed():
    # The scaled-ellipse distance is non-convex: with the obstacle centred on the line, the
    # symmetric path is a stationary point with a negative curvature sideways.
    planner = EgoPlanner(EgoPlannerConfig(collision_model="ellipse", num_threads=1))
    solution = planner.solve(
        straight_start(1, 2, speed=1.5),
        np.array([[3.0, 0.0]]),
        np.array([[[1.5, 0.0]]]),
        np.full((1, 1, 2), 0.3),
        np.ones((1, 1)),
    )
    assert not solution.success[0]
    assert np.isfinite(solution.positions).all()


@pytest.mark.parametrize("batch", [4, 5])
def test_threaded_map_gives_the_same_plans(planner_2d, batch):
    # Odd B on 2 threads: CasADi's threaded map of a solver goes wrong unless padded.
    inputs = random_problem(2, batch=batch, slots=10, seed=7)
    threaded = EgoPlanner(EgoPlannerConfig(num_threads=2)).solve(*inputs)
    serial = planner_2d.solve(*inputs)
    np.testing.assert_allclose(threaded.control_points, serial.control_points, atol=1e-9)
    assert (threaded.success == serial.success).all()
    assert (serial.iterations > 0).all() and (threaded.iterations == -1).all()


def test_bad_inputs_raise_clear_errors(planner_2d):
    start, goal, centers, semi_axes, mask = random_problem(2, batch=2, slots=10, seed=1)
    with pytest.raises(ValueError, match=r"start_state must have shape \(B, 3, 2\)"):
        planner_2d.solve(start[:, :2], goal, centers, semi_axes, mask)
    with pytest.raises(ValueError, match=r"goal must have shape \(2, 2\)"):
        planner_2d.solve(start, goal[:1], centers, semi_axes, mask)
    with pytest.raises(ValueError, match=r"semi_axes must have shape \(2, 10, 2\)"):
        planner_2d.solve(start, goal, centers, semi_axes[:, :3], mask)
    with pytest.raises(ValueError, match="11 obstacles"):
        planner_2d.solve(
            start, goal, *[np.concatenate([a, a[:, :1]], 1) for a in (centers, semi_axes, mask)]
        )
    with pytest.raises(ValueError, match="mask must hold only 0"):
        planner_2d.solve(start, goal, centers, semi_axes, mask * 0.5)
    with pytest.raises(ValueError, match="semi_axes of used obstacles must be > 0"):
        planner_2d.solve(start, goal, centers, -semi_axes, mask)
    with pytest.raises(ValueError, match="centers must be finite"):
        planner_2d.solve(start, goal, centers * np.nan, semi_axes, mask)
    with pytest.raises(ValueError, match="dim must be 2 or 3"):
        EgoPlannerConfig(dim=4)
    with pytest.raises(ValueError, match="collision_model"):
        EgoPlannerConfig(collision_model="sphere")


def test_plan_targets_by_hand():
    dt, n = 0.02, 125
    t = np.arange(n) * dt
    # A unicycle at v = 1 + 0.5 t on a constant turn rate 0.4 rad/s, heading 0 at t = 0.
    speed, omega = 1.0 + 0.5 * t, np.full(n, 0.4)
    yaw = 0.4 * t
    plans = np.stack([np.zeros(n), np.zeros(n), yaw, speed, omega], axis=1)[None]
    plans[0, :, 0] = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.cos(yaw[:-1]) * dt)])
    plans[0, :, 1] = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.sin(yaw[:-1]) * dt)])
    targets = plan_targets(plans, dt)
    np.testing.assert_allclose(targets.start_state[0, 0], [0.0, 0.0])
    np.testing.assert_allclose(targets.start_state[0, 1], [1.0, 0.0])
    # Tangential dv/dt = 0.5 along x, normal v omega = 0.4 along y.
    np.testing.assert_allclose(targets.start_state[0, 2], [0.5, 0.4], atol=1e-12)
    np.testing.assert_allclose(targets.goal[0], plans[0, -1, :2])
    np.testing.assert_allclose(
        targets.velocities[0], speed[:, None] * np.column_stack([np.cos(yaw), np.sin(yaw)])
    )
    with pytest.raises(ValueError, match=r"plans must have shape \(n, N, 5\)"):
        plan_targets(plans[..., :4])


def test_obstacle_sets_validate_and_pickle():
    obstacles = EllipsoidObstacles(np.array([[1.0, 2.0]]), np.array([[0.3, 0.2]]))
    copy = pickle.loads(pickle.dumps(obstacles))
    np.testing.assert_array_equal(copy.centers, obstacles.centers)
    assert copy.mask.tolist() == [True] and not copy.centers.flags.writeable
    assert len(EllipsoidObstacles.empty(3)) == 0 and EllipsoidObstacles.empty(3).dim == 3
    discs = EllipsoidObstacles.from_obstacles_2d(Obstacles2D.discs(np.zeros((2, 2)), 0.4))
    np.testing.assert_array_equal(discs.semi_axes, np.full((2, 2), 0.4))
    with pytest.raises(ValueError, match="rotations must be 0"):
        EllipsoidObstacles.from_obstacles_2d(
            Obstacles2D.ellipses(np.zeros((1, 2)), np.ones((1, 2)), np.array([0.3]))
        )
    with pytest.raises(ValueError, match=r"semi_axes must have shape \(1, 2\)"):
        EllipsoidObstacles(np.zeros((1, 2)), np.ones((2, 2)))
    with pytest.raises(ValueError, match="mask must be a bool array"):
        EllipsoidObstacles(np.zeros((1, 2)), np.ones((1, 2)), np.ones(1))
