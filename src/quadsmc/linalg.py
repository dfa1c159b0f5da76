"""Small dense linear-algebra primitives used by the kernels.

In Python they are numpy's (BLAS, LAPACK). When the engine compiles the kernels, numba
overloads (`register_overloads`) replace them with plain loops: for the 3 x 3 to 12 x 12
matrices of this problem a loop with its inner dimension vectorised beats a BLAS or LAPACK
call, whose fixed cost is larger than the arithmetic. `matmul` skips exact zeros of its left
factor, which changes no result: the model's Jacobians and the measurement matrices are sparse.
The two implementations compute the same thing; tests/test_linalg.py checks one against the other.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B for 2-D A and 2-D B, or 2-D A and 1-D B."""
    return A @ B


def matmul_nt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B.T (2-D)."""
    return A @ B.T


def cholesky(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor L of a symmetric positive-definite A (L L^T = A); raises
    numpy.linalg.LinAlgError if A is not positive-definite."""
    return np.linalg.cholesky(A)


def matmul3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A @ b for a 3 x 3 A, written out (the same arithmetic in Python and compiled)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = A[i, 0] * b[0] + A[i, 1] * b[1] + A[i, 2] * b[2]
    return out


def solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a 3 x 3 A, by the adjugate (Cramer's rule); raises if A is singular."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if det == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    x = np.empty(3)
    x[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    x[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    x[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
    return x


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with (L L^T) X = B, L lower triangular, B 2-D."""
    return scipy.linalg.cho_solve((L, True), B)


def solve_lower(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with L x = b, L lower triangular, b 1-D (forward substitution)."""
    return scipy.linalg.solve_triangular(L, b, lower=True)


_registered = False


def register_overloads() -> None:
    """Give numba loop implementations of the primitives (idempotent)."""
    global _registered
    if _registered:
        return
    from numba import types
    from numba.extending import overload

    @overload(matmul, jit_options={"cache": True})
    def _matmul(A, B):
        if isinstance(B, types.Array) and B.ndim == 1:
            def impl(A, B):
                n, k = A.shape
                out = np.zeros(n)
                for i in range(n):
                    s = 0.0
                    for j in range(k):
                        s += A[i, j] * B[j]
                    out[i] = s
                return out
            return impl

        def impl2(A, B):
            n, k = A.shape
            m = B.shape[1]
            out = np.zeros((n, m))
            for i in range(n):
                for j in range(k):
                    a = A[i, j]
                    if a != 0.0:
                        for c in range(m):
                            out[i, c] += a * B[j, c]
            return out
        return impl2

    @overload(matmul_nt, jit_options={"cache": True})
    def _matmul_nt(A, B):
        def impl(A, B):
            n, k = A.shape
            m = B.shape[0]
            out = np.empty((n, m))
            for i in range(n):  # rows of both factors are contiguous: a dot product each
                for c in range(m):
                    s = 0.0
                    for j in range(k):
                        s += A[i, j] * B[c, j]
                    out[i, c] = s
            return out
        return impl

    @overload(cholesky, jit_options={"cache": True})
    def _cholesky(A):
        def impl(A):
            n = A.shape[0]
            L = np.zeros((n, n))
            for j in range(n):
                s = A[j, j]
                for k in range(j):
                    s -= L[j, k] * L[j, k]
                if not s > 0.0:
                    raise np.linalg.LinAlgError("Matrix is not positive definite")
                d = np.sqrt(s)
                L[j, j] = d
                for i in range(j + 1, n):
                    s = A[i, j]
                    for k in range(j):
                        s -= L[i, k] * L[j, k]
                    L[i, j] = s / d
            return L
        return impl

    @overload(cho_solve, jit_options={"cache": True})
    def _cho_solve(L, B):
        def impl(L, B):
            n, k = B.shape
            Z = B.copy()
            for i in range(n):  # L Z = B, all columns at once (rows are contiguous)
                for j in range(i):
                    a = L[i, j]
                    for c in range(k):
                        Z[i, c] -= a * Z[j, c]
                d = L[i, i]
                for c in range(k):
                    Z[i, c] /= d
            for i in range(n - 1, -1, -1):  # L^T X = Z
                for j in range(i + 1, n):
                    a = L[j, i]
                    for c in range(k):
                        Z[i, c] -= a * Z[j, c]
                d = L[i, i]
                for c in range(k):
                    Z[i, c] /= d
            return Z
        return impl

    @overload(solve_lower, jit_options={"cache": True})
    def _solve_lower(L, b):
        def impl(L, b):
            n = b.size
            x = np.empty(n)
            for i in range(n):
                s = b[i]
                for j in range(i):
                    s -= L[i, j] * x[j]
                x[i] = s / L[i, i]
            return x
        return impl

    _registered = True
