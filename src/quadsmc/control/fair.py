"""Fair gains: every baseline gets the closed-loop bandwidth of the SMC it is compared with.

The rule. Inside its boundary layer (|S| <= width) the SMC's switching term is linear,
sat(S / width) = S / width (and tanh(S / width) has the same slope at 0), so per channel i on
the nominal model (eq. 23, 25) its error e = x - r obeys

    S = ed + lambda e,   Sdot = -(q + k / width) S   =>   edd + (lambda + c) ed + lambda c e = 0,
    c = q + k / width,

a PD with closed-loop poles -lambda and -c. `smc_poles` gives (lambda_i, c_i) for the six
channels (x, y, z, psi, theta, phi); each baseline places its linearised poles there:

- PD on the feedback-linearised model: kp = lambda c, kd = lambda + c (`pd_gains`);
- backstepping: the error system has the poles of s^2 + (a1 + a2) s + (a1 a2 + 1), so
  a1 + a2 = lambda + c and a1 a2 = lambda c - 1 (`backstepping_gains`);
- cascaded P / PI (position P -> velocity PI, angle P -> rate PI): the poles -lambda, -c and
  an integrator pole -rho, rho = `INTEGRATOR_RATIO` min(lambda, c) (`pid_gains`);
- LQR: one weight per decoupled chain of the hover linearisation, bisected so that the
  chain's slowest closed-loop pole is the SMC channel's slowest, min(lambda, c) (lqr.py);
- super-twisting: its linear term is the SMC's q, and its square-root term gives at |S| = width
  the SMC's switching action k: alpha sqrt(width) = k (sta.py).

A scenario can give any baseline's gains explicitly instead; the rule is what `compare` uses
by default, and the gains it produced are printed with the comparison.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from quadsmc.components import BuildContext, ComponentSpec
from quadsmc.control.cascade import CascadeConfig, cascade_config
from quadsmc.control.smc import SMCSpec

Gains = tuple[float, float, float, float, float, float]

INTEGRATOR_RATIO = 0.25


def smc_poles(spec: SMCSpec) -> np.ndarray:
    """(6, 2): the magnitudes (lambda_i, q_i + k_i / width) of each channel's poles."""
    lam = np.array(spec.lambda_, dtype=float)
    c = np.array(spec.q, dtype=float) + np.array(spec.k, dtype=float) / spec.boundary_layer
    return np.column_stack([lam, c])


def pd_gains(poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(kp, kd) per channel placing the poles -p1, -p2: s^2 + kd s + kp."""
    return poles[:, 0] * poles[:, 1], poles[:, 0] + poles[:, 1]


def backstepping_gains(poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(alpha1, alpha2) per channel: alpha1 + alpha2 = p1 + p2, alpha1 alpha2 = p1 p2 - 1."""
    s, prod = poles.sum(axis=1), poles.prod(axis=1) - 1.0
    if np.any(prod <= 0.0):
        raise ValueError("backstepping: the matched poles need lambda c > 1 on every channel")
    root = np.sqrt(np.maximum(s * s - 4.0 * prod, 0.0))
    return 0.5 * (s + root), 0.5 * (s - root)


def pid_gains(poles: np.ndarray, ratio: float = INTEGRATOR_RATIO
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kp, kv, ki) per channel of the cascade v_sp = rd - kp e, a = rdd + kv ev + ki int(ev),
    ev = v_sp - v, whose error obeys s^3 + kv s^2 + (kv kp + ki) s + ki kp = 0: matched to
    (s + p1)(s + p2)(s + rho), rho = ratio min(p1, p2). kp is the larger root of
    kv kp^2 - B kp + C = 0 (B = p1 p2 + rho (p1 + p2), C = p1 p2 rho), ki = C / kp."""
    kp = np.empty(len(poles))
    kv = np.empty(len(poles))
    ki = np.empty(len(poles))
    for i, (p1, p2) in enumerate(poles):
        rho = ratio * min(p1, p2)
        kv[i] = p1 + p2 + rho
        B, C = p1 * p2 + rho * (p1 + p2), p1 * p2 * rho
        disc = B * B - 4.0 * kv[i] * C
        if disc < 0.0:
            raise ValueError(f"pid: no real gains place channel {i}'s poles (ratio {ratio})")
        kp[i] = (B + math.sqrt(disc)) / (2.0 * kv[i])
        ki[i] = C / kp[i]
    return kp, kv, ki


def sta_gains(spec: SMCSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(alpha, beta, q) per channel: alpha sqrt(width) = k, beta = 1.1 (alpha / 1.5)^2 (the
    ratio of Moreno and Osorio's sufficient condition alpha = 1.5 sqrt(L), beta = 1.1 L), and
    the SMC's linear gain q."""
    alpha = np.array(spec.k, dtype=float) / math.sqrt(spec.boundary_layer)
    return alpha, 1.1 * (alpha / 1.5) ** 2, np.array(spec.q, dtype=float)


class BaselineSpec(ComponentSpec):
    """What every baseline's section has: the SMC it is matched to. Its cascade settings
    (max_tilt, az_min, cos_min, the command filter, yaw compensation) are the SMC's too, so
    that the comparison changes the law and nothing else."""

    match: SMCSpec = Field(default_factory=SMCSpec,
                           description="the SMC whose bounds, command filter and linearised poles "
                           "this controller takes (the fair-gain rule; gains given here override)")

    def cascade(self, ctx: BuildContext) -> CascadeConfig:
        m = self.match
        return cascade_config(ctx.p, ctx.control_dt, m.max_tilt, m.az_min, m.cos_min, m.filter_wn,
                              m.filter_zeta, m.yaw_compensation, ctx.position_every)


def gains_or(given: tuple[float, ...] | None, matched: np.ndarray) -> np.ndarray:
    """The gains a scenario gives, or the ones the rule matched."""
    return np.array(given, dtype=float) if given is not None else np.asarray(matched, dtype=float)
