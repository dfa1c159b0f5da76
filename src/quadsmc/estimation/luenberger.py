"""A fixed-gain (Luenberger) observer on the pose: the baseline observer with no covariance.

Source: D. G. Luenberger, "Observing the state of a linear system", IEEE Trans. Military
Electronics 8(2), 1964; here in predictor-corrector form on eq. 14 (a model-based observer
with linear output injection, the discrete counterpart of a high-gain observer whose model
term is kept). Each control step the estimate is propagated by the EKF's process model (one
RK4 step of eq. 14 with the held input U); at a sample, each measured value and its rate are
corrected with the innovation e = y - x_hat of that value:

    x_hat += l1 e,   xd_hat += l2 e,   l1 = 1 - r^2,  l2 = (1 - r)^2 / h,   r = exp(-omega h)

which places both eigenvalues of the error dynamics of the double integrator sampled at h (the
sensor period) at r: a critically damped observer of bandwidth omega [rad/s]. With a full-state
sensor every entry is corrected by l1 alone. No covariance is kept (no NEES).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field

from quadsmc.components import BuildContext
from quadsmc.estimation.quadrotor import (
    EstimatorBase,
    ProcessModel,
    ekf_process_into,
    no_innovation_into,
    rotated_thrust,
)
from quadsmc.linalg import put


class LuenbergerSpec(EstimatorBase):
    kind: Literal["luenberger"] = Field("luenberger", description="fixed-gain observer on the pose")
    bandwidth: tuple[float, float, float, float, float, float] = Field(
        (20.0, 20.0, 20.0, 40.0, 40.0, 40.0),
        description="observer bandwidth omega per axis x, y, z, psi, theta, phi [rad/s]")
    process_model: ProcessModel = Field(
        "auto", description="the model the estimate is propagated with (as the EKF's; auto: the "
        "one that fits the plant flown)")


class LuenbergerConfig(NamedTuple):
    p: np.ndarray
    dt: float
    rotated: bool
    idx: np.ndarray
    l1: np.ndarray  # per measured entry
    l2: np.ndarray  # per measured entry (0 for a rate or a full-state sensor)
    x0: np.ndarray


def observer_gains(omega: float, h: float) -> tuple[float, float]:
    """(l1, l2) placing both error eigenvalues of the sampled double integrator at exp(-omega h)."""
    r = math.exp(-omega * h)
    return 1.0 - r * r, (1.0 - r) ** 2 / h


def lu_init(cfg: LuenbergerConfig) -> np.ndarray:
    return cfg.x0.copy()


def lu_predict(cfg: LuenbergerConfig, s: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The model's RK4 step (`lu_predict_into`)."""
    sn, work = lu_work(cfg, s)
    return lu_predict_into(cfg, s, U, sn, work)


def lu_correct(cfg: LuenbergerConfig, s: np.ndarray, y: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, float, bool, int]:
    """The fixed-gain correction (`lu_correct_into`)."""
    sn, work = lu_work(cfg, s)
    nu = np.empty(y.size)
    sn, nis, ok, present = lu_correct_into(cfg, s, y, sn, nu, work)
    return sn, nu, nis, ok, present


def lu_output(cfg: LuenbergerConfig, s: np.ndarray, X: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return s.copy(), np.zeros(0), np.zeros((0, 0))


def lu_work(cfg: LuenbergerConfig, s: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """(a second state to write into, the RK4 stages' scratch and six zeros: the D of eq. 14)."""
    return s.copy(), (np.empty((4, 12)), np.zeros(6))


def lu_predict_into(cfg: LuenbergerConfig, s: np.ndarray, U: np.ndarray, sn: np.ndarray,
                    work: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """`lu_predict` written into sn (returned; not s)."""
    ekf_process_into(s, U, cfg.p, cfg.dt, 0, cfg.rotated, sn, work[0], work[1])
    return sn


def lu_correct_into(cfg: LuenbergerConfig, s: np.ndarray, y: np.ndarray, sn: np.ndarray,
                    nu: np.ndarray, work: tuple[np.ndarray, np.ndarray]
                    ) -> tuple[np.ndarray, float, bool, int]:
    """`lu_correct` written into sn (returned; not s) and nu (NaNs: no innovation is formed)."""
    put(sn, s)
    for j in range(y.size):
        if math.isnan(y[j]):
            continue
        i = cfg.idx[j]
        e = y[j] - s[i]
        sn[i] += cfg.l1[j] * e
        if cfg.l2[j] != 0.0:
            sn[i + 1] += cfg.l2[j] * e
    nis, ok, present = no_innovation_into(nu)
    return sn, nis, ok, present


def lu_output_into(cfg: LuenbergerConfig, s: np.ndarray, X: np.ndarray, X_hat: np.ndarray,
                   d_hat: np.ndarray, P: np.ndarray, work: tuple) -> None:
    put(X_hat, s)


def lu_copy(cfg: LuenbergerConfig, s: np.ndarray, sn: np.ndarray) -> np.ndarray:
    put(sn, s)
    return sn


class Luenberger:
    """The fixed-gain observer (see the module docstring)."""

    Config = LuenbergerSpec
    init = staticmethod(lu_init)
    predict = staticmethod(lu_predict)
    update = staticmethod(lu_correct)
    output = staticmethod(lu_output)
    work = staticmethod(lu_work)
    predict_into = staticmethod(lu_predict_into)
    update_into = staticmethod(lu_correct_into)
    output_into = staticmethod(lu_output_into)
    copy_into = staticmethod(lu_copy)

    @staticmethod
    def record(spec: LuenbergerSpec, ctx: BuildContext) -> LuenbergerConfig:
        idx = np.asarray(ctx.sensor_idx, dtype=np.int64)
        full = idx.size == 12
        l1, l2 = np.empty(idx.size), np.zeros(idx.size)
        for j, i in enumerate(idx):
            a, b = observer_gains(spec.bandwidth[i // 2], ctx.sensor_dt)
            l1[j] = a
            if not full and i % 2 == 0:
                l2[j] = b
        return LuenbergerConfig(np.asarray(ctx.p, dtype=float), float(ctx.estimator_dt),
                                rotated_thrust(spec.process_model, ctx.plant_kind), idx, l1, l2,
                                np.asarray(ctx.x0_hat, dtype=float).copy())
