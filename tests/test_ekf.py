"""The generic EKF against FilterPy 2.0, and its invariants; the quadrotor EKF's consistency."""

import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter as FilterPyEKF
from scipy.stats import chi2

import quadsmc
from quadsmc.estimation import EstimatorSpec, ExtendedKalmanFilter, QuadrotorEKF
from quadsmc.estimation.ekf import gate_thresholds
from quadsmc.model import rk4_step, rk4_step_jacobian, white_accel_covariance
from quadsmc.params import QuadParams
from quadsmc.scenario import load_scenario
from quadsmc.sensors import selection_matrix

DT = 0.05


def f_turn(x, u):
    """A nonlinear 4-state problem: planar vehicle (px, py, speed, heading), u = (accel, turn rate)."""
    px, py, v, th = x
    return np.array([px + DT * v * math.cos(th), py + DT * v * math.sin(th), v + DT * u[0],
                     th + DT * u[1] + DT * 0.1 * math.sin(th)])


def F_turn(x, u):
    _, _, v, th = x
    return np.array([[1, 0, DT * math.cos(th), -DT * v * math.sin(th)],
                     [0, 1, DT * math.sin(th), DT * v * math.cos(th)],
                     [0, 0, 1, 0],
                     [0, 0, 0, 1 + DT * 0.1 * math.cos(th)]])


def h_rb(x):
    """Range and bearing from a beacon at (10, -5): a nonlinear measurement."""
    dx, dy = x[0] - 10.0, x[1] + 5.0
    return np.array([math.hypot(dx, dy), math.atan2(dy, dx)])


def H_rb(x):
    dx, dy = x[0] - 10.0, x[1] + 5.0
    r2 = dx * dx + dy * dy
    r = math.sqrt(r2)
    return np.array([[dx / r, dy / r, 0, 0], [-dy / r2, dx / r2, 0, 0]])


class _FP(FilterPyEKF):
    """FilterPy's EKF with the nonlinear f (its predict_x is linear by default)."""

    def __init__(self, f, n, m):
        super().__init__(n, m)
        self._f = f

    def predict_x(self, u=0):
        self.x = self._f(self.x.ravel(), u).reshape(-1, 1)


def _compare_with_filterpy(f, F, h, H, Q, R, x0, P0, us, ys):
    ours = ExtendedKalmanFilter(f, F, h, H, Q, R, x0, P0)
    fp = _FP(f, x0.size, R.shape[0])
    fp.x = x0.reshape(-1, 1).copy()
    fp.P, fp.Q, fp.R = P0.copy(), Q.copy(), R.copy()
    st = ours.init()
    worst = 0.0
    for u, y in zip(us, ys, strict=True):
        fp.F = F(fp.x.ravel(), u)  # FilterPy wants F set before predict, at the posterior
        fp.predict(u)
        st = ours.predict(st, u)
        worst = max(worst, np.max(np.abs(st.x - fp.x.ravel())), np.max(np.abs(st.P - fp.P)))
        fp.update(y.reshape(-1, 1), lambda x: H(x.ravel()), lambda x: h(x.ravel()).reshape(-1, 1))
        st, info = ours.update(st, y)
        assert st.x.shape == x0.shape and info.accepted
        np.testing.assert_allclose(info.innovation, fp.y.ravel(), atol=1e-9)
        np.testing.assert_allclose(info.S, fp.S, atol=1e-9)
        worst = max(worst, np.max(np.abs(st.x - fp.x.ravel())), np.max(np.abs(st.P - fp.P)))
    return worst


def test_matches_filterpy_on_nonlinear_range_bearing():
    rng = np.random.default_rng(3)
    x_true = np.array([0.0, 0.0, 2.0, 0.3])
    Q = np.diag([1e-4, 1e-4, 1e-3, 1e-4])
    R = np.diag([0.05**2, 0.01**2])
    us, ys = [], []
    for k in range(400):
        u = np.array([0.2 * math.sin(0.05 * k), 0.3 * math.cos(0.03 * k)])
        x_true = f_turn(x_true, u) + rng.multivariate_normal(np.zeros(4), Q)
        us.append(u)
        ys.append(h_rb(x_true) + rng.normal(0, [0.05, 0.01]))
    worst = _compare_with_filterpy(f_turn, F_turn, h_rb, H_rb, Q, R, np.array([0.5, -0.5, 1.5, 0.0]),
                                   np.diag([1.0, 1.0, 0.5, 0.2]), us, ys)
    assert worst < 1e-9


