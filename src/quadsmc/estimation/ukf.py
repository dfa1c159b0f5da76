"""An unscented Kalman filter with the EKF's models: the baseline observer that needs no Jacobian.

Source: E. A. Wan and R. van der Merwe, "The unscented Kalman filter for nonlinear
estimation", IEEE AS-SPCC 2000, and van der Merwe's scaled sigma points (2004), as FilterPy's
`UnscentedKalmanFilter` with `MerweScaledSigmaPoints` implements them. Same process model as
the EKF (one RK4 step of eq. 14, or its rotated-thrust variant, with the optional disturbance
states: quadrotor.ekf_process), same y = C x, Q, R, P0, gating.

Sigma points of (x, P), n states, lambda = alpha^2 (n + kappa) - n:
    chi_0 = x,  chi_k = x + L_k,  chi_{n+k} = x - L_k,  L L^T = (n + lambda) P (Cholesky),
    Wm_0 = lambda / (n + lambda),  Wc_0 = Wm_0 + 1 - alpha^2 + beta,  W_k = 1 / (2 (n + lambda)).
Predict: chi_f = f(chi, U); x- = sum Wm chi_f; P- = sum Wc (chi_f - x-)(chi_f - x-)^T + Q.
Update (on sigma points chi- redrawn from the prior (x-, P-), so that they carry Q, as
FilterPy does; entries present only):
    Y = C chi-; y_hat = sum Wm Y; S = sum Wc (Y - y_hat)(Y - y_hat)^T + R;
    Pxy = sum Wc (chi- - x-)(Y - y_hat)^T; K = Pxy S^-1 (Cholesky solve);
    x+ = x- + K (y - y_hat); P+ = P- - K S K^T (symmetrised).
State: (x, P).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field, model_validator

from quadsmc.components import BuildContext
from quadsmc.estimation.ekf import gate_thresholds, symmetrize
from quadsmc.estimation.quadrotor import (
    EstimatorSpec,
    ekf_init,
    ekf_output,
    ekf_process,
    rotated_thrust,
)
from quadsmc.linalg import cho_solve, cholesky, matmul, matmul_nt, solve_lower


class UKFSpec(EstimatorSpec):
    """The [estimator] section for kind = "ukf": the EKF's settings and the sigma-point scaling."""

    kind: Literal["ukf"] = Field("ukf", description="unscented Kalman filter (baseline observer)")  # type: ignore[assignment]
    alpha: float = Field(1.0, gt=0.0, le=1.0, description="sigma-point spread alpha [-]")
    beta: float = Field(2.0, ge=0.0, le=10.0, description="prior-distribution parameter beta "
                        "(2: optimal for a Gaussian) [-]")
    kappa: float = Field(0.0, ge=0.0, le=100.0, description="secondary scaling kappa [-]")

    @model_validator(mode="after")
    def _positive(self) -> UKFSpec:
        if self.measurement_std.state_std().min() <= 0.0:
            raise ValueError("measurement_std: must be > 0 for the UKF (R positive-definite)")
        return self


