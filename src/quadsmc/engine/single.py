"""One flight on the compiled loop."""

from __future__ import annotations

import numpy as np

from quadsmc.control.smc import SMCController
from quadsmc.engine.jit import compiled
from quadsmc.engine.loop import EST_EKF, EST_FD, EST_TRUE
from quadsmc.envelope import FAIL_NONE, failure_message
from quadsmc.estimation.quadrotor import FiniteDifference, QuadrotorEKF, TrueState
from quadsmc.metrics import flight_metrics
from quadsmc.model import N_STATE
from quadsmc.results import Result
from quadsmc.scenario import Scenario
from quadsmc.sim import Components, build, new_records


def _estimator_arrays(cp: Components) -> tuple:
    est = cp.estimator
    idx = cp.sensor_idx
    ny = idx.size
    if isinstance(est, QuadrotorEKF):
        flt = est.filter
        return EST_EKF, est.C, flt.R, flt.Q, flt.gates, flt.P0, flt.x0, est.n_dist, est.rotated
    eye = np.eye(N_STATE)
    dummy = (np.zeros((ny, N_STATE)), np.eye(ny), eye, np.full(ny + 1, np.inf), eye, cp.x0_hat, 0,
             False)
    if isinstance(est, TrueState):
        return (EST_TRUE, *dummy)
    if isinstance(est, FiniteDifference):
        return (EST_FD, *dummy)
    raise TypeError(f"the compiled engine runs the built-in estimators only, not {type(est).__name__}")


def run_components(cp: Components, scenario: Scenario) -> Result:
    """Fly built components on the compiled loop; the Result holds every row flown."""
    ctrl = cp.controller
    if type(ctrl) is not SMCController:
        raise TypeError("the compiled engine runs the built-in SMC controller only")
    K = compiled()
    est_kind, C, R, Q, gates, P0, x0, n_dist, rotated = _estimator_arrays(cp)
    N = cp.n_steps
    rec = new_records(N, cp.sensor_idx.size, cp.dt)
    status = np.zeros(2, dtype=np.int64)
    sim = scenario.simulation
    plant_noise = cp.plant_noise if cp.plant_noise is not None else np.zeros((0, N_STATE))
    sensor_dt = cp.dt * cp.sample_every
    error = None
    try:
        _call(K, cp, ctrl, est_kind, C, R, Q, gates, x0, P0, sensor_dt, plant_noise, N, sim, n_dist,
              rotated, rec, status)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        error = f"{type(exc).__name__}: {exc}"  # as the Python path words it
    rows, code = int(status[0]), int(status[1])
    failure = None
    if error is not None:
        failure = (error, rows * cp.dt)
        rec = {k: v[:max(rows, 1)] for k, v in rec.items()}
    elif code != FAIL_NONE:
        failure = (failure_message(code, sim.envelope_tilt, sim.envelope_error), rows * cp.dt)
        rec = {k: v[:max(rows, 1)] for k, v in rec.items()}
    metrics = flight_metrics(rec, scenario.metrics.settle_time, cp.dt * cp.control_every)
    metrics["failed"] = failure is not None
    metrics["failure_reason"] = failure[0] if failure else None
    metrics["failure_time_s"] = failure[1] if failure else None
    return Result(scenario=scenario, arrays=rec, metrics=metrics)


def _call(K, cp, ctrl, est_kind, C, R, Q, gates, x0, P0, sensor_dt, plant_noise, N, sim, n_dist,
          rotated, rec, status) -> None:
    K.run_flight(cp.p, cp.pos_kind, cp.pos_prm, cp.yaw_kind, cp.yaw_prm, cp.dist_table,
                 ctrl.k, ctrl.q, ctrl.lam, ctrl.kind, ctrl.width, ctrl.limits, ctrl.wn, ctrl.zeta,
                 ctrl.Ad, ctrl.Bd, est_kind, cp.sensor_idx, C, R, Q, gates, x0, P0, sensor_dt,
                 cp.sensor_noise, plant_noise, cp.X0, cp.dt, cp.control_every, cp.sample_every, N,
                 sim.envelope_tilt, sim.envelope_error, cp.plant_kind, cp.pp, cp.wind, n_dist, rotated,
                 rec["X"], rec["X_hat"], rec["reference"], rec["U_cmd"], rec["U"], rec["rotor_speeds"],
                 rec["S"], rec["disturbance"], rec["saturated"], rec["limited"], rec["y"],
                 rec["innovation"], rec["nis"], rec["rejected"], rec["P_diag"], rec["nees"],
                 rec["d_hat"], status)


def simulate_fast(scenario: Scenario) -> Result:
    """`quadsmc.simulate` on the compiled engine (built-in components)."""
    return run_components(build(scenario, compiled().filter_series), scenario)


def warm_up() -> float:
    """Compile (or load from numba's cache) the engine; returns the seconds it took."""
    import time

    from quadsmc.scenario import load_scenario

    t0 = time.perf_counter()
    for kind in ("ekf", "true_state", "finite_difference"):
        simulate_fast(load_scenario("paper", ["simulation.duration=0.01", "metrics.settle_time=0",
                                              f"estimator.kind='{kind}'"]))
    return time.perf_counter() - t0
