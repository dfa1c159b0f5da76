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

# The width of the quadrotor's state (eq. 12): the compiled kernels unroll a row of this
# width (a loop of a constant count), the same sums in the same order. Unrolled, the EKF's
# covariance predict took 0.68 of the time of a loop over a row of any width, whose trip
# count LLVM does not know (docs/benchmarks.md, 2026-12-25).
ROW = 12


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


def matmul_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A @ B (`matmul`) written into out (not A or B)."""
    out[...] = A @ B


def matmul_nt_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A @ B.T (`matmul_nt`) written into out (not A or B)."""
    out[...] = A @ B.T


def cholesky_into(A: np.ndarray, L: np.ndarray) -> None:
    """`cholesky` written into L (n x n; not A)."""
    L[...] = np.linalg.cholesky(A)


def cho_solve_into(L: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """`cho_solve` written into out (B's shape; not L or B)."""
    out[...] = scipy.linalg.cho_solve((L, True), B)


def solve_lower_into(L: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """`solve_lower` written into out (b's size; not b)."""
    out[...] = scipy.linalg.solve_triangular(L, b, lower=True)


def sum_squares(w: np.ndarray) -> float:
    """sum of w_i^2 (numpy's summation in Python, left to right compiled, as np.sum(w * w))."""
    return float(np.sum(w * w))


def put(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[:] = src (1-D, one size)."""
    dst[...] = src


def put2(dst: np.ndarray, src: np.ndarray) -> None:
    """dst[:, :] = src (2-D, one shape)."""
    dst[...] = src


def put_row(A: np.ndarray, n: int, v: np.ndarray) -> None:
    """A[n, :] = v."""
    A[n] = v


def transpose_into(A: np.ndarray, out: np.ndarray) -> None:
    """out = A^T (not A)."""
    out[...] = A.T


def add_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A + B (out may be A or B)."""
    np.add(A, B, out=out)


def scaled_into(c: float, B: np.ndarray, out: np.ndarray) -> None:
    """out = c B."""
    np.multiply(c, B, out=out)


def plus_scaled_into(A: np.ndarray, c: float, B: np.ndarray, out: np.ndarray) -> None:
    """out = A + c B (numpy's order: c B first; out may not be B)."""
    np.add(A, c * B, out=out)


def rk4_combine_into(X: np.ndarray | None, h6: float, k1: np.ndarray, k2: np.ndarray,
                     k3: np.ndarray, k4: np.ndarray, out: np.ndarray) -> None:
    """out = X + h6 (k1 + 2 k2 + 2 k3 + k4) (without X when it is None); k4 may be out."""
    v = h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    out[...] = v if X is None else X + v


def sub_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A - B (out may be A or B)."""
    np.subtract(A, B, out=out)


def add_outer_into(A: np.ndarray, c: float, d: np.ndarray, e: np.ndarray, out: np.ndarray) -> None:
    """out = A + c d e^T (numpy's order: the outer product, times c, added; out may be A)."""
    np.add(A, c * np.outer(d, e), out=out)


def symmetrize_into(A: np.ndarray, out: np.ndarray) -> None:
    """out = (A + A^T) / 2 (out may be A)."""
    out[...] = 0.5 * (A + A.T)


def sym_sum_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = (T + T^T) / 2 with T = A + B (out may be A)."""
    T = A + B
    out[...] = 0.5 * (T + T.T)


def _mirror_lower(M: np.ndarray, out: np.ndarray) -> None:
    out[...] = np.tril(M) + np.tril(M, -1).T


def sym_matmul_add_into(A: np.ndarray, B: np.ndarray, C: np.ndarray, out: np.ndarray) -> None:
    """out = A B + C for a product the caller knows is symmetric and a symmetric C
    (F (F P)^T + Q): its upper triangle computed, entry (i, j) as the sum over k of
    A[i, k] B[k, j] (A's zeros skipped) plus C[j, i], the lower mirrored, so out is symmetric
    to the bit (out not A, B, C)."""
    M = A @ B + C.T
    out[...] = np.triu(M) + np.triu(M, 1).T


def ldl_into(A: np.ndarray, U: np.ndarray, r: np.ndarray, T: np.ndarray) -> None:
    """A = U D U^T for a symmetric positive-definite A (left-looking, from its lower triangle):
    U unit lower (written below its diagonal, 1.0 on it, 0.0 above), r the pivots' reciprocals
    1 / d_j; T (A's shape) scratch, T[i, j] = U[i, j] d_j. One division a pivot, no square
    root. Raises numpy.linalg.LinAlgError at a pivot that is not positive."""
    n = A.shape[0]
    U[...] = np.eye(n)
    for j in range(n):
        T[j:, j] = A[j:, j] - T[j:, :j] @ U[j, :j]
        if not T[j, j] > 0.0:
            raise np.linalg.LinAlgError("Matrix is not positive definite")
        r[j] = 1.0 / T[j, j]
        U[j + 1:, j] = T[j + 1:, j] * r[j]


def solve_unit_lower_into(U: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = U^-1 b for a unit lower U (its diagonal not read), b 1-D or 2-D (every column):
    forward substitution without a division (out not b)."""
    out[...] = scipy.linalg.solve_triangular(U, b, lower=True, unit_diagonal=True)


def sym_sub_scaled_gram_into(P: np.ndarray, V: np.ndarray, r: np.ndarray, out: np.ndarray) -> None:
    """out = P - V^T diag(r) V (P symmetric): the lower triangle computed, entry (i, j) as
    P[i, j] - sum_k (V[k, i] r[k]) V[k, j], the upper mirrored (out not V)."""
    _mirror_lower(P - (V * r[:, None]).T @ V, out)


def plus_tmatvec_into(x: np.ndarray, V: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """out = x + V^T w, each entry x[i] + sum_k V[k, i] w[k] (out not x)."""
    out[...] = x + V.T @ w


def selection_into(H: np.ndarray, sel: np.ndarray) -> bool:
    """Whether every row of H selects one entry (a single 1.0, the rest 0.0); if so, sel[a]
    is row a's column. A measurement of entries of the state has such an H: then H P is a
    gather of P's rows (`rows_into`) and H P H^T of its entries (`block_into`)."""
    nz = H != 0.0
    if not (np.all(nz.sum(axis=1) == 1) and np.all(H[nz] == 1.0)):
        return False
    sel[0:H.shape[0]] = np.argmax(nz, axis=1)
    return True


def rows_into(P: np.ndarray, sel: np.ndarray, out: np.ndarray) -> None:
    """out[a, :] = P[sel[a], :] for the rows of out: H P for a selection H (`selection_into`),
    as the product gives it (0.0 + P[sel[a], c]: a product's sum starts at 0.0)."""
    out[...] = 0.0 + P[sel[0:out.shape[0]]]


def block_into(P: np.ndarray, sel: np.ndarray, out: np.ndarray) -> None:
    """out[a, b] = P[sel[a], sel[b]]: H P H^T for a selection H, as the products give it."""
    idx = sel[0:out.shape[0]]
    out[...] = 0.0 + P[np.ix_(idx, idx)]


def borrowed(x: object) -> object:
    """x itself in Python. Compiled: x with each of its arrays (in tuples and records too,
    recursively) replaced by a view of the same memory that holds no reference to it.

    numba counts the references to an array with atomic operations, at every call that takes
    it and every temporary made of it: in the generic loop, hundreds a step (`run_flight`).
    A view without an owner is skipped by that count (its reference is null). The caller
    must keep x itself alive while the views are used (`keep_alive`, after their last use).
    """
    return x


def keep_alive(x: object) -> None:
    """Marks x as used here: the arrays `borrowed` made views of live at least until this point."""


def matmul3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A @ b for a 3 x 3 A, written out (the same arithmetic in Python and compiled)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = A[i, 0] * b[0] + A[i, 1] * b[1] + A[i, 2] * b[2]
    return out


def solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a 3 x 3 A, by the adjugate (Cramer's rule); raises if A is singular
    (`solve3_entries`)."""
    x = np.empty(3)
    x[0], x[1], x[2] = solve3_entries(A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2],
                                      A[2, 0], A[2, 1], A[2, 2], b[0], b[1], b[2])
    return x


def solve3_entries(a00: float, a01: float, a02: float, a10: float, a11: float, a12: float,
                   a20: float, a21: float, a22: float, b0: float, b1: float, b2: float
                   ) -> tuple[float, float, float]:
    """`solve3` on A's entries row by row and b's: the three values of x."""
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0:
        raise np.linalg.LinAlgError("Singular matrix")
    c10 = a02 * a21 - a01 * a22
    c11 = a00 * a22 - a02 * a20
    c12 = a01 * a20 - a00 * a21
    c20 = a01 * a12 - a02 * a11
    c21 = a02 * a10 - a00 * a12
    c22 = a00 * a11 - a01 * a10
    return ((c00 * b0 + c10 * b1 + c20 * b2) / det, (c01 * b0 + c11 * b1 + c21 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det)


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with (L L^T) X = B, L lower triangular, B 2-D."""
    return scipy.linalg.cho_solve((L, True), B)


def solve_lower(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with L x = b, L lower triangular, b 1-D (forward substitution)."""
    return scipy.linalg.solve_triangular(L, b, lower=True)


_registered = False
# borrowed and keep_alive as numba intrinsics (register_overloads fills it)
INTRINSICS: dict = {}


def register_overloads() -> None:
    """Give numba loop implementations of the primitives (idempotent)."""
    global _registered
    if _registered:
        return
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic, overload

    @overload(matmul, jit_options={"cache": True})
    def _matmul(A, B):
        if isinstance(B, types.Array) and B.ndim == 1:
            def impl(A, B):
                out = np.empty(A.shape[0])
                matmul_into(A, B, out)
                return out
            return impl

        def impl2(A, B):
            out = np.empty((A.shape[0], B.shape[1]))
            matmul_into(A, B, out)
            return out
        return impl2

    @overload(matmul_into, jit_options={"cache": True})
    def _matmul_into(A, B, out):
        if isinstance(B, types.Array) and B.ndim == 1:
            def impl(A, B, out):
                n, k = A.shape
                for i in range(n):
                    s = 0.0
                    for j in range(k):
                        s += A[i, j] * B[j]
                    out[i] = s
            return impl

        def impl2(A, B, out):
            n, k = A.shape
            m = B.shape[1]
            if m == ROW:  # the same sums, a row's axpy unrolled (ROW)
                for i in range(n):
                    for c in range(ROW):
                        out[i, c] = 0.0
                    for j in range(k):
                        a = A[i, j]
                        if a != 0.0:
                            for c in range(ROW):
                                out[i, c] += a * B[j, c]
                return
            for i in range(n):
                for c in range(m):
                    out[i, c] = 0.0
                for j in range(k):
                    a = A[i, j]
                    if a != 0.0:
                        for c in range(m):
                            out[i, c] += a * B[j, c]
        return impl2

    @overload(matmul_nt, jit_options={"cache": True})
    def _matmul_nt(A, B):
        def impl(A, B):
            out = np.empty((A.shape[0], B.shape[0]))
            matmul_nt_into(A, B, out)
            return out
        return impl

    @overload(matmul_nt_into, jit_options={"cache": True})
    def _matmul_nt_into(A, B, out):
        def impl(A, B, out):
            n, k = A.shape
            m = B.shape[0]
            for i in range(n):  # rows of both factors are contiguous: a dot product each
                for c in range(m):
                    s = 0.0
                    for j in range(k):
                        s += A[i, j] * B[c, j]
                    out[i, c] = s
        return impl

    @overload(cholesky, jit_options={"cache": True})
    def _cholesky(A):
        def impl(A):
            L = np.empty((A.shape[0], A.shape[0]))
            cholesky_into(A, L)
            return L
        return impl

    @overload(cholesky_into, jit_options={"cache": True})
    def _cholesky_into(A, L):
        def impl(A, L):
            n = A.shape[0]
            for i in range(n):
                for j in range(n):
                    L[i, j] = 0.0
            for j in range(n):
                s = A[j, j]
                for k in range(j):
                    s -= L[j, k] * L[j, k]
                if not s > 0.0:
                    raise np.linalg.LinAlgError("Matrix is not positive definite")
                d = np.sqrt(s)
                L[j, j] = d
                i = j + 1
                while i + 4 <= n:  # four rows' sums at once: four chains, not one
                    s0 = A[i, j]
                    s1 = A[i + 1, j]
                    s2 = A[i + 2, j]
                    s3 = A[i + 3, j]
                    for k in range(j):
                        c = L[j, k]
                        s0 -= L[i, k] * c
                        s1 -= L[i + 1, k] * c
                        s2 -= L[i + 2, k] * c
                        s3 -= L[i + 3, k] * c
                    L[i, j] = s0 / d
                    L[i + 1, j] = s1 / d
                    L[i + 2, j] = s2 / d
                    L[i + 3, j] = s3 / d
                    i += 4
                while i < n:
                    s = A[i, j]
                    for k in range(j):
                        s -= L[i, k] * L[j, k]
                    L[i, j] = s / d
                    i += 1
        return impl

    @overload(cho_solve, jit_options={"cache": True})
    def _cho_solve(L, B):
        def impl(L, B):
            Z = np.empty(B.shape)
            cho_solve_into(L, B, Z)
            return Z
        return impl

    @overload(cho_solve_into, jit_options={"cache": True})
    def _cho_solve_into(L, B, Z):
        def impl(L, B, Z):
            n, k = B.shape
            for i in range(n):
                for c in range(k):
                    Z[i, c] = B[i, c]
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
        return impl

    @overload(solve_lower, jit_options={"cache": True})
    def _solve_lower(L, b):
        def impl(L, b):
            x = np.empty(b.size)
            solve_lower_into(L, b, x)
            return x
        return impl

    @overload(solve_lower_into, jit_options={"cache": True})
    def _solve_lower_into(L, b, x):
        def impl(L, b, x):
            n = b.size
            for i in range(n):
                s = b[i]
                for j in range(i):
                    s -= L[i, j] * x[j]
                x[i] = s / L[i, i]
        return impl

    @overload(put, jit_options={"cache": True})
    def _put(dst, src):
        def impl(dst, src):
            for i in range(src.shape[0]):
                dst[i] = src[i]
        return impl

    @overload(put2, jit_options={"cache": True})
    def _put2(dst, src):
        def impl(dst, src):
            for i in range(src.shape[0]):
                for j in range(src.shape[1]):
                    dst[i, j] = src[i, j]
        return impl

    @overload(put_row, jit_options={"cache": True})
    def _put_row(A, n, v):
        def impl(A, n, v):
            for i in range(v.size):
                A[n, i] = v[i]
        return impl

    @overload(transpose_into, jit_options={"cache": True})
    def _transpose_into(A, out):
        def impl(A, out):
            if out.shape[1] == ROW:
                for i in range(out.shape[0]):
                    for j in range(ROW):
                        out[i, j] = A[j, i]
                return
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = A[j, i]
        return impl

    def _elementwise(ndim, one, two):
        return one if ndim == 1 else two

    @overload(add_into, jit_options={"cache": True})
    def _add_into(A, B, out):
        def one(A, B, out):
            for i in range(out.shape[0]):
                out[i] = A[i] + B[i]

        def two(A, B, out):
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = A[i, j] + B[i, j]
        return _elementwise(out.ndim, one, two)

    @overload(scaled_into, jit_options={"cache": True})
    def _scaled_into(c, B, out):
        def one(c, B, out):
            for i in range(out.shape[0]):
                out[i] = c * B[i]

        def two(c, B, out):
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = c * B[i, j]
        return _elementwise(out.ndim, one, two)

    @overload(plus_scaled_into, jit_options={"cache": True})
    def _plus_scaled_into(A, c, B, out):
        def one(A, c, B, out):
            for i in range(out.shape[0]):
                out[i] = A[i] + c * B[i]

        def two(A, c, B, out):
            if out.shape[1] == ROW:
                for i in range(out.shape[0]):
                    for j in range(ROW):
                        out[i, j] = A[i, j] + c * B[i, j]
                return
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = A[i, j] + c * B[i, j]
        return _elementwise(out.ndim, one, two)

    @overload(rk4_combine_into, jit_options={"cache": True})
    def _rk4_combine_into(X, h6, k1, k2, k3, k4, out):
        if isinstance(X, types.NoneType):
            def none2(X, h6, k1, k2, k3, k4, out):
                for i in range(out.shape[0]):
                    for j in range(out.shape[1]):
                        out[i, j] = h6 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])
            return none2

        def one(X, h6, k1, k2, k3, k4, out):
            for i in range(out.shape[0]):
                out[i] = X[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

        def two(X, h6, k1, k2, k3, k4, out):
            if out.shape[1] == ROW:
                for i in range(out.shape[0]):
                    for j in range(ROW):
                        out[i, j] = X[i, j] + h6 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])
                return
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = X[i, j] + h6 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])
        return _elementwise(out.ndim, one, two)

    @overload(sub_into, jit_options={"cache": True})
    def _sub_into(A, B, out):
        def one(A, B, out):
            for i in range(out.shape[0]):
                out[i] = A[i] - B[i]

        def two(A, B, out):
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = A[i, j] - B[i, j]
        return _elementwise(out.ndim, one, two)

    @overload(add_outer_into, jit_options={"cache": True})
    def _add_outer_into(A, c, d, e, out):
        def impl(A, c, d, e, out):
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = A[i, j] + c * (d[i] * e[j])
        return impl

    @overload(symmetrize_into, jit_options={"cache": True})
    def _symmetrize_into(A, out):
        def impl(A, out):
            for i in range(out.shape[0]):
                for j in range(i + 1):
                    v = 0.5 * (A[i, j] + A[j, i])
                    out[i, j] = v
                    out[j, i] = v
        return impl

    @overload(sym_sum_into, jit_options={"cache": True})
    def _sym_sum_into(A, B, out):
        def impl(A, B, out):
            for i in range(out.shape[0]):
                for j in range(i + 1):
                    v = 0.5 * ((A[i, j] + B[i, j]) + (A[j, i] + B[j, i]))
                    out[i, j] = v
                    out[j, i] = v
        return impl

    @overload(sym_matmul_add_into, jit_options={"cache": True})
    def _sym_matmul_add_into(A, B, C, out):
        def impl(A, B, C, out):
            n = out.shape[0]
            k = A.shape[1]
            for i in range(n):  # row i's upper part, a contiguous axpy per nonzero of A
                if n == ROW:  # the whole row, unrolled (ROW); its lower part is overwritten
                    for j in range(ROW):
                        out[i, j] = 0.0
                    for m in range(k):
                        a = A[i, m]
                        if a != 0.0:
                            for j in range(ROW):
                                out[i, j] += a * B[m, j]
                else:
                    for j in range(i, n):
                        out[i, j] = 0.0
                    for m in range(k):
                        a = A[i, m]
                        if a != 0.0:
                            for j in range(i, n):
                                out[i, j] += a * B[m, j]
                for j in range(i, n):
                    out[i, j] += C[j, i]
            for i in range(n):
                for j in range(i):
                    out[i, j] = out[j, i]
        return impl

    @overload(ldl_into, jit_options={"cache": True})
    def _ldl_into(A, U, r, T):
        def impl(A, U, r, T):
            n = A.shape[0]
            for i in range(n):
                for j in range(n):
                    U[i, j] = 1.0 if i == j else 0.0
            for j in range(n):
                for i in range(j, n):
                    s = 0.0
                    for k in range(j):
                        s += T[i, k] * U[j, k]
                    T[i, j] = A[i, j] - s
                if not T[j, j] > 0.0:
                    raise np.linalg.LinAlgError("Matrix is not positive definite")
                rj = 1.0 / T[j, j]
                r[j] = rj
                for i in range(j + 1, n):
                    U[i, j] = T[i, j] * rj
        return impl

    @overload(solve_unit_lower_into, jit_options={"cache": True})
    def _solve_unit_lower_into(U, b, out):
        if isinstance(b, types.Array) and b.ndim == 2:
            def impl2(U, b, out):
                n, m = b.shape
                if m == ROW:  # the same sums, a row's axpy unrolled (ROW)
                    for i in range(n):
                        for c in range(ROW):
                            out[i, c] = 0.0
                        for j in range(i):
                            a = U[i, j]
                            for c in range(ROW):
                                out[i, c] += a * out[j, c]
                        for c in range(ROW):
                            out[i, c] = b[i, c] - out[i, c]
                    return
                for i in range(n):  # the sum of the rows above first, then b less it
                    for c in range(m):
                        out[i, c] = 0.0
                    for j in range(i):
                        a = U[i, j]
                        for c in range(m):
                            out[i, c] += a * out[j, c]
                    for c in range(m):
                        out[i, c] = b[i, c] - out[i, c]
            return impl2

        def impl(U, b, out):
            for i in range(b.size):
                s = 0.0
                for j in range(i):
                    s += U[i, j] * out[j]
                out[i] = b[i] - s
        return impl

    @overload(sym_sub_scaled_gram_into, jit_options={"cache": True})
    def _sym_sub_scaled_gram_into(P, V, r, out):
        def impl(P, V, r, out):
            n = out.shape[0]
            k = V.shape[0]
            for i in range(n):  # each entry's sum in a register (k is small)
                j = 0
                while j + 4 <= i + 1:  # four entries' sums at once: four chains, not one
                    s0 = 0.0
                    s1 = 0.0
                    s2 = 0.0
                    s3 = 0.0
                    for q in range(k):
                        a = V[q, i] * r[q]
                        s0 += a * V[q, j]
                        s1 += a * V[q, j + 1]
                        s2 += a * V[q, j + 2]
                        s3 += a * V[q, j + 3]
                    out[i, j] = P[i, j] - s0
                    out[i, j + 1] = P[i, j + 1] - s1
                    out[i, j + 2] = P[i, j + 2] - s2
                    out[i, j + 3] = P[i, j + 3] - s3
                    j += 4
                while j <= i:
                    s = 0.0
                    for q in range(k):
                        s += (V[q, i] * r[q]) * V[q, j]
                    out[i, j] = P[i, j] - s
                    j += 1
            for i in range(n):
                for j in range(i + 1, n):
                    out[i, j] = out[j, i]
        return impl

    @overload(plus_tmatvec_into, jit_options={"cache": True})
    def _plus_tmatvec_into(x, W, w, out):
        def impl(x, W, w, out):
            n = out.shape[0]
            if n == ROW:  # the same sums, unrolled (ROW)
                for c in range(ROW):
                    out[c] = 0.0
                for r in range(w.shape[0]):
                    a = w[r]
                    for c in range(ROW):
                        out[c] += a * W[r, c]
                for c in range(ROW):
                    out[c] = x[c] + out[c]
                return
            for c in range(n):
                out[c] = 0.0
            for r in range(w.shape[0]):
                a = w[r]
                for c in range(n):
                    out[c] += a * W[r, c]
            for c in range(n):
                out[c] = x[c] + out[c]
        return impl

    @overload(selection_into, jit_options={"cache": True})
    def _selection_into(H, sel):
        def impl(H, sel):
            k, n = H.shape
            for a in range(k):
                col = -1
                for j in range(n):
                    h = H[a, j]
                    if h != 0.0:
                        if h != 1.0 or col >= 0:
                            return False
                        col = j
                if col < 0:
                    return False
                sel[a] = col
            return True
        return impl

    @overload(rows_into, jit_options={"cache": True})
    def _rows_into(P, sel, out):
        def impl(P, sel, out):
            if out.shape[1] == ROW:
                for a in range(out.shape[0]):
                    r = sel[a]
                    for c in range(ROW):
                        out[a, c] = 0.0 + P[r, c]
                return
            for a in range(out.shape[0]):
                r = sel[a]
                for c in range(out.shape[1]):
                    out[a, c] = 0.0 + P[r, c]
        return impl

    @overload(block_into, jit_options={"cache": True})
    def _block_into(P, sel, out):
        def impl(P, sel, out):
            for a in range(out.shape[0]):
                r = sel[a]
                for b in range(out.shape[1]):
                    out[a, b] = 0.0 + P[r, sel[b]]
        return impl

    @intrinsic
    def _views(typingctx, x):  # noqa: ANN001, ANN202 - numba's intrinsic protocol
        """x with every array in it (through tuples and records) a view without an owner, in
        one pass over the whole value."""
        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            def view(ty, value):  # noqa: ANN001, ANN202
                if isinstance(ty, types.Array):
                    ary = context.make_array(ty)(context, builder, value=value)
                    ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
                    ary.parent = cgutils.get_null_value(ary.parent.type)
                    return ary._getvalue()
                if isinstance(ty, types.BaseTuple):  # a tuple or record: its fields, in place
                    for i, item in enumerate(ty.types):
                        value = builder.insert_value(
                            value, view(item, builder.extract_value(value, i)), i)
                return value
            return view(sig.args[0], args[0])
        return x(x), codegen

    @intrinsic
    def _kept(typingctx, x):  # noqa: ANN001, ANN202
        """A use of x that emits nothing: x is alive (not released) until here."""
        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            return context.get_dummy_value()
        return types.none(x), codegen

    @overload(borrowed)
    def _borrowed(x):
        return lambda x: _views(x)

    @overload(keep_alive)
    def _keep_alive(x):
        return lambda x: _kept(x)

    # The intrinsics themselves, for a caller to bind in place of the two functions: a call of
    # the overloads is a function of its own taking the whole value (in the generic loop, 49
    # arrays and records flattened into arguments: 7 s of its compile), an intrinsic is code
    # in the caller's body.
    INTRINSICS.update(borrowed=_views, keep_alive=_kept)

    @overload(sum_squares, jit_options={"cache": True})
    def _sum_squares(w):
        def impl(w):
            s = 0.0
            for i in range(w.size):
                s += w[i] * w[i]
            return s
        return impl

    _registered = True
