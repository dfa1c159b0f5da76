"""The sliding-mode laws: Sdot = -k sw(S) - q S on the nominal model, derived here from eq. 25."""

import math

import numpy as np
import pytest
from conftest import random_state

from quadsmc.control import (
    SMC,
    SW_SAT,
    SW_SIGN,
    SW_TANH,
    attitude_law,
    command_filter_init,
    command_filter_matrices,
    command_filter_output,
    command_filter_step,
    position_law,
    smc_config,
    switch,
)
from quadsmc.control.cascade import LATCH
from quadsmc.control.smc import controller_step
from quadsmc.model import f
from quadsmc.params import P_G, P_M

LIMITS = np.array([1.4, 0.01, 0.01, 1e9, 0.0])  # wide: test the laws, not the bounds
ZERO = np.zeros(6)


def gains(rng):
    return rng.uniform(0.1, 3, 6), rng.uniform(0.1, 5, 6), rng.uniform(0.5, 5, 6)


def sw_ref(S, kind, width):
    if kind == SW_SIGN:
        return float(np.sign(S))
    if kind == SW_SAT:
        return float(np.clip(S / width, -1, 1))
    return math.tanh(S / width)


@pytest.mark.parametrize("kind", [SW_SIGN, SW_SAT, SW_TANH])
def test_switching_functions(kind):
    for S in [-3.0, -0.01, 0.0, 0.004, 2.0]:
        assert switch(S, kind, 0.05) == pytest.approx(sw_ref(S, kind, 0.05), abs=1e-15)


@pytest.mark.parametrize("kind", [SW_SIGN, SW_SAT, SW_TANH])
def test_position_law_gives_the_reaching_law(p, rng, kind):
    width = 0.3
    checked = 0
    for _ in range(60):
        k, q, lam = gains(rng)
        X = random_state(rng, tilt=0.3) * np.r_[[1] * 6, [1] * 6]
        X[1:6:2] *= 0.5  # moderate speeds keep a_z + g > 0
        ref = rng.normal(scale=0.5, size=(4, 5))
        u, th_d, ph_d, S, a, limited = position_law(X, ref, k, q, lam, kind, width, LIMITS, p, ZERO)
        if limited:  # a bound is active: the inversion is deliberately not exact there
            continue
        checked += 1
        # put the vehicle on the commanded attitude; the inversion must then be exact.
        # phi_d does not depend on the attitude, theta_d depends on the actual roll (eq. 32).
        X[10] = ph_d
        _, th_d, *_ = position_law(X, ref, k, q, lam, kind, width, LIMITS, p, ZERO)
        X[8] = th_d
        u, th_d2, ph_d2, S, a, _ = position_law(X, ref, k, q, lam, kind, width, LIMITS, p, ZERO)
        assert th_d2 == th_d and ph_d2 == ph_d
        Xd = f(X, np.array([u, 0, 0, 0]), p, ZERO)
        for ch in range(3):
            x, xd, xdd = X[2 * ch], X[2 * ch + 1], Xd[2 * ch + 1]
            r, rd, rdd = ref[ch, 0], ref[ch, 1], ref[ch, 2]
            S_here = (xd - rd) + lam[ch] * (x - r)                   # eq. 25
            Sdot = (xdd - rdd) + lam[ch] * (xd - rd)                  # its time derivative
            assert S[ch] == pytest.approx(S_here, abs=1e-12)
            target = -k[ch] * sw_ref(S_here, kind, width) - q[ch] * S_here
            assert Sdot == pytest.approx(target, abs=1e-9)
            if S_here != 0.0:
                assert S_here * Sdot < 0.0
    assert checked >= 40


def test_desired_angles_invert_eq14(p):
    # Hand-picked accelerations: the model must produce them at (u, theta_d, phi_d).
    m, g = p[P_M], p[P_G]
    a = np.array([1.2, -0.7, 0.4])
    X = np.zeros(12)
    ref = np.zeros((4, 5))
    ref[0:3, 2] = a  # on the reference with zero error: a equals the reference acceleration
    k = np.zeros(6)
    u, th, ph, S, acmd, _ = position_law(X, ref, k, k, np.ones(6), SW_SAT, 1.0, LIMITS, p, ZERO)
    np.testing.assert_allclose(acmd, a, atol=1e-15)
    assert ph == pytest.approx(math.atan(a[1] / (a[2] + g)))
    assert th == pytest.approx(math.atan(-a[0] / (a[2] + g)))  # cos(phi) = 1 at phi = 0
    X[10] = ph
    _, th, *_ = position_law(X, ref, k, k, np.ones(6), SW_SAT, 1.0, LIMITS, p, ZERO)
    assert th == pytest.approx(math.atan(-a[0] / (a[2] + g) * math.cos(ph)))
    X[8] = th
    u, *_ = position_law(X, ref, k, k, np.ones(6), SW_SAT, 1.0, LIMITS, p, ZERO)
    Xd = f(X, np.array([u, 0, 0, 0]), p, ZERO)
    np.testing.assert_allclose(Xd[[1, 3, 5]], a, atol=1e-12)
    # eq. 32 with the actual roll, as corrected: -u sin(theta) / m = a_x exactly
    assert -u * math.sin(th) / m == pytest.approx(a[0], abs=1e-12)


