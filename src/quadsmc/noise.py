"""Every random draw of a flight: a counter-based generator keyed by (seed, stream, row, pair).

A draw is a pure function of where it is used, not of how many draws came before it:

    key     = (seed mod 2^32, seed div 2^32)              simulation.seed, 0 <= seed < 2^63
    counter = (row, pair, stream, 0)                      row: the step or sample, pair: the
                                                          column pair (columns 2 pair, 2 pair + 1)
    x0..x3  = Philox4x32-10(counter, key)                 Salmon et al., "Parallel random
                                                          numbers: as easy as 1, 2, 3", SC'11
    u1 = (1 + (x0 >> 5) 2^26 + (x1 >> 6)) 2^-53           in (0, 1]
    u2 = ((x2 >> 5) 2^26 + (x3 >> 6)) 2^-53               in [0, 1)
    column 2 pair     = sqrt(-2 ln u1) cos(2 pi u2)       Box-Muller: two independent
    column 2 pair + 1 = sqrt(-2 ln u1) sin(2 pi u2)       standard normals per counter
    uniform           = ((x0 >> 5) 2^26 + (x1 >> 6)) 2^-53   in [0, 1) (faults' coin flips)

So a flight draws the same numbers alone, in any batch, in any lane of a batch kernel and on
any machine, and a kernel can draw its own noise at the step it needs it (engine/lanes.py)
instead of reading arrays drawn before the flight: this module's functions are plain
arithmetic, selects and sqrt, so one source runs on numpy arrays here (the Python path and
`build`) and, inlined into the batch kernel's loop over flights, vectorised by LLVM. ln, sin
and cos are written out (fdlibm's log kernel; the polynomials of engine/vmath.py) because
libm's differ by platform and a call stops the vectoriser; both are within 2 ulp of libm
(tests/test_noise.py). The streams of a flight are named in STREAMS.
"""

from __future__ import annotations

import inspect
import math
import types
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsmc.ops import select

sqrt = math.sqrt

# the streams of a flight (counter word 2), so that changing one setting reshuffles no other
STREAMS = {"sensor": 0, "plant": 1, "initial": 2, "wind": 3, "wind_initial": 4,
           "outlier_hit": 5, "outlier_direction": 6, "dropout": 7, "imu_white": 8,
           "imu_walk": 9}

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_S32 = _U(32)
_S5 = _U(5)
_S6 = _U(6)
_ZERO = _U(0)
_PM0 = _U(0xD2511F53)  # Philox4x32's multipliers and Weyl key increments
_PM1 = _U(0xCD9E8D57)
_PW0 = _U(0x9E3779B9)
_PW1 = _U(0xBB67AE85)
_2P26 = 67108864.0
_2M53 = 1.1102230246251565e-16  # 2^-53
_LN2_HI = 6.93147180369123816490e-01  # fdlibm's ln2 in two parts
_LN2_LO = 1.90821492927058770002e-10
_SQRT1_2 = 0.70710678118654752440
_PIO2 = 1.57079632679489661923
_RINT = 6755399441055744.0  # 1.5 2^52: x + _RINT - _RINT rounds |x| < 2^51 to an integer


def philox(c0, c1, c2, c3, k0, k1):  # noqa: ANN001, ANN201 - uint64 scalars or arrays < 2^32
    """Philox4x32-10: ten rounds of two 32 x 32 -> 64-bit products, the key bumped by the
    Weyl increments between rounds. Words are uint64 holding 32-bit values."""
    for _ in range(10):
        p0 = _PM0 * c0
        p1 = _PM1 * c2
        c0, c1, c2, c3 = ((p1 >> _S32) ^ c1 ^ k0, p1 & _M32, (p0 >> _S32) ^ c3 ^ k1, p0 & _M32)
        k0 = (k0 + _PW0) & _M32
        k1 = (k1 + _PW1) & _M32
    return c0, c1, c2, c3


