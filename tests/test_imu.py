"""The IMU sensor (sensors.imu) and the strapdown EKF that predicts with it (estimator kind ins).

Independent references: the body rates from the rotation matrices' finite difference
(R^T dR/dt = [Omega]x) and the specific force from the definition; the noise model's
statistics against its densities; the complex-step Jacobian against central differences; the
mechanisation fed the ideal IMU against the true trajectory; the filter against the pose EKF.
"""

from __future__ import annotations

import numpy as np
import pytest

import quadsmc
from quadsmc.estimation.ins import ins_step, ins_step_jacobian
from quadsmc.noise import Draws
from quadsmc.rigid_body import rotation_matrix
from quadsmc.scenario import ScenarioError
from quadsmc.sensors import Imu, imu_errors, imu_truth
from quadsmc.sim import build, simulate

G = 9.81
INS = ["sensors.imu.enabled=true", "estimator={kind='ins', gate_probability=0.999}"]


def _state(rng: np.random.Generator) -> np.ndarray:
    X = rng.normal(0.0, 1.0, 12)
    X[6], X[8], X[10] = 2.0, 0.3, -0.25  # far from level, yaw past 90 deg
    return X


def test_ideal_imu_is_the_specific_force_and_body_rates_of_the_step():
    rng = np.random.default_rng(1)
    X0 = _state(rng)
    dt = 1e-4
    a = np.array([0.7, -1.2, 2.0])  # world acceleration over the step
    rates = np.array([0.4, -0.6, 0.9])  # psid, thetad, phid
    X1 = X0.copy()
    X1[1:6:2] += a * dt
    X1[0:6:2] += X0[1:6:2] * dt
    X1[6:12:2] += rates * dt
    m = imu_truth(X0, X1, dt, G)
    R0 = rotation_matrix(X0[6], X0[8], X0[10])
    R1 = rotation_matrix(X1[6], X1[8], X1[10])
    Rm = rotation_matrix(*(0.5 * (X0[6:12:2] + X1[6:12:2])))
    np.testing.assert_allclose(m[0:3], Rm.T @ (a + [0.0, 0.0, G]), rtol=1e-12, atol=1e-12)
    # [Omega]x = R^T dR/dt, from the matrices alone
    S = Rm.T @ (R1 - R0) / dt
    np.testing.assert_allclose(m[3:6], [S[2, 1], S[0, 2], S[1, 0]], rtol=0, atol=1e-6)
    np.testing.assert_allclose(S + S.T, 0.0, atol=1e-6)


def test_at_rest_the_imu_reads_gravity_and_no_rotation():
    X = np.zeros(12)
    X[4] = 3.0
    m = imu_truth(X, X.copy(), 1e-3, G)
    np.testing.assert_allclose(m, [0, 0, G, 0, 0, 0], atol=1e-15)


def test_noise_and_bias_walk_have_the_datasheet_densities():
    imu = Imu(enabled=True, accel_noise_density=2e-3, gyro_noise_density=1e-4,
              accel_random_walk=5e-3, gyro_random_walk=3e-4, accel_bias=(0.1, -0.2, 0.3),
              gyro_bias=(0.01, 0.0, -0.02))
    T = 0.002
    n = 200_000
    e = imu_errors(imu, n, T, Draws(3))
    np.testing.assert_allclose(e[0, 0:3] - [0.1, -0.2, 0.3], 0.0, atol=6 * 2e-3 / np.sqrt(T))
    # the white part: the difference of consecutive samples has variance 2 N^2 / T + K^2 T
    d = np.diff(e, axis=0)
    want = np.array([2 * (2e-3) ** 2 / T + (5e-3) ** 2 * T] * 3 + [2 * (1e-4) ** 2 / T + (3e-4) ** 2 * T] * 3)
    np.testing.assert_allclose(d.var(axis=0), want, rtol=0.02)
    # the walk: the mean over long windows drifts as K sqrt(t)
    imu_walk = Imu(enabled=True, accel_noise_density=0.0, gyro_noise_density=0.0,
                   accel_random_walk=5e-3, gyro_random_walk=3e-4)
    w = imu_errors(imu_walk, n, T, Draws(4))
    steps = np.diff(w, axis=0)
    np.testing.assert_allclose(steps.std(axis=0), [5e-3 * np.sqrt(T)] * 3 + [3e-4 * np.sqrt(T)] * 3,
                               rtol=0.01)


