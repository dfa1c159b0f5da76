"""Long flights: the process model that fits the plant, and what the yaw-blind one does.

Eq. 14 (the paper's EKF model) points the thrust as if yaw did not turn it; on the paper's own
plant (eq. 3) that is exact, on the rigid body it is wrong by the yaw angle. The 6 s robustness
cells never leave psi < 0.6 rad; held at a larger yaw, the yaw-blind filter's position estimate
drifts and the flight fails, while the rotated-thrust model (what `process_model = "auto"`
picks on the rigid body) tracks the same at every yaw.
"""

from __future__ import annotations

import pytest

import quadsmc
from quadsmc.estimation.quadrotor import rotated_thrust
from quadsmc.sim import build_estimator


@pytest.mark.parametrize(("plant", "model", "rotated"), [
    ("paper", "auto", False), ("rigid_body", "auto", True),
    ("rigid_body", "paper", False), ("paper", "rotated_thrust", True),
    ("rigid_body", "rotated_thrust", True), ("paper", "paper", False)])
def test_auto_picks_the_process_model_of_the_plant_flown(plant, model, rotated):
    assert rotated_thrust(model, plant) is rotated
    for kind in ("ekf", "ukf", "luenberger"):
        sc = quadsmc.load_scenario("robust_rigid", [
            f"plant.kind='{plant}'", f"estimator={{kind='{kind}', process_model='{model}'}}",
            "sensors.measured='pose'", "sensors.faults.outlier_fraction=0.0"])
        assert build_estimator(sc).cfg.rotated is rotated, kind


def test_the_packaged_scenarios_leave_the_choice_to_the_plant():
    assert quadsmc.load_scenario("robust_rigid").estimator.process_model == "auto"
    assert build_estimator(quadsmc.load_scenario("robust_rigid")).cfg.rotated
    assert not build_estimator(quadsmc.load_scenario("paper")).cfg.rotated


def _held_yaw(psi: float, model: str) -> dict:
    from quadsmc.engine import simulate_fast

    return simulate_fast(quadsmc.load_scenario("robust_rigid", [
        "simulation.duration=30", f"reference.yaw={{kind='constant', value={psi}}}",
        f"initial.attitude=[{psi}, 0.0, 0.0]", f"estimator.process_model='{model}'"])).metrics


@pytest.mark.slow
def test_the_yaw_blind_ekf_fails_at_large_yaw_and_the_fitted_one_does_not():
    # measured: the paper's model flies 30 s at 1.1 cm with yaw held at 0.5 rad, 5.2 cm at 1.5,
    # fails at 11.6 s at 2.0 and 7.8 s at 2.5; the rotated-thrust model 0.76 cm at each
    small = _held_yaw(0.5, "paper")
    assert not small["failed"] and small["position_rmse_m"] < 0.02
    large = _held_yaw(2.5, "paper")
    assert large["failed"] and large["failure_time_s"] < 15.0
    assert large["divergence_indicator"] is not None and large["diverging_from_s"] < large["failure_time_s"]
    for psi in (0.5, 2.5):
        fitted = _held_yaw(psi, "auto")
        assert not fitted["failed"] and fitted["position_rmse_m"] < 0.01
        assert fitted["diverging_from_s"] is None


@pytest.mark.slow
def test_robust_rigid_flies_two_minutes():
    """The flagship scenario with its default (fitted) EKF over 120 s: psi sweeps 12 rad, the
    yaw-blind EKF fails at 27 s of this (tests/test_divergence.py)."""
    from quadsmc.engine import simulate_fast

    m = simulate_fast(quadsmc.load_scenario("robust_rigid", ["simulation.duration=120"])).metrics
    assert not m["failed"] and m["diverging_from_s"] is None
    assert m["position_rmse_m"] < 0.01 and m["max_tilt_rad"] < 0.3


@pytest.mark.slow
@pytest.mark.parametrize("seed", [124, 0])
def test_the_autopilot_scenarios_gate_does_not_lock_its_filter_out(seed):
    """`autopilot` (the pose at 100 Hz, 10 ms late) with robust_rigid's 0.999 gate lost 30 of
    1000 flights of 60 s: after a transient the gate rejected the valid fixes that followed,
    and the filter drifted until the flight tipped over (seed 124 at 8.0 s after 11 of 25 fixes
    rejected in 0.25 s, seed 0 at 29.3 s). Its own gate (0.99999) flies both 60 s, and rejects
    about the outliers drawn (1% of 6000 fixes), not a lockout's hundreds."""
    from quadsmc.engine import simulate_fast

    def fly(extra: list[str]) -> dict:
        sc = quadsmc.load_scenario("autopilot", ["simulation.duration=60", f"simulation.seed={seed}", *extra])
        return simulate_fast(sc, tier="generated").metrics

    locked = fly(["estimator.gate_probability=0.999"])
    assert locked["failed"] and "tilt" in locked["failure_reason"]
    m = fly([])
    assert not m["failed"] and m["position_rmse_m"] < 0.02
    assert 30 <= m["measurements_rejected"] <= 100
