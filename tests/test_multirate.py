"""Multirate loops: the position loop, the attitude loop and the estimator each at their own
rate (simulation.position_loop_every, control_every, estimator_every), zero-order hold between.

Checked against hand reconstructions from the pure functions: the SMC's position law
evaluated only at position steps and held, the EKF stepped only at estimator steps on the mean
input of its period; and, for every controller, the position part frozen between position steps
while the attitude part stays live.
"""

from __future__ import annotations

import numpy as np
import pytest

import quadsmc
from quadsmc.control.cascade import attitude_reference
from quadsmc.control.command_filter import command_filter_init
from quadsmc.control.smc import attitude_law, position_law
from quadsmc.mixer import mix, unmix
from quadsmc.scenario import ScenarioError
from quadsmc.sim import build, build_controller, simulate

SHORT = ["simulation.duration=0.3", "metrics.settle_time=0.05"]


@pytest.mark.parametrize("every", [1, 10])
def test_the_smc_position_law_runs_only_at_position_steps_and_is_held_between(every):
    """Rebuild the SMC's commands from the flight's own estimates: position law (eq. 23, 32,
    33) at every `every`-th control step only, its u, theta_d, phi_d held, the command filter
    and the attitude law at every step. The loop's U_cmd must be exactly that; with every = 1
    it is the single-rate chain of Fig. 2, without any latch."""
    sc = quadsmc.load_scenario("paper", [*SHORT, f"simulation.position_loop_every={every}"])
    r = simulate(sc)
    assert not r.metrics["failed"]
    flight = build(sc)
    c, ref = flight.controller.cfg, flight.reference
    Xh, Uc = r.arrays["X_hat"], r.arrays["U_cmd"]
    zero = np.zeros(6)
    e = flight.estimator
    first = e.output(e.cfg, e.init(e.cfg), flight.inputs.X0)[0]  # before the first fusion
    z = command_filter_init(first[8], first[10])
    for n in range(Xh.shape[0]):
        R = ref.step(ref.cfg, n * sc.simulation.dt)
        if n % every == 0:
            u, th, ph = position_law(Xh[n], R, c.k, c.q, c.lam, c.kind, c.width, c.limits, c.p,
                                     zero)[:3]
        att, z = attitude_reference(z, R, th, ph, c.wn, c.zeta, c.Ad, c.Bd)
        tau = attitude_law(Xh[n], att, c.k, c.q, c.lam, c.kind, c.width, zero)[0]
        np.testing.assert_array_equal(Uc[n], [u, *tau])
    # the thrust changes only where a position step begins
    changed = np.flatnonzero(np.diff(Uc[:, 0]) != 0.0) + 1
    assert changed.size > 20 and np.all(changed % every == 0)


CONTROLLERS = ["smc", "pid", "sta", "fl", "backstepping", "se3", "lqr"]


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_between_position_steps_the_position_part_is_frozen_and_the_attitude_part_live(kind):
    """Called at a held step, a controller must ignore the estimated position and velocity
    (its position loop's output is held) but not the attitude; at the next position step,
    `every` calls later, it must see the position again."""
    every = 4
    section = "" if kind == "smc" else f"controller={{kind='{kind}'}}"
    sc = quadsmc.load_scenario("paper", [s for s in (section, f"simulation.position_loop_every={every}")
                                         if s])
    ctrl = build_controller(sc)
    step = ctrl.step
    rng = np.random.default_rng(4)
    X = rng.normal(0.0, 0.1, 12)
    R = np.zeros((4, 5))
    R[0, 0], R[2, 0] = 0.3, 0.2
    d = np.zeros(6)
    moved = X.copy()
    moved[0:6] += rng.normal(0.0, 0.5, 6)  # position and velocity only
    tilted = X.copy()
    tilted[6:12] += rng.normal(0.0, 0.05, 6)
    z = ctrl.init(ctrl.cfg, X)
    U_due = step(ctrl.cfg, z, 0.0, X, R, d)[0]
    assert not np.array_equal(step(ctrl.cfg, z, 0.0, moved, R, d)[0], U_due)  # a position step
    z = step(ctrl.cfg, z, 0.0, X, R, d)[3]
    for _ in range(1, every):
        U_held = step(ctrl.cfg, z, 0.0, X, R, d)[0]
        np.testing.assert_array_equal(step(ctrl.cfg, z, 0.0, moved, R, d)[0], U_held)
        assert not np.array_equal(step(ctrl.cfg, z, 0.0, tilted, R, d)[0], U_held)
        z = step(ctrl.cfg, z, 0.0, X, R, d)[3]
    assert not np.array_equal(step(ctrl.cfg, z, 0.0, moved, R, d)[0],
                              step(ctrl.cfg, z, 0.0, X, R, d)[0])  # the latch opened again


@pytest.mark.parametrize(("ce", "ee", "se", "delay"), [(1, 4, 8, 0), (4, 2, 4, 0), (1, 2, 6, 4),
                                                      (2, 6, 6, 0)])
