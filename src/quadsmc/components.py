"""The component protocol: controllers, estimators, plants and references as init/step functions.

A component is a small class (or a module) that names pure functions and the record of
configuration they read. Every function takes that record first, threads its own state
explicitly and returns new values; none keeps hidden state or does I/O. The engine composes
any set of components into one compiled loop (loop.py, specialised by numba on the
functions it is given); the Python path (sim.py) runs the same loop and the same functions
uncompiled. What each kind of component must provide, with shapes (float64, 1-D unless said):

Controller (the reference, the estimate -> the inputs U of eq. 9-11)
    init(cfg, X_hat[12]) -> z                      state: a 1-D float array (or a tuple of them)
    step(cfg, z, t, X_hat[12], ref (4, 5), d_hat[6]) -> (U[4], S[6], att (3, 3), z', limited)
        ref: rows x, y, z, psi; columns value and derivatives 1..4 (references.py).
        U = [u, tau_psi, tau_theta, tau_phi]: thrust [N] and normalised angular accelerations.
        S: the six surfaces (or errors) the controller reports, channel order x, y, z, psi,
        theta, phi; att: its attitude reference, rows psi, theta, phi, columns value, rate,
        acceleration (recorded); limited: a bound was active. d_hat: the estimator's additive
        disturbance estimate (zeros when it has none). The position loop may run slower than
        the controller (simulation.position_loop_every): ctx.position_every control steps per
        position step; the built-in controllers latch its output (control/cascade.py latch).

Estimator (the measurements -> X_hat)
    init(cfg) -> s
    predict(cfg, s, U[4]) -> s                       once per estimator step (simulation.
        estimator_every), with the input over the period (held, or its mean when the control
        period is not a whole number of estimator periods); an estimator whose section's
        `predicts_with_imu` is true (EstimatorBase, False by default) flies with sensors.imu on
        and takes u[10]: the IMU's mean specific force [3] and body rates [3], then U[4].
    update(cfg, s, y[m]) -> (s, innovation[m], nis, accepted, present)
        y entries may be NaN (missing). An estimator without innovations returns NaNs, NaN,
        True and 0.
    output(cfg, s, X[12]) -> (X_hat[12], d_hat[6 or 0], P (12, 12) or (0, 0))
        X is the true state: only the oracle reads it. P, when given, is used for the NEES.

Plant (the true vehicle; state s[16] = X in eq. 12 order, then four rotor speeds)
    init(cfg, X[12], w[4]) -> s
    step(cfg, s, w_cmd[4], t, wind[3], dt) -> (s as flown, s', U[4], D[6])

Reference
    step(cfg, t) -> ref (4, 5)

Allocation-free (optional; all of a group's, or none): the value-returning functions above take
fresh arrays for what they return, and compiled, each array is a heap block. A component that
also defines these is flown by the generic loop without any (loop.py ROLES): the loop makes
every output once per flight and passes it in, and keeps two states, passing the one it does
not hold (s') for the new state to be written into and returned.
    Controller: work(cfg, z) -> (z', work)            a second state, and the step's scratch
        step_into(cfg, z, t, X_hat, ref, d_hat, z', U, S, att, work) -> (z', limited)
    Estimator: work(cfg, s) -> (s', work)
        predict_into(cfg, s, u, s', work) -> s'
        update_into(cfg, s, y, s', innovation, work) -> (s', nis, accepted, present)
        output_into(cfg, s, X, X_hat, d_hat, P, work) writes the three (d_hat, P: output's shapes)
        copy_into(cfg, s, s') -> s'                   s copied into s'
Every built-in controller and estimator defines them, with its value-returning
functions as thin wrappers that make the arrays and call them (one source); a component
without them is flown through adapters around its value-returning functions (loop.ADAPTERS:
its own heap blocks remain).

A component class also has `Config` (a pydantic model: its section of the scenario, beside
`kind`; optional) and `record(config, ctx) -> cfg` (a NamedTuple of floats, ints, bools and
arrays, made once per flight from the validated section and the `BuildContext`). Scenarios
select components by `kind`: a built-in name, an import path `"package.module:Name"`, or the
name of an entry point in the groups `quadsmc.controllers` / `quadsmc.estimators`.

The functions must be numba-compilable (nopython mode) to run on the engine: plain Python
functions are compiled together with the other functions of their module (so module-level
helpers they call are compiled too); `numba.njit` functions are used as they are.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import cache, lru_cache
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

CONTROLLER_FUNCTIONS = ("init", "step")
ESTIMATOR_FUNCTIONS = ("init", "predict", "update", "output")
# The functions that write into their outputs, which a component may add to its value-returning
# ones (all of its group's, or none): the loop then flies it without a heap block a step.
CONTROLLER_INTO = ("work", "step_into")
ESTIMATOR_INTO = ("work", "predict_into", "update_into", "output_into", "copy_into")
INTO = {"controller": CONTROLLER_INTO, "estimator": ESTIMATOR_INTO}
# what the loop passes each of them (checked at the edge: numba's own message names neither)
INTO_ARGS = {
    "work": "cfg, state",
    "step_into": "cfg, z, t, X_hat, ref, d_hat, z', U, S, att, work",
    "predict_into": "cfg, s, u, s', work",
    "update_into": "cfg, s, y, s', innovation, work",
    "output_into": "cfg, s, X, X_hat, d_hat, P, work",
    "copy_into": "cfg, s, s'",
}

# Built-in kinds by import path, so that naming a kind imports only its own module.
BUILTIN_CONTROLLERS: dict[str, str] = {
    "smc": "quadsmc.control.smc:SMC",
    "pid": "quadsmc.control.pid:PID",
    "lqr": "quadsmc.control.lqr:LQR",
    "backstepping": "quadsmc.control.backstepping:Backstepping",
    "fl": "quadsmc.control.fl:FL",
    "sta": "quadsmc.control.sta:STA",
    "se3": "quadsmc.control.se3:SE3",
}
BUILTIN_ESTIMATORS: dict[str, str] = {
    "ekf": "quadsmc.estimation.quadrotor:EKF",
    "true_state": "quadsmc.estimation.quadrotor:TrueState",
    "finite_difference": "quadsmc.estimation.quadrotor:FiniteDifference",
    "ukf": "quadsmc.estimation.ukf:UKF",
    "luenberger": "quadsmc.estimation.luenberger:Luenberger",
    "ins": "quadsmc.estimation.ins:INS",
}
GROUPS = {"controller": ("quadsmc.controllers", BUILTIN_CONTROLLERS, CONTROLLER_FUNCTIONS),
          "estimator": ("quadsmc.estimators", BUILTIN_ESTIMATORS, ESTIMATOR_FUNCTIONS)}


class ComponentError(ValueError):
    """A component could not be found, imported, configured or run; one line naming it."""


class ComponentSpec(BaseModel):
    """A scenario section that selects a component by `kind` (the fields beside it are the
    component's own Config)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False,
                              populate_by_name=True)

    kind: str = Field(..., description="which component: a built-in name or 'package.module:Name'")


