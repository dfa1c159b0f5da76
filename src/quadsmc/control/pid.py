"""Cascaded PID as PX4's multicopter controllers run it: position P -> velocity PI(D) ->
acceleration, inverted to thrust and tilt; angle P -> rate PI(D) -> angular acceleration.

Source: PX4 Autopilot, mc_pos_control (PositionControl: P on position, PID on velocity) and
mc_att_control / mc_rate_control (P on attitude, PID on body rates), with anti-windup by
clamping the integrators and freezing the translational ones while a bound is active. Here on
eq. 14's channels, the derivative terms of the rate and velocity loops set to zero (no
acceleration estimate; PX4's defaults make them small). Law, per channel (e = x - r):

    v_sp = rd - kp e,   ev = v_sp - xd,   a_i = rdd + kv ev + ki I - d_hat_i,
    then I += ev dt (clamped to |ki I| <= i_limit)

for x, y, z (then cascade.invert_acceleration) and the same for psi, theta, phi against the
command-filtered attitude reference. On the nominal model each channel's error obeys
s^3 + kv s^2 + (kv kp + ki) s + ki kp = 0. Default gains: the fair rule (fair.pid_gains), the
SMC's poles -lambda, -c plus an integrator pole. State: [command filter (4), integrals (6),
whether a bound was active at the last step].
"""

from __future__ import annotations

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
    surfaces_into,
    thrust_and_attitude_reference_into,
)
from quadsmc.control.fair import BaselineSpec, Gains, gains_or, pid_gains, smc_poles
from quadsmc.ops import select


class PIDSpec(BaselineSpec):
    kind: Literal["pid"] = Field("pid", description="cascaded PID (PX4's structure)")
    kp: Gains | None = Field(None, description="outer P gains per channel [1/s] (default: fair rule)")
    kv: Gains | None = Field(None, description="inner P gains on the rate error [1/s] (default: fair rule)")
    ki: Gains | None = Field(None, description="inner I gains [1/s^2] (default: fair rule)")
    i_limit: Gains = Field((2.0, 2.0, 3.0, 10.0, 10.0, 10.0),
                           description="bound on |ki I| per channel [m/s^2, rad/s^2] (anti-windup)")


class PIDConfig(NamedTuple):
    kp: np.ndarray
    kv: np.ndarray
    ki: np.ndarray
    i_limit: np.ndarray
    dt: float
    lam: np.ndarray
    cas: CascadeConfig


def pid_channel(x: float, xd: float, r: float, rd: float, rdd: float, kp: float, kv: float,
                ki: float, integral: float, dt: float, i_limit: float, freeze: bool
                ) -> tuple[float, float]:
    """One channel: (commanded second derivative, the integral for the next step). The output
    uses the integral so far and the integral is advanced after it, as PX4's loops do."""
    ev = rd - kp * (x - r) - xd
    out = rdd + kv * ev + ki * integral
    integral = select(freeze, integral, integral + ev * dt)
    if ki > 0.0:
        bound = i_limit / ki
        integral = max(-bound, min(bound, integral))
    return out, integral


def pid_init(cfg: PIDConfig, X_hat: np.ndarray) -> np.ndarray:
    return filter_at_rest(X_hat, 11)


def pid_step(cfg: PIDConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
             d_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """One control step (`pid_step_into`)."""
    U, S, att, zn, work = step_outputs(11 + LATCH)
    zn, limited = pid_step_into(cfg, z, t, X_hat, ref, d_hat, zn, U, S, att, work)
    return U, S, att, zn, limited


def pid_step_into(cfg: PIDConfig, z: np.ndarray, t: float, X_hat: np.ndarray, ref: np.ndarray,
                  d_hat: np.ndarray, zn: np.ndarray, U: np.ndarray, S: np.ndarray,
                  att: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, bool]:
    """`pid_step` written into zn (returned; not z), U, S and att."""
    a = work[0:3]
    freeze = z[10] > 0.0  # a bound was active at the previous step: hold the translational integrals
    for i in range(3):
        a[i], zn[4 + i] = pid_channel(X_hat[2 * i], X_hat[2 * i + 1], ref[i, 0], ref[i, 1],
                                      ref[i, 2], cfg.kp[i], cfg.kv[i], cfg.ki[i], z[4 + i], cfg.dt,
                                      cfg.i_limit[i], freeze)
        a[i] -= d_hat[i]
    limited = thrust_and_attitude_reference_into(a, z, zn, X_hat, ref, cfg.cas, U, att)
    for j in range(3):
        U[1 + j], zn[7 + j] = pid_channel(X_hat[6 + 2 * j], X_hat[7 + 2 * j], att[j, 0], att[j, 1],
                                          att[j, 2], cfg.kp[3 + j], cfg.kv[3 + j], cfg.ki[3 + j],
                                          z[7 + j], cfg.dt, cfg.i_limit[3 + j], False)
        U[1 + j] -= d_hat[3 + j]
    zn[10] = select(limited, 1.0, 0.0)
    surfaces_into(X_hat, ref, att, cfg.lam, S)
    return zn, limited


class PID:
    """Cascaded PID (see the module docstring)."""

    Config = PIDSpec
    init = staticmethod(pid_init)
    step = staticmethod(pid_step)
    work = staticmethod(controller_work)
    step_into = staticmethod(pid_step_into)

    @staticmethod
    def record(spec: PIDSpec, ctx: BuildContext) -> PIDConfig:
        kp, kv, ki = pid_gains(smc_poles(spec.match))
        return PIDConfig(gains_or(spec.kp, kp), gains_or(spec.kv, kv), gains_or(spec.ki, ki),
                         np.array(spec.i_limit, dtype=float), ctx.control_dt,
                         np.array(spec.match.lambda_, dtype=float), spec.cascade(ctx))
