"""The engine's noise fillers: quadsmc.noise's draw functions in loops LLVM vectorises.

A loop over noise.normal_pair compiled as it is would be scalar: its `select` is a branch
and its `sqrt` a libm call, and 12,000 normals of a 2 s flight took 0.64 ms. Here
the same functions' source (noise.source(): select and sqrt bound to engine/vmath.py's
intrinsics, as in the batch kernel) is compiled with a loop over rows innermost, written
column by column into a (columns, rows) buffer: the numbers are the same, bit for bit
(tests/test_noise.py), a few times faster. `build` gets them from `kernels()`.
"""

from __future__ import annotations

import hashlib
import inspect
import threading
import types
from functools import cache
from typing import Any

import numpy as np

from quadsmc import noise
from quadsmc.engine import vmath

_LOOPS = '''

@njit(cache=True, nogil=True, error_model="numpy")
def normals_by_column(out, k0, k1, stream, first_row):
    """out[2 p + h, i]: column 2 p + h of the stream's row first_row + i."""
    for p in range(out.shape[0] // 2):
        pp = np.uint64(p)
        for i in range(out.shape[1]):
            z0, z1 = normal_pair(k0, k1, np.uint64(first_row + i), pp, stream)
            out[2 * p, i] = z0
            out[2 * p + 1, i] = z1


@njit(cache=True, nogil=True, error_model="numpy")
def uniforms_by_row(out, k0, k1, stream):
    for i in range(out.shape[0]):
        out[i] = uniform(k0, k1, np.uint64(i), _ZERO, stream)
'''


def _source() -> str:
    uniform = "@njit(cache=True, inline='always')\n" + inspect.getsource(noise.uniform)
    return "\n".join(["import math", "", "import numpy as np", "from numba import njit", "",
                      vmath.source(), "sqrt = vsqrt", noise.source(), uniform, _LOOPS])


_lock = threading.Lock()


@cache
def _module() -> Any:
    """The fillers, compiled by the generated kernels' backend (engine/native.py by default;
    numba's from the source written to the cache folder under its digest and imported)."""
    from quadsmc.engine import native
    from quadsmc.engine.generate import _vectoriser_options, backend, load_module
    from quadsmc.engine.jit import cache_dir

    source = _source()
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    _vectoriser_options()
    if backend() == "native":
        return types.SimpleNamespace(**native.load(source, f"fill-{digest}", cache_dir() / "native",
                                                   ("normals_by_column", "uniforms_by_row")))
    return load_module(source, "fill", digest)


def fill_normals(out: np.ndarray, k0: Any, k1: Any, stream: Any, first_row: int) -> None:
    """out[i, j] = column j of stream's row first_row + i (noise.normals' `fill`)."""
    rows, cols = out.shape
    with _lock:
        mod = _module()
    buf = np.empty((2 * ((cols + 1) // 2), rows))
    mod.normals_by_column(buf, k0, k1, stream, first_row)
    out[:] = buf[:cols].T


def fill_uniforms(out: np.ndarray, k0: Any, k1: Any, stream: Any) -> None:
    """out[i] = stream's uniform of row i (noise.uniforms' `fill`)."""
    with _lock:
        mod = _module()
    mod.uniforms_by_row(out, k0, k1, stream)


def _filter_series(*args: Any) -> Any:
    """The compiled turbulence filter, compiled (by numba, with every kernel) when a flight
    first has turbulence: a flight without it does not import numba."""
    from quadsmc.engine.jit import compiled

    return compiled().filter_series(*args)


def kernels() -> types.SimpleNamespace:
    """What the engine passes to sim.build: the compiled turbulence filter and these fillers."""
    return types.SimpleNamespace(filter_series=_filter_series, fill_normals=fill_normals,
                                 fill_uniforms=fill_uniforms)
