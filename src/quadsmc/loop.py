"""The closed loop of Fig. 2, over any components: one source for the Python path and the engine.

    reference -> controller -> mixer -> plant -> sensors -> estimator -> controller

`run_flight` calls its components by the names `ctrl_init`, `ctrl_step`, `est_init`,
`est_predict`, `est_update`, `est_output`, `plant_init`, `plant_step` and `ref_step`, which are
not defined here: `bind` makes a copy of the function whose globals name the functions of one
set of components, plain (the Python path, sim.py) or compiled by numba (the engine), so that
the loop is specialised on them and has no per-kind switch. Configuration travels as records
(NamedTuples): one per component, `Timing`, `Inputs` and the `Records` it fills.

Order of operations, at t = n dt: the envelope is checked (after the first step); at an
estimator step, the estimator predicts with the input the rotors gave over its last period as
it believed, then takes the measurement if a sample is due; at a control step the controller
runs on the estimator's latest output, the mixer turns U into rotor speeds and back into the
input the estimator will predict with; every plant step, the plant integrates with the held
rotor commands, and the injected process noise is added. Row n of every record is the
situation at t = n dt, before that step's integration.

Multirate (`Timing.estimate_every`, simulation.estimator_every; the position loop's own rate
is the controller's, control/cascade.py): the estimator steps every `estimate_every` plant
steps, the controller every `control_every`, each holding its output in between. The input
the estimator predicts with over its period is the one held over it when the control period
is a whole number of estimator periods (the single-rate loop, operation for operation), and
otherwise the mean of the inputs over the period, the zero-order-hold input its one RK4 step
sees best (a running mean, exact when the input did not change).

IMU (`Timing.imu_every` > 0, sensors.imu): after each plant step the ideal IMU's increment
over it (sensors.imu_truth) is summed; when a sample is complete its mean plus its pre-drawn
noise and bias is recorded and enters the running mean over the estimator's period, and at
an estimator step the estimator predicts on that mean (specific force, body rates) followed by
the period's input as above (10 entries) instead of U alone, as a strapdown filter propagates
on down-sampled IMU data (the input lets it tell the model's acceleration from the measured).

Late measurements (`Timing.delay` = D estimator steps, sensors.delay): the sample taken at
estimator step i arrives at step i + D and is fused at its time of validity, by a filter that
runs D steps behind (predict and update exactly as the undelayed filter at step i, on the
inputs the loop gave then) and whose state is propagated over the D inputs since (predictions
only, covariance included) to give the controller its estimate now: what flight stacks such as
PX4's EKF2 do with a delayed fusion horizon. After a fusion the D predictions are made again
from the delayed filter; between fusions (sensors slower than the loop) the propagated
estimate takes one more prediction, which is the same arithmetic. With D = 0 it is the
undelayed loop, operation for operation. `Timing.compensate` off gives the naive filter, which
fuses a late sample on arrival as if it were current. The y, innovation, NIS and rejection of a
sample are recorded on the row of its time of validity; X_hat, P and NEES are those of the
estimate the controller used.

Entries of different delays (`Inputs.sensor_delay`, per measured entry; sensors.position_delay):
the horizon is the largest delay, where each sample is fused whole, and the estimate the
controller gets also holds what arrived since: on the propagation from the horizon to now,
each later sample's entries that have arrived are fused at their time of validity (the
others missing, as a dropout's). The propagation is made again whenever the horizon fuses or
an entry of a later sample arrives, so the estimate at every step is the filter's on exactly
the information that has arrived by then (tests/test_delay.py checks it against that filter
rerun from the start at every step); otherwise it takes one more prediction, as above.
"""

from __future__ import annotations

import hashlib
import types
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from quadsmc.envelope import FAIL_NONE, envelope_violation
from quadsmc.estimation.quadrotor import nees
from quadsmc.mixer import mix, unmix
from quadsmc.params import P_G
from quadsmc.sensors import imu_truth, measure

