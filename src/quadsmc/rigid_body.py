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

from quadsmc.linalg import plus_scaled_into, put, rk4_combine_into, solve3_entries
from quadsmc.model import euler_rate_entries, euler_rate_matrix_entries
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
    """Body-to-world R = Rz(psi) Ry(-theta) Rx(-phi) for the paper's angles (`rotation_entries`)."""
    R = np.empty((3, 3))
    (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2],
     R[2, 0], R[2, 1], R[2, 2]) = rotation_entries(psi, theta, phi)
    return R


def rotation_entries(psi: float, theta: float, phi: float) -> tuple[float, ...]:
    """`rotation_matrix` row by row (9 values)."""
    cs, ss = math.cos(psi), math.sin(psi)
    ct, st = math.cos(theta), -math.sin(theta)
    cp, sp = math.cos(phi), -math.sin(phi)
    return (cs * ct, cs * st * sp - ss * cp, cs * st * cp + ss * sp,
            ss * ct, ss * st * sp + cs * cp, ss * st * cp - cs * sp,
            -st, ct * sp, ct * cp)


def rigid_body_derivative(s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray, F_ext: np.ndarray,
                          tau_ext: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """sdot for the rigid-body plant; tau_ext is a generalised torque (psi, theta, phi) [N m]
    (`rigid_body_derivative_into`)."""
    sd = np.empty(N_RIGID)
    rigid_body_derivative_into(s, w_cmd, pp, F_ext, tau_ext, wind, sd)
    return sd


def rigid_body_derivative_into(s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray,
                               F_ext: np.ndarray, tau_ext: np.ndarray, wind: np.ndarray,
                               sd: np.ndarray) -> None:
    """`rigid_body_derivative` written into sd (16; not s)."""
    m, g, el, b = pp[P_M], pp[P_G], pp[P_L], pp[P_B]
    c = pp[P_D] / pp[P_B]
    Ix, Iy, Iz = pp[P_IXX], pp[P_IYY], pp[P_IZZ]
    w = s[12:16]
    f1, f2, f3, f4 = b * w[0] * w[0], b * w[1] * w[1], b * w[2] * w[2], b * w[3] * w[3]
    T = f1 + f2 + f3 + f4
    _, _, r02, _, _, r12, _, _, r22 = rotation_entries(s[6], s[8], s[10])
    kt = pp[P_KT]
    for i, ri in enumerate((r02, r12, r22)):
        sd[2 * i] = s[2 * i + 1]
        sd[2 * i + 1] = (T * ri - kt * (s[2 * i + 1] - wind[i]) + F_ext[i]) / m
    sd[5] -= g
    # attitude in the standard angles eta_s = (psi, -theta, -phi)
    th_s, ph_s = -s[8], -s[10]
    om0, om1, om2, a0, a1, a2 = euler_rate_entries(th_s, ph_s, s[7], -s[9], -s[11])
    hr = pp[P_JR] * (-w[0] + w[1] - w[2] + w[3])
    kr = pp[P_KR]
    tx = (f1 - f3) * el - tau_ext[2]
    ty = (f4 - f2) * el - tau_ext[1]
    tz = c * (f1 - f2 + f3 - f4) + tau_ext[0]
    wd0 = (tx - (om1 * Iz * om2 - om2 * Iy * om1) - om1 * hr - kr * om0) / Ix
    wd1 = (ty - (om2 * Ix * om0 - om0 * Iz * om2) + om0 * hr - kr * om1) / Iy
    wd2 = (tz - (om0 * Iy * om1 - om1 * Ix * om0) - kr * om2) / Iz
    w00, w01, w02, w10, w11, w12, w20, w21, w22 = euler_rate_matrix_entries(th_s, ph_s)
    e0, e1, e2 = solve3_entries(w00, w01, w02, w10, w11, w12, w20, w21, w22,
                                wd0 - a0, wd1 - a1, wd2 - a2)
    sd[6], sd[7] = s[7], e0
    sd[8], sd[9] = s[9], -e1
    sd[10], sd[11] = s[11], -e2
    tau_m = pp[P_TAU_M]
    for i in range(4):
        sd[12 + i] = (w_cmd[i] - w[i]) / tau_m if tau_m > 0.0 else 0.0


def rigid_body_rk4_step(s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray, F_ext: np.ndarray,
                        tau_ext: np.ndarray, wind: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step of the rigid body with the commands, external wrench and wind held
    (`rigid_body_rk4_step_into`)."""
    out = np.empty(N_RIGID)
    rigid_body_rk4_step_into(s, w_cmd, pp, F_ext, tau_ext, wind, h, out, np.empty((6, N_RIGID)))
    return out


def rigid_body_rk4_step_into(s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray, F_ext: np.ndarray,
                             tau_ext: np.ndarray, wind: np.ndarray, h: float, out: np.ndarray,
                             work: np.ndarray) -> None:
    """`rigid_body_rk4_step` written into out (16; not s), work (6, 16) scratch."""
    s0, k1, k2, k3, k4, st = work[0], work[1], work[2], work[3], work[4], work[5]
    put(s0, s)
    if pp[P_TAU_M] <= 0.0:
        for i in range(4):
            s0[12 + i] = w_cmd[i]  # instantaneous motors
    hh = 0.5 * h
    rigid_body_derivative_into(s0, w_cmd, pp, F_ext, tau_ext, wind, k1)
    plus_scaled_into(s0, hh, k1, st)
    rigid_body_derivative_into(st, w_cmd, pp, F_ext, tau_ext, wind, k2)
    plus_scaled_into(s0, hh, k2, st)
    rigid_body_derivative_into(st, w_cmd, pp, F_ext, tau_ext, wind, k3)
    plus_scaled_into(s0, h, k3, st)
    rigid_body_derivative_into(st, w_cmd, pp, F_ext, tau_ext, wind, k4)
    rk4_combine_into(s0, h / 6.0, k1, k2, k3, k4, out)