def _log_unit(x):  # noqa: ANN001, ANN202
    """ln x for 2^-53 <= x <= 1: scaled by exact powers of two into [sqrt(1/2), sqrt(2)),
    then fdlibm's e_log kernel."""
    e = 0.0 * x
    c = x < 2.3283064365386963e-10  # 2^-32, written out: a loop would not vectorise
    x = select(c, x * 4294967296.0, x)
    e = select(c, e - 32.0, e)
    c = x < 1.52587890625e-05
    x = select(c, x * 65536.0, x)
    e = select(c, e - 16.0, e)
    c = x < 0.00390625
    x = select(c, x * 256.0, x)
    e = select(c, e - 8.0, e)
    c = x < 0.0625
    x = select(c, x * 16.0, x)
    e = select(c, e - 4.0, e)
    c = x < 0.25
    x = select(c, x * 4.0, x)
    e = select(c, e - 2.0, e)
    c = x < 0.5
    x = select(c, x * 2.0, x)
    e = select(c, e - 1.0, e)
    c = x < _SQRT1_2
    x = select(c, x * 2.0, x)
    e = select(c, e - 1.0, e)
    f = x - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (3.999999999940941908e-01 + w * (2.222219843214978396e-01
                                              + w * 1.531383769920937332e-01))
    t2 = z * (6.666666666666735130e-01 + w * (2.857142874366239149e-01 + w * (
        1.818357216161805012e-01 + w * 1.479819860511658591e-01)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    return e * _LN2_HI - ((hfsq - (s * (hfsq + r) + e * _LN2_LO)) - f)


def _sin_kernel(r):  # noqa: ANN001, ANN202
    """sin on [-pi/4, pi/4] (fdlibm __kernel_sin, no tail; engine/vmath.py's sin and cos use it)."""
    z = r * r
    v = z * r
    p = 8.33333333332248946124e-03 + z * (-1.98412698298579493134e-04 + z * (
        2.75573137070700676789e-06 + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)))
    return r + v * (-1.66666666666666324348e-01 + z * p)


def _cos_kernel(r):  # noqa: ANN001, ANN202
    """cos on [-pi/4, pi/4] (fdlibm __kernel_cos, no tail; engine/vmath.py's sin and cos use it)."""
    z = r * r
    w = z * z
    p = z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03
                                              + z * 2.48015872894767294178e-05)) \
        + w * w * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09
                                                      + z * -1.13596475577881948265e-11))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + z * p)


def normal_pair(k0, k1, row, pair, stream):  # noqa: ANN001, ANN201 - uint64 words
    """(column 2 pair, column 2 pair + 1) of stream's row: two standard normals (Box-Muller
    on the counter's two uniforms; module docstring)."""
    x0, x1, x2, x3 = philox(row, pair, stream, _ZERO, k0, k1)
    u1 = (1.0 + (x0 >> _S5) * _2P26 + (x1 >> _S6)) * _2M53
    y = 4.0 * (((x2 >> _S5) * _2P26 + (x3 >> _S6)) * _2M53)  # 4 u2, exact
    q = (y + _RINT) - _RINT  # the quadrant: 2 pi u2 = q pi/2 + r, |r| <= pi/4
    r = (y - q) * _PIO2
    rad = sqrt(-2.0 * _log_unit(u1))
    s, c = _sin_kernel(r), _cos_kernel(r)
    odd = (q == 1.0) | (q == 3.0)
    sin_v = select(odd, c, s)
    cos_v = select(odd, s, c)
    sin_v = select(q >= 2.0, -sin_v, sin_v)  # q = 4 is q = 0
    sin_v = select(q == 4.0, -sin_v, sin_v)
    cos_v = select((q == 1.0) | (q == 2.0), -cos_v, cos_v)
    return rad * cos_v, rad * sin_v


def uniform(k0, k1, row, pair, stream):  # noqa: ANN001, ANN201
    """A uniform draw in [0, 1) of stream's row (the first word pair of the counter)."""
    x0, x1, _, _ = philox(row, pair, stream, _ZERO, k0, k1)
    return ((x0 >> _S5) * _2P26 + (x1 >> _S6)) * _2M53


