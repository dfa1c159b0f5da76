"""Compile the package's pure kernels with numba, from their one source.

The laws and models are written once, as plain Python functions on flat arrays (model.py,
mixer.py, control/, references.py, disturbances.py, sensors.py, estimation/, metrics' kernels).
Here each of them is re-bound to a copy of its module's globals in which every other kernel
name points at the compiled version, then compiled with `numba.njit(cache=True)`. The plain
functions stay untouched for the Python path; the compiled copies are what the engine runs.
Nothing is written twice: the compiled code is the same bytecode.
"""

from __future__ import annotations

import hashlib
import os
import sys
import threading
import types
from collections.abc import Callable
from functools import cache
from importlib import import_module
from pathlib import Path
from typing import Any

# (module, kernel names), callees before callers is not required: globals are resolved when a
# kernel is first compiled, after every dispatcher exists.
KERNELS: dict[str, tuple[str, ...]] = {
    "quadsmc.linalg": ("matmul3", "solve3", "solve3_entries"),
    "quadsmc.ops": ("select",),
    "quadsmc.model": ("thrust_axis", "thrust_axis_partials", "f", "f_into", "dfdX", "dfdX_matmul",
                      "dfdX_matmul_into", "rk4_step", "rk4_step_into", "jacobian_work",
                      "rk4_step_jacobian", "rk4_step_jacobian_into", "rk4_step_jacobian_D",
                      "rk4_step_jacobian_D_into",
                      "euler_rate_matrix", "euler_rate_matrix_entries", "euler_rate_terms",
                      "euler_rate_entries",
                      "inertia_matrix", "inertia_entries", "coriolis_vector", "coriolis_entries"),
    "quadsmc.mixer": ("generalized_torques", "torque_entries", "normalized_inputs",
                      "normalized_inputs_into", "rotor_forces", "rotor_force_entries",
                      "forces_to_wrench", "wrench_entries", "mix", "mix_into", "unmix", "unmix_into"),
    "quadsmc.control.command_filter": ("command_filter_init", "command_filter_output",
                                       "command_filter_output_into", "command_filter_step",
                                       "command_filter_step_into"),
    "quadsmc.control.smc": ("switch", "smc_channel", "position_law", "position_law_into",
                            "attitude_law", "attitude_law_into", "controller_step",
                            "controller_step_into", "smc_init", "smc_step", "smc_step_into"),
    "quadsmc.control.cascade": ("latch", "latch_into", "latched_command", "invert_acceleration",
                                "attitude_reference", "attitude_reference_into", "surfaces",
                                "surfaces_into", "thrust_and_attitude_reference",
                                "thrust_and_attitude_reference_into", "controller_work",
                                "step_outputs", "filter_at_rest"),
    "quadsmc.control.fl": ("fl_init", "fl_step", "fl_step_into"),
    "quadsmc.control.backstepping": ("backstepping_channel", "bs_init", "bs_step", "bs_step_into"),
    "quadsmc.control.pid": ("pid_channel", "pid_init", "pid_step", "pid_step_into"),
    "quadsmc.control.sta": ("sta_channel", "sta_init", "sta_step", "sta_step_into"),
    "quadsmc.control.lqr": ("lqr_init", "lqr_step", "lqr_step_into"),
    "quadsmc.control.se3": ("se3_init", "desired_rotation", "desired_rotation_entries",
                            "attitude_error", "_rdt_r", "attitude_error_entries", "se3_step",
                            "se3_step_into"),
    "quadsmc.references": ("reference", "reference_into", "_quintic_entries",
                           "_harmonic", "reference_step", "reference_step_into"),
    "quadsmc.disturbances": ("disturbance", "disturbance_wrench", "disturbance_wrench_into",
                             "wrench_to_accel", "wrench_to_accel_into"),
    "quadsmc.plant": ("plant_init", "plant_work", "external_input_into",
                      "paper_plant_step", "paper_plant_step_into", "rigid_plant_step",
                      "rigid_plant_step_into"),
    "quadsmc.sensors": ("measure", "measure_into", "imu_truth", "imu_truth_into"),
    "quadsmc.envelope": ("envelope_violation",),
    "quadsmc.wind": ("filter_series",),
    "quadsmc.noise": ("philox", "_log_unit", "_sin_kernel", "_cos_kernel", "normal_pair", "uniform"),
    "quadsmc.rigid_body": ("rotation_matrix", "rotation_entries", "rigid_body_derivative",
                           "rigid_body_derivative_into", "rigid_body_rk4_step",
                           "rigid_body_rk4_step_into"),
    "quadsmc.estimation.ekf": ("update_work", "covariance_predict",
                               "covariance_predict_into", "kalman_update", "kalman_update_into",
                               "_copy_state", "ekf_update", "ekf_update_into"),
    "quadsmc.estimation.quadrotor": ("nees", "nees_into", "finite_difference_update",
                                     "ekf_process", "ekf_process_into", "ekf_process_jacobian",
                                     "ekf_process_jacobian_into", "ekf_init", "ekf_work",
                                     "ekf_predict", "ekf_predict_into", "ekf_correct",
                                     "ekf_correct_into", "ekf_output", "ekf_output_into",
                                     "ekf_copy", "no_innovation", "no_innovation_into",
                                     "finite_difference_update_into", "oracle_work",
                                     "oracle_copy", "oracle_predict_into", "oracle_update_into",
                                     "oracle_output_into", "fd_work", "fd_copy",
                                     "fd_predict_into", "fd_update_into", "fd_output_into",
                                     "oracle_init",
                                     "hold_predict", "oracle_update", "oracle_output", "fd_init",
                                     "fd_update", "fd_output"),
    "quadsmc.estimation.ukf": ("sigma_points", "sigma_points_into", "ukf_work", "ukf_predict",
                               "ukf_predict_into", "ukf_correct", "ukf_correct_into"),
    "quadsmc.estimation.luenberger": ("lu_init", "lu_predict", "lu_correct", "lu_output",
                                      "lu_work", "lu_predict_into", "lu_correct_into",
                                      "lu_output_into", "lu_copy"),
    "quadsmc.estimation.ins": ("ins_derivative", "ins_derivative_into", "ins_step",
                               "ins_step_into", "ins_jacobian_work", "ins_step_jacobian",
                               "ins_step_jacobian_into", "rate_map", "rate_map_into",
                               "ins_process_noise", "ins_process_noise_into", "ins_init",
                               "ins_work", "ins_disturbance", "ins_disturbance_into",
                               "ins_predict", "ins_predict_into", "ins_correct",
                               "ins_correct_into", "ins_output", "ins_output_into", "ins_copy"),
}


