"""The generated tier's source compiled to machine code by LLVM directly (llvmlite), not numba.

engine/generate.py writes each kernel as straight-line Python: scalars, array loads and stores,
arithmetic, a few math functions, `for ... in range` loops and `if`s, and small helper
functions (vmath's branch-free sin, cos and atan, noise.py's Philox and Box-Muller). numba
compiles that subset slowly: a 3,300-statement kernel spent 12 s in numba's front end
(bytecode analysis, type inference, lowering, its passes over the IR) against about 3 s in
LLVM. This module compiles the same subset itself: it parses the source (ast), infers each
variable's type once (numba's rules for this subset: below), emits LLVM IR with one stack slot
per variable (LLVM's SROA makes them registers) and hands it to LLVM's O3 pipeline, so a
kernel costs LLVM's time and a few tenths of a second of Python.

The numbers are numba's to the bit: the same IEEE operations in the same order, the same
libm calls (sin, cos, exp, log through LLVM's intrinsics, tan, atan, atan2 and the rest as
calls), and numba's semantics where Python's and C's differ:
- `x ** k` with a constant integer k is numba's unrolled product (binary powering from 1.0);
  any other power is `pow`;
- `-x` is `-0.0 - x`; `x != y` is unordered (true for NaN), the other comparisons ordered;
- `min`/`max` of two values select the second where it compares less/greater (Python's
  order: max(nan, 1.0) is nan, max(1.0, nan) is 1.0);
- `math.floor` returns an int64; `//` and `%` floor as Python does;
- int64 with uint64 in arithmetic gives float64; bool in arithmetic is an int64;
- a negative array index counts from the end.
tests/test_native.py checks every kernel of the suite's scenarios bitwise against numba's.

A batch kernel's loops over flights (`for l in range(min(nl, W))`, every access `a[c + l]`, straight-line
bodies: engine/generate.py's lanes) are written as vector code: each value that differs
between flights is a vector of `lane_width()` lanes (4 with AVX2, 8 with AVX-512), `a[c + l]`
a vector load or store, scalars splat where they meet one, helpers (vmath's sin, cos, atan)
specialised for vector arguments. LLVM's loop vectoriser, which did this before, is then off:
it was two thirds of a UKF batch kernel's compile (its analysis grows faster than the loop).
The same IEEE operation in every lane, so the numbers are the scalar loop's to the bit
(tests/test_native.py, at 2, 4 and 8 lanes). A loop it cannot write so (a branch on a flight's
value, an index other than c + l) makes the kernel compile as before, with LLVM's vectoriser.

Arrays (float64, int64, uint64, bool; C-contiguous) and the kernels' record of arrays
(a NamedTuple) are passed as pointers and shapes. The kernels' array arguments must not
overlap where one is written (the wrapper checks it): each is declared `noalias`, which is
what lets LLVM keep a batch kernel's loads and stores apart without runtime checks.

Compiled object code is cached on disk (engine/jit.py's cache folder, native/) under a digest
of the source, the argument types, this module, llvmlite's version and the host CPU; a later
process loads it in milliseconds.
"""

from __future__ import annotations

import ast
import ctypes
import ctypes.util
import hashlib
import math
import os
import re
import threading
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

F64, I64, U64, B1 = "f64", "i64", "u64", "b1"
# A batch kernel's loops over flights (`for l in range(min(nl, W))`, engine/generate.py) are emitted as
# vector code when they can be (Compiler.width > 0): a value that differs between the flights
# of a loop is a vector of `width` lanes, typed by its scalar type with a "v" before it.
VF64, VI64, VU64, VB1 = "vf64", "vi64", "vu64", "vb1"
LANE = "l"  # the index of the flight in a batch kernel's loops over flights
LANE_COUNT = "nl"  # the batch kernel's argument: how many of its W lanes a block flies


def _lane_count(e: ast.expr) -> int | None:
    """W of `min(nl, W)` (a batch kernel's lanes flown, at most its W), else None."""
    if isinstance(e, ast.Call) and _dotted(e.func) == "min" and len(e.args) == 2 \
            and isinstance(e.args[0], ast.Name) and e.args[0].id == LANE_COUNT:
        k = _const_int(e.args[1])
        return k if k is not None and k > 0 else None
    return None


def is_vec(t: Any) -> bool:
    return isinstance(t, str) and t[0] == "v"


def elem(t: Any) -> Any:
    """The scalar type of a lane vector's entries (a scalar type itself otherwise)."""
    return t[1:] if is_vec(t) else t


def lift(t: Any, *sources: Any) -> Any:
    """t as a vector when any of `sources` is one (an operation on a flight's values)."""
    return "v" + t if isinstance(t, str) and not is_vec(t) and any(is_vec(x) for x in sources) else t


class ArrT(NamedTuple):
    dtype: str
    ndim: int


class RecT(NamedTuple):
    name: str
    fields: tuple[tuple[str, ArrT], ...]


class TupT(NamedTuple):
    items: tuple


class NativeError(TypeError):
    """The source uses what this compiler does not implement (the message says what, where)."""


_DTYPES = {np.dtype(np.float64): F64, np.dtype(np.int64): I64, np.dtype(np.uint64): U64,
           np.dtype(np.bool_): B1}


def unify(a: Any, b: Any) -> Any:
    """numba's unification of two scalar types (a variable assigned both)."""
    if a is None or a == b:
        return b
    if b is None:
        return a
    if is_vec(a) or is_vec(b):
        if not (isinstance(a, str) and isinstance(b, str)):
            raise NativeError(f"cannot unify {a} and {b}")
        return lift(unify(elem(a), elem(b)), a, b)
    if isinstance(a, str) and isinstance(b, str):
        if F64 in (a, b):
            return F64
        if {a, b} == {I64, U64}:
            return F64
        if B1 in (a, b):
            return a if b == B1 else b
    if isinstance(a, TupT) and isinstance(b, TupT) and len(a.items) == len(b.items):
        return TupT(tuple(unify(x, y) for x, y in zip(a.items, b.items, strict=True)))
    raise NativeError(f"cannot unify {a} and {b}")


def _arith(a: str, b: str) -> str:
    """The type of a + b, a - b, a * b (numba's rules for these scalars)."""
    if is_vec(a) or is_vec(b):
        return lift(_arith(elem(a), elem(b)), a, b)
    if F64 in (a, b):
        return F64
    if U64 in (a, b):
        return U64 if a in (U64, B1) and b in (U64, B1) else F64
    return I64


# -- the module: constants, functions, imports ----------------------------------------------

_IMPORTS = {("quadsmc.engine.vmath", "select"): ("intrinsic", "select"),
            ("quadsmc.engine.vmath", "vsqrt"): ("intrinsic", "sqrt")}
_MATH_CONST = {"inf": math.inf, "nan": math.nan, "pi": math.pi, "e": math.e, "tau": math.tau}


class Module:
    """A parsed generated module: its functions and module-level constants."""

    def __init__(self, source: str) -> None:
        tree = ast.parse(source)
        self.functions: dict[str, ast.FunctionDef] = {}
        self.names: dict[str, Any] = {}  # name -> ("const", type, value) | ("fn", name) | ("intrinsic", op)
        for node in tree.body:
            if isinstance(node, ast.FunctionDef):
                self.functions[node.name] = node
                self.names[node.name] = ("fn", node.name)
            elif isinstance(node, ast.ImportFrom):
                for alias in node.names:
                    what = _IMPORTS.get((node.module, alias.name))
                    if what is not None:
                        self.names[alias.asname or alias.name] = what
                    elif node.module not in ("numba", "__future__"):
                        raise NativeError(f"line {node.lineno}: cannot import {node.module}.{alias.name}")
            elif isinstance(node, ast.Import):
                continue
            elif isinstance(node, ast.Assign) and len(node.targets) == 1 \
                    and isinstance(node.targets[0], ast.Name):
                self.names[node.targets[0].id] = self._constant(node.value)
            elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                continue
            else:
                raise NativeError(f"line {node.lineno}: module-level {type(node).__name__}")

    def _constant(self, v: ast.expr) -> Any:
        if isinstance(v, ast.Name):
            if v.id not in self.names:
                raise NativeError(f"line {v.lineno}: {v.id} is not defined")
            return self.names[v.id]
        if isinstance(v, ast.Constant) and type(v.value) in (int, float, bool):
            t = {int: I64, float: F64, bool: B1}[type(v.value)]
            return ("const", t, v.value)
        if isinstance(v, ast.UnaryOp) and isinstance(v.op, ast.USub):
            c = self._constant(v.operand)
            if c[0] == "const" and c[1] in (I64, F64):
                return ("const", c[1], -c[2])
        if isinstance(v, ast.Call) and _dotted(v.func) == "np.uint64" and len(v.args) == 1:
            c = self._constant(v.args[0])
            if c[0] == "const" and c[1] == I64 and 0 <= c[2] < 2**64:
                return ("const", U64, c[2])
        if isinstance(v, ast.Attribute) and _dotted(v) and _dotted(v).startswith("math."):
            return ("const", F64, _MATH_CONST[v.attr])
        raise NativeError(f"line {v.lineno}: module-level value {ast.dump(v)[:60]}")


def _dotted(e: ast.expr) -> str | None:
    if isinstance(e, ast.Name):
        return e.id
    if isinstance(e, ast.Attribute):
        inner = _dotted(e.value)
        return None if inner is None else f"{inner}.{e.attr}"
    return None


_MATH_F = {"sin", "cos", "tan", "atan", "asin", "acos", "tanh", "sinh", "cosh", "exp", "log",
           "sqrt", "fabs", "atan2", "copysign", "hypot", "log1p", "expm1", "log10"}


# -- type inference --------------------------------------------------------------------------

