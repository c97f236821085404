"""The decoder's exact ellipse distance and its stiffness: distances against brute force
and the nearest-point conditions, IFT gradients against finite differences, and re-plans
that keep their safety distance."""

import casadi as ca
import numpy as np
import pytest
import torch

from lflh_drake.ego_planner import (
    COLLISION_MODELS,
    EgoPlanner,
    EgoPlannerConfig,
    ego_plan,
    ellipse_signed_distance,
)
from lflh_drake.hallucination import commands
from lflh_drake.hallucination.setups import HALLUCINATION_DECODER, QUADROTOR_DECODER


def torch_distance(q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(n,) distances of points q (n, D) to the ellipse with semi-axes s (n, D)."""
    q, s = torch.as_tensor(q), torch.as_tensor(s)
    return ellipse_signed_distance(
        list(q.unbind(-1)), list(s.unbind(-1)), torch.sqrt, torch.maximum
    ).numpy()


def outline_distance(q: np.ndarray, s: np.ndarray, count: int = 200_000) -> float:
    """Brute force: the nearest of ``count`` outline points of a 2D ellipse, signed."""
    angle = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    outline = np.stack([s[0] * np.cos(angle), s[1] * np.sin(angle)], axis=1)
    distance = np.linalg.norm(outline - q, axis=1).min()
    return -distance if np.sum((q / s) ** 2) < 1.0 else distance


def test_2d_distance_matches_the_nearest_outline_point():
    rng = np.random.default_rng(0)
    semi_axes = rng.uniform(0.15, 0.6, (150, 2))  # aspect ratios up to 4
    points = rng.uniform(-1.5, 1.5, (150, 2))
    inside = np.sum((points / semi_axes) ** 2, axis=1) < 1.0
    # Inside, as far as half the minor semi-axis (deeper, the medial axis is near).
    keep = ~inside | (np.sum((points / semi_axes) ** 2, axis=1) > 0.5**2)
    expected = np.array([outline_distance(q, s) for q, s in zip(points, semi_axes, strict=True)])
    # 200k outline points on a 0.6 m ellipse are 2e-5 m apart: brute force errs ~1e-10 m.
    np.testing.assert_allclose(torch_distance(points, semi_axes)[keep], expected[keep], atol=1e-8)
    assert inside[keep].any()


@pytest.mark.parametrize("dim", [2, 3])
def test_the_nearest_point_lies_on_the_surface(dim):
    # Any x = s^2 q / (t + s^2) has q - x along the normal x / s^2; the distance fixes t
    # (|q - x| = |t| |q / (t + s^2)| is monotone in t), and that x must be on the
    # surface, |x / s| = 1, at the distance returned.
    rng = np.random.default_rng(dim)
    semi_axes = rng.uniform(0.2, 0.6, (200, dim))
    points = rng.uniform(-1.5, 1.5, (200, dim))
    keep = np.sum((points / semi_axes) ** 2, axis=1) > 0.7**2  # outside or shallow inside
    points, semi_axes = points[keep], semi_axes[keep]
    distance = torch_distance(points, semi_axes)
    t = np.array(
        [_multiplier(q, s, d) for q, s, d in zip(points, semi_axes, distance, strict=True)]
    )
    nearest = semi_axes**2 * points / (t[:, None] + semi_axes**2)
    np.testing.assert_allclose(np.sum((nearest / semi_axes) ** 2, axis=1), 1.0, atol=1e-8)
    np.testing.assert_allclose(
        np.linalg.norm(points - nearest, axis=1), np.abs(distance), atol=1e-8
    )
    assert (distance < 0.0).any() and (distance > 0.0).any()
    # Spheres: the distance is |q| - r.
    radius = semi_axes[:, :1].repeat(dim, axis=1)
    np.testing.assert_allclose(
        torch_distance(points, radius), np.linalg.norm(points, axis=1) - radius[:, 0], atol=1e-8
    )


def _multiplier(q: np.ndarray, s: np.ndarray, distance: float) -> float:
    """t > -min s^2 with t |q / (t + s^2)| = distance (monotone in t: bisection)."""
    low, high = -(s.min() ** 2) * (1.0 - 1e-12), 10.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        if mid * np.linalg.norm(q / (mid + s**2)) < distance:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def test_deep_inside_the_distance_is_finite_and_negative():
    # On an elongated ellipse's major axis near the centre, the start lies right of the
    # root (it hugs the pole): without the halfway guard a step passed the pole (NaN).
    rng = np.random.default_rng(5)
    semi_axes = np.column_stack([rng.uniform(0.03, 0.15, 500), rng.uniform(0.2, 0.6, 500)])
    points = np.column_stack(
        [rng.uniform(-1e-4, 1e-4, 500), rng.uniform(-0.5, 0.5, 500) * semi_axes[:, 1]]
    )
    distance = torch_distance(points, semi_axes)
    assert np.all(np.isfinite(distance)) and np.all(distance < 0.0)
    # Never deeper than the nearest point on the minor axis' ends or the major axis' ends.
    assert np.all(-distance <= semi_axes[:, 0] + 1e-6)


def test_casadi_and_torch_agree():
    q, s = ca.SX.sym("q", 2), ca.SX.sym("s", 2)
    distance = ca.Function(
        "d", [q, s], [ellipse_signed_distance([q[0], q[1]], [s[0], s[1]], ca.sqrt, ca.fmax)]
    )
    rng = np.random.default_rng(3)
    points, axes = rng.uniform(-1.0, 1.0, (20, 2)), rng.uniform(0.2, 0.5, (20, 2))
    expected = torch_distance(points, axes)
    actual = [float(distance(p, a)) for p, a in zip(points, axes, strict=True)]
    np.testing.assert_allclose(actual, expected, rtol=1e-13, atol=1e-14)


def straight_start(batch: int, speed: float = 1.5) -> np.ndarray:
    start = np.zeros((batch, 3, 2))
    start[:, 1, 0] = speed
    return start


def obstacle_problem(batch: int, seed: int) -> tuple[np.ndarray, ...]:
    """Straight starts toward x = 3 m, three ellipses near the line (one masked out)."""
    rng = np.random.default_rng(seed)
    start = straight_start(batch)
    start[:, 1:] += rng.normal(0.0, 0.2, (batch, 2, 2))
    goal = np.column_stack([np.full(batch, 3.0), rng.normal(0.0, 0.2, batch)])
    centers = np.stack(
        [
            rng.uniform(0.7, 2.3, (batch, 3)),
            rng.choice([-1.0, 1.0], (batch, 3)) * rng.uniform(0.35, 0.8, (batch, 3)),
        ],
        axis=-1,
    )
    semi_axes = rng.uniform(0.2, 0.45, (batch, 3, 2))
    mask = np.array([[1.0, 1.0, 0.0]] * batch)
    return start, goal, centers, semi_axes, mask


def test_exact_decoder_gradients_match_finite_differences():
    planner = EgoPlanner(
        EgoPlannerConfig(
            collision_model="exact",
            num_obstacles=3,
            clearance=0.6,
            collision_weight=5.0,
            num_threads=1,
        )
    )
    inputs = obstacle_problem(batch=2, seed=1)
    solution = planner.solve(*inputs)
    assert solution.success.all()
    rng = np.random.default_rng(2)
    weights = rng.normal(size=(2, 2, 125, 2))
    analytic = planner.input_gradients(solution, *inputs, weights[0], weights[1])

    def loss(arrays):
        solved = planner.solve(*arrays)
        assert solved.success.all()
        return np.sum(weights[0] * solved.positions, axis=(1, 2)) + np.sum(
            weights[1] * solved.velocities, axis=(1, 2)
        )

    step = 1e-6
    for k, name in zip((2, 3, 0), ("centers", "semi_axes", "start"), strict=True):
        numeric = np.zeros_like(inputs[k])
        for index in np.ndindex(inputs[k].shape[1:]):
            arrays = [list(inputs), list(inputs)]
            for sign, shifted in zip((1.0, -1.0), arrays, strict=True):
                shifted[k] = inputs[k].copy()
                shifted[k][(slice(None), *index)] += sign * step
            numeric[(slice(None), *index)] = (loss(arrays[0]) - loss(arrays[1])) / (2 * step)
        scale = np.abs(numeric).max()
        assert scale > 1e-3, name  # the obstacles do bend the plans
        assert np.abs(analytic[k] - numeric).max() < 1e-5 * scale, name
    assert np.all(analytic[2][:, -1] == 0.0)  # the masked slot


def test_exact_decoder_through_torch_passes_gradcheck():
    planner = EgoPlanner(
        EgoPlannerConfig(collision_model="exact", num_obstacles=3, clearance=0.6, num_threads=1)
    )
    start, goal, centers, semi_axes, mask = obstacle_problem(batch=1, seed=4)
    tensors = [torch.tensor(a, requires_grad=True) for a in (centers, semi_axes)]

    def decoder(centers, semi_axes):
        positions, velocities, valid = ego_plan(
            planner, torch.tensor(start), torch.tensor(goal), centers, semi_axes, torch.tensor(mask)
        )
        assert valid.all()
        return positions, velocities

    assert torch.autograd.gradcheck(decoder, tensors, eps=1e-6, atol=1e-6, rtol=1e-4)


def nearest_surface_distance(positions: np.ndarray, center: np.ndarray, radius: float) -> float:
    return float(np.linalg.norm(positions - center, axis=1).min() - radius)


@pytest.mark.parametrize("model", ["anchor", "exact"])
def test_a_stiffer_collision_term_keeps_the_safety_distance(model):
    # A disc almost on the straight line must push the plan out to its 0.6 m safety
    # distance: with Ego-Planner's lambda_c the plan sinks well into it, 10 x stiffer it
    # stays within a few centimetres of it (the sinking shrinks about as 1 / lambda_c).
    start, goal = straight_start(1), np.array([[3.0, 0.0]])
    center, radius = np.array([1.5, 0.1]), 0.3
    sinks = {}
    for weight in (0.5, 5.0):
        planner = EgoPlanner(
            EgoPlannerConfig(
                collision_model=model, clearance=0.6, collision_weight=weight, num_threads=1
            )
        )
        solution = planner.solve(
            start, goal, center[None, None], np.full((1, 1, 2), radius), np.ones((1, 1))
        )
        assert solution.success.all()
        sinks[weight] = 0.6 - nearest_surface_distance(solution.positions[0], center, radius)
    assert sinks[0.5] > 0.1, sinks
    assert abs(sinks[5.0]) < 0.05 and sinks[5.0] < sinks[0.5] - 0.1, sinks


def test_defaults_are_unchanged_and_names_are_tied():
    assert EgoPlannerConfig().collision_model == "anchor"
    assert EgoPlannerConfig().collision_weight == 0.5 and EgoPlannerConfig().clearance == 0.5
    assert HALLUCINATION_DECODER == EgoPlannerConfig(clearance=1.2)
    assert QUADROTOR_DECODER.collision_model == "anchor" and QUADROTOR_DECODER.clearance == 1.5
    assert commands.DECODER_COLLISION_MODELS == COLLISION_MODELS
    with pytest.raises(ValueError, match="collision_model must be one of"):
        EgoPlannerConfig(collision_model="barrier")
