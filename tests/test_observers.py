"""The baseline observers: the UKF against FilterPy's on the same problem, the Luenberger
observer's error dynamics against its closed form, and both in flight."""

import math

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from quadsmc.components import BuildContext, build_component
from quadsmc.engine import simulate_fast
from quadsmc.estimation.luenberger import observer_gains
from quadsmc.estimation.quadrotor import ekf_process
from quadsmc.scenario import load_scenario


def _ukf(alpha=1.0, beta=2.0, kappa=0.0, extra=()):
    sc = load_scenario("paper", ["estimator.kind='ukf'", f"estimator.alpha={alpha}",
                                 f"estimator.beta={beta}", f"estimator.kappa={kappa}", *extra])
    p = sc.vehicle.vector()
    idx = sc.sensors.indices
    ctx = BuildContext(p, 1e-3, 1e-3, 1e-3, idx, np.zeros(12), sc)
    return build_component("estimator", sc.estimator, ctx), p, idx


@pytest.mark.parametrize("alpha,kappa", [(1.0, 0.0), (0.8, 1.0)])
def test_ukf_matches_filterpy(alpha, kappa):
    e, p, idx = _ukf(alpha, 2.0, kappa)
    cfg = e.cfg
    rng = np.random.default_rng(3)
    U = np.array([p[0] * p[2] * 1.02, 0.1, -0.2, 0.3])
    pts = MerweScaledSigmaPoints(12, alpha=alpha, beta=2.0, kappa=kappa)
    fp = UnscentedKalmanFilter(12, idx.size, cfg.dt, lambda x: x[idx],
                               lambda x, dt: ekf_process(x, U, p, dt, 0), pts)
    fp.x, fp.P, fp.Q, fp.R = cfg.x0.copy(), cfg.P0.copy(), cfg.Q.copy(), cfg.R.copy()
    s = e.init(cfg)
    for _ in range(200):
        y = rng.normal(0.0, 0.01, idx.size) + 0.001
        fp.predict()
        fp.update(y)
        s = e.predict(cfg, s, U)
        s, nu, nis, ok, present = e.update(cfg, s, y)
        assert ok and present == idx.size
        np.testing.assert_allclose(s[0], fp.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(s[1], fp.P, rtol=0, atol=1e-9)
        np.testing.assert_allclose(nu, fp.y, atol=1e-9)


def test_ukf_missing_entries_fuse_what_is_there():
    e, p, idx = _ukf()
    s = e.init(e.cfg)
    y = np.full(idx.size, math.nan)
    s2, nu, nis, ok, present = e.update(e.cfg, s, y)
    assert present == 0 and not ok and np.isnan(nu).all() and math.isnan(nis)
    # nothing fused: the prior, to the bit (a new state: the value form wraps update_into)
    assert np.array_equal(s2[0], s[0]) and np.array_equal(s2[1], s[1])
    y[0] = 0.5  # x alone: only x and the states correlated with it move
    s3, nu, nis, ok, present = e.update(e.cfg, s, y)
    assert present == 1 and ok and s3[0][0] > 0 and np.isnan(nu[1:]).all()


def test_luenberger_gains_place_both_error_eigenvalues():
    for omega, h in ((20.0, 1e-3), (40.0, 1e-2), (5.0, 0.05)):
        l1, l2 = observer_gains(omega, h)
        A = np.array([[1.0, h], [0.0, 1.0]])
        M = (np.eye(2) - np.array([[l1], [l2]]) @ np.array([[1.0, 0.0]])) @ A
        ev = np.linalg.eigvals(M)
        np.testing.assert_allclose(ev, [math.exp(-omega * h)] * 2, atol=1e-6)


@pytest.mark.parametrize("kind", ["ukf", "luenberger"])
@pytest.mark.slow
def test_observer_flies_the_paper_scenario(kind):
    sc = load_scenario("paper", [f"estimator.kind='{kind}'"])
    m = simulate_fast(sc).metrics
    fd = simulate_fast(load_scenario("paper", ["estimator.kind='finite_difference'"])).metrics
    assert not m["failed"] and m["position_rmse_m"] < 0.02
    assert m["velocity_estimate_rmse_mps"] < 0.2 * fd["velocity_estimate_rmse_mps"]
    if kind == "ukf":  # a consistent filter: NEES near its 12 degrees of freedom, as the EKF's
        assert 3.0 < m["nees_mean"] < 20.0
