"""A rigid-body plant (Newton-Euler) to test the controller on a model it was not designed on.

State s (16): X in the eq. 12 order (the paper's angles psi, theta, phi and their rates), then
the four rotor speeds w1..w4. The attitude is R = Rz(psi) Ry(-theta) Rx(-phi): the standard ZYX
rotation of the standard angles (psi, -theta, -phi), chosen so that at small angles and zero
yaw the thrust direction (-theta, phi, 1) is the paper's (eq. 3) and the two plants agree to
first order. Unlike eq. 3, the thrust direction here depends on yaw.

    m vdot = T R e3 - m g e3 - k_t (v - v_wind) + F_ext            T = b sum w_i^2
    I wdot = tau_b - w x (I w) - w x h_r - k_r w                    h_r = J_r (-w1 + w2 - w3 + w4) e3
    tau_b = ((f1 - f3) l, (f4 - f2) l, (d / b)(f1 - f2 + f3 - f4)) + the external torque
    w_i_dot = (w_i_cmd - w_i) / tau_m                               (tau_m = 0: instantaneous)

(the body torques are the paper's corrected eq. 7 mapped to the body axes of the standard
angles). Body rates and Euler rates: Omega = W(eta_s) eta_s_dot (model.euler_rate_matrix).
The rotor reaction to rotor acceleration (J_r w_i_dot) is neglected.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc.linalg import solve3
from quadsmc.model import euler_rate_matrix, euler_rate_terms
from quadsmc.params import (
    P_B,
    P_D,
    P_G,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_JR,
    P_KR,
    P_KT,
    P_L,
    P_M,
    P_TAU_M,
)

N_RIGID = 16


def rotation_matrix(psi: float, theta: float, phi: float) -> np.ndarray:
    """Body-to-world R = Rz(psi) Ry(-theta) Rx(-phi) for the paper's angles."""
    cs, ss = math.cos(psi), math.sin(psi)
    ct, st = math.cos(theta), -math.sin(theta)
    cp, sp = math.cos(phi), -math.sin(phi)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = cs * ct, cs * st * sp - ss * cp, cs * st * cp + ss * sp
    R[1, 0], R[1, 1], R[1, 2] = ss * ct, ss * st * sp + cs * cp, ss * st * cp - cs * sp
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sp, ct * cp
    return R


def rigid_body_derivative(s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray, F_ext: np.ndarray,
                          tau_ext: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """sdot for the rigid-body plant; tau_ext is a generalised torque (psi, theta, phi) [N m]."""
    m, g, el, b = pp[P_M], pp[P_G], pp[P_L], pp[P_B]
    c = pp[P_D] / pp[P_B]
    Ix, Iy, Iz = pp[P_IXX], pp[P_IYY], pp[P_IZZ]
    w = s[12:16]
    f1, f2, f3, f4 = b * w[0] * w[0], b * w[1] * w[1], b * w[2] * w[2], b * w[3] * w[3]
    T = f1 + f2 + f3 + f4
    R = rotation_matrix(s[6], s[8], s[10])
    sd = np.empty(N_RIGID)
    kt = pp[P_KT]
    for i in range(3):
        sd[2 * i] = s[2 * i + 1]
        sd[2 * i + 1] = (T * R[i, 2] - kt * (s[2 * i + 1] - wind[i]) + F_ext[i]) / m
    sd[5] -= g
    # attitude in the standard angles eta_s = (psi, -theta, -phi)
    eta = np.array([s[6], -s[8], -s[10]])
    etad = np.array([s[7], -s[9], -s[11]])
    om, wd_etad = euler_rate_terms(eta, etad)
    hr = pp[P_JR] * (-w[0] + w[1] - w[2] + w[3])
    kr = pp[P_KR]
    tx = (f1 - f3) * el - tau_ext[2]
    ty = (f4 - f2) * el - tau_ext[1]
    tz = c * (f1 - f2 + f3 - f4) + tau_ext[0]
    wdot = np.empty(3)
    wdot[0] = (tx - (om[1] * Iz * om[2] - om[2] * Iy * om[1]) - om[1] * hr - kr * om[0]) / Ix
    wdot[1] = (ty - (om[2] * Ix * om[0] - om[0] * Iz * om[2]) + om[0] * hr - kr * om[1]) / Iy
    wdot[2] = (tz - (om[0] * Iy * om[1] - om[1] * Ix * om[0]) - kr * om[2]) / Iz
    etadd = solve3(euler_rate_matrix(eta), wdot - wd_etad)
    sd[6], sd[7] = s[7], etadd[0]
    sd[8], sd[9] = s[9], -etadd[1]
    sd[10], sd[11] = s[11], -etadd[2]
    tau_m = pp[P_TAU_M]
    for i in range(4):
        sd[12 + i] = (w_cmd[i] - w[i]) / tau_m if tau_m > 0.0 else 0.0
    return sd


def rigid_body_rk4_step(s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray, F_ext: np.ndarray,
                        tau_ext: np.ndarray, wind: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step of the rigid body with the commands, external wrench and wind held."""
    s0 = s.copy()
    if pp[P_TAU_M] <= 0.0:
        s0[12:16] = w_cmd  # instantaneous motors
    k1 = rigid_body_derivative(s0, w_cmd, pp, F_ext, tau_ext, wind)
    k2 = rigid_body_derivative(s0 + 0.5 * h * k1, w_cmd, pp, F_ext, tau_ext, wind)
    k3 = rigid_body_derivative(s0 + 0.5 * h * k2, w_cmd, pp, F_ext, tau_ext, wind)
    k4 = rigid_body_derivative(s0 + h * k3, w_cmd, pp, F_ext, tau_ext, wind)
    return s0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
