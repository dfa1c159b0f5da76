"""A generic discrete extended Kalman filter (eq. 15-21, corrected). It knows no quadrotor.

    x(k+1) = f(x(k), u(k)) + w,  w ~ N(0, Q)          y(k) = h(x(k)) + v,  v ~ N(0, R)

Predict (eq. 16, 18):  x- = f(x+, u),  P- = F P+ F^T + Q, F = d f / d x at the posterior x+
                       (the Jacobian of the *discrete* map: paper-notes, eq. 18 misprint).
Update (eq. 17, 19-21): nu = y - h(x-), S = H P- H^T + R, K = P- H^T S^-1 (never formed),
                       x+ = x- + K nu (from the *predicted* state: eq. 21 prints X(k) + K[...]),
                       P+ = (I - K H) P-  (eq. 20, the standard form), evaluated from S's
                       factors: with S = U D U^T and V = U^-1 H P-, K = V^T D^-1 U^-1 and
                       P+ = P- - V^T D^-1 V, x+ = x- + V^T D^-1 U^-1 nu (see `kalman_update`).

Missing measurements (NaN entries) are left out: the filter fuses what is there. With chi-square
gating, a measurement whose NIS = nu^T S^-1 nu exceeds the `gate_probability` quantile of the
chi-square law (degrees of freedom = entries present) is rejected: the prior is kept.

The kernels (`covariance_predict`, `ekf_update`, `kalman_update`) are pure functions on flat
arrays; `ExtendedKalmanFilter` binds the model and threads an explicit, immutable state:
`init() -> EKFState`, `predict(state, u) -> EKFState`, `update(state, y) -> (EKFState, UpdateInfo)`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from quadsmc.linalg import (
    block_into,
    ldl_into,
    matmul_into,
    matmul_nt_into,
    plus_tmatvec_into,
    put,
    put2,
    rows_into,
    selection_into,
    solve_unit_lower_into,
    sym_matmul_add_into,
    sym_sub_scaled_gram_into,
    sym_sum_into,
    transpose_into,
)


class UpdateWork(NamedTuple):
    """Scratch of `ekf_update_into` for n states and m measured entries (`update_work`)."""

    idx: np.ndarray   # (m,) int64: the entries present
    sel: np.ndarray   # (m,) int64: the column each row of H selects, when it is a selection
    nu: np.ndarray    # (m,) their innovations
    H: np.ndarray     # (m, n) their rows of H
    R: np.ndarray     # (m, m) their block of R
    HP: np.ndarray    # (m, n)
    S: np.ndarray     # (m, m)
    U: np.ndarray     # (m, m) S's unit lower factor
    T: np.ndarray     # (m, m) ldl_into's scratch
    r: np.ndarray     # (m,) the reciprocals of S's pivots
    z: np.ndarray     # (m,) U^-1 nu
    zr: np.ndarray    # (m,) D^-1 U^-1 nu
    V: np.ndarray     # (m, n) U^-1 H P


def update_work(n: int, m: int) -> UpdateWork:
    """Scratch for `ekf_update_into` (made once, by whoever steps the filter)."""
    return UpdateWork(np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64), np.empty(m),
                      np.empty((m, n)), np.empty((m, m)),
                      np.empty((m, n)), np.empty((m, m)), np.empty((m, m)), np.empty((m, m)),
                      np.empty(m), np.empty(m), np.empty(m), np.empty((m, n)))


def covariance_predict(Fm: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """eq. 18: P- = F P F^T + Q, symmetrised (`covariance_predict_into`)."""
    n = P.shape[0]
    out = np.empty((n, n))
    covariance_predict_into(Fm, P, Q, out, np.empty((2, n, n)))
    return out


def covariance_predict_into(Fm: np.ndarray, P: np.ndarray, Q: np.ndarray, out: np.ndarray,
                            work: np.ndarray) -> None:
    """eq. 18 written into out (n x n; not P), work (2, n, n) scratch: out = F (F P)^T + Q
    (P is symmetric), symmetric (Q is), so only one triangle is computed and mirrored
    (`sym_matmul_add_into`); both products have F on the left, where they skip its zeros.
    Entry (j, i), i <= j, is the sum over k of (F P)[j, k] F[i, k] plus Q[j, i]: the terms of
    the generated tier's lowered form (engine/lower.py), added in its order."""
    FP, T = work[0], work[1]
    matmul_into(Fm, P, FP)
    transpose_into(FP, T)
    sym_matmul_add_into(Fm, T, Q, out)


