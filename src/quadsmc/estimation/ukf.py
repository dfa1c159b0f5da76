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
from quadsmc.estimation.ekf import gate_thresholds
from quadsmc.estimation.quadrotor import (
    EstimatorSpec,
    ekf_copy,
    ekf_init,
    ekf_output,
    ekf_output_into,
    ekf_process_into,
    rotated_thrust,
)
from quadsmc.linalg import (
    add_into,
    add_outer_into,
    cho_solve_into,
    cholesky_into,
    matmul_into,
    matmul_nt_into,
    plus_scaled_into,
    put,
    put2,
    scaled_into,
    solve_lower_into,
    sub_into,
    sum_squares,
    symmetrize_into,
    transpose_into,
)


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
    """(2n + 1, n): x, x + L_k, x - L_k with L L^T = scale P (`sigma_points_into`)."""
    n = x.size
    chi = np.empty((2 * n + 1, n))
    sigma_points_into(x, P, scale, chi, np.empty((n, n)), np.empty((n, n)))
    return chi


def sigma_points_into(x: np.ndarray, P: np.ndarray, scale: float, chi: np.ndarray,
                      SP: np.ndarray, L: np.ndarray) -> None:
    """`sigma_points` written into chi (2n + 1, n), SP and L (n, n) scratch."""
    n = x.size
    scaled_into(scale, P, SP)
    cholesky_into(SP, L)
    put(chi[0], x)
    for k in range(n):
        for i in range(n):
            chi[1 + k, i] = x[i] + L[i, k]
            chi[1 + n + k, i] = x[i] - L[i, k]


class UKFWork(NamedTuple):
    """The UKF's scratch, for n states and m measured entries (`ukf_work`)."""

    chi: np.ndarray     # (2n + 1, n) sigma points
    chi_f: np.ndarray   # (2n + 1, n) through the process model
    SP: np.ndarray      # (n, n)
    L: np.ndarray       # (n, n)
    M: np.ndarray       # (n, n)
    d: np.ndarray       # (n,)
    kv: np.ndarray      # (4, 12) the RK4 stages
    zero6: np.ndarray   # the D of a filter without disturbance states
    rows: np.ndarray    # (m,) int64 entries present
    Y: np.ndarray       # (2n + 1, m)
    yh: np.ndarray      # (m,)
    S: np.ndarray       # (m, m)
    Pxy: np.ndarray     # (n, m)
    dy: np.ndarray      # (m,)
    nu: np.ndarray      # (m,)
    Ls: np.ndarray      # (m, m)
    w: np.ndarray       # (m,)
    PxyT: np.ndarray    # (m, n)
    Z: np.ndarray       # (m, n)
    K: np.ndarray       # (n, m)
    KS: np.ndarray      # (n, m)
    dx: np.ndarray      # (n,)


def ukf_work(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray]
             ) -> tuple[tuple[np.ndarray, np.ndarray], UKFWork]:
    """(a second state to write into, the scratch): what the loop makes once per flight."""
    n, m = cfg.x0.size, cfg.idx.size
    ns = 2 * n + 1
    work = UKFWork(np.empty((ns, n)), np.empty((ns, n)), np.empty((n, n)), np.empty((n, n)),
                   np.empty((n, n)), np.empty(n), np.empty((4, 12)), np.zeros(6),
                   np.zeros(m, dtype=np.int64), np.empty((ns, m)), np.empty(m), np.empty((m, m)),
                   np.empty((n, m)), np.empty(m), np.empty(m), np.empty((m, m)), np.empty(m),
                   np.empty((m, n)), np.empty((m, n)), np.empty((n, m)), np.empty((n, m)),
                   np.empty(n))
    return (s[0].copy(), s[1].copy()), work


def ukf_predict(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray], U: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """The unscented prediction (`ukf_predict_into`)."""
    sn, work = ukf_work(cfg, s)
    return ukf_predict_into(cfg, s, U, sn, work)


