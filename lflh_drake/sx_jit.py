"""CasADi SX Functions as machine code without a C compiler: SX algorithm -> LLVM IR -> llvmlite.

CasADi evaluates an SX Function by interpreting its algorithm (one virtual-machine
instruction per scalar operation). Generating C and compiling it is many times faster but
needs a system compiler, and the pip wheel of CasADi ships no compiler plugin of its own
(``casadi.Importer.has_plugin("clang")`` is False: no ``libcasadi_importer_clang``).
llvmlite, which numba already brings, compiles LLVM IR in-process, so :class:`SxKernel`
translates the algorithm one instruction to one IR operation and lets LLVM emit the code.

Every operation does what CasADi's interpreter does: IEEE double arithmetic in the same
order, no fast-math and no fused multiply-add (LLVM fuses nothing that is not marked),
``fmax`` and ``fmin`` as C's (a NaN argument is ignored; of 0 and -0 the first is
returned), sign(0) = 0 and sign(NaN) = NaN, comparisons as 1.0 / 0.0, and the
transcendental functions by calls into the C library that CasADi calls. The results are
bit for bit the interpreter's (tests compare every supported operation, edge values
included). The code is for the default target's generic CPU (no host-CPU features),
without optimisation passes: on the Ego pair solver's derivatives (n = 22, 20 k
instructions) LLVM's ``-O1`` ran 1.5 x faster but took 2.4 s to compile instead of 0.44 s.

Compiled objects are cached on disk, as numba caches its kernels, keyed by a SHA-256 of the
Function's CasADi serialisation, the LLVM version and this module's source:
``$LFLH_JIT_CACHE_DIR``, else ``$XDG_CACHE_HOME/lflh_drake/sx_jit``
(``~/.cache/lflh_drake/sx_jit``). A cache that cannot be written is skipped; a corrupt
entry is compiled again.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import casadi as ca
import llvmlite
import llvmlite.binding as llvm
import numpy as np

from lflh_drake.io import atomic_open

# Part of the cache key: this module's own source, so that a changed translation never
# loads the objects of an old one.
_SOURCE_DIGEST = hashlib.sha256(Path(__file__).read_bytes()).digest()
_BLOCK = 500


def default_cache_dir() -> Path:
    """Where compiled kernels are kept (see the module docstring)."""
    if os.environ.get("LFLH_JIT_CACHE_DIR"):
        return Path(os.environ["LFLH_JIT_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "lflh_drake" / "sx_jit"


@functools.cache
def _initialise() -> None:
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    # The C library's transcendental functions, resolved by the JIT's linker.
    libm = ctypes.util.find_library("m")
    if libm is not None:
        llvm.load_library_permanently(libm)


def _target_machine() -> llvm.TargetMachine:
    # A new one per kernel: an execution engine owns (and frees) its target machine.
    _initialise()
    return llvm.Target.from_default_triple().create_target_machine(opt=0, jit=True)


def _double(value: float) -> str:
    """An exact IR literal of a double (its bits in hex)."""
    return f"0x{np.float64(value).view(np.uint64):016X}"


_ZERO, _ONE = _double(0.0), _double(1.0)
_ARITHMETIC = {ca.OP_ADD: "fadd", ca.OP_SUB: "fsub", ca.OP_MUL: "fmul", ca.OP_DIV: "fdiv"}
_COMPARISONS = {ca.OP_LT: "olt", ca.OP_LE: "ole", ca.OP_EQ: "oeq", ca.OP_NE: "une"}
_INTRINSICS = {ca.OP_SQRT: "llvm.sqrt.f64", ca.OP_FABS: "llvm.fabs.f64"}
_LIBM_UNARY = {
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_LOG1P: "log1p",
    ca.OP_EXPM1: "expm1",
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_TANH: "tanh",
}
_LIBM_BINARY = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2"}
_OPERATION_NAMES = {getattr(ca, name): name for name in dir(ca) if name.startswith("OP_")}


def _check_sx(function: object) -> None:
    if not isinstance(function, ca.Function) or not function.is_a("SXFunction"):
        raise ValueError(f"function must be a CasADi SX Function, got {function!r}")


def sx_to_llvm_ir(function: ca.Function) -> str:
    """The IR of ``void kernel(double* in_0, ..., double* out_0, ...)`` for an SX Function.

    Each argument points at the nonzeros of one input or output (CasADi's order).
    """
    _check_sx(function)
    body: list[str] = []
    declarations: set[str] = set()
    work: dict[int, str] = {}  # CasADi's work-vector slot -> the SSA value it holds now
    count = 0

    def fresh() -> str:
        nonlocal count
        count += 1
        return f"%t{count}"

    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        args, outs = function.instruction_input(k), function.instruction_output(k)
        if op == ca.OP_INPUT:
            pointer, value = fresh(), fresh()
            body.append(f"{pointer} = getelementptr double, ptr %in{args[0]}, i64 {args[1]}")
            body.append(f"{value} = load double, ptr {pointer}")
            work[outs[0]] = value
            continue
        if op == ca.OP_OUTPUT:
            pointer = fresh()
            body.append(f"{pointer} = getelementptr double, ptr %out{outs[0]}, i64 {outs[1]}")
            body.append(f"store double {work[args[0]]}, ptr {pointer}")
            continue
        if op == ca.OP_CONST:
            work[outs[0]] = _double(function.instruction_constant(k))
            continue
        x = work[args[0]]
        y = work[args[1]] if len(args) > 1 else None
        result = fresh()
        if op in _ARITHMETIC:
            body.append(f"{result} = {_ARITHMETIC[op]} double {x}, {y}")
        elif op == ca.OP_NEG:
            body.append(f"{result} = fneg double {x}")
        elif op == ca.OP_SQ:
            body.append(f"{result} = fmul double {x}, {x}")
        elif op == ca.OP_TWICE:
            body.append(f"{result} = fmul double {_double(2.0)}, {x}")
        elif op == ca.OP_INV:
            body.append(f"{result} = fdiv double {_ONE}, {x}")
        elif op in _COMPARISONS:
            flag = fresh()
            body.append(f"{flag} = fcmp {_COMPARISONS[op]} double {x}, {y}")
            body.append(f"{result} = uitofp i1 {flag} to double")
        elif op == ca.OP_NOT:  # !x: NaN is true, so !NaN is 0
            flag = fresh()
            body.append(f"{flag} = fcmp oeq double {x}, {_ZERO}")
            body.append(f"{result} = uitofp i1 {flag} to double")
        elif op == ca.OP_IF_ELSE_ZERO:  # x ? y : 0
            flag = fresh()
            body.append(f"{flag} = fcmp une double {x}, {_ZERO}")
            body.append(f"{result} = select i1 {flag}, double {y}, double {_ZERO}")
        elif op in (ca.OP_FMAX, ca.OP_FMIN):  # C's fmax: x >= y || isnan(y) ? x : y
            ordered, unordered, keep = fresh(), fresh(), fresh()
            body.append(f"{ordered} = fcmp {'oge' if op == ca.OP_FMAX else 'ole'} double {x}, {y}")
            body.append(f"{unordered} = fcmp uno double {y}, {y}")
            body.append(f"{keep} = or i1 {ordered}, {unordered}")
            body.append(f"{result} = select i1 {keep}, double {x}, double {y}")
        elif op == ca.OP_SIGN:  # x < 0 ? -1 : x > 0 ? 1 : x
            negative, positive, rest = fresh(), fresh(), fresh()
            body.append(f"{negative} = fcmp olt double {x}, {_ZERO}")
            body.append(f"{positive} = fcmp ogt double {x}, {_ZERO}")
            body.append(f"{rest} = select i1 {positive}, double {_ONE}, double {x}")
            body.append(f"{result} = select i1 {negative}, double {_double(-1.0)}, double {rest}")
        elif op in _INTRINSICS or op in _LIBM_UNARY:
            name = _INTRINSICS.get(op) or _LIBM_UNARY[op]
            declarations.add(f"declare double @{name}(double)")
            body.append(f"{result} = call double @{name}(double {x})")
        elif op in _LIBM_BINARY:
            name = _LIBM_BINARY[op]
            declarations.add(f"declare double @{name}(double, double)")
            body.append(f"{result} = call double @{name}(double {x}, double {y})")
        else:
            name = _OPERATION_NAMES.get(op, str(op))
            raise ValueError(f"{function.name()}: operation {name} is not supported by sx_jit")
        work[outs[0]] = result
    parameters = [f"ptr noalias %in{i}" for i in range(function.n_in())]
    parameters += [f"ptr noalias %out{i}" for i in range(function.n_out())]
    lines = sorted(declarations) + [f"define void @kernel({', '.join(parameters)}) {{", "entry:"]
    # One basic block per _BLOCK lines: LLVM's instruction selection grows faster than
    # linearly with a block's length (n = 54's derivatives: 3.3 s in one, 0.47 s split).
    for start in range(0, len(body), _BLOCK):
        if start:
            lines += [f"  br label %b{start}", f"b{start}:"]
        lines += ["  " + line for line in body[start : start + _BLOCK]]
    return "\n".join(lines + ["  ret void", "}", ""])


def _compile(function: ca.Function, cache_dir: Path | None) -> llvm.ExecutionEngine:
    machine = _target_machine()
    # Keyed by CasADi's serialisation of the Function (its whole algorithm): ~3 x cheaper
    # than writing the IR, which a cached kernel then never needs.
    key = hashlib.sha256(
        _SOURCE_DIGEST
        + repr((llvmlite.__version__, llvm.llvm_version_info, machine.triple)).encode()
    )
    key.update(function.serialize().encode())
    path = None if cache_dir is None else cache_dir / f"{key.hexdigest()}.o"
    code = None
    if path is not None and path.is_file():
        stored = path.read_bytes()
        # 32 bytes of SHA-256 of the object first: a truncated or damaged file is rebuilt.
        if hashlib.sha256(stored[32:]).digest() == stored[:32]:
            code = stored[32:]
    if code is None:
        module = llvm.parse_assembly(sx_to_llvm_ir(function))
        module.verify()
        code = machine.emit_object(module)
        if path is not None:
            try:
                with atomic_open(path, "wb") as handle:
                    handle.write(hashlib.sha256(code).digest() + code)
            except OSError:
                pass  # an unwritable cache only costs the next process a compile
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), machine)
    engine.add_object_file(llvm.ObjectFileRef.from_data(code))
    engine.finalize_object()
    return engine


class SxKernel:
    """An SX Function compiled to machine code (see the module docstring).

    ``bind(inputs, outputs)`` ties it to numpy arrays (float64, C-contiguous, each with
    the nonzero count of its input or output) and returns a call without arguments that
    reads the inputs and writes the outputs in place, like CasADi's ``Function.buffer``.
    """

    def __init__(self, function: ca.Function, cache_dir: Path | None = None) -> None:
        """``cache_dir``: None for :func:`default_cache_dir`."""
        _check_sx(function)
        self._name = function.name()
        self._in_sizes = [function.nnz_in(i) for i in range(function.n_in())]
        self._out_sizes = [function.nnz_out(i) for i in range(function.n_out())]
        self._engine = _compile(function, default_cache_dir() if cache_dir is None else cache_dir)
        address = self._engine.get_function_address("kernel")
        arity = len(self._in_sizes) + len(self._out_sizes)
        self._kernel = ctypes.CFUNCTYPE(None, *([ctypes.c_void_p] * arity))(address)

    def bind(
        self, inputs: Sequence[np.ndarray], outputs: Sequence[np.ndarray]
    ) -> Callable[[], None]:
        arrays = []
        for kind, given, sizes in (
            ("input", inputs, self._in_sizes),
            ("output", outputs, self._out_sizes),
        ):
            if len(given) != len(sizes):
                raise ValueError(f"{self._name}: {len(sizes)} {kind}s expected, got {len(given)}")
            for i, (array, size) in enumerate(zip(given, sizes, strict=True)):
                if not (
                    isinstance(array, np.ndarray)
                    and array.dtype == np.float64
                    and array.flags.c_contiguous
                    and array.size == size
                    and (kind == "input" or array.flags.writeable)
                ):
                    raise ValueError(
                        f"{self._name}: {kind} {i} must be a C-contiguous float64 array of "
                        f"{size} values{'' if kind == 'input' else ', writeable'}"
                    )
                arrays.append(array)
        call = functools.partial(self._kernel, *(array.ctypes.data for array in arrays))
        # The arrays and the engine must outlive the pointers bound into the call.
        call.keep_alive = (self, arrays)  # type: ignore[attr-defined]
        return call