def test_matches_filterpy_on_the_quadrotor_model():
    p = QuadParams().vector()
    dt = 0.01
    zero = np.zeros(6)
    C = np.zeros((6, 12))
    C[range(6), [0, 2, 4, 6, 8, 10]] = 1.0
    rng = np.random.default_rng(4)
    X = np.zeros(12)
    us, ys = [], []
    for k in range(300):
        U = np.array([5.1 + 0.3 * math.sin(0.1 * k), 0.2 * math.sin(0.07 * k), 0.1 * math.cos(0.05 * k),
                      -0.1 * math.sin(0.09 * k)])
        X = rk4_step(X, U, p, zero, dt)
        us.append(U)
        ys.append(C @ X + rng.normal(0, 0.01, 6))
    Q = white_accel_covariance(np.full(6, 0.5), dt)
    worst = _compare_with_filterpy(lambda x, u: rk4_step(x, u, p, zero, dt),
                                   lambda x, u: rk4_step_jacobian(x, u, p, zero, dt),
                                   lambda x: C @ x, lambda x: C, Q, np.eye(6) * 1e-4, np.zeros(12),
                                   np.eye(12) * 0.01, us, ys)
    assert worst < 1e-9


def _linear_filter(gate=None):
    F = np.array([[1.0, 0.1], [0.0, 1.0]])
    H = np.eye(2)
    return ExtendedKalmanFilter(lambda x, u: F @ x, lambda x, u: F, lambda x: H @ x, lambda x: H,
                                np.eye(2) * 1e-3, np.diag([0.01, 0.04]), np.zeros(2), np.eye(2),
                                gate_probability=gate)


def test_update_from_the_predicted_state_equals_the_textbook_forms():
    kf = _linear_filter()
    st = kf.predict(kf.init(), None)
    y = np.array([0.3, -0.2])
    new, info = kf.update(st, y)
    H, R = np.eye(2), np.diag([0.01, 0.04])
    S = H @ st.P @ H.T + R
    K = st.P @ H.T @ np.linalg.inv(S)
    np.testing.assert_allclose(new.x, st.x + K @ (y - H @ st.x), atol=1e-15)  # eq. 21 corrected
    np.testing.assert_allclose(new.P, (np.eye(2) - K @ H) @ st.P, atol=1e-14)  # eq. 20 at optimal K
    IKH = np.eye(2) - K @ H  # the Joseph form, the same matrix at this gain
    np.testing.assert_allclose(new.P, IKH @ st.P @ IKH.T + K @ R @ K.T, atol=1e-14)
    assert info.nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-12)
    assert np.array_equal(new.P, new.P.T)


def test_missing_entries_fuse_only_what_is_there():
    kf = _linear_filter()
    st = kf.predict(kf.init(), None)
    new, info = kf.update(st, np.array([0.3, np.nan]))
    # the same as a filter that only measures the first entry
    H1, R1 = np.array([[1.0, 0.0]]), np.array([[0.01]])
    K = st.P @ H1.T / (H1 @ st.P @ H1.T + R1)
    np.testing.assert_allclose(new.x, st.x + (K * (0.3 - st.x[0])).ravel(), atol=1e-15)
    assert info.present.tolist() == [True, False] and np.isnan(info.innovation[1])
    same, info = kf.update(st, None)
    assert same is st and not info.accepted
    same, _ = kf.update(st, np.array([np.nan, np.nan]))
    assert same is st


def test_gating_rejects_outliers_and_keeps_the_prior():
    kf = _linear_filter(gate=0.999)
    st = kf.predict(kf.init(), None)
    new, info = kf.update(st, np.array([50.0, 0.0]))
    assert not info.accepted and info.nis > chi2.ppf(0.999, 2)
    assert np.array_equal(new.x, st.x) and np.array_equal(new.P, st.P)
    new, info = kf.update(st, np.array([0.1, 0.1]))
    assert info.accepted
    _, info = kf.update(st, np.array([50.0, np.nan]))  # 1 entry present: 1-dof threshold
    assert not info.accepted and info.nis > chi2.ppf(0.999, 1)


