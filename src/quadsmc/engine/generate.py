"""The generated tier: one flight's closed loop as straight-line numba code.

`program_for(flight)` traces the flight's components (engine/trace.py: the pure kernels run
on tracer values, the EKF's linear algebra lowered to its structured forms, engine/lower.py)
and writes one numba function: loop.py's `run_flight`, the same order of operations, with
every component call replaced by its traced body as named scalar locals. Structural zeros are
gone, common subexpressions computed once, P stored once per (i, j) pair, and everything that
depends only on the configuration computed before the time loop. The configuration itself is
one vector of parameters, so flights that differ only in values (not in structure) share the
compiled code.

The source is cached by its digest (a file in the engine's cache folder, compiled by numba with
its on-disk cache), so a second flight of the same structure compiles nothing.

What it flies: the components that trace, built-in or a user's (written without branches on
the state: the SMC and the baselines, the EKF, the oracle, both plants, the packaged references;
docs/engine.md lists them). A flight it cannot trace (missing measurements, a branch on the
state, a step too large) raises `TraceError` and flies on the generic compiled loop
(engine/single.py decides). Its results
agree with the generic loop to 1e-12 (tests/test_generated.py), not bitwise: the covariance
and the update are evaluated in another (equivalent) order.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import re
import sys
import threading
import types
from collections.abc import Callable
from functools import cache
from typing import Any, NamedTuple

import numpy as np

from quadsmc.engine import vmath
from quadsmc.engine.trace import PARAM, SHIMS, Graph, Node, TraceError, Tracing, evaluate
from quadsmc.metrics import ROW_VALUES, SUMS, WINDOW_SUMS
from quadsmc.noise import STREAMS as NOISE_STREAMS
from quadsmc.noise import key as noise_key
from quadsmc.noise import source as noise_source

FAIL_LINALG = -1  # status code: a Cholesky factor failed (the compiled kernels raise LinAlgError)
# a bound on a step's size: engine/native.py compiles about 1,500 statements a second (numba
# about 300); the UKF's 25 sigma points through RK4 make 23,535 (about 15 s; its batch kernel
# 24,400, about 35 s), the disturbance EKF with a late sensor, predicting in two places, 12,008
MAX_OPS = 40000

_ROLE_ORDER = ("ctrl_init", "ctrl_step", "est_init", "est_predict", "est_update", "est_output",
               "plant_init", "plant_step", "ref_step")


@cache
def traced_kernels() -> dict[str, Callable]:
    """Every kernel of engine/jit.py's KERNELS re-bound to the tracer's globals (the shims and
    the lowered primitives, which replace their dense namesakes)."""
    from quadsmc.engine.jit import _clone, rebind_kernels
    from quadsmc.engine.lower import LOWERED

    return {**rebind_kernels(_clone, {**SHIMS, **LOWERED}), **LOWERED}


_user_overlays: dict[str, dict] = {}


def _traced(fn: Callable) -> Callable:
    """The traced twin of a component function: quadsmc's kernels from `traced_kernels`, a
    user's plain function re-bound to the tracer's globals with the other functions of its
    module (as engine/jit.py compiles them) and quadsmc's kernels it calls traced too."""
    from quadsmc.engine.jit import KERNELS, _clone, module_overlay

    name = getattr(fn, "__name__", "")
    mod_name = getattr(fn, "__module__", "") or ""
    if name in KERNELS.get(mod_name, ()):
        return traced_kernels()[name]
    if not isinstance(fn, types.FunctionType) or fn.__closure__:
        raise TraceError(f"{mod_name}.{name} is not a plain function")
    with _lock:
        g = _user_overlays.get(mod_name)
        if g is None:
            tk = traced_kernels()
            g = _user_overlays[mod_name] = module_overlay(
                mod_name, tk.__getitem__, SHIMS,
                lambda plain, g: {k: _clone(v, g) for k, v in plain.items()})
    twin = g.get(name)
    if twin is None or getattr(twin, "__code__", None) is not fn.__code__:
        twin = _clone(fn, g)
    return twin


# -- values <-> leaves ----------------------------------------------------------------------------

def as_params(g: Graph, value: Any) -> Any:
    """A configuration record with its floats as parameter nodes (structure kept). What the
    code will depend on (types, shapes, integers, baked values) goes to g.tokens."""
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        g.tokens.append(type(value).__qualname__)
        return type(value)(*(as_params(g, v) for v in value))
    if isinstance(value, tuple):
        g.tokens.append(("tuple", len(value)))
        return tuple(as_params(g, v) for v in value)
    if isinstance(value, np.ndarray):
        g.tokens.append((value.dtype.str, value.shape))
        if value.dtype.kind != "f":
            g.tokens.append(value.tolist())
            return value
        out = np.empty(value.shape, dtype=object)
        flat, src = out.reshape(-1), value.reshape(-1)
        selection = bool(np.isin(src, (0.0, 1.0)).all())  # its ones are structure too
        for i in range(src.size):
            flat[i] = g.param(src[i], selection)
        return out
    if isinstance(value, (bool, np.bool_, int, np.integer)):
        g.tokens.append((type(value).__name__, int(value)))
        return value
    if isinstance(value, (float, np.floating)):
        return g.param(float(value))
    raise TraceError(f"a configuration value of type {type(value).__name__}")


class Var(NamedTuple):
    """A value of the generated loop: its structure and one local name per leaf."""

    template: Any        # nested ('arr' | 'barr', shape) / ('tuple', items) / ('float',) / ('bool',)
    names: list[str]     # per leaf, in flatten order (a symmetric matrix repeats names)
    booleans: list[bool]


def _template(value: Any) -> Any:
    if isinstance(value, tuple):
        return ("tuple", [_template(v) for v in value])
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "b":
            return ("barr", value.shape)
        if value.dtype.kind in "iu":
            raise TraceError("an integer array in a component's state")
        return ("arr", value.shape)
    if isinstance(value, (bool, np.bool_)):
        return ("bool",)
    if isinstance(value, (int, np.integer)):
        raise TraceError("an integer in a component's state")
    return ("float",)


def flatten(value: Any) -> list[Any]:
    if isinstance(value, tuple):
        return [leaf for v in value for leaf in flatten(v)]
    if isinstance(value, np.ndarray):
        return list(value.reshape(-1))
    return [value]


def _leaf_names(template: Any, prefix: str, symmetric: bool) -> tuple[list[str], list[bool]]:
    kind = template[0]
    if kind == "tuple":
        names: list[str] = []
        bools: list[bool] = []
        for i, t in enumerate(template[1]):
            n, b = _leaf_names(t, f"{prefix}_{i}", symmetric)
            names += n
            bools += b
        return names, bools
    if kind in ("arr", "barr"):
        shape = template[1]
        if len(shape) == 2 and shape[0] == shape[1] and symmetric and kind == "arr":
            return ([f"{prefix}_{min(i, j)}_{max(i, j)}" for i in range(shape[0]) for j in range(shape[1])],
                    [False] * (shape[0] * shape[1]))
        count = int(np.prod(shape))
        return [f"{prefix}_{i}" for i in range(count)], [kind == "barr"] * count
    return [prefix], [kind == "bool"]


def make_var(value: Any, prefix: str) -> Var:
    """The loop variable for a (plain) value: square float matrices that are symmetric now are
    stored once per pair (a later value that is not symmetric is refused when assigned)."""
    template = _template(value)
    return _var(repr(template), template, prefix, _all_symmetric(value))


_vars: dict[tuple[str, str, bool], Var] = {}


def _var(key: str, template: Any, prefix: str, symmetric: bool) -> Var:
    """make_var's names, made once per structure (every flight of a batch asks again)."""
    var = _vars.get((key, prefix, symmetric))
    if var is None:
        names, bools = _leaf_names(template, prefix, symmetric)
        var = _vars[(key, prefix, symmetric)] = Var(template, names, bools)
    return var