@cache
def numba_module() -> types.ModuleType:
    """numba, imported where quadsmc first compiles with it (not at `import quadsmc.engine`:
    the generated tier does not need it), with its typing memoised (engine/typing_memo.py:
    numba types each `a * b` of a kernel once, not once per statement)."""
    import numba

    from quadsmc.engine import typing_memo

    typing_memo.install()
    return numba


def _kernel_digest() -> str:
    # Read once per process: the sources that were compiled are the ones that name the folder,
    # even if a file is edited while a long batch runs. numba's version from its metadata:
    # naming the folder does not import numba.
    from importlib.metadata import version

    digest = hashlib.sha256(version("numba").encode())
    for mod_name in [*KERNELS, "quadsmc.linalg", "quadsmc.engine.jit", "quadsmc.loop"]:
        digest.update(Path(import_module(mod_name).__file__).read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> Path:
    """Where compiled kernels are cached: one folder per version of the kernels' sources.

    numba invalidates a cached function when its own file changes, not when a kernel it calls
    does; keying the folder by a digest of every kernel source (and numba's version) makes a
    stale engine impossible. QUADSMC_CACHE_DIR overrides the parent folder.
    """
    root = Path(os.environ.get("QUADSMC_CACHE_DIR", Path.home() / ".cache" / "quadsmc"))
    return root / f"numba-{_kernel_digest()}"


_lock = threading.Lock()


@cache
def _compiled_once() -> types.SimpleNamespace:
    numba = numba_module()

    from quadsmc.linalg import register_overloads

    register_overloads()
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_dir())  # read when each dispatcher is created, below
    try:
        return _compile_all(numba)
    finally:
        numba.config.CACHE_DIR = saved


