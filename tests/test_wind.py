"""Wind: Dryden turbulence has the variance and spectrum it is asked for; gusts and mean."""

import math

import numpy as np
import pytest
from scipy.signal import welch

from quadsmc.noise import Draws
from quadsmc.wind import Dryden, Wind, WindGust, discretize, dryden_series, dryden_state_space, wind_series


@pytest.fixture(scope="module")
def fast_filter():
    from quadsmc.engine.jit import compiled

    return compiled().filter_series


def analytic_psd_hz(f, sigma, L, V, kind):
    """One-sided MIL-F-8785C spectrum per Hz: S(f) = 2 pi |H(j 2 pi f)|^2."""
    w = 2 * np.pi * f
    T = L / V
    if kind == "u":
        H2 = sigma**2 * 2 * L / (math.pi * V) / (1 + (T * w) ** 2)
    else:
        H2 = sigma**2 * L / (math.pi * V) * (1 + 3 * (T * w) ** 2) / (1 + (T * w) ** 2) ** 2
    return 2 * np.pi * H2


def test_van_loan_matches_the_integral():
    A, B, C = dryden_state_space(1.0, 10.0, 5.0, "v")
    h = 0.05
    Ad, Qd = discretize(A, B, math.pi, h)
    from scipy.linalg import expm

    ts = np.linspace(0, h, 2001)
    vals = [expm(A * t) @ (math.pi * B @ B.T) @ expm(A * t).T for t in ts]
    np.testing.assert_allclose(Qd, np.trapezoid(vals, ts, axis=0), rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(Ad, expm(A * h), atol=1e-14)


@pytest.mark.parametrize("h", [0.001, 0.02])
@pytest.mark.slow
def test_dryden_variance_and_spectrum_match_the_model(fast_filter, h):
    spec = Dryden(enabled=True, sigma=(1.5, 1.0, 0.5), length=(5.0, 5.0, 2.5))
    V = 5.0
    n = int(round(2000.0 / h))
    series = np.vstack([dryden_series(spec, V, h, n, Draws(11 + i), fast_filter) for i in range(4)])
    for axis, kind in enumerate("uvw"):
        x = series[:, axis]
        # variance within 10%: 8000 s of data over correlation times of at most 1 s leave the
        # estimate a relative std of about 2%; RotorPy's 1%-of-the-variance output fails by far
        assert np.var(x) == pytest.approx(spec.sigma[axis] ** 2, rel=0.10)
        nperseg = 2 ** int(round(math.log2(80.0 / h)))  # segments of about 80 s
        f, S = welch(x, fs=1.0 / h, nperseg=nperseg)
        ratio = S / np.maximum(analytic_psd_hz(f, spec.sigma[axis], spec.length[axis], V, kind), 1e-300)
        # averaged over octave bands from 0.05 to 3.2 Hz, the estimate is within 15% of the model
        edges = 0.05 * 2.0 ** np.arange(7)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (f >= lo) & (f < hi)
            assert np.mean(ratio[sel]) == pytest.approx(1.0, abs=0.15), (kind, lo)


def test_python_and_compiled_filters_agree(fast_filter):
    spec = Dryden(enabled=True)
    a = dryden_series(spec, 3.0, 0.01, 3000, Draws(2))
    b = dryden_series(spec, 3.0, 0.01, 3000, Draws(2), fast_filter)
    np.testing.assert_array_equal(a, b)


def test_mean_and_gust():
    spec = Wind(mean=(3.0, 0.0, 0.0), gusts=[WindGust(start=1.0, duration=2.0, amplitude=(0.0, 2.0, 0.0))])
    w = wind_series(spec, 500, 0.01, Draws(0))
    np.testing.assert_allclose(w[:, 0], 3.0)
    assert w[100, 1] == 0.0 and w[200, 1] == pytest.approx(2.0) and w[150, 1] == pytest.approx(1.0)
    assert not Wind().active and spec.active