@pytest.mark.parametrize("kind", [SW_SIGN, SW_SAT, SW_TANH])
def test_attitude_law_gives_the_reaching_law(p, rng, kind):
    for _ in range(50):
        k, q, lam = gains(rng)
        X = random_state(rng)
        ref = rng.normal(size=(3, 3))
        tau, S = attitude_law(X, ref, k, q, lam, kind, 0.2, ZERO)
        Xd = f(X, np.array([5.0, *tau]), p, ZERO)
        for j in range(3):
            i = 3 + j
            x, xd, xdd = X[6 + 2 * j], X[7 + 2 * j], Xd[7 + 2 * j]
            S_here = (xd - ref[j, 1]) + lam[i] * (x - ref[j, 0])
            Sdot = (xdd - ref[j, 2]) + lam[i] * (xd - ref[j, 1])
            assert S[j] == pytest.approx(S_here, abs=1e-12)
            assert Sdot == pytest.approx(-k[i] * sw_ref(S_here, kind, 0.2) - q[i] * S_here, abs=1e-9)


def test_theta_channel_uses_its_own_surface_and_phi_its_own_reference(p):
    # eq. 23 misprints: tau_theta with S_psi, tau_phi with xdd_9d. Only theta is off reference
    # here, so only tau_theta may react; phi's reference acceleration must appear in tau_phi.
    X = np.zeros(12)
    X[8] = 0.1
    ref = np.zeros((3, 3))
    ref[1, 2], ref[2, 2] = 5.0, -2.0  # thetadd_d, phidd_d
    k = np.zeros(6)
    tau, S = attitude_law(X, ref, k, np.ones(6), np.ones(6), SW_SAT, 1.0, ZERO)
    assert S[0] == 0.0 and S[1] == pytest.approx(0.1)
    assert tau[0] == 0.0
    assert tau[1] == pytest.approx(5.0 - 0.1)
    assert tau[2] == pytest.approx(-2.0)


def test_singularities_are_bounded(p):
    k, q, lam = np.ones(6), np.ones(6), np.ones(6)
    limits = np.array([0.6, 1.0, 0.5, 20.0, 0.0])
    ref = np.zeros((4, 5))
    ref[2, 2] = -30.0  # a_z + g < 0: free fall demanded
    X = np.zeros(12)
    u, th, ph, S, a, limited = position_law(X, ref, k, q, lam, SW_SIGN, 1.0, limits, p, ZERO)
    assert limited and u > 0 and math.isfinite(th) and math.isfinite(ph)
    assert u == pytest.approx(p[P_M] * 1.0)
    X[8], X[10] = math.pi / 2, 1.5  # cos(theta) cos(phi) -> 0
    ref[2, 2] = 0.0
    ref[0, 2] = 1e6  # absurd lateral demand
    u, th, ph, *_, limited = position_law(X, ref, k, q, lam, SW_SIGN, 1.0, limits, p, ZERO)
    assert limited and 0 < u <= 20.0 and abs(th) <= 0.6 and abs(ph) <= 0.6


def test_command_filter_matches_closed_form_step(rng):
    wn, dt = 30.0, 1e-3
    Ad, Bd = command_filter_matrices(wn, 1.0, dt)
    z = command_filter_init(0.0, 0.0)
    for n in range(1, 201):
        z = command_filter_step(z, 1.0, -0.5, Ad, Bd)
        t = n * dt
        c = 1 - (1 + wn * t) * math.exp(-wn * t)      # critically damped unit step
        cd = wn * wn * t * math.exp(-wn * t)
        assert z[0] == pytest.approx(c, abs=1e-12)
        assert z[1] == pytest.approx(cd, abs=1e-10)
        assert z[2] == pytest.approx(-0.5 * c, abs=1e-12)
    out = command_filter_output(z, 1.0, -0.5, wn, 1.0)
    cdd = wn * wn * (1 - wn * t) * math.exp(-wn * t)
    assert out[0, 2] == pytest.approx(cdd, abs=1e-8)