class Typer:
    """Each variable's type in a function for given argument types: numba's unification over
    every assignment, to a fixed point (a loop may assign a variable before its text does)."""

    def __init__(self, mod: Module, comp: Compiler) -> None:
        self.mod = mod
        self.comp = comp

    def function(self, fn: ast.FunctionDef, argtypes: tuple) -> tuple[dict[str, Any], Any]:
        args = [a.arg for a in fn.args.args]
        if len(args) != len(argtypes):
            raise NativeError(f"{fn.name}: {len(argtypes)} arguments for {len(args)}")
        env: dict[str, Any] = dict(zip(args, argtypes, strict=True))
        for _ in range(8):
            before = dict(env)
            self.ret: Any = None
            self.env = env
            self._block(fn.body)
            if env == before:
                return env, self.ret
        raise NativeError(f"{fn.name}: types do not settle")

    def _set(self, name: str, t: Any) -> None:
        if t is not None:
            self.env[name] = unify(self.env.get(name), t) if not isinstance(t, (ArrT, RecT)) \
                else t

    def _block(self, body: list[ast.stmt]) -> None:
        for s in body:
            self._stmt(s)

    def _stmt(self, s: ast.stmt) -> None:
        if isinstance(s, ast.Assign):
            t = self.expr(s.value)
            for target in s.targets:
                self._target(target, s.value, t)
        elif isinstance(s, ast.AugAssign):
            if isinstance(s.target, ast.Name):
                a = self.env.get(s.target.id)
                b = self.expr(s.value)
                if a is not None and b is not None:
                    self._set(s.target.id, self.binop(s.op, a, b, s.value))
            else:
                self.expr(s.value)
        elif isinstance(s, ast.If | ast.While):
            if is_vec(self.expr(s.test)):
                raise NativeError(f"line {s.lineno}: a branch on a flight's value in a loop over flights")
            self._block(s.body)
            self._block(s.orelse)
        elif isinstance(s, ast.For):
            if isinstance(s.target, ast.Name):
                self._set(s.target.id, VI64 if self.comp.lane_loop(s) else I64)
            if not isinstance(s.iter, ast.Call):
                raise NativeError(f"line {s.lineno}: only `for name in range(...)` loops")
            for a in s.iter.args:
                self.expr(a)
            self._block(s.body)
        elif isinstance(s, ast.Return):
            if s.value is not None:
                t = self.expr(s.value)
                if t is not None:
                    self.ret = unify(self.ret, t)
        elif isinstance(s, ast.Expr):
            if not isinstance(s.value, ast.Constant):
                self.expr(s.value)

    def _target(self, target: ast.expr, value: ast.expr, t: Any) -> None:
        if isinstance(target, ast.Name):
            self._set(target.id, t)
        elif isinstance(target, ast.Tuple):
            if isinstance(value, ast.Tuple):
                for tg, v in zip(target.elts, value.elts, strict=True):
                    self._target(tg, v, self.expr(v))
            elif t is not None:
                if not isinstance(t, TupT) or len(t.items) != len(target.elts):
                    raise NativeError(f"line {target.lineno}: cannot unpack {t}")
                for tg, it in zip(target.elts, t.items, strict=True):
                    if isinstance(tg, ast.Name):
                        self._set(tg.id, it)

    def expr(self, e: ast.expr) -> Any:  # noqa: C901 - one case per node kind
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool):
                return B1
            if isinstance(e.value, int):
                return I64
            if isinstance(e.value, float):
                return F64
            raise NativeError(f"line {e.lineno}: constant {e.value!r}")
        if isinstance(e, ast.Name):
            if e.id in self.env:
                return self.env[e.id]
            what = self.mod.names.get(e.id)
            if what is not None and what[0] == "const":
                return what[1]
            return None
        if isinstance(e, ast.Attribute):
            d = _dotted(e)
            if d is not None and d.startswith("math."):
                return F64
            base = self.expr(e.value)
            if isinstance(base, RecT):
                return dict(base.fields)[e.attr]
            if isinstance(base, ArrT) and e.attr == "size":
                return I64
            raise NativeError(f"line {e.lineno}: attribute {e.attr} of {base}")
        if isinstance(e, ast.BinOp):
            a, b = self.expr(e.left), self.expr(e.right)
            return None if a is None or b is None else self.binop(e.op, a, b, e.right)
        if isinstance(e, ast.UnaryOp):
            a = self.expr(e.operand)
            if isinstance(e.op, ast.Not):
                return lift(B1, a)
            if a is None:
                return None
            if isinstance(e.op, ast.USub):
                return lift(I64, a) if elem(a) == B1 else a
            if isinstance(e.op, ast.UAdd):
                return a
            raise NativeError(f"line {e.lineno}: unary {type(e.op).__name__}")
        if isinstance(e, ast.Compare):
            ts = [self.expr(x) for x in (e.left, *e.comparators)]
            return lift(B1, *ts)
        if isinstance(e, ast.BoolOp):
            ts = [self.expr(v) for v in e.values]
            if any(t not in (B1, VB1, None) for t in ts):
                raise NativeError(f"line {e.lineno}: and/or of non-bool values")
            return lift(B1, *ts)
        if isinstance(e, ast.IfExp):
            if is_vec(self.expr(e.test)):
                raise NativeError(f"line {e.lineno}: a conditional on a flight's value")
            a, b = self.expr(e.body), self.expr(e.orelse)
            return None if a is None or b is None else unify(a, b)
        if isinstance(e, ast.Subscript):
            if isinstance(e.value, ast.Attribute) and e.value.attr == "shape":
                if not isinstance(self.expr(e.value.value), ArrT) or _const_int(e.slice) is None:
                    raise NativeError(f"line {e.lineno}: shape[k] of an array, k a constant")
                return I64
            base = self.expr(e.value)
            if isinstance(e.slice, ast.Slice):
                if not (isinstance(base, ArrT) and base.ndim == 1) or e.slice.step is not None:
                    raise NativeError(f"line {e.lineno}: only a[i:j] of a 1-d array")
                for x in (e.slice.lower, e.slice.upper):
                    if x is not None:
                        self.expr(x)
                return base
            idx = e.slice.elts if isinstance(e.slice, ast.Tuple) else [e.slice]
            its = [self.expr(i) for i in idx]
            if not isinstance(base, ArrT):
                raise NativeError(f"line {e.lineno}: subscript of {base}")
            if len(idx) != base.ndim:
                raise NativeError(f"line {e.lineno}: {len(idx)} indices into a {base.ndim}-d array")
            return lift(base.dtype, *its)
        if isinstance(e, ast.Tuple):
            ts = tuple(self.expr(x) for x in e.elts)
            return None if None in ts else TupT(ts)
        if isinstance(e, ast.Call):
            return self.call(e)
        raise NativeError(f"line {e.lineno}: {type(e).__name__}")

    def binop(self, op: ast.operator, a: Any, b: Any, right: ast.expr) -> str:
        if not (isinstance(a, str) and isinstance(b, str)):
            raise NativeError(f"line {right.lineno}: arithmetic on {a}, {b}")
        if is_vec(a) or is_vec(b):
            return lift(self.binop(op, elem(a), elem(b), right), a, b)
        if isinstance(op, ast.Add | ast.Sub | ast.Mult):
            return _arith(a, b)
        if isinstance(op, ast.Div):
            return F64
        if isinstance(op, ast.FloorDiv | ast.Mod):
            return _arith(a, b)
        if isinstance(op, ast.Pow):
            if _const_int(right) is not None:
                return F64 if a == F64 else (I64 if a == B1 else a)
            return F64
        if isinstance(op, ast.BitAnd | ast.BitOr | ast.BitXor):
            if a == b == B1:
                return B1
            if F64 in (a, b):
                raise NativeError(f"line {right.lineno}: bitwise operation on a float")
            return _arith(a, b)
        if isinstance(op, ast.LShift | ast.RShift):
            if F64 in (a, b):
                raise NativeError(f"line {right.lineno}: shift of a float")
            return U64 if a == U64 else I64
        raise NativeError(f"line {right.lineno}: operator {type(op).__name__}")

    def call(self, e: ast.Call) -> Any:
        if e.keywords:
            raise NativeError(f"line {e.lineno}: keyword arguments")
        ts = [self.expr(a) for a in e.args]
        d = _dotted(e.func)
        if isinstance(e.func, ast.Attribute) and e.func.attr == "copy" and not e.args:
            return self.expr(e.func.value)
        if d is not None and d.startswith("math."):
            name = d[5:]
            if name in ("isfinite", "isnan", "isinf"):
                return lift(B1, *ts)
            if name == "floor" or name == "ceil":
                return lift(I64, *ts)
            if name in _MATH_F:
                return lift(F64, *ts)
            raise NativeError(f"line {e.lineno}: {d}")
        if d == "np.uint64":
            return lift(U64, *ts)
        if d in ("np.zeros", "np.empty"):
            shape = e.args[0] if len(e.args) == 1 else None
            return ArrT(F64, len(shape.elts) if isinstance(shape, ast.Tuple) else 1)
        if d in ("np.float64", "float"):
            return lift(F64, *ts)
        if d in ("np.int64", "int"):
            return lift(I64, *ts)
        if d == "len":
            return I64
        if d == "abs":
            return None if ts[0] is None else (lift(I64, ts[0]) if elem(ts[0]) == B1 else ts[0])
        if d in ("min", "max"):
            if None in ts:
                return None
            t = ts[0]
            for x in ts[1:]:
                t = unify(t, x)
            return t
        what = self.mod.names.get(d) if d is not None else None
        if what is None:
            raise NativeError(f"line {e.lineno}: call of {ast.dump(e.func)[:60]}")
        if what[0] == "intrinsic":
            if what[1] == "select":
                return None if None in ts[1:] else lift(unify(ts[1], ts[2]), ts[0])
            return lift(F64, *ts)  # sqrt
        if what[0] == "fn":
            if None in ts:
                return None
            return self.comp.signature(what[1], tuple(ts))[1]
        raise NativeError(f"line {e.lineno}: {d} is not callable")


_NO_REST = ast.Constant(0)  # a flight's index that is l itself


def _uses_lane(e: ast.expr) -> bool:
    return any(isinstance(n, ast.Name) and n.id == LANE for n in ast.walk(e))


def _lane_rest(e: ast.expr) -> ast.expr | None:
    """For an index c + l (any sum with l once, c free of it): c, or _NO_REST for l alone;
    None for any other use of l."""
    if isinstance(e, ast.Name) and e.id == LANE:
        return _NO_REST
    if isinstance(e, ast.BinOp) and isinstance(e.op, ast.Add):
        for mine, other in ((e.left, e.right), (e.right, e.left)):
            if _uses_lane(mine) and not _uses_lane(other):
                rest = _lane_rest(mine)
                if rest is None:
                    return None
                if rest is _NO_REST:
                    return other
                return ast.copy_location(ast.BinOp(rest, ast.Add(), other), e)
    return None


