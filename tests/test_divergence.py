"""The stability monitor: when a flight started to diverge, from its sliding surfaces or its
NEES, checked on synthetic records with a known onset and on the flagship scenario, whose
yaw-blind EKF diverges seconds before the flight leaves the envelope."""

import numpy as np
import pytest

import quadsmc
from quadsmc.metrics import divergence


def _records(seconds=30.0, dt=1e-3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds / dt)) * dt
    S = 0.02 * rng.standard_normal((t.size, 6))
    nees = rng.chisquare(12, t.size)
    return t, S, nees


def test_growth_that_never_recovers_is_dated_and_a_passing_gust_is_not():
    t, S, nees = _records()
    assert divergence(t, S, nees, 2.0) == {"diverging_from_s": None, "divergence_indicator": None}
    bump = S.copy()
    bump[(t > 8) & (t < 10), 2] *= 20  # a gust: large, then gone
    assert divergence(t, bump, nees, 2.0)["diverging_from_s"] is None
    grow = S.copy()
    grow[:, 4] *= np.exp(np.clip(t - 12.0, 0.0, None) * 0.5)  # x3 by 14.2 s, and on
    d = divergence(t, grow, nees, 2.0)
    assert d["divergence_indicator"] == "sliding surfaces" and 13.0 <= d["diverging_from_s"] <= 15.0
    inconsistent = nees.copy()
    inconsistent[t >= 7.0] *= 10  # an EKF whose errors outgrow its covariance
    d = divergence(t, S, inconsistent, 2.0)
    assert d == {"diverging_from_s": 7.0, "divergence_indicator": "NEES"}
    d = divergence(t, grow, inconsistent, 2.0)  # the earlier indicator is named
    assert d["divergence_indicator"] == "NEES"
    nan_nees = np.full_like(nees, np.nan)  # no covariance (the oracle): the surfaces only
    assert divergence(t, grow, nan_nees, 2.0)["divergence_indicator"] == "sliding surfaces"
    assert divergence(t[:3000], S[:3000], nees[:3000], 2.0)["diverging_from_s"] is None  # too short


@pytest.mark.slow
def test_the_yaw_blind_ekf_is_seen_diverging_before_the_flight_fails():
    from quadsmc.engine import simulate_fast

    long = simulate_fast(quadsmc.load_scenario("robust_rigid", [
        "simulation.duration=40", "estimator.process_model='paper'"])).metrics
    assert long["failed"] and long["failure_time_s"] > 20.0
    assert long["divergence_indicator"] is not None
    assert 10.0 <= long["diverging_from_s"] < long["failure_time_s"] - 3.0
    fitted = simulate_fast(quadsmc.load_scenario("robust_rigid", ["simulation.duration=40"])).metrics
    assert not fitted["failed"] and fitted["diverging_from_s"] is None