@dataclass(frozen=True)
class BuildContext:
    """What a component's `record` may read besides its own section: the vehicle as the
    controller and estimator know it, the loop's periods, the sensor layout, the first estimate."""

    p: np.ndarray            # the nominal vehicle, params.QuadParams.vector()
    dt: float                # plant step [s]
    control_dt: float        # controller (attitude loop) period [s]
    sensor_dt: float         # sensor period [s]
    sensor_idx: np.ndarray   # measured entries of X (eq. 12 indices)
    x0_hat: np.ndarray       # the estimator's initial estimate (12)
    scenario: Any            # the whole validated Scenario, read-only
    plant_kind: str = "paper"  # the plant flown (plant.kind): what an "auto" process model fits
    estimator_dt: float = 0.0  # the estimator's period [s] (0: control_dt)
    position_every: int = 1  # control steps per position-loop step (control/cascade.py latch)

    def __post_init__(self) -> None:
        if self.estimator_dt <= 0.0:
            object.__setattr__(self, "estimator_dt", self.control_dt)


@dataclass(frozen=True)
class Built:
    """A component ready to fly: its kind, its functions by role, and its configuration record."""

    kind: str
    functions: dict[str, Callable]
    cfg: tuple

    def __getattr__(self, name: str) -> Callable:
        functions = self.__dict__.get("functions", {})  # not yet set while unpickling
        try:
            return functions[name]
        except KeyError:
            raise AttributeError(name) from None

    def into(self, name: str) -> Callable | None:
        """The function of that name that writes into its outputs (INTO), or None."""
        return self.functions.get(name)