def _straight(fn: ast.FunctionDef) -> bool:
    """A function of assignments and one return at the end: no branch, no loop."""
    body = fn.body
    ok = (ast.Assign, ast.AugAssign, ast.Expr, ast.Pass)
    return all(isinstance(st, ok) for st in body[:-1]) and isinstance(body[-1], (*ok, ast.Return))


def _const_int(e: ast.expr) -> int | None:
    if isinstance(e, ast.Constant) and type(e.value) is int:
        return e.value
    if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
        v = _const_int(e.operand)
        return None if v is None else -v
    return None


# -- code generation -------------------------------------------------------------------------

@cache  # called per instruction emitted
def _ir():  # noqa: ANN202 - llvmlite.ir, imported where it is needed
    from llvmlite import ir
    return ir


class Val(NamedTuple):
    t: Any
    v: Any  # llvmlite ir.Value


class ArrV(NamedTuple):
    t: ArrT
    ptr: Any
    shape: tuple


class RecV(NamedTuple):
    t: RecT
    fields: dict


class Compiler:
    """One LLVM module: the entry kernels and the helpers they call (inlined), monomorphic."""

    def __init__(self, mod: Module, prefix: str, width: int = 0) -> None:
        ir = _ir()
        self.mod = mod
        self.prefix = prefix
        self.width = width  # > 0: loops over flights as vectors of this many lanes
        self.module = ir.Module(name=prefix)
        self.f64, self.i64, self.i1, self.i8 = ir.DoubleType(), ir.IntType(64), ir.IntType(1), ir.IntType(8)
        self._sigs: dict[tuple, tuple[dict, Any]] = {}
        self._fns: dict[tuple, Any] = {}
        self.written: dict[str, set[str]] = {}  # entry -> its array arguments it stores to
        # heap blocks taken and given back, counted (atomically: kernels run in threads) so
        # that a test can see that a kernel allocates per call, never per step, and frees all
        counters = ir.ArrayType(self.i64, 2)
        self.allocs = ir.GlobalVariable(self.module, counters, name=f"{prefix}.allocations")
        self.allocs.initializer = ir.Constant(counters, [0, 0])
        getter = ir.Function(self.module, ir.FunctionType(ir.VoidType(), [self.i64.as_pointer()]),
                             name=f"{prefix}_allocations")
        gb = ir.IRBuilder(getter.append_basic_block("entry"))
        for i in range(2):
            cell = gb.gep(self.allocs, [ir.Constant(ir.IntType(32), 0), ir.Constant(ir.IntType(32), i)])
            gb.store(gb.load_atomic(cell, "monotonic", 8), gb.gep(getter.args[0], [ir.Constant(self.i64, i)]))
        gb.ret_void()

    def count(self, builder: Any, which: int) -> None:
        ir = _ir()
        cell = builder.gep(self.allocs, [ir.Constant(ir.IntType(32), 0), ir.Constant(ir.IntType(32), which)])
        builder.atomic_rmw("add", cell, ir.Constant(self.i64, 1), "monotonic")

    def lane_loop(self, s: ast.For) -> bool:
        """Whether a loop is a batch kernel's loop over flights, emitted as vector code:
        `for l in range(K)`, K a multiple of the vector width, or `for l in range(min(nl, W))`
        (nl the kernel's lane count: its caller rounds it up to a multiple of the width,
        lanes.py)."""
        if not self.width or not (isinstance(s.target, ast.Name) and s.target.id == LANE):
            return False
        it = s.iter
        if not (isinstance(it, ast.Call) and _dotted(it.func) == "range" and len(it.args) == 1):
            return False
        if _lane_count(it.args[0]) is not None:
            return True
        k = _const_int(it.args[0])
        return k is not None and k > 0 and k % self.width == 0

    def intrinsic(self, name: str, t: Any, n: int = 1) -> Any:
        """An LLVM intrinsic of n arguments of type t (scalar or a lane vector)."""
        ir = _ir()
        if not is_vec(t):
            return self.module.declare_intrinsic(name, [self.lt(t)])
        full = f"{name}.v{self.width}f64" if elem(t) == F64 else f"{name}.v{self.width}i64"
        fn = self.module.globals.get(full)
        if fn is None:
            fn = ir.Function(self.module, ir.FunctionType(self.lt(t), [self.lt(t)] * n), name=full)
        return fn

    def lt(self, t: Any) -> Any:
        ir = _ir()
        if is_vec(t):
            return ir.VectorType(self.lt(elem(t)), self.width)
        if t == F64:
            return self.f64
        if t in (I64, U64):
            return self.i64
        if t == B1:
            return self.i1
        if isinstance(t, TupT):
            return ir.LiteralStructType([self.lt(x) for x in t.items])
        raise NativeError(f"no LLVM type for {t}")

    def signature(self, name: str, argtypes: tuple) -> tuple[dict, Any]:
        key = (name, argtypes)
        if key not in self._sigs:
            self._sigs[key] = ({}, None)  # recursion guard
            self._sigs[key] = Typer(self.mod, self).function(self.mod.functions[name], argtypes)
        return self._sigs[key]

    def helper(self, name: str, argtypes: tuple) -> Any:
        """An internal, always-inlined function of scalar arguments."""
        ir = _ir()
        key = (name, argtypes)
        fn = self._fns.get(key)
        if fn is None:
            env, ret = self.signature(name, argtypes)
            fnty = ir.FunctionType(ir.VoidType() if ret is None else self.lt(ret),
                                   [self.lt(t) for t in argtypes])
            fn = ir.Function(self.module, fnty, name=f"{self.prefix}.{name}.{len(self._fns)}")
            fn.linkage = "internal"
            fn.attributes.add("alwaysinline")
            self._fns[key] = fn
            FunctionEmitter(self, self.mod.functions[name], env, ret, fn,
                            [Val(t, a) for t, a in zip(argtypes, fn.args, strict=True)]).emit()
        return fn

    def entry(self, name: str, argtypes: tuple, symbol: str) -> tuple[list, Any]:
        """The C-ABI kernel: arrays as (data pointer, dims...), records as their fields'.
        Returns the ctypes argument types and the return type."""
        ir = _ir()
        env, ret = self.signature(name, argtypes)
        lltypes: list[Any] = []
        ctypes_args: list[Any] = []

        def add_array(t: ArrT) -> None:
            elem = self.i8 if t.dtype == B1 else self.lt(t.dtype)
            lltypes.append(elem.as_pointer())
            ctypes_args.append(ctypes.c_void_p)
            lltypes.extend([self.i64] * t.ndim)
            ctypes_args.extend([ctypes.c_int64] * t.ndim)

        for t in argtypes:
            if isinstance(t, ArrT):
                add_array(t)
            elif isinstance(t, RecT):
                for _, ft in t.fields:
                    add_array(ft)
            else:
                lltypes.append(self.i8 if t == B1 else self.lt(t))
                ctypes_args.append({F64: ctypes.c_double, I64: ctypes.c_int64, U64: ctypes.c_uint64,
                                    B1: ctypes.c_bool}[t])
        if isinstance(ret, TupT):
            raise NativeError(f"{name}: an entry cannot return a tuple")
        restype = None if ret is None else self.lt(ret)
        fn = ir.Function(self.module, ir.FunctionType(ir.VoidType() if ret is None else
                                                      (self.i8 if ret == B1 else restype), lltypes),
                         name=symbol)
        it = iter(fn.args)
        values: list[Any] = []

        def take_array(t: ArrT) -> ArrV:
            ptr = next(it)
            ptr.add_attribute("noalias")
            return ArrV(t, ptr, tuple(next(it) for _ in range(t.ndim)))

        for t in argtypes:
            if isinstance(t, ArrT):
                values.append(take_array(t))
            elif isinstance(t, RecT):
                values.append(RecV(t, {n: take_array(ft) for n, ft in t.fields}))
            else:
                a = next(it)
                values.append(Val(t, a))
        em = FunctionEmitter(self, self.mod.functions[name], env, ret, fn, values, entry=True)
        em.emit()
        self.written[symbol] = em.stored
        res = {None: None, F64: ctypes.c_double, I64: ctypes.c_int64, U64: ctypes.c_uint64,
               B1: ctypes.c_bool}[ret]
        return ctypes_args, res


class _Loop(NamedTuple):
    cont: Any
    brk: Any


