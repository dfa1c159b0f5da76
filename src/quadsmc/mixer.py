"""Rotor mixing: the normalised inputs U <-> physical torques <-> rotor forces <-> rotor speeds.

eq. 4:  u = f1 + f2 + f3 + f4
eq. 5:  f_i = b w_i^2                      (b is the paper's k_i)
eq. 7 (corrected, paper-notes): tau_theta = (f2 - f4) l, tau_phi = (f3 - f1) l,
        tau_psi = sum of rotor drag torques = (d / b) (f1 - f2 + f3 - f4)
        (the paper prints tau_phi = (f2 - f4) l, a copy of tau_theta; rotors 1 and 3 are taken to
        spin clockwise seen from above, so their reaction torque is +z).
eq. 9:  tau = J(eta) tau~ + C(eta, etad) etad maps the normalised inputs tau~ back to the
        generalised torques tau = (tau_psi, tau_theta, tau_phi).

Rotor speeds are clipped to [0, w_max]; the inputs the clipped rotors actually give are
recovered by `unmix`, so the plant flies what the rotors can do.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc.linalg import matmul3, solve3
from quadsmc.model import coriolis_vector, inertia_matrix
from quadsmc.params import P_B, P_D, P_L, P_WMAX


def generalized_torques(U: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """eq. 9: tau = J(eta) tau~ + C(eta, etad) etad, with eta = X[6:12:2], etad = X[7:12:2]."""
    eta = np.array([X[6], X[8], X[10]])
    etad = np.array([X[7], X[9], X[11]])
    return matmul3(inertia_matrix(eta, p), U[1:4]) + coriolis_vector(eta, etad, p)


def normalized_inputs(u: float, tau: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Inverse of eq. 9: U = [u, J(eta)^-1 (tau - C(eta, etad) etad)]."""
    eta = np.array([X[6], X[8], X[10]])
    etad = np.array([X[7], X[9], X[11]])
    U = np.empty(4)
    U[0] = u
    U[1:4] = solve3(inertia_matrix(eta, p), tau - coriolis_vector(eta, etad, p))
    return U


def rotor_forces(u: float, tau: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Solve eq. 4 and corrected eq. 7 for the rotor forces f1..f4 [N] (may be negative)."""
    c = p[P_D] / p[P_B]
    el = p[P_L]
    a = 0.5 * (u + tau[0] / c)  # f1 + f3
    bb = 0.5 * (u - tau[0] / c)  # f2 + f4
    fr = np.empty(4)
    fr[0] = 0.5 * (a - tau[2] / el)
    fr[1] = 0.5 * (bb + tau[1] / el)
    fr[2] = 0.5 * (a + tau[2] / el)
    fr[3] = 0.5 * (bb - tau[1] / el)
    return fr


def forces_to_wrench(fr: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
    """eq. 4 and corrected eq. 7: rotor forces -> (u, tau = (tau_psi, tau_theta, tau_phi))."""
    c = p[P_D] / p[P_B]
    el = p[P_L]
    tau = np.empty(3)
    tau[0] = c * (fr[0] - fr[1] + fr[2] - fr[3])
    tau[1] = (fr[1] - fr[3]) * el
    tau[2] = (fr[2] - fr[0]) * el
    return fr[0] + fr[1] + fr[2] + fr[3], tau


def mix(U: np.ndarray, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, bool]:
    """Commanded U -> rotor speeds w = sqrt(f / b) clipped to [0, w_max], and whether any clipped."""
    fr = rotor_forces(U[0], generalized_torques(U, X, p), p)
    w = np.empty(4)
    saturated = False
    wmax = p[P_WMAX]
    for i in range(4):  # min / max, not branches: the same numbers, and traceable
        wi = math.sqrt(max(fr[i], 0.0) / p[P_B])
        saturated = saturated | (fr[i] < 0.0) | (wi > wmax)
        w[i] = min(wi, wmax)
    return w, saturated


def unmix(w: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotor speeds -> the normalised inputs U they produce at state X (eq. 5, 4, 7, 9)."""
    u, tau = forces_to_wrench(p[P_B] * w * w, p)
    return normalized_inputs(u, tau, X, p)

