"""The closed loop: the issue's acceptance figures, closed-form steady states, determinism."""

import numpy as np
import pytest

import quadsmc
from quadsmc.scenario import load_scenario


@pytest.fixture(scope="module")
def paper_result():
    return quadsmc.simulate(load_scenario("paper"))


@pytest.mark.slow
def test_default_scenario_tracks_within_a_centimetre(paper_result):
    m = paper_result.metrics
    assert m["finite"] and np.all(np.isfinite(paper_result.X))
    assert m["position_rmse_m"] < 0.01
    assert m["rotor_saturation_fraction"] == 0.0
    assert paper_result.X.shape == (20000, 12)
    # the disturbance really acts (a run without it tracks better; flown on the engine, which
    # matches this path to 1e-9, tests/test_engine.py)
    from quadsmc.engine import simulate_fast

    calm = simulate_fast(load_scenario("paper", ["disturbances=[]"]))
    assert calm.metrics["position_rmse_m"] < 0.5 * m["position_rmse_m"]


@pytest.mark.slow
def test_recorded_surfaces_match_eq25(paper_result):
    r = paper_result
    lam = np.array(r.scenario.controller.lambda_)
    e = r.X_hat - r.reference
    S = e[:, 1::2] + lam * e[:, 0::2]
    np.testing.assert_allclose(r.S, S, atol=1e-12)


@pytest.mark.parametrize("estimator,ratio", [("true_state", 1000.0), ("ekf", 2.0)])
@pytest.mark.slow
def test_sign_chatters_sat_does_not(estimator, ratio):
    # On the true state the switching alone decides; with the EKF, sensor noise adds to both.
    short = ["simulation.duration=5.0", f"estimator.kind='{estimator}'"]
    sign = quadsmc.simulate(load_scenario("paper", [*short, "controller.switching=sign"]))
    sat = quadsmc.simulate(load_scenario("paper", [*short, "controller.switching=sat"]))
    tv_sign = sign.metrics["thrust_total_variation_N_per_s"]
    tv_sat = sat.metrics["thrust_total_variation_N_per_s"]
    assert tv_sign > ratio * tv_sat


@pytest.mark.slow
def test_hover_steady_state_error_matches_boundary_layer_theory():
    # Constant force F on x, sat switching: inside the layer Sdot = -(q + k / w) S - ... so the
    # closed-loop steady state is S = (F / m) / (q + k / w) and e = S / lambda.
    F, q, k, w, lam = 0.2, 3.0, 0.5, 0.05, 3.0
    sc = load_scenario("hover", ["disturbances=[{kind='constant', force=[0.2, 0.0, 0.0]}]",
                                 "simulation.duration=15.0", "estimator.kind='true_state'",
                                 "controller.q=[3, 3, 3, 20, 20, 20]",
                                 "controller.lambda=[3, 3, 3, 20, 20, 20]",
                                 "controller.k=[0.5, 0.5, 0.5, 1, 1, 1]",
                                 "controller.boundary_layer=0.05"])
    r = quadsmc.simulate(sc)
    e_ss = (F / sc.vehicle.m) / (q + k / w) / lam
    assert r.X[-1, 0] == pytest.approx(e_ss, rel=1e-3)
    assert abs(r.S[-1, 0] - lam * e_ss) < 1e-4


def test_hover_without_disturbance_stays_put():
    r = quadsmc.simulate(load_scenario("hover", ["disturbances=[]", "simulation.duration=3.0",
                                                 "estimator.kind='true_state'"]))
    np.testing.assert_allclose(r.X, np.tile(r.X[0], (r.X.shape[0], 1)), atol=1e-12)


@pytest.mark.slow
def test_same_seed_same_numbers_and_slower_controller():
    a = quadsmc.simulate(load_scenario("paper", ["simulation.duration=3.0"]))
    b = quadsmc.simulate(load_scenario("paper", ["simulation.duration=3.0"]))
    for k in a.arrays:
        assert np.array_equal(a.arrays[k], b.arrays[k], equal_nan=True), k
    c = quadsmc.simulate(load_scenario("paper", ["simulation.duration=6.0",
                                                  "simulation.control_every=4",
                                                  "sensors.sample_every=4"]))
    U = c.U_cmd
    assert np.all(U[1:4] == U[0]) and not np.all(U[4] == U[0])  # zero-order hold
    assert c.metrics["position_rmse_m"] < 0.02


@pytest.mark.parametrize("name", sorted(quadsmc.packaged_scenarios()))
@pytest.mark.slow
def test_every_packaged_scenario_flies(name):
    r = quadsmc.simulate(load_scenario(name, ["simulation.duration=4.0", "metrics.settle_time=2.0"]))
    assert r.metrics["finite"]
    assert r.metrics["position_rmse_m"] < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("every", [10, 4])
def test_a_fast_command_filter_at_low_control_rates_flies(every):
    # 100 and 250 Hz control and sampling with a 50 rad/s command filter and the EKF: with the
    # attitude reference one period behind the command (the order before 2026-12-13) both
    # left the envelope; with it they track within 1.5 cm
    from quadsmc.engine import simulate_fast

    sc = load_scenario("paper", [f"simulation.control_every={every}", f"sensors.sample_every={every}",
                                 "controller.filter_wn=50.0"])
    m = simulate_fast(sc).metrics
    assert not m["failed"], m["failure_reason"]
    assert m["position_rmse_m"] < 0.015
