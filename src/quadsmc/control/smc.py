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
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field, model_validator

from quadsmc.components import BuildContext, ComponentSpec
from quadsmc.control.cascade import (
    LATCH,
    attitude_reference_into,
    controller_work,
    invert_acceleration,
    latched_command,
)
from quadsmc.control.command_filter import (
    command_filter_init,
    command_filter_matrices,
)
from quadsmc.ops import select
from quadsmc.params import P_B, P_WMAX

Gains = tuple[float, float, float, float, float, float]

SW_SIGN, SW_SAT, SW_TANH = 0, 1, 2
SWITCHING_CODES = {"sign": SW_SIGN, "sat": SW_SAT, "tanh": SW_TANH}



def switch(S: float, kind: int, width: float) -> float:
    """Switching function sw(S): sign (the paper's), sat(S / width) or tanh(S / width)."""
    if kind == SW_SIGN:
        return select(S > 0.0, 1.0, select(S < 0.0, -1.0, 0.0))
    if kind == SW_SAT:
        return min(max(S / width, -1.0), 1.0)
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
    S = np.empty(3)
    a = np.empty(3)
    u, theta_d, phi_d, limited = position_law_into(X, ref, k, q, lam, kind, width, limits, p,
                                                   d_hat, S, a)
    return u, theta_d, phi_d, S, a, limited


def position_law_into(X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray,
                      lam: np.ndarray, kind: int, width: float, limits: np.ndarray, p: np.ndarray,
                      d_hat: np.ndarray, S: np.ndarray, a: np.ndarray
                      ) -> tuple[float, float, float, bool]:
    """`position_law` writing S (3) and a (3): returns (u, theta_d, phi_d, limited)."""
    for i in range(3):
        a[i], S[i] = smc_channel(X[2 * i], X[2 * i + 1], ref[i, 0], ref[i, 1], ref[i, 2],
                                 k[i], q[i], lam[i], kind, width)
        a[i] -= d_hat[i]
    return invert_acceleration(a, X, limits, p)