def test_the_complex_step_jacobian_is_the_central_difference_one():
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 0.5, 15)
    x[7], x[8] = 0.4, -0.3
    imu = np.array([0.5, -0.3, 9.9, 0.2, -0.4, 0.6])
    dt = 0.005
    F = ins_step_jacobian(x, imu, G, dt)
    Fd = np.empty((15, 15))
    for k in range(15):
        h = 1e-6
        e = np.zeros(15)
        e[k] = h
        Fd[:, k] = (ins_step(x + e, imu, G, dt) - ins_step(x - e, imu, G, dt)) / (2 * h)
    np.testing.assert_allclose(F, Fd, rtol=1e-7, atol=1e-9)
    assert abs(F[3, 7]) > 1e-3 and abs(F[6, 14]) > 1e-3  # tilt -> velocity, gyro bias -> yaw


def test_the_mechanisation_fed_the_ideal_imu_follows_the_true_flight():
    """Strapdown integration of the ideal IMU (no noise, no bias) from the true initial state
    stays on the true trajectory of robust_rigid: the sampled rates and accelerations are the
    step means, so what is left is the RK4 step's error on them."""
    sc = quadsmc.load_scenario("robust_rigid", ["simulation.duration=1.0", "metrics.settle_time=0.1"])
    r = simulate(sc)
    X = r.arrays["X"]
    x = np.zeros(15)
    x[0:3], x[3:6], x[6:9] = X[0, 0:6:2], X[0, 1:6:2], X[0, 6:12:2]
    dt = sc.simulation.dt
    for n in range(X.shape[0] - 1):
        x = ins_step(x, imu_truth(X[n], X[n + 1], dt, G), G, dt)
    end = X[-1]
    assert np.abs(x[0:3] - end[0:6:2]).max() < 2e-3  # m, after 1 s of dead reckoning
    assert np.abs(x[3:6] - end[1:6:2]).max() < 5e-3  # m/s
    assert np.abs(x[6:9] - end[6:12:2]).max() < 1e-3  # rad


