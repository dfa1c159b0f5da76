"""The closed loop of Fig. 2, threading every component's state explicitly.

    reference -> position SMC -> command filter -> attitude SMC -> mixer -> plant (RK4)
        ^                                                                      |
        +---------------------------- estimate <-------------------------------+

The plant is integrated by RK4 at the plant step dt; the controller runs every
`control_every` plant steps and its rotor speeds are held in between (zero-order hold).
Within each plant step the held rotor speeds are turned into the inputs they give at the
state at the start of that step (eq. 9 depends on the attitude and its rates).
Row n of every recorded array is the situation at t = n dt, before that step's integration.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadsmc.control.smc import SMCController
from quadsmc.disturbances import encode_table
from quadsmc.envelope import FAIL_NONE, envelope_violation, failure_message
from quadsmc.estimation.quadrotor import FiniteDifference, QuadrotorEKF, TrueState, nees
from quadsmc.metrics import flight_metrics
from quadsmc.mixer import mix, unmix
from quadsmc.model import N_STATE
from quadsmc.plant import PLANT_CODES, plant_step
from quadsmc.references import reference
from quadsmc.results import Result
from quadsmc.scenario import Scenario
from quadsmc.sensors import measure, measurement_errors
from quadsmc.wind import filter_series, wind_series

ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class Components:
    """Everything the loop needs, built once from a validated scenario (random draws included)."""

    p: np.ndarray
    pos_kind: int
    pos_prm: np.ndarray
    yaw_kind: int
    yaw_prm: np.ndarray
    dist_table: np.ndarray
    controller: SMCController
    estimator: Any
    X0: np.ndarray
    x0_hat: np.ndarray
    dt: float
    control_every: int
    sample_every: int
    n_steps: int
    sensor_idx: np.ndarray
    sensor_noise: np.ndarray  # (samples, ny), pre-drawn: noise, bias, outliers, NaN = missing
    plant_noise: np.ndarray | None  # (n_steps, 12) or None
    plant_kind: int
    pp: np.ndarray  # the true plant's parameters (model error: may differ from p)
    wind: np.ndarray  # (n_steps, 3) world-frame wind velocity, or (0, 3) without wind


def _pair_noise(rng: np.random.Generator, density: np.ndarray, h: float, n: int) -> np.ndarray:
    """n draws of the discrete white-acceleration noise (model.white_accel_covariance), by the
    closed-form Cholesky factor of each 2 x 2 block: s [[sqrt(h^3/3), 0], [sqrt(3h)/2, sqrt(h)/2]]."""
    z = rng.standard_normal((n, 12))
    w = np.empty((n, 12))
    a, b, c = math.sqrt(h**3 / 3.0), math.sqrt(3.0 * h) / 2.0, math.sqrt(h) / 2.0
    for i in range(6):
        s = density[i]
        w[:, 2 * i] = s * a * z[:, 2 * i]
        w[:, 2 * i + 1] = s * (b * z[:, 2 * i] + c * z[:, 2 * i + 1])
    return w


def make_estimator(scenario: Scenario, p: np.ndarray, x0_hat: np.ndarray) -> Any:
    """The estimator the scenario asks for."""
    spec, sens, sim = scenario.estimator, scenario.sensors, scenario.simulation
    if spec.kind == "ekf":
        return QuadrotorEKF(spec, sens.indices, p, sim.dt * sim.control_every, x0_hat)
    if spec.kind == "true_state":
        return TrueState(x0_hat)
    return FiniteDifference(sens.indices, sim.dt * sens.sample_every, x0_hat)


def build(scenario: Scenario, filter_run: Callable | None = None) -> Components:
    """Encode a scenario into flat arrays and configured components, and make its random draws.

    Five independent streams are spawned from simulation.seed: sensor noise, plant noise, the
    initial estimation error, turbulence and sensor faults, so changing one setting does not
    reshuffle the others. `filter_run` is the turbulence filter recursion (the engine passes
    its compiled twin; the numbers are the same).
    """
    sim, c, ini = scenario.simulation, scenario.controller, scenario.initial
    p = scenario.vehicle.vector()
    pk, pp = scenario.reference.position.encode()
    yk, yp = scenario.reference.yaw.encode()
    ctrl = SMCController(c.k, c.q, c.lambda_, c.switching, c.boundary_layer, c.max_tilt, c.az_min,
                         c.cos_min, scenario.vehicle.max_thrust, c.filter_wn, c.filter_zeta,
                         sim.dt * sim.control_every, c.yaw_compensation)
    X0 = np.zeros(N_STATE)
    X0[0:6:2], X0[1:6:2] = ini.position, ini.velocity
    X0[6:12:2], X0[7:12:2] = ini.attitude, ini.rates
    n_steps = scenario.n_steps
    rng_sensor, rng_plant, rng_init, rng_wind, rng_fault = (
        np.random.default_rng(s) for s in np.random.SeedSequence(sim.seed).spawn(5))
    sens = scenario.sensors
    n_samples = -(-n_steps // sens.sample_every)
    sensor_noise = measurement_errors(sens, n_samples, rng_sensor, rng_fault)
    wind = (wind_series(scenario.wind, n_steps, sim.dt, rng_wind, filter_run or filter_series)
            if scenario.wind.active else np.zeros((0, 3)))
    density = np.array(scenario.plant_noise.accel_noise_density)
    plant_noise = _pair_noise(rng_plant, density, sim.dt, n_steps) if density.any() else None
    est = scenario.estimator
    x0_hat = X0 + np.array(est.initial_offset)
    if est.sample_initial_error:
        x0_hat = x0_hat + rng_init.standard_normal(N_STATE) * np.array(est.p0_std)
    estimator = make_estimator(scenario, p, x0_hat)
    return Components(p, pk, pp, yk, yp, encode_table(scenario.disturbances), ctrl, estimator, X0,
                      x0_hat, sim.dt, sim.control_every, sens.sample_every, n_steps, sens.indices,
                      sensor_noise, plant_noise, PLANT_CODES[scenario.plant.kind],
                      scenario.plant.vector(scenario.vehicle), wind)


def new_records(N: int, ny: int, dt: float) -> dict[str, np.ndarray]:
    """The recorded arrays of a flight of N plant steps with ny measured entries."""
    return {
        "t": np.arange(N) * dt,
        "X": np.empty((N, N_STATE)),
        "X_hat": np.empty((N, N_STATE)),
        "reference": np.empty((N, N_STATE)),
        "U_cmd": np.empty((N, 4)),
        "U": np.empty((N, 4)),
        "rotor_speeds": np.empty((N, 4)),
        "S": np.empty((N, 6)),
        "disturbance": np.empty((N, 6)),
        "saturated": np.zeros(N, dtype=bool),
        "limited": np.zeros(N, dtype=bool),
        "y": np.full((N, ny), np.nan),
        "innovation": np.full((N, ny), np.nan),
        "nis": np.full(N, np.nan),
        "rejected": np.zeros(N, dtype=bool),
        "P_diag": np.full((N, N_STATE), np.nan),
        "nees": np.full(N, np.nan),
        "d_hat": np.full((N, 6), np.nan),
    }


def simulate(scenario: Scenario, progress: ProgressFn | None = None, controller: Any = None,
             estimator: Any = None) -> Result:
    """Fly the scenario on the plain-Python path and return its Result (arrays and metrics).

    `controller` and `estimator` replace the built-in ones with your own objects:
      controller: init(X_hat) -> z;  step(z, X_hat, ref (4 x 5), p) -> (U[4], S[6], att (3 x 3), z', limited)
      estimator:  oracle (bool); init() -> s; predict(s, u) -> s; update(s, y) -> (s, info or None);
                  estimate(s) -> X_hat[12]; covariance(s) -> P (12 x 12) or None;
                  optionally disturbance(s) -> d_hat[6], which the built-in controller cancels
    (info, when not None, has .innovation, .nis, .accepted, .present as UpdateInfo).
    """
    cp = build(scenario)
    if controller is not None or estimator is not None:
        cp = dataclasses.replace(cp, controller=controller or cp.controller,
                                 estimator=estimator or cp.estimator)
    N, dt, every, p = cp.n_steps, cp.dt, cp.control_every, cp.p
    rec = new_records(N, cp.sensor_idx.size, dt)
    ctrl, est = cp.controller, cp.estimator
    X = cp.X0.copy()
    s_plant = np.zeros(16)
    s_plant[0:12] = X
    no_wind = np.zeros(3)
    est_state = est.init()
    X_hat = X.copy() if est.oracle else est.estimate(est_state)
    z = ctrl.init(X_hat)
    ref_row = np.empty(N_STATE)
    U_cmd = np.zeros(4)
    U_est = np.zeros(4)
    S = np.zeros(6)
    w = np.zeros(4)
    sat = lim = False
    P = None
    d_hat = np.zeros(6)
    estimates_d = hasattr(est, "disturbance") and getattr(est, "n_dist", 6) > 0
    builtin_ctrl = isinstance(ctrl, SMCController)
    last_report = time.perf_counter()
    failure: tuple[str, float] | None = None
    env_tilt, env_err = scenario.simulation.envelope_tilt, scenario.simulation.envelope_error
    n = -1
    try:
        for n in range(N):
            code = envelope_violation(X, ref_row, env_tilt, env_err) if n else FAIL_NONE
            if code != FAIL_NONE:
                failure = (failure_message(code, env_tilt, env_err), n * dt)
                break
            t = n * dt
            if n % every == 0:
                if n > 0:
                    est_state = est.predict(est_state, U_est)
                if n % cp.sample_every == 0:
                    y = measure(X, cp.sensor_idx, cp.sensor_noise[n // cp.sample_every])
                    est_state, info = est.update(est_state, y)
                    rec["y"][n] = y
                    if info is not None:
                        rec["innovation"][n], rec["nis"][n] = info.innovation, info.nis
                        rec["rejected"][n] = not info.accepted and bool(info.present.any())
                X_hat = X.copy() if est.oracle else est.estimate(est_state)
                P = est.covariance(est_state)
                if P is not None:
                    rec["nees"][n] = nees(X, X_hat, P)
                if estimates_d:
                    d_hat = est.disturbance(est_state)
                R = reference(t, cp.pos_kind, cp.pos_prm, cp.yaw_kind, cp.yaw_prm)
                if builtin_ctrl:
                    U_cmd, S, att, z, lim = ctrl.step(z, X_hat, R, p, d_hat)
                else:
                    U_cmd, S, att, z, lim = ctrl.step(z, X_hat, R, p)
                w, sat = mix(U_cmd, X_hat, p)
                U_est = unmix(w, X_hat, p)  # what the rotors give, as far as the vehicle knows
                ref_row[0:6:2], ref_row[1:6:2] = R[0:3, 0], R[0:3, 1]
                ref_row[6:12:2], ref_row[7:12:2] = att[:, 0], att[:, 1]
            if n == 0:
                s_plant[12:16] = w  # rotors start at their first command
            s_now, s_plant, U, D = plant_step(cp.plant_kind, s_plant, w, cp.pp, t, cp.dist_table,
                                              cp.wind[n] if cp.wind.shape[0] else no_wind, dt)
            rec["X"][n], rec["X_hat"][n], rec["reference"][n] = X, X_hat, ref_row
            rec["U_cmd"][n], rec["U"][n], rec["rotor_speeds"][n] = U_cmd, U, s_now[12:16]
            rec["S"][n], rec["disturbance"][n] = S, D
            rec["saturated"][n], rec["limited"][n] = sat, lim
            if P is not None:
                rec["P_diag"][n] = np.diag(P)
            if estimates_d:
                rec["d_hat"][n] = d_hat
            if cp.plant_noise is not None:
                s_plant[0:12] += cp.plant_noise[n]
            X = s_plant[0:12].copy()
            if progress is not None and (n + 1) % 500 == 0:
                now = time.perf_counter()
                if now - last_report > 0.1:
                    progress(n + 1, N)
                    last_report = now
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        failure = (f"{type(exc).__name__}: {exc}", n * dt)
    if progress is not None:
        progress(N, N)
    if failure is not None:  # keep the rows flown: row n was not reached
        rec = {k: v[:max(n, 1)] for k, v in rec.items()}
    metrics = flight_metrics(rec, scenario.metrics.settle_time, dt * every)
    metrics["failed"] = failure is not None
    metrics["failure_reason"] = failure[0] if failure else None
    metrics["failure_time_s"] = failure[1] if failure else None
    return Result(scenario=scenario, arrays=rec, metrics=metrics)
