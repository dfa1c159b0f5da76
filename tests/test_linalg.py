"""The compiled linear-algebra primitives against numpy's, on random matrices."""

import numpy as np
import pytest

from quadsmc import linalg


@pytest.fixture(scope="module")
def jit():
    import numba

    from quadsmc.engine.jit import compiled

    K = compiled()  # registers the overloads; solve3 and matmul3 are compiled kernels
    solve3, matmul3 = K.solve3, K.matmul3

    @numba.njit
    def run(A, B, v, S, b3, A3):
        return (linalg.matmul(A, B), linalg.matmul(A, v), linalg.matmul_nt(A, B),
                linalg.cholesky(S), linalg.cho_solve(linalg.cholesky(S), B),
                linalg.solve_lower(linalg.cholesky(S), v), solve3(A3, b3), matmul3(A3, b3))
    return run


def test_compiled_primitives_match_numpy(jit):
    rng = np.random.default_rng(1)
    for n in (1, 3, 6, 12):
        A = rng.normal(size=(n, n))
        A[rng.random((n, n)) < 0.3] = 0.0  # the zero-skipping paths
        B = rng.normal(size=(n, n))
        v = rng.normal(size=n)
        G = rng.normal(size=(n, n))
        S = G @ G.T + n * np.eye(n)
        A3 = rng.normal(size=(3, 3)) + 3 * np.eye(3)
        b3 = rng.normal(size=3)
        mm, mv, mnt, L, cs, sl, s3, m3 = jit(A, B, v, S, b3, A3)
        np.testing.assert_allclose(mm, A @ B, atol=1e-12)
        np.testing.assert_allclose(mv, A @ v, atol=1e-12)
        np.testing.assert_allclose(mnt, A @ B.T, atol=1e-12)
        np.testing.assert_allclose(L, np.linalg.cholesky(S), atol=1e-12)
        np.testing.assert_allclose(cs, np.linalg.solve(S, B), atol=1e-10)
        np.testing.assert_allclose(sl, np.linalg.solve(np.linalg.cholesky(S), v), atol=1e-10)
        np.testing.assert_allclose(s3, np.linalg.solve(A3, b3), atol=1e-12)
        np.testing.assert_allclose(m3, A3 @ b3, atol=1e-14)
        # the Python versions are numpy's
        np.testing.assert_allclose(linalg.solve3(A3, b3), np.linalg.solve(A3, b3), atol=1e-12)


def test_compiled_cholesky_refuses_indefinite(jit):
    S = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(np.linalg.LinAlgError):
        jit(np.eye(3), np.eye(3), np.ones(3), S, np.ones(3), np.eye(3) * 2)
    with pytest.raises(np.linalg.LinAlgError):
        linalg.solve3(np.zeros((3, 3)), np.ones(3))


def test_compiled_symmetric_and_triangular_kernels_match_numpy():
    import numba

    from quadsmc.engine.jit import compiled

    compiled()  # registers the overloads

    @numba.njit
    def run(F, T, Q, P, W, x, w, L, B, o1, o2, o3, o4):
        linalg.sym_matmul_add_into(F, T, Q, o1)
        linalg.sym_sub_gram_into(P, W, o2)
        linalg.plus_tmatvec_into(x, W, w, o3)
        linalg.solve_lower_into(L, B, o4)

    rng = np.random.default_rng(7)
    for n, k in ((1, 1), (6, 3), (12, 6), (18, 6)):
        F = rng.normal(size=(n, n))
        F[rng.random((n, n)) < 0.4] = 0.0
        G = rng.normal(size=(n, n))
        P = G @ G.T + n * np.eye(n)
        T = (F @ P).T
        Q = np.diag(rng.random(n))
        W = rng.normal(size=(k, n))
        x, w = rng.normal(size=n), rng.normal(size=k)
        Lk = np.linalg.cholesky(np.cov(rng.normal(size=(k, 3 * k))) + np.eye(k))
        B = rng.normal(size=(k, n))
        outs = [np.full((n, n), np.nan), np.full((n, n), np.nan), np.full(n, np.nan),
                np.full((k, n), np.nan)]
        run(F, T, Q, P, W, x, w, Lk, B, *outs)
        py = [np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty((k, n))]
        linalg.sym_matmul_add_into(F, T, Q, py[0])
        linalg.sym_sub_gram_into(P, W, py[1])
        linalg.plus_tmatvec_into(x, W, w, py[2])
        linalg.solve_lower_into(Lk, B, py[3])
        for got, want, ref in zip(outs, py, (F @ P @ F.T + Q, P - W.T @ W, x + W.T @ w,
                                              np.linalg.solve(Lk, B)), strict=True):
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(want, ref, rtol=1e-12, atol=1e-12)
        for M in (*outs[:2], *py[:2]):  # symmetric to the bit, both paths
            assert np.array_equal(M, M.T)