class FunctionEmitter:
    """One function's body: a stack slot per variable, blocks for ifs and loops."""

    def __init__(self, comp: Compiler, fn: ast.FunctionDef, env: dict, ret: Any, llfn: Any,
                 args: list, entry: bool = False) -> None:
        ir = _ir()
        self.c = comp
        self.fn = fn
        self.env = env
        self.ret = ret
        self.llfn = llfn
        self.entry = entry
        self.stored: set[str] = set()
        self.block0 = llfn.append_basic_block("entry")
        self.b = ir.IRBuilder(self.block0)
        self.slots: dict[str, Any] = {}
        self.arrays: dict[str, Any] = {}  # array and record variables: fixed values
        self.frees: list[Any] = []  # slots of arrays this function allocated
        self.loops: list[_Loop] = []
        self.dead: set[Any] = set()
        self.view_slots: dict[str, tuple[Any, Any]] = {}
        self.lane_base: Any = None  # in a loop over flights: the index of its first lane
        self.view_base: dict[str, str] = {}  # a view's array, for the arguments it writes
        names = [a.arg for a in fn.args.args]
        # A loop over flights' own values (assigned at its top, never read before) are kept as
        # SSA values, not in stack slots: LLVM's SROA made registers of them anyway, and most
        # of a batch kernel's IR was the slots' loads and stores. Such a name touched anywhere
        # else is refused (the kernel then compiles as before).
        self.ssa: dict[str, Val] = {}  # the current loop over flights' values
        self.ssa_ever: set[str] = set()
        self.read: set[str] = set()  # names read from their slot so far
        self.lane_top = False  # emitting a statement at the top of a loop over flights
        # a lane vector of int64 made by fptosi of an integral float (math.floor), and that
        # float: converted back, it is the float itself (AVX2 has no vector int64 conversions:
        # LLVM does them lane by lane)
        self.integral: dict[int, tuple[Any, Val]] = {}
        for name, t in env.items():
            if isinstance(t, ArrT | RecT):
                continue
            if name in names:
                self.slots[name] = self.b.alloca(comp.lt(t), name=name)
        for name, v in zip(names, args, strict=True):
            if isinstance(v, ArrV | RecV):
                self.arrays[name] = v
            else:
                arg = v.v
                if v.t == B1 and entry:
                    arg = self.b.icmp_unsigned("!=", arg, ir.Constant(comp.i8, 0))
                self.b.store(self.cast(Val(v.t, arg), env[name]).v, self.slots[name])

    # -- values
    def const(self, t: str, value: Any) -> Val:
        ir = _ir()
        if is_vec(t):
            c = self.const(elem(t), value).v
            return Val(t, ir.Constant(self.c.lt(t), [c.constant] * self.c.width))
        if t == F64:
            return Val(F64, ir.Constant(self.c.f64, float(value)))
        if t == B1:
            return Val(B1, ir.Constant(self.c.i1, int(bool(value))))
        return Val(t, ir.Constant(self.c.i64, int(value) & (2**64 - 1) if t == U64 else int(value)))

    def splat(self, v: Val, t: Any) -> Val:
        """A scalar in every lane of a vector of type t (v already of t's scalar type)."""
        ir = _ir()
        w = self.c.width
        undef = ir.Constant(self.c.lt(t), ir.Undefined)
        one = self.b.insert_element(undef, v.v, ir.Constant(ir.IntType(32), 0))
        return Val(t, self.b.shuffle_vector(one, ir.Constant(self.c.lt(t), ir.Undefined),
                                            ir.Constant(ir.VectorType(ir.IntType(32), w), [0] * w)))

    def cast(self, v: Val, t: Any) -> Val:
        ir = _ir()
        b = self.b
        if v.t == t:
            return v
        if is_vec(t) and not isinstance(v.t, TupT):
            if not is_vec(v.t):
                return self.splat(self.cast(v, elem(t)), t)
            et, ev, dst = elem(t), elem(v.t), self.c.lt(t)
            hit = self.integral.get(id(v.v))
            if et == F64 and hit is not None and hit[0] is v.v:
                return Val(t, self._integral_float(hit[1].v))
            if et == F64:
                return Val(t, b.sitofp(v.v, dst) if ev == I64 else b.uitofp(v.v, dst))
            if et in (I64, U64):
                if ev == B1:
                    return Val(t, b.zext(v.v, dst))
                if ev == F64:
                    return Val(t, b.fptosi(v.v, dst) if et == I64 else b.fptoui(v.v, dst))
                return Val(t, v.v)
            return self.truth(v)
        if is_vec(v.t):
            raise NativeError(f"a flight's value ({v.t}) where one {t} is needed")
        if isinstance(t, TupT):
            if not isinstance(v.t, TupT):
                raise NativeError(f"cannot cast {v.t} to {t}")
            out = ir.Constant(self.c.lt(t), ir.Undefined)
            for i, it in enumerate(t.items):
                item = self.cast(Val(v.t.items[i], b.extract_value(v.v, i)), it)
                out = b.insert_value(out, item.v, i)
            return Val(t, out)
        if t == F64:
            if v.t == I64:
                return Val(F64, b.sitofp(v.v, self.c.f64))
            return Val(F64, b.uitofp(v.v, self.c.f64))  # u64, b1
        if t in (I64, U64):
            if v.t == B1:
                return Val(t, b.zext(v.v, self.c.i64))
            if v.t == F64:
                return Val(t, b.fptosi(v.v, self.c.i64) if t == I64 else b.fptoui(v.v, self.c.i64))
            return Val(t, v.v)
        if t == B1:
            return self.truth(v)
        raise NativeError(f"cannot cast {v.t} to {t}")

    def _integral_float(self, f: Any) -> Any:
        """sitofp(fptosi(f)) for an integral float vector f, without the conversions: f where
        it is within int64 (plus 0.0: -0.0 comes back as +0.0), else -2^63, x86's integer
        indefinite (NaN and the infinities included)."""
        b = self.b
        fits = b.fcmp_ordered("<", b.call(self.c.intrinsic("llvm.fabs", VF64), [f]),
                              self.const(VF64, 2.0**63).v)
        return b.select(fits, b.fadd(f, self.const(VF64, 0.0).v), self.const(VF64, -(2.0**63)).v)

    def truth(self, v: Val) -> Val:
        ir = _ir()
        if is_vec(v.t):
            if v.t == VB1:
                return v
            if v.t == VF64:
                return Val(VB1, self.b.fcmp_unordered("!=", v.v, self.const(VF64, 0.0).v))
            return Val(VB1, self.b.icmp_signed("!=", v.v, self.const(v.t, 0).v))
        if v.t == B1:
            return v
        if v.t == F64:
            return Val(B1, self.b.fcmp_unordered("!=", v.v, ir.Constant(self.c.f64, 0.0)))
        if v.t in (I64, U64):
            return Val(B1, self.b.icmp_signed("!=", v.v, ir.Constant(self.c.i64, 0)))
        raise NativeError(f"truth value of {v.t}")

    # -- statements
    def emit(self) -> None:
        if self.c.width and _straight(self.fn):  # a helper of the loops over flights: SSA too
            for st in self.fn.body:
                self.lane_top = isinstance(st, ast.Assign)
                self.stmt(st)
                self.lane_top = False
        else:
            self.block(self.fn.body)
        if self.b.block in self.dead:
            self.b.unreachable()
        elif not self.b.block.is_terminated:
            if self.ret is not None:
                raise NativeError(f"{self.fn.name}: can end without returning a value")
            self._return(None)
            self.b.unreachable()

    def _return(self, v: Val | None) -> None:
        for slot in self.frees:
            self.b.call(self._libc("free"), [self.b.load(slot)])
            self.c.count(self.b, 1)
        if v is None:
            self.b.ret_void()
        else:
            v = self.cast(v, self.ret)
            if self.entry and self.ret == B1:
                self.b.ret(self.b.zext(v.v, self.c.i8))
            else:
                self.b.ret(v.v)
        self._dead()

    def _dead(self) -> None:
        """Code after a return, break or continue: a block nothing branches to."""
        blk = self.llfn.append_basic_block("dead")
        self.dead.add(blk)
        self.b.position_at_end(blk)

    def _libc(self, name: str) -> Any:
        ir = _ir()
        fns = {"malloc": ir.FunctionType(self.c.i8.as_pointer(), [self.c.i64]),
               "calloc": ir.FunctionType(self.c.i8.as_pointer(), [self.c.i64, self.c.i64]),
               "free": ir.FunctionType(ir.VoidType(), [self.c.i8.as_pointer()])}
        fn = self.c.module.globals.get(name)
        return fn if fn is not None else ir.Function(self.c.module, fns[name], name=name)

    def block(self, body: list[ast.stmt]) -> None:
        for s in body:
            self.stmt(s)

    def stmt(self, s: ast.stmt) -> None:  # noqa: C901
        b = self.b
        if isinstance(s, ast.Assign):
            if len(s.targets) != 1:
                raise NativeError(f"line {s.lineno}: chained assignment")
            self.assign(s.targets[0], s.value)
        elif isinstance(s, ast.AugAssign):
            target = s.target
            load = ast.copy_location(ast.Name(target.id, ast.Load()), target) \
                if isinstance(target, ast.Name) else target
            self.store(target, self.binop(s.op, self.expr(load), self.expr(s.value), s.value))
        elif isinstance(s, ast.If):
            cond = self.truth(self.expr(s.test)).v
            then = self.llfn.append_basic_block("then")
            other = self.llfn.append_basic_block("else") if s.orelse else None
            after = self.llfn.append_basic_block("endif")
            b.cbranch(cond, then, other or after)
            b.position_at_end(then)
            self.block(s.body)
            if not b.block.is_terminated:
                b.branch(after)
            if other is not None:
                b.position_at_end(other)
                self.block(s.orelse)
                if not b.block.is_terminated:
                    b.branch(after)
            b.position_at_end(after)
        elif isinstance(s, ast.For):
            self._for(s)
        elif isinstance(s, ast.While):
            head = self.llfn.append_basic_block("while")
            body = self.llfn.append_basic_block("do")
            after = self.llfn.append_basic_block("endwhile")
            b.branch(head)
            b.position_at_end(head)
            b.cbranch(self.truth(self.expr(s.test)).v, body, after)
            b.position_at_end(body)
            self.loops.append(_Loop(head, after))
            self.block(s.body)
            self.loops.pop()
            if not b.block.is_terminated:
                b.branch(head)
            b.position_at_end(after)
        elif isinstance(s, ast.Return):
            self._return(None if s.value is None else self.expr(s.value))
        elif isinstance(s, ast.Break | ast.Continue):
            if not self.loops:
                raise NativeError(f"line {s.lineno}: break outside a loop")
            if self.loops[-1].brk is None:
                raise NativeError(f"line {s.lineno}: break out of a loop over flights")
            b.branch(self.loops[-1].brk if isinstance(s, ast.Break) else self.loops[-1].cont)
            self._dead()
        elif isinstance(s, ast.Expr):
            if not isinstance(s.value, ast.Constant):
                self.expr(s.value)
        elif isinstance(s, ast.Pass):
            pass
        else:
            raise NativeError(f"line {s.lineno}: statement {type(s).__name__}")

    def _for(self, s: ast.For) -> None:
        ir = _ir()
        b = self.b
        it = s.iter
        if not (isinstance(it, ast.Call) and _dotted(it.func) == "range" and 1 <= len(it.args) <= 3
                and isinstance(s.target, ast.Name) and not s.orelse):
            raise NativeError(f"line {s.lineno}: only `for name in range(...)` loops")
        if self.c.lane_loop(s):
            self._lanes(s)
            return
        args = [self.cast(self.expr(a), I64).v for a in it.args]
        start, stop = (ir.Constant(self.c.i64, 0), args[0]) if len(args) == 1 else (args[0], args[1])
        step = 1
        if len(it.args) == 3:
            step = _const_int(it.args[2])
            if not step:
                raise NativeError(f"line {s.lineno}: a range's step must be a non-zero constant")
        counter = self._entry_alloca(self.c.i64, "i")
        b.store(start, counter)
        head = self.llfn.append_basic_block("for")
        body = self.llfn.append_basic_block("body")
        latch = self.llfn.append_basic_block("next")
        after = self.llfn.append_basic_block("endfor")
        b.branch(head)
        b.position_at_end(head)
        i = b.load(counter)
        b.cbranch(b.icmp_signed("<" if step > 0 else ">", i, stop), body, after)
        b.position_at_end(body)
        b.store(self.cast(Val(I64, i), self.env[s.target.id]).v, self.slot(s.target.id))
        self.loops.append(_Loop(latch, after))
        self.block(s.body)
        self.loops.pop()
        if not b.block.is_terminated:
            b.branch(latch)
        b.position_at_end(latch)
        b.store(b.add(b.load(counter), ir.Constant(self.c.i64, step)), counter)
        b.branch(head)
        b.position_at_end(after)

    def _lanes(self, s: ast.For) -> None:
        """A loop over flights as vector code: `width` flights an iteration, `l` the vector of
        their indices, a[c + l] a vector load or store of `width` consecutive entries."""
        ir = _ir()
        b = self.b
        w = self.c.width
        count = s.iter.args[0]
        most = _lane_count(count)
        if most is None:
            stop = ir.Constant(self.c.i64, _const_int(count))
        else:  # min(nl, W): without the bound the kernels flew 2-4% slower (docs/engine.md)
            nl = self.cast(self.expr(count.args[0]), I64).v
            limit = ir.Constant(self.c.i64, most)
            stop = b.select(b.icmp_signed("<", nl, limit), nl, limit)
        counter = self._entry_alloca(self.c.i64, "l0")
        b.store(ir.Constant(self.c.i64, 0), counter)
        body = self.llfn.append_basic_block("lanes.body")
        after = self.llfn.append_basic_block("lanes.end")
        # at least one vector (nl >= the width: lanes.lanes_flown), so the test is at the
        # end: a loop LLVM need not guard (as one of a constant count)
        b.branch(body)
        b.position_at_end(body)
        i = b.load(counter)
        lanes = b.add(self.splat(Val(I64, i), VI64).v, ir.Constant(self.c.lt(VI64), list(range(w))))
        b.store(lanes, self.slot(LANE))
        saved, self.lane_base = self.lane_base, i
        self.loops.append(_Loop(None, None))  # break / continue: refused in stmt
        for st in s.body:
            self.lane_top = isinstance(st, ast.Assign)
            self.stmt(st)
            self.lane_top = False
        self.loops.pop()
        self.lane_base = saved
        self.ssa.clear()  # its values are this loop's
        if b.block.is_terminated:
            raise NativeError(f"line {s.lineno}: a loop over flights that jumps")
        nxt = b.add(b.load(counter), ir.Constant(self.c.i64, w))
        b.store(nxt, counter)
        b.cbranch(b.icmp_signed("<", nxt, stop), body, after)
        b.position_at_end(after)

    def slot(self, name: str) -> Any:
        """A variable's stack slot, made (in the entry block) where it is first used."""
        slot = self.slots.get(name)
        if slot is None:
            slot = self.slots[name] = self._entry_alloca(self.c.lt(self.env[name]), name)
        return slot

    def _entry_alloca(self, ty: Any, name: str) -> Any:
        here = self.b.block
        with self.b.goto_block(self.block0):
            self.b.position_at_start(self.block0)
            slot = self.b.alloca(ty, name=name)
        self.b.position_at_end(here)
        return slot

    def assign(self, target: ast.expr, value: ast.expr) -> None:
        if isinstance(target, ast.Tuple):
            if isinstance(value, ast.Tuple):  # every right-hand side first
                vals = [self.expr(v) for v in value.elts]
                for tg, v in zip(target.elts, vals, strict=True):
                    self.store(tg, v)
                return
            v = self.expr(value)
            if not isinstance(v.t, TupT):
                raise NativeError(f"line {target.lineno}: cannot unpack {v.t}")
            for i, tg in enumerate(target.elts):
                self.store(tg, Val(v.t.items[i], self.b.extract_value(v.v, i)))
            return
        if isinstance(target, ast.Name) and isinstance(self.env.get(target.id), ArrT | RecT):
            v = self.array_value(value)
            if isinstance(value, ast.Subscript):  # a view: may be assigned again (in a loop)
                slots = self.view_slots.get(target.id)
                if slots is None:
                    slots = self.view_slots[target.id] = (
                        self._entry_alloca(v.ptr.type, target.id),
                        self._entry_alloca(self.c.i64, f"{target.id}.n"))
                base = value.value
                if isinstance(base, ast.Name):
                    self.view_base[target.id] = self.view_base.get(base.id, base.id)
                self.b.store(v.ptr, slots[0])
                self.b.store(v.shape[0], slots[1])
            else:
                self.arrays[target.id] = v
            return
        self.store(target, self.expr(value))

    def array_value(self, value: ast.expr) -> Any:
        ir = _ir()
        b = self.b
        if isinstance(value, ast.Name):
            if value.id in self.view_slots:
                ptr, n = self.view_slots[value.id]
                return ArrV(self.env[value.id], b.load(ptr), (b.load(n),))
            return self.arrays[value.id]
        if isinstance(value, ast.Subscript) and isinstance(value.slice, ast.Slice):
            base = self.array_value(value.value)
            n = base.shape[0]
            zero = ir.Constant(self.c.i64, 0)

            def bound(x: ast.expr | None, default: Any) -> Any:  # Python's: wrapped, clamped
                if x is None:
                    return default
                i = self.cast(self.expr(x), I64).v
                i = b.select(b.icmp_signed("<", i, zero), b.add(i, n), i)
                i = b.select(b.icmp_signed("<", i, zero), zero, i)
                return b.select(b.icmp_signed(">", i, n), n, i)

            lo, hi = bound(value.slice.lower, zero), bound(value.slice.upper, n)
            size = b.sub(hi, lo)
            size = b.select(b.icmp_signed("<", size, zero), zero, size)
            return ArrV(base.t, b.gep(base.ptr, [lo], inbounds=True), (size,))
        if isinstance(value, ast.Attribute):
            return self.arrays[value.value.id].fields[value.attr]  # type: ignore[attr-defined]
        if isinstance(value, ast.Call) and _dotted(value.func) in ("np.zeros", "np.empty"):
            if self.loops or b.block is not self.block0:
                raise NativeError(f"line {value.lineno}: new arrays only at a function's top level")
            dims = value.args[0].elts if isinstance(value.args[0], ast.Tuple) else [value.args[0]]
            shape = tuple(self.cast(self.expr(x), I64).v for x in dims)
            n = shape[0]
            for dd in shape[1:]:
                n = b.mul(n, dd)
            raw = b.call(self._libc("calloc"), [n, ir.Constant(self.c.i64, 8)])
            self.c.count(b, 0)
            slot = self._entry_alloca(self.c.i8.as_pointer(), "heap")
            b.store(raw, slot)
            self.frees.append(slot)
            return ArrV(ArrT(F64, len(shape)), b.bitcast(raw, self.c.f64.as_pointer()), shape)
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Attribute) \
                and value.func.attr == "copy" and not value.args:
            if self.loops or b.block is not self.block0:
                raise NativeError(f"line {value.lineno}: .copy() only at a function's top level")
            src = self.array_value(value.func.value)
            n = self._size(src)
            itemsize = 1 if src.t.dtype == B1 else 8
            nbytes = b.mul(n, ir.Constant(self.c.i64, itemsize))
            raw = b.call(self._libc("malloc"), [nbytes])
            self.c.count(b, 0)
            slot = self._entry_alloca(self.c.i8.as_pointer(), "heap")
            b.store(raw, slot)
            self.frees.append(slot)
            b.call(self.c.module.declare_intrinsic("llvm.memcpy", [self.c.i8.as_pointer(),
                                                                     self.c.i8.as_pointer(), self.c.i64]),
                   [raw, b.bitcast(src.ptr, self.c.i8.as_pointer()), nbytes, ir.Constant(self.c.i1, 0)])
            return ArrV(src.t, b.bitcast(raw, src.ptr.type), src.shape)
        raise NativeError(f"line {value.lineno}: array value {ast.dump(value)[:60]}")

    def _size(self, a: ArrV) -> Any:
        n = a.shape[0]
        for d in a.shape[1:]:
            n = self.b.mul(n, d)
        return n

    def store(self, target: ast.expr, v: Val) -> None:
        if isinstance(target, ast.Name):
            if target.id == "_" and target.id not in self.env:
                return
            t = self.env[target.id]
            if self.lane_top and target.id not in self.read and target.id not in self.slots:
                self.ssa[target.id] = self.cast(v, t)
                self.ssa_ever.add(target.id)
                return
            if target.id in self.ssa_ever:
                raise NativeError(f"line {target.lineno}: {target.id}, a flight's value, assigned again")
            self.b.store(self.cast(v, t).v, self.slot(target.id))
        elif isinstance(target, ast.Subscript):
            arr, ptr, lanes = self.element(target)
            if isinstance(target.value, ast.Name):
                self.stored.add(self.view_base.get(target.value.id, target.value.id))
            elif isinstance(target.value, ast.Attribute):
                self.stored.add(_dotted(target.value) or "")
            if lanes:
                vt = "v" + arr.t.dtype
                x = self.cast(v, vt).v
                if arr.t.dtype == B1:
                    x = self.b.zext(x, _ir().VectorType(self.c.i8, self.c.width))
                self.b.store(x, self.b.bitcast(ptr, x.type.as_pointer()), align=8 if arr.t.dtype != B1 else 1)
            elif is_vec(v.t):
                raise NativeError(f"line {target.lineno}: a flight's value stored to one entry")
            elif arr.t.dtype == B1:
                self.b.store(self.b.zext(self.truth(v).v, self.c.i8), ptr)
            else:
                self.b.store(self.cast(v, arr.t.dtype).v, ptr)
        else:
            raise NativeError(f"line {target.lineno}: assignment to {type(target).__name__}")

    def element(self, e: ast.Subscript) -> tuple[ArrV, Any, bool]:
        """The array, the address of the element, and whether it is a flight's (the first of
        `width` consecutive entries, in a loop over flights)."""
        ir = _ir()
        b = self.b
        arr = self.array_value(e.value)
        idx = e.slice.elts if isinstance(e.slice, ast.Tuple) else [e.slice]
        if len(idx) != arr.t.ndim:
            raise NativeError(f"line {e.lineno}: {len(idx)} indices into a {arr.t.ndim}-d array")
        if self.lane_base is not None and any(_uses_lane(i) for i in idx):
            rest = _lane_rest(idx[0]) if arr.t.ndim == 1 else None
            if rest is None:
                raise NativeError(f"line {e.lineno}: a flight's index that is not a[c + l]")
            off = self.lane_base if rest is _NO_REST else \
                b.add(self.cast(self.expr(rest), I64).v, self.lane_base)
            return arr, b.gep(arr.ptr, [off], inbounds=True), True
        offset = None
        for k, ie in enumerate(idx):
            c = _const_int(ie)
            dim = arr.shape[k]
            if c is not None:
                i = ir.Constant(self.c.i64, c) if c >= 0 else b.add(dim, ir.Constant(self.c.i64, c))
            else:
                iv = self.expr(ie)
                if iv.t == F64:
                    raise NativeError(f"line {e.lineno}: a float index")
                i = self.cast(iv, I64).v
                if iv.t == I64:  # numba's wraparound of a negative index
                    i = b.select(b.icmp_signed("<", i, ir.Constant(self.c.i64, 0)), b.add(i, dim), i)
            offset = i if offset is None else b.add(b.mul(offset, dim), i)
        return arr, b.gep(arr.ptr, [offset], inbounds=True), False

    # -- expressions
    def expr(self, e: ast.expr) -> Val:  # noqa: C901
        ir = _ir()
        b = self.b
        if isinstance(e, ast.Constant):
            t = B1 if isinstance(e.value, bool) else I64 if isinstance(e.value, int) else F64
            return self.const(t, e.value)
        if isinstance(e, ast.Name):
            v = self.ssa.get(e.id)
            if v is not None:
                return v
            if e.id in self.ssa_ever:
                raise NativeError(f"line {e.lineno}: {e.id}, a flight's value, read outside its loop")
            if e.id in self.env and not isinstance(self.env[e.id], ArrT | RecT):
                self.read.add(e.id)
                return Val(self.env[e.id], b.load(self.slot(e.id)))
            what = self.c.mod.names.get(e.id)
            if what is not None and what[0] == "const":
                return self.const(what[1], what[2])
            raise NativeError(f"line {e.lineno}: {e.id} is not a value")
        if isinstance(e, ast.Attribute):
            d = _dotted(e)
            if d is not None and d.startswith("math.") and e.attr in _MATH_CONST:
                return self.const(F64, _MATH_CONST[e.attr])
            if e.attr == "size":
                return Val(I64, self._size(self.array_value(e.value)))
            raise NativeError(f"line {e.lineno}: attribute {e.attr}")
        if isinstance(e, ast.BinOp):
            return self.binop(e.op, self.expr(e.left), self.expr(e.right), e.right)
        if isinstance(e, ast.UnaryOp):
            a = self.expr(e.operand)
            if isinstance(e.op, ast.Not):
                tv = self.truth(a)
                return Val(tv.t, b.not_(tv.v))
            if isinstance(e.op, ast.UAdd):
                return a
            if isinstance(e.op, ast.USub):
                if elem(a.t) == F64:
                    return Val(a.t, b.fsub(self.const(a.t, -0.0).v, a.v))
                a = self.cast(a, lift(I64, a.t)) if elem(a.t) == B1 else a
                return Val(a.t, b.neg(a.v))
            raise NativeError(f"line {e.lineno}: unary {type(e.op).__name__}")
        if isinstance(e, ast.Compare):
            out = None
            left = self.expr(e.left)
            for op, ce in zip(e.ops, e.comparators, strict=True):
                right = self.expr(ce)
                r = Val(lift(B1, left.t, right.t), self.compare(op, left, right, e))
                if out is not None:
                    t = lift(B1, out.t, r.t)
                    r = Val(t, b.and_(self.cast(out, t).v, self.cast(r, t).v))
                out = r
                left = right
            return out
        if isinstance(e, ast.BoolOp):
            vals = [self.truth(self.expr(v)) for v in e.values]
            t = lift(B1, *(v.t for v in vals))
            out = self.cast(vals[0], t).v
            for v in vals[1:]:
                x = self.cast(v, t).v
                out = b.and_(out, x) if isinstance(e.op, ast.And) else b.or_(out, x)
            return Val(t, out)
        if isinstance(e, ast.IfExp):
            t = Typer(self.c.mod, self.c)
            t.env = self.env
            rt = t.expr(e)
            slot = self._entry_alloca(self.c.lt(rt), "ifexp")
            then = self.llfn.append_basic_block("ifthen")
            other = self.llfn.append_basic_block("ifelse")
            after = self.llfn.append_basic_block("ifend")
            b.cbranch(self.truth(self.expr(e.test)).v, then, other)
            for blk, branch in ((then, e.body), (other, e.orelse)):
                b.position_at_end(blk)
                b.store(self.cast(self.expr(branch), rt).v, slot)
                b.branch(after)
            b.position_at_end(after)
            return Val(rt, b.load(slot))
        if isinstance(e, ast.Subscript):
            if isinstance(e.value, ast.Attribute) and e.value.attr == "shape":
                arr = self.array_value(e.value.value)
                return Val(I64, arr.shape[_const_int(e.slice)])  # type: ignore[index]
            arr, ptr, lanes = self.element(e)
            if lanes:
                vt = "v" + arr.t.dtype
                lt = _ir().VectorType(self.c.i8, self.c.width) if arr.t.dtype == B1 else self.c.lt(vt)
                v = b.load(b.bitcast(ptr, lt.as_pointer()), align=1 if arr.t.dtype == B1 else 8)
                if arr.t.dtype == B1:
                    return Val(VB1, b.icmp_unsigned("!=", v, ir.Constant(lt, [0] * self.c.width)))
                return Val(vt, v)
            v = b.load(ptr)
            if arr.t.dtype == B1:
                return Val(B1, b.icmp_unsigned("!=", v, ir.Constant(self.c.i8, 0)))
            return Val(arr.t.dtype, v)
        if isinstance(e, ast.Tuple):
            vals = [self.expr(x) for x in e.elts]
            t = TupT(tuple(v.t for v in vals))
            out = ir.Constant(self.c.lt(t), ir.Undefined)
            for i, v in enumerate(vals):
                out = b.insert_value(out, v.v, i)
            return Val(t, out)
        if isinstance(e, ast.Call):
            return self.call(e)
        raise NativeError(f"line {e.lineno}: {type(e).__name__}")

    def compare(self, op: ast.cmpop, a: Val, c: Val, e: ast.expr) -> Any:
        b = self.b
        sym = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
               ast.NotEq: "!="}.get(type(op))
        if sym is None:
            raise NativeError(f"line {e.lineno}: comparison {type(op).__name__}")
        t = _arith(a.t, c.t) if not (elem(a.t) == elem(c.t) == B1) else lift(B1, a.t, c.t)
        if elem(t) == B1:
            t = lift(I64, t)
        x, y = self.cast(a, t).v, self.cast(c, t).v
        if elem(t) == F64:
            return b.fcmp_unordered(sym, x, y) if sym == "!=" else b.fcmp_ordered(sym, x, y)
        return b.icmp_unsigned(sym, x, y) if elem(t) == U64 else b.icmp_signed(sym, x, y)

    def binop(self, op: ast.operator, a: Val, c: Val, right: ast.expr) -> Val:  # noqa: C901
        b = self.b
        typer = Typer(self.c.mod, self.c)
        t = typer.binop(op, a.t, c.t, right)
        if isinstance(op, ast.Pow):
            k = _const_int(right)
            if k is not None:  # numba's static power: binary powering from one, unrolled
                x = self.cast(a, t).v
                one = self.const(t, 1.0 if elem(t) == F64 else 1).v
                mul = b.fmul if elem(t) == F64 else b.mul
                res, e = one, abs(k)
                while e:
                    if e & 1:
                        res = mul(res, x)
                    e >>= 1
                    if e:
                        x = mul(x, x)
                if k < 0:
                    if elem(t) != F64:
                        raise NativeError(f"line {right.lineno}: an integer to a negative power")
                    res = b.fdiv(self.const(t, 1.0).v, res)
                return Val(t, res)
            ft = lift(F64, t)
            fn = self.c.intrinsic("llvm.pow", ft, 2)
            return Val(ft, b.call(fn, [self.cast(a, ft).v, self.cast(c, ft).v]))
        if isinstance(op, ast.Div):
            return Val(t, b.fdiv(self.cast(a, t).v, self.cast(c, t).v))
        if elem(t) == B1:  # & | ^ of two bools
            f = {ast.BitAnd: b.and_, ast.BitOr: b.or_, ast.BitXor: b.xor}[type(op)]
            return Val(t, f(self.cast(a, t).v, self.cast(c, t).v))
        if is_vec(t) and isinstance(op, ast.FloorDiv | ast.Mod):
            raise NativeError(f"line {right.lineno}: // or % of a flight's value")
        x, y = self.cast(a, t).v, self.cast(c, t).v
        if elem(t) == F64:
            if isinstance(op, ast.Add):
                return Val(t, b.fadd(x, y))
            if isinstance(op, ast.Sub):
                return Val(t, b.fsub(x, y))
            if isinstance(op, ast.Mult):
                return Val(t, b.fmul(x, y))
            if isinstance(op, ast.FloorDiv | ast.Mod):
                return Val(F64, self._float_divmod(x, y, isinstance(op, ast.Mod)))
        else:
            simple = {ast.Add: b.add, ast.Sub: b.sub, ast.Mult: b.mul, ast.BitAnd: b.and_,
                      ast.BitOr: b.or_, ast.BitXor: b.xor, ast.LShift: b.shl}
            if type(op) in simple:
                return Val(t, simple[type(op)](x, y))
            if isinstance(op, ast.RShift):
                return Val(t, b.lshr(x, y) if elem(t) == U64 else b.ashr(x, y))
            if isinstance(op, ast.FloorDiv | ast.Mod):
                return Val(t, self._int_divmod(x, y, isinstance(op, ast.Mod), elem(t) == U64))
        raise NativeError(f"line {right.lineno}: {type(op).__name__} of {t}")

    def _int_divmod(self, x: Any, y: Any, want_mod: bool, unsigned: bool) -> Any:
        """Python's floor division and modulo (a zero divisor gives 0, as numba's does
        with error_model='numpy')."""
        ir = _ir()
        b = self.b
        zero = ir.Constant(self.c.i64, 0)
        if unsigned:
            safe = b.select(b.icmp_unsigned("==", y, zero), ir.Constant(self.c.i64, 1), y)
            r = b.urem(x, safe) if want_mod else b.udiv(x, safe)
            return b.select(b.icmp_unsigned("==", y, zero), zero, r)
        isz = b.icmp_signed("==", y, zero)
        safe = b.select(isz, ir.Constant(self.c.i64, 1), y)
        q = b.sdiv(x, safe)
        r = b.srem(x, safe)
        # floor: where the remainder is non-zero and its sign differs from the divisor's
        adjust = b.and_(b.icmp_signed("!=", r, zero),
                        b.icmp_signed("!=", b.icmp_signed("<", r, zero), b.icmp_signed("<", safe, zero)))
        if want_mod:
            out = b.select(adjust, b.add(r, safe), r)
        else:
            out = b.select(adjust, b.sub(q, ir.Constant(self.c.i64, 1)), q)
        return b.select(isz, zero, out)

    def _float_divmod(self, x: Any, y: Any, want_mod: bool) -> Any:
        """CPython's float_divmod as numba writes it (real_divmod_func_body), with selects."""
        ir = _ir()
        b = self.b
        zero, one = ir.Constant(self.c.f64, 0.0), ir.Constant(self.c.f64, 1.0)
        mod = b.frem(x, y)
        div = b.fdiv(b.fsub(x, mod), y)
        nz = b.fcmp_unordered("!=", mod, zero)
        flip = b.and_(nz, b.icmp_unsigned("!=", b.fcmp_ordered("<", y, zero), b.fcmp_ordered("<", mod, zero)))
        div = b.select(flip, b.fsub(div, one), div)
        mod = b.select(flip, b.fadd(mod, y), mod)
        mod = b.select(nz, mod, b.select(b.fcmp_ordered("<", y, zero), ir.Constant(self.c.f64, -0.0), zero))
        if want_mod:
            return mod
        floor = b.call(self.c.module.declare_intrinsic("llvm.floor", [self.c.f64]), [div])
        snapped = b.select(b.fcmp_ordered(">", b.fsub(div, floor), ir.Constant(self.c.f64, 0.5)),
                           b.fadd(floor, one), floor)
        signed_zero = b.fdiv(b.fmul(b.fmul(div, div), x), y)  # zero with the sign of x / y
        return b.select(b.fcmp_ordered("!=", div, zero), snapped, signed_zero)

    def _math(self, name: str, args: list[Val]) -> Val:
        ir = _ir()
        b = self.b
        ft = lift(F64, *(a.t for a in args))
        xs = [self.cast(a, ft).v for a in args]
        intr = {"sin": "llvm.sin", "cos": "llvm.cos", "exp": "llvm.exp", "log": "llvm.log",
                "fabs": "llvm.fabs", "copysign": "llvm.copysign", "log10": "llvm.log10"}
        if is_vec(ft):  # only what a vector instruction does exactly (vmath is the rest)
            vintr = {"fabs": "llvm.fabs", "floor": "llvm.floor", "ceil": "llvm.ceil", "sqrt": "llvm.sqrt",
                     "copysign": "llvm.copysign"}
            if name not in vintr:
                raise NativeError(f"math.{name} of a flight's value")
            return Val(ft, b.call(self.c.intrinsic(vintr[name], ft, len(xs)), xs))
        if name in intr:
            fn = self.c.module.declare_intrinsic(intr[name], [self.c.f64])
            return Val(F64, b.call(fn, xs))
        fn = self.c.module.globals.get(name)
        if fn is None:
            fn = ir.Function(self.c.module, ir.FunctionType(self.c.f64, [self.c.f64] * len(xs)),
                             name=name)
        return Val(F64, b.call(fn, xs))

    def call(self, e: ast.Call) -> Val:  # noqa: C901
        b = self.b
        d = _dotted(e.func)
        if d is not None and d.startswith("math."):
            name = d[5:]
            args = [self.expr(a) for a in e.args]
            if name in ("isfinite", "isnan", "isinf"):
                a = args[0]
                bt = lift(B1, a.t)
                if elem(a.t) != F64:
                    return self.const(bt, name == "isfinite")
                if name == "isfinite":  # numba: x - x is ordered
                    dd = b.fsub(a.v, a.v)
                    return Val(bt, b.fcmp_ordered("ord", dd, dd))
                if name == "isnan":
                    return Val(bt, b.fcmp_unordered("uno", a.v, a.v))
                fa = b.call(self.c.intrinsic("llvm.fabs", a.t), [a.v])
                return Val(bt, b.fcmp_ordered("==", fa, self.const(a.t, math.inf).v))
            if name in ("floor", "ceil"):
                a = args[0]
                it = lift(I64, a.t)
                if elem(a.t) != F64:
                    return self.cast(a, it)
                f = self._math(name, [a])
                iv = b.fptosi(f.v, self.c.lt(it))
                if is_vec(it):
                    self.integral[id(iv)] = (iv, f)
                return Val(it, iv)
            if name in _MATH_F:
                return self._math(name, args)
            raise NativeError(f"line {e.lineno}: {d}")
        if isinstance(e.func, ast.Attribute) and e.func.attr == "copy":
            raise NativeError(f"line {e.lineno}: .copy() outside an assignment")
        if d in ("np.uint64", "np.float64", "float", "np.int64", "int"):
            a = self.expr(e.args[0])
            return self.cast(a, lift({"np.uint64": U64, "np.float64": F64, "float": F64}.get(d, I64), a.t))
        if d == "len":
            return Val(I64, self.array_value(e.args[0]).shape[0])
        if d == "abs":
            a = self.expr(e.args[0])
            if elem(a.t) == F64:
                return self._math("fabs", [a])
            a = self.cast(a, lift(I64, a.t)) if elem(a.t) == B1 else a
            if elem(a.t) == U64:
                return a
            return Val(a.t, b.select(b.icmp_signed("<", a.v, self.const(a.t, 0).v), b.neg(a.v), a.v))
        if d in ("min", "max"):
            vals = [self.expr(a) for a in e.args]
            acc = vals[0]
            for v in vals[1:]:  # numba's do_minmax: the new value where it compares past
                t = unify(acc.t, v.t)
                x, y = self.cast(acc, t), self.cast(v, t)
                pred = self.compare(ast.Gt() if d == "max" else ast.Lt(), y, x, e)
                acc = Val(t, b.select(pred, y.v, x.v))
            return acc
        what = self.c.mod.names.get(d) if d is not None else None
        if what is None:
            raise NativeError(f"line {e.lineno}: call of {d}")
        args = [self.expr(a) for a in e.args]
        if what[0] == "intrinsic":
            if what[1] == "select":
                cond = self.truth(args[0])
                t = lift(unify(args[1].t, args[2].t), cond.t)
                return Val(t, b.select(cond.v, self.cast(args[1], t).v, self.cast(args[2], t).v))
            ft = lift(F64, args[0].t)
            return Val(ft, b.call(self.c.intrinsic("llvm.sqrt", ft), [self.cast(args[0], ft).v]))
        argtypes = tuple(a.t for a in args)
        fn = self.c.helper(what[1], argtypes)
        ret = self.c.signature(what[1], argtypes)[1]
        out = b.call(fn, [a.v for a in args])
        return Val(ret, out)


