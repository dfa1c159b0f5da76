"""model.py against hand derivations, finite differences and closed forms."""

import math

import numpy as np
import pytest
from conftest import central_jacobian, random_state

from quadsmc.model import (
    coriolis_vector,
    dfdU,
    dfdX,
    dfdX_matmul,
    euler_rate_matrix,
    f,
    inertia_matrix,
    rk4_step,
    rk4_step_jacobian,
    thrust_axis,
    thrust_axis_partials,
)
from quadsmc.params import P_G, P_M

ZERO = np.zeros(6)


def test_state_equations_by_hand(p):
    X = np.arange(1.0, 13.0) / 10
    U = np.array([6.0, 0.1, -0.2, 0.3])
    m, g = p[P_M], p[P_G]
    th, ph = X[8], X[10]
    expected = [X[1], -6 * math.sin(th) / m, X[3], 6 * math.cos(th) * math.sin(ph) / m, X[5],
                6 * math.cos(th) * math.cos(ph) / m - g, X[7], 0.1, X[9], -0.2, X[11], 0.3]
    np.testing.assert_allclose(f(X, U, p, ZERO), expected, rtol=0, atol=1e-14)
    D = np.array([1.0, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(f(X, U, p, D) - f(X, U, p, ZERO), [0, 1, 0, 2, 0, 3, 0, 4, 0, 5, 0, 6],
                               atol=1e-13)


@pytest.mark.parametrize("rotated", [False, True])
def test_jacobians_match_central_differences(p, rng, rotated):
    for _ in range(20):
        X = random_state(rng)
        U = np.array([rng.uniform(0, 12), *rng.normal(size=3)])
        Jx = central_jacobian(lambda x, U=U: f(x, U, p, ZERO, rotated), X)
        Ju = central_jacobian(lambda u, X=X: f(X, u, p, ZERO, rotated), U)
        np.testing.assert_allclose(dfdX(X, U, p, rotated), Jx, atol=1e-8)
        np.testing.assert_allclose(dfdU(X, U, p, rotated), Ju, atol=1e-8)
        Ja = central_jacobian(lambda e, X=X: np.array(thrust_axis(np.r_[X[:6], e[0], X[7], e[1], X[9],
                                                                         e[2], X[11]], rotated)),
                              X[6:12:2])
        np.testing.assert_allclose(np.reshape(thrust_axis_partials(X, rotated), (3, 3)), Ja, atol=1e-9)
    if rotated:  # yaw really enters: x and y accelerations depend on psi
        assert np.abs(dfdX(X, U, p, True)[[1, 3], 6]).min() > 1e-6
    else:
        assert np.all(dfdX(X, U, p)[:, 6] == 0.0)


def test_rotated_thrust_axis_is_the_rigid_body_R_e3(rng):
    def rot(axis, a):
        c, s = math.cos(a), math.sin(a)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        R = np.eye(3)
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        return R

    for _ in range(20):
        X = random_state(rng, tilt=1.2)
        R = rot(2, X[6]) @ rot(1, -X[8]) @ rot(0, -X[10])  # Rz(psi) Ry(-theta) Rx(-phi)
        np.testing.assert_allclose(thrust_axis(X, True), R[:, 2], atol=1e-15)
        # at zero yaw the paper's direction is the same to first order in the tilt
        X[6], X[8], X[10] = 0.0, 1e-3 * X[8], 1e-3 * X[10]
        assert np.max(np.abs(np.subtract(thrust_axis(X, True), thrust_axis(X, False)))) < 2e-6


@pytest.mark.parametrize("rotated", [False, True])
def test_structured_jacobian_product(p, rng, rotated):
    for _ in range(10):
        X = random_state(rng)
        U = np.array([rng.uniform(0, 12), *rng.normal(size=3)])
        M = rng.normal(size=(12, 12))
        np.testing.assert_allclose(dfdX_matmul(X, U, p, M, rotated), dfdX(X, U, p, rotated) @ M,
                                   atol=1e-13)


@pytest.mark.parametrize("rotated", [False, True])
def test_rk4_jacobian_is_jacobian_of_discrete_map(p, rng, rotated):
    h = 0.01
    for _ in range(10):
        X = random_state(rng)
        U = np.array([rng.uniform(0, 12), *rng.normal(size=3)])
        J = central_jacobian(lambda x, U=U: rk4_step(x, U, p, ZERO, h, rotated), X)
        np.testing.assert_allclose(rk4_step_jacobian(X, U, p, ZERO, h, rotated), J, atol=1e-8)
        # and it is not the continuous Jacobian's Euler approximation (eq. 18 misprint)
        assert np.max(np.abs(J - (np.eye(12) + h * dfdX(X, U, p, rotated)))) > 1e-6


def test_hover_is_an_equilibrium(p):
    X = np.zeros(12)
    X[0], X[2], X[4], X[6] = 1.0, -2.0, 3.0, 0.7  # any position and yaw
    U = np.array([p[P_M] * p[P_G], 0, 0, 0])
    np.testing.assert_allclose(f(X, U, p, ZERO), 0.0, atol=1e-14)
    Xn = X
    for _ in range(1000):
        Xn = rk4_step(Xn, U, p, ZERO, 0.001)
    np.testing.assert_allclose(Xn, X, atol=1e-12)


def test_free_fall_closed_form(p):
    # RK4 integrates a quadratic exactly: z = z0 + v0 t - g t^2 / 2.
    X = np.zeros(12)
    X[4], X[5], X[1] = 10.0, 2.0, 0.5
    h, n = 0.01, 300
    for _ in range(n):
        X = rk4_step(X, np.zeros(4), p, ZERO, h)
    t = h * n
    assert abs(X[4] - (10 + 2 * t - 0.5 * p[P_G] * t * t)) < 1e-10
    assert abs(X[5] - (2 - p[P_G] * t)) < 1e-10
    assert abs(X[0] - 0.5 * t) < 1e-12


def test_inertia_matrix_is_spd_and_hover_diagonal(p, rng):
    J0 = inertia_matrix(np.zeros(3), p)
    np.testing.assert_allclose(J0, np.diag([p[5], p[4], p[3]]), atol=1e-15)  # (Izz, Iyy, Ixx)
    Ib = np.diag([p[3], p[4], p[5]])
    for _ in range(20):
        eta = np.array([rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)])
        J = inertia_matrix(eta, p)
        W = euler_rate_matrix(eta)
        np.testing.assert_allclose(J, W.T @ Ib @ W, atol=1e-16)  # closed form = definition
        np.testing.assert_allclose(J, J.T, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(J) > 0)


def test_coriolis_matches_lagrangian_derivation(p, rng):
    # C(eta, etad) etad = Jdot etad - 1/2 d/deta (etad^T J etad), derived by finite differences.
    for _ in range(20):
        eta = np.array([rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)])
        etad = rng.normal(size=3)
        dJ = central_jacobian(lambda e: inertia_matrix(e, p).ravel(), eta).reshape(3, 3, 3)
        Jdot = dJ @ etad
        grad = np.array([etad @ dJ[:, :, i] @ etad for i in range(3)])
        expected = Jdot @ etad - 0.5 * grad
        np.testing.assert_allclose(coriolis_vector(eta, etad, p), expected, atol=1e-8)