def kalman_update(x: np.ndarray, P: np.ndarray, nu: np.ndarray, Hm: np.ndarray, R: np.ndarray,
                  gate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """eq. 19-21 on the entries present: returns (x+, P+, S, NIS, accepted) (`kalman_update_into`)."""
    m, n = Hm.shape
    x_new, P_new = np.empty(n), np.empty((n, n))
    work = update_work(n, m)
    nis, ok = kalman_update_into(x, P, nu, Hm, R, gate, x_new, P_new, work)
    return x_new, P_new, work.S.copy(), nis, ok


def kalman_update_into(x: np.ndarray, P: np.ndarray, nu: np.ndarray, Hm: np.ndarray,
                       R: np.ndarray, gate: float, x_out: np.ndarray, P_out: np.ndarray,
                       work: UpdateWork) -> tuple[float, bool]:
    """eq. 19-21 on the entries present, written into x_out, P_out (not x, P): (NIS, accepted).

    nu, Hm and R hold only the measured rows (k of them; work's arrays are sized for at least
    k). `gate` is the NIS threshold (inf: no gating); a rejected sample leaves the prior in
    x_out, P_out. With S = H P H^T + R = U D U^T (U unit lower, `ldl_into`) and
    V = U^-1 H P, the gain is K = P H^T S^-1 = V^T D^-1 U^-1, so eq. 20's standard form
    (I - K H) P = P - V^T D^-1 V and eq. 21's x + K nu = x + V^T D^-1 z with z = U^-1 nu: no
    gain, no inverse, no square root, and P+ symmetric to the bit (its lower triangle
    computed, the upper mirrored), at about n^2 k / 2 multiplications. The NIS is
    z^T D^-1 z. The same matrix as the Joseph form (I - K H) P (I - K H)^T + K R K^T at this
    (optimal) gain, in exact arithmetic; the generated tier's lowered update (engine/lower.py)
    adds the same terms in the same order. When H selects entries of the state (each row a
    single 1.0), H P and H P H^T are gathers of P, which give the products' numbers without
    their multiplications by zero.
    """
    k, n = Hm.shape
    HP, S, U, T = work.HP[0:k], work.S[0:k, 0:k], work.U[0:k, 0:k], work.T[0:k, 0:k]
    r, z, zr, V = work.r[0:k], work.z[0:k], work.zr[0:k], work.V[0:k]
    if selection_into(Hm, work.sel):
        rows_into(P, work.sel, HP)
        block_into(P, work.sel, S)
    else:
        matmul_into(Hm, P, HP)
        matmul_nt_into(HP, Hm, S)
    sym_sum_into(S, R, S)
    ldl_into(S, U, r, T)
    solve_unit_lower_into(U, nu, z)
    nis = 0.0
    for i in range(k):
        zr[i] = z[i] * r[i]
        nis += z[i] * zr[i]
    if nis > gate:
        _copy_state(x, P, x_out, P_out)
        return nis, False
    solve_unit_lower_into(U, HP, V)
    sym_sub_scaled_gram_into(P, V, r, P_out)
    plus_tmatvec_into(x, V, zr, x_out)
    return nis, True


def _copy_state(x: np.ndarray, P: np.ndarray, x_out: np.ndarray, P_out: np.ndarray) -> None:
    put(x_out, x)
    put2(P_out, P)


def ekf_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, y_pred: np.ndarray, Hm: np.ndarray,
               R: np.ndarray, gates: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, bool, int]:
    """eq. 19-21 with missing entries: fuse the entries of y that are not NaN.

    y_pred = h(x-), Hm = H(x-) (full m rows), gates[j] = NIS threshold with j entries present.
    Returns (x+, P+, innovation (NaN where missing), S (present rows), NIS, accepted, present)
    (`ekf_update_into`).
    """
    m, n = Hm.shape
    x_new, P_new, nu = np.empty(n), np.empty((n, n)), np.empty(m)
    work = update_work(n, m)
    nis, ok, k = ekf_update_into(x, P, y, y_pred, Hm, R, gates, x_new, P_new, nu, work)
    return x_new, P_new, nu, work.S[0:k, 0:k].copy(), nis, ok, k