# -- compiling, caching, calling -------------------------------------------------------------

_lock = threading.RLock()
_loaded: dict[str, tuple[int, int, set[str], tuple]] = {}  # symbol -> its addresses, as loaded
_engine: Any = None
_target: Any = None


def _target_machine(llvm: Any) -> Any:
    """A target machine for the host (AVX-512 preferred at 512 bits)."""
    features = llvm.get_host_cpu_features().flatten()
    if "+avx512f" in features.split(","):
        features += ",-prefer-256-bit"
    target = llvm.Target.from_default_triple()
    return target.create_target_machine(cpu=llvm.get_host_cpu_name(), features=features,
                                        opt=3, reloc="default", codemodel="jitdefault")


def _llvm() -> tuple[Any, Any]:
    """LLVM's process-wide JIT and the host's target machine (AVX-512 preferred at 512 bits)."""
    global _engine, _target
    import llvmlite.binding as llvm

    if _engine is None:
        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        libm = ctypes.util.find_library("m")
        if libm:
            llvm.load_library_permanently(libm)
        _target = _target_machine(llvm)
        backing = llvm.parse_assembly("")
        backing.triple = llvm.get_process_triple()
        _engine = llvm.create_mcjit_compiler(backing, _target)
    return _engine, _target


def _type_of(value: Any, where: str) -> Any:
    if isinstance(value, np.ndarray):
        dt = _DTYPES.get(value.dtype)
        if dt is None:
            raise NativeError(f"{where}: arrays of {value.dtype} are not supported")
        return ArrT(dt, value.ndim)
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return RecT(type(value).__name__, tuple((n, _type_of(getattr(value, n), f"{where}.{n}"))
                                                for n in value._fields))
    if isinstance(value, bool | np.bool_):
        return B1
    if isinstance(value, int | np.integer):
        return U64 if isinstance(value, np.unsignedinteger) else I64
    if isinstance(value, float | np.floating):
        return F64
    raise NativeError(f"{where}: cannot pass {type(value).__name__}")


