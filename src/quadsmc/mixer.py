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

from quadsmc.linalg import solve3_entries
from quadsmc.model import coriolis_entries, inertia_entries
from quadsmc.params import P_B, P_D, P_L, P_WMAX


def generalized_torques(U: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """eq. 9: tau = J(eta) tau~ + C(eta, etad) etad, with eta = X[6:12:2], etad = X[7:12:2]
    (`torque_entries`)."""
    tau = np.empty(3)
    tau[0], tau[1], tau[2] = torque_entries(U, X, p)
    return tau


def torque_entries(U: np.ndarray, X: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """`generalized_torques` as three values."""
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = inertia_entries(X[8], X[10], p)
    c0, c1, c2 = coriolis_entries(X[8], X[10], X[7], X[9], X[11], p)
    b0, b1, b2 = U[1], U[2], U[3]
    return (j00 * b0 + j01 * b1 + j02 * b2 + c0, j10 * b0 + j11 * b1 + j12 * b2 + c1,
            j20 * b0 + j21 * b1 + j22 * b2 + c2)


def normalized_inputs(u: float, tau: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Inverse of eq. 9: U = [u, J(eta)^-1 (tau - C(eta, etad) etad)] (`normalized_inputs_into`)."""
    U = np.empty(4)
    normalized_inputs_into(u, tau[0], tau[1], tau[2], X, p, U)
    return U


def normalized_inputs_into(u: float, t0: float, t1: float, t2: float, X: np.ndarray,
                           p: np.ndarray, U: np.ndarray) -> None:
    """`normalized_inputs` for tau = (t0, t1, t2), written into U (4)."""
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = inertia_entries(X[8], X[10], p)
    c0, c1, c2 = coriolis_entries(X[8], X[10], X[7], X[9], X[11], p)
    U[0] = u
    U[1], U[2], U[3] = solve3_entries(j00, j01, j02, j10, j11, j12, j20, j21, j22,
                                      t0 - c0, t1 - c1, t2 - c2)


def rotor_forces(u: float, tau: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Solve eq. 4 and corrected eq. 7 for the rotor forces f1..f4 [N] (may be negative)
    (`rotor_force_entries`)."""
    fr = np.empty(4)
    fr[0], fr[1], fr[2], fr[3] = rotor_force_entries(u, tau[0], tau[1], tau[2], p)
    return fr


def rotor_force_entries(u: float, t0: float, t1: float, t2: float, p: np.ndarray
                        ) -> tuple[float, float, float, float]:
    """`rotor_forces` for tau = (t0, t1, t2) as four values."""
    c = p[P_D] / p[P_B]
    el = p[P_L]
    a = 0.5 * (u + t0 / c)  # f1 + f3
    bb = 0.5 * (u - t0 / c)  # f2 + f4
    return (0.5 * (a - t2 / el), 0.5 * (bb + t1 / el), 0.5 * (a + t2 / el), 0.5 * (bb - t1 / el))


def forces_to_wrench(fr: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
    """eq. 4 and corrected eq. 7: rotor forces -> (u, tau = (tau_psi, tau_theta, tau_phi))
    (`wrench_entries`)."""
    tau = np.empty(3)
    u, tau[0], tau[1], tau[2] = wrench_entries(fr[0], fr[1], fr[2], fr[3], p)
    return u, tau


def wrench_entries(f0: float, f1: float, f2: float, f3: float, p: np.ndarray
                   ) -> tuple[float, float, float, float]:
    """`forces_to_wrench` on four rotor forces: (u, tau_psi, tau_theta, tau_phi)."""
    c = p[P_D] / p[P_B]
    el = p[P_L]
    return f0 + f1 + f2 + f3, c * (f0 - f1 + f2 - f3), (f1 - f3) * el, (f2 - f0) * el


def mix(U: np.ndarray, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, bool]:
    """Commanded U -> rotor speeds w = sqrt(f / b) clipped to [0, w_max], and whether any
    clipped (`mix_into`)."""
    w = np.empty(4)
    saturated = mix_into(U, X, p, w)
    return w, saturated


def mix_into(U: np.ndarray, X: np.ndarray, p: np.ndarray, w: np.ndarray) -> bool:
    """`mix` writing the rotor speeds into w (4): returns whether any clipped."""
    t0, t1, t2 = torque_entries(U, X, p)
    f0, f1, f2, f3 = rotor_force_entries(U[0], t0, t1, t2, p)
    saturated = False
    wmax = p[P_WMAX]
    for i, fi in enumerate((f0, f1, f2, f3)):  # min / max, not branches: the same numbers, and traceable
        wi = math.sqrt(max(fi, 0.0) / p[P_B])
        saturated = saturated | (fi < 0.0) | (wi > wmax)
        w[i] = min(wi, wmax)
    return saturated


def unmix(w: np.ndarray, X: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotor speeds -> the normalised inputs U they produce at state X (eq. 5, 4, 7, 9)
    (`unmix_into`)."""
    U = np.empty(4)
    unmix_into(w, X, p, U)
    return U


def unmix_into(w: np.ndarray, X: np.ndarray, p: np.ndarray, U: np.ndarray) -> None:
    """`unmix` written into U (4)."""
    b = p[P_B]
    u, t0, t1, t2 = wrench_entries(b * w[0] * w[0], b * w[1] * w[1], b * w[2] * w[2],
                                   b * w[3] * w[3], p)
    normalized_inputs_into(u, t0, t1, t2, X, p, U)
