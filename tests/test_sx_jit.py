"""sx_jit against CasADi's own interpreter: bit for bit, edge values included."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

from lflh_drake.sx_jit import SxKernel, sx_to_llvm_ir

EDGES = [0.0, -0.0, 1.0, -1.0, 0.5, -2.25, 3.7, 1e-300, -1e300, np.inf, -np.inf, np.nan]

a, b = ca.SX.sym("a"), ca.SX.sym("b")
# Each expression and the CasADi operation it must compile to.
CASES = {
    "OP_ADD": a + b,
    "OP_SUB": a - b,
    "OP_MUL": a * b,
    "OP_DIV": a / b,
    "OP_NEG": -a,
    "OP_SQ": a * a,
    "OP_TWICE": a + a,
    "OP_INV": 1.0 / a,
    "OP_LT": a < b,
    "OP_LE": a <= b,
    "OP_EQ": a == b,
    "OP_NE": a != b,
    "OP_NOT": ca.logic_not(a),
    "OP_IF_ELSE_ZERO": ca.if_else(a, b, 0.0),
    "OP_FMAX": ca.fmax(a, b),
    "OP_FMIN": ca.fmin(a, b),
    "OP_SIGN": ca.sign(a),
    "OP_SQRT": ca.sqrt(a),
    "OP_FABS": ca.fabs(a),
    "OP_EXP": ca.exp(a),
    "OP_LOG": ca.log(a),
    "OP_LOG1P": ca.log1p(a),
    "OP_EXPM1": ca.expm1(a),
    "OP_SIN": ca.sin(a),
    "OP_COS": ca.cos(a),
    "OP_TANH": ca.tanh(a),
    "OP_POW": a**b,
    "OP_CONSTPOW": a**3.5,
    "OP_ATAN2": ca.atan2(a, b),
}


def same_bits(x: np.ndarray, y: np.ndarray) -> bool:
    """Equal bit patterns, or both NaN (CasADi does not define a NaN's payload)."""
    both_nan = np.isnan(x) & np.isnan(y)
    return bool(np.all(both_nan | (x.view(np.uint64) == y.view(np.uint64))))


def interpreted(function: ca.Function, inputs: list[np.ndarray]) -> list[np.ndarray]:
    outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
    buffer, evaluate = function.buffer()
    for i, array in enumerate(inputs):
        buffer.set_arg(i, memoryview(array))
    for i, array in enumerate(outputs):
        buffer.set_res(i, memoryview(array))
    evaluate()
    return outputs


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_operation_matches_the_interpreter_bit_for_bit(name, tmp_path):
    function = ca.Function(name, [a, b], [CASES[name]])
    ops = {function.instruction_id(k) for k in range(function.n_instructions())}
    assert getattr(ca, name) in ops  # the case exercises the operation it names
    kernel = SxKernel(function, tmp_path)
    x, y, out = np.zeros(1), np.zeros(1), np.zeros(1)
    run = kernel.bind([x, y], [out])
    for x[0], y[0] in itertools.product(EDGES, EDGES):
        run()
        assert same_bits(out, interpreted(function, [x, y])[0]), (x[0], y[0])


def test_a_sparse_function_of_matrices_matches_the_interpreter(tmp_path):
    # Many inputs and outputs, structural zeros, reused work slots, constants.
    x, p = ca.SX.sym("x", 6), ca.SX.sym("p", 3)
    cost = ca.sumsqr(x[:3] - p) + ca.log1p(ca.exp(-ca.fabs(x[3] * x[4]))) + ca.fmax(x[5], 0.25) ** 3
    hessian, gradient = ca.hessian(cost, x)
    function = ca.Function("fgh", [x, p], [cost, gradient, hessian])
    assert function.nnz_out(2) < 36  # a sparse Hessian: only its nonzeros are outputs
    kernel = SxKernel(function, tmp_path)
    rng = np.random.default_rng(0)
    xs, ps = np.zeros(6), np.zeros(3)
    outputs = [np.zeros(function.nnz_out(i)) for i in range(3)]
    run = kernel.bind([xs, ps], outputs)
    for _ in range(50):
        xs[:], ps[:] = rng.normal(size=6), rng.normal(size=3)
        run()
        expected = interpreted(function, [xs, ps])
        assert all(same_bits(o, e) for o, e in zip(outputs, expected, strict=True))


def test_compiled_objects_are_cached_and_a_damaged_entry_is_rebuilt(tmp_path):
    function = ca.Function("f", [a, b], [ca.exp(a) * b - a / b])
    SxKernel(function, tmp_path)
    (entry,) = tmp_path.iterdir()
    stored = entry.read_bytes()
    SxKernel(function, tmp_path)
    assert list(tmp_path.iterdir()) == [entry] and entry.read_bytes() == stored
    entry.write_bytes(stored[:-10])  # truncated
    kernel = SxKernel(function, tmp_path)
    assert entry.read_bytes() == stored
    x, y, out = np.array([0.7]), np.array([-1.3]), np.zeros(1)
    kernel.bind([x, y], [out])()
    assert out[0] == np.exp(0.7) * -1.3 - 0.7 / -1.3


def test_an_unwritable_cache_only_costs_a_compile(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    kernel = SxKernel(ca.Function("f", [a, b], [a * b]), blocked / "cache")
    x, y, out = np.array([3.0]), np.array([0.5]), np.zeros(1)
    kernel.bind([x, y], [out])()
    assert out[0] == 1.5


def test_bad_functions_and_buffers_are_refused(tmp_path):
    m = ca.MX.sym("m")
    for refused in (sx_to_llvm_ir, SxKernel):
        with pytest.raises(ValueError, match="SX Function"):
            refused(ca.Function("m", [m], [2 * m]))
    with pytest.raises(ValueError, match="OP_FLOOR is not supported"):
        sx_to_llvm_ir(ca.Function("fl", [a], [ca.floor(a)]))
    xs = ca.SX.sym("x", 2)
    kernel = SxKernel(ca.Function("f", [xs, b], [xs[0] * b]), tmp_path)
    with pytest.raises(ValueError, match="2 inputs expected, got 1"):
        kernel.bind([np.zeros(2)], [np.zeros(1)])
    with pytest.raises(ValueError, match="input 0 must be a C-contiguous float64 array of 2"):
        kernel.bind([np.zeros(3), np.zeros(1)], [np.zeros(1)])
    with pytest.raises(ValueError, match="input 1 must be"):
        kernel.bind([np.zeros(2), np.zeros(1, dtype=np.float32)], [np.zeros(1)])
    frozen = np.zeros(1)
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="output 0 must be .* writeable"):
        kernel.bind([np.zeros(2), np.zeros(1)], [frozen])
