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
    controller_work,
    latch_into,
    step_outputs,
    surfaces_into,
)
from quadsmc.control.fair import BaselineSpec, gains_or, pd_gains, smc_poles
from quadsmc.linalg import solve3_entries
from quadsmc.model import euler_rate_entries, euler_rate_matrix_entries, thrust_axis
from quadsmc.ops import select
from quadsmc.params import P_G, P_M
from quadsmc.rigid_body import rotation_entries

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
    """R_d = [b1_d b2_d b3_d] for the thrust direction F (nonzero) and the heading psi_d
    (`desired_rotation_entries`)."""
    Rd = np.empty((3, 3))
    (Rd[0, 0], Rd[0, 1], Rd[0, 2], Rd[1, 0], Rd[1, 1], Rd[1, 2],
     Rd[2, 0], Rd[2, 1], Rd[2, 2]) = desired_rotation_entries(F[0], F[1], F[2], psi_d)
    return Rd


def desired_rotation_entries(f0: float, f1: float, f2: float, psi_d: float) -> tuple[float, ...]:
    """`desired_rotation` row by row (9 values)."""
    n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    b30, b31, b32 = f0 / n, f1 / n, f2 / n
    c1, s1 = math.cos(psi_d), math.sin(psi_d)
    # b3 x (c1, s1, 0)
    b20, b21, b22 = -b32 * s1, b32 * c1, b30 * s1 - b31 * c1
    n2 = math.sqrt(b20 * b20 + b21 * b21 + b22 * b22)
    b20, b21, b22 = b20 / n2, b21 / n2, b22 / n2
    return (b21 * b32 - b22 * b31, b20, b30,
            b22 * b30 - b20 * b32, b21, b31,
            b20 * b31 - b21 * b30, b22, b32)


def attitude_error(Rd: np.ndarray, R: np.ndarray) -> np.ndarray:
    """e_R = vee(R_d^T R - R^T R_d) / 2 (Lee et al. eq. 10) (`attitude_error_entries`)."""
    eR = np.empty(3)
    eR[0], eR[1], eR[2] = attitude_error_entries(
        (Rd[0, 0], Rd[0, 1], Rd[0, 2], Rd[1, 0], Rd[1, 1], Rd[1, 2], Rd[2, 0], Rd[2, 1], Rd[2, 2]),
        (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]))
    return eR


def _rdt_r(Rd: tuple, R: tuple, i: int, j: int) -> float:
    """(R_d^T R)[i, j], summed from zero in order of k."""
    return 0.0 + Rd[i] * R[j] + Rd[3 + i] * R[3 + j] + Rd[6 + i] * R[6 + j]


def attitude_error_entries(Rd: tuple, R: tuple) -> tuple[float, float, float]:
    """`attitude_error` for R_d and R given row by row (9 values each)."""
    return (0.5 * (_rdt_r(Rd, R, 2, 1) - _rdt_r(Rd, R, 1, 2)),
            0.5 * (_rdt_r(Rd, R, 0, 2) - _rdt_r(Rd, R, 2, 0)),
            0.5 * (_rdt_r(Rd, R, 1, 0) - _rdt_r(Rd, R, 0, 1)))


