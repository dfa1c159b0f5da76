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
    def run(F, T, Q, P, V, r, x, w, S, B, o1, o2, o3, U, rr, TT, o4, o5):
        linalg.sym_matmul_add_into(F, T, Q, o1)
        linalg.sym_sub_scaled_gram_into(P, V, r, o2)
        linalg.plus_tmatvec_into(x, V, w, o3)
        linalg.ldl_into(S, U, rr, TT)
        linalg.solve_unit_lower_into(U, B, o4)
        linalg.solve_unit_lower_into(U, B[:, 0].copy(), o5)

    rng = np.random.default_rng(7)
    for n, k in ((1, 1), (6, 3), (12, 6), (18, 6)):
        F = rng.normal(size=(n, n))
        F[rng.random((n, n)) < 0.4] = 0.0
        G = rng.normal(size=(n, n))
        P = G @ G.T + n * np.eye(n)
        Q = np.diag(rng.random(n))
        V = rng.normal(size=(k, n))
        r = rng.random(k) + 0.5
        x, w = rng.normal(size=n), rng.normal(size=k)
        A = rng.normal(size=(k, 3 * k))
        S = A @ A.T + np.eye(k)
        B = rng.normal(size=(k, n))
        FP = F @ P
        T = FP.T.copy()
        d = np.linalg.cholesky(S).diagonal() ** 2  # S = U D U^T: D is the squared Cholesky diagonal
        Uref = np.linalg.cholesky(S) / np.sqrt(d)
        refs = (F @ FP.T + Q, P - V.T @ np.diag(r) @ V, x + V.T @ w, Uref, 1.0 / d,
                np.linalg.solve(Uref, B), np.linalg.solve(Uref, B[:, 0]))
        for path in ("compiled", "python"):
            o = [np.full((n, n), np.nan), np.full((n, n), np.nan), np.full(n, np.nan),
                 np.full((k, k), np.nan), np.full(k, np.nan), np.full((k, k), np.nan),
                 np.full((k, n), np.nan), np.full(k, np.nan)]
            if path == "compiled":
                run(F, T, Q, P, V, r, x, w, S, B, o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7])
            else:
                linalg.sym_matmul_add_into(F, T, Q, o[0])
                linalg.sym_sub_scaled_gram_into(P, V, r, o[1])
                linalg.plus_tmatvec_into(x, V, w, o[2])
                linalg.ldl_into(S, o[3], o[4], o[5])
                linalg.solve_unit_lower_into(o[3], B, o[6])
                linalg.solve_unit_lower_into(o[3], B[:, 0].copy(), o[7])
            for got, ref in zip((o[0], o[1], o[2], o[3], o[4], o[6], o[7]), refs, strict=True):
                np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-11, err_msg=path)
            for M in o[:2]:  # symmetric to the bit
                assert np.array_equal(M, M.T), path
            if path == "compiled":  # the generated tier's terms in its order (engine/lower.py)
                for i in range(n):
                    for j in range(i + 1):
                        s = 0.0
                        for m in range(n):
                            if F[j, m] != 0.0:
                                s += float(FP[i, m]) * float(F[j, m])
                        assert o[0][i, j] == s + float(Q[i, j]), (n, i, j)
                        s = 0.0
                        for q in range(k):
                            s += float(V[q, i]) * float(r[q]) * float(V[q, j])
                        assert o[1][i, j] == float(P[i, j]) - s, (n, i, j)
    bad = np.diag([1.0, 2.0, -1e-9])
    with pytest.raises(np.linalg.LinAlgError):
        run(np.eye(3), np.eye(3), np.eye(3), np.eye(3), np.ones((1, 3)), np.ones(1), np.ones(3),
            np.ones(1), bad, np.ones((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3),
            np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty(3))
    with pytest.raises(np.linalg.LinAlgError):
        linalg.ldl_into(bad, np.empty((3, 3)), np.empty(3), np.empty((3, 3)))


def test_the_unrolled_and_blocked_forms_add_the_same_sums_as_the_plain_loops():
    """A row of the state's width (linalg.ROW) is unrolled, and the Cholesky columns and
    P - V^T D^-1 V take four sums at once: each entry's terms in the plain loop's order, so a
    13-wide operand's first 12 columns (the plain loop), or a 13 x 13 matrix's leading block,
    are the same to the bit."""
    import numba

    from quadsmc.engine.jit import compiled

    compiled()

    @numba.njit
    def run(A, B, U, C, M, L, x, w, W, o_mm, o_su, o_pt):
        linalg.matmul_into(A, B, o_mm)
        linalg.solve_unit_lower_into(U, C, o_su)
        linalg.cholesky_into(M, L)
        linalg.plus_tmatvec_into(x, W, w, o_pt)

    rng = np.random.default_rng(3)
    A = rng.normal(size=(12, 12))
    A[rng.random((12, 12)) < 0.5] = 0.0
    B = rng.normal(size=(12, 13))
    U = np.tril(rng.normal(size=(6, 6)), -1) + np.eye(6)
    C = rng.normal(size=(6, 13))
    G = rng.normal(size=(13, 13))
    M = G @ G.T + 13 * np.eye(13)
    x, W, w = rng.normal(size=13), rng.normal(size=(6, 13)), rng.normal(size=6)
    wide = [np.empty((12, 13)), np.empty((6, 13)), np.empty((13, 13)), np.empty(13)]
    run(A, B, U, C, M, wide[2], x, w, W, wide[0], wide[1], wide[3])
    row = [np.empty((12, 12)), np.empty((6, 12)), np.empty((12, 12)), np.empty(12)]
    run(A, B[:, :12].copy(), U, C[:, :12].copy(), M[:12, :12].copy(), row[2], x[:12].copy(), w,
        W[:, :12].copy(), row[0], row[1], row[3])
    assert linalg.ROW == 12
    assert np.array_equal(row[0], wide[0][:, :12])
    assert np.array_equal(row[1], wide[1][:, :12])
    assert np.array_equal(np.tril(row[2]), np.tril(wide[2][:12, :12]))
    assert np.array_equal(row[3], wide[3][:12])
    np.testing.assert_allclose(row[0], A @ B[:, :12], rtol=1e-12, atol=1e-12)
