"""mixer.py: eq. 4-9 (corrected) against an independent linear solve and round trips."""

import math

import numpy as np
from conftest import random_state

from quadsmc.mixer import forces_to_wrench, generalized_torques, mix, rotor_forces, unmix
from quadsmc.model import coriolis_vector, inertia_matrix
from quadsmc.params import P_B, P_D, P_G, P_L, P_M, P_WMAX, QuadParams


def allocation_matrix(p):
    # Rows: u, tau_psi, tau_theta, tau_phi (eq. 4 and corrected eq. 7), columns f1..f4.
    c, el = p[P_D] / p[P_B], p[P_L]
    return np.array([[1, 1, 1, 1], [c, -c, c, -c], [0, el, 0, -el], [-el, 0, el, 0]], dtype=float)


def test_rotor_forces_solve_eq4_eq7(p, rng):
    A = allocation_matrix(p)
    for _ in range(20):
        u, tau = rng.uniform(1, 10), rng.normal(scale=0.05, size=3)
        fr = rotor_forces(u, tau, p)
        np.testing.assert_allclose(fr, np.linalg.solve(A, np.array([u, *tau])), rtol=1e-12, atol=1e-12)
        u2, tau2 = forces_to_wrench(fr, p)
        assert abs(u2 - u) < 1e-12
        np.testing.assert_allclose(tau2, tau, atol=1e-14)


def test_roll_and_pitch_use_different_rotor_pairs(p):
    # The misprint of eq. 7 makes tau_phi a copy of tau_theta; the correction separates them.
    fr = np.array([1.0, 2.0, 3.0, 0.5])
    _, tau = forces_to_wrench(fr, p)
    assert tau[1] == (2.0 - 0.5) * p[P_L]
    assert tau[2] == (3.0 - 1.0) * p[P_L]


def test_eq9_generalized_torques(p, rng):
    for _ in range(10):
        X = random_state(rng)
        U = np.array([5.0, *rng.normal(size=3)])
        eta, etad = X[6:12:2], X[7:12:2]
        expected = inertia_matrix(eta, p) @ U[1:] + coriolis_vector(eta, etad, p)
        np.testing.assert_allclose(generalized_torques(U, X, p), expected, atol=1e-14)


def test_mix_unmix_round_trip_without_saturation(p, rng):
    for _ in range(20):
        X = random_state(rng, tilt=0.3) * 0.3
        U = np.array([p[P_M] * p[P_G] * rng.uniform(0.8, 1.2), *rng.normal(scale=0.5, size=3)])
        w, sat = mix(U, X, p)
        assert not sat
        np.testing.assert_allclose(unmix(w, X, p), U, atol=1e-10)


def test_hover_rotor_speed(p):
    X = np.zeros(12)
    w, sat = mix(np.array([p[P_M] * p[P_G], 0, 0, 0]), X, p)
    assert not sat
    np.testing.assert_allclose(w, QuadParams().hover_rotor_speed, rtol=1e-14)
    np.testing.assert_allclose(w, math.sqrt(0.52 * 9.81 / (4 * 2.9842e-5)), rtol=1e-12)


def test_saturation_clips_and_reports(p):
    X = np.zeros(12)
    w, sat = mix(np.array([100.0, 0, 0, 0]), X, p)  # beyond 4 b w_max^2
    assert sat and np.all(w == p[P_WMAX])
    u_applied = unmix(w, X, p)[0]
    assert abs(u_applied - 4 * p[P_B] * p[P_WMAX] ** 2) < 1e-9
    w, sat = mix(np.array([5.0, 0.0, 500.0, 0.0]), X, p)  # a rotor would need negative thrust
    assert sat and w.min() == 0.0 and np.all(np.isfinite(w))