_SELF_DIGEST: str | None = None


def _self_digest() -> str:
    global _SELF_DIGEST
    if _SELF_DIGEST is None:
        import llvmlite

        h = hashlib.sha256(Path(__file__).read_bytes())
        h.update(llvmlite.__version__.encode())
        _SELF_DIGEST = h.hexdigest()[:16]
    return _SELF_DIGEST


class Kernel:
    """A generated module's function, compiled on first call for its arguments' types (as a
    numba dispatcher is) and called through ctypes (which releases the GIL)."""

    def __init__(self, source: str, name: str, digest: str, folder: Path | None,
                 slp: bool = False, lanes: bool = False) -> None:
        self.source = source
        self.slp = slp
        self.lanes = lanes  # emit its loops over flights as vector code (else LLVM vectorises them)
        self.name = name
        self.digest = digest
        self.folder = folder
        self._compiled: dict[tuple, tuple[Any, frozenset, tuple]] = {}
        self._module: Module | None = None
        self._names: list[str] | None = None
        self._counters: dict[tuple, Any] = {}
        self.compile_seconds = 0.0
        self.widths: dict[tuple, int] = {}  # argument types -> its loops over flights' vector width

    def _key(self, argtypes: tuple) -> str:
        import llvmlite.binding as llvm

        h = hashlib.sha256(self.source.encode())
        h.update(repr((self.name, argtypes, self.slp, lane_width() if self.lanes else 0)).encode())
        h.update(_self_digest().encode())
        h.update(llvm.get_host_cpu_name().encode())
        h.update(llvm.get_host_cpu_features().flatten().encode())
        return h.hexdigest()[:24]

    def compile(self, argtypes: tuple) -> tuple[Any, frozenset, tuple]:
        import time

        import llvmlite.binding as llvm

        if not isinstance(argtypes, tuple):
            raise TypeError(f"{self.name}: argument types are a tuple of native types, not {argtypes!r}")
        got = self._compiled.get(argtypes)
        if got is not None:  # compiled: not held up by another kernel's compile (write_object)
            return got
        with _lock:
            got = self._compiled.get(argtypes)
            if got is not None:
                return got
            t0 = time.perf_counter()
            engine, target = _llvm()
            key = self._key(argtypes)
            symbol = f"quadsmc_{self.name}_{key}"
            if symbol in _loaded:  # another Kernel of this source loaded it in this process
                address, counter, written, sig, width = _loaded[symbol]
            else:
                obj, written, sig, width = self._object(argtypes, key, symbol, target, None)
                engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
                engine.finalize_object()
                address = engine.get_function_address(symbol)
                counter = engine.get_function_address(f"{symbol}_allocations")
                if not address or not counter:
                    raise RuntimeError(f"native: {symbol} did not load")
                _loaded[symbol] = (address, counter, written, sig, width)
            self.widths[argtypes] = width
            proto = ctypes.CFUNCTYPE(_C_TYPES[sig[1]], *(_C_TYPES[a] for a in sig[0]))
            self._counters[argtypes] = ctypes.CFUNCTYPE(None, ctypes.c_void_p)(counter)
            got = (proto(address), frozenset(written), argtypes)
            self._compiled[argtypes] = got
            self.compile_seconds += time.perf_counter() - t0
            return got

    def write_object(self, argtypes: tuple) -> None:
        """Compile for `argtypes` into the cache folder only (not loaded): what a later
        `compile` of the same source, in this process or another, then loads in milliseconds.
        Without the lock that `compile` holds, in an LLVM context and target machine of its
        own, so a thread can compile the kernels of batches still to fly while this process
        loads and flies others (batch.sweeps_ahead)."""
        import llvmlite.binding as llvm

        if self.folder is None:
            raise ValueError(f"{self.name}: write_object needs a cache folder")
        _llvm()  # the process-wide initialisation, and libm, first
        target = _target_machine(llvm)
        key = self._key(argtypes)
        self._object(argtypes, key, f"quadsmc_{self.name}_{key}", target, llvm.create_context())

    def _object(self, argtypes: tuple, key: str, symbol: str, target: Any, context: Any
                ) -> tuple[bytes, set[str], tuple, int]:
        """The object code of this kernel for `argtypes` (from the cache folder, or compiled
        and written there atomically) and what it writes, its C signature and vector width."""
        import llvmlite.binding as llvm

        path = None if self.folder is None else self.folder / f"{self.digest}-{key}.o"
        meta = None if path is None else path.with_suffix(".meta")
        if path is not None and meta is not None and path.is_file() and meta.is_file():
            written, sig, width = _parse_meta(meta.read_text())
            return path.read_bytes(), written, sig, width
        module = self._parsed()
        width = lane_width() if self.lanes else 0
        try:
            comp = Compiler(module, symbol, width)
            argc, res = comp.entry(self.name, argtypes, symbol)
        except NativeError:
            if not width:
                raise
            width = 0  # a loop over flights it cannot write as vectors: LLVM's, then
            comp = Compiler(module, symbol)
            argc, res = comp.entry(self.name, argtypes, symbol)
        sig = (tuple(_C_NAMES[a] for a in argc), _C_NAMES[res])
        written = comp.written[symbol]
        mod = llvm.parse_assembly(str(comp.module), context=context)  # None: LLVM's global one
        mod.triple = target.triple
        mod.data_layout = str(target.target_data)
        mod.verify()
        pto = llvm.create_pipeline_tuning_options(speed_level=3)
        # LLVM's loop vectoriser is two thirds of a batch kernel's compile when it
        # vectorises the loops over flights; with them written as vectors it has none
        pto.loop_vectorization = not width
        # off by default (numba's): a batch kernel's loops over flights are vectorised
        # already; a one-flight kernel's straight-line code gains x1.2-1.25 from it
        pto.slp_vectorization = self.slp
        pb = llvm.create_pass_builder(target, pto)
        pb.getModulePassManager().run(mod, pb)
        obj = target.emit_object(mod)
        if path is not None and meta is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            for p, data in ((meta, _format_meta(written, sig, width).encode()), (path, obj)):
                tmp = p.with_suffix(f"{p.suffix}.{os.getpid()}.{threading.get_ident()}.tmp")
                tmp.write_bytes(data)
                tmp.replace(p)
        return obj, written, sig, width

    def _parsed(self) -> Module:
        if self._module is None:
            self._module = Module(self.source)
        return self._module

    def __call__(self, *args: Any) -> Any:
        argtypes = tuple(_type_of(a, f"{self.name} argument {i}") for i, a in enumerate(args))
        fn, written, _ = self._compiled.get(argtypes) or self.compile(argtypes)
        fnode = self._params()
        flat: list[Any] = []
        arrays: list[tuple[str, np.ndarray]] = []
        for name, a in zip(fnode, args, strict=True):
            if isinstance(a, np.ndarray):
                arrays.append((name, a))
            elif isinstance(a, tuple):
                arrays.extend((f"{name}.{n}", getattr(a, n)) for n in a._fields)
            else:
                flat.append(a)
        for name, a in arrays:
            if not a.flags.c_contiguous:
                raise ValueError(f"{self.name}: {name} must be C-contiguous")
        for i, (na, a) in enumerate(arrays):  # noalias: no array written overlaps another
            for nb, c in arrays[i + 1:]:
                if (na in written or nb in written) and np.may_share_memory(a, c):
                    raise ValueError(f"{self.name}: {na} and {nb} overlap and one is written")
        cargs: list[Any] = []
        it = iter(flat)
        for name, a in zip(fnode, args, strict=True):
            if isinstance(a, np.ndarray):
                cargs.append(a.ctypes.data)
                cargs.extend(a.shape)
            elif isinstance(a, tuple):
                for n in a._fields:
                    arr = getattr(a, n)
                    cargs.append(arr.ctypes.data)
                    cargs.extend(arr.shape)
            else:
                cargs.append(next(it))
            del name
        return fn(*cargs)

    def allocations(self) -> tuple[int, int]:
        """Heap blocks the compiled kernels have taken and given back, since they loaded."""
        total = np.zeros(2, dtype=np.int64)
        for getter in self._counters.values():
            out = np.zeros(2, dtype=np.int64)
            getter(out.ctypes.data)
            total += out
        return int(total[0]), int(total[1])

    def _params(self) -> list[str]:
        if self._names is None:  # from the def line: a cached kernel is not parsed
            m = re.search(rf"^def {self.name}\(([^)]*)\)", self.source, re.M)
            if m is None:
                raise NativeError(f"{self.name} is not defined")
            self._names = [a.strip() for a in m.group(1).replace("\n", " ").split(",") if a.strip()]
        return self._names