def attitude_law(X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray, lam: np.ndarray,
                 kind: int, width: float, d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Attitude SMC (eq. 23 rows tau~_psi, tau~_theta, tau~_phi), corrected.

    ref is (3, >=3): rows psi, theta, phi; columns value, first, second derivative.
    Gains are the full 6-vectors; channels 3, 4, 5 are used; d_hat[3:6] is cancelled as in
    `position_law`. Returns (tau~[3], S[3]).
    """
    tau = np.empty(3)
    S = np.empty(3)
    attitude_law_into(X, ref, k, q, lam, kind, width, d_hat, tau, S)
    return tau, S


def attitude_law_into(X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray,
                      lam: np.ndarray, kind: int, width: float, d_hat: np.ndarray,
                      tau: np.ndarray, S: np.ndarray) -> None:
    """`attitude_law` written into tau (3) and S (3)."""
    for j in range(3):
        i = 3 + j
        tau[j], S[j] = smc_channel(X[6 + 2 * j], X[7 + 2 * j], ref[j, 0], ref[j, 1], ref[j, 2],
                                   k[i], q[i], lam[i], kind, width)
        tau[j] -= d_hat[i]


def controller_step(z: np.ndarray, X: np.ndarray, ref: np.ndarray, k: np.ndarray, q: np.ndarray,
                    lam: np.ndarray, kind: int, width: float, limits: np.ndarray, wn: float,
                    zeta: float, Ad: np.ndarray, Bd: np.ndarray, p: np.ndarray,
                    d_hat: np.ndarray, every: int = 1
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """The chained controller of Fig. 2: position SMC -> command filter -> attitude SMC.

    z: the command-filter state (4), then the position loop's latch (cascade.LATCH; `every`
    control steps per position step, cascade.latch); ref is the (4, >=3) reference for x, y,
    z, psi. Returns (U_cmd[4], S[6], attitude reference (3 x 3) for psi, theta, phi, new z,
    limited). S is the surfaces' value at this step, also between position steps
    (`controller_step_into`).
    """
    zn, U, S, att, a = np.empty(4 + LATCH), np.empty(4), np.empty(6), np.empty((3, 3)), np.empty(3)
    limited = controller_step_into(z, X, ref, k, q, lam, kind, width, limits, wn, zeta, Ad, Bd, p,
                                   d_hat, every, zn, U, S, att, a)
    return U, S, att, zn, limited


def controller_step_into(z: np.ndarray, X: np.ndarray, ref: np.ndarray, k: np.ndarray,
                         q: np.ndarray, lam: np.ndarray, kind: int, width: float,
                         limits: np.ndarray, wn: float, zeta: float, Ad: np.ndarray,
                         Bd: np.ndarray, p: np.ndarray, d_hat: np.ndarray, every: int,
                         zn: np.ndarray, U: np.ndarray, S: np.ndarray, att: np.ndarray,
                         a: np.ndarray) -> bool:
    """`controller_step` written into zn (the new z; not z), U (4), S (6) and att (3 x 3), with
    a (3) as scratch; returns limited."""
    u, theta_d, phi_d, limited = position_law_into(X, ref, k, q, lam, kind, width, limits, p,
                                                   d_hat, S[0:3], a)
    u, theta_d, phi_d, limited = latched_command(z, zn, u, theta_d, phi_d, limited, every)
    attitude_reference_into(z, ref, theta_d, phi_d, wn, zeta, Ad, Bd, att, zn)
    attitude_law_into(X, att, k, q, lam, kind, width, d_hat, U[1:4], S[3:6])
    U[0] = u
    return limited


class SMCSpec(ComponentSpec):
    """The scenario's [controller] section for the paper's SMC (kind = "smc", the default)."""

    kind: Literal["smc"] = Field("smc", description="the paper's sliding-mode controller")
    switching: Literal["sign", "sat", "tanh"] = Field(
        "sat", description="switching function sw(S): the paper's sign, sat or tanh")
    boundary_layer: float = Field(0.05, gt=0.0, le=100.0,
                                  description="width of sat / tanh [units of S]")
    k: Gains = Field((0.5, 0.5, 0.5, 1.0, 1.0, 1.0),
                     description="switching gains k_1..k_6 (x, y, z, psi, theta, phi) [m/s^2, rad/s^2]")
    q: Gains = Field((6.0, 6.0, 6.0, 20.0, 20.0, 20.0),
                     description="proportional reaching gains q_1..q_6 [1/s]")
    lambda_: Gains = Field((3.0, 3.0, 3.0, 20.0, 20.0, 20.0), alias="lambda",
                           description="sliding-surface slopes lambda_1..lambda_6 [1/s]")
    max_tilt: float = Field(0.6, gt=0.0, lt=1.5, description="bound on theta_d, phi_d [rad]")
    az_min: float = Field(1.0, gt=0.0, le=100.0,
                          description="floor on a_z + g in eq. 32, 33 and the thrust law [m/s^2]")
    cos_min: float = Field(0.5, gt=0.0, le=1.0,
                           description="floor on cos(theta) cos(phi) in the thrust law [-]")
    filter_wn: float = Field(20.0, gt=0.0, le=1e4,
                             description="command-filter natural frequency [rad/s]")
    filter_zeta: float = Field(1.0, gt=0.0, le=10.0, description="command-filter damping [-]")
    yaw_compensation: bool = Field(
        False, description="rotate u_x, u_y into the yaw frame before eq. 32, 33 (for a plant whose "
        "thrust direction depends on yaw, e.g. the rigid body)")

    @model_validator(mode="after")
    def _gains(self) -> SMCSpec:
        for name in ("k", "q", "lambda_"):
            if any(v < 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name.rstrip('_')}: gains must be >= 0")
        if any(v <= 0.0 for v in self.lambda_):
            raise ValueError("lambda: sliding-surface slopes must be > 0")
        return self


class SMCConfig(NamedTuple):
    """The SMC's configuration record (what `controller_step` reads besides its state)."""

    k: np.ndarray
    q: np.ndarray
    lam: np.ndarray
    kind: int          # SW_SIGN, SW_SAT or SW_TANH
    width: float
    limits: np.ndarray  # [max_tilt, az_min, cos_min, u_max, yaw compensation 0/1]
    wn: float
    zeta: float
    Ad: np.ndarray
    Bd: np.ndarray
    p: np.ndarray       # the nominal vehicle
    every: int = 1      # the position loop's period in control steps (cascade.latch)