def compiled() -> types.SimpleNamespace:
    """All kernels compiled (lazily, on first call of each), as attributes by name.

    Thread-safe: the dispatchers are made once, under a lock, with numba's cache folder
    pointed at `cache_dir()` while they are made (two threads racing here once picked up a
    stale cache from another folder).
    """
    with _lock:
        return _compiled_once()


# Kernels compiled inlined into their callers (numba's IR inlining): each takes or passes on
# records of arrays, which numba's calling convention copies field by field onto the stack
# (the EKF's update: about 250 words a call); inlined, the copies are gone. Each is called
# from a component's function, inlined into the loop's every-step site (loop.HOT) or
# compiled once and shared by the loops that call it elsewhere (docs/benchmarks.md).
INLINE = frozenset({"ekf_update_into", "kalman_update_into", "ekf_process_jacobian_into",
                    "covariance_predict_into", "controller_step_into", "nees_into"})


def _compile_all(numba: types.ModuleType) -> types.SimpleNamespace:
    def make(fn: types.FunctionType, g: dict) -> Callable:
        inline = "always" if fn.__name__ in INLINE else "never"
        return numba.njit(cache=True, inline=inline)(_clone(fn, g))
    return types.SimpleNamespace(**rebind_kernels(make))


def rebind_kernels(make: Callable[[types.FunctionType, dict], Callable],
                   extra: dict | None = None) -> dict[str, Callable]:
    """Every kernel of KERNELS as `make(fn, globals)`, the globals a copy of its module's in
    which every other kernel name is its twin (and `extra` added last): numba's compiled
    kernels here, the tracer's in engine/generate.py."""
    originals = {}
    for mod_name, names in KERNELS.items():
        mod = import_module(mod_name)
        for name in names:
            if name in originals:
                raise RuntimeError(f"kernel name {name!r} is not unique")
            originals[name] = (mod, getattr(mod, name))
    overlays: dict[str, dict] = {}
    twins = {}
    for name, (mod, fn) in originals.items():
        g = overlays.setdefault(mod.__name__, dict(vars(mod)))
        twins[name] = make(fn, g)
    for g in overlays.values():
        g.update(twins)
        g.update(extra or {})
    return twins


_user_overlays: dict[str, dict] = {}


def _with_cache_dir(make: Callable[[], Any]) -> Any:
    numba = numba_module()

    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(cache_dir())
    try:
        return make()
    finally:
        numba.config.CACHE_DIR = saved


def jit_function(fn: Callable) -> Callable:
    """The compiled twin of a component function.

    quadsmc's kernels come from `compiled()`; a numba dispatcher is used as it is; a user's
    plain function is compiled in a copy of its module's globals in which every other plain
    function of that module is compiled too (so the helpers it calls compile with it).
    """
    numba = numba_module()
    from numba.core.registry import CPUDispatcher

    if isinstance(fn, CPUDispatcher):
        return fn
    K = compiled()
    name = getattr(fn, "__name__", "")
    mod_name = getattr(fn, "__module__", "") or ""
    if mod_name in KERNELS and name in KERNELS[mod_name]:
        return getattr(K, name)
    if not isinstance(fn, types.FunctionType):
        raise TypeError(f"{name or fn!r} is not a function")
    with _lock:
        g = _user_overlays.get(mod_name)
        if g is None:
            def make(plain: dict, g: dict) -> dict:
                return _with_cache_dir(lambda: {k: numba.njit(cache=True)(_clone(v, g))
                                                for k, v in plain.items()})

            g = _user_overlays[mod_name] = module_overlay(mod_name, lambda n: getattr(K, n), {}, make)
    twin = g.get(name)
    if twin is None or getattr(twin, "py_func", None) is None or twin.py_func.__code__ is not fn.__code__:
        twin = _with_cache_dir(lambda: numba.njit(cache=True)(_clone(fn, g)))
    return twin