@pytest.mark.parametrize("what,kwargs,match", [
    ("Q shape", {"Q": np.eye(3)}, "Q: expected shape"),
    ("R not PD", {"R": np.diag([1.0, -1.0])}, "R: must be positive-definite"),
    ("R asym", {"R": np.array([[1.0, 0.5], [0.0, 1.0]])}, "R: must be symmetric"),
    ("P0 not PD", {"P0": np.zeros((2, 2))}, "P0: must be positive-definite"),
    ("x0 column", {"x0": np.zeros((2, 1))}, "x0: expected a 1-D array"),
    ("gate", {"gate_probability": 1.5}, "gate_probability"),
    ("gate0", {"gate_probability": 0.0}, "gate_probability"),
    ("x0 NaN", {"x0": np.array([0.0, np.nan])}, "x0: entries must be finite"),
    ("Q inf", {"Q": np.diag([1.0, np.inf])}, "Q: entries must be finite"),
    ("R NaN", {"R": np.diag([np.nan, 1.0])}, "R: entries must be finite"),
    ("P0 inf", {"P0": np.diag([np.inf, 1.0])}, "P0: entries must be finite"),
])
def test_bad_construction_is_named(what, kwargs, match):
    base = dict(f=lambda x, u: x, F=lambda x, u: np.eye(2), h=lambda x: x, H=lambda x: np.eye(2),
                Q=np.eye(2), R=np.eye(2), x0=np.zeros(2), P0=np.eye(2))
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ExtendedKalmanFilter(**base)


def test_wrong_measurement_length_is_named():
    kf = _linear_filter()
    with pytest.raises(ValueError, match=r"y: expected shape \(2,\)"):
        kf.update(kf.init(), np.zeros(3))
    with pytest.raises(ValueError, match=r"y: expected shape \(2,\)"):
        kf.update(kf.init(), np.zeros((2, 1)))  # FilterPy's column vector is refused, not broadcast


def test_a_model_that_misbehaves_is_named():
    # a NaN from f or F, a wrong-length or non-finite h or H, an inf in y: each named, where
    # before a NaN passed silently and the rest gave numpy messages that named nothing
    def make(**over):
        fns = dict(f=lambda x, u: x, F=lambda x, u: np.eye(2), h=lambda x: x, H=lambda x: np.eye(2))
        fns.update(over)
        return ExtendedKalmanFilter(**fns, Q=np.eye(2), R=np.eye(2), x0=np.zeros(2), P0=np.eye(2))

    for over, match in (({"f": lambda x, u: x * np.nan}, r"f: returned a non-finite value at index \(0,\)"),
                        ({"F": lambda x, u: np.eye(3)}, r"F: returned shape \(3, 3\)"),
                        ({"F": lambda x, u: np.full((2, 2), np.inf)}, "F: returned a non-finite")):
        kf = make(**over)
        with pytest.raises(ValueError, match=match):
            kf.predict(kf.init(), np.zeros(0))
    for over, match in (({"h": lambda x: np.zeros(3)}, r"h: returned shape \(3,\), expected \(2,\)"),
                        ({"h": lambda x: np.array([0.0, np.nan])},
                         r"h: returned a non-finite value at index \(1,\)"),
                        ({"H": lambda x: np.eye(2)[:1]}, r"H: returned shape \(1, 2\)")):
        kf = make(**over)
        with pytest.raises(ValueError, match=match):
            kf.update(kf.init(), np.zeros(2))
    kf = make()
    with pytest.raises(ValueError, match="y: entry 1 is infinite"):
        kf.update(kf.init(), np.array([0.0, -np.inf]))
    st, info = kf.update(kf.init(), np.array([np.nan, 0.5]))  # NaN stays "missing"
    assert info.present.tolist() == [False, True] and np.all(np.isfinite(st.x))