def _load_file(path: str) -> Any:
    """Import a Python file as a module named by its stem (once per file)."""
    file = Path(path).resolve()
    if not file.is_file():
        raise FileNotFoundError(f"no file {path}")
    name = file.stem
    mod = sys.modules.get(name)
    if mod is not None and Path(getattr(mod, "__file__", "") or "").resolve() == file:
        return mod
    spec = importlib.util.spec_from_file_location(name, file)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[name]
        raise
    return mod


def _import_path(path: str, group: str) -> Any:
    mod_name, _, attr = path.rpartition(":") if path.count(":") else (path, "", "")
    try:
        if mod_name.endswith(".py"):
            mod = _load_file(mod_name)
        else:
            mod = importlib.import_module(mod_name)
    except Exception as exc:  # noqa: BLE001 - any import failure is the user's component's
        raise ComponentError(f"{group}.kind: cannot import {mod_name!r} ({first_line(exc)})") from None
    if not attr:
        return mod
    try:
        obj = mod
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ComponentError(f"{group}.kind: {mod_name!r} has no {attr!r}") from None
    return obj


def plain(fn: Callable) -> Callable:
    """The plain-Python function behind a numba dispatcher (the function itself otherwise)."""
    return getattr(fn, "py_func", fn)


def first_line(exc: BaseException) -> str:
    """The exception's type and the first line of its message that says something (numba's
    typing errors open with pipeline boilerplate)."""
    skip = ("Failed in ", "During:", "- Resolution failure", "No implementation of function")
    lines = [ln.strip() for ln in str(exc).splitlines()]
    useful = [ln for ln in lines if ln and not ln.startswith(skip)]
    text = useful[0] if useful else (lines[0] if lines else "")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def is_user_function(fn: Callable) -> bool:
    """Whether a component function comes from outside quadsmc."""
    return not (getattr(plain(fn), "__module__", "") or "").startswith("quadsmc.")


def available(group: str) -> list[str]:
    """The kinds a scenario can name in `group` ('controller' or 'estimator') without a path."""
    ep_group, builtins, _ = GROUPS[group]
    return sorted({*builtins, *(ep.name for ep in entry_points(group=ep_group))})


def resolve(group: str, kind: str) -> Any:
    """The component class (or module) a kind names: built-in, entry point, or import path.

    Checks that it names the functions of its group; raises a one-line ComponentError.
    """
    if kind in GROUPS[group][1]:
        return _resolve_builtin(group, kind)
    return _resolve(group, kind)


@cache  # quadsmc's own kinds: a batch resolves two per flight (0.03 ms each through importlib)
def _resolve_builtin(group: str, kind: str) -> Any:
    return _resolve(group, kind)


def _resolve(group: str, kind: str) -> Any:
    ep_group, builtins, roles = GROUPS[group]
    if kind in builtins:
        obj = _import_path(builtins[kind], group)
    elif ":" in kind or kind.endswith(".py"):
        obj = _import_path(kind, group)
    else:
        eps = [ep for ep in entry_points(group=ep_group) if ep.name == kind]
        if not eps:
            raise ComponentError(f"{group}.kind: unknown kind {kind!r} (kinds: "
                                 f"{', '.join(available(group))}; or 'package.module:Name', "
                                 "'path/to/file.py:Name')")
        try:
            obj = eps[0].load()
        except Exception as exc:  # noqa: BLE001
            raise ComponentError(f"{group}.kind: cannot load entry point {kind!r} "
                                 f"({first_line(exc)})") from None
    functions_of(group, obj, f"{group}.kind: {kind!r}")
    return obj


def functions_of(group: str, obj: Any, who: str) -> dict[str, Callable]:
    """A component's functions by name: its group's value-returning ones (all required) and
    those that write into their outputs (INTO: all or none). `who` names it in the one-line
    ComponentError."""
    roles = GROUPS[group][2]
    missing = [r for r in roles if not callable(getattr(obj, r, None))]
    if missing:
        raise ComponentError(f"{who} does not define {', '.join(missing)} "
                             f"(a {group} needs {', '.join(roles)})")
    into = INTO[group]
    has = [r for r in into if callable(getattr(obj, r, None))]
    if has and len(has) < len(into):
        raise ComponentError(f"{who} defines {', '.join(has)} but not "
                             f"{', '.join(r for r in into if r not in has)} (functions that "
                             f"write into their outputs: all of {', '.join(into)}, or none)")
    for r in has:
        args = INTO_ARGS[r]
        if not _takes(getattr(obj, r), args.count(",") + 1):
            raise ComponentError(f"{who}: {r} must take {args.count(',') + 1} arguments ({args})")
    return {r: getattr(obj, r) for r in (*roles, *has)}


