"""Late measurements (sensors.delay): fused at their time of validity, checked against the
undelayed filter run by hand on the same inputs and the same noise."""

from __future__ import annotations

import numpy as np
import pytest

import quadsmc
from quadsmc.mixer import mix, unmix
from quadsmc.scenario import ScenarioError
from quadsmc.sim import build, simulate


def _late(delay: int, extra: tuple[str, ...] = ()) -> quadsmc.Scenario:
    return quadsmc.load_scenario("robust_rigid", [
        "simulation.duration=0.12", "metrics.settle_time=0.02", f"sensors.delay={delay}", *extra])


def _replay_inputs(r, flight, every):
    """What the estimator predicted with at each of its steps, rebuilt from the records."""
    Xh, Uc, p = r.arrays["X_hat"], r.arrays["U_cmd"], flight.p
    return [unmix(mix(Uc[n], Xh[n], p)[0], Xh[n], p) for n in range(0, Xh.shape[0], every)]


@pytest.mark.parametrize("extra", [(), ("simulation.control_every=2", "sensors.sample_every=6")])
def test_the_late_filter_is_the_undelayed_one_delayed_and_propagated(extra):
    """Replay the flight's own inputs through the EKF's pure functions with every sample fused
    on time (the undelayed filter); delayed by D control steps and propagated over the inputs
    since, it must give the loop's estimates exactly."""
    sc = _late(8 if extra else 5, extra)
    ce, se = sc.simulation.control_every, sc.sensors.sample_every
    lag = sc.sensors.delay // ce
    r = simulate(sc)
    assert not r.metrics["failed"]
    flight = build(sc)  # the same draws: the same noise, the same first estimate
    e = flight.estimator
    X, Xh = r.arrays["X"], r.arrays["X_hat"]
    steps = range(0, X.shape[0], ce)
    U = _replay_inputs(r, flight, ce)
    on_time = []  # the undelayed filter's state after each control step's fusion
    es = e.init(e.cfg)
    for c, n in enumerate(steps):
        if c > 0:
            es = e.predict(e.cfg, es, U[c - 1])
        if n % se == 0:
            y = X[n, flight.inputs.sensor_idx] + flight.inputs.sensor_noise[n // se]
            if n + lag * ce < X.shape[0]:  # arrived before the flight ended
                np.testing.assert_array_equal(r.arrays["y"][n], y)
            es = e.update(e.cfg, es, y)[0]
        on_time.append(es)
    fused = 0
    for c, n in enumerate(steps):
        i = max(c - lag, 0)
        now = on_time[i] if c >= lag else e.init(e.cfg)
        for m in range(i if c >= lag else 0, c):
            now = e.predict(e.cfg, now, U[m])
        np.testing.assert_array_equal(Xh[n], e.output(e.cfg, now, X[n])[0])
        fused += c >= lag
    assert fused > 0 and lag > 0
    # the samples not yet arrived when the flight ended were never fused
    last = X.shape[0] - 1 - (lag * ce)
    assert np.isnan(r.arrays["y"][last + 1:]).all() and not np.isnan(r.arrays["y"][last - last % se]).any()


def test_no_delay_is_the_loop_it_was():
    a, b = simulate(_late(0)), simulate(_late(0, ("sensors.compensate_delay=false",)))
    for k in ("X", "X_hat", "y", "P_diag"):
        np.testing.assert_array_equal(a.arrays[k], b.arrays[k])


def test_the_naive_filter_fuses_a_late_sample_as_if_it_were_current():
    r = simulate(_late(5, ("sensors.compensate_delay=false",)))
    flight = build(r.scenario)
    X, n = r.arrays["X"], 40
    # the sample recorded on row n measured X[n] and reached the filter 5 steps later
    np.testing.assert_array_equal(r.arrays["y"][n], X[n, flight.inputs.sensor_idx]
                                  + flight.inputs.sensor_noise[n])
    assert r.metrics["nees_mean"] > simulate(_late(5)).metrics["nees_mean"]


@pytest.mark.parametrize("compensate", ["true", "false"])
def test_the_engine_flies_late_measurements_on_both_tiers_as_the_python_path(compensate):
    """The generated tier's rings and re-propagation (engine/generate.py) and the generic
    loop's (loop.py) against the Python path: the delayed filter on both, the naive one on
    the generic loop (tests/test_generated.py flies it on the generated tier too)."""
    from quadsmc.engine import simulate_fast

    sc = _late(4, ("simulation.control_every=2", "sensors.sample_every=2",
                   f"sensors.compensate_delay={compensate}"))
    slow = simulate(sc)
    for tier in ("generated", "generic") if compensate == "true" else ("generic",):
        fast = simulate_fast(sc, tier=tier)
        assert fast.engine == tier
        for k in ("X", "X_hat", "P_diag", "y", "nis"):
            np.testing.assert_allclose(fast.arrays[k], slow.arrays[k], rtol=1e-12, atol=1e-12,
                                       err_msg=f"{tier} {k}")
        assert fast.metrics["measurements_rejected"] == slow.metrics["measurements_rejected"]
    assert np.isnan(slow.arrays["y"][-4:]).all()  # the samples still on their way at the end


@pytest.mark.parametrize(("setting", "field"), [
    ("sensors.delay=3", "sensors.delay"), ("sensors.delay=-1", "sensors.delay"),
    ("sensors.delay=20000", "sensors.delay")])
def test_a_delay_the_loop_cannot_fly_is_refused(setting, field):
    with pytest.raises(ScenarioError, match=field):
        quadsmc.load_scenario("robust_rigid", ["simulation.control_every=2", "sensors.sample_every=2",
                                               setting])


@pytest.mark.parametrize(("delay", "position_delay", "extra"), [
    (0, 6, ()), (6, 2, ("sensors.sample_every=3",)),
    (2, 8, ("simulation.control_every=2", "sensors.sample_every=6"))])
def test_entries_of_different_delays_give_the_filter_on_what_has_arrived(delay, position_delay, extra):
    """sensors.position_delay: at every step the loop's estimate must be, to the bit, the
    filter run again from the start on exactly the entries that had arrived by then, each
    fused at its time of validity (the rest missing)."""
    sc = _late(delay, (f"sensors.position_delay={position_delay}", *extra))
    ce, se = sc.simulation.control_every, sc.sensors.sample_every
    r = simulate(sc)
    assert not r.metrics["failed"]
    flight = build(sc)
    e, inp = flight.estimator, flight.inputs
    d = inp.sensor_delay
    assert sorted(set(d.tolist())) == sorted({delay // ce, position_delay // ce})
    X, Xh = r.arrays["X"], r.arrays["X_hat"]
    U = _replay_inputs(r, flight, ce)
    horizon = int(d.max())
    partial = 0
    for c, n in enumerate(range(0, X.shape[0], ce)):
        es = e.init(e.cfg)
        for m in range(c + 1):
            if m > 0:
                es = e.predict(e.cfg, es, U[m - 1])
            if (m * ce) % se == 0:
                y = X[m * ce, inp.sensor_idx] + inp.sensor_noise[m * ce // se]
                y = np.where(d <= c - m, y, np.nan)  # what has arrived by step c
                if c - m >= horizon or not np.isnan(y).all():
                    es = e.update(e.cfg, es, y)[0]
                    partial += c - m < horizon
        np.testing.assert_array_equal(Xh[n], e.output(e.cfg, es, X[n])[0], err_msg=f"step {c}")
    assert partial > 0


def test_the_attitude_on_time_beats_the_whole_sample_late():
    """Position 40 ms late, attitude on time: the attitude estimate is better than with the
    whole sample 40 ms late, and the position no worse than it (on the generic compiled loop,
    the Python path's to 1e-12 by the test below: the Python path re-propagating 40 steps
    takes minutes here)."""
    from quadsmc.engine import simulate_fast

    def run(*s):
        r = simulate_fast(quadsmc.load_scenario("robust_rigid", [
            "simulation.duration=1.5", "metrics.settle_time=0.2", *s]), tier="generic")
        err = r.arrays["X_hat"] - r.arrays["X"]
        return np.sqrt((err[200:, [8, 10]] ** 2).mean()), np.sqrt((err[200:, [0, 2, 4]] ** 2).mean())

    att_mixed, pos_mixed = run("sensors.delay=0", "sensors.position_delay=40")
    att_late, pos_late = run("sensors.delay=40")
    assert att_mixed < 0.8 * att_late
    assert pos_mixed <= 1.05 * pos_late


def test_entries_of_different_delays_fly_the_generic_tier_as_the_python_path():
    from quadsmc.engine import simulate_fast

    sc = _late(0, ("sensors.position_delay=4", "sensors.sample_every=2"))
    slow = simulate(sc)
    fast = simulate_fast(sc)
    assert fast.engine.startswith("generic") and "position_delay" in fast.engine  # told why
    for k in ("X", "X_hat", "P_diag", "y", "nis"):
        np.testing.assert_allclose(fast.arrays[k], slow.arrays[k], rtol=1e-12, atol=1e-12, err_msg=k)


@pytest.mark.parametrize(("settings", "field"), [
    (("simulation.control_every=2", "sensors.sample_every=2", "sensors.position_delay=3"),
     "sensors.position_delay"),
    (("sensors.position_delay=-1",), "sensors.position_delay"),
    (("sensors.delay=2", "sensors.position_delay=4", "sensors.compensate_delay=false"),
     "sensors.position_delay")])
def test_a_position_delay_the_loop_cannot_fly_is_refused(settings, field):
    with pytest.raises(ScenarioError, match=field):
        quadsmc.load_scenario("robust_rigid", list(settings))