def ekf_update_into(x: np.ndarray, P: np.ndarray, y: np.ndarray, y_pred: np.ndarray,
                    Hm: np.ndarray, R: np.ndarray, gates: np.ndarray, x_out: np.ndarray,
                    P_out: np.ndarray, nu_out: np.ndarray, work: UpdateWork
                    ) -> tuple[float, bool, int]:
    """`ekf_update` written into x_out, P_out (not x, P) and nu_out (the innovation, NaN where
    missing), `update_work(n, m)` as scratch: returns (NIS, accepted, entries present). With
    nothing present, or the sample rejected, the prior is written."""
    m = y.size
    for i in range(m):
        nu_out[i] = y[i] - y_pred[i]
    k = 0
    for i in range(m):
        if not math.isnan(y[i]):
            work.idx[k] = i
            k += 1
    if k == 0:
        _copy_state(x, P, x_out, P_out)
        return math.nan, False, 0
    if k == m:  # everything present: no gather
        nis, ok = kalman_update_into(x, P, nu_out, Hm, R, gates[k], x_out, P_out, work)
        return nis, ok, k
    idx = work.idx
    for a in range(k):
        work.nu[a] = nu_out[idx[a]]
        for c in range(Hm.shape[1]):
            work.H[a, c] = Hm[idx[a], c]
        for b in range(k):
            work.R[a, b] = R[idx[a], idx[b]]
    nis, ok = kalman_update_into(x, P, work.nu[0:k], work.H[0:k], work.R[0:k, 0:k], gates[k],
                                 x_out, P_out, work)
    return nis, ok, k


class EKFState(NamedTuple):
    """The filter's state: posterior (or prior, after predict) mean and covariance."""

    x: np.ndarray
    P: np.ndarray


class UpdateInfo(NamedTuple):
    """What one update saw: innovation (NaN where missing), its covariance S (rows present),
    the NIS, whether it was fused, and which entries were present."""

    innovation: np.ndarray
    S: np.ndarray
    nis: float
    accepted: bool
    present: np.ndarray


def _check_matrix(name: str, M: np.ndarray, n: int, definite: bool) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    if M.shape != (n, n):
        raise ValueError(f"{name}: expected shape ({n}, {n}), got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name}: entries must be finite")
    if not np.allclose(M, M.T, rtol=1e-10, atol=1e-14):
        raise ValueError(f"{name}: must be symmetric")
    ev = np.linalg.eigvalsh(M)
    if definite and ev.min() <= 0.0:
        raise ValueError(f"{name}: must be positive-definite (smallest eigenvalue {ev.min():.3g})")
    if not definite and ev.min() < -1e-12 * max(1.0, ev.max()):
        raise ValueError(f"{name}: must be positive semi-definite (smallest eigenvalue {ev.min():.3g})")
    return M