def _takes(fn: Callable, n: int) -> bool:
    """Whether fn can be called with n positional arguments (True when it cannot be told)."""
    try:
        return _takes_kept(fn, n)
    except TypeError:  # a callable object that cannot be hashed: told each time
        return _takes_now(fn, n)


@lru_cache(maxsize=1024)  # inspect's signature is 20 us; a batch builds every flight's components
def _takes_kept(fn: Callable, n: int) -> bool:
    return _takes_now(fn, n)


def _takes_now(fn: Callable, n: int) -> bool:
    try:
        sig = inspect.signature(plain(fn))
    except (TypeError, ValueError):
        return True
    try:
        sig.bind(*range(n))
    except TypeError:
        return False
    return True


@cache
def spec_model(group: str, kind: str, base: type[ComponentSpec]) -> type[ComponentSpec]:
    """The pydantic model of the scenario section for `kind`: the component's Config, with the
    group's common fields (`base`) and `kind` added when it does not derive from them."""
    obj = resolve(group, kind)
    config = getattr(obj, "Config", None)
    if config is None:
        return base
    if not (isinstance(config, type) and issubclass(config, BaseModel)):
        raise ComponentError(f"{group}.kind: {kind!r}.Config must be a pydantic model")
    if issubclass(config, base):
        return config
    return type(f"{config.__name__}Section", (config, base), {"model_config": base.model_config})


# Built-in records are pure functions of their section and the context's fields (none reads
# ctx.scenario), and a seed sweep builds the same one for every flight: LQR's matched weights
# are 248 Riccati solves (0.3 s a flight), so the last few records are kept, keyed by those
# (29 us a key; the whole scenario's dump in the key cost 0.18 ms, more than most records).
_RECORDS: dict[tuple, Any] = {}
_RECORDS_KEPT = 16
# repr(spec) of the last sections keyed (0.09 ms each): a batch's flights share their section
# objects (a seed sweep copies the scenario, not its sections); kept alive here, so an id
# cannot be another object's while it is a key
_SPEC_TEXT: dict[int, tuple[ComponentSpec, str]] = {}
_records_lock = threading.Lock()


def _record_key(group: str, spec: ComponentSpec, ctx: BuildContext) -> tuple:
    """Every field of the context but the scenario (a field added later is keyed too)."""
    values = tuple(np.asarray(v).tobytes() if isinstance(v, np.ndarray) else v
                   for f in fields(ctx) if f.name != "scenario" for v in (getattr(ctx, f.name),))
    with _records_lock:
        hit = _SPEC_TEXT.get(id(spec))
    if hit is None or hit[0] is not spec:
        hit = (spec, repr(spec))
        with _records_lock:
            if len(_SPEC_TEXT) >= 4 * _RECORDS_KEPT:
                _SPEC_TEXT.pop(next(iter(_SPEC_TEXT)))
            _SPEC_TEXT[id(spec)] = hit
    return (group, spec.kind, hit[1], values)


def _built_in_record(group: str, spec: ComponentSpec, ctx: BuildContext,
                     record: Callable[[Any, BuildContext], Any]) -> Any:
    key = _record_key(group, spec, ctx)
    with _records_lock:
        cfg = _RECORDS.get(key)
    if cfg is None:
        cfg = record(spec, ctx)
        with _records_lock:
            if len(_RECORDS) >= _RECORDS_KEPT:
                _RECORDS.pop(next(iter(_RECORDS)))
            _RECORDS[key] = cfg
    return cfg


def build_component(group: str, spec: ComponentSpec, ctx: BuildContext) -> Built:
    """Resolve the spec's kind and make the component's configuration record (a built-in
    kind's from the last few made, when one was made from the same section and context)."""
    obj = resolve(group, spec.kind)
    fns = functions_of(group, obj, f"{group}.kind: {spec.kind!r}")
    record = getattr(obj, "record", None)
    try:
        if record is not None and spec.kind in GROUPS[group][1]:
            cfg = _built_in_record(group, spec, ctx, record)
        else:
            cfg = record(spec, ctx) if record is not None else ()
    except ComponentError:
        raise
    except Exception as exc:  # noqa: BLE001 - a user's record() failing is a bad component
        raise ComponentError(f"{group} {spec.kind!r}: record() failed ({first_line(exc)})") from None
    if not isinstance(cfg, tuple):
        raise ComponentError(f"{group} {spec.kind!r}: record() must return a NamedTuple, "
                             f"got {type(cfg).__name__}")
    return Built(spec.kind, fns, cfg)


