"""The NEES: its elimination against numpy's solve, the lanes pass (nees_rows) against it to
the bit, and a covariance that is not positive definite failing a flight where it occurs."""

from dataclasses import replace

import numpy as np
import pytest

from quadsmc.estimation.quadrotor import (
    NEES_LANES,
    nees_flush,
    nees_into,
    nees_record,
    nees_rows,
    nees_rows_work,
    pack_covariance_into,
)
from quadsmc.scenario import load_scenario


def _spd(rng: np.random.Generator, n: int = 12) -> np.ndarray:
    A = rng.standard_normal((n, n))
    return A @ A.T + 0.1 * np.eye(n)


def test_nees_equals_the_quadratic_form_by_numpy() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        P = _spd(rng) * 10.0 ** rng.uniform(-6, 2)
        e = rng.standard_normal(12) * np.sqrt(np.diag(P))
        X, X_hat = rng.standard_normal(12), np.zeros(12)
        X_hat = X - e
        ref = e @ np.linalg.solve(P, e)
        got = nees_into(X, X_hat, P, np.empty((12, 12)), np.empty((2, 12)))
        assert abs(got - ref) <= 1e-12 * ref


def test_a_covariance_not_positive_definite_raises() -> None:
    P = np.eye(12)
    P[5, 5] = -1e-9
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        nees_into(np.ones(12), np.zeros(12), P, np.empty((12, 12)), np.empty((2, 12)))


@pytest.mark.parametrize(("first", "count", "every"), [(0, NEES_LANES, 1), (3, 10, 2), (0, 1, 5)])
def test_the_lanes_pass_is_the_scalar_nees_to_the_bit(first: int, count: int, every: int) -> None:
    from quadsmc.engine.jit import compiled

    rng = np.random.default_rng(first + count)
    rows = count * every + 3
    X, X_hat = rng.standard_normal((rows, 12)), rng.standard_normal((rows, 12))
    Ps = [_spd(rng) for _ in range(count)]
    rec = nees_record(12)
    rec[...] = np.nan  # lanes not packed hold anything: they must not matter
    for c in range(first, count):
        pack_covariance_into(Ps[c], rec, c - first)
    for fn in (nees_rows, compiled().nees_rows):
        out = np.full(rows, np.nan)
        assert fn(rec, X, X_hat, out, first, count, every, nees_rows_work(12)) == -1
        for c in range(first, count):
            ref = nees_into(X[c * every], X_hat[c * every], Ps[c], np.empty((12, 12)),
                            np.empty((2, 12)))
            assert out[c * every] == ref
        written = np.isfinite(out)
        assert written.sum() == count - first


def test_the_first_bad_step_of_a_block_is_named_and_nothing_after_it_written() -> None:
    rng = np.random.default_rng(1)
    X, X_hat = rng.standard_normal((40, 12)), rng.standard_normal((40, 12))
    rec = nees_record(12)
    for c in range(10):
        P = _spd(rng)
        if c in (6, 8):
            P[3, 3] = -P[3, 3]
        pack_covariance_into(P, rec, c)
    out = np.full(40, np.nan)
    status = np.array([40, 0, 10, 0])
    with pytest.raises(np.linalg.LinAlgError):
        nees_flush(rec, X, X_hat, out, 2, nees_rows_work(12), status)
    assert status[0] == 12 and status[3] == 10  # step 6's row; the block is taken
    assert np.isfinite(out[0:12:2]).all() and np.isnan(out[12:]).all()


@pytest.mark.slow
def test_a_covariance_that_fails_fails_the_flight_at_its_row_on_both_paths() -> None:
    """P0 not positive definite in an entry no sensor measures (the update goes through): the
    NEES is taken NEES_LANES steps later, and the flight fails at row 0 all the same, as a
    factor of P in the loop at that step would have failed it."""
    from quadsmc.engine.single import fly_compiled
    from quadsmc.sim import build, finish, python_loop, run

    sc = load_scenario("paper", ["simulation.duration=0.3", "metrics.settle_time=0.1"])
    fl = build(sc)
    P0 = fl.estimator.cfg.P0.copy()
    P0[5, 5] = -1.0  # zd: not measured
    fl = replace(fl, estimator=replace(fl.estimator, cfg=fl.estimator.cfg._replace(P0=P0)))
    fast = fly_compiled(fl, sc)
    with np.errstate(over="ignore", invalid="ignore"):  # as sim.simulate flies it
        slow = finish(sc, fl, *run(fl, python_loop(fl)))
    for r in (fast, slow):
        assert r.metrics["failed"] and r.metrics["failure_reason"].startswith("LinAlgError")
        assert r.metrics["failure_time_s"] == 0.0 and r.arrays["t"].size == 1
