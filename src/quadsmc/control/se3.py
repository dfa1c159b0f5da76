"""The geometric tracking controller on SE(3): Lee, Leok and McClamroch, "Geometric tracking
control of a quadrotor UAV on SE(3)", IEEE CDC 2010 (RotorPy's default controller), written
with z up and the attitude loop as a commanded angular acceleration.

Law (e_x = x - x_d, e_v = v - v_d, R the estimated body-to-world attitude, b3 = R e3):

    F_d  = m (rdd - k_x e_x - k_v e_v - d_hat_xyz + g e3)           their eq. 15, z up
    f    = F_d . b3                                                  thrust [N]
    b3_d = F_d / |F_d|,  b2_d = b3_d x b1_c / |b3_d x b1_c|,  b1_d = b2_d x b3_d,
           b1_c = (cos psi_d, sin psi_d, 0),  R_d = [b1_d b2_d b3_d]
    e_R  = vee(R_d^T R - R^T R_d) / 2,  e_W = W - R^T R_d W_d         their eq. 10, 11
    Wdot = -k_R e_R - k_W e_W - W x (R^T R_d W_d)                      their eq. 16 divided by J,
                                                                       with Wdot_d = 0

W are the body rates. Their moment is M = J Wdot + W x J W; on both of quadsmc's plants the
inputs U[1:4] are angular accelerations in the paper's angles (eq. 9-11), so the law gives
Wdot, converted exactly with W = E(eta_s) eta_s_dot (model.euler_rate_terms), minus the
estimated disturbance d_hat[3:6]; the inertia cancels and no model of it is needed.

Simplifications, stated: the desired body rates are W_d = (0, 0, psi_d_dot) in the desired
frame and Wdot_d = 0 (as RotorPy's se3_control does); their full values need the derivatives
of F_d, i.e. of the feedback terms.

The paper's plant (eq. 3, 14) turns its thrust with theta and phi only, not with yaw (model.
thrust_axis): there the thrust direction is Rz(-psi) R e3, so with `yaw_compensation` off
(the paper's setting) b3_d is formed from Rz(psi) F_d, and f projects F_d on the plant's own
thrust axis. With `yaw_compensation` on (the rigid body, whose thrust is R e3) the law is
Lee's as printed.

Bounds (the matched SMC's, as for every baseline): F_d,z >= m az_min; the tilt of F_d at most
max_tilt; 0 <= f <= u_max. Default gains, the fair rule (fair.py): per position axis
k_x = lambda c, k_v = lambda + c of the x, y, z channels; per body axis (x, y, z) k_R and k_W
from the phi, theta, psi channels (fields kx, kv, kr, kw), so the linearised poles at hover
are the SMC's. State: the position loop's latch (control/cascade.py), which holds F_d and
whether a bound was active between position-loop steps (simulation.position_loop_every).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field

from quadsmc.components import BuildContext
from quadsmc.control.cascade import (
    LATCH,
    LIM_AZ_MIN,
    LIM_MAX_TILT,
    LIM_U_MAX,
    LIM_YAW_COMP,
    latch,
    surfaces,
)
from quadsmc.control.fair import BaselineSpec, gains_or, pd_gains, smc_poles
from quadsmc.linalg import solve3
from quadsmc.model import euler_rate_matrix, euler_rate_terms, thrust_axis
from quadsmc.ops import select
from quadsmc.params import P_G, P_M
from quadsmc.rigid_body import rotation_matrix

Vec3 = tuple[float, float, float]

# body axes x, y, z are the paper's phi, theta, psi channels (frames.py)
BODY_CHANNELS = (5, 4, 3)


class SE3Spec(BaselineSpec):
    kind: Literal["se3"] = Field("se3", description="geometric SE(3) control, Lee et al. 2010")
    kx: Vec3 | None = Field(None, description="position gains per world axis [1/s^2] (default: "
                            "the fair rule, lambda c)")
    kv: Vec3 | None = Field(None, description="velocity gains per world axis [1/s] (default: "
                            "the fair rule, lambda + c)")
    kr: Vec3 | None = Field(None, description="attitude gains per body axis x, y, z [1/s^2] "
                            "(default: the fair rule on phi, theta, psi)")
    kw: Vec3 | None = Field(None, description="body-rate gains per body axis x, y, z [1/s] "
                            "(default: the fair rule on phi, theta, psi)")


class SE3Config(NamedTuple):
    kx: np.ndarray
    kv: np.ndarray
    kr: np.ndarray
    kw: np.ndarray
    lam: np.ndarray    # the matched SMC's, for the reported S
    limits: np.ndarray  # cascade.LIM_* layout
    m: float
    g: float
    every: int = 1     # the position loop's period in control steps (cascade.latch)


def se3_init(cfg: SE3Config, X_hat: np.ndarray) -> np.ndarray:
    return np.zeros(LATCH)  # the position loop's latch (cascade.latch), open


def desired_rotation(F: np.ndarray, psi_d: float) -> np.ndarray:
    """R_d = [b1_d b2_d b3_d] for the thrust direction F (nonzero) and the heading psi_d."""
    n = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    b3 = np.empty(3)
    for i in range(3):
        b3[i] = F[i] / n
    c1, s1 = math.cos(psi_d), math.sin(psi_d)
    # b3 x (c1, s1, 0)
    b2 = np.empty(3)
    b2[0], b2[1], b2[2] = -b3[2] * s1, b3[2] * c1, b3[0] * s1 - b3[1] * c1
    n2 = math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])
    for i in range(3):
        b2[i] /= n2
    Rd = np.empty((3, 3))
    Rd[0, 0] = b2[1] * b3[2] - b2[2] * b3[1]
    Rd[1, 0] = b2[2] * b3[0] - b2[0] * b3[2]
    Rd[2, 0] = b2[0] * b3[1] - b2[1] * b3[0]
    for i in range(3):
        Rd[i, 1] = b2[i]
        Rd[i, 2] = b3[i]
    return Rd


def attitude_error(Rd: np.ndarray, R: np.ndarray) -> np.ndarray:
    """e_R = vee(R_d^T R - R^T R_d) / 2 (Lee et al. eq. 10)."""
    E = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                E[i, j] += Rd[k, i] * R[k, j]
    eR = np.empty(3)
    eR[0] = 0.5 * (E[2, 1] - E[1, 2])
    eR[1] = 0.5 * (E[0, 2] - E[2, 0])
    eR[2] = 0.5 * (E[1, 0] - E[0, 1])
    return eR


def se3_step(cfg: SE3Config, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
             d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    m, g, lim = cfg.m, cfg.g, cfg.limits
    limited = False
    F = np.empty(3)
    for i in range(3):
        e, ed = X_hat[2 * i] - ref[i, 0], X_hat[2 * i + 1] - ref[i, 1]
        F[i] = m * (ref[i, 2] - cfg.kx[i] * e - cfg.kv[i] * ed - d_hat[i])
    F[2] += m * g
    # bounds as min / max, not branches: the same numbers, and traceable (engine/trace.py)
    limited = limited | (F[2] < m * lim[LIM_AZ_MIN])
    F[2] = max(F[2], m * lim[LIM_AZ_MIN])
    h = math.sqrt(F[0] * F[0] + F[1] * F[1])
    h_max = F[2] * math.tan(lim[LIM_MAX_TILT])
    limited = limited | (h > h_max)
    scale = h_max / max(h, h_max)  # exactly 1 within the tilt bound
    F[0] *= scale
    F[1] *= scale
    # the position loop ends here: F_d is held between its steps (multirate, cascade.latch)
    v = np.empty(LATCH - 1)
    v[0], v[1], v[2], v[3] = F[0], F[1], F[2], select(limited, 1.0, 0.0)
    zn = np.empty(LATCH)
    held = latch(z, zn, v, cfg.every)
    F[0], F[1], F[2] = held[0], held[1], held[2]
    limited = held[3] > 0.5
    rotated = lim[LIM_YAW_COMP] > 0.0
    ax, ay, az = thrust_axis(X_hat, rotated)
    f = F[0] * ax + F[1] * ay + F[2] * az
    limited = limited | (f < 0.0) | (f > lim[LIM_U_MAX])
    f = min(max(f, 0.0), lim[LIM_U_MAX])
    if not rotated:  # the paper's plant: its thrust is Rz(-psi) R e3
        cs, sn = math.cos(X_hat[6]), math.sin(X_hat[6])
        F[0], F[1] = cs * F[0] - sn * F[1], sn * F[0] + cs * F[1]
    Rd = desired_rotation(F, ref[3, 0])
    R = rotation_matrix(X_hat[6], X_hat[8], X_hat[10])
    eR = attitude_error(Rd, R)
    eta_s = np.empty(3)
    eta_s[0], eta_s[1], eta_s[2] = X_hat[6], -X_hat[8], -X_hat[10]
    etad_s = np.empty(3)
    etad_s[0], etad_s[1], etad_s[2] = X_hat[7], -X_hat[9], -X_hat[11]
    W, wdot_terms = euler_rate_terms(eta_s, etad_s)
    # W_d = (0, 0, psi_d_dot) in the desired frame, seen in the body frame: R^T R_d W_d
    Wd = np.zeros(3)
    for k in range(3):
        for i in range(3):
            Wd[k] += R[i, k] * Rd[i, 2] * ref[3, 1]
    acc = np.empty(3)
    acc[0] = -cfg.kr[0] * eR[0] - cfg.kw[0] * (W[0] - Wd[0]) - (W[1] * Wd[2] - W[2] * Wd[1])
    acc[1] = -cfg.kr[1] * eR[1] - cfg.kw[1] * (W[1] - Wd[1]) - (W[2] * Wd[0] - W[0] * Wd[2])
    acc[2] = -cfg.kr[2] * eR[2] - cfg.kw[2] * (W[2] - Wd[2]) - (W[0] * Wd[1] - W[1] * Wd[0])
    for k in range(3):
        acc[k] -= wdot_terms[k]
    etadd_s = solve3(euler_rate_matrix(eta_s), acc)
    U = np.empty(4)
    U[0] = f
    U[1] = etadd_s[0] - d_hat[3]
    U[2] = -etadd_s[1] - d_hat[4]
    U[3] = -etadd_s[2] - d_hat[5]
    # the attitude reference in the paper's angles: R_d's (its yaw is psi_d only when level),
    # the rates from W_d, no acceleration
    att = np.zeros((3, 3))
    att[0, 0], att[0, 1] = math.atan2(Rd[1, 0], Rd[0, 0]), ref[3, 1]
    theta_s = -math.asin(max(-1.0, min(1.0, Rd[2, 0])))
    phi_s = math.atan2(Rd[2, 1], Rd[2, 2])
    att[1, 0], att[2, 0] = -theta_s, -phi_s
    eta_ds = np.empty(3)
    eta_ds[0], eta_ds[1], eta_ds[2] = att[0, 0], theta_s, phi_s
    Wdd = np.zeros(3)
    Wdd[2] = ref[3, 1]
    rates = solve3(euler_rate_matrix(eta_ds), Wdd)
    att[1, 1], att[2, 1] = -rates[1], -rates[2]
    return U, surfaces(X_hat, ref, att, cfg.lam), att, zn, limited


class SE3:
    """Geometric control on SE(3) (see the module docstring)."""

    Config = SE3Spec
    init = staticmethod(se3_init)
    step = staticmethod(se3_step)

    @staticmethod
    def record(spec: SE3Spec, ctx: BuildContext) -> SE3Config:
        p = ctx.p
        kp, kd = pd_gains(smc_poles(spec.match))
        body = list(BODY_CHANNELS)
        return SE3Config(gains_or(spec.kx, kp[0:3]), gains_or(spec.kv, kd[0:3]),
                         gains_or(spec.kr, kp[body]), gains_or(spec.kw, kd[body]),
                         np.array(spec.match.lambda_, dtype=float), spec.cascade(ctx).limits,
                         float(p[P_M]), float(p[P_G]), ctx.position_every)