ROLES = ("ctrl_init", "ctrl_step", "est_init", "est_predict", "est_update", "est_output",
         "plant_init", "plant_step", "ref_step")


class Timing(NamedTuple):
    """The loop's time base and envelope."""

    dt: float
    control_every: int
    sample_every: int
    n_steps: int
    envelope_tilt: float
    envelope_error: float
    delay: int = 0  # estimator steps between a measurement's time of validity and its arrival
    compensate: bool = True  # fuse a late sample at its time of validity (else as if current)
    estimate_every: int = 1  # the estimator's period in plant steps
    imu_every: int = 0  # the IMU's period in plant steps; 0: no IMU, the estimator predicts on U


class Inputs(NamedTuple):
    """A flight's initial state and pre-drawn random inputs."""

    X0: np.ndarray            # (12,)
    sensor_idx: np.ndarray    # measured entries of X
    sensor_noise: np.ndarray  # (samples, m): noise, bias, outliers, NaN = missing
    plant_noise: np.ndarray   # (n_steps, 12), or (0, 12) for none
    wind: np.ndarray          # (n_steps, 3) world-frame wind velocity, or (0, 3) for none
    imu_noise: np.ndarray     # (IMU samples, 6): noise and bias of each, or (0, 6) for no IMU
    sensor_delay: np.ndarray  # (m,) int64: each measured entry's delay in estimator steps


class Records(NamedTuple):
    """The recorded arrays, one row per plant step (sim.new_records makes them)."""

    t: np.ndarray
    X: np.ndarray
    X_hat: np.ndarray
    reference: np.ndarray
    U_cmd: np.ndarray
    U: np.ndarray
    rotor_speeds: np.ndarray
    S: np.ndarray
    disturbance: np.ndarray
    saturated: np.ndarray
    limited: np.ndarray
    y: np.ndarray
    innovation: np.ndarray
    nis: np.ndarray
    rejected: np.ndarray
    P_diag: np.ndarray
    nees: np.ndarray
    d_hat: np.ndarray
    imu: np.ndarray  # the IMU sample over [t, t + imu_every dt) on row t, NaN elsewhere


