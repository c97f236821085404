"""Ego-Planner's {p, v}-pair collision term and the pair problem built on the decoder's cost."""

import casadi as ca
import numpy as np
import pytest

from lflh_drake.ego_planner import (
    EgoPairSolver,
    EgoPlannerConfig,
    pair_collision_cost,
    pair_penalty,
)

CLEARANCE = 0.5


def by_hand(c: float, sf: float = CLEARANCE) -> tuple[float, float]:
    """Ego-Planner's calcDistanceCostRebound for one pair: (cost, d cost / d c)."""
    if c <= 0.0:
        return 0.0, 0.0
    if c <= sf:
        return c**3, 3.0 * c**2
    return 3.0 * sf * c**2 - 3.0 * sf**2 * c + sf**3, 6.0 * sf * c - 3.0 * sf**2


def pair_function(points: int, slots: int) -> ca.Function:
    """Jc and its gradient as a CasADi Function of (Q, p, v, mask), all (m, 3) per slot."""
    q = ca.SX.sym("q", points, 3)
    bases = [ca.SX.sym(f"p{k}", points, 3) for k in range(slots)]
    directions = [ca.SX.sym(f"v{k}", points, 3) for k in range(slots)]
    masks = [ca.SX.sym(f"m{k}", points) for k in range(slots)]
    cost = pair_collision_cost(q, bases, directions, masks, CLEARANCE)
    return ca.Function("jc", [q, *bases, *directions, *masks], [cost, ca.jacobian(cost, q)])


@pytest.mark.parametrize("c", [-0.3, 0.0, 0.2, 0.5, 0.9, 1.7])
def test_pair_penalty_is_the_piecewise_formula(c):
    value = float(pair_penalty(ca.DM(c), CLEARANCE))
    assert value == pytest.approx(by_hand(c)[0], abs=1e-15)


def test_pair_penalty_is_c2_at_both_knees():
    c = ca.SX.sym("c")
    penalty = pair_penalty(c, CLEARANCE)
    derivatives = ca.Function(
        "d", [c], [penalty, ca.gradient(penalty, c), ca.hessian(penalty, c)[0]]
    )
    for knee in (0.0, CLEARANCE):
        below = [float(d) for d in derivatives(knee - 1e-9)]
        above = [float(d) for d in derivatives(knee + 1e-9)]
        np.testing.assert_allclose(below, above, atol=1e-7)
    # Curvature 6 sf past the knee, 0 before contact.
    assert float(derivatives(1.0)[2]) == pytest.approx(6.0 * CLEARANCE)
    assert float(derivatives(-0.1)[2]) == 0.0


