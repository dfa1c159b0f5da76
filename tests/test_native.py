"""engine/native.py: the generated kernels' subset of Python compiled by LLVM directly.

Oracles: numba compiling the same source (the other backend: bitwise the same), CPython
running it (the same numbers where numba's semantics are Python's), and hand derivations
where they are not (numba's unrolled integer powers)."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from quadsmc.engine import native

SOURCE = textwrap.dedent('''
    import math

    import numpy as np

    _K = np.uint64(2654435769)
    _M32 = np.uint64(4294967295)
    _S7 = np.uint64(7)
    _HALF = 0.5


    def select(c, a, b):
        return a if c else b


    def _pair(a, b):
        return a + b, a * b


    def probe(x, y, n, out, iout, flags):
        out[0] = x ** 2
        out[1] = x ** 3
        out[2] = x ** -2
        out[3] = abs(x) ** y
        out[4] = -(x - x)
        out[5] = max(x, math.nan)
        out[6] = max(math.nan, x)
        out[7] = min(y, x)
        out[8] = x // y
        out[9] = x % y
        out[10] = math.floor(y * 3.0) * _HALF
        out[11] = select(x < y, x, y)
        s, p = _pair(x, y)
        out[12] = s
        out[13] = p
        out[14] = math.atan2(x, y) + math.tan(x) + math.exp(-abs(y)) + math.log(abs(x) + 1.0)
        out[15] = math.sin(x) * math.cos(y) + math.sqrt(abs(y)) + math.atan(x)
        v = out[16:20]
        v[0] = x / y
        v[-1] = n * y
        out[17] = select(math.isfinite(x / (y - y)), 1.0, 0.0)
        out[18] = x if n > 2 else y
        iout[0] = n // 3
        iout[1] = n % 3
        iout[2] = (-n) // 3
        iout[3] = (-n) % 3
        iout[4] = n // -4
        iout[5] = n % -4
        iout[6] = abs(-n) + int(y * 2.0)
        u = np.uint64(n) * _K
        iout[7] = (u >> _S7) & _M32
        k = 0
        while True:
            k += 1
            if k > 4:
                break
        iout[8] = k
        t = 0
        for i in range(5, 0, -2):
            t += i
        for i in range(10):
            if i % 2 == 0:
                continue
            t += i
        iout[9] = t
        iout[10] = True + True
        iout[n - 1] = 77
        flags[0] = x < y
        flags[1] = not flags[0]
        flags[2] = (x != x) or (y > 0.0)
        return n * 2
''')

CASES = [(1.7, 0.3, 5), (-2.25, 0.75, 3), (0.1, -3.5, 7), (-4.0, 2.0, 11), (1e300, -1e-300, 4)]


def _run(fn, x, y, n):
    out, iout, flags = np.zeros(20), np.zeros(12, dtype=np.int64), np.zeros(3, dtype=bool)
    ret = fn(x, y, n, out, iout, flags)
    return ret, out, iout, flags


@pytest.fixture(scope="module")
def kernels():
    import numba

    ns: dict = {}
    exec(compile(SOURCE, "probe", "exec"), ns)  # noqa: S102 - our own source
    jit = numba.njit(error_model="numpy")
    for name in ("select", "_pair"):
        ns[name] = jit(ns[name])
    ns["probe_numba"] = jit(ns["probe"])
    nat = native.load(SOURCE, "probe", None, ("probe",))["probe"]
    return ns, nat


@pytest.mark.parametrize("case", CASES)
def test_every_construct_gives_numbas_numbers_to_the_bit(kernels, case) -> None:
    ns, nat = kernels
    with np.errstate(all="ignore"):
        want = _run(ns["probe_numba"], *case)
        got = _run(nat, *case)
    assert got[0] == want[0]
    differ = np.flatnonzero(got[1].view(np.int64) != want[1].view(np.int64))
    assert differ.size == 0, differ
    assert np.array_equal(got[2], want[2]) and np.array_equal(got[3], want[3])


@pytest.mark.parametrize("case", CASES)
def test_python_semantics_and_numbas_unrolled_powers(kernels, case) -> None:
    """CPython runs the same source: every entry the same but the powers, which numba (and
    so the kernels) computes as products: x**3 = x (x x), x**-2 = 1 / (x x)."""
    ns, nat = kernels
    x, y, n = case
    with np.errstate(all="ignore"):  # numpy's floats: IEEE division by zero, as numba's
        py = _run(ns["probe"], np.float64(x), np.float64(y), n)
        got = _run(nat, x, y, n)
    assert got[0] == py[0]
    same = [i for i in range(20) if i not in (1, 2)]
    np.testing.assert_array_equal(got[1][same], py[1][same])
    xf = np.float64(x)
    with np.errstate(all="ignore"):
        assert got[1][1] == xf * (xf * xf) and got[1][2] == np.float64(1.0) / (xf * xf)
    assert got[1][4] == 0.0 and math.copysign(1.0, got[1][4]) == -1.0  # -x is -0.0 - x
    np.testing.assert_array_equal(got[2], py[2])
    np.testing.assert_array_equal(got[3], py[3])


def test_what_the_subset_lacks_is_named_with_its_line() -> None:
    src = "def f(a):\n    return [a]\n"
    with pytest.raises(native.NativeError, match="line 2: List"):
        native.load(src, "list", None, ("f",))["f"](1.0)
    src = "import numpy as np\n\ndef f(n, out):\n    for i in range(n):\n        w = np.zeros(3)\n" \
          "        out[i] = w[0]\n"
    with pytest.raises(native.NativeError, match="line 5: new arrays only at a function's top level"):
        native.load(src, "loop-alloc", None, ("f",))["f"](3, np.zeros(3))
    with pytest.raises(native.NativeError, match="float32"):
        native.load("def f(a):\n    a[0] = 1.0\n", "f32", None, ("f",))["f"](np.zeros(2, np.float32))


def test_arguments_are_checked_at_the_edge() -> None:
    src = "def f(a, b):\n    b[0] = a[1]\n"
    f = native.load(src, "edge", None, ("f",))["f"]
    a = np.arange(6.0)
    f(a[:3], a[3:])  # views of one array that do not overlap
    assert a[3] == 1.0
    with pytest.raises(ValueError, match="a and b overlap and one is written"):
        f(a, a[1:])
    with pytest.raises(ValueError, match="must be C-contiguous"):
        f(a[::2], np.zeros(2))


def test_a_compiled_kernel_loads_from_the_disk_cache_in_another_process(tmp_path) -> None:
    src = "def f(x, out):\n    out[0] = x * 3.0 + 1.0\n"
    k = native.load(src, "disk", tmp_path, ("f",))["f"]
    out = np.zeros(1)
    k(2.0, out)
    assert out[0] == 7.0 and len(list(tmp_path.glob("disk-*.o"))) == 1
    child = (f"import numpy as np\nfrom quadsmc.engine import native\n"
             f"k = native.load({src!r}, 'disk', __import__('pathlib').Path({str(tmp_path)!r}), ('f',))['f']\n"
             "out = np.zeros(1)\nk(5.0, out)\nprint(out[0], k._module is None)\n")
    got = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120)
    assert got.returncode == 0, got.stderr[-1000:]
    assert got.stdout.split() == ["16.0", "True"]  # loaded, not parsed nor compiled again


VMATH_PROBE = """
import math

