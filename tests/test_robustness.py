"""Robustness features end to end: the rigid-body headline flight, gating, disturbance
estimation, yaw compensation, sensor faults, model error."""

import numpy as np
import pytest

from quadsmc.engine import simulate_fast
from quadsmc.scenario import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def headline():
    return simulate_fast(load_scenario("robust_rigid"))


@pytest.mark.slow
def test_headline_flight_completes_within_5_cm(headline):
    sc = headline.scenario
    assert sc.plant.kind == "rigid_body" and sc.plant.mass_scale == 1.2
    assert sc.wind.mean == (3.0, 0.0, 0.0) and sc.wind.dryden.enabled
    assert sc.sensors.faults.outlier_fraction == 0.01 and sc.sensors.faults.outlier_magnitude == 1.0
    m = headline.metrics
    assert not m["failed"]
    assert m["position_rmse_m"] < 0.05
    n_samples = headline.X.shape[0]
    assert 0.5 * 0.01 * n_samples < m["measurements_rejected"] < 3 * 0.01 * n_samples


@pytest.mark.parametrize("plant", ["paper", "rigid_body"])
@pytest.mark.slow
def test_estimated_disturbance_matches_the_mass_error_in_closed_form(plant):
    # Hover with a 20% heavier plant. The EKF (nominal m) sees z'' = u c / m - g + d, the plant
    # gives u c / (1.2 m) - g, and the controller asks for u = m (g - d) / c: so d = -g / 5.
    r = simulate_fast(load_scenario("hover", [f"plant.kind='{plant}'", "plant.mass_scale=1.2",
                                              "disturbances=[]", "estimator.estimate_disturbances=true",
                                              "plant.motor_time_constant=0.0", "plant.linear_drag=0.0"]))
    assert not r.metrics["failed"]
    assert np.mean(r.arrays["d_hat"][5000:, 2]) == pytest.approx(-9.81 / 5, rel=0.01)
    assert abs(np.mean(r.X[5000:, 4] - 1.0)) < 0.002  # and the height error is cancelled


@pytest.mark.slow
def test_without_gating_the_outliers_win(headline):
    r = simulate_fast(load_scenario("robust_rigid", ["estimator.gate_probability=1.0"]))
    m, h = r.metrics, headline.metrics
    assert m["measurements_rejected"] == 0
    assert m["failed"] or (m["position_rmse_m"] > 2 * h["position_rmse_m"]
                           and m["rotor_saturation_fraction"] > 10 * h["rotor_saturation_fraction"])


@pytest.mark.slow
def test_disturbance_estimation_buys_accuracy_under_mass_error_and_wind(headline):
    r = simulate_fast(load_scenario("robust_rigid", ["estimator.estimate_disturbances=false"]))
    assert r.metrics["position_rmse_m"] > 3 * headline.metrics["position_rmse_m"]


@pytest.mark.slow
def test_yaw_compensation_on_the_rigid_body():
    base = ["plant.kind='rigid_body'", "estimator.kind='true_state'", "disturbances=[]",
            "reference.yaw={kind='ramp', rate=0.3}"]
    on = simulate_fast(load_scenario("paper", [*base, "controller.yaw_compensation=true"])).metrics
    off = simulate_fast(load_scenario("paper", [*base, "controller.yaw_compensation=false"])).metrics
    assert not on["failed"] and on["position_rmse_m"] < 0.01
    assert off["failed"] or off["position_rmse_m"] > 10 * on["position_rmse_m"]


@pytest.mark.slow
def test_dropouts_bias_and_lower_rates_do_not_break_the_loop():
    r = simulate_fast(load_scenario("paper", ["sensors.faults.dropout_fraction=0.3",
                                              "sensors.faults.position_every=10",
                                              "simulation.duration=8.0"]))
    y = r.arrays["y"]
    assert np.isnan(y).all(axis=1).mean() == pytest.approx(0.3, abs=0.03)
    present = ~np.isnan(y[:, 0])
    assert present.mean() == pytest.approx(0.7 / 10, abs=0.01)
    assert not r.metrics["failed"] and r.metrics["position_rmse_m"] < 0.05
    bias = [0.05, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    b = simulate_fast(load_scenario("paper", [f"sensors.faults.bias={bias}", "simulation.duration=6.0"]))
    # a position bias is invisible to the EKF: the vehicle flies the bias off the reference
    err = b.X[3000:, 0] - b.reference[3000:, 0]
    assert np.mean(err) == pytest.approx(-0.05, abs=0.01)


def test_model_error_fields_are_validated():
    with pytest.raises(ScenarioError, match="plant.mass_scale"):
        load_scenario("paper", ["plant.mass_scale=0.0"])
    with pytest.raises(ScenarioError, match="plant.kind"):
        load_scenario("paper", ["plant.kind='blimp'"])
    with pytest.raises(ScenarioError, match="wind.dryden.length"):
        load_scenario("paper", ["wind.dryden.length=[1, 2]"])
    with pytest.raises(ScenarioError, match="sensors.faults.outlier_fraction"):
        load_scenario("paper", ["sensors.faults.outlier_fraction=1.5"])


@pytest.mark.slow
def test_the_rotated_thrust_ekf_flies_the_rigid_body_where_the_papers_crashes():
    # Rigid body, yaw ramp, instantaneous motors, no disturbance estimation: the paper's process
    # model (eq. 14) keeps the thrust's horizontal part fixed while the body turns, its velocity
    # predictions go wrong and the flight is lost; the rotated-thrust model is the plant's own.
    base = ["plant.kind='rigid_body'", "plant.motor_time_constant=0.0", "controller.yaw_compensation=true",
            "reference.yaw={kind='ramp', rate=0.3}", "simulation.duration=8.0"]
    paper = simulate_fast(load_scenario("paper", [*base, "estimator.process_model='paper'"])).metrics
    rotated = simulate_fast(load_scenario("paper", [*base, "estimator.process_model='rotated_thrust'"]))
    rotated = rotated.metrics
    assert paper["failed"] or paper["position_rmse_m"] > 0.1
    assert not rotated["failed"] and rotated["position_rmse_m"] < 0.015
    assert 6.0 < rotated["nees_mean"] < 18.0  # about 12 (the state's dimension) if consistent
