"""Lowered primitives: the generated tier's structured forms of the EKF's linear algebra.

When the kernels are traced (engine/trace.py), these replace, by name, the dense primitives of
estimation/ekf.py and linalg.py. They compute the same matrices in exact arithmetic, in the
form the structure allows:

- `covariance_predict`: P- = F P F^T + Q on the lower triangle only, from F P (F's structural
  zeros, found by the trace, drop out of both products): P- is symmetric by construction, one
  node per pair (i, j), (j, i), which the generated code stores once (78 of 144 entries).
- `ekf_update`: estimation/ekf.py's update (eq. 20's standard form) in its LDL^T form, the
  same terms added in the same order. With S = H P H^T + R = U D U^T (U unit lower),
  V = U^-1 H P and z = U^-1 nu, the gain is K = V^T D^-1 U^-1, so x+ = x- + V^T D^-1 z,
  NIS = z^T D^-1 z and P+ = P- - V^T D^-1 V. H is a selection, so H P is a row gather.
  One division per pivot of S and no square root (the
  Cholesky factor L = U D^1/2 it replaced put a square root and a division on the chain from
  each pivot to the next; the paper's batch kernel x1.02-1.09, docs/benchmarks.md). A
  rejected sample (NIS above the gate) keeps the prior, by selects. Missing entries (NaN) are
  not handled here: the generated tier flies only flights without them (engine/generate.py
  checks).
- `cholesky` (the UKF's) records its failure (a non-positive pivot) as a condition the
  generated loop tests, where the compiled kernels raise numpy.linalg.LinAlgError; so do the
  LDL^T eliminations of the update and the NEES.
- `nees`: e^T P^-1 e as sum_k y_k^2 / d_k of P = U D U^T (U unit lower, y = U^-1 e), by
  symmetric elimination of P's lower triangle: one division per pivot and no square root
  (the Cholesky factor it replaced: the paper's batch kernel x1.05-1.09, docs/benchmarks.md).

The tests check the generated kernels against the pure path to 1e-12 (tests/test_generated.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadsmc.engine.trace import _g
from quadsmc.engine.trace import traced_sum as _sum


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    if B.ndim == 1:
        return np.array([_sum([A[i, j] * B[j] for j in range(A.shape[1])]) for i in range(A.shape[0])],
                        dtype=object)
    out = np.empty((A.shape[0], B.shape[1]), dtype=object)
    for i in range(A.shape[0]):
        for c in range(B.shape[1]):
            out[i, c] = _sum([A[i, j] * B[j, c] for j in range(A.shape[1])])
    return out


def matmul_nt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return matmul(A, B.T)


def cholesky(A: np.ndarray) -> np.ndarray:
    """Lower factor L of a symmetric A, each entry divided by its pivot as linalg.cholesky
    divides (the UKF spreads it). A non-positive pivot is recorded as a failure."""
    g = _g()
    n = A.shape[0]
    L = np.empty((n, n), dtype=object)
    L.fill(g.const(0.0))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s = s - L[j, k] * L[j, k]
        g.fail(~(g.wrap(s) > 0.0))
        d = g.unary("sqrt", s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i, k] * L[j, k]
            L[i, j] = s / d
    return L


def solve_lower(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """L x = b forward, each row divided by L's diagonal as linalg.solve_lower does (the UKF's
    gain, whose rounding its sigma points spread, is then the generic tier's to the ulp)."""
    n = b.size
    x = np.empty(n, dtype=object)
    for i in range(n):
        s = b[i]
        for j in range(i):
            s = s - L[i, j] * x[j]
        x[i] = s / L[i, i]
    return x


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    Z = np.empty(B.shape, dtype=object)
    for c in range(B.shape[1]):
        z = solve_lower(L, B[:, c])
        n = z.size
        for i in range(n - 1, -1, -1):
            s = z[i]
            for j in range(i + 1, n):
                s = s - L[j, i] * z[j]
            z[i] = s / L[i, i]
        Z[:, c] = z
    return Z


