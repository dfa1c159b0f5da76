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

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from quadsmc.control.smc import SWITCHING_CODES, SMCController
from quadsmc.disturbances import disturbance, encode_table
from quadsmc.metrics import flight_metrics
from quadsmc.mixer import mix, unmix
from quadsmc.model import N_STATE, rk4_step
from quadsmc.references import reference
from quadsmc.results import Result
from quadsmc.scenario import Scenario

ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class Components:
    """Everything the loop needs, built once from a validated scenario."""

    p: np.ndarray
    pos_kind: int
    pos_prm: np.ndarray
    yaw_kind: int
    yaw_prm: np.ndarray
    dist_table: np.ndarray
    controller: SMCController
    X0: np.ndarray
    dt: float
    control_every: int
    n_steps: int


def build(scenario: Scenario) -> Components:
    """Encode a scenario into flat arrays and configured components."""
    sim, c, ini = scenario.simulation, scenario.controller, scenario.initial
    p = scenario.vehicle.vector()
    pk, pp = scenario.reference.position.encode()
    yk, yp = scenario.reference.yaw.encode()
    ctrl = SMCController(c.k, c.q, c.lambda_, c.switching, c.boundary_layer, c.max_tilt, c.az_min,
                         c.cos_min, scenario.vehicle.max_thrust, c.filter_wn, c.filter_zeta,
                         sim.dt * sim.control_every)
    X0 = np.zeros(N_STATE)
    X0[0:6:2], X0[1:6:2] = ini.position, ini.velocity
    X0[6:12:2], X0[7:12:2] = ini.attitude, ini.rates
    assert c.switching in SWITCHING_CODES
    return Components(p, pk, pp, yk, yp, encode_table(scenario.disturbances), ctrl, X0, sim.dt,
                      sim.control_every, scenario.n_steps)


def simulate(scenario: Scenario, progress: ProgressFn | None = None) -> Result:
    """Fly the scenario on the plain-Python path and return its Result (arrays and metrics)."""
    cp = build(scenario)
    N, dt, every, p = cp.n_steps, cp.dt, cp.control_every, cp.p
    rec = {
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
    }
    ctrl = cp.controller
    X = cp.X0.copy()
    X_hat = X.copy()  # the estimator slot: the true state until an observer is configured
    z = ctrl.init(X_hat)
    ref_row = np.empty(N_STATE)
    U_cmd = np.zeros(4)
    S = np.zeros(6)
    w = np.zeros(4)
    sat = lim = False
    last_report = time.perf_counter()
    for n in range(N):
        t = n * dt
        if n % every == 0:
            X_hat = X.copy()
            R = reference(t, cp.pos_kind, cp.pos_prm, cp.yaw_kind, cp.yaw_prm)
            U_cmd, S, att, z, lim = ctrl.step(z, X_hat, R, p)
            w, sat = mix(U_cmd, X_hat, p)
            ref_row[0:6:2], ref_row[1:6:2] = R[0:3, 0], R[0:3, 1]
            ref_row[6:12:2], ref_row[7:12:2] = att[:, 0], att[:, 1]
        D = disturbance(t, cp.dist_table, p)
        U = unmix(w, X, p)
        rec["X"][n], rec["X_hat"][n], rec["reference"][n] = X, X_hat, ref_row
        rec["U_cmd"][n], rec["U"][n], rec["rotor_speeds"][n] = U_cmd, U, w
        rec["S"][n], rec["disturbance"][n] = S, D
        rec["saturated"][n], rec["limited"][n] = sat, lim
        X = rk4_step(X, U, p, D, dt)
        if progress is not None and (n + 1) % 500 == 0:
            now = time.perf_counter()
            if now - last_report > 0.1:
                progress(n + 1, N)
                last_report = now
    if progress is not None:
        progress(N, N)
    metrics = flight_metrics(rec, scenario.metrics.settle_time, dt * every)
    return Result(scenario=scenario, arrays=rec, metrics=metrics)