def test_the_estimator_steps_at_its_own_rate_on_the_mean_input_of_its_period(ce, ee, se, delay):
    """Rebuild the EKF by hand from the flight's inputs: it predicts only at estimator steps,
    with the mean of the inputs the loop gave over the period, fuses the samples (late ones at
    their time of validity, propagated to now), and the controller sees its latest output."""
    sc = quadsmc.load_scenario("robust_rigid", [
        *SHORT, f"simulation.control_every={ce}", f"simulation.estimator_every={ee}",
        f"sensors.sample_every={se}", f"sensors.delay={delay}"])
    r = simulate(sc)
    assert not r.metrics["failed"]
    flight = build(sc)
    e, p = flight.estimator, flight.p
    X, Xh, Uc = r.arrays["X"], r.arrays["X_hat"], r.arrays["U_cmd"]
    N = X.shape[0]
    held = np.empty((N, 4))  # the input the vehicle believes it applied over [n, n + 1)
    for n in range(N):
        if n % ce == 0:
            u = unmix(mix(Uc[n], Xh[n], p)[0], Xh[n], p)
        held[n] = u
    lag = delay // ee
    steps = range(0, N, ee)
    U = [held[n:n + ee].mean(axis=0) for n in steps]  # over estimator period c
    on_time = []
    es = e.init(e.cfg)
    for c, n in enumerate(steps):
        if c > 0:
            es = e.predict(e.cfg, es, U[c - 1])
        if n % se == 0:
            es = e.update(e.cfg, es, X[n, flight.inputs.sensor_idx]
                          + flight.inputs.sensor_noise[n // se])[0]
        on_time.append(es)
    for c, n in enumerate(steps):
        now = on_time[c - lag] if c >= lag else e.init(e.cfg)
        for m in range(c - lag if c >= lag else 0, c):
            now = e.predict(e.cfg, now, U[m])
        expected = e.output(e.cfg, now, X[n])[0]
        for k in range(n, min(n + ee, N)):  # held until the next estimator step
            np.testing.assert_allclose(Xh[k], expected, rtol=1e-11, atol=1e-12)
    assert np.isfinite(r.arrays["nees"][::ee]).all() and np.isnan(r.arrays["nees"][1::ee]).all()


def test_the_engine_flies_multirate_loops_as_the_python_path():
    from quadsmc.engine import simulate_fast

    sc = quadsmc.load_scenario("robust_rigid", [
        *SHORT, "simulation.control_every=2", "simulation.position_loop_every=10",
        "simulation.estimator_every=4", "sensors.sample_every=20", "sensors.delay=8"])
    fast, slow = simulate_fast(sc), simulate(sc)
    for k in ("X", "X_hat", "U_cmd", "P_diag", "nees"):
        np.testing.assert_allclose(fast.arrays[k], slow.arrays[k], rtol=1e-12, atol=1e-12)


@pytest.mark.slow  # a generated kernel's cold compile
def test_the_generated_tier_flies_a_slower_position_loop():
    from quadsmc.engine import simulate_fast

    sc = quadsmc.load_scenario("paper", [*SHORT, "simulation.position_loop_every=10"])
    gen, ref = simulate_fast(sc, tier="generated"), simulate_fast(sc, tier="generic")
    assert gen.engine == "generated"
    for k in ("X", "X_hat", "U_cmd"):
        np.testing.assert_allclose(gen.arrays[k], ref.arrays[k], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("settings", "field"), [
    (["simulation.control_every=2", "simulation.position_loop_every=5"],
     "simulation.position_loop_every"),
    (["simulation.estimator_every=4", "sensors.sample_every=6"], "sensors.sample_every"),
    (["simulation.estimator_every=4", "sensors.sample_every=4", "sensors.delay=2"], "sensors.delay"),
    (["simulation.estimator_every=0"], "simulation.estimator_every"),
    (["simulation.position_loop_every=1.5"], "simulation.position_loop_every"),
    (["simulation.estimator_every='4'"], "simulation.estimator_every"),
])
def test_rates_the_loop_cannot_fly_are_refused(settings, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        quadsmc.load_scenario("paper", settings)


@pytest.mark.slow  # a generated kernel's cold compile each (a minute), so the two code paths
@pytest.mark.parametrize("rates", [  # of the estimator's input only: held, and the period's mean
    ["simulation.control_every=4", "simulation.estimator_every=2", "sensors.sample_every=4"],
    ["simulation.control_every=2", "simulation.position_loop_every=10",  # + a slower position loop
     "simulation.estimator_every=4", "sensors.sample_every=20"]])
def test_the_generated_tier_flies_an_estimator_at_its_own_rate(rates):
    from quadsmc.engine import simulate_fast

    sc = quadsmc.load_scenario("robust_rigid", [*SHORT, *rates])
    gen, ref = simulate_fast(sc, tier="generated"), simulate_fast(sc, tier="generic")
    assert gen.engine == "generated"
    for k in ("X", "X_hat", "U_cmd", "P_diag", "nees", "y"):
        np.testing.assert_allclose(gen.arrays[k], ref.arrays[k], rtol=1e-12, atol=1e-12)
