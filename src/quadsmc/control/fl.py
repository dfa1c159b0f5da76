"""Feedback linearisation + PD: the SMC's cascade with its switching law replaced by a PD.

Source: the standard exact (input-output) linearisation of the quadrotor's translational
dynamics with outer-loop PD, e.g. Mistler, Benallegue and M'Sirdi, "Exact linearization and
noninteracting control of a 4 rotors helicopter via dynamic feedback", IEEE RO-MAN 2001; here
on eq. 14 with the inversion of control/cascade.py. Law, per channel (e = x - r):

    a_i   = rdd_i - kd_i ed_i - kp_i e_i - d_hat_i                  i = x, y, z
    (u, theta_d, phi_d) = eq. 32, 33 inverted (cascade.invert_acceleration)
    tau_j = etadd_d,j - kd_j ed_j - kp_j e_j - d_hat_j              j = psi, theta, phi

with the attitude reference from the command filter. On the nominal model each channel's
error obeys edd + kd ed + kp e = 0. Default gains: the fair rule (fair.py), kp = lambda c,
kd = lambda + c, the SMC's linearised poles. State: the command filter's.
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
from quadsmc.control.fair import BaselineSpec, Gains, gains_or, pd_gains, smc_poles


class FLSpec(BaselineSpec):
    kind: Literal["fl"] = Field("fl", description="feedback linearisation + PD")
    kp: Gains | None = Field(None, description="proportional gains per channel [1/s^2] "
                             "(default: the fair rule, lambda c)")
    kd: Gains | None = Field(None, description="derivative gains per channel [1/s] "
                             "(default: the fair rule, lambda + c)")


class FLConfig(NamedTuple):
    kp: np.ndarray
    kd: np.ndarray
    lam: np.ndarray  # the matched SMC's, for the reported S
    cas: CascadeConfig


def fl_init(cfg: FLConfig, X_hat: np.ndarray) -> np.ndarray:
    return filter_at_rest(X_hat, 4)


def fl_step(cfg: FLConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
            d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step (`fl_step_into`)."""
    U, S, att, zn, work = step_outputs(z.size)
    zn, limited = fl_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att, work)
    return U, S, att, zn, limited


def fl_step_into(cfg: FLConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
                 d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray, S: np.ndarray,
                 att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`fl_step` written into zn (returned; not z), U, S and att."""
    a = work[0:3]
    for i in range(3):
        e, ed = X_hat[2 * i] - ref[i, 0], X_hat[2 * i + 1] - ref[i, 1]
        a[i] = ref[i, 2] - cfg.kd[i] * ed - cfg.kp[i] * e - d_hat[i]
    limited = thrust_and_attitude_reference_into(a, z, zn, X_hat, ref, cfg.cas, U, att)
    for j in range(3):
        e, ed = X_hat[6 + 2 * j] - att[j, 0], X_hat[7 + 2 * j] - att[j, 1]
        U[1 + j] = att[j, 2] - cfg.kd[3 + j] * ed - cfg.kp[3 + j] * e - d_hat[3 + j]
    surfaces_into(X_hat, ref, att, cfg.lam, S)
    return zn, limited


class FL:
    """Feedback linearisation + PD (see the module docstring)."""

    Config = FLSpec
    init = staticmethod(fl_init)
    step = staticmethod(fl_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(fl_step_into)

    @staticmethod
    def record(spec: FLSpec, ctx: BuildContext) -> FLConfig:
        kp, kd = pd_gains(smc_poles(spec.match))
        return FLConfig(gains_or(spec.kp, kp), gains_or(spec.kd, kd),
                        np.array(spec.match.lambda_, dtype=float), spec.cascade(ctx))