def test_pair_term_value_and_gradient_by_hand_on_all_three_pieces():
    # Three control points, one pair each, placed so that c falls in each piece.
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(3, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    bases = rng.normal(size=(3, 3))
    c_wanted = np.array([-0.2, 0.3, 0.8])  # outside, cubic, quadratic
    # c = sf - (Q - p).v  ->  Q = p + (sf - c) v (plus a part orthogonal to v).
    sideways = np.cross(directions, rng.normal(size=(3, 3)))
    points = bases + (CLEARANCE - c_wanted)[:, None] * directions + 0.3 * sideways
    jc = pair_function(3, 1)
    value, gradient = (np.asarray(a) for a in jc(points, bases, directions, np.ones(3)))
    pieces = [by_hand(c) for c in c_wanted]
    assert value.item() == pytest.approx(sum(p[0] for p in pieces), rel=1e-12)
    # d/dQ = penalty'(c) dc/dQ = -penalty'(c) v.
    expected = -np.array([p[1] for p in pieces])[:, None] * directions
    np.testing.assert_allclose(gradient.reshape(3, 3, order="F"), expected, atol=1e-12)
    # A masked pair contributes nothing.
    masked = np.asarray(jc(points, bases, directions, np.array([1.0, 0.0, 1.0]))[0]).item()
    assert masked == pytest.approx(pieces[0][0] + pieces[2][0], rel=1e-12)


def test_pair_term_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    points, slots = 4, 2
    q = rng.normal(size=(points, 3))
    bases = [q + rng.normal(scale=0.4, size=(points, 3)) for _ in range(slots)]
    directions = [rng.normal(size=(points, 3)) for _ in range(slots)]
    directions = [d / np.linalg.norm(d, axis=1, keepdims=True) for d in directions]
    masks = [np.ones(points), np.array([1.0, 1.0, 0.0, 1.0])]
    jc = pair_function(points, slots)
    _, gradient = jc(q, *bases, *directions, *masks)
    gradient = np.asarray(gradient).reshape(points, 3, order="F")
    step = 1e-6
    numeric = np.zeros_like(q)
    for index in np.ndindex(q.shape):
        plus, minus = q.copy(), q.copy()
        plus[index] += step
        minus[index] -= step
        numeric[index] = (
            float(jc(plus, *bases, *directions, *masks)[0])
            - float(jc(minus, *bases, *directions, *masks)[0])
        ) / (2 * step)
    assert np.abs(gradient).max() > 0.1  # some pairs are active
    np.testing.assert_allclose(gradient, numeric, atol=1e-7)


@pytest.fixture(scope="module")
def solver() -> EgoPairSolver:
    config = EgoPlannerConfig(
        dim=3,
        max_velocity=2.0,
        max_acceleration=3.0,
        feasibility_norm="axis",
        tolerance=1e-10,
        num_threads=1,
    )
    return EgoPairSolver(config, pair_slots=2)


def straight_problem(n: int = 14) -> tuple[np.ndarray, float]:
    control = np.zeros((n, 3))
    control[:, 0] = np.linspace(-0.3, 0.3 * (n - 2), n)
    control[:, 2] = 1.0
    return control, 0.24


def test_pair_problem_gradient_matches_finite_differences(solver):
    control, ts = straight_problem()
    rng = np.random.default_rng(2)
    control[3:-3] += rng.normal(scale=0.2, size=control[3:-3].shape)
    n = control.shape[0]
    points, directions, mask = np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.zeros((n, 2))
    points[5:9, 0] = control[5:9] + [0.0, 0.3, 0.0]
    directions[5:9, 0] = [0.0, -1.0, 0.0]
    mask[5:9, 0] = 1.0
    _, gradient = solver.evaluate(control, ts, points, directions, mask)
    numeric = np.zeros_like(gradient)
    step = 1e-6
    for index in np.ndindex(gradient.shape):
        plus, minus = control.copy(), control.copy()
        plus[3 + index[0], index[1]] += step
        minus[3 + index[0], index[1]] -= step
        numeric[index] = (
            solver.evaluate(plus, ts, points, directions, mask)[0]
            - solver.evaluate(minus, ts, points, directions, mask)[0]
        ) / (2 * step)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6, atol=1e-6)


def test_pairs_push_control_points_to_about_the_clearance(solver):
    control, ts = straight_problem()
    n = control.shape[0]
    points, directions, mask = np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.zeros((n, 2))
    # An obstacle surface at y = 0.2 facing -y: control points 5..8 must move to y < -0.3.
    points[5:9, 0] = control[5:9] * [1.0, 0.0, 1.0] + [0.0, 0.2, 0.0]
    directions[5:9, 0] = [0.0, -1.0, 0.0]
    mask[5:9, 0] = 1.0
    solution = solver.solve(control, ts, points, directions, mask)
    assert solution.success
    np.testing.assert_array_equal(solution.control_points[:3], control[:3])
    np.testing.assert_array_equal(solution.control_points[-3:], control[-3:])
    _, gradient = solver.evaluate(solution.control_points, ts, points, directions, mask)
    assert np.abs(gradient).max() < 1e-6
    y = solution.control_points[5:9, 1]
    # The cubic penalty lets them sink a little into the 0.5 m clearance, not through it.
    assert np.all(y < 0.2 - 0.35) and np.all(y > 0.2 - 0.6)
    # lc doubled pushes them farther out.
    harder = solver.solve(control, ts, points, directions, mask, collision_weight=8.0)
    assert np.all(harder.control_points[5:9, 1] < y)
    # Without pairs the line is already optimal.
    free = solver.solve(control, ts, points, directions, np.zeros((n, 2)))
    np.testing.assert_allclose(free.control_points, control, atol=1e-9)