def _checked_output(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """What a user's f, F, h or H returned, as a float array of the expected shape, all finite."""
    a = np.asarray(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: returned shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"{name}: returned a non-finite value at index {tuple(int(i) for i in bad)}")
    return a


def gate_thresholds(m: int, probability: float | None) -> np.ndarray:
    """NIS thresholds for 0..m entries present: chi-square quantiles, or inf without gating
    (probability None or 1)."""
    if probability is not None and probability != 1.0 and not 0.0 < probability < 1.0:
        raise ValueError(f"gate_probability: must lie in (0, 1], got {probability}")
    return _gate_thresholds(int(m), None if probability is None else float(probability)).copy()


@lru_cache(maxsize=64)
def _gate_thresholds(m: int, probability: float | None) -> np.ndarray:
    out = np.full(m + 1, math.inf)
    if probability is not None and probability != 1.0:
        from scipy.stats import chi2  # a second of import time, only when gating

        out[1:] = chi2.ppf(probability, np.arange(1, m + 1))
    return out


class ExtendedKalmanFilter:
    """A discrete EKF with explicit state; see the module docstring for the method.

    f(x, u) -> x_next, F(x, u) -> d x_next / d x (at the posterior), h(x) -> y,
    H(x) -> d h / d x (at the prior). x0 (n,), P0 (n, n) SPD, Q (n, n) PSD, R (m, m) SPD.
    Vectors are 1-D in and out; shapes are checked here, once.
    """

    def __init__(self, f: Callable, F: Callable, h: Callable, H: Callable, Q: np.ndarray,
                 R: np.ndarray, x0: np.ndarray, P0: np.ndarray,
                 gate_probability: float | None = None) -> None:
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 1:
            raise ValueError(f"x0: expected a 1-D array, got shape {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0: entries must be finite")
        n = x0.size
        self.n = n
        self.Q = _check_matrix("Q", Q, n, definite=False)
        self.P0 = _check_matrix("P0", P0, n, definite=True)
        R = np.asarray(R, dtype=float)
        if R.ndim != 2:
            raise ValueError(f"R: expected a square matrix, got shape {R.shape}")
        self.m = R.shape[0]
        self.R = _check_matrix("R", R, self.m, definite=True)
        self.x0 = x0.copy()
        self.f, self.F, self.h, self.H = f, F, h, H
        self.gates = gate_thresholds(self.m, gate_probability)

    def init(self) -> EKFState:
        return EKFState(self.x0.copy(), self.P0.copy())

    def predict(self, state: EKFState, u: np.ndarray) -> EKFState:
        """x- = f(x+, u), P- = F P+ F^T + Q with F evaluated at the posterior."""
        Fm = _checked_output("F", self.F(state.x, u), (self.n, self.n))
        x = _checked_output("f", self.f(state.x, u), (self.n,))
        return EKFState(x, covariance_predict(Fm, state.P, self.Q))

    def update(self, state: EKFState, y: np.ndarray | None) -> tuple[EKFState, UpdateInfo]:
        """Fuse y (entries may be NaN, or y None: nothing to fuse); H evaluated at the prior."""
        if y is None:
            y = np.full(self.m, np.nan)
        y = np.asarray(y, dtype=float)
        if y.shape != (self.m,):
            raise ValueError(f"y: expected shape ({self.m},), got {y.shape}")
        if np.any(np.isinf(y)):
            raise ValueError(f"y: entry {int(np.argmax(np.isinf(y)))} is infinite (a missing "
                             "measurement is NaN)")
        present = ~np.isnan(y)
        if not present.any():
            return state, UpdateInfo(np.full(self.m, np.nan), np.zeros((0, 0)), math.nan, False, present)
        Hm = _checked_output("H", self.H(state.x), (self.m, self.n))
        y_pred = _checked_output("h", self.h(state.x), (self.m,))
        x, P, nu, S, nis, ok, _ = ekf_update(state.x, state.P, y, y_pred, Hm, self.R, self.gates)
        return EKFState(x, P), UpdateInfo(nu, S, nis, ok, present)
