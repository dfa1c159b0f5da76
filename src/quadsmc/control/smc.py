"""The sliding-mode laws of the paper (eq. 23, 25, 32, 33), corrected per paper-notes.md.

Per channel i (x, y, z, psi, theta, phi; gains k_i, q_i, lambda_i, eq. 23 numbering 1..6),
with reference r, rd, rdd and estimated state (xhat, xhat_dot):

    e = xhat - r,  ed = xhat_dot - rd,  S = ed + lambda e                       (eq. 24, 25)
    a = rdd - lambda ed - k sw(S) - q S                                          (eq. 23, 29)

so that on the nominal model Sdot = -k sw(S) - q S and S Sdot < 0 for S != 0 (eq. 26-28).
Corrections: eq. 29 prints `+ lambda_1 (x2 - xd_1d)`, eq. 23's `- lambda` is right; eq. 23's
tau_theta uses S_theta (printed S_psi) and tau_phi uses phi's own reference xdd_11d (printed
xdd_9d); eq. 32 is exact with the actual roll: theta_d = atan(-(a_x / (a_z + g)) cos(phi)).

Gains are 6-vectors in channel order (x, y, z, psi, theta, phi). The paper's sw is sign(),
which chatters; sat (boundary layer of half-width `width`) and tanh(S / width) are offered.
With limits[4] = 1 (yaw compensation) a_x, a_y are first rotated into the yaw frame,
(a_x, a_y) <- Rz(-psi_hat) (a_x, a_y), for plants whose thrust direction turns with yaw (eq. 3
assumes it does not). Singularities are bounded by `limits` = [max_tilt, az_min, cos_min, u_max, .]:
  a_z + g is floored at az_min > 0 (no negative or zero thrust demand),
  cos(theta) cos(phi) is floored at cos_min in the thrust division,
  theta_d and phi_d are clipped to +-max_tilt, and u to [0, u_max].
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc.control.command_filter import (
    command_filter_init,
    command_filter_matrices,
    command_filter_output,
    command_filter_step,
)
from quadsmc.params import P_G, P_M

SW_SIGN, SW_SAT, SW_TANH = 0, 1, 2
SWITCHING_CODES = {"sign": SW_SIGN, "sat": SW_SAT, "tanh": SW_TANH}

LIM_MAX_TILT, LIM_AZ_MIN, LIM_COS_MIN, LIM_U_MAX, LIM_YAW_COMP = range(5)


def switch(S: float, kind: int, width: float) -> float:
    """Switching function sw(S): sign (the paper's), sat(S / width) or tanh(S / width)."""
    if kind == SW_SIGN:
        if S > 0.0:
            return 1.0
        if S < 0.0:
            return -1.0
        return 0.0
    if kind == SW_SAT:
        v = S / width
        return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
    return math.tanh(S / width)


def smc_channel(x: float, xd: float, r: float, rd: float, rdd: float, k: float, q: float,
                lam: float, kind: int, width: float) -> tuple[float, float]:
    """One channel of eq. 23/25: returns (commanded acceleration a, sliding surface S)."""
    e = x - r
    ed = xd - rd
    S = ed + lam * e
    a = rdd - lam * ed - k * switch(S, kind, width) - q * S
    return a, S


def position_law(X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray, lam: np.ndarray,
                 kind: int, width: float, limits: np.ndarray, p: np.ndarray,
                 d_hat: np.ndarray) -> tuple[float, float, float, np.ndarray, np.ndarray, bool]:
    """Position SMC (eq. 23 rows u_x, u_y, u; eq. 32, 33): X_hat -> (u, theta_d, phi_d).

    ref is (>=3, >=3): rows x, y, z; columns value, first and second derivative.
    Returns (u, theta_d, phi_d, S[3], a[3], limited) where a = (a_x, a_y, a_z) are the
    commanded accelerations (u_x = m a_x, u_y = m a_y) and `limited` says a bound was active.
    d_hat[0:3] is an estimated additive acceleration (disturbance estimation, not in the paper;
    zeros for the paper's law): the model is asked for a - d_hat, so that with it a results.
    """
    m, g = p[P_M], p[P_G]
    S = np.empty(3)
    a = np.empty(3)
    for i in range(3):
        a[i], S[i] = smc_channel(X[2 * i], X[2 * i + 1], ref[i, 0], ref[i, 1], ref[i, 2],
                                 k[i], q[i], lam[i], kind, width)
        a[i] -= d_hat[i]
    limited = False
    azg = a[2] + g
    if azg < limits[LIM_AZ_MIN]:
        azg = limits[LIM_AZ_MIN]
        limited = True
    phi = X[10]
    theta = X[8]
    max_tilt = limits[LIM_MAX_TILT]
    ax, ay = a[0], a[1]
    if limits.size > LIM_YAW_COMP and limits[LIM_YAW_COMP] > 0.0:
        cs, sn = math.cos(X[6]), math.sin(X[6])
        ax, ay = cs * ax + sn * ay, -sn * ax + cs * ay
    theta_d = math.atan(-(ax / azg) * math.cos(phi))
    phi_d = math.atan(ay / azg)
    if abs(theta_d) > max_tilt:
        theta_d = math.copysign(max_tilt, theta_d)
        limited = True
    if abs(phi_d) > max_tilt:
        phi_d = math.copysign(max_tilt, phi_d)
        limited = True
    c = math.cos(theta) * math.cos(phi)
    if c < limits[LIM_COS_MIN]:
        c = limits[LIM_COS_MIN]
        limited = True
    u = m * azg / c
    if u > limits[LIM_U_MAX]:
        u = limits[LIM_U_MAX]
        limited = True
    return u, theta_d, phi_d, S, a, limited


def attitude_law(X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray, lam: np.ndarray,
                 kind: int, width: float, d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Attitude SMC (eq. 23 rows tau~_psi, tau~_theta, tau~_phi), corrected.

    ref is (3, >=3): rows psi, theta, phi; columns value, first, second derivative.
    Gains are the full 6-vectors; channels 3, 4, 5 are used; d_hat[3:6] is cancelled as in
    `position_law`. Returns (tau~[3], S[3]).
    """
    tau = np.empty(3)
    S = np.empty(3)
    for j in range(3):
        i = 3 + j
        tau[j], S[j] = smc_channel(X[6 + 2 * j], X[7 + 2 * j], ref[j, 0], ref[j, 1], ref[j, 2],
                                   k[i], q[i], lam[i], kind, width)
        tau[j] -= d_hat[i]
    return tau, S


def controller_step(z: np.ndarray, X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray,
                    lam: np.ndarray, kind: int, width: float, limits: np.ndarray, wn: float,
                    zeta: float, Ad: np.ndarray, Bd: np.ndarray, p: np.ndarray,
                    d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """The chained controller of Fig. 2: position SMC -> command filter -> attitude SMC.

    z is the command-filter state; ref is the (4, >=3) reference for x, y, z, psi.
    Returns (U_cmd[4], S[6], attitude reference (3 x 3) for psi, theta, phi, new z, limited).
    """
    u, theta_d, phi_d, S_pos, _, limited = position_law(X, ref, k, q, lam, kind, width, limits, p,
                                                        d_hat)
    att = np.empty((3, 3))
    att[0, :] = ref[3, 0:3]
    att[1:3, :] = command_filter_output(z, theta_d, phi_d, wn, zeta)
    tau, S_att = attitude_law(X, att, k, q, lam, kind, width, d_hat)
    U = np.empty(4)
    U[0] = u
    U[1:4] = tau
    S = np.empty(6)
    S[0:3] = S_pos
    S[3:6] = S_att
    return U, S, att, command_filter_step(z, theta_d, phi_d, Ad, Bd), limited


class SMCController:
    """The paper's controller with explicit state: `init(X_hat) -> z`, `step(z, ...) -> (..., z')`.

    Holds only immutable configuration; the command-filter state z is threaded by the caller.
    """

    def __init__(self, k: np.ndarray, q: np.ndarray, lam: np.ndarray, switching: str = "sat",
                 width: float = 0.05, max_tilt: float = 0.6, az_min: float = 1.0,
                 cos_min: float = 0.5, u_max: float = math.inf, filter_wn: float = 40.0,
                 filter_zeta: float = 1.0, dt: float = 1e-3, yaw_compensation: bool = False) -> None:
        self.k, self.q, self.lam = (np.array(v, dtype=float).reshape(6) for v in (k, q, lam))
        if switching not in SWITCHING_CODES:
            raise ValueError(f"switching: must be one of {sorted(SWITCHING_CODES)}, got {switching!r}")
        self.kind = SWITCHING_CODES[switching]
        self.width = float(width)
        self.limits = np.array([max_tilt, az_min, cos_min, u_max, float(yaw_compensation)])
        self.wn, self.zeta = float(filter_wn), float(filter_zeta)
        self.Ad, self.Bd = command_filter_matrices(self.wn, self.zeta, dt)

    def init(self, X_hat: np.ndarray) -> np.ndarray:
        """Command filter at rest on the estimated pitch and roll."""
        return command_filter_init(float(X_hat[8]), float(X_hat[10]))

    def step(self, z: np.ndarray, X_hat: np.ndarray, ref: np.ndarray, p: np.ndarray,
             d_hat: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
        """One control step; see `controller_step` (d_hat: estimated disturbance, or none)."""
        return controller_step(z, X_hat, ref, self.k, self.q, self.lam, self.kind, self.width,
                               self.limits, self.wn, self.zeta, self.Ad, self.Bd, p,
                               np.zeros(6) if d_hat is None else d_hat)