def test_controller_component_threads_state(p):
    cfg = smc_config(np.ones(6), np.ones(6), np.ones(6), p, 1e-3, "tanh")
    X = np.zeros(12)
    ref = np.zeros((4, 5))
    ref[0, 0] = 1.0
    z0 = SMC.init(cfg, X)
    U, S, att, z1, _ = SMC.step(cfg, z0, 0.0, X, ref, np.zeros(6))
    assert np.array_equal(z0[0:4], command_filter_init(0.0, 0.0))  # not mutated
    assert np.array_equal(z0[4:], np.zeros(LATCH))  # the position loop's latch, open
    assert not np.array_equal(z1, z0)
    # the component is the chained law itself
    U2, S2, att2, z2, _ = controller_step(z0, X, ref, cfg.k, cfg.q, cfg.lam, cfg.kind, cfg.width,
                                          cfg.limits, cfg.wn, cfg.zeta, cfg.Ad, cfg.Bd, p, np.zeros(6))
    assert np.array_equal(U, U2) and np.array_equal(z1, z2)
    with pytest.raises(ValueError, match="switching"):
        smc_config(np.ones(6), np.ones(6), np.ones(6), p, 1e-3, "bang")


def test_estimated_disturbance_is_cancelled_exactly(p, rng):
    # With the model's additive D known (d_hat = D), Sdot is again -k sw(S) - q S on every channel.
    checked = 0
    for _ in range(30):
        k, q, lam = gains(rng)
        D = rng.normal(scale=0.5, size=6)
        X = random_state(rng, tilt=0.2) * 0.3
        ref = rng.normal(scale=0.3, size=(4, 5))
        u, th, ph, S, a, lim = position_law(X, ref, k, q, lam, SW_TANH, 0.3, LIMITS, p, D)
        X[10] = ph
        _, th, *_ = position_law(X, ref, k, q, lam, SW_TANH, 0.3, LIMITS, p, D)
        X[8] = th
        u, _, _, S, a, lim = position_law(X, ref, k, q, lam, SW_TANH, 0.3, LIMITS, p, D)
        if lim:
            continue
        checked += 1
        att = rng.normal(size=(3, 3))
        tau, Sa = attitude_law(X, att, k, q, lam, SW_TANH, 0.3, D)
        Xd = f(X, np.array([u, *tau]), p, D)
        for ch in range(3):
            Sdot = (Xd[2 * ch + 1] - ref[ch, 2]) + lam[ch] * (X[2 * ch + 1] - ref[ch, 1])
            assert Sdot == pytest.approx(-k[ch] * math.tanh(S[ch] / 0.3) - q[ch] * S[ch], abs=1e-9)
        for j in range(3):
            i = 3 + j
            Sdot = (Xd[7 + 2 * j] - att[j, 2]) + lam[i] * (X[7 + 2 * j] - att[j, 1])
            assert Sdot == pytest.approx(-k[i] * math.tanh(Sa[j] / 0.3) - q[i] * Sa[j], abs=1e-9)
    assert checked >= 20


@pytest.mark.parametrize("h", [1e-2, 1e-3])
def test_attitude_reference_has_seen_the_current_command(h):
    # a unit pitch command (and -0.5 roll) from rest, held: the reference the attitude loop
    # gets at t_k = k h is the continuous filter's response at the end of that period, t_k + h
    from quadsmc.control.cascade import attitude_reference

    wn = 50.0
    Ad, Bd = command_filter_matrices(wn, 1.0, h)
    z = command_filter_init(0.0, 0.0)
    ref = np.zeros((4, 5))
    for k in range(int(0.3 / h)):
        att, z = attitude_reference(z, ref, 1.0, -0.5, wn, 1.0, Ad, Bd)
        t = (k + 1) * h
        e = math.exp(-wn * t)
        c, cd, cdd = 1 - (1 + wn * t) * e, wn * wn * t * e, wn * wn * (1 - wn * t) * e
        np.testing.assert_allclose(att[1], [c, cd, cdd], atol=1e-9)
        np.testing.assert_allclose(att[2], [-0.5 * c, -0.5 * cd, -0.5 * cdd], atol=1e-9)


def test_the_smc_hands_its_attitude_law_that_reference(p):
    cfg = smc_config(np.ones(6), np.ones(6), np.ones(6), p, 1e-2, "sat")
    X = np.zeros(12)
    ref = np.zeros((4, 5))
    ref[0, 0] = 1.0  # 1 m to go in x: a pitch command
    z0 = SMC.init(cfg, X)
    _, _, att, z1, _ = SMC.step(cfg, z0, 0.0, X, ref, np.zeros(6))
    theta_d = position_law(X, ref, cfg.k, cfg.q, cfg.lam, cfg.kind, cfg.width, cfg.limits, p,
                           np.zeros(6))[1]
    assert theta_d != 0.0
    from quadsmc.control.cascade import attitude_reference

    want, zn = attitude_reference(z0[0:4], ref, theta_d, 0.0, cfg.wn, cfg.zeta, cfg.Ad, cfg.Bd)
    np.testing.assert_array_equal(att, want)
    np.testing.assert_array_equal(z1[0:4], zn)
    assert att[1, 0] != 0.0  # the command is in the reference already
