"""The rigid-body plant: first-order agreement with eq. 3, invariants, motor lag, yaw coupling."""

import math

import numpy as np
from conftest import central_jacobian

from quadsmc.mixer import unmix
from quadsmc.model import euler_rate_matrix, f
from quadsmc.params import P_JR, P_KR, P_KT, P_TAU_M, QuadParams
from quadsmc.rigid_body import rigid_body_derivative, rigid_body_rk4_step, rotation_matrix

Z3 = np.zeros(3)


def plant_params(tau_m=0.02, jr=6e-5, kt=0.0, kr=0.0):
    pp = np.zeros(13)
    pp[:9] = QuadParams().vector()
    pp[P_TAU_M], pp[P_JR], pp[P_KT], pp[P_KR] = tau_m, jr, kt, kr
    return pp


def hover_state(pp):
    s = np.zeros(16)
    s[12:] = QuadParams().hover_rotor_speed
    return s


def test_rotation_matrix_is_a_rotation_and_matches_the_paper_to_first_order(rng):
    for _ in range(10):
        R = rotation_matrix(*rng.uniform(-3, 3, 3))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert abs(np.linalg.det(R) - 1) < 1e-14
    th, ph = 1e-4, -2e-4
    R = rotation_matrix(0.0, th, ph)
    paper = np.array([-math.sin(th), math.cos(th) * math.sin(ph), math.cos(th) * math.cos(ph)])
    np.testing.assert_allclose(R[:, 2], paper, atol=1e-7)  # second order in the angles


def test_hover_is_an_equilibrium():
    pp = plant_params()
    s = hover_state(pp)
    s[6] = 0.8  # any yaw
    np.testing.assert_allclose(rigid_body_derivative(s, s[12:], pp, Z3, Z3, Z3), 0.0, atol=1e-12)


def test_linearisation_at_hover_equals_the_paper_model():
    pp = plant_params(jr=0.0)
    s = hover_state(pp)
    w0 = s[12:].copy()
    p = pp[:9]
    Ar = central_jacobian(lambda x: rigid_body_derivative(np.r_[x, w0], w0, pp, Z3, Z3, Z3)[:12],
                          s[:12])
    Ap = central_jacobian(lambda x: f(x, unmix(w0, x, p), p, np.zeros(6)), s[:12])
    np.testing.assert_allclose(Ar, Ap, atol=1e-7)
    Br = central_jacobian(lambda w: rigid_body_derivative(np.r_[s[:12], w], w, pp, Z3, Z3, Z3)[:12], w0)
    Bp = central_jacobian(lambda w: f(s[:12], unmix(w, s[:12], p), p, np.zeros(6)), w0)
    np.testing.assert_allclose(Br, Bp, atol=1e-7)


def test_torque_free_rotation_conserves_energy_and_angular_momentum():
    pp = plant_params(tau_m=0.0, jr=0.0)
    I = np.diag([pp[3], pp[4], pp[5]])
    s = np.zeros(16)
    s[6], s[8], s[10] = 0.3, 0.2, -0.1
    s[7], s[9], s[11] = 0.5, -0.4, 1.2

    def invariants(s):
        eta_s = np.array([s[6], -s[8], -s[10]])
        om = euler_rate_matrix(eta_s) @ np.array([s[7], -s[9], -s[11]])
        R = rotation_matrix(s[6], s[8], s[10])
        return 0.5 * om @ I @ om, R @ I @ om

    e0, L0 = invariants(s)
    for _ in range(1000):  # 1 s, rotors stopped
        s = rigid_body_rk4_step(s, np.zeros(4), pp, Z3, Z3, Z3, 1e-3)
    e1, L1 = invariants(s)
    assert abs(e1 - e0) < 1e-9 * e0
    np.testing.assert_allclose(L1, L0, atol=1e-11)
    assert abs(s[5] + pp[2] * 1.0) < 1e-9  # free fall meanwhile


def test_yaw_couples_into_x_and_y():
    pp = plant_params(jr=0.0)
    s = hover_state(pp)
    s[8] = 0.1  # pitch
    for psi, axis in [(0.0, 1), (math.pi / 2, 3)]:
        s[6] = psi
        sd = rigid_body_derivative(s, s[12:], pp, Z3, Z3, Z3)
        other = 4 - axis
        assert abs(sd[axis]) > 0.5 and abs(sd[other]) < 1e-9


def test_first_order_motor_lag():
    tau = 0.05
    pp = plant_params(tau_m=tau)
    s = hover_state(pp)
    w0 = s[12]
    cmd = np.full(4, w0 + 50.0)
    h, n = 1e-3, 100
    for _ in range(n):
        s = rigid_body_rk4_step(s, cmd, pp, Z3, Z3, Z3, h)
    expected = cmd[0] + (w0 - cmd[0]) * math.exp(-n * h / tau)
    np.testing.assert_allclose(s[12:], expected, rtol=1e-9)


def test_drag_opposes_airspeed():
    pp = plant_params(kt=0.2)
    s = hover_state(pp)
    s[1] = 2.0  # moving at 2 m/s in x in still air
    assert rigid_body_derivative(s, s[12:], pp, Z3, Z3, Z3)[1] < 0
    s[1] = 0.0  # standing in a 3 m/s wind along y
    sd = rigid_body_derivative(s, s[12:], pp, Z3, Z3, np.array([0.0, 3.0, 0.0]))
    assert abs(sd[3] - 0.2 * 3.0 / pp[0]) < 1e-12
