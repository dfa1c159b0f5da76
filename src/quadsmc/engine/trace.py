"""Tracing the pure kernels into an expression graph: the generated tier's front end.

The laws and models (model.py, control/, mixer.py, plant.py, ...) are run once, in Python, on
*tracer* values instead of floats: each arithmetic operation, comparison and `math` call
records a `Node` in a `Graph` instead of computing a number (it computes the number too, so a
trace can be checked against the plain function). The functions run as themselves, re-bound
(as engine/jit.py re-binds them for numba) to globals in which `np` and `math` make and take
tracer arrays, and in which a few primitives are *lowered*: replaced by the generator's own
structured versions (estimation/ekf.py's covariance and update forms; engine/lower.py).

What the graph knows, and the code generator (engine/generate.py) uses:

- constant folding on exact identities only (x * 1, x + 0, x * 0 for structural zeros,
  comparisons with +-inf), so the sparsity of the Jacobians, the sensor selection and Q falls
  out of the trace: a structural zero never reaches the generated code;
- common subexpressions, by hash-consing (commutative operands sorted: a b and b a are the
  same IEEE result);
- which nodes depend only on the configuration (`dep` PARAM): they are computed once, before
  the time loop.

Configuration floats become `param` nodes read from one vector, except 0, 1 and +-inf, which
are structure and are baked into the code; integers and flags stay Python values, so branches
on them are taken at trace time. A branch on a parameter value (a comparison of params) is
taken too and recorded as a *guard*: the kernel is valid for another configuration only if its
guards evaluate the same (and its baked values are the same). A branch on the state or time
cannot be traced: `TraceError` names the line, and the flight flies on the generic tier.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

CONST, PARAM, DYN = 0, 1, 2  # what a node depends on


class TraceError(Exception):
    """A kernel did something the tracer cannot record (a branch on the state, say)."""


class Node:
    __slots__ = ("op", "args", "val", "id", "dep")

    def __init__(self, op: str, args: tuple, val: Any, nid: int, dep: int) -> None:
        self.op, self.args, self.val, self.id, self.dep = op, args, val, nid, dep

    # -- arithmetic (an array operand: numpy broadcasts, element by element) -----------------
    def __add__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("add", self, o)

    def __radd__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("add", o, self)

    def __sub__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("sub", self, o)

    def __rsub__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("sub", o, self)

    def __mul__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("mul", self, o)

    def __rmul__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("mul", o, self)

    def __truediv__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("div", self, o)

    def __rtruediv__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("div", o, self)

    def __pow__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("pow", self, o)

    def __rpow__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("pow", o, self)

    def __neg__(self) -> Node:
        return _g().unary("neg", self)

    def __pos__(self) -> Node:
        return self

    def __abs__(self) -> Node:
        return _g().unary("abs", self)

    # -- comparisons and logic ------------------------------------------------------------------
    def __lt__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("lt", self, o)

    def __le__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("le", self, o)

    def __gt__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("lt", o, self)

    def __ge__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("le", o, self)

    def __eq__(self, o: Any) -> Any:  # type: ignore[override]
        return _g().equality(self, o, True)

    def __ne__(self, o: Any) -> Any:  # type: ignore[override]
        return _g().equality(self, o, False)

    def __and__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("and", self, o)

    __rand__ = __and__

    def __or__(self, o: Any) -> Node:
        if isinstance(o, np.ndarray):
            return NotImplemented
        return _g().binary("or", self, o)

    __ror__ = __or__

    def __invert__(self) -> Node:
        return _g().unary("not", self)

    def __hash__(self) -> int:
        return self.id

    def __bool__(self) -> bool:
        return _g().decide(self)

    def __float__(self) -> float:
        if self.dep == CONST:
            return float(self.val)
        raise TraceError(f"float() of a traced value at {_where()}")

    def __int__(self) -> int:
        return int(_g().decide_value(self))

    __index__ = __int__

    def __repr__(self) -> str:
        return f"<{self.op}#{self.id}={self.val!r}>"


_COMMUTATIVE = {"add", "mul", "and", "or", "eq"}


def _where() -> str:
    """The first frame outside this package's tracing modules: the kernel's line."""
    f = sys._getframe(1)
    while f is not None and f.f_code.co_filename.endswith(("trace.py", "lower.py")):
        f = f.f_back
    return f"{f.f_code.co_filename}:{f.f_lineno} ({f.f_code.co_name})" if f else "?"


def _py(op: str, a: Any, b: Any = None) -> Any:
    """The value of an operation on plain numbers (as numba computes it: IEEE, no raising)."""
    try:
        if op == "add":
            return a + b
        if op == "sub":
            return a - b
        if op == "mul":
            return a * b
        if op == "div":
            if b == 0.0:
                return math.copysign(math.inf, a) * math.copysign(1.0, b) if a != 0 and a == a else math.nan
            return a / b
        if op == "pow":
            return a ** b
    except OverflowError:
        return math.inf
    if op == "lt":
        return a < b
    if op == "le":
        return a <= b
    if op == "and":
        return bool(a) and bool(b)
    if op == "or":
        return bool(a) or bool(b)
    if op == "eq":
        return a == b
    if op == "min":
        return b if b < a else a
    if op == "max":
        return b if b > a else a
    if op == "copysign":
        return math.copysign(a, b)
    if op == "atan2":
        return math.atan2(a, b)
    raise KeyError(op)


_UNARY = {
    "neg": lambda a: -a, "abs": abs, "not": lambda a: not a,
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "atan": math.atan, "tanh": math.tanh,
    "exp": math.exp, "log": lambda a: math.log(a) if a > 0 else (-math.inf if a == 0 else math.nan),
    "sqrt": lambda a: math.sqrt(a) if a >= 0 else math.nan, "asin": math.asin, "acos": math.acos,
    "isfinite": math.isfinite, "isnan": math.isnan,
}


def _apply(op: str, vals: Sequence[Any]) -> Any:
    """An operation's value on plain numbers (the trace's, and a guard's re-evaluation)."""
    if op == "select":
        return vals[1] if vals[0] else vals[2]
    if len(vals) == 1:
        return _UNARY[op](vals[0])
    return _py(op, *vals)