import numpy as np
from numba import njit

{vmath}

def probe(x, out):
    for i in range(x.shape[0]):
        out[0, i] = vsin(x[i])
        out[1, i] = vcos(x[i])
        out[2, i] = vatan(x[i])
        out[3, i] = vsqrt(abs(x[i]))
        out[4, i] = select(x[i] < 0.0, x[i], -x[i])
"""


def test_the_batch_kernels_draws_and_branch_free_math_are_numbas_to_the_bit() -> None:
    """What the batch kernels inline: noise.py's Philox and Box-Muller (engine/fill.py's
    fillers) and vmath's sin, cos, atan, sqrt and select, compiled by both backends from one
    source: every number the same float."""
    from quadsmc.engine import fill, vmath
    from quadsmc.engine.generate import load_module
    from quadsmc.noise import _U, STREAMS

    source = fill._source()
    nat = native.load(source, "fill-test", None, ("normals_by_column", "uniforms_by_row"))
    nb = load_module(source, "fill", "test" + native._self_digest())
    k0, k1, stream = _U(12345), _U(7), _U(STREAMS["sensor"])
    z_nat, z_nb = np.empty((6, 4099)), np.empty((6, 4099))
    nat["normals_by_column"](z_nat, k0, k1, stream, 17)
    nb.normals_by_column(z_nb, k0, k1, stream, 17)
    assert z_nat.tobytes() == z_nb.tobytes() and abs(z_nat.std() - 1.0) < 0.02
    u_nat, u_nb = np.empty(1001), np.empty(1001)
    nat["uniforms_by_row"](u_nat, k0, k1, stream)
    nb.uniforms_by_row(u_nb, k0, k1, stream)
    assert u_nat.tobytes() == u_nb.tobytes() and 0.0 <= u_nat.min() and u_nat.max() < 1.0

    probe = VMATH_PROBE.format(vmath=vmath.source())
    x = np.concatenate([np.linspace(-40.0, 40.0, 4001), [0.0, -0.0, 1e-300, math.pi / 4, 1e5]])
    got, want = np.empty((5, x.size)), np.empty((5, x.size))
    native.load(probe, "vmath-test", None, ("probe",))["probe"](x, got)
    mod = load_module(probe, "vmathprobe", "test" + native._self_digest())
    import numba

    numba.njit(error_model="numpy")(mod.probe)(x, want)
    assert got.tobytes() == want.tobytes()


LANES_PROBE = """
import math

