"""Super-twisting sliding mode (Levant's second-order SMC), the chattering-free SMC.

Sources: A. Levant, "Sliding order and sliding accuracy in sliding mode control", Int. J.
Control 58(6), 1993 (the super-twisting algorithm); J. A. Moreno and M. Osorio, "Strict
Lyapunov functions for the super-twisting algorithm", IEEE TAC 57(4), 2012 (the gain
condition, and the linear term of the generalised algorithm). Per channel, on the paper's
surface S = ed + lambda e (eq. 25) and its cascade (control/cascade.py):

    a_i = rdd - lambda ed - alpha |S|^(1/2) sw(S) - q S + v - d_hat_i,   vdot = -beta sw(S)

with sw = sign, Levant's algorithm: the control is continuous in S (the discontinuity is
integrated), so S and Sdot reach zero in finite time without the chattering of a first-order
sign(S). Sampled at the control period (v by explicit Euler), the |S|^(1/2) sign(S) term still
switches at the sampling rate, with an amplitude of order alpha sqrt(beta) dt; so sw is the
switching function of the SMC it is matched to (`match.switching`): sign gives Levant's
algorithm, sat or tanh the same boundary layer as the SMC (finite-time reaching of the layer,
then a continuous law inside it). Default gains: the fair rule (fair.sta_gains): alpha sqrt(width) = k,
beta = 1.1 (alpha / 1.5)^2, q and lambda the matched SMC's. State: [command filter (4), v (6)].
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field

from quadsmc.components import BuildContext
from quadsmc.control.cascade import (
    LATCH,
    CascadeConfig,
    controller_work,
    filter_at_rest,
    step_outputs,
    thrust_and_attitude_reference_into,
)
from quadsmc.control.fair import BaselineSpec, Gains, gains_or, sta_gains
from quadsmc.control.smc import SWITCHING_CODES, switch


class STASpec(BaselineSpec):
    kind: Literal["sta"] = Field("sta", description="super-twisting (Levant) second-order SMC")
    alpha: Gains | None = Field(None, description="square-root gains [m^0.5/s^1.5, ...] (default: fair rule)")
    beta: Gains | None = Field(None, description="integral gains [m/s^3, rad/s^3] (default: fair rule)")
    q: Gains | None = Field(None, description="linear gains [1/s] (default: the matched SMC's q; "
                            "0 for Levant's original algorithm)")


class STAConfig(NamedTuple):
    alpha: np.ndarray
    beta: np.ndarray
    q: np.ndarray
    lam: np.ndarray
    dt: float
    kind: int    # the matched SMC's switching function (SW_SIGN: Levant's algorithm)
    width: float
    cas: CascadeConfig


def sta_channel(x: float, xd: float, r: float, rd: float, rdd: float, lam: float, alpha: float,
                beta: float, q: float, v: float, dt: float, kind: int, width: float
                ) -> tuple[float, float, float]:
    """One channel: (commanded second derivative, S, new v); sw = switch(S, kind, width)."""
    e, ed = x - r, xd - rd
    S = ed + lam * e
    sw = switch(S, kind, width)
    a = rdd - lam * ed - alpha * math.sqrt(abs(S)) * sw - q * S + v
    return a, S, v - beta * sw * dt


def sta_init(cfg: STAConfig, X_hat: np.ndarray) -> np.ndarray:
    return filter_at_rest(X_hat, 10)


def sta_step(cfg: STAConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
             d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step (`sta_step_into`)."""
    U, S, att, zn, work = step_outputs(10 + LATCH)
    zn, limited = sta_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att, work)
    return U, S, att, zn, limited


def sta_step_into(cfg: STAConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
                  d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray, S: np.ndarray,
                  att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`sta_step` written into zn (returned; not z), U, S and att."""
    a = work[0:3]
    for i in range(3):
        a[i], S[i], zn[4 + i] = sta_channel(X_hat[2 * i], X_hat[2 * i + 1], ref[i, 0], ref[i, 1],
                                            ref[i, 2], cfg.lam[i], cfg.alpha[i], cfg.beta[i],
                                            cfg.q[i], z[4 + i], cfg.dt, cfg.kind, cfg.width)
        a[i] -= d_hat[i]
    limited = thrust_and_attitude_reference_into(a, z, zn, X_hat, ref, cfg.cas, U, att)
    for j in range(3):
        i = 3 + j
        U[1 + j], S[i], zn[4 + i] = sta_channel(X_hat[6 + 2 * j], X_hat[7 + 2 * j], att[j, 0],
                                                att[j, 1], att[j, 2], cfg.lam[i], cfg.alpha[i],
                                                cfg.beta[i], cfg.q[i], z[4 + i], cfg.dt, cfg.kind,
                                                cfg.width)
        U[1 + j] -= d_hat[i]
    return zn, limited


class STA:
    """Super-twisting SMC (see the module docstring)."""

    Config = STASpec
    init = staticmethod(sta_init)
    step = staticmethod(sta_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(sta_step_into)

    @staticmethod
    def record(spec: STASpec, ctx: BuildContext) -> STAConfig:
        alpha, beta, q = sta_gains(spec.match)
        m = spec.match
        return STAConfig(gains_or(spec.alpha, alpha), gains_or(spec.beta, beta), gains_or(spec.q, q),
                         np.array(m.lambda_, dtype=float), ctx.control_dt, SWITCHING_CODES[m.switching],
                         float(m.boundary_layer), spec.cascade(ctx))