def _all_symmetric(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(_all_symmetric(v) for v in value)
    if isinstance(value, np.ndarray) and value.ndim == 2 and value.shape[0] == value.shape[1] \
            and value.dtype.kind == "f":
        return bool(np.array_equal(value, value.T))
    return True


def _rebuild(template: Any, leaves: list[Any], pos: list[int]) -> Any:
    kind = template[0]
    if kind == "tuple":
        return tuple(_rebuild(t, leaves, pos) for t in template[1])
    if kind in ("arr", "barr"):
        count = int(np.prod(template[1]))
        a = np.empty(count, dtype=object)
        for i in range(count):
            a[i] = leaves[pos[0] + i]
        pos[0] += count
        return a.reshape(template[1])
    v = leaves[pos[0]]
    pos[0] += 1
    return v


def symbolic(g: Graph, var: Var, values: Any) -> Any:
    """The variable as the current segment's symbols (values: its plain value now)."""
    plain = flatten(values)
    syms = {}
    leaves = []
    for name, b, v in zip(var.names, var.booleans, plain, strict=True):
        if name not in syms:
            syms[name] = g.sym(name, v, b)
        leaves.append(syms[name])
    return _rebuild(var.template, leaves, [0])


# -- code emission --------------------------------------------------------------------------------

def _lit(v: Any) -> str:
    if isinstance(v, bool):
        return "True" if v else "False"
    if isinstance(v, int):
        return f"({v})" if v < 0 else repr(v)
    if math.isnan(v):
        return "math.nan"
    if math.isinf(v):
        return "math.inf" if v > 0 else "(-math.inf)"
    return f"({v!r})" if v < 0 else repr(float(v))  # (-2.0) ** x is not -(2.0 ** x)


_INFIX = {"add": "+", "sub": "-", "mul": "*", "div": "/", "pow": "**", "lt": "<", "le": "<=",
          "and": "&", "or": "|", "eq": "=="}
_CALLS = {"sin": "math.sin", "cos": "math.cos", "tan": "math.tan", "atan": "math.atan",
          "tanh": "math.tanh", "exp": "math.exp", "log": "math.log", "sqrt": "math.sqrt",
          "asin": "math.asin", "acos": "math.acos", "isfinite": "math.isfinite",
          "isnan": "math.isnan", "abs": "abs", "copysign": "math.copysign", "atan2": "math.atan2"}


def _post_order(need: dict[int, Node], roots: list[Any]) -> list[int]:
    """The needed nodes, each emitted just before its first use (depth first from the roots,
    in their order) rather than in the order the program made them, so that a value written
    to the state as soon as it is made (Emitter.assign_many) is made early."""
    order: list[int] = []
    seen: set[int] = set()
    for r in roots:
        if not isinstance(r, Node) or r.id not in need or r.id in seen:
            continue
        stack = [(r, 0)]
        seen.add(r.id)
        while stack:
            node, k = stack.pop()
            args = node.args if node.op != "param" else ()
            while k < len(args):
                a = args[k]
                k += 1
                if isinstance(a, Node) and a.id in need and a.id not in seen:
                    seen.add(a.id)
                    stack.append((node, k))
                    stack.append((a, 0))
                    break
            else:
                order.append(node.id)
    return order


class Emitter:
    """Generated source: a prologue (configuration-only values) and the loop body."""

    def __init__(self, g: Graph, lanes: int = 0, shared: bool = False) -> None:
        self.g = g
        # lanes > 0: the body runs inside a loop over `lanes` vehicles (index l); parameters
        # and configuration-only values are per vehicle (params / pro, vehicle innermost), or
        # `shared` by all of them (one value, computed once per call: a seed sweep's block)
        self.lanes = lanes
        self.shared = shared
        self.pro: dict[int, int] = {}  # configuration-only node -> its row of mem after pro_row
        self.pro_row = 0
        self._in_prologue = False
        self.prologue: list[str] = []
        self.body: list[str] = []
        self._global_done: set[int] = set()
        self._done: set[int] = set()  # emitted in the current segment
        self._loads: dict[str, str] = {}  # state entries loaded in the current segment
        self._indent = ""
        self._segment = -1
        self.n_ops = 0

    def ref(self, node: Node) -> str:
        if node.op == "const":
            return _lit(node.val)
        if node.op == "sym":
            return self._load(node.args[0])
        if self.lanes and not self.shared and not self._in_prologue and node.id in self._global_done:
            j = self.pro.setdefault(node.id, len(self.pro))
            return f"mem[{(self.pro_row + j) * self.lanes} + l]"
        return f"v{node.id}"

    def _sync(self) -> None:
        if self._segment != self.g.segment:
            self._segment, self._done, self._loads = self.g.segment, set(), {}

    def _load(self, name: str) -> str:
        """A state entry (st[i]) read by a segment: loaded once into a local, where first used
        (LLVM cannot keep it in a register across the stores to the records)."""
        if not name.startswith(("st[", "bst[")):
            return name
        self._sync()
        local = self._loads.get(name)
        if local is None:
            kind, _, index = name[:-1].partition("[")
            local = self._loads[name] = f"{kind[0]}{len(self.body)}_{index}"
            self.body.append(f"{self._indent}{local} = {name}")
        return local

    def _expr(self, node: Node) -> str:
        op, a = node.op, node.args
        if op == "param":
            if self.lanes and not self.shared:
                return f"params[{a[0] * self.lanes} + l]"
            return f"params[{a[0]}]"
        if op in _INFIX:
            return f"{self.ref(a[0])} {_INFIX[op]} {self.ref(a[1])}"
        if op == "neg":
            return f"-{self.ref(a[0])}"
        if op == "not":
            return f"not {self.ref(a[0])}"
        if op == "select":  # a call, not a conditional expression: no basic blocks for numba
            return f"select({self.ref(a[0])}, {self.ref(a[1])}, {self.ref(a[2])})"
        if op in ("min", "max"):
            return f"{op}({self.ref(a[0])}, {self.ref(a[1])})"
        call = vmath.CALLS.get(op, _CALLS[op]) if self.lanes else _CALLS[op]
        return f"{call}({', '.join(self.ref(x) for x in a)})"

    def compute(self, roots: list[Node], indent: str,
                stores: dict[int, list[str]] | None = None) -> None:
        """Emit every node the roots need (configuration-only ones into the prologue, once);
        `stores`: node -> variables written with its value as soon as it is made."""
        self._sync()
        self._indent = indent
        need: dict[int, Node] = {}
        stack = [r for r in roots if isinstance(r, Node)]
        while stack:
            node = stack.pop()
            if node.id in need or node.op in ("const", "sym") or node.id in self._global_done \
                    or node.id in self._done:
                continue
            need[node.id] = node
            stack.extend(node.args if node.op != "param" else ())
        for nid in _post_order(need, roots):
            node = need[nid]
            self._in_prologue = node.dep == PARAM
            line = f"v{nid} = {self._expr(node)}"
            self._in_prologue = False
            if node.dep == PARAM:
                self.prologue.append("    " + line)
                self._global_done.add(nid)
            else:
                self.body.append(indent + line)
                self._done.add(nid)
                self.n_ops += 1
                for name in (stores or {}).get(nid, ()):
                    if name in self.g.seg_syms:  # its old value kept for what reads it later
                        self._load(name)
                    self.body.append(f"{indent}{name} = v{nid}")

    def assign(self, var: Var, value: Any, indent: str) -> None:
        self.assign_many([(var, value)], indent)

    def assign_many(self, pairs: list[tuple[Var, Any]], indent: str) -> None:
        """Compute every value first, then write the variables (a segment may update the
        variables it reads)."""
        seen: dict[str, Node] = {}
        for var, value in pairs:
            leaves = [self.g.wrap(v) for v in flatten(value)]
            if len(leaves) != len(var.names):
                raise TraceError(f"a value of {len(leaves)} entries for a variable of {len(var.names)}")
            for name, leaf in zip(var.names, leaves, strict=True):
                if name in seen:
                    if seen[name] is not leaf:
                        raise TraceError(f"{name}: a matrix stored symmetric is not symmetric")
                    continue
                seen[name] = leaf
        # a state entry (a row of mem in lanes) is written where its value is made, its
        # readers using the local its old value was loaded into: the values to write are not
        # all held to the end (1.05-1.06x in lanes, measured; the same numbers, bit for bit)
        stores: dict[int, list[str]] = {}
        for name, leaf in seen.items():
            if name.startswith(("st[", "bst[")) and isinstance(leaf, Node) \
                    and leaf.op not in ("const", "sym") and leaf.dep != PARAM \
                    and leaf.id not in self._done:
                stores.setdefault(leaf.id, []).append(name)
        self.compute(list(seen.values()), indent, stores)
        stored = {n for names in stores.values() for n in names}
        # an entry this segment reads and is about to overwrite: load it first
        for name in seen:
            if name in self.g.seg_syms and name not in stored:
                self._load(name)
        items = [(n, self.ref(leaf)) for n, leaf in seen.items()
                 if n not in stored and self.ref(leaf) != n]
        # reads before writes: a right-hand side that names a variable written here is copied
        # to a temporary first (plain assignments: numba's SSA pass is quadratic in tuples)
        targets = {n for n, _ in items}
        temps = {}
        for _, r in items:
            if r in targets and r not in temps:
                temps[r] = f"tmp{len(self.body)}"  # unique: assigned once
                self.body.append(f"{indent}{temps[r]} = {r}")
        self.body += [f"{indent}{n} = {temps.get(r, r)}" for n, r in items]

    def line(self, text: str, indent: str) -> None:
        self._indent = indent
        self.body.append(indent + text)


# -- the loop ---------------------------------------------------------------------------------------

def _unique(names: list[str]) -> list[str]:
    return list(dict.fromkeys(names))


def _nees_after(g: Graph, V: dict[str, Var], init_values: dict[str, Any], every: int) -> list[str]:
    """Source of `nees_after`: the NEES of every estimator step from the recorded X, X_hat and
    packed P, after the flight (its steps are independent, so the CPU overlaps them)."""
    from quadsmc.engine.lower import nees

    em = Emitter(g)
    g.new_segment()
    X, xh, Pm = (symbolic(g, V[k], init_values[k]) for k in ("X", "xh", "Pm"))
    with Tracing(g):
        v = g.wrap(nees(X, xh, Pm))
    I2 = " " * 8
    em.compute([v], I2)
    conds = list(g.failures)
    g.failures.clear()
    em.compute(conds, I2)
    lines = ["", "", "def nees_after(ppack, X, X_hat, nees, rows):",
             f"    for n in range(0, rows, {every}):"]
    lines += [f"{I2}{nm} = ppack[n, {j}]" for j, nm in enumerate(_unique(V["Pm"].names))]
    lines += [f"{I2}X_{i} = X[n, {i}]" for i in range(12)]
    lines += [f"{I2}xh_{i} = X_hat[n, {i}]" for i in range(12)]
    lines += em.body
    if conds:
        lines += [f"{I2}if " + " or ".join(em.ref(c) for c in conds) + ":", f"{I2}    return n"]
    lines += [f"{I2}nees[n] = {em.ref(v)}", "    return -1"]
    return lines


class Generated(NamedTuple):
    source: str
    params: np.ndarray
    init: np.ndarray          # initial values of the loop's state array st
    digest: str
    n_ops: int                # statements in the loop body
    nees_after: bool          # NEES computed after the loop (nees_after) from packed P
    n_packed: int             # entries of P recorded per step for it
    guards: tuple             # (configuration-only node, the value the trace took)
    lanes: int = 0            # > 0: the batch kernel of that many flights (no records, sums)
    binit: Any = None         # lanes: the boolean state's first values
    n_pro: int = 0            # lanes: configuration-only values kept per flight (pro)
    shared: bool = False      # lanes: one configuration for all flights (params not per lane)
    ring_width: int = 0       # late measurements: a ring slot's entries (true state, input)


def _plain(fn: Callable) -> Callable:
    from quadsmc.components import plain

    return plain(fn)


def _check_flyable(flight: Any) -> None:
    inp = flight.inputs
    if inp.sensor_noise.size and np.isnan(inp.sensor_noise).any():
        raise TraceError("missing measurements (NaN samples): the generic tier fuses them")
    if flight.timing.imu_every:
        raise TraceError("an IMU (sensors.imu): the generic tier samples it")
    if inp.sensor_delay.size and (inp.sensor_delay != flight.timing.delay).any():
        raise TraceError("entries of different delays (sensors.position_delay): the generic "
                         "tier fuses them")


def has_plant_noise(flight: Any) -> bool:
    """Whether plant noise is added to the state: drawn before the flight, or by the kernel."""
    d = flight.draws
    return flight.inputs.plant_noise.shape[0] > 0 or (d is not None and d.plant_factors.shape[0] > 0)


_DRAW_PARTS = ("sensor_std", "sensor_bias", "outliers", "wind_mean", "dryden", "dryden_start")


def draw_rows(d: Any) -> dict[str, int]:
    """Lanes, the kernel drawing its own noise (a sim.DrawSpec d): where each part of a
    flight's draw parameters starts in the `noise` argument (in rows of one entry per flight:
    the key's two words, each measured entry's std, its bias, then the outliers' fraction and
    magnitude, the mean wind and the Dryden filters' factors and first state where the kernel
    makes them), and "rows", their count."""
    rows = {"key": 0}
    at = 2
    for part in _DRAW_PARTS:
        rows[part] = at
        at += int(np.asarray(getattr(d, part)).size)
    rows["rows"] = at
    return rows


def draw_parameters(d: Any) -> np.ndarray:
    """A flight's draw parameters as the kernel reads them (draw_rows): its Philox key's two
    words (exact in a double), then the parts of its DrawSpec."""
    k0, k1 = noise_key(d.seed)
    return np.concatenate([[float(k0), float(k1)], *(np.asarray(getattr(d, part), dtype=float)
                                                     for part in _DRAW_PARTS)])


def _draw_structure(d: Any) -> tuple:
    """What of a DrawSpec the kernel's code depends on (its sizes; not its values)."""
    return None if d is None else (*(np.asarray(getattr(d, part)).size for part in _DRAW_PARTS),
                                   d.plant_factors.shape, tuple(d.outlier_columns))


def _draw_key(W: int, indent: str, em: Any) -> None:
    """Lanes: this flight's Philox key words (noise.key) as dk0, dk1."""
    em.line("dk0 = np.uint64(noise[l])", indent)
    em.line(f"dk1 = np.uint64(noise[{W} + l])", indent)


def _outlier_lines(em: Any, columns: tuple[int, ...], drawn: Callable[[str, int], str],
                   L: str) -> None:
    """Lanes: sample k's outlier (streams "outlier_hit", "outlier_direction") added to the
    position entries dz{c} where it hits, as sensors.measurement_errors adds it."""
    hit, direction = NOISE_STREAMS["outlier_hit"], NOISE_STREAMS["outlier_direction"]
    em.line(f"ohit = uniform(dk0, dk1, np.uint64(k), np.uint64(0), np.uint64({hit})) < "
            f"{drawn('outliers', 0)}", L)
    for p in range((len(columns) + 1) // 2):
        em.line(f"oa{p}, ob{p} = normal_pair(dk0, dk1, np.uint64(k), np.uint64({p}), "
                f"np.uint64({direction}))", L)
    d = [f"o{'ab'[j % 2]}{j // 2}" for j in range(len(columns))]
    em.line(f"oss = {d[0]} * {d[0]}", L)
    for dj in d[1:]:
        em.line(f"oss = oss + {dj} * {dj}", L)
    em.line(f"oq = {drawn('outliers', 1)} / sqrt(oss)", L)
    for c, dj in zip(columns, d, strict=True):
        em.line(f"dz{c} = select(ohit, dz{c} + {dj} * oq, dz{c})", L)


# the Dryden filters among the five states (wind.py _AXIS_STATES): (first state, order) per axis
_DRYDEN_AXES = ((0, 1), (1, 2), (3, 2))


def _dryden_offsets() -> list[tuple[int, int, int]]:
    """Per axis, where its Ad, C and Lq start in wind.dryden_factors."""
    out, at = [], 0
    for _, order in _DRYDEN_AXES:
        out.append((at, at + order * order, at + order * order + order))
        at += order * order + order + order * (order + 1) // 2
    return out


def _wind_lines(em: Any, wx: list[str] | None, drawn: Callable[[str, int], str], L: str) -> None:
    """Lanes: the wind at step n as wv0..wv2, its mean plus the Dryden filters' output C x
    (wx: their state; None without turbulence), in wind.filter_series's order of operations."""
    for axis in range(3):
        if wx is None:
            em.line(f"wv{axis} = {drawn('wind_mean', axis)}", L)
            continue
        (first, order), (_, c, _) = _DRYDEN_AXES[axis], _dryden_offsets()[axis]
        terms = "0.0"
        for i in range(order):
            terms = f"({terms} + {drawn('dryden', c + i)} * {wx[first + i]})"
        em.line(f"wv{axis} = {drawn('wind_mean', axis)} + {terms}", L)


def _dryden_step_lines(em: Any, wx: list[str], drawn: Callable[[str, int], str], L: str) -> None:
    """Lanes: x <- Ad x + Lq z_n per axis, z_n columns 2a, 2a + 1 of stream "wind"'s row n, in
    wind.dryden_series's and filter_series's order of operations."""
    stream = NOISE_STREAMS["wind"]
    for axis, ((first, order), (a, _, q)) in enumerate(zip(_DRYDEN_AXES, _dryden_offsets(), strict=True)):
        em.line(f"wa{axis}, wb{axis} = normal_pair(dk0, dk1, np.uint64(n), np.uint64({axis}), "
                f"np.uint64({stream}))", L)
        if order == 1:
            zs = [f"wa{axis} * {drawn('dryden', q)}"]
        else:
            zs = [f"wa{axis} * {drawn('dryden', q)}",
                  f"wa{axis} * {drawn('dryden', q + 1)} + wb{axis} * {drawn('dryden', q + 2)}"]
        for i in range(order):
            acc = f"({zs[i]})"
            for j in range(order):
                acc = f"({acc} + {drawn('dryden', a + i * order + j)} * {wx[first + j]})"
            em.line(f"wn{axis}_{i} = {acc}", L)
        for i in range(order):
            em.line(f"{wx[first + i]} = wn{axis}_{i}", L)


def _mean_input(tm: Any) -> bool:
    """Whether the input may change within an estimator period (loop.py's mean_input)."""
    return tm.control_every % tm.estimate_every != 0


class Layout(NamedTuple):
    """The loop's variables for one flight: their structure, names and first values."""

    V: dict[str, Var]           # as the loop names them (st[i] entries, locals)
    plain: dict[str, Var]       # with plain names (for nees_after)
    values: dict[str, Any]      # first values (plain)
    init: list[float]           # st's first values
    slots: dict[str, int]       # plain name -> index in st
    scalars: list[str]          # boolean loop variables' first definitions
    est_dist: bool
    has_P: bool  # noqa: N815 - P, the covariance
    binit: list[bool]           # lanes: the boolean state's first values (bst)


def _layout(flight: Any, lanes: int = 0) -> Layout:
    """Every loop variable from the components' plain init functions: structure and values
    (lanes: every variable in st or bst, one entry per vehicle)."""
    from quadsmc.mixer import mix

    inp = flight.inputs
    fns = flight.functions()
    P = {role: _plain(fns[role]) for role in _ROLE_ORDER}
    c, e, pl, r = flight.controller, flight.estimator, flight.plant, flight.reference
    X0 = inp.X0.copy()
    es0 = P["est_init"](e.cfg)
    xh0, d0, Pm0 = P["est_output"](e.cfg, es0, X0)
    z0 = P["ctrl_init"](c.cfg, xh0)
    zero4 = np.zeros(4)
    sp0 = P["plant_init"](pl.cfg, X0, zero4)
    R0 = P["ref_step"](r.cfg, 0.0)
    U0, S0, _, _, lim0 = P["ctrl_step"](c.cfg, z0, 0.0, xh0, R0, d0 if d0.size == 6 else np.zeros(6))
    w0, sat0 = mix(U0, xh0, flight.p)
    est_dist = d0.size == 6
    has_P = Pm0.shape[0] > 0
    Pm0 = np.asarray(Pm0, dtype=float)
    values = {"X": X0, "es": es0, "xh": xh0, "Pm": Pm0, "z": z0, "rr": np.zeros(12),
              "ucmd": np.zeros(4), "uest": zero4, "S": np.zeros(6), "w": zero4, "sat": False,
              "lim": False, "sp": sp0, "dh": np.zeros(6)}
    if _mean_input(flight.timing):  # the mean input over the estimator's period (loop.py)
        values.update({"uprev": np.zeros(4), "umean": np.zeros(4)})
    if flight.timing.delay and flight.timing.compensate:  # the delayed filter propagated to now
        values["now"] = es0
    if lanes and flight.draws is not None and flight.draws.dryden_start.size:
        # the Dryden filters' state (wind.py), set from the draw parameters at step 0: zeros
        # here, so that the flights of a seed sweep share their first state
        values["wx"] = np.zeros(flight.draws.dryden_start.size)
    shapes = {"ucmd": U0, "S": S0, "w": w0, "sat": bool(sat0), "lim": bool(lim0)}
    plain_vars = {k: make_var(shapes.get(k, v), k) for k, v in values.items()}
    # The floats the loop carries from step to step live in one array, st: numba's SSA pass
    # costs (variables assigned more than once) x (statements), and a loop-carried scalar is
    # assigned twice; in st they are loads and stores that stay in L1. What is written before
    # it is read in every step stays a local (a register), when every step is a control step.
    tm = flight.timing
    local = {"xh", "Pm", "ucmd", "S", "w", "sat", "lim"} | ({"dh"} if est_dist else set()) \
        if tm.control_every == 1 and tm.estimate_every == 1 and not lanes else set()
    if lanes and has_P:  # read by the NEES only, in the loop that writes it
        local = {"Pm"}
    plan = _slot_plan(plain_vars, frozenset(local), lanes)
    flat = {key: flatten(values[key]) for key in plain_vars if key not in local}
    init_vals = [float(flat[key][i]) for key, i in plan.floats]
    binit = [bool(flat[key][i]) for key, i in plan.bools]
    scalars = [f"{name} = {bool(flat[key][i])}" for key, i, name in plan.scalars]
    return Layout(plan.V, plain_vars, values, init_vals, plan.slots, scalars, est_dist, has_P, binit)


class _Plan(NamedTuple):
    V: dict[str, Var]
    slots: dict[str, int]
    floats: list[tuple[str, int]]            # st's entries: (variable, leaf)
    bools: list[tuple[str, int]]             # lanes: bst's entries
    scalars: list[tuple[str, int, str]]      # boolean locals: (variable, leaf, name)


_plans: dict[tuple, _Plan] = {}


def _slot_plan(plain_vars: dict[str, Var], local: frozenset, lanes: int) -> _Plan:
    """Where each loop variable's leaves live (st, bst, locals): the same for every flight of
    a structure, so made once per structure (the variables are make_var's, one per structure)."""
    key = (tuple((k, id(v)) for k, v in plain_vars.items()), local, lanes)
    plan = _plans.get(key)
    if plan is not None:
        return plan
    V = dict(plain_vars)
    slots: dict[str, int] = {}
    bslots: dict[str, int] = {}
    floats: list[tuple[str, int]] = []
    bools: list[tuple[str, int]] = []
    scalars: list[tuple[str, int, str]] = []
    for k, var in plain_vars.items():
        if k in local:
            continue
        names = []
        for i, (name, b) in enumerate(zip(var.names, var.booleans, strict=True)):
            if b and lanes:
                if name not in bslots:
                    bslots[name] = len(bslots)
                    bools.append((k, i))
                names.append(f"bst[{bslots[name]}]")
                continue
            if b:
                scalars.append((k, i, name))
                names.append(name)
                continue
            if name not in slots:
                slots[name] = len(slots)
                floats.append((k, i))
            names.append(f"st[{slots[name]}]")
        V[k] = Var(var.template, names, var.booleans)
    plan = _plans[key] = _Plan(V, slots, floats, bools, scalars)
    return plan


def _configuration(g: Graph, flight: Any) -> tuple[Any, ...]:
    """The flight's configuration records as parameter nodes, always in the same order (so a
    flight of the same structure gives its values in the order the kernel reads them)."""
    tm = flight.timing
    ec, cc, pc, rc = (as_params(g, b.cfg) for b in
                      (flight.estimator, flight.controller, flight.plant, flight.reference))
    pv = as_params(g, flight.p)
    return ec, cc, pc, rc, pv, g.param(tm.envelope_tilt), g.param(tm.envelope_error), g.param(tm.dt)


def _config_values(value: Any, params: list[float], tokens: list[Any]) -> None:
    """`as_params` without the graph: the same traversal, the same tokens and parameter order
    (program_for checks the two agree on every new trace), at a fraction of the cost."""
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        tokens.append(type(value).__qualname__)
        for v in value:
            _config_values(v, params, tokens)
    elif isinstance(value, tuple):
        tokens.append(("tuple", len(value)))
        for v in value:
            _config_values(v, params, tokens)
    elif isinstance(value, np.ndarray):
        tokens.append((value.dtype.str, value.shape))
        if value.dtype.kind != "f":
            tokens.append(value.tolist())
            return
        src = value.reshape(-1)
        zero, one = src == 0.0, src == 1.0
        baked = zero | ~np.isfinite(src)
        if (zero | one).all():
            baked |= one
        tokens += [repr(v) if b else "p" for v, b in zip(src.tolist(), baked.tolist(), strict=True)]
        params += src[~baked].tolist()
    elif isinstance(value, (bool, np.bool_, int, np.integer)):
        tokens.append((type(value).__name__, int(value)))
    elif isinstance(value, (float, np.floating)):
        v = float(value)
        if v == 0.0 or not math.isfinite(v):
            tokens.append(repr(v))
        else:
            tokens.append("p")
            params.append(v)
    else:
        raise TraceError(f"a configuration value of type {type(value).__name__}")


_digests: dict[Any, tuple[str, ...]] = {}


def _digest_parts(fn: Callable) -> tuple[str, ...]:
    """components.source_digest_parts, once per function of this process (a user's reads its
    module's source)."""
    from quadsmc.components import source_digest_parts

    parts = _digests.get(fn)
    if parts is None:
        parts = _digests[fn] = source_digest_parts(fn)
    return parts


def structure_key(flight: Any, lanes: int = 0, shared: bool = False
                  ) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """(a digest of what the generated code depends on, the parameter vector, st's and bst's
    first values): flights with one key fly one kernel, if its guards hold (`program_for`);
    lanes: of the batch kernel of that many flights (shared: all with one configuration)."""

    params: list[float] = []
    tokens: list[Any] = []
    tm = flight.timing
    for value in (flight.estimator.cfg, flight.controller.cfg, flight.plant.cfg,
                  flight.reference.cfg, flight.p, tm.envelope_tilt, tm.envelope_error, tm.dt):
        _config_values(value, params, tokens)
    lay = _layout(flight, lanes)
    inp = flight.inputs
    h = hashlib.sha256()
    for part in (tokens, lanes, bool(lanes) and shared, tm.control_every, tm.sample_every, tm.estimate_every,
                 tm.delay > 0, tm.compensate, tm.nees,
                 inp.sensor_idx.tolist(),
                 inp.wind.shape[0] > 0, has_plant_noise(flight), _draw_structure(flight.draws),
                 list(lay.slots),
                 [v.template for v in lay.V.values()],
                 [_digest_parts(fn) for fn in flight.functions().values()]):
        h.update(repr(part).encode())
        h.update(b"\0")
    return (h.hexdigest()[:20], np.array(params, dtype=float), np.array(lay.init, dtype=float),
            np.array(lay.binit, dtype=bool))


def generate(flight: Any, nees_in_loop: bool = False, lanes: int = 0,
             shared: bool = False) -> Generated:
    """Trace `flight` (a sim.Flight) into the source of its generated loop (see `_generate`);
    a kernel the tracer cannot run (a function of `math` imported by name, say) raises
    TraceError, like a branch on the state."""
    try:
        return _generate(flight, nees_in_loop, lanes, shared)
    except TraceError:
        raise
    except (TypeError, ValueError, AttributeError, IndexError, KeyError) as exc:
        raise TraceError(f"could not trace the step: {type(exc).__name__}: {exc}") from exc


def _generate(flight: Any, nees_in_loop: bool = False, lanes: int = 0,
              shared: bool = False) -> Generated:
    """Trace `flight` (a sim.Flight) into the source of its generated loop.

    nees_in_loop False (the default) records P once per pair at each estimator step and computes
    the NEES after the loop (`nees_after`): the loop's latency is the filter's and the
    controller's, not a diagnostic's; True computes it in the loop, as loop.py does.

    lanes > 0: the batch kernel (`lanes_kernel`): `lanes` flights of this structure side by
    side, every variable of the loop one entry per flight with the flight innermost (st[i W +
    l]), each block of the step a loop over the flights with no branch in it (a failure marks
    its flight instead of returning), and no records: the sums of metrics.SUMS accumulated per
    flight instead, the NEES in the loop over the rows they keep. shared: the block's flights
    share one configuration (params one value each, the configuration-only values computed
    once per call, not per flight: a seed sweep's flights differ in their draws only)."""
    inp, tm = flight.inputs, flight.timing
    _check_flyable(flight)
    fns = flight.functions()
    T = {role: _traced(fns[role]) for role in _ROLE_ORDER}
    TK = traced_kernels()
    lay = _layout(flight, lanes)
    V, init_values, plain_vars = lay.V, lay.values, lay.plain
    est_dist, has_P = lay.est_dist, lay.has_P
    init_vals, scalars = lay.init, lay.scalars
    g = Graph()
    shared = bool(lanes) and shared
    em = Emitter(g, lanes, shared)
    ec, cc, pc, rc, pv, tilt, err_max, dt_n = _configuration(g, flight)
    W = lanes
    # late measurements: the delay (`lag`, estimator steps) is the kernel's argument, not its
    # code, so that every delay flies one kernel; the rings (loop.py's X_ring, U_ring) have LR
    # = lag + 1 slots. Lanes: they follow the configuration-only rows of mem, and a slot read
    # is staged into constant rows first (LLVM cannot tell a slot's entries from the state's)
    lag = tm.delay > 0
    late = lag and tm.compensate
    n_in = len(V["uest"].names)
    ring_width = 12 + n_in if lag else 0
    rows = lane_rows(len(init_vals), len(lay.binit), ring_width if lanes else 0)
    em.pro_row = rows["pro"]
    if lanes:
        nees_in_loop = True
    # lanes: the kernel draws the sensor and plant noise (quadsmc.noise) where the flight was
    # built for it (sim.build's draw_in_kernel); `noise` and `plant_noise` are then each
    # flight's draw parameters (draw_rows; pair_noise_factors), not drawn arrays
    in_kernel = bool(lanes) and flight.draws is not None
    drow = draw_rows(flight.draws) if in_kernel else {}
    if lag and lanes and not in_kernel:  # a late sample's noise row may precede the segment's
        raise TraceError("late measurements in lanes: the kernel draws their noise itself")

    def ring(kind: str, slot: str, j: int) -> str:
        """Entry j of a ring's slot (kind "x": the true state, "u": the estimator's input)."""
        if not lanes:
            return f"{kind}ring[{slot}, {j}]"
        return f"mem[r{kind} + {j * W} + {slot} * {(12 if kind == 'x' else n_in) * W} + l]"

    def from_ring(kind: str, slot: str, entries: list[int], indent: str) -> dict[int, Any]:
        """Entries of a ring's slot as symbols: loaded into locals (one flight), or staged
        into mem's constant rows by a loop of their own (lanes; `indent`: outside the lanes'
        loop that reads them)."""
        if not lanes:
            names = {j: f"{kind}r{j}" for j in entries}
            return {j: (names[j], f"{names[j]} = {ring(kind, slot, j)}") for j in entries}
        at = rows["stage"] + (0 if kind == "x" else 12)
        body = lane(indent)
        for j in entries:
            em.line(f"{lane_row(at + j, W)} = {ring(kind, slot, j)}", body)
        return {j: (lane_row(at + j, W), None) for j in entries}

    def symbols(staged: dict[int, Any], size: int, L: str) -> np.ndarray:
        for _, load in staged.values():
            if load is not None:
                em.line(load, L)
        return np.array([g.sym(staged[j][0], 0.0) if j in staged else g.const(0.0)
                         for j in range(size)], dtype=object)

    def drawn(part: str, i: int = 0) -> str:  # flight l's draw parameter `part`[i]
        return f"noise[{(drow[part] + i) * W} + l]"

    def seg(*names: str) -> list[Any]:
        g.new_segment()
        return [symbolic(g, V[n], init_values[n]) for n in names]

    def lane(indent: str) -> str:
        """Open a block's loop over the flights (lanes), the indent of its body."""
        if not lanes:
            return indent
        em.line(f"for l in range(min(nl, {W})):", indent)  # the lanes a block flies (lanes.py)
        return indent + "    "

    def mark(cond: str, code: str, indent: str) -> None:
        """Lanes: the flight fails here (code) where cond holds and it had not failed before."""
        fcode, fstep = lane_row(rows["fcode"], W), lane_row(rows["fstep"], W)
        em.line(f"fnew = ({cond}) & ({fcode} == 0.0)", indent)
        em.line(f"{fstep} = select(fnew, 1.0 * n, {fstep})", indent)
        em.line(f"{fcode} = select(fnew, 1.0 * {code}, {fcode})", indent)

    def check_failures(indent: str, when: str = "") -> None:
        """A failed factorisation fails the flight (lanes: where `when` holds too)."""
        if g.failures:
            conds = list(g.failures)
            g.failures.clear()
            em.compute(conds, indent)
            if lanes:
                cond = " | ".join(f"({em.ref(cnd)})" for cnd in conds)
                mark(f"({cond}) & {when}" if when else cond, str(FAIL_LINALG), indent)
                return
            em.line("if " + " or ".join(em.ref(cnd) for cnd in conds) + ":", indent)
            em.line(f"    status[1] = {FAIL_LINALG}", indent)
            em.line("    return", indent)

    def rs(name: str) -> str:  # a lane's value of this row, for the sums (lanes)
        return lane_row(rows["rs"] + ROW_VALUES.index(name), W)

    def acc(name: str) -> str:
        return lane_row(rows["acc"] + SUMS.index(name), W)

    I1, I2 = " " * 8, " " * 12
    ce, se, ee = tm.control_every, tm.sample_every, tm.estimate_every
    mean_input = _mean_input(tm)
    IE = I1 if ee == 1 else I2  # the estimator step's block (no test when every step is one)
    IC = I1 if ce == 1 else I2  # the control step's (one block with the estimator's if ce == ee)
    IS = IE if se == 1 else IE + "    "  # the sample's
    m = inp.sensor_idx.size
    with Tracing(g):
        if lanes:  # where row n falls in the sums (the same for every flight)
            em.line("keep = n >= n0", I1)
            em.line("win = (n - n0) // wlen", I1)
            em.line("inwin = keep and win < nwin", I1)
            em.line(f"wb = min(max(win, 0), nwin - 1) * {WINDOW_SUMS * W}", I1)
            em.line(f"wr = wacc[wb:wb + {WINDOW_SUMS * W}]", I1)
        # envelope (n > 0)
        X, rr = seg("X", "rr")
        code = g.wrap(TK["envelope_violation"](X, rr, tilt, err_max))
        em.line("if n > 0:", I1)
        L = lane(I2)
        em.compute([code], L)
        if lanes:
            mark(f"{em.ref(code)} != 0", em.ref(code), L)
        else:
            em.line(f"if {em.ref(code)} != 0:", I2)
            em.line(f"    status[1] = {em.ref(code)}", I2)
            em.line("    return", I2)
        em.line("t = n * dt", I1)
        if ee > 1:
            em.line(f"if n % {ee} == 0:", I1)
        # predict (n > 0), on the input held over the period or its mean
        if mean_input:
            if lanes:
                em.line("n_mean = 0", IE)
            L = lane(IE)
            for a, b in zip(V["uprev"].names, V["umean"].names, strict=True):
                em.line(f"{a} = {b}", L)
                em.line(f"{b} = 0.0", L)
            if not lanes:
                em.line("n_mean = 0", IE)
        uin = "uprev" if mean_input else "uest"
        if lag:  # the rings: this step's true state, and the input of the period that ended
            em.line(f"cst = n // {ee}" if ee > 1 else "cst = n", IE)
            # the time of validity of the sample arriving now
            em.line(f"ni = n - lag * {ee}" if ee > 1 else "ni = n - lag", IE)
            em.line(f"fused = ni >= 0 and ni % {se} == 0" if se > 1 else "fused = ni >= 0", IE)
            em.line("rsc = cst % LR", IE)
            L = lane(IE)
            for j, nm in enumerate(V["X"].names):
                em.line(f"{ring('x', 'rsc', j)} = {nm}", L)
            em.line("if cst > 0:", IE)
            em.line("rsu = (cst - 1) % LR", IE + "    ")
            L = lane(IE + "    ")
            for j, nm in enumerate(V[uin].names):
                em.line(f"{ring('u', 'rsu', j)} = {nm}", L)
        if late:  # the delayed filter steps to the arriving sample's time, on the input then
            em.line("if cst > lag:", IE)
            em.line("rsp = (cst - lag - 1) % LR", IE + "    ")
            staged = from_ring("u", "rsp", list(range(n_in)), IE + "    ")
            L = lane(IE + "    ")
            es = seg("es")[0]
            em.assign(V["es"], T["est_predict"](ec, es, symbols(staged, n_in, L)), L)
        else:  # on time, or the naive filter, which takes a late sample as current
            es, uest = seg("es", uin)
            em.line("if n > 0:", IE)
            L = lane(IE + "    ")
            em.assign(V["es"], T["est_predict"](ec, es, uest), L)
        check_failures(L)
        # measure and update
        row = "ni" if lag else "n"  # the sample's row (its time of validity)
        if lag:
            IS = IE + "    "
            em.line("if fused:", IE)
            em.line(f"k = ni // {se}" if se > 1 else "k = ni", IS)
            em.line(f"rsx = (ni // {ee}) % LR" if ee > 1 else "rsx = ni % LR", IS)
            staged_x = from_ring("x", "rsx", sorted(set(inp.sensor_idx.tolist())), IS)
        else:
            if se > 1:
                em.line(f"if n % {se} == 0:", IE)
            em.line(f"k = n // {se}" if se > 1 else "k = n", IS)
        if lanes and not in_kernel:  # this sample's rows as a view, no wrap check
            em.line(f"nz = noise[(k - k_first) * {m * W}:(k - k_first + 1) * {m * W}]", IS)
        L = lane(IS)
        if in_kernel:  # quadsmc.noise's stream "sensor", as measurement_errors draws it
            STREAM = NOISE_STREAMS["sensor"]
            _draw_key(W, L, em)
            for p in range((m + 1) // 2):
                em.line(f"za{p}, zb{p} = normal_pair(dk0, dk1, np.uint64(k), np.uint64({p}), "
                        f"np.uint64({STREAM}))", L)
            for j in range(m):
                em.line(f"dz{j} = z{'ab'[j % 2]}{j // 2} * {drawn('sensor_std', j)} + "
                        f"{drawn('sensor_bias', j)}", L)
            if flight.draws.outliers.size:
                _outlier_lines(em, flight.draws.outlier_columns, drawn, L)
        X, es = seg("X", "es")
        if lag:  # the true state at the sample's time of validity
            X = symbols(staged_x, 12, L)
        noise = np.array([g.sym(f"dz{j}" if in_kernel else f"nz[{j * W} + l]" if lanes
                                else f"noise[k, {j}]",
                                inp.sensor_noise[0, j] if inp.sensor_noise.size else 0.0)
                          for j in range(m)], dtype=object)
        y = TK["measure"](X, inp.sensor_idx, noise)
        g.present.update(v.id for v in y)  # checked above: no sample is missing
        es_new, nu, nis, ok, present = T["est_update"](ec, es, y)
        outs = [g.wrap(v) for v in [*flatten(y), *flatten(nu), nis, ok, present]]
        em.compute(outs, L)
        if lanes:
            if not lag:
                em.line(f"{rs('nis')} = {em.ref(outs[2 * m])}", L)
            em.line(f"{rs('rejected')} = select({em.ref(outs[2 * m + 1])}, 0.0, "
                    f"select({em.ref(outs[2 * m + 2])} > 0, 1.0, 0.0))", L)
        else:
            for j in range(m):
                em.line(f"out.y[{row}, {j}] = {em.ref(outs[j])}", IS)
                em.line(f"out.innovation[{row}, {j}] = {em.ref(outs[m + j])}", IS)
            em.line(f"out.nis[{row}] = {em.ref(outs[2 * m])}", IS)
            em.line(f"out.rejected[{row}] = (not {em.ref(outs[2 * m + 1])}) and "
                    f"{em.ref(outs[2 * m + 2])} > 0", IS)
        if lanes and lag:  # a late sample's NIS counts where its row is kept (metrics), if
            nis_ref = em.ref(outs[2 * m])  # the flight had not failed when it arrived
            em.line(f"nisv = {nis_ref}", L)
        em.assign(V["es"], es_new, L)
        check_failures(L)
        if lanes and lag:
            em.line(f"okn = ({lane_row(rows['fcode'], W)} == 0.0) & (ni >= n0) & math.isfinite(nisv)", L)
            em.line(f"{acc('nis')} += select(okn, nisv, 0.0)", L)
            em.line(f"{acc('nis_n')} += select(okn, 1.0, 0.0)", L)
        if late:  # the estimate now: the delayed filter propagated over the inputs since
            em.line("if fused:", IE)
            L = lane(IE + "    ")
            for a, b in zip(_unique(V["now"].names), _unique(V["es"].names), strict=True):
                em.line(f"{a} = {b}", L)
            em.line(f"m0 = ni // {ee}" if ee > 1 else "m0 = ni", IE + "    ")
            em.line("else:", IE)  # nothing fused: the same predictions, one more than last step
            em.line("m0 = cst - 1 if cst > 0 else cst", IE + "    ")
            em.line("for mst in range(m0, cst):", IE)
            em.line("rsm = mst % LR", IE + "    ")
            staged = from_ring("u", "rsm", list(range(n_in)), IE + "    ")
            L = lane(IE + "    ")
            now = seg("now")[0]
            em.assign(V["now"], T["est_predict"](ec, now, symbols(staged, n_in, L)), L)
            check_failures(L)
        # output
        L = lane(IE)
        es, X = seg("now" if late else "es", "X")
        xh, d_out, Pm = T["est_output"](ec, es, X)
        em.assign(V["xh"], xh, L)
        if est_dist:
            em.assign(V["dh"], d_out, L)
        if has_P:
            em.assign(V["Pm"], Pm, L)
            # metrics.nees off: no NEES and no factor of P (the records keep their NaN)
            if tm.nees and not nees_in_loop:
                for j, nm in enumerate(_unique(V["Pm"].names)):
                    em.line(f"ppack[n, {j}] = {nm}", IE)
            elif tm.nees:
                # lanes: in the output's loop over flights (P is not stored: a local), on
                # every row; its factor's failure fails the flight on any row, settled or not,
                # as loop.py's nees_into raises (tests/test_lanes.py)
                X, xh, Pm = seg("X", "xh", "Pm")
                v = g.wrap(TK["nees"](X, xh, Pm))
                em.compute([v], L)
                check_failures(L)
                em.line(f"{rs('nees')} = {em.ref(v)}" if lanes else f"out.nees[n] = {em.ref(v)}", L)
        # reference, controller, mixer
        if ce > 1 and ce != ee:
            em.line(f"if n % {ce} == 0:", I1)
        L = lane(IC)
        xh, z, dh = seg("xh", "z", "dh")
        t = g.sym("t", 0.0)
        Rm = T["ref_step"](rc, t)
        Ucmd, S, att, zn, lim = T["ctrl_step"](cc, z, t, xh, Rm, dh)
        w, sat = TK["mix"](Ucmd, xh, pv)
        ue = TK["unmix"](w, xh, pv)
        rrow = np.empty(12, dtype=object)
        for i in range(3):
            rrow[2 * i], rrow[2 * i + 1] = Rm[i, 0], Rm[i, 1]
            rrow[6 + 2 * i], rrow[7 + 2 * i] = att[i, 0], att[i, 1]
        em.assign_many([(V[name], val) for name, val in (
            ("ucmd", Ucmd), ("S", S), ("z", zn), ("lim", lim), ("w", w), ("sat", sat),
            ("uest", ue), ("rr", rrow))], L)
        if mean_input:  # the input over [n, n + 1) into the period's running mean
            # lanes: the count from the step (a block may fly in segments of steps)
            em.line(f"n_mean = n % {ee} + 1" if lanes else "n_mean += 1", I1)
            L = lane(I1)
            for a, b in zip(V["umean"].names, V["uest"].names, strict=True):
                em.line(f"{a} = {a} + ({b} - {a}) / n_mean", L)
        # plant
        X, w = seg("X", "w")
        em.line("if n == 0:", I1)
        L = lane(I2)
        em.assign(V["sp"], T["plant_init"](pc, X, w), L)
        kernel_wind = in_kernel and flight.draws.wind_mean.size > 0
        turbulence = kernel_wind and flight.draws.dryden.size > 0
        if turbulence:  # the Dryden filters start from this flight's draw (wind.dryden_start)
            for i, nm in enumerate(V["wx"].names):
                em.line(f"{nm} = {drawn('dryden_start', i)}", L)
        has_wind = inp.wind.shape[0] > 0
        if lanes and has_wind:
            em.line(f"wd = wind[(n - n_first) * {3 * W}:(n - n_first + 1) * {3 * W}]", I1)
        if lanes and inp.plant_noise.shape[0] > 0:
            em.line(f"pn = plant_noise[(n - n_first) * {12 * W}:(n - n_first + 1) * {12 * W}]", I1)
        plant_noise = has_plant_noise(flight)
        L = lane(I1)
        if kernel_wind:  # the mean wind plus the Dryden filters' output (wind.wind_series)
            _wind_lines(em, V["wx"].names if turbulence else None, drawn, L)
        sp, w = seg("sp", "w")
        wind = np.array([(g.sym(f"wv{i}", 0.0) if kernel_wind else
                          g.sym(f"wd[{i * W} + l]" if lanes else f"wind[n, {i}]", 0.0)
                          if has_wind else g.const(0.0)) for i in range(3)], dtype=object)
        s_now, sp_new, U, D = T["plant_step"](pc, sp, w, t, wind, dt_n)
        rec = {"rotor_speeds": list(s_now[12:16]), "U": list(U), "disturbance": list(D)}
        if lanes:
            speeds = [g.wrap(v) for v in rec["rotor_speeds"]]
            em.compute(speeds, L)
            _sum_lines(em, V, [em.ref(v) for v in speeds], acc, rs, lane_row(rows["fcode"], W), L)
        else:
            leaves = [g.wrap(v) for vals in rec.values() for v in vals]
            em.compute(leaves, I1)
            for key, vals in rec.items():
                for i, v in enumerate(vals):
                    em.line(f"out.{key}[n, {i}] = {em.ref(g.wrap(v))}", I1)
            for key, var in (("X", "X"), ("X_hat", "xh"), ("reference", "rr"), ("U_cmd", "ucmd"),
                             ("S", "S")):
                for i, nm in enumerate(V[var].names):
                    em.line(f"out.{key}[n, {i}] = {nm}", I1)
            em.line("out.saturated[n] = sat", I1)
            em.line("out.limited[n] = lim", I1)
            if has_P:
                for i in range(12):
                    em.line(f"out.P_diag[n, {i}] = {V['Pm'].names[i * 12 + i]}", I1)
            if est_dist:
                for i in range(6):
                    em.line(f"out.d_hat[n, {i}] = {V['dh'].names[i]}", I1)
        em.assign(V["sp"], sp_new, L)
        if plant_noise and in_kernel:  # stream "plant", as sim._pair_noise draws it
            STREAM = NOISE_STREAMS["plant"]
            _draw_key(W, L, em)
            for i in range(6):
                f = [f"plant_noise[{(4 * i + c) * W} + l]" for c in range(4)]
                em.line(f"pa{i}, pb{i} = normal_pair(dk0, dk1, np.uint64(n), np.uint64({i}), "
                        f"np.uint64({STREAM}))", L)
                em.line(f"pw{2 * i} = {f[0]} * pa{i}", L)
                em.line(f"pw{2 * i + 1} = {f[1]} * ({f[2]} * pa{i} + {f[3]} * pb{i})", L)
        if turbulence:  # the filters' step, on stream "wind" (wind.dryden_series)
            _draw_key(W, L, em)
            _dryden_step_lines(em, V["wx"].names, drawn, L)
        if plant_noise:
            for i in range(12):
                nm = V["sp"].names[i]
                noise_at = (f"pw{i}" if in_kernel else f"pn[{i * W} + l]" if lanes
                            else f"plant_noise[n, {i}]")
                em.line(f"{nm} = {nm} + {noise_at}", L)
        for a, b in zip(V["X"].names, V["sp"].names[:12], strict=True):
            em.line(f"{a} = {b}", L)
        if not lanes:
            em.line("status[0] = n + 1", I1)

    if em.n_ops > MAX_OPS:
        raise TraceError(f"the traced step has {em.n_ops} statements, more than the {MAX_OPS} the "
                         "generated tier compiles in reasonable time")
    after: list[str] = []
    if has_P and not nees_in_loop and tm.nees:
        after = _nees_after(g, plain_vars, init_values, tm.estimate_every)
    lines = ["import math", "", "import numpy as np", "from numba import njit", "", ""]
    if not lanes:
        lines += ["@njit(cache=True)", "def select(c, a, b):", "    return a if c else b", "", ""]
    else:
        lines += [vmath.source(), ""]
        if in_kernel:
            lines += ["sqrt = vsqrt", noise_source(), ""]
    if lanes:
        lines += ["def kernel(params, mem, wacc, noise, wind, plant_noise, dt, n_first, n_last, n0, wlen,",
                  "           nwin, lag, nl):"]
        if shared:  # loop-invariant scalars: LLVM broadcasts them into the lanes' loops
            lines += em.prologue
        else:
            lines.append(f"    for l in range(min(nl, {W})):")
            lines += ["    " + line for line in em.prologue]
            lines += [f"        {lane_row(rows['pro'] + j, W)} = v{nid}" for nid, j in em.pro.items()]
            if not em.prologue and not em.pro:
                lines.append("        pass")
        if lag:  # the rings after the configuration-only rows (fly_block sizes mem so)
            lines += ["    LR = lag + 1", f"    rx = {(rows['pro'] + len(em.pro)) * W}",
                      f"    ru = rx + LR * {12 * W}"]
        lines += ["    t = 0.0", "    k = 0", "    n_mean = 0", f"    k_first = n_first // {se}",
                  "    for n in range(n_first, n_last):"]
        lines += [_lane_entries(line, W, rows) for line in em.body]
    else:
        lines += ["def kernel(params, init, noise, wind, plant_noise, dt, n_steps, out, ppack, status, lag):",
                  "    st = init.copy()"]
        if lag:
            lines += ["    LR = lag + 1", "    xring = np.zeros((LR, 12))",
                      f"    uring = np.zeros((LR, {n_in}))"]
        lines += ["    " + line for line in scalars]
        lines += em.prologue
        lines += ["    t = 0.0", "    k = 0", "    n_mean = 0", "    status[0] = 0", "    status[1] = 0",
                  "    for n in range(n_steps):"]
        lines += em.body
    lines += after
    source = "\n".join(lines) + "\n"
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    return Generated(source, np.array(g.params, dtype=float), np.array(init_vals, dtype=float),
                     digest, em.n_ops, bool(after),
                     len(_unique(V["Pm"].names)) if after else 0, tuple(g.guards),
                     lanes, np.array(lay.binit, dtype=bool), len(em.pro), shared, ring_width)


_STATE_ENTRY = re.compile(r"(?<![\w.])(b?st)\[(\d+)\]")
_BOOL_STORE = re.compile(r"^(\s*)bst\[(\d+)\] = (.+)$")


def lane_rows(n_state: int, n_bool: int, n_stage: int = 0) -> dict[str, int]:
    """Where each part of a batch kernel's `mem` starts, in rows of one entry per flight: the
    loop's state (st), its booleans as 0.0 / 1.0 (bst), a row's values for the sums (rs), the
    failure code and step, the sums (metrics.SUMS), a late measurement's staged ring entries
    (its true state and an input), the configuration-only values (pro), then (fly_block
    sizes them) the rings of the last delay + 1 estimator steps' true states and inputs. One
    array, every access mem[row lanes + l] with a constant row: engine/native.py writes each
    block's loop over the flights as vector loads and stores of it, and LLVM proves them
    independent (in separate arrays, its loop vectoriser, numba's backend, needed a runtime
    check per pair and gave up)."""
    rows = {"st": 0, "bst": n_state, "rs": n_state + n_bool}
    rows["fcode"] = rows["rs"] + len(ROW_VALUES)
    rows["fstep"] = rows["fcode"] + 1
    rows["acc"] = rows["fstep"] + 1
    rows["stage"] = rows["acc"] + len(SUMS)
    rows["pro"] = rows["stage"] + n_stage
    return rows


def lane_row(row: int, lanes: int) -> str:
    return f"mem[{row * lanes} + l]"


def _lane_entries(line: str, lanes: int, rows: dict[str, int]) -> str:
    """A loop line with its state entries st[i] / bst[i] as flight l's entries of mem."""
    store = _BOOL_STORE.match(line)
    if store:
        ind, i, rhs = store.groups()
        value = _lane_entries(rhs, lanes, rows)
        return f"{ind}{lane_row(rows['bst'] + int(i), lanes)} = select({value}, 1.0, 0.0)"

    def entry(mt: re.Match) -> str:
        i = int(mt.group(2))
        if mt.group(1) == "st":
            return lane_row(rows["st"] + i, lanes)
        return f"({lane_row(rows['bst'] + i, lanes)} != 0.0)"

    return _STATE_ENTRY.sub(entry, line)


def _sum_lines(em: Emitter, V: dict[str, Var], speeds: list[str], acc: Callable[[str], str],
               rs: Callable[[str], str], fcode: str, L: str) -> None:
    """Lanes: row n into its flight's sums (metrics.SUMS, the metrics of flight_metrics without
    the series), where the flight has not failed; and the row's values reset for the next."""
    X, xh, rr, u, S = (V[k].names for k in ("X", "xh", "rr", "ucmd", "S"))
    sat, lim = V["sat"].names[0], V["lim"].names[0]
    out = [
        f"al = {fcode} == 0.0",
        "ak = al & keep",
        f"ex = {X[0]} - {rr[0]}",
        f"ey = {X[2]} - {rr[2]}",
        f"ez = {X[4]} - {rr[4]}",
        "q = ex * ex + ey * ey + ez * ez",
        f"{acc('e2')} += select(ak, q, 0.0)",
        f"{acc('ex2')} += select(ak, ex * ex, 0.0)",
        f"{acc('ey2')} += select(ak, ey * ey, 0.0)",
        f"{acc('ez2')} += select(ak, ez * ez, 0.0)",
        f"{acc('e2max')} = select(ak, max({acc('e2max')}, q), {acc('e2max')})",
        # metrics.wrap_angle, as numpy's remainder computes it (floor: no branch)
        f"ya = {X[6]} - {rr[6]} + math.pi",
        "ya = ya - 2.0 * math.pi * math.floor(ya / (2.0 * math.pi)) - math.pi",
        f"{acc('yaw2')} += select(ak, ya * ya, 0.0)",
        f"{acc('tq2')} += select(ak, {u[1]} * {u[1]} + {u[2]} * {u[2]} + {u[3]} * {u[3]}, 0.0)",
    ]
    for name, idx in (("ep2", (0, 2, 4)), ("ev2", (1, 3, 5)), ("ea2", (6, 8, 10)), ("er2", (7, 9, 11))):
        terms = " + ".join(f"({xh[i]} - {X[i]}) * ({xh[i]} - {X[i]})" for i in idx)
        out.append(f"{acc(name)} += select(ak, {terms}, 0.0)")
    for name in ("nees", "nis"):
        out += [f"ok = ak & math.isfinite({rs(name)})",
                f"{acc(name)} += select(ok, {rs(name)}, 0.0)",
                f"{acc(name + '_n')} += select(ok, 1.0, 0.0)"]
    out += [
        f"{acc('tv')} += select(al & (n > 0), abs({u[0]} - {acc('u_prev')}), 0.0)",
        f"{acc('u_prev')} = {u[0]}",
        f"{acc('sat')} += select(al & {sat}, 1.0, 0.0)",
        f"{acc('lim')} += select(al & {lim}, 1.0, 0.0)",
        f"{acc('rejected')} += select(al & ({rs('rejected')} != 0.0), 1.0, 0.0)",
        f"c = vcos({X[8]}) * vcos({X[10]})",
        f"{acc('cmin')} = select(al, min({acc('cmin')}, c), {acc('cmin')})",
        f"wm = max(max({speeds[0]}, {speeds[1]}), max({speeds[2]}, {speeds[3]}))",
        f"{acc('wmax')} = select(al, max({acc('wmax')}, wm), {acc('wmax')})",
        "fin = " + " & ".join(f"math.isfinite({x})" for x in X),
        f"{acc('finite')} = select(al & (not fin), 0.0, {acc('finite')})",
        "aw = al & inwin",
    ]
    W = em.lanes
    for j in range(6):
        out.append(f"wr[{j * W} + l] += select(aw, {S[j]} * {S[j]}, 0.0)")
    out += [f"ok = aw & math.isfinite({rs('nees')})",
            f"wr[{6 * W} + l] += select(ok, {rs('nees')}, 0.0)",
            f"wr[{7 * W} + l] += select(ok, 1.0, 0.0)",
            f"{rs('nees')} = math.nan", f"{rs('nis')} = math.nan", f"{rs('rejected')} = 0.0"]
    for line in out:
        em.line(line, L)


_lock = threading.Lock()
_kernels: dict[str, tuple[Callable, Callable | None]] = {}


def is_compiled(gen: Generated) -> bool:
    """Whether the program's kernel is compiled in this process or in numba's on-disk cache."""
    from quadsmc.engine.jit import cache_dir

    if f"{backend()}-{gen.digest}" in _kernels:
        return True
    if backend() == "native":
        folder = cache_dir() / "native"
        return folder.is_dir() and any(folder.glob(f"{gen.digest}-*.o"))
    # numba's cache, with NUMBA_CACHE_DIR set (jit._with_cache_dir), is one folder per source
    # folder under it: <cache>/generated_<hash>/
    root = cache_dir()
    return root.is_dir() and any(root.glob(f"*/gen_{gen.digest}.kernel-*.nbc"))
_programs: dict[str, list[Generated]] = {}


def _trace_key(flight: Any, lanes: int = 0, shared: bool = False) -> str:
    """The structure key from the tracer's own tokens (as_params): structure_key's check."""
    g = Graph()
    _configuration(g, flight)
    fast: list[Any] = []
    tm = flight.timing
    for value in (flight.estimator.cfg, flight.controller.cfg, flight.plant.cfg,
                  flight.reference.cfg, flight.p, tm.envelope_tilt, tm.envelope_error, tm.dt):
        _config_values(value, [], fast)
    if fast != g.tokens:
        raise RuntimeError("generated tier: the configuration's tokens differ from the trace's")
    return structure_key(flight, lanes, shared)[0]


def program_for(flight: Any, nees_in_loop: bool = False, lanes: int = 0,
                shared: bool = False) -> Generated:
    """The generated program for a flight: a traced one of the same structure whose guards
    hold for this flight's values, with its parameters and initial state; else a new trace.
    lanes > 0: the batch kernel of that many flights of this structure (its init and binit
    this flight's column; shared: of flights that all have this flight's configuration).
    Raises TraceError if the flight cannot fly on the generated tier."""
    _check_flyable(flight)
    key, params, init, binit = structure_key(flight, lanes, shared)
    key = f"{key}-{int(nees_in_loop)}"
    with _lock:
        known = list(_programs.get(key, ()))
    for gen in known:
        if all(evaluate(node, params) == value for node, value in gen.guards):
            return gen._replace(params=params, init=init, binit=binit)
    gen = generate(flight, nees_in_loop, lanes, shared)
    if structure_key(flight, lanes, shared)[0] != _trace_key(flight, lanes, shared) or not (
            np.array_equal(gen.params, params) and np.array_equal(gen.init, init, equal_nan=True)):
        raise RuntimeError("generated tier: the structure key's values differ from the trace's")
    with _lock:
        _programs.setdefault(key, []).append(gen)
    return gen


@cache
def _vectoriser_options() -> None:
    """LLVM's loop-vectoriser limits raised (process-wide; they only allow more runtime checks
    and dependences to be analysed): a batch kernel's blocks read a few inputs beside `mem`,
    and by default LLVM gives up on a loop past 8 runtime memory checks or 100 dependences."""
    import llvmlite.binding as llvm

    from quadsmc.engine import native

    native._llvm()  # LLVM initialised first (numba, where it compiles, shares the options)
    for option in ("-runtime-memory-check-threshold=100000", "-memory-check-merge-threshold=100000",
                   "-max-dependences=100000"):
        llvm.set_option("", option)


def load_module(source: str, prefix: str, digest: str) -> Any:
    """Generated source as a module: written to the cache folder as PREFIX_DIGEST.py (a file,
    so that numba's on-disk cache can key the module's functions by it) and imported; its
    njit(cache=True) functions compile from (or load into) the kernels' cache folder."""
    from quadsmc.engine.jit import _with_cache_dir, cache_dir

    folder = cache_dir() / "generated"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{prefix}_{digest}.py"
    if not path.exists() or path.read_text() != source:
        tmp = path.with_suffix(f".{threading.get_ident()}.tmp")
        tmp.write_text(source)
        tmp.replace(path)
    name = f"quadsmc_{prefix}_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[name] = mod
    _with_cache_dir(lambda: spec.loader.exec_module(mod))  # type: ignore[union-attr]
    return mod


BACKENDS = ("native", "numba")
# One-flight kernels up to this many statements are compiled with LLVM's SLP vectoriser:
# paper (3,559) 1.34 -> 1.07 us/step for 0.45 s more compile, robust_rigid (8,520) x1.03-1.15
# for 0.5 s; past it the compile grows faster than a flight gains (autopilot, 12,391: +2.7 s,
# no gain; the UKF's 23,507: +5.6 s for x1.2), and a long batch flies lanes, not this kernel.
SLP_MAX_OPS = 10_000


@cache
def backend() -> str:
    """What compiles the generated kernels: "native" (engine/native.py: LLVM directly, the
    default) or "numba" (the same source as a module of njit functions); QUADSMC_BACKEND
    chooses, read once. Both give the same numbers to the bit (tests/test_native.py)."""
    import os

    name = os.environ.get("QUADSMC_BACKEND", "native")
    if name not in BACKENDS:
        raise ValueError(f"QUADSMC_BACKEND: {name!r} is not one of {', '.join(BACKENDS)}")
    return name


def compile_generated(gen: Generated, which: str | None = None) -> tuple[Callable, Callable | None]:
    """The kernels (the loop, and `nees_after` or None) for generated source, compiled by
    `which` backend (by default backend()) on their first call and cached on disk under the
    program's digest."""
    from quadsmc.engine import native
    from quadsmc.engine.jit import _with_cache_dir, cache_dir, numba_module

    which = which or backend()
    if which not in BACKENDS:
        raise ValueError(f"backend: {which!r} is not one of {', '.join(BACKENDS)}")
    with _lock:
        fn = _kernels.get(f"{which}-{gen.digest}")
        if fn is not None:
            return fn
        if which == "native":
            if gen.lanes:
                _vectoriser_options()
            names = ("kernel", "nees_after") if "\ndef nees_after(" in gen.source else ("kernel",)
            ks = native.load(gen.source, gen.digest, cache_dir() / "native", names,
                             slp=not gen.lanes and gen.n_ops <= SLP_MAX_OPS, lanes=bool(gen.lanes))
            fn = (ks["kernel"], ks.get("nees_after"))
            _kernels[f"{which}-{gen.digest}"] = fn
            return fn
        numba = numba_module()
        mod = load_module(gen.source, "gen", gen.digest)
        if gen.lanes:
            _vectoriser_options()

        def make() -> tuple[Callable, Callable | None]:
            jit = numba.njit(cache=True, nogil=True, error_model="numpy")
            return jit(mod.kernel), jit(mod.nees_after) if hasattr(mod, "nees_after") else None

        fn = _with_cache_dir(make)
        _kernels[f"{which}-{gen.digest}"] = fn
        return fn


def run_generated(flight: Any, gen: Generated, kernels: tuple[Callable, Callable | None]
                  ) -> tuple[dict[str, np.ndarray], tuple[str, float] | None]:
    """Fly `flight` on its generated kernel: the records and failure, as sim.run returns them."""
    from quadsmc.envelope import FAIL_NONE, failure_message
    from quadsmc.loop import Records
    from quadsmc.sim import new_records

    tm, inp = flight.timing, flight.inputs
    rec = new_records(tm.n_steps, inp.sensor_idx.size, tm.dt)
    status = np.zeros(2, dtype=np.int64)
    noise = inp.sensor_noise if inp.sensor_noise.size else np.zeros((1, max(inp.sensor_idx.size, 1)))
    loop, nees_after = kernels
    ppack = np.empty((tm.n_steps if gen.nees_after else 1, max(gen.n_packed, 1)))
    loop(gen.params, gen.init, noise, inp.wind if inp.wind.shape[0] else np.zeros((1, 3)),
         inp.plant_noise if inp.plant_noise.shape[0] else np.zeros((1, 12)), tm.dt, tm.n_steps,
         Records(**rec), ppack, status, tm.delay)
    rows, code = int(status[0]), int(status[1])
    if gen.nees_after and nees_after is not None:
        # the rows flown, and the step that failed (its P was recorded before the failure)
        bad = nees_after(ppack, rec["X"], rec["X_hat"], rec["nees"], min(rows + 1, tm.n_steps))
        if bad >= 0 and (code == FAIL_NONE or bad < rows):
            rows, code = bad, FAIL_LINALG
    failure = None
    if code == FAIL_LINALG:
        failure = ("LinAlgError: Matrix is not positive definite", rows * tm.dt)
    elif code != FAIL_NONE:
        failure = (failure_message(code, tm.envelope_tilt, tm.envelope_error), rows * tm.dt)
    if failure is not None:
        rec = {k: v[:max(rows, 1)] for k, v in rec.items()}
    return rec, failure