def test_torque_free_rotation_conserves_energy(p):
    # With tau = 0, etadd = -J^-1 C etad; kinetic energy 1/2 etad^T J etad = 1/2 Omega^T I Omega.
    def rhs(s):
        eta, etad = s[:3], s[3:]
        etadd = -np.linalg.solve(inertia_matrix(eta, p), coriolis_vector(eta, etad, p))
        return np.concatenate([etad, etadd])

    s = np.array([0.1, 0.2, -0.3, 0.6, -0.2, 1.5])  # stays away from theta = pi / 2
    e0 = 0.5 * s[3:] @ inertia_matrix(s[:3], p) @ s[3:]
    h = 1e-3
    for _ in range(2000):  # 2 s
        k1 = rhs(s)
        k2 = rhs(s + h / 2 * k1)
        k3 = rhs(s + h / 2 * k2)
        k4 = rhs(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    e1 = 0.5 * s[3:] @ inertia_matrix(s[:3], p) @ s[3:]
    assert abs(e1 - e0) / e0 < 1e-8
    w = euler_rate_matrix(s[:3]) @ s[3:]
    assert abs(0.5 * np.sum(np.array([p[3], p[4], p[5]]) * w * w) - e1) < 1e-12


@pytest.mark.parametrize("rotated", [False, True])
def test_rk4_jacobian_wrt_disturbance(p, rng, rotated):
    from quadsmc.model import rk4_step_jacobian_D

    h = 0.01
    for _ in range(5):
        X = random_state(rng)
        U = np.array([rng.uniform(0, 12), *rng.normal(size=3)])
        D = rng.normal(size=6)
        J = central_jacobian(lambda d, X=X, U=U: rk4_step(X, U, p, d, h, rotated), D)
        np.testing.assert_allclose(rk4_step_jacobian_D(X, U, p, D, h, rotated), J, atol=1e-9)
