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
import threading
import types
from functools import cache
from importlib import import_module
from pathlib import Path

# (module, kernel names), callees before callers is not required: globals are resolved when a
# kernel is first compiled, after every dispatcher exists.
KERNELS: dict[str, tuple[str, ...]] = {
    "quadsmc.linalg": ("matmul3", "solve3"),
    "quadsmc.model": ("thrust_axis", "thrust_axis_partials", "f", "dfdX", "dfdX_matmul", "rk4_step",
                      "rk4_step_jacobian", "rk4_step_jacobian_D", "euler_rate_matrix", "euler_rate_terms",
                      "inertia_matrix", "coriolis_vector"),
    "quadsmc.mixer": ("generalized_torques", "normalized_inputs", "rotor_forces", "forces_to_wrench",
                      "mix", "unmix"),
    "quadsmc.control.command_filter": ("command_filter_output", "command_filter_step"),
    "quadsmc.control.smc": ("switch", "smc_channel", "position_law", "attitude_law",
                            "controller_step"),
    "quadsmc.references": ("reference", "_quintic", "_harmonic"),
    "quadsmc.disturbances": ("disturbance", "disturbance_wrench", "wrench_to_accel"),
    "quadsmc.plant": ("plant_step",),
    "quadsmc.sensors": ("measure",),
    "quadsmc.envelope": ("envelope_violation",),
    "quadsmc.wind": ("filter_series",),
    "quadsmc.rigid_body": ("rotation_matrix", "rigid_body_derivative", "rigid_body_rk4_step"),
    "quadsmc.estimation.ekf": ("symmetrize", "covariance_predict", "joseph_update", "ekf_update"),
    "quadsmc.estimation.quadrotor": ("nees", "finite_difference_update", "ekf_process",
                                     "ekf_process_jacobian"),
    "quadsmc.engine.loop": ("run_flight",),
}


@cache
def _kernel_digest() -> str:
    # Read once per process: the sources that were compiled are the ones that name the folder,
    # even if a file is edited while a long batch runs.
    import numba

    digest = hashlib.sha256(numba.__version__.encode())
    for mod_name in [*KERNELS, "quadsmc.linalg", "quadsmc.engine.jit"]:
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
    import numba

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


def _compile_all(numba: types.ModuleType) -> types.SimpleNamespace:
    originals = {}
    for mod_name, names in KERNELS.items():
        mod = import_module(mod_name)
        for name in names:
            if name in originals:
                raise RuntimeError(f"kernel name {name!r} is not unique")
            originals[name] = (mod, getattr(mod, name))
    overlays: dict[str, dict] = {}
    jitted = {}
    for name, (mod, fn) in originals.items():
        g = overlays.setdefault(mod.__name__, dict(vars(mod)))
        clone = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
        clone.__qualname__ = fn.__qualname__
        clone.__module__ = fn.__module__
        clone.__doc__ = fn.__doc__
        nogil = name == "run_flight"
        jitted[name] = numba.njit(cache=True, nogil=nogil)(clone)
    for g in overlays.values():
        g.update(jitted)
    return types.SimpleNamespace(**jitted)