def _shape_error(who: str, what: str, got: Any, expected: str) -> ComponentError:
    shape = getattr(got, "shape", None)
    desc = f"shape {shape}" if shape is not None else type(got).__name__
    return ComponentError(f"{who}: {what} returned {desc}, expected {expected}")


def _vec(who: str, what: str, v: Any, n: int | tuple[int, ...]) -> None:
    ns = (n,) if isinstance(n, int) else n
    a = np.asarray(v) if isinstance(v, np.ndarray) else None
    if a is None or a.ndim != 1 or a.shape[0] not in ns or a.dtype != np.float64:
        raise _shape_error(who, what, v, " or ".join(f"a float array of {k}" for k in ns))


def _mat(who: str, what: str, v: Any, shapes: tuple[tuple[int, int], ...]) -> None:
    if not isinstance(v, np.ndarray) or v.shape not in shapes or v.dtype != np.float64:
        raise _shape_error(who, what, v, " or ".join(f"a float array {s}" for s in shapes))


def check_controller(c: Built, X_hat: np.ndarray, ref: np.ndarray,
                     wrap: Callable[[Callable], Callable] = plain) -> None:
    """Run init and one step and check every output's type and shape. `wrap` gives the
    function to call (the plain one; the engine passes its compiler, so a component that does
    not compile is named here)."""
    who = f"controller {c.kind!r}"
    try:
        z = wrap(c.init)(c.cfg, X_hat)
        out = wrap(c.step)(c.cfg, z, 0.0, X_hat, ref, np.zeros(6))
    except Exception as exc:  # noqa: BLE001
        raise ComponentError(f"{who}: {first_line(exc)}") from None
    if not isinstance(out, tuple) or len(out) != 5:
        raise ComponentError(f"{who}: step must return (U, S, att, z, limited)")
    _vec(who, "step's U", out[0], 4)
    _vec(who, "step's S", out[1], 6)
    _mat(who, "step's att", out[2], ((3, 3),))
    if not isinstance(out[4], bool | np.bool_):
        raise _shape_error(who, "step's limited", out[4], "a bool")


def check_estimator(e: Built, X: np.ndarray, U: np.ndarray, m: int,
                    wrap: Callable[[Callable], Callable] = plain) -> None:
    """Run init, predict, update (with a measurement of m NaNs) and output once, and check."""
    who = f"estimator {e.kind!r}"
    try:
        s = wrap(e.init)(e.cfg)
        s = wrap(e.predict)(e.cfg, s, U)
        out = wrap(e.update)(e.cfg, s, np.full(m, math.nan))
        if not isinstance(out, tuple) or len(out) != 5:
            raise ComponentError(f"{who}: update must return (s, innovation, nis, accepted, present)")
        res = wrap(e.output)(e.cfg, out[0], X)
    except ComponentError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise ComponentError(f"{who}: {first_line(exc)}") from None
    _vec(who, "update's innovation", out[1], m)
    if not isinstance(res, tuple) or len(res) != 3:
        raise ComponentError(f"{who}: output must return (X_hat, d_hat, P)")
    _vec(who, "output's X_hat", res[0], 12)
    _vec(who, "output's d_hat", res[1], (6, 0))
    _mat(who, "output's P", res[2], ((12, 12), (0, 0)))


@cache  # read once per function: a batch asks for every flight
def source_digest_parts(fn: Callable) -> tuple[str, ...]:
    """What identifies a component function's code: its module, name and, for code outside
    quadsmc (whose kernels are digested as a whole), its module's source file."""
    f = plain(fn)
    mod = inspect.getmodule(f)
    name = getattr(mod, "__name__", "?")
    parts: tuple[str, ...] = (name, f.__qualname__)
    if not name.startswith("quadsmc."):
        try:
            parts += (inspect.getsource(mod) if mod is not None else f.__code__.co_code.hex(),)
        except (OSError, TypeError):
            parts += (f.__code__.co_code.hex(),)
    return parts