def smc_config(k: np.ndarray, q: np.ndarray, lam: np.ndarray, p: np.ndarray, dt: float,
               switching: str = "sat", width: float = 0.05, max_tilt: float = 0.6,
               az_min: float = 1.0, cos_min: float = 0.5, u_max: float = math.inf,
               filter_wn: float = 20.0, filter_zeta: float = 1.0,
               yaw_compensation: bool = False, position_every: int = 1) -> SMCConfig:
    """The record from readable settings (dt: the control period, for the command filter;
    position_every: the position loop's period in control steps)."""
    if switching not in SWITCHING_CODES:
        raise ValueError(f"switching: must be one of {sorted(SWITCHING_CODES)}, got {switching!r}")
    Ad, Bd = command_filter_matrices(float(filter_wn), float(filter_zeta), dt)
    gains = tuple(np.array(v, dtype=float).reshape(6) for v in (k, q, lam))
    return SMCConfig(*gains, SWITCHING_CODES[switching], float(width),
                     np.array([max_tilt, az_min, cos_min, u_max, float(yaw_compensation)]),
                     float(filter_wn), float(filter_zeta), Ad, Bd, np.asarray(p, dtype=float),
                     int(position_every))


def smc_init(cfg: SMCConfig, X_hat: np.ndarray) -> np.ndarray:
    """Command filter at rest on the estimated pitch and roll; the position loop's latch open."""
    z = np.zeros(4 + LATCH)
    z[0:4] = command_filter_init(X_hat[8], X_hat[10])
    return z


def smc_step(cfg: SMCConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
             d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step of the chained SMC (`controller_step`)."""
    return controller_step(z, X_hat, ref, cfg.k, cfg.q, cfg.lam, cfg.kind, cfg.width, cfg.limits,
                           cfg.wn, cfg.zeta, cfg.Ad, cfg.Bd, cfg.p, d_hat, cfg.every)


def smc_step_into(cfg: SMCConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
                  d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray, S: np.ndarray,
                  att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`smc_step` written into zn (returned), U, S and att (`controller_step_into`); work:
    cascade.controller_work's scratch."""
    limited = controller_step_into(z, X_hat, ref, cfg.k, cfg.q, cfg.lam, cfg.kind, cfg.width,
                                   cfg.limits, cfg.wn, cfg.zeta, cfg.Ad, cfg.Bd, cfg.p, d_hat,
                                   cfg.every, zn, U, S, att, work[0:3])
    return zn, limited


class SMC:
    """The paper's sliding-mode controller as a component (see components.py).

    Laws: eq. 23, 25, 32, 33 as corrected in this module's docstring, chained through the
    command filter (control/command_filter.py). State z: the command filter's [theta_c,
    thetad_c, phi_c, phid_c], then the position loop's latch (control/cascade.py).
    """

    Config = SMCSpec
    init = staticmethod(smc_init)
    step = staticmethod(smc_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(smc_step_into)

    @staticmethod
    def record(spec: SMCSpec, ctx: BuildContext) -> SMCConfig:
        u_max = 4.0 * ctx.p[P_B] * ctx.p[P_WMAX] ** 2
        return smc_config(spec.k, spec.q, spec.lambda_, ctx.p, ctx.control_dt, spec.switching,
                          spec.boundary_layer, spec.max_tilt, spec.az_min, spec.cos_min, u_max,
                          spec.filter_wn, spec.filter_zeta, spec.yaw_compensation,
                          ctx.position_every)