def _hover_problem(steps: int):
    p = QuadParams().vector()
    spec = EstimatorSpec()
    U = np.array([p[0] * p[2], 0.0, 0.0, 0.0])
    ys = np.random.default_rng(0).normal(0.0, 0.01, (steps, 6))
    return p, spec, U, ys


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_on_the_python_filter():
    # The public class, 1e4 steps at 1 kHz; the 1e5-step run below uses the compiled kernels.
    p, spec, U, ys = _hover_problem(10_000)
    ekf = QuadrotorEKF(spec, np.array([0, 2, 4, 6, 8, 10]), p, 1e-3, np.zeros(12))
    st = ekf.init()
    min_eig = math.inf
    for k in range(ys.shape[0]):
        st = ekf.predict(st, U)
        st, _ = ekf.update(st, ys[k])
        assert np.array_equal(st.P, st.P.T)
        if k % 500 == 499:
            min_eig = min(min_eig, np.linalg.eigvalsh(st.P).min())
    np.linalg.cholesky(st.P)
    assert min_eig > 0.0


@pytest.mark.slow
def test_covariance_stays_symmetric_positive_definite_for_1e5_compiled_steps():
    # The engine's kernels (the same source, compiled), called one step at a time so that every
    # posterior P is checked: exactly symmetric, and positive-definite every 1000 steps.
    from quadsmc.engine.jit import compiled

    K = compiled()
    p, spec, U, ys = _hover_problem(100_000)
    dt = 1e-3
    indices = np.array([0, 2, 4, 6, 8, 10])
    Q, R = spec.Q(dt), np.diag(spec.measurement_std.state_std()[indices] ** 2)
    Hm = selection_matrix(indices)
    gates = gate_thresholds(6, spec.gate_probability)
    x, P = np.zeros(12), spec.P0()
    min_eig = math.inf
    for k in range(ys.shape[0]):
        Fm = K.ekf_process_jacobian(x, U, p, dt, 0, False)
        x = K.ekf_process(x, U, p, dt, 0, False)
        P = K.covariance_predict(Fm, P, Q)
        x, P, _, _, _, _, _ = K.ekf_update(x, P, ys[k], Hm @ x, Hm, R, gates)
        if not np.array_equal(P, P.T):
            raise AssertionError(f"P not symmetric at step {k}")
        if k % 1000 == 999:
            min_eig = min(min_eig, np.linalg.eigvalsh(P).min())
    np.linalg.cholesky(P)
    assert min_eig > 0.0


NEES_OVERRIDES = ["disturbances=[]", "metrics.settle_time=0.0",
                  "plant_noise.accel_noise_density=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                  "estimator.accel_noise_density=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
                  "estimator.sample_initial_error=true"]


@pytest.mark.slow
def test_nees_is_consistent_over_50_monte_carlo_runs():
    # The default scenario (20 s at 1 kHz), its disturbances replaced by process noise that
    # matches the filter's Q, flown 50 times on the compiled engine (equal to the Python path).
    from quadsmc.engine import flight_seeds, simulate_batch

    base = load_scenario("paper", NEES_OVERRIDES)
    assert base.simulation.duration == 20.0
    batch = simulate_batch(base, [[f"simulation.seed={s}"] for s in flight_seeds(0, 50)],
                           record_every=1, series_keys=("nees",))
    runs = np.array([s["nees"] for s in batch.series])
    assert runs.shape == (50, 20000)
    avg = runs.mean(axis=0)  # average over runs at each step: chi2(50 * 12) / 50 if consistent
    lo, hi = chi2.ppf([0.025, 0.975], 50 * 12) / 50
    assert lo <= avg.mean() <= hi
    assert np.mean((avg >= lo) & (avg <= hi)) > 0.9
    # and a mismatched filter (Q ten times too small) is caught by the same statistic
    bad = simulate_batch(base, [["estimator.accel_noise_density=[0.01, 0.01, 0.01, 0.01, 0.01, 0.01]",
                                 "simulation.duration=5.0"]])
    assert bad.rows[0]["nees_mean"] > 2 * hi


@pytest.mark.slow
def test_default_scenario_with_ekf_meets_the_targets():
    r = quadsmc.simulate(load_scenario("paper"))
    m = r.metrics
    assert r.scenario.estimator.kind == "ekf"
    assert r.scenario.sensors.noise.position == (0.01, 0.01, 0.01)
    assert r.scenario.sensors.noise.attitude == (0.005, 0.005, 0.005)
    assert m["position_rmse_m"] < 0.01
    assert m["velocity_estimate_rmse_mps"] < 0.03
    assert m["rotor_saturation_fraction"] == 0.0
    assert m["measurements_rejected"] == 0
    assert not np.array_equal(r.X_hat, r.X)