def test_the_flight_records_the_imu_samples_at_their_rate():
    sc = quadsmc.load_scenario("robust_rigid", ["simulation.duration=0.2", "metrics.settle_time=0.05",
                                                *INS, "sensors.imu.every=2",
                                                "simulation.estimator_every=2", "sensors.sample_every=2",
                                                "sensors.imu.accel_bias=[0.2,0.0,0.0]"])
    r = simulate(sc)
    imu = r.arrays["imu"]
    assert np.isfinite(imu[::2]).all() and np.isnan(imu[1::2]).all()
    flight = build(sc)
    X, dt = r.arrays["X"], sc.simulation.dt
    n = 40
    ideal = 0.5 * (imu_truth(X[n], X[n + 1], dt, G) + imu_truth(X[n + 1], X[n + 2], dt, G))
    np.testing.assert_allclose(imu[n], ideal + flight.inputs.imu_noise[n // 2], rtol=1e-12, atol=1e-12)
    assert abs(np.mean(imu[::2, 2]) - G) < 1.0  # hovering-ish: the accelerometer reads about g


@pytest.mark.slow  # an 8 s flight on the Python path, or the INS kernel's compile
def test_the_ins_estimates_better_than_the_pose_ekf_and_is_consistent():
    """robust_rigid over 8 s: the IMU gives the velocity and rates far better than eq. 14's
    prediction from the rotor inputs (which the mass error and wind make wrong), and the NEES
    stays near its 12 dimensions."""
    ins = simulate(quadsmc.load_scenario("robust_rigid", ["simulation.duration=8", *INS])).metrics
    ekf = simulate(quadsmc.load_scenario("robust_rigid", ["simulation.duration=8"])).metrics
    assert not ins["failed"]
    assert ins["velocity_estimate_rmse_mps"] < 0.1 * ekf["velocity_estimate_rmse_mps"]
    assert ins["rate_estimate_rmse_radps"] < 0.1 * ekf["rate_estimate_rmse_radps"]
    assert 6.0 < ins["nees_mean"] < 20.0


@pytest.mark.slow  # an 8 s flight on the Python path, or the INS kernel's compile
def test_the_engine_flies_the_ins_as_the_python_path():
    from quadsmc.engine import simulate_fast

    sc = quadsmc.load_scenario("robust_rigid", ["simulation.duration=0.3", "metrics.settle_time=0.05",
                                                *INS, "simulation.control_every=2",
                                                "simulation.estimator_every=4", "sensors.imu.every=2",
                                                "sensors.sample_every=20", "sensors.delay=8"])
    fast, slow = simulate_fast(sc), simulate(sc)
    assert fast.engine.startswith("generic")
    for k in ("X", "X_hat", "P_diag", "nees", "imu"):
        np.testing.assert_allclose(fast.arrays[k], slow.arrays[k], rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize(("settings", "field"), [
    (["estimator={kind='ins'}"], "estimator.kind"),
    (["sensors.imu.enabled=true"], "sensors.imu.enabled"),
    ([*INS, "sensors.measured='full'"], "estimator.kind"),
    ([*INS, "sensors.imu.every=3", "simulation.estimator_every=4", "sensors.sample_every=4"],
     "sensors.imu.every"),
    ([*INS, "sensors.imu.accel_noise_density=-1"], "sensors.imu.accel_noise_density"),
    ([*INS, "sensors.imu.gyro_bias=[20,0,0]"], "sensors.imu"),
    ([*INS, "estimator.disturbance_time_constant=0"], "estimator.disturbance_time_constant"),
])
def test_an_imu_setup_the_loop_cannot_fly_is_refused(settings, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        quadsmc.load_scenario("robust_rigid", settings)


@pytest.mark.slow  # an 8 s flight on the Python path, or the INS kernel's compile
def test_the_ins_disturbance_estimate_agrees_with_the_model_based_ekf_and_lets_the_smc_track():
    """Two independent estimates of eq. 14's translational disturbance on robust_rigid (20%
    mass error, 3 m/s wind): the INS's, from the accelerometer against the model's acceleration,
    and the pose EKF's random-walk states, inferred from the position fixes. Their means over
    3-7 s agree, and the SMC cancelling the INS's tracks far better than without it."""
    from quadsmc.engine import simulate_fast

    de = ["sensors.imu.enabled=true",
          "estimator={kind='ins', gate_probability=0.999, estimate_disturbances=true}"]
    ins = simulate_fast(quadsmc.load_scenario("robust_rigid", ["simulation.duration=8", *de]))
    ekf = simulate_fast(quadsmc.load_scenario("robust_rigid", ["simulation.duration=8"]))
    bare = simulate_fast(quadsmc.load_scenario("robust_rigid", ["simulation.duration=8", *INS]))
    a = np.nanmean(ins.arrays["d_hat"][3000:7000, :3], axis=0)
    b = np.nanmean(ekf.arrays["d_hat"][3000:7000, :3], axis=0)
    assert a[2] < -1.0 and b[2] < -1.0  # the 20% heavier vehicle sinks without it
    np.testing.assert_allclose(a, b, atol=0.3)
    assert np.all(ins.arrays["d_hat"][:, 3:6] == 0.0)
    assert ins.metrics["position_rmse_m"] < 0.3 * bare.metrics["position_rmse_m"]