class Graph:
    """Nodes in creation (topological) order, hash-consed, with guards and baked values."""

    def __init__(self) -> None:
        self.nodes: list[Node] = []
        self._memo: dict[tuple, Node] = {}
        self.params: list[float] = []  # param node i reads params[i]
        self.tokens: list[Any] = []  # the configuration's structure (engine/generate.py keys by it)
        self._param_slots: dict[int, Node] = {}
        self.guards: list[tuple[Node, Any]] = []
        self.segment = 0  # symbols of different segments never merge
        self.seg_syms: dict[str, None] = {}  # names read by the current segment
        self.failures: list[Node] = []  # conditions under which the compiled kernels raise
        self.present: set[int] = set()  # measurements known not to be missing (NaN)

    # -- leaves -----------------------------------------------------------------------------------
    def const(self, v: Any) -> Node:
        if isinstance(v, (bool, np.bool_)):
            v = bool(v)
        elif isinstance(v, (int, np.integer)):
            v = int(v)  # an exponent stays an integer: x ** 3 compiles as numba compiles it
        else:
            v = float(v)
        key = ("const", type(v), v if v == v else "nan", math.copysign(1.0, v) if isinstance(v, float) else 0)
        node = self._memo.get(key)
        if node is None:
            node = self._new("const", (), v, CONST, key)
        return node

    def param(self, v: float, bake_one: bool = False) -> Node:
        """A configuration value: baked if structural (0, +-inf, and 1 in a 0/1 array such as a
        selection matrix), else read from params."""
        v = float(v)
        if v == 0.0 or (bake_one and v == 1.0) or math.isinf(v) or math.isnan(v):
            self.tokens.append(repr(v))
            return self.const(v)
        self.tokens.append("p")
        i = len(self.params)
        self.params.append(v)
        return self._new("param", (i,), v, PARAM, None)

    def new_segment(self) -> None:
        """Start a segment: its symbols are new nodes, never merged with an earlier segment's
        (the variable they name may have been written in between)."""
        self.segment += 1
        self.seg_syms = {}

    def sym(self, name: str, v: Any, boolean: bool = False) -> Node:
        """An input of the current segment (a variable of the generated loop)."""
        self.seg_syms[name] = None
        return self._new("sym", (name, self.segment), bool(v) if boolean else float(v), DYN,
                         ("sym", name, self.segment))

    def _new(self, op: str, args: tuple, val: Any, dep: int, key: tuple | None) -> Node:
        node = Node(op, args, val, len(self.nodes), dep)
        self.nodes.append(node)
        if key is not None:
            self._memo[key] = node
        return node

    def wrap(self, x: Any) -> Node:
        if isinstance(x, Node):
            return x
        if isinstance(x, (bool, np.bool_, int, float, np.integer, np.floating)):
            return self.const(x)
        raise TraceError(f"cannot trace a value of type {type(x).__name__} at {_where()}")

    # -- operations -------------------------------------------------------------------------------
    def node(self, op: str, args: tuple[Node, ...]) -> Node:
        if op in _COMMUTATIVE and args[0].id > args[1].id:
            args = (args[1], args[0])
        key = (op, *(a.id for a in args))
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        val = _apply(op, [a.val for a in args])
        dep = max(a.dep for a in args)
        if dep == CONST:  # fold: every leaf is a constant
            node = self.const(val)
            self._memo[key] = node
            return node
        return self._new(op, args, val, dep, key)

    def unary(self, op: str, a: Any) -> Node:
        a = self.wrap(a)
        if op == "neg" and a.op == "neg":
            return a.args[0]
        if op == "not" and a.op == "not":
            return a.args[0]
        return self.node(op, (a,))

    def binary(self, op: str, a: Any, b: Any) -> Node:
        a, b = self.wrap(a), self.wrap(b)
        ca = a.val if a.dep == CONST else None
        cb = b.val if b.dep == CONST else None
        if op == "add":
            if ca == 0.0:
                return b
            if cb == 0.0:
                return a
        elif op == "sub":
            if cb == 0.0:
                return a
            if ca == 0.0:
                return self.unary("neg", b)
        elif op == "mul":
            if ca == 0.0 or cb == 0.0:  # a structural zero: the term does not exist
                return self.const(0.0)
            if ca == 1.0:
                return b
            if cb == 1.0:
                return a
            if ca == -1.0:
                return self.unary("neg", b)
            if cb == -1.0:
                return self.unary("neg", a)
        elif op == "div":
            if cb == 1.0:
                return a
            if ca == 0.0:
                return self.const(0.0)
        elif op in ("lt", "le"):
            if op == "lt" and (ca == math.inf or cb == -math.inf):
                return self.const(False)  # inf < x, x < -inf are false for every x (nan too)
        elif op in ("and", "or"):
            absorbing = op == "or"  # True absorbs an or, False an and; the other is neutral
            if ca is absorbing or cb is absorbing:
                return self.const(absorbing)
            if ca is (not absorbing):
                return b
            if cb is (not absorbing):
                return a
        return self.node(op, (a, b))

    def minmax(self, op: str, a: Any, b: Any) -> Node:
        """min(a, b) / max(a, b) as numba and Python compute them: b if b < a (b > a) else a;
        not commutative with a nan, so the operands keep their order."""
        a, b = self.wrap(a), self.wrap(b)
        if a is b:
            return a
        return self.node(op, (a, b))

    def select(self, c: Any, a: Any, b: Any) -> Node:
        c, a, b = self.wrap(c), self.wrap(a), self.wrap(b)
        if c.dep == CONST:
            return a if c.val else b
        if a is b:
            return a
        return self.node("select", (c, a, b))

    def equality(self, a: Node, o: Any, eq: bool) -> Any:
        """== and != : structural (is the expression identically this value?) for state-
        dependent values, which is what the kernels ask (`if a != 0.0` skips a structural
        zero); on constants and parameters, the value (a parameter comparison is a guard)."""
        b = self.wrap(o)
        if a.dep == DYN or b.dep == DYN:
            same = a is b
            return same if eq else not same
        if a.dep == CONST and b.dep == CONST:
            return (a.val == b.val) == eq
        node = self.node("eq", (a, b)) if eq else self.unary("not", self.node("eq", (a, b)))
        return self.decide(node)

    def fail(self, cond: Node) -> None:
        """Record a condition under which the compiled kernel would raise (LinAlgError)."""
        if cond.dep != CONST or cond.val:
            self.failures.append(cond)

    def decide(self, node: Node) -> bool:
        """A Python branch on a traced value: taken at trace time if it depends on parameters
        only (and recorded as a guard), refused if it depends on the state."""
        if node.dep == CONST:
            return bool(node.val)
        if node.dep == PARAM:
            self.guards.append((node, bool(node.val)))
            return bool(node.val)
        raise TraceError(f"a branch on the state at {_where()}: write it with min / max / select")

    def decide_value(self, node: Node) -> Any:
        if node.dep == CONST:
            return node.val
        if node.dep == PARAM:
            self.guards.append((node, node.val))
            return node.val
        raise TraceError(f"int() or an index from the state at {_where()}")