def module_overlay(mod_name: str, twin: Callable[[str], Callable], extra: dict,
                   rebind: Callable[[dict, dict], dict]) -> dict:
    """A copy of a user module's globals in which the quadsmc kernels it calls (mix,
    position_law, ...) are their twins (`twin(name)`: compiled, or traced), `extra` is added
    (the tracer's shims), and its own plain functions are re-bound to the copy by
    `rebind(plain functions, globals)` (so the helpers a component calls come along)."""
    mod = sys.modules.get(mod_name) or import_module(mod_name)
    g = dict(vars(mod))
    g.update({k: twin(v.__name__) for k, v in vars(mod).items()
              if isinstance(v, types.FunctionType) and v.__name__ in KERNELS.get(v.__module__, ())})
    g.update(extra)
    plain = {k: v for k, v in vars(mod).items()
             if isinstance(v, types.FunctionType) and v.__module__ == mod_name}
    g.update(rebind(plain, g))
    return g


def _clone(fn: types.FunctionType, g: dict) -> types.FunctionType:
    clone = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__qualname__ = fn.__qualname__
    clone.__module__ = fn.__module__
    clone.__doc__ = fn.__doc__
    return clone


_loops: dict[str, Callable] = {}


def _loop_tag(functions: dict[str, Any]) -> str:
    from quadsmc import loop
    from quadsmc.components import source_digest_parts

    parts = []
    for role in loop.ROLES:
        fn = functions[role]
        if isinstance(fn, loop.Adapted):
            parts.append((role, "adapted", fn.template.__name__, *source_digest_parts(fn.owner)))
        else:
            parts.append((role, *source_digest_parts(fn)))
    return loop.tag_of(parts)


def loop_is_compiled(functions: dict[str, Any]) -> bool:
    """Whether the generic loop for these components (the loop's roles, Flight.loop_functions)
    is compiled in this process or cached."""
    tag = _loop_tag(functions)
    if tag in _loops:
        return True
    root = cache_dir()
    return root.is_dir() and any(root.glob(f"*/loop.run_flight_{tag}-*.nbc"))


def compiled_loop(functions: dict[str, Any]) -> Callable:
    """loop.run_flight bound to the compiled twins of `functions` (the loop's roles,
    Flight.loop_functions; an adapter compiled around its value function's twin), compiled
    with numba (nogil, cached on disk under a name digested from the components' code)."""
    numba = numba_module()

    from quadsmc import loop

    tag = _loop_tag(functions)
    with _lock:
        fn = _loops.get(tag)
    if fn is not None:
        return fn
    from quadsmc.components import source_digest_parts

    def twin(fn: Any) -> Callable:
        if isinstance(fn, loop.Adapted):
            value = jit_function(fn.value) if fn.value is not None else None
            own = loop.tag_of([(fn.template.__name__, *source_digest_parts(fn.owner))])
            return _with_cache_dir(lambda: numba.njit(cache=True)(loop.adapter(fn, value, own)))
        return jit_function(fn)

    twins = {role: twin(functions[role]) for role in loop.ROLES}
    from quadsmc.linalg import INTRINSICS

    kernels = {**vars(compiled()), **INTRINSICS}  # compiled() registered the intrinsics
    # the every-step sites call their roles inlined (no stack copy of the records they take)
    hot = {role: numba.njit(inline="always")(twins[role].py_func) for role in loop.HOT}
    bound = loop.bind(twins, kernels, tag, hot)
    fn = _with_cache_dir(lambda: numba.njit(cache=True, nogil=True)(bound))
    with _lock:
        return _loops.setdefault(tag, fn)