def _on_arrays() -> dict[str, types.FunctionType]:
    """The draw functions re-bound to numpy's select and sqrt: the same code, on arrays."""
    g = dict(globals(), select=np.where, sqrt=np.sqrt)
    fns = {f.__name__: types.FunctionType(f.__code__, g, f.__name__, f.__defaults__)
           for f in (philox, _log_unit, _sin_kernel, _cos_kernel, normal_pair, uniform)}
    g.update(fns)
    return fns


_ARRAYS = _on_arrays()


def key(seed: int) -> tuple[np.uint64, np.uint64]:
    """A seed's Philox key (two 32-bit words)."""
    if not 0 <= seed < 2**63:
        raise ValueError(f"seed: must be in [0, 2^63), got {seed}")
    return _U(seed & 0xFFFFFFFF), _U(seed >> 32)


def normals(seed: int, stream: str, rows: int, cols: int, first_row: int = 0,
            fill: Any = None) -> np.ndarray:
    """Standard normals (rows, cols) of a stream: entry (i, j) is the draw of row
    first_row + i, column j (module docstring). fill(out, k0, k1, stream, first_row): the
    engine's compiled filler (engine/fill.py), else the same functions run on numpy arrays;
    the numbers are the same."""
    k0, k1 = key(seed)
    if fill is not None:
        out = np.empty((rows, cols))
        fill(out, k0, k1, _U(STREAMS[stream]), first_row)
        return out
    pairs = (cols + 1) // 2
    r = np.arange(first_row, first_row + rows, dtype=np.uint64)[:, None]
    p = np.arange(pairs, dtype=np.uint64)[None, :]
    r, p = np.broadcast_arrays(r, p)
    z0, z1 = _ARRAYS["normal_pair"](k0, k1, r, p, _U(STREAMS[stream]))
    out = np.empty((rows, 2 * pairs))
    out[:, 0::2] = z0
    out[:, 1::2] = z1
    return out[:, :cols]


def uniforms(seed: int, stream: str, rows: int, fill: Any = None) -> np.ndarray:
    """Uniforms in [0, 1), one per row of a stream (fill(out, k0, k1, stream): the engine's
    compiled filler)."""
    k0, k1 = key(seed)
    if fill is not None:
        out = np.empty(rows)
        fill(out, k0, k1, _U(STREAMS[stream]))
        return out
    return _ARRAYS["uniform"](k0, k1, np.arange(rows, dtype=np.uint64), _U(0), _U(STREAMS[stream]))


def source() -> str:
    """The draw functions' source for a batch kernel's module, inlined into its loops over
    flights (select and sqrt bound there to engine/vmath.py's intrinsics). The module holds
    engine/vmath.py's source before it, which brings the sin and cos kernels."""
    consts = [f"{k} = np.uint64({int(v)})" if isinstance(v, np.uint64) else f"{k} = {v!r}"
              for k, v in globals().items() if k.startswith("_") and k[1:].isupper()
              and isinstance(v, (float, np.uint64))]
    parts = ["\n".join(consts)]
    for fn in (philox, _log_unit, normal_pair, uniform):
        parts.append("@njit(cache=True, inline='always')\n" + inspect.getsource(fn))
    return "\n\n".join(parts) + "\n"


@dataclass(frozen=True)
class Draws:
    """A flight's draws: its seed, and the engine's compiled fillers when it passes them (the
    numbers are the same without them, drawn by the same functions on arrays)."""

    seed: int
    fill_normals: Any = None
    fill_uniforms: Any = None

    def normals(self, stream: str, rows: int, cols: int) -> np.ndarray:
        """Standard normals (rows, cols) of one of STREAMS."""
        return normals(self.seed, stream, rows, cols, fill=self.fill_normals)

    def uniforms(self, stream: str, rows: int) -> np.ndarray:
        """Uniforms in [0, 1), one per row of one of STREAMS."""
        return uniforms(self.seed, stream, rows, fill=self.fill_uniforms)