def evaluate(node: Node, params: Sequence[float]) -> Any:
    """A configuration-only node's value for another parameter vector (a guard, re-checked)."""
    memo: dict[int, Any] = {}

    def ev(n: Node) -> Any:
        if n.id in memo:
            return memo[n.id]
        if n.op == "const":
            v = n.val
        elif n.op == "param":
            v = float(params[n.args[0]])
        elif n.op == "sym":
            raise TraceError("a guard that depends on the state")
        else:
            v = _apply(n.op, [ev(x) for x in n.args])
        memo[n.id] = v
        return v

    return ev(node)


_current: list[Graph] = []


def _g() -> Graph:
    if not _current:
        raise TraceError("a tracer value used outside a trace")
    return _current[-1]


class Tracing:
    """Context manager: traced operations go to `graph` (`with Tracing(g): ...`)."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph

    def __enter__(self) -> Graph:
        _current.append(self.graph)
        return self.graph

    def __exit__(self, *exc: object) -> None:
        _current.pop()


# -- the shims: `math`, `np` and builtins as the traced kernels see them ---------------------------

def _un(op: str, real: Callable) -> Callable:
    def fn(x: Any) -> Any:
        if isinstance(x, Node):
            g = _g()
            if op in ("isnan", "isfinite") and x.id in g.present:
                return g.const(op == "isfinite")  # a measurement the flight has (no NaN)
            return g.unary(op, x)
        return real(x)
    fn.__name__ = op
    return fn


def _bin(op: str, real: Callable) -> Callable:
    def fn(a: Any, b: Any) -> Any:
        if isinstance(a, Node) or isinstance(b, Node):
            return _g().binary(op, a, b)
        return real(a, b)
    fn.__name__ = op
    return fn


class _MathShim:
    def __init__(self) -> None:
        for op in ("sin", "cos", "tan", "atan", "tanh", "exp", "log", "sqrt", "asin", "acos",
                   "isfinite", "isnan"):
            setattr(self, op, _un(op, getattr(math, op)))
        self.fabs = _un("abs", math.fabs)
        self.copysign = _bin("copysign", math.copysign)
        self.atan2 = _bin("atan2", math.atan2)

    def __getattr__(self, name: str) -> Any:
        return getattr(math, name)


def traced_sum(terms: Any) -> Any:
    """The terms added left to right from 0 (as the compiled loops add them; a structural zero
    term folds away)."""
    total: Any = 0.0
    for v in terms:
        total = total + v
    return total


def _obj(shape: Any, fill: float = 0.0) -> np.ndarray:
    a = np.empty(shape, dtype=object)
    a.fill(_g().const(fill))
    return a


def _is_float_dtype(dtype: Any) -> bool:
    return dtype is None or dtype is float or np.dtype(dtype).kind == "f"


class _NumpyShim:
    """numpy for traced kernels: float arrays are object arrays of nodes."""

    def zeros(self, shape: Any, dtype: Any = None) -> np.ndarray:
        return _obj(shape) if _is_float_dtype(dtype) else np.zeros(shape, dtype=dtype)

    def empty(self, shape: Any, dtype: Any = None) -> np.ndarray:
        return _obj(shape, math.nan) if _is_float_dtype(dtype) else np.empty(shape, dtype=dtype)

    def full(self, shape: Any, value: Any, dtype: Any = None) -> np.ndarray:
        if not _is_float_dtype(dtype):
            return np.full(shape, value, dtype=dtype)
        a = np.empty(shape, dtype=object)
        a.fill(_g().wrap(value))
        return a

    def eye(self, n: int) -> np.ndarray:
        a = _obj((n, n))
        one = _g().const(1.0)
        for i in range(n):
            a[i, i] = one
        return a

    def array(self, values: Any, dtype: Any = None) -> np.ndarray:
        if not _is_float_dtype(dtype):
            return np.array(values, dtype=dtype)
        a = np.array(values, dtype=object)
        flat = a.reshape(-1)
        for i, v in enumerate(flat):
            flat[i] = _g().wrap(v)
        return a

    def sqrt(self, x: Any) -> Any:
        if isinstance(x, np.ndarray):
            return np.vectorize(lambda v: _g().unary("sqrt", v), otypes=[object])(x)
        return _g().unary("sqrt", x)

    def sum(self, a: Any) -> Any:
        return traced_sum(np.asarray(a, dtype=object).reshape(-1))

    def concatenate(self, parts: Sequence[np.ndarray]) -> np.ndarray:
        return np.concatenate([np.asarray(p, dtype=object) for p in parts])

    def __getattr__(self, name: str) -> Any:
        return getattr(np, name)


def _min(a: Any, b: Any) -> Any:
    if isinstance(a, Node) or isinstance(b, Node):
        return _g().minmax("min", a, b)
    return min(a, b)


def _max(a: Any, b: Any) -> Any:
    if isinstance(a, Node) or isinstance(b, Node):
        return _g().minmax("max", a, b)
    return max(a, b)


def _float(x: Any) -> Any:
    return x if isinstance(x, Node) else float(x)


def _select(c: Any, a: Any, b: Any) -> Any:
    if isinstance(c, Node) or isinstance(a, Node) or isinstance(b, Node):
        return _g().select(c, a, b)
    return a if c else b


SHIMS: dict[str, Any] = {"math": _MathShim(), "np": _NumpyShim(), "min": _min, "max": _max,
                         "abs": abs, "float": _float, "select": _select}