import numpy as np

from quadsmc.engine.vmath import select

_HALF = 0.5


def _twice(a, b):
    return a + a, b * 2.0


def probe(x, flags, out, bout, n):
    s = 0.0
    for k in range(3):
        s += x[k]
    for l in range(16):
        a = x[l]
        b = x[16 + l]
        c = a * b + s - n * _HALF
        d, e = _twice(c, a)
        out[l] = select(a < b, d, e) + abs(b) ** 2
        out[16 + l] = max(a, b) - min(c, 0.25) + math.floor(b * 3.0)
        out[l + 32] = math.sqrt(abs(a)) / (b - 0.5) + (-a) + (flags[l] + 0.5)
        out[48 + l + 0] = select(math.isfinite(c / (b - b)), 1.0, 2.0) + l
        out[64 + l] = 1.0 * n + select(flags[l] & (a > 0.0), a, -b)
        out[80 + l] = 1.0 * math.floor(b * 3.0)
        bout[l] = (a < b) | flags[l]
        bout[16 + l] = not (0.0 < a < b)
"""


@pytest.mark.parametrize("width", [2, 4, 8])
def test_loops_over_flights_as_vector_code_give_the_scalar_loops_numbers_to_the_bit(
        monkeypatch, width) -> None:
    """A batch kernel's `for l in range(W)` loops emitted as vectors of 2, 4 and 8 lanes (8:
    what an AVX-512 host gets; LLVM splits wider vectors than the host's) against the same
    source with LLVM's loop vectoriser and against numba: loads and stores of a[c + l], flags,
    selects, min, max, abs, floor, sqrt, isfinite, a helper of vector arguments, scalars
    (before the loop, n) mixed in, l as a value."""
    import numba

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(size=32) * 3.0, [0.0, -0.0, math.inf, math.nan]])
    # the specials where the loop reads them: -0.0 and 0.0, NaN, both infinities, 2^63 (in
    # math.floor's int64 and back, as a lane vector without the conversions)
    x[[3, 20, 7, 25, 9, 27, 12]] = [-0.0, math.nan, math.inf, -math.inf, 3.1e18, -0.0, 0.0]
    flags = rng.random(16) < 0.5
    outs = {}
    for vector in (True, False):
        monkeypatch.setattr(native, "lane_width", lambda: width)
        k = native.load(LANES_PROBE, f"lanes-probe-{width}", None, ("probe",), lanes=vector)["probe"]
        out, bout = np.full(96, -1.0), np.zeros(32, dtype=bool)
        k(x, flags, out, bout, 7)
        assert list(k.widths.values()) == [width if vector else 0]
        outs[vector] = (out.tobytes(), bout.tobytes())
    ns: dict = {}
    exec(compile(LANES_PROBE, "lanes_probe", "exec"), ns)  # noqa: S102 - our own source
    jit = numba.njit(error_model="numpy")
    ns["_twice"] = jit(ns["_twice"])
    out, bout = np.full(96, -1.0), np.zeros(32, dtype=bool)
    jit(ns["probe"])(x, flags, out, bout, 7)
    assert outs[True] == outs[False] == (out.tobytes(), bout.tobytes())


@pytest.mark.parametrize("width", [2, 4, 8])
def test_a_loop_over_the_lanes_a_block_flies_writes_those_and_no_others(monkeypatch, width) -> None:
    """`for l in range(min(nl, W))` (a batch kernel's loops over the nl lanes a block flies,
    lanes.lanes_flown): as vectors, the lanes below nl get the numbers of the loop over all W,
    those past it are not written, and an nl past W flies W."""
    src = LANES_PROBE.replace("def probe(x, flags, out, bout, n):", "def probe(x, flags, out, bout, n, nl):")
    src = src.replace("for l in range(16):", "for l in range(min(nl, 16)):")
    assert src.count("nl") == 2
    monkeypatch.setattr(native, "lane_width", lambda: width)
    k = native.load(src, f"lanes-probe-nl-{width}", None, ("probe",), lanes=True)["probe"]
    x = np.random.default_rng(5).normal(size=36)
    flags = np.arange(16) % 3 == 0
    runs = {}
    for nl in (8, 16, 40):
        out, bout = np.full(96, -1.0), np.zeros(32, dtype=bool)
        k(x, flags, out, bout, 7, nl)
        runs[nl] = out.reshape(6, 16), bout.reshape(2, 16)
    assert list(k.widths.values()) == [width]
    (o8, b8), (o16, b16), (o40, b40) = runs[8], runs[16], runs[40]
    assert o8[:, :8].tobytes() == o16[:, :8].tobytes() and b8[:, :8].tobytes() == b16[:, :8].tobytes()
    assert (o8[:, 8:] == -1.0).all() and not b8[:, 8:].any() and (o16[:, 8:] != -1.0).any()
    assert o40.tobytes() == o16.tobytes() and b40.tobytes() == b16.tobytes()


def test_a_loop_over_flights_it_cannot_write_as_vectors_is_left_to_llvm() -> None:
    """A branch on a flight's value, or an index other than c + l: compiled as before (the
    scalar loop, LLVM's vectoriser), the same numbers."""
    src = LANES_PROBE.replace("        bout[l] = (a < b) | flags[l]",
                              "        bout[l] = (a < b) | flags[l]\n"
                              "        out[(l * 2) % 16] = out[(l * 2) % 16]")
    k = native.load(src, "lanes-probe-fallback", None, ("probe",), lanes=True)["probe"]
    out, bout = np.zeros(96), np.zeros(32, dtype=bool)
    k(np.linspace(-1.0, 1.0, 36), np.zeros(16, dtype=bool), out, bout, 3)
    assert list(k.widths.values()) == [0]


def test_the_suites_batch_kernels_are_vector_code_not_the_fallback() -> None:
    """The batch kernel of the default flight compiles its loops over flights as vectors of
    the host's width: a construct generate.py starts to write that the vector path refuses
    would otherwise fall back to LLVM's vectoriser unseen (the same numbers, compiled slower)."""
    from quadsmc.engine import batch, lanes
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import compile_generated, generate
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    for args in (["paper", "simulation.duration=0.5", "metrics.settle_time=0.1"],
                 ["robust_rigid", "simulation.duration=0.5", "metrics.settle_time=0.1",
                  "sensors.sample_every=2", "sensors.delay=4"]):
        sc = load_scenario(args[0], args[1:])
        gen = generate(build(sc, engine_kernels(), draw_in_kernel=True), False, lanes=lanes.LANES)
        kernel, _ = compile_generated(gen, "native")
        kernel.compile(batch._LANES_ARGS)
        assert list(kernel.widths.values()) == [native.lane_width()], args