class UKFConfig(NamedTuple):
    p: np.ndarray
    dt: float
    n_dist: int
    rotated: bool
    idx: np.ndarray   # measured entries of x (y = x[idx] + v)
    R: np.ndarray
    Q: np.ndarray
    gates: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    Wm: np.ndarray
    Wc: np.ndarray
    scale: float      # n + lambda


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(Wm, Wc, n + lambda) of the scaled sigma points."""
    lam = alpha * alpha * (n + kappa) - n
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = Wm[0] + (1.0 - alpha * alpha + beta)
    return Wm, Wc, n + lam


def sigma_points(x: np.ndarray, P: np.ndarray, scale: float) -> np.ndarray:
    """(2n + 1, n): x, x + L_k, x - L_k with L L^T = scale P."""
    n = x.size
    L = cholesky(scale * P)
    chi = np.empty((2 * n + 1, n))
    chi[0] = x
    for k in range(n):
        for i in range(n):
            chi[1 + k, i] = x[i] + L[i, k]
            chi[1 + n + k, i] = x[i] - L[i, k]
    return chi


def ukf_predict(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray], U: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    x, P = s
    chi = sigma_points(x, P, cfg.scale)
    m, n = chi.shape
    chi_f = np.empty((m, n))
    for j in range(m):
        chi_f[j] = ekf_process(chi[j], U, cfg.p, cfg.dt, cfg.n_dist, cfg.rotated)
    xm = np.zeros(n)
    for j in range(m):
        xm += cfg.Wm[j] * chi_f[j]
    Pm = cfg.Q.copy()
    for j in range(m):
        d = chi_f[j] - xm
        Pm += cfg.Wc[j] * np.outer(d, d)
    return xm, symmetrize(Pm)


def ukf_correct(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray], y: np.ndarray
                ) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, float, bool, int]:
    x, P = s
    my = y.size
    nu_full = np.full(my, math.nan)
    rows = np.empty(my, dtype=np.int64)
    k = 0
    for i in range(my):
        if not math.isnan(y[i]):
            rows[k] = i
            k += 1
    if k == 0:
        return s, nu_full, math.nan, False, 0
    rows = rows[:k]
    chi = sigma_points(x, P, cfg.scale)
    m, n = chi.shape
    Y = np.empty((m, k))
    for j in range(m):
        for r in range(k):
            Y[j, r] = chi[j, cfg.idx[rows[r]]]
    yh = np.zeros(k)
    for j in range(m):
        yh += cfg.Wm[j] * Y[j]
    S = np.empty((k, k))
    for a in range(k):
        for b in range(k):
            S[a, b] = cfg.R[rows[a], rows[b]]
    Pxy = np.zeros((n, k))
    for j in range(m):
        dy = Y[j] - yh
        S += cfg.Wc[j] * np.outer(dy, dy)
        Pxy += cfg.Wc[j] * np.outer(chi[j] - x, dy)
    S = symmetrize(S)
    nu = np.empty(k)
    for r in range(k):
        nu[r] = y[rows[r]] - yh[r]
        nu_full[rows[r]] = nu[r]
    L = cholesky(S)
    w = solve_lower(L, nu)
    nis = float(np.sum(w * w))
    if nis > cfg.gates[k]:
        return s, nu_full, nis, False, k
    K = cho_solve(L, Pxy.T.copy()).T.copy()  # S K^T = Pxy^T
    # linalg's products, not `@`: numba's `@` is BLAS, whose summation order is not the
    # loops' (the generated tier's), and the sigma points spread the difference
    x_new = x + matmul(K, nu)
    P_new = symmetrize(P - matmul_nt(matmul(K, S), K))
    return (x_new, P_new), nu_full, nis, True, k


class UKF:
    """The unscented Kalman filter (see the module docstring)."""

    Config = UKFSpec
    init = staticmethod(ekf_init)  # the same state (x, P) as the EKF's, read the same way
    predict = staticmethod(ukf_predict)
    update = staticmethod(ukf_correct)
    output = staticmethod(ekf_output)

    @staticmethod
    def record(spec: UKFSpec, ctx: BuildContext) -> UKFConfig:
        nd = spec.n_dist
        n = 12 + nd
        idx = np.asarray(ctx.sensor_idx, dtype=np.int64)
        r = spec.measurement_std.state_std()[idx]
        Wm, Wc, scale = merwe_weights(n, spec.alpha, spec.beta, spec.kappa)
        return UKFConfig(np.asarray(ctx.p, dtype=float), float(ctx.estimator_dt), nd,
                         rotated_thrust(spec.process_model, ctx.plant_kind), idx, np.diag(r * r),
                         spec.Q(ctx.estimator_dt), gate_thresholds(idx.size, spec.gate_probability),
                         np.concatenate([ctx.x0_hat, np.zeros(nd)]), spec.P0(), Wm, Wc, scale)
