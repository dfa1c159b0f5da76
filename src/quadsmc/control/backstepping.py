"""Backstepping: Bouabdallah and Siegwart, "Backstepping and sliding-mode techniques applied
to an indoor micro quadrotor", IEEE ICRA 2005, per channel on eq. 14's double integrators.

Law, per channel with z1 = r - x and the virtual control's error z2 = xd - rd - a1 z1
(their eq. for the attitude subsystem, here also for the translational one before the
inversion of control/cascade.py):

    a_i = z1 + rdd_i - a1_i (z2 + a1_i z1) - a2_i z2 - d_hat_i

so that V = (z1^2 + z2^2) / 2 has Vdot = -a1 z1^2 - a2 z2^2 < 0; the error system has the
characteristic polynomial s^2 + (a1 + a2) s + (a1 a2 + 1). Default gains: the fair rule
(fair.py), matched to the SMC's linearised poles. State: the command filter's.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field

from quadsmc.components import BuildContext
from quadsmc.control.cascade import (
    CascadeConfig,
    controller_work,
    filter_at_rest,
    step_outputs,
    surfaces_into,
    thrust_and_attitude_reference_into,
)
from quadsmc.control.fair import BaselineSpec, Gains, backstepping_gains, gains_or, smc_poles


class BacksteppingSpec(BaselineSpec):
    kind: Literal["backstepping"] = Field("backstepping", description="Bouabdallah & Siegwart 2005")
    alpha1: Gains | None = Field(None, description="first-step gains per channel [1/s] (default: fair rule)")
    alpha2: Gains | None = Field(None, description="second-step gains per channel [1/s] (default: fair rule)")


class BacksteppingConfig(NamedTuple):
    a1: np.ndarray
    a2: np.ndarray
    lam: np.ndarray
    cas: CascadeConfig


def backstepping_channel(x: float, xd: float, r: float, rd: float, rdd: float, a1: float,
                         a2: float) -> float:
    """The commanded second derivative of one channel (module docstring)."""
    z1 = r - x
    z2 = xd - rd - a1 * z1
    return z1 + rdd - a1 * (z2 + a1 * z1) - a2 * z2


def bs_init(cfg: BacksteppingConfig, X_hat: np.ndarray) -> np.ndarray:
    return filter_at_rest(X_hat, 4)


def bs_step(cfg: BacksteppingConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
            d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step (`bs_step_into`)."""
    U, S, att, zn, work = step_outputs(z.size)
    zn, limited = bs_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att, work)
    return U, S, att, zn, limited


def bs_step_into(cfg: BacksteppingConfig, z: np.ndarray, t: float, X_hat: np.ndarray,
                 ref: np.ndarray, d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray,
                 S: np.ndarray, att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`bs_step` written into zn (returned; not z), U, S and att."""
    a = work[0:3]
    for i in range(3):
        a[i] = backstepping_channel(X_hat[2 * i], X_hat[2 * i + 1], ref[i, 0], ref[i, 1], ref[i, 2],
                                    cfg.a1[i], cfg.a2[i]) - d_hat[i]
    limited = thrust_and_attitude_reference_into(a, z, zn, X_hat, ref, cfg.cas, U, att)
    for j in range(3):
        U[1 + j] = backstepping_channel(X_hat[6 + 2 * j], X_hat[7 + 2 * j], att[j, 0], att[j, 1],
                                        att[j, 2], cfg.a1[3 + j], cfg.a2[3 + j]) - d_hat[3 + j]
    surfaces_into(X_hat, ref, att, cfg.lam, S)
    return zn, limited


class Backstepping:
    """Backstepping (see the module docstring)."""

    Config = BacksteppingSpec
    init = staticmethod(bs_init)
    step = staticmethod(bs_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(bs_step_into)

    @staticmethod
    def record(spec: BacksteppingSpec, ctx: BuildContext) -> BacksteppingConfig:
        a1, a2 = backstepping_gains(smc_poles(spec.match))
        return BacksteppingConfig(gains_or(spec.alpha1, a1), gains_or(spec.alpha2, a2),
                                  np.array(spec.match.lambda_, dtype=float), spec.cascade(ctx))