_C_TYPES = {"void": None, "p": ctypes.c_void_p, "i64": ctypes.c_int64, "u64": ctypes.c_uint64,
            "f64": ctypes.c_double, "b1": ctypes.c_bool}
_C_NAMES = {None: "void", ctypes.c_void_p: "p", ctypes.c_int64: "i64", ctypes.c_uint64: "u64",
            ctypes.c_double: "f64", ctypes.c_bool: "b1"}


def _format_meta(written: set[str], sig: tuple, width: int) -> str:
    return "\n".join([" ".join(sorted(written)), " ".join(sig[0]), sig[1], str(width)]) + "\n"


def _parse_meta(text: str) -> tuple[set[str], tuple, int]:
    lines = text.split("\n")
    return set(lines[0].split()), (tuple(lines[1].split()), lines[2]), int(lines[3])


def load(source: str, digest: str, folder: Path | None, names: tuple[str, ...],
         slp: bool = False, lanes: bool = False) -> dict[str, Kernel]:
    """The named functions of a generated module, each compiled on its first call (`slp`:
    with LLVM's SLP vectoriser, which packs independent scalar operations of straight-line
    code into vector instructions; `lanes`: a batch kernel, its loops over flights written
    as vector code)."""
    return {n: Kernel(source, n, digest, folder, slp, lanes) for n in names}


@cache
def lane_width() -> int:
    """Flights per vector instruction on this host: 8 with AVX-512, 4 with AVX, else 2."""
    import llvmlite.binding as llvm

    _llvm()
    features = llvm.get_host_cpu_features().flatten().split(",")
    return 8 if "+avx512f" in features else 4 if "+avx" in features else 2