def se3_step(cfg: SE3Config, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
             d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step (`se3_step_into`)."""
    U, S, att, zn, work = step_outputs(LATCH)
    zn, limited = se3_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att, work)
    return U, S, att, zn, limited


def se3_step_into(cfg: SE3Config, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
                  d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray, S: np.ndarray,
                  att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`se3_step` written into zn (returned; not z: the latch), U, S and att."""
    m, g, lim = cfg.m, cfg.g, cfg.limits
    limited = False
    F = work[0:3]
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
    bn = zn.size - LATCH
    zn[bn + 1], zn[bn + 2], zn[bn + 3], zn[bn + 4] = F[0], F[1], F[2], select(limited, 1.0, 0.0)
    latch_into(z, zn, cfg.every)
    F[0], F[1], F[2] = zn[bn + 1], zn[bn + 2], zn[bn + 3]
    limited = zn[bn + 4] > 0.5
    rotated = lim[LIM_YAW_COMP] > 0.0
    ax, ay, az = thrust_axis(X_hat, rotated)
    f = F[0] * ax + F[1] * ay + F[2] * az
    limited = limited | (f < 0.0) | (f > lim[LIM_U_MAX])
    f = min(max(f, 0.0), lim[LIM_U_MAX])
    if not rotated:  # the paper's plant: its thrust is Rz(-psi) R e3
        cs, sn = math.cos(X_hat[6]), math.sin(X_hat[6])
        F[0], F[1] = cs * F[0] - sn * F[1], sn * F[0] + cs * F[1]
    Rd = desired_rotation_entries(F[0], F[1], F[2], ref[3, 0])
    R = rotation_entries(X_hat[6], X_hat[8], X_hat[10])
    eR0, eR1, eR2 = attitude_error_entries(Rd, R)
    # body rates and Wdot etad in the standard angles eta_s = (psi, -theta, -phi)
    W0, W1, W2, wt0, wt1, wt2 = euler_rate_entries(-X_hat[8], -X_hat[10], X_hat[7], -X_hat[9],
                                                   -X_hat[11])
    # W_d = (0, 0, psi_d_dot) in the desired frame, seen in the body frame: R^T R_d W_d
    r = ref[3, 1]
    Wd0 = 0.0 + R[0] * Rd[2] * r + R[3] * Rd[5] * r + R[6] * Rd[8] * r
    Wd1 = 0.0 + R[1] * Rd[2] * r + R[4] * Rd[5] * r + R[7] * Rd[8] * r
    Wd2 = 0.0 + R[2] * Rd[2] * r + R[5] * Rd[5] * r + R[8] * Rd[8] * r
    acc0 = -cfg.kr[0] * eR0 - cfg.kw[0] * (W0 - Wd0) - (W1 * Wd2 - W2 * Wd1) - wt0
    acc1 = -cfg.kr[1] * eR1 - cfg.kw[1] * (W1 - Wd1) - (W2 * Wd0 - W0 * Wd2) - wt1
    acc2 = -cfg.kr[2] * eR2 - cfg.kw[2] * (W2 - Wd2) - (W0 * Wd1 - W1 * Wd0) - wt2
    w00, w01, w02, w10, w11, w12, w20, w21, w22 = euler_rate_matrix_entries(-X_hat[8], -X_hat[10])
    e0, e1, e2 = solve3_entries(w00, w01, w02, w10, w11, w12, w20, w21, w22, acc0, acc1, acc2)
    U[0] = f
    U[1] = e0 - d_hat[3]
    U[2] = -e1 - d_hat[4]
    U[3] = -e2 - d_hat[5]
    # the attitude reference in the paper's angles: R_d's (its yaw is psi_d only when level),
    # the rates from W_d, no acceleration
    for i in range(3):
        for j in range(3):
            att[i, j] = 0.0
    att[0, 0], att[0, 1] = math.atan2(Rd[3], Rd[0]), ref[3, 1]
    theta_s = -math.asin(max(-1.0, min(1.0, Rd[6])))
    phi_s = math.atan2(Rd[7], Rd[8])
    att[1, 0], att[2, 0] = -theta_s, -phi_s
    w00, w01, w02, w10, w11, w12, w20, w21, w22 = euler_rate_matrix_entries(theta_s, phi_s)
    _, rate1, rate2 = solve3_entries(w00, w01, w02, w10, w11, w12, w20, w21, w22, 0.0, 0.0,
                                     ref[3, 1])
    att[1, 1], att[2, 1] = -rate1, -rate2
    surfaces_into(X_hat, ref, att, cfg.lam, S)
    return zn, limited


class SE3:
    """Geometric control on SE(3) (see the module docstring)."""

    Config = SE3Spec
    init = staticmethod(se3_init)
    step = staticmethod(se3_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(se3_step_into)

    @staticmethod
    def record(spec: SE3Spec, ctx: BuildContext) -> SE3Config:
        p = ctx.p
        kp, kd = pd_gains(smc_poles(spec.match))
        body = list(BODY_CHANNELS)
        return SE3Config(gains_or(spec.kx, kp[0:3]), gains_or(spec.kv, kd[0:3]),
                         gains_or(spec.kr, kp[body]), gains_or(spec.kw, kd[body]),
                         np.array(spec.match.lambda_, dtype=float), spec.cascade(ctx).limits,
                         float(p[P_M]), float(p[P_G]), ctx.position_every)
