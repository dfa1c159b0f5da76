"""LQR on the hover linearisation of eq. 14, with flatness feedforward.

Source: the linear-quadratic regulator (Kalman 1960; e.g. Anderson and Moore, "Optimal
Control: Linear Quadratic Methods", 1990) on the Jacobians of eq. 14 at hover (X = 0,
U = [m g, 0, 0, 0]: model.dfdX, model.dfdU). K = R^-1 B^T P with P from scipy's
`solve_continuous_are`. At hover eq. 14 splits into four chains, (x, xd, theta, thetad) with
xdd = -g theta, (y, yd, phi, phid) with ydd = g phi, (z, zd) and (psi, psid). Q weights the
chains' outputs x, y, z, psi (1 each, 0 on the other states: then no transmission zero
bounds how fast the poles can be made) and R has one input weight per chain
(R = diag(r_z, r_psi, r_theta, r_phi), in the input order).

Law, with the reference's derivatives (references.py gives them to the fourth):

    X_ref = [r, rd, psi_r, psid_r, theta_r = -(rdd_x - d_x) / g, its rate, phi_r = (rdd_y - d_y) / g,
             its rate]  (eq. 12 order; jerk for the rates),
    U = [m (g + rdd_z - d_z), psidd_r, -r4_x / g, r4_y / g] - K (X_hat - X_ref) - [0, d_psi, d_theta, d_phi]

u is clipped to [0, 4 b w_max^2]. With the matched SMC's yaw compensation, the x-y errors and
feedforward are rotated into the yaw frame. Fair rule (fair.py): each chain's r is bisected so
that its slowest closed-loop pole is the matched SMC channel's slowest, min(lambda, c) (x for
the x chain, y, z, psi). Multirate (simulation.position_loop_every): the terms of U that read
the reference and the position and velocity errors (K's first six columns) are the position
loop's and are latched at its rate; the attitude-error terms run at every control step. State:
that latch (control/cascade.py).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field

from quadsmc.components import BuildContext
from quadsmc.control.cascade import (
    LATCH,
    LIM_U_MAX,
    LIM_YAW_COMP,
    controller_work,
    latch_into,
    step_outputs,
    surfaces_into,
)
from quadsmc.control.fair import BaselineSpec, smc_poles
from quadsmc.model import dfdU, dfdX
from quadsmc.params import P_G, P_M

# chains of the hover linearisation: (states in eq. 12 order, input index, SMC channel)
CHAINS = (((0, 1, 8, 9), 2, 0), ((2, 3, 10, 11), 3, 1), ((4, 5), 0, 2), ((6, 7), 1, 3))
OUTPUTS = (0, 2, 4, 6)  # x, y, z, psi: the weighted states


def output_weights(n: int = 12, states: tuple[int, ...] | None = None) -> np.ndarray:
    """Q: 1 on the chain outputs x, y, z, psi, 0 elsewhere (of the 12 states, or of a chain's)."""
    states = tuple(range(n)) if states is None else states
    return np.diag([1.0 if i in OUTPUTS else 0.0 for i in states])


class LQRSpec(BaselineSpec):
    kind: Literal["lqr"] = Field("lqr", description="LQR on the hover linearisation")
    input_weights: tuple[float, float, float, float] | None = Field(
        None, description="R's diagonal in the input order u, tau_psi, tau_theta, tau_phi, with Q = I "
        "(default: the fair rule)")


class LQRConfig(NamedTuple):
    K: np.ndarray      # (4, 12)
    lam: np.ndarray
    limits: np.ndarray
    m: float
    g: float
    every: int = 1     # the position loop's period in control steps (cascade.latch)


def hover_linearisation(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of eq. 14 at hover."""
    X = np.zeros(12)
    U = np.array([p[P_M] * p[P_G], 0.0, 0.0, 0.0])
    return dfdX(X, U, p), dfdU(X, U, p)


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K = R^-1 B^T P, P the stabilising solution of A^T P + P A - P B R^-1 B^T P + Q = 0."""
    from scipy.linalg import solve_continuous_are

    P = solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def _chain_slowest(A: np.ndarray, B: np.ndarray, Q: np.ndarray, r: float) -> float:
    K = lqr_gain(A, B, Q, np.array([[r]]))
    return float(-np.max(np.linalg.eigvals(A - B @ K).real))


def matched_weights(p: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """R's diagonal (input order) that puts each chain's slowest pole at the matched SMC
    channel's slowest: bisection in log r (a cheaper input makes every pole faster)."""
    A, B = hover_linearisation(p)
    R = np.empty(4)
    for states, inp, channel in CHAINS:
        idx = np.array(states)
        Ac, Bc = A[np.ix_(idx, idx)], B[np.ix_(idx, [inp])]
        Qc = output_weights(states=states)
        target = float(min(poles[channel]))
        lo, hi = -12.0, 8.0  # log10 r: fast poles at lo, slow at hi
        if not _chain_slowest(Ac, Bc, Qc, 10**lo) >= target >= _chain_slowest(Ac, Bc, Qc, 10**hi):
            raise ValueError(f"lqr: no input weight gives chain {channel} a slowest pole of {target}")
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if _chain_slowest(Ac, Bc, Qc, 10**mid) > target:
                lo = mid
            else:
                hi = mid
        R[inp] = 10 ** (0.5 * (lo + hi))
    return R


def lqr_init(cfg: LQRConfig, X_hat: np.ndarray) -> np.ndarray:
    return np.zeros(LATCH)  # the position loop's latch (cascade.latch), open


def lqr_step(cfg: LQRConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
             d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step (`lqr_step_into`)."""
    U, S, att, zn, work = step_outputs(LATCH)
    zn, limited = lqr_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att, work)
    return U, S, att, zn, limited


def lqr_step_into(cfg: LQRConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
                  d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray, S: np.ndarray,
                  att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`lqr_step` written into zn (returned; not z: the latch), U, S and att; work (12): the
    error X_hat - X_ref in eq. 12 order."""
    g = cfg.g
    E = work
    for i in range(3):
        E[2 * i] = X_hat[2 * i] - ref[i, 0]
        E[2 * i + 1] = X_hat[2 * i + 1] - ref[i, 1]
    ax, ay = ref[0, 2] - d_hat[0], ref[1, 2] - d_hat[1]
    jx, jy, sx, sy = ref[0, 3], ref[1, 3], ref[0, 4], ref[1, 4]
    if cfg.limits[LIM_YAW_COMP] > 0.0:
        c, s = math.cos(X_hat[6]), math.sin(X_hat[6])
        for k in (0, 1):
            ex, ey = E[k], E[2 + k]
            E[k], E[2 + k] = c * ex + s * ey, -s * ex + c * ey
        ax, ay = c * ax + s * ay, -s * ax + c * ay
        jx, jy = c * jx + s * jy, -s * jx + c * jy
        sx, sy = c * sx + s * sy, -s * sx + c * sy
    att[0, 0], att[0, 1], att[0, 2] = ref[3, 0], ref[3, 1], ref[3, 2]
    att[1, 0], att[1, 1], att[1, 2] = -ax / g, -jx / g, -sx / g
    att[2, 0], att[2, 1], att[2, 2] = ay / g, jy / g, sy / g
    for j in range(3):
        E[6 + 2 * j] = X_hat[6 + 2 * j] - att[j, 0]
        E[7 + 2 * j] = X_hat[7 + 2 * j] - att[j, 1]
    # the position loop's part (feedforward and position-velocity feedback), into the latch
    bn = zn.size - LATCH
    zn[bn + 1] = cfg.m * (g + ref[2, 2] - d_hat[2])
    zn[bn + 2], zn[bn + 3], zn[bn + 4] = att[0, 2] - d_hat[3], att[1, 2] - d_hat[4], att[2, 2] - d_hat[5]
    for r in range(4):
        acc = 0.0
        for c in range(6):
            acc += cfg.K[r, c] * E[c]
        zn[bn + 1 + r] -= acc
    latch_into(z, zn, cfg.every)
    for r in range(4):  # the attitude loop's part, at every control step
        acc = 0.0
        for c in range(6, 12):
            acc += cfg.K[r, c] * E[c]
        U[r] = zn[bn + 1 + r] - acc
    limited = (U[0] < 0.0) | (U[0] > cfg.limits[LIM_U_MAX])
    U[0] = min(max(U[0], 0.0), cfg.limits[LIM_U_MAX])
    surfaces_into(X_hat, ref, att, cfg.lam, S)
    return zn, limited


class LQR:
    """LQR on the hover linearisation (see the module docstring)."""

    Config = LQRSpec
    init = staticmethod(lqr_init)
    step = staticmethod(lqr_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(lqr_step_into)

    @staticmethod
    def record(spec: LQRSpec, ctx: BuildContext) -> LQRConfig:
        p = ctx.p
        weights = np.array(spec.input_weights, dtype=float) if spec.input_weights is not None \
            else matched_weights(p, smc_poles(spec.match))
        A, B = hover_linearisation(p)
        K = lqr_gain(A, B, output_weights(), np.diag(weights))
        return LQRConfig(K, np.array(spec.match.lambda_, dtype=float), spec.cascade(ctx).limits,
                         float(p[P_M]), float(p[P_G]), ctx.position_every)