def ukf_predict_into(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray], U: np.ndarray,
                     sn: tuple[np.ndarray, np.ndarray], work: UKFWork
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The sigma points through the process model (the EKF's RK4 step), their weighted mean
    and covariance plus Q, written into sn (returned; not s)."""
    x, P = s
    xm, Pm = sn
    chi, chi_f, M, d = work.chi, work.chi_f, work.M, work.d
    sigma_points_into(x, P, cfg.scale, chi, work.SP, work.L)
    m, n = chi.shape
    for j in range(m):
        ekf_process_into(chi[j], U, cfg.p, cfg.dt, cfg.n_dist, cfg.rotated, chi_f[j], work.kv,
                         work.zero6)
    for i in range(n):
        xm[i] = 0.0
    for j in range(m):
        plus_scaled_into(xm, cfg.Wm[j], chi_f[j], xm)
    put2(M, cfg.Q)
    for j in range(m):
        sub_into(chi_f[j], xm, d)
        add_outer_into(M, cfg.Wc[j], d, d, M)
    symmetrize_into(M, Pm)
    return sn


def ukf_correct(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray], y: np.ndarray
                ) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, float, bool, int]:
    """The unscented update (`ukf_correct_into`)."""
    sn, work = ukf_work(cfg, s)
    nu = np.empty(y.size)
    sn, nis, ok, present = ukf_correct_into(cfg, s, y, sn, nu, work)
    return sn, nu, nis, ok, present


def ukf_correct_into(cfg: UKFConfig, s: tuple[np.ndarray, np.ndarray], y: np.ndarray,
                     sn: tuple[np.ndarray, np.ndarray], nu_full: np.ndarray, work: UKFWork
                     ) -> tuple[tuple[np.ndarray, np.ndarray], float, bool, int]:
    """The entries of y present fused through the sigma points (K = Pxy S^-1 by a Cholesky
    solve), written into sn (returned; the prior when nothing is fused) and nu_full (NaN where
    missing): (sn, NIS, accepted, present)."""
    x, P = s
    my = y.size
    for i in range(my):
        nu_full[i] = math.nan
    k = 0
    for i in range(my):
        if not math.isnan(y[i]):
            work.rows[k] = i
            k += 1
    if k == 0:
        put(sn[0], x)
        put2(sn[1], P)
        return sn, math.nan, False, 0
    rows = work.rows[0:k]
    chi = work.chi
    sigma_points_into(x, P, cfg.scale, chi, work.SP, work.L)
    m, n = chi.shape
    Y, yh, S, Pxy = work.Y[:, 0:k], work.yh[0:k], work.S[0:k, 0:k], work.Pxy[:, 0:k]
    dy, nu, dx = work.dy[0:k], work.nu[0:k], work.d
    for j in range(m):
        for r in range(k):
            Y[j, r] = chi[j, cfg.idx[rows[r]]]
    for r in range(k):
        yh[r] = 0.0
    for j in range(m):
        plus_scaled_into(yh, cfg.Wm[j], Y[j], yh)
    for a in range(k):
        for b in range(k):
            S[a, b] = cfg.R[rows[a], rows[b]]
    for i in range(n):
        for r in range(k):
            Pxy[i, r] = 0.0
    for j in range(m):
        sub_into(Y[j], yh, dy)
        add_outer_into(S, cfg.Wc[j], dy, dy, S)
        sub_into(chi[j], x, dx)
        add_outer_into(Pxy, cfg.Wc[j], dx, dy, Pxy)
    symmetrize_into(S, S)
    for r in range(k):
        nu[r] = y[rows[r]] - yh[r]
        nu_full[rows[r]] = nu[r]
    L = work.Ls[0:k, 0:k]
    cholesky_into(S, L)
    w = work.w[0:k]
    solve_lower_into(L, nu, w)
    nis = sum_squares(w)
    if nis > cfg.gates[k]:
        put(sn[0], x)
        put2(sn[1], P)
        return sn, nis, False, k
    PxyT, Z, K, KS = work.PxyT[0:k], work.Z[0:k], work.K[:, 0:k], work.KS[:, 0:k]
    transpose_into(Pxy, PxyT)
    cho_solve_into(L, PxyT, Z)  # S K^T = Pxy^T
    transpose_into(Z, K)
    # linalg's products, not `@`: numba's `@` is BLAS, whose summation order is not the
    # loops' (the generated tier's), and the sigma points spread the difference
    matmul_into(K, nu, work.dx)
    add_into(x, work.dx, sn[0])
    matmul_into(K, S, KS)
    matmul_nt_into(KS, K, work.M)
    sub_into(P, work.M, work.M)
    symmetrize_into(work.M, sn[1])
    return sn, nis, True, k


class UKF:
    """The unscented Kalman filter (see the module docstring)."""

    Config = UKFSpec
    init = staticmethod(ekf_init)  # the same state (x, P) as the EKF's, read the same way
    predict = staticmethod(ukf_predict)
    update = staticmethod(ukf_correct)
    output = staticmethod(ekf_output)
    work = staticmethod(ukf_work)
    predict_into = staticmethod(ukf_predict_into)
    update_into = staticmethod(ukf_correct_into)
    output_into = staticmethod(ekf_output_into)
    copy_into = staticmethod(ekf_copy)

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
