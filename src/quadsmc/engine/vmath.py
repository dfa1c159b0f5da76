"""sin, cos and atan without branches, for the batch kernel's loops over flights.

llvmlite has no vector math library, so `math.sin` in a loop over flights is a scalar call
that stops LLVM from vectorising the loop. These are the same functions written with
selects only (fdlibm's polynomial kernels, after a Cody-Waite reduction for sin and cos and
fdlibm's five-interval reduction for atan), so a loop that calls them vectorises once they
are inlined. Accuracy: within 2 ulp of libm for |x| < 2^20 (tests/test_lanes.py checks a
million points); beyond, the reduction loses digits (the flights' angles stay far below).
The two polynomial kernels are quadsmc.noise's (its Box-Muller needs them too, and the noise
module sits below the engine).

The functions are plain Python (the test runs them as they are); engine/generate.py writes
their source into each batch kernel's module, so the kernel's digest covers them.
"""

from __future__ import annotations

import inspect
import math

from quadsmc.noise import _cos_kernel, _sin_kernel

# pi/2 in three parts (fdlibm's pio2_1, pio2_2, pio2_3: 33 + 33 + 53 bits)
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_INV_PIO2 = 6.36619772367581382433e-01


def _select(c, a, b):  # noqa: ANN001, ANN202 - typed by numba where it is compiled
    return a if c else b


def _reduce(x: float) -> tuple[float, float]:
    """(r, quadrant): x = r + quadrant pi/2, |r| <= pi/4, quadrant in 0..3 as a float."""
    k = math.floor(x * _INV_PIO2 + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    return r, k - 4.0 * math.floor(k * 0.25)


def vsin(x: float) -> float:
    """sin(x), branch-free."""
    r, q = _reduce(x)
    s, c = _sin_kernel(r), _cos_kernel(r)
    odd = (q == 1.0) | (q == 3.0)
    v = _select(odd, c, s)
    return _select(q >= 2.0, -v, v)


def vcos(x: float) -> float:
    """cos(x), branch-free."""
    r, q = _reduce(x)
    s, c = _sin_kernel(r), _cos_kernel(r)
    odd = (q == 1.0) | (q == 3.0)
    v = _select(odd, s, c)
    return _select((q == 1.0) | (q == 2.0), -v, v)


def vatan(x: float) -> float:
    """atan(x), branch-free (fdlibm s_atan: the interval's reduction chosen by selects)."""
    a = abs(x)
    i0 = a >= 0.4375
    i1 = a >= 0.6875
    i2 = a >= 1.1875
    i3 = a >= 2.4375
    num = _select(i3, -1.0, _select(i2, a - 1.5, _select(i1, a - 1.0, _select(i0, 2.0 * a - 1.0, a))))
    den = _select(i3, a, _select(i2, 1.0 + 1.5 * a, _select(i1, a + 1.0, _select(i0, 2.0 + a, 1.0))))
    hi = _select(i3, 1.57079632679489655800e+00, _select(i2, 9.82793723247329054082e-01, _select(
        i1, 7.85398163397448278999e-01, _select(i0, 4.63647609000806093515e-01, 0.0))))
    lo = _select(i3, 6.12323399573676603587e-17, _select(i2, 1.39033110312309984516e-17, _select(
        i1, 3.06161699786838301793e-17, _select(i0, 2.26987774529616870924e-17, 0.0))))
    r = num / den
    z = r * r
    w = z * z
    s1 = z * (3.33333333333329318027e-01 + w * (1.42857142725034663711e-01 + w * (
        9.09088713343650656196e-02 + w * (6.66107313738753120669e-02 + w * (
            4.97687799461593236017e-02 + w * 1.62858201153657823623e-02)))))
    s2 = w * (-1.99999999998764832476e-01 + w * (-1.11111104054623557880e-01 + w * (
        -7.69187620504482999495e-02 + w * (-5.83357013379057348645e-02 + w * -3.65315727442169155270e-02))))
    small = r - r * (s1 + s2)
    reduced = hi - ((r * (s1 + s2) - lo) - r)
    v = _select(i0, reduced, small)
    return _select(x < 0.0, -v, v)


FUNCTIONS = (_select, _sin_kernel, _cos_kernel, _reduce, vsin, vcos, vatan)
# the batch kernel's names for the calls the tracer emits
CALLS = {"sin": "vsin", "cos": "vcos", "atan": "vatan", "sqrt": "vsqrt"}


def source() -> str:
    """The functions' source for a batch kernel's module: compiled by numba and inlined into
    the loops (a call stops the vectoriser), select and sqrt as this module's intrinsics; the
    digest of this file in a comment, so that a kernel compiled before a change of it is not
    taken from numba's cache."""
    import hashlib
    from pathlib import Path

    digest = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
    consts = [f"{k} = {v!r}" for k, v in globals().items() if k.startswith(("_PIO2", "_INV_PIO2"))]
    parts = [f"# quadsmc.engine.vmath {digest}\nfrom quadsmc.engine.vmath import select, vsqrt\n\n"
             "_select = select\n" + "\n".join(consts)]
    for fn in FUNCTIONS[1:]:
        parts.append("@njit(cache=True, inline='always')\n" + inspect.getsource(fn))
    return "\n\n".join(parts) + "\n"


def _select_intrinsic():  # noqa: ANN202
    """`select(c, a, b)` as one LLVM select instruction (a numba intrinsic): a call to a
    compiled function is what stops the loop vectoriser, and `a if c else b` is four basic
    blocks for numba to type and lower."""
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def select(typingctx, c, a, b):  # noqa: ANN001, ANN202
        rt = a if a == b else typingctx.unify_types(a, b)
        if rt is None or isinstance(rt, types.Boolean) and a != b:
            rt = types.float64
        sig = rt(c, a, b)

        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
            cv = context.cast(builder, args[0], signature.args[0], types.boolean)
            av = context.cast(builder, args[1], signature.args[1], rt)
            bv = context.cast(builder, args[2], signature.args[2], rt)
            return builder.select(cv, av, bv)

        return sig, codegen

    return select


def _sqrt_intrinsic():  # noqa: ANN202
    """`sqrt(x)` as LLVM's sqrt intrinsic (numba's math.sqrt calls libm's, which the loop
    vectoriser cannot widen): the same correctly rounded IEEE square root, NaN below 0."""
    from llvmlite import ir
    from numba.core import types
    from numba.extending import intrinsic

    @intrinsic
    def sqrt(typingctx, x):  # noqa: ANN001, ANN202
        sig = types.float64(x)

        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
            v = context.cast(builder, args[0], signature.args[0], types.float64)
            fn = builder.module.declare_intrinsic("llvm.sqrt", [ir.DoubleType()])
            return builder.call(fn, [v])

        return sig, codegen

    return sqrt


def __getattr__(name: str):  # noqa: ANN202 - PEP 562: the intrinsics made where numba needs them
    """`select` and `vsqrt`, numba's intrinsics, made (importing numba) on first use: a
    numba-compiled module imports them; engine/native.py knows them by name."""
    if name in ("select", "vsqrt"):
        value = _select_intrinsic() if name == "select" else _sqrt_intrinsic()
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