def run_flight(cc, ec, pc, rc, p, tm, inp, out, status, tick):  # untyped: numba types it
    """Fly tm.n_steps; fill `out`; status = [rows written, envelope failure code].

    cc, ec, pc, rc: the controller's, estimator's, plant's and reference's records; p: the
    nominal vehicle (the mixer's); tick(n) is called every 500 steps when not None.
    """
    dt = tm.dt
    X = inp.X0.copy()
    es = est_init(ec)  # noqa: F821 - bound by `bind`
    now = es  # with late measurements: es is the delayed filter, `now` its propagation to t
    X_hat, d_out, P = est_output(ec, es, X)  # noqa: F821
    zero6 = np.zeros(6)
    d_hat = d_out if d_out.size == 6 else zero6
    z = ctrl_init(cc, X_hat)  # noqa: F821
    ref_row = np.zeros(12)
    U_cmd = np.zeros(4)
    U_est = np.zeros(4)
    S = np.zeros(6)
    w = np.zeros(4)
    sat = False
    lim = False
    s_plant = plant_init(pc, X, w)  # noqa: F821
    no_wind = np.zeros(3)
    has_wind = inp.wind.shape[0] > 0
    has_noise = inp.plant_noise.shape[0] > 0
    status[0] = 0
    status[1] = FAIL_NONE
    lag = tm.delay  # the fusion horizon: the largest delay of an entry
    delays = inp.sensor_delay
    mixed = lag > 0 and tm.compensate and delays.min() < lag  # entries of different delays
    ce = tm.control_every
    ee = tm.estimate_every
    ie = tm.imu_every
    g = p[P_G]
    # the last lag + 1 inputs the estimator predicted with (U, or the IMU's mean), and
    # (delayed) the true states the samples not yet arrived measure: by estimator step
    U_ring = np.zeros((lag + 1, 10 if ie > 0 else 4))
    X_ring = np.zeros((lag + 1, X.size))
    mean_input = ce % ee != 0  # the input may change within an estimator period
    U_mean = np.zeros(4)
    U_prev = np.zeros(4)
    n_mean = 0
    imu_sum = np.zeros(6)  # the ideal IMU's increments over its current sample
    imu_mean = np.zeros(6)  # the mean of the IMU samples over the estimator's period
    imu_prev = np.zeros(10)  # the IMU's mean (6), then the period's input as U_in (4)
    n_imu = 0
    for n in range(tm.n_steps):
        if n > 0:
            code = envelope_violation(X, ref_row, tm.envelope_tilt, tm.envelope_error)
            if code != FAIL_NONE:
                status[1] = code
                return
        t = n * dt
        if n % ee == 0:
            c = n // ee
            if mean_input:
                for j in range(4):
                    U_prev[j] = U_mean[j]
                    U_mean[j] = 0.0
                n_mean = 0
                U_in = U_prev
            else:
                U_in = U_est
            if ie > 0:  # a strapdown estimator predicts on the IMU's samples of its period
                for j in range(6):
                    imu_prev[j] = imu_mean[j]
                    imu_mean[j] = 0.0
                for j in range(4):
                    imu_prev[6 + j] = U_in[j]
                n_imu = 0
                U_in = imu_prev
            late = lag > 0 and tm.compensate
            if lag > 0:
                X_ring[c % (lag + 1)] = X
                if c > 0:
                    U_ring[(c - 1) % (lag + 1)] = U_in
            i = c - lag  # the step whose sample arrives now (c itself without a delay)
            ni = i * ee
            if late:  # the delayed filter steps to i, on the input the loop gave then
                if i > 0:
                    es = est_predict(ec, es, U_ring[(i - 1) % (lag + 1)])  # noqa: F821
            elif n > 0:  # on time, or the naive filter, which takes a late sample as current
                es = est_predict(ec, es, U_in)  # noqa: F821
            fused = False
            if i >= 0 and ni % tm.sample_every == 0:
                y = measure(X_ring[i % (lag + 1)] if lag > 0 else X, inp.sensor_idx,
                            inp.sensor_noise[ni // tm.sample_every])
                es, nu, nis, ok, present = est_update(ec, es, y)  # noqa: F821
                out.y[ni] = y
                out.innovation[ni] = nu
                out.nis[ni] = nis
                out.rejected[ni] = (not ok) and present > 0
                fused = True
            if late:
                again = fused
                if mixed:  # an entry of a sample after the horizon arrived now
                    for j in range(delays.size):
                        mj = c - delays[j]
                        if delays[j] < lag and mj >= 0 and (mj * ee) % tm.sample_every == 0:
                            again = True
                if again:  # propagated again from the delayed filter over the inputs since
                    now = es
                    s0 = max(i, 0)
                    for m in range(s0, c + 1):
                        if m > s0:
                            now = est_predict(ec, now, U_ring[(m - 1) % (lag + 1)])  # noqa: F821
                        if mixed and m > i and (m * ee) % tm.sample_every == 0:
                            y = measure(X_ring[m % (lag + 1)], inp.sensor_idx,
                                        inp.sensor_noise[m * ee // tm.sample_every])
                            arrived = 0
                            for j in range(delays.size):
                                if delays[j] > c - m:
                                    y[j] = np.nan
                                elif not np.isnan(y[j]):
                                    arrived += 1
                            if arrived > 0:  # the entries that arrived, fused at their time
                                now = est_update(ec, now, y)[0]  # noqa: F821
                elif c > 0:  # nothing fused: the same predictions, one more than last step
                    now = est_predict(ec, now, U_ring[(c - 1) % (lag + 1)])  # noqa: F821
                X_hat, d_out, P = est_output(ec, now, X)  # noqa: F821
            else:
                X_hat, d_out, P = est_output(ec, es, X)  # noqa: F821
            if d_out.size == 6:
                d_hat = d_out
            if P.shape[0] > 0:
                out.nees[n] = nees(X, X_hat, P)
        if n % ce == 0:
            R = ref_step(rc, t)  # noqa: F821
            U_cmd, S, att, z, lim = ctrl_step(cc, z, t, X_hat, R, d_hat)  # noqa: F821
            w, sat = mix(U_cmd, X_hat, p)
            U_est = unmix(w, X_hat, p)  # what the rotors give, as far as the vehicle knows
            for i in range(3):
                ref_row[2 * i] = R[i, 0]
                ref_row[2 * i + 1] = R[i, 1]
                ref_row[6 + 2 * i] = att[i, 0]
                ref_row[7 + 2 * i] = att[i, 1]
        if mean_input:
            n_mean += 1
            for j in range(4):
                U_mean[j] += (U_est[j] - U_mean[j]) / n_mean
        if n == 0:
            s_plant = plant_init(pc, X, w)  # noqa: F821 - the rotors start at their first command
        s_now, s_plant, U, D = plant_step(pc, s_plant, w, t, inp.wind[n] if has_wind else no_wind,  # noqa: F821
                                          dt)
        out.X[n] = X
        out.X_hat[n] = X_hat
        out.reference[n] = ref_row
        out.U_cmd[n] = U_cmd
        out.U[n] = U
        out.rotor_speeds[n] = s_now[12:16]
        out.S[n] = S
        out.disturbance[n] = D
        out.saturated[n] = sat
        out.limited[n] = lim
        if P.shape[0] > 0:
            for i in range(12):
                out.P_diag[n, i] = P[i, i]
        if d_out.size == 6:
            out.d_hat[n] = d_hat
        if has_noise:
            for i in range(12):
                s_plant[i] += inp.plant_noise[n, i]
        X_before = X
        X = s_plant[0:12].copy()
        if ie > 0:
            inc = imu_truth(X_before, X, dt, g)
            for j in range(6):
                imu_sum[j] += inc[j]
            if (n + 1) % ie == 0:  # a sample is complete: its mean, noise and bias
                k = (n + 1) // ie - 1
                n_imu += 1
                for j in range(6):
                    sample = imu_sum[j] / ie + inp.imu_noise[k, j]
                    out.imu[n + 1 - ie, j] = sample
                    imu_mean[j] += (sample - imu_mean[j]) / n_imu
                    imu_sum[j] = 0.0
        status[0] = n + 1
        if tick is not None:
            if (n + 1) % 500 == 0:
                tick(n + 1)


def bind(functions: dict[str, Callable], kernels: dict[str, Callable] | None = None,
         tag: str = "") -> types.FunctionType:
    """`run_flight` with its component names (ROLES) bound to `functions`.

    `kernels` replaces the loop's own callees (mix, measure, ...) by name: the engine passes
    their compiled twins. `tag` makes the copy's qualified name unique (numba keys its on-disk
    cache by it, so each set of components gets its own cached loop).
    """
    g = dict(globals())
    if kernels:
        g.update({k: v for k, v in kernels.items() if k in g})
    g.update(functions)
    fn = types.FunctionType(run_flight.__code__, g, run_flight.__name__, run_flight.__defaults__,
                            run_flight.__closure__)
    fn.__qualname__ = f"run_flight_{tag}" if tag else run_flight.__qualname__
    fn.__module__ = run_flight.__module__
    fn.__doc__ = run_flight.__doc__
    return fn


def tag_of(parts: list[tuple[str, ...]]) -> str:
    """A short digest naming one set of component functions."""
    h = hashlib.sha256()
    for part in parts:
        for s in part:
            h.update(s.encode())
            h.update(b"\0")
    return h.hexdigest()[:16]