def test_pair_problem_refuses_bad_shapes(solver):
    control, ts = straight_problem()
    n = control.shape[0]
    with pytest.raises(ValueError, match=r"pair_points must have shape \(14, 2, 3\)"):
        solver.solve(control, ts, np.zeros((n, 1, 3)), np.zeros((n, 2, 3)), np.zeros((n, 2)))
    with pytest.raises(ValueError, match="n >= 7"):
        solver.solve(control[:6], ts, *(np.zeros((6, 2, 3)),) * 2, np.zeros((6, 2)))
    with pytest.raises(ValueError, match="knot_span"):
        solver.solve(control, 0.0, *(np.zeros((n, 2, 3)),) * 2, np.zeros((n, 2)))


def test_solvers_with_equal_settings_share_their_functions(solver):
    twin = EgoPairSolver(solver.config, pair_slots=2)
    twin.prepare([9])
    assert twin._functions_for(9) is solver._functions_for(9)
    other = EgoPairSolver(solver.config, pair_slots=3)
    assert other._functions_for(9) is not solver._functions_for(9)
    with pytest.raises(ValueError, match="integers >= 7"):
        twin.prepare([6])


def test_newton_solve_matches_casadi_sqpmethod(solver):
    # An independent solver on the same cost: CasADi's SQP with qrqp.
    control, ts = straight_problem(18)
    rng = np.random.default_rng(3)
    control[3:-3] += rng.normal(scale=0.3, size=control[3:-3].shape)
    n = control.shape[0]
    points, directions, mask = np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.zeros((n, 2))
    points[4:12, 0] = control[4:12] + [0.0, 0.4, 0.1]
    directions[4:12, 0] = np.array([0.0, -1.0, 0.3]) / np.hypot(1.0, 0.3)
    mask[4:12, 0] = 1.0
    points[7:10, 1] = control[7:10] + [0.0, -0.6, 0.0]
    directions[7:10, 1] = [0.0, 1.0, 0.0]  # squeezed from both sides
    mask[7:10, 1] = 1.0
    solution = solver.solve(control, ts, points, directions, mask, collision_weight=2.0)
    assert solution.success and 1 <= solution.iterations < 30
    x, parameters = solver._pack(control, ts, points, directions, mask, 2.0)
    evaluate = solver._functions_for(n).evaluate
    xs, ps = ca.MX.sym("x", x.size), ca.MX.sym("p", parameters.size)
    options = {"qpsol": "qrqp", "print_time": False, "print_iteration": False}
    options |= {"print_header": False, "print_status": False, "tol_du": 1e-12}
    options |= {"qpsol_options": {"print_iter": False, "print_header": False}}
    reference = ca.nlpsol("sqp", "sqpmethod", {"x": xs, "p": ps, "f": evaluate(xs, ps)[0]}, options)
    expected = np.asarray(reference(x0=x, p=parameters)["x"]).reshape(n - 6, 3)
    np.testing.assert_allclose(solution.control_points[3:-3], expected, atol=1e-7)
    assert solution.cost == pytest.approx(
        solver.evaluate(solution.control_points, ts, points, directions, mask, 2.0)[0], rel=1e-12
    )


def test_newton_buffers_give_casadis_derivatives_step_and_dense_hessian(solver):
    # The compiled derivatives against CasADi's interpreter, bit for bit; the step is
    # -H^-1 g and the dense Hessian CasADi's, at a point with active pairs.
    control, ts = straight_problem(16)
    n = control.shape[0]
    points, directions, mask = np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.zeros((n, 2))
    points[5:11, 0] = control[5:11] + [0.0, 0.3, 0.0]
    directions[5:11, 0] = [0.0, -1.0, 0.0]
    mask[5:11, 0] = 1.0
    x, parameters = solver._pack(control, ts, points, directions, mask, 1.5)
    solver.solve(control, ts, points, directions, mask, 1.5)
    buffers = solver._buffers[n]
    cost, gradient, step, nonzeros = buffers.newton(x, parameters)
    f, g, h = solver._functions_for(n).derivatives(x, parameters)
    assert cost == float(f) and np.array_equal(gradient, np.asarray(g).ravel())
    assert np.array_equal(nonzeros, np.asarray(h.nonzeros()))
    dense = np.asarray(ca.densify(h))
    assert np.array_equal(buffers.dense(nonzeros), dense.T)
    assert np.count_nonzero(dense) < dense.size / 2  # banded: a sparse scatter was needed
    np.testing.assert_allclose(step, -np.linalg.solve(dense, gradient), rtol=1e-10, atol=1e-12)
    assert buffers.cost(x + step, parameters) < cost