def covariance_predict(Fm: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    n = P.shape[0]
    FP = matmul(Fm, P)
    out = np.empty((n, n), dtype=object)
    for i in range(n):
        for j in range(i + 1):
            v = _sum([FP[i, k] * Fm[j, k] for k in range(n)]) + Q[i, j]
            out[i, j] = out[j, i] = v
    return out


def _ldl(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A = U D U^T (U unit lower, left-looking): U below its diagonal and D's reciprocals, one
    division per pivot and no square root. A non-positive pivot is recorded as a failure."""
    g = _g()
    n = A.shape[0]
    U = np.empty((n, n), dtype=object)
    T = np.empty((n, n), dtype=object)  # T[i, j] = U[i, j] d_j
    r = np.empty(n, dtype=object)
    for j in range(n):
        for i in range(j, n):
            T[i, j] = A[i, j] - _sum([T[i, k] * U[j, k] for k in range(j)]) if j else A[i, j]
        g.fail(~(g.wrap(T[j, j]) > 0.0))
        r[j] = 1.0 / T[j, j]
        for i in range(j + 1, n):
            U[i, j] = T[i, j] * r[j]
    return U, r


def _solve_unit(U: np.ndarray, b: np.ndarray) -> np.ndarray:
    """U z = b forward, U unit lower: no division."""
    z = np.empty(b.size, dtype=object)
    for i in range(b.size):
        z[i] = b[i] - _sum([U[i, j] * z[j] for j in range(i)]) if i else b[i]
    return z


def _update(x: np.ndarray, P: np.ndarray, nu: np.ndarray, Hm: np.ndarray, R: np.ndarray,
            gate: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any, Any]:
    g = _g()
    m, n = Hm.shape
    HP = matmul(Hm, P)
    S = np.empty((m, m), dtype=object)
    for i in range(m):
        for j in range(i + 1):
            S[i, j] = S[j, i] = _sum([HP[i, k] * Hm[j, k] for k in range(n)]) + R[i, j]
    U, r = _ldl(S)
    z = _solve_unit(U, nu)
    zr = [z[k] * r[k] for k in range(m)]
    nis = _sum([z[k] * zr[k] for k in range(m)])
    V = np.empty((m, n), dtype=object)
    for c in range(n):
        V[:, c] = _solve_unit(U, HP[:, c])
    Vr = np.empty((m, n), dtype=object)
    for k in range(m):
        for c in range(n):
            Vr[k, c] = V[k, c] * r[k]
    ok = ~g.wrap(nis > gate)
    x_new = np.empty(n, dtype=object)
    for i in range(n):
        x_new[i] = g.select(ok, x[i] + _sum([V[k, i] * zr[k] for k in range(m)]), x[i])
    P_new = np.empty((n, n), dtype=object)
    for i in range(n):
        for j in range(i + 1):
            v = g.select(ok, P[i, j] - _sum([Vr[k, i] * V[k, j] for k in range(m)]), P[i, j])
            P_new[i, j] = P_new[j, i] = v
    return x_new, P_new, S, nis, ok


def kalman_update(x: np.ndarray, P: np.ndarray, nu: np.ndarray, Hm: np.ndarray, R: np.ndarray,
                  gate: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any, Any]:
    return _update(x, P, nu, Hm, R, gate)


def ekf_update(x: np.ndarray, P: np.ndarray, y: np.ndarray, y_pred: np.ndarray, Hm: np.ndarray,
               R: np.ndarray, gates: np.ndarray) -> tuple:
    m = y.size
    nu = y - y_pred
    x_new, P_new, S, nis, ok = _update(x, P, nu, Hm, R, gates[m])
    return x_new, P_new, nu, S, nis, ok, m


def nees(X: np.ndarray, X_hat: np.ndarray, P: np.ndarray) -> Any:
    """Right-looking: pivot k's reciprocal scales column k, which updates the trailing lower
    triangle and e (its Schur complement); a non-positive pivot is a failure, as Cholesky's."""
    g = _g()
    n = P.shape[0]
    A = [[P[i, j] for j in range(i + 1)] for i in range(n)]
    e = list(X - X_hat)
    terms = []
    for k in range(n):
        piv = A[k][k]
        g.fail(~(g.wrap(piv) > 0.0))
        r = 1.0 / piv
        y = e[k]
        terms.append(y * (y * r))
        for i in range(k + 1, n):
            gi = A[i][k] * r
            e[i] = e[i] - gi * y
            for j in range(k + 1, i + 1):
                A[i][j] = A[i][j] - gi * A[j][k]
    return _sum(terms)


# The forms that write into their outputs (the kernels' `_into` twins): the same nodes, stored.
def matmul_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    out[...] = matmul(A, B)


def matmul_nt_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    out[...] = matmul_nt(A, B)


def cholesky_into(A: np.ndarray, L: np.ndarray) -> None:
    L[...] = cholesky(A)


def solve_lower_into(L: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    out[...] = solve_lower(L, b)


def cho_solve_into(L: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    out[...] = cho_solve(L, B)


def sum_squares(w: np.ndarray) -> Any:
    return _sum([v * v for v in w])


def covariance_predict_into(Fm: np.ndarray, P: np.ndarray, Q: np.ndarray, out: np.ndarray,
                            work: np.ndarray) -> None:
    out[...] = covariance_predict(Fm, P, Q)


def kalman_update_into(x: np.ndarray, P: np.ndarray, nu: np.ndarray, Hm: np.ndarray,
                       R: np.ndarray, gate: Any, x_out: np.ndarray, P_out: np.ndarray,
                       work: Any) -> tuple[Any, Any]:
    x_new, P_new, _, nis, ok = _update(x, P, nu, Hm, R, gate)
    x_out[...] = x_new
    P_out[...] = P_new
    return nis, ok


def ekf_update_into(x: np.ndarray, P: np.ndarray, y: np.ndarray, y_pred: np.ndarray,
                    Hm: np.ndarray, R: np.ndarray, gates: np.ndarray, x_out: np.ndarray,
                    P_out: np.ndarray, nu_out: np.ndarray, work: Any) -> tuple:
    x_new, P_new, nu, _, nis, ok, k = ekf_update(x, P, y, y_pred, Hm, R, gates)
    x_out[...] = x_new
    P_out[...] = P_new
    nu_out[...] = nu
    return nis, ok, k


def nees_into(X: np.ndarray, X_hat: np.ndarray, P: np.ndarray, L: np.ndarray, work: np.ndarray) -> Any:
    return nees(X, X_hat, P)


LOWERED = {"matmul": matmul, "matmul_nt": matmul_nt, "cholesky": cholesky,
           "solve_lower": solve_lower, "cho_solve": cho_solve,
           "covariance_predict": covariance_predict, "kalman_update": kalman_update,
           "ekf_update": ekf_update, "nees": nees,
           "matmul_into": matmul_into, "matmul_nt_into": matmul_nt_into,
           "cholesky_into": cholesky_into, "solve_lower_into": solve_lower_into,
           "cho_solve_into": cho_solve_into, "sum_squares": sum_squares,
           "covariance_predict_into": covariance_predict_into,
           "kalman_update_into": kalman_update_into, "ekf_update_into": ekf_update_into,
           "nees_into": nees_into}
