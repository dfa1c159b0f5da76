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

from quadsmc.components import plain
from quadsmc.envelope import FAIL_NONE, envelope_violation
from quadsmc.estimation.quadrotor import nees_into
from quadsmc.linalg import borrowed, keep_alive, put, put2, put_row
from quadsmc.mixer import mix_into, unmix_into
from quadsmc.params import P_G
from quadsmc.sensors import imu_truth_into, measure_into

# The components' functions by the names the loop calls them (`loop_roles` makes them):
#   ctrl_init(cc, X_hat) -> z; ctrl_work(cc, z) -> (z', work)
#   ctrl_step(cc, z, t, X_hat, R, d_hat, z', U, S, att, work) -> (new z, limited)
#   est_init(ec) -> s; est_work(ec, s) -> (s', work); est_output(ec, s, X) -> (X_hat, d_hat, P)
#   est_predict(ec, s, u, s', work) -> new s
#   est_update(ec, s, y, s', innovation, work) -> (new s, nis, accepted, present)
#   est_output_into(ec, s, X, X_hat, d_hat, P, work); est_copy(ec, s, s') -> a copy of s
#   plant_init(pc, X, w) -> s; plant_work(pc, s) -> (s', work)
#   plant_step(pc, s, w, t, wind, dt, s', s_now, U, D, work) -> new s
#   ref_step(rc, t, R)
# Outputs are written into the arrays given (made once per flight); a new state is written
# into s' (a second state of the same shape, the one the loop does not hold) and returned, so
# that the loop swaps the two. The init and the value-returning est_output run once per flight.
ROLES = ("ctrl_init", "ctrl_work", "ctrl_step", "est_init", "est_work", "est_predict",
         "est_update", "est_output", "est_output_into", "est_copy", "plant_init", "plant_work",
         "plant_step", "ref_step")
# The roles the loop calls at the sites every flight's steps run (`est_predict` of the on-time
# filter, the update, the output, the controller, the plant, the reference): the engine
# compiles these calls inlined into the loop (engine/jit.py). Their other sites, the late
# filter's and the propagation's, call `<role>_call`, the same function not inlined, so that
# each inlined body is compiled once per loop.
HOT = ("ctrl_step", "est_predict", "est_update", "est_output_into", "plant_step", "ref_step")
# The components' own value-returning functions by role (components.py's protocol), which a
# component without functions that write into their outputs is flown by, through `ADAPTERS`.
VALUE_ROLES = ("ctrl_init", "ctrl_step", "est_init", "est_predict", "est_update", "est_output",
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
    nees: bool = True  # the NEES at each estimator step (metrics.nees); False: NaN, P not factored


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
    nominal vehicle (the mixer's); tick(n) is called every 500 steps when not None. Every
    array the steps write is made here, before the first step (ROLES: the components write
    into them), so that a step takes no heap block of its own.
    """
    dt = tm.dt
    X = inp.X0.copy()
    X_next = inp.X0.copy()  # the next step's state, swapped with X
    es = est_init(ec)  # noqa: F821 - bound by `bind`
    es_spare, ews = est_work(ec, es)  # noqa: F821
    X_hat0, d0, P0 = est_output(ec, es, X)  # noqa: F821 - the outputs' shapes, once
    X_hat, d_out, P = X_hat0.copy(), d0.copy(), P0.copy()
    late = tm.delay > 0 and tm.compensate
    # with late measurements: es is the delayed filter, `now` its propagation to t
    now, now_spare = es, es_spare
    if late:
        now = est_work(ec, es)[0]  # noqa: F821
        now_spare = est_work(ec, es)[0]  # noqa: F821
    zero6 = np.zeros(6)
    d_hat = d_out if d_out.size == 6 else zero6
    z = ctrl_init(cc, X_hat)  # noqa: F821
    z_spare, cws = ctrl_work(cc, z)  # noqa: F821
    R = np.zeros((4, 5))
    ref_row = np.zeros(12)
    U_cmd = np.zeros(4)
    U_est = np.zeros(4)
    S = np.zeros(6)
    att = np.zeros((3, 3))
    w = np.zeros(4)
    sat = False
    lim = False
    s_plant = plant_init(pc, X, w)  # noqa: F821
    s_spare, pws = plant_work(pc, s_plant)  # noqa: F821
    s_now = np.zeros(s_plant.size)
    U = np.zeros(4)
    D = np.zeros(6)
    y = np.zeros(inp.sensor_idx.size)
    nu = np.zeros(inp.sensor_idx.size)
    nees_L = np.zeros(P.shape)
    nees_work = np.zeros((2, X.size))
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
    inc = np.zeros(6)
    imu_mean = np.zeros(6)  # the mean of the IMU samples over the estimator's period
    imu_prev = np.zeros(10)  # the IMU's mean (6), then the period's input as U_in (4)
    n_imu = 0
    # Every array the steps touch, through views that hold no reference (linalg.borrowed:
    # numba's atomic reference counts, hundreds a step, were a fifth of the step); `held`
    # keeps what they view alive until the loop is left.
    held = (cc, ec, pc, rc, p, inp, out, X, X_next, es, es_spare, ews, X_hat, d_out, P, now,
        now_spare, zero6, d_hat, z, z_spare, cws, R, ref_row, U_cmd, U_est, S, att, w, s_plant,
        s_spare, pws, s_now, U, D, y, nu, nees_L, nees_work, no_wind, delays, U_ring, X_ring,
        U_mean, U_prev, imu_sum, inc, imu_mean, imu_prev)
    (cc, ec, pc, rc, p, inp, out, X, X_next, es, es_spare, ews, X_hat, d_out, P, now, now_spare,
        zero6, d_hat, z, z_spare, cws, R, ref_row, U_cmd, U_est, S, att, w, s_plant, s_spare, pws,
        s_now, U, D, y, nu, nees_L, nees_work, no_wind, delays, U_ring, X_ring, U_mean, U_prev,
        imu_sum, inc, imu_mean, imu_prev) = borrowed(held)
    for n in range(tm.n_steps):
        if n > 0:
            code = envelope_violation(X, ref_row, tm.envelope_tilt, tm.envelope_error)
            if code != FAIL_NONE:
                status[1] = code
                keep_alive(held)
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
            if lag > 0:
                put_row(X_ring, c % (lag + 1), X)
                if c > 0:
                    put_row(U_ring, (c - 1) % (lag + 1), U_in)
            i = c - lag  # the step whose sample arrives now (c itself without a delay)
            ni = i * ee
            if late:  # the delayed filter steps to i, on the input the loop gave then
                if i > 0:
                    es_new = est_predict_call(ec, es, U_ring[(i - 1) % (lag + 1)], es_spare, ews)  # noqa: F821
                    es_spare, es = es, es_new
            elif n > 0:  # on time, or the naive filter, which takes a late sample as current
                es_new = est_predict(ec, es, U_in, es_spare, ews)  # noqa: F821
                es_spare, es = es, es_new
            fused = False
            if i >= 0 and ni % tm.sample_every == 0:
                measure_into(X_ring[i % (lag + 1)] if lag > 0 else X, inp.sensor_idx,
                             inp.sensor_noise[ni // tm.sample_every], y)
                es_new, nis, ok, present = est_update(ec, es, y, es_spare, nu, ews)  # noqa: F821
                es_spare, es = es, es_new
                put_row(out.y, ni, y)
                put_row(out.innovation, ni, nu)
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
                    now_new = est_copy(ec, es, now_spare)  # noqa: F821
                    now_spare, now = now, now_new
                    s0 = max(i, 0)
                    for m in range(s0, c + 1):
                        if m > s0:
                            now_new = est_predict_call(ec, now, U_ring[(m - 1) % (lag + 1)],  # noqa: F821
                                                       now_spare, ews)
                            now_spare, now = now, now_new
                        if mixed and m > i and (m * ee) % tm.sample_every == 0:
                            measure_into(X_ring[m % (lag + 1)], inp.sensor_idx,
                                         inp.sensor_noise[m * ee // tm.sample_every], y)
                            arrived = 0
                            for j in range(delays.size):
                                if delays[j] > c - m:
                                    y[j] = np.nan
                                elif not np.isnan(y[j]):
                                    arrived += 1
                            if arrived > 0:  # the entries that arrived, fused at their time
                                now_new = est_update_call(ec, now, y, now_spare, nu, ews)[0]  # noqa: F821
                                now_spare, now = now, now_new
                elif c > 0:  # nothing fused: the same predictions, one more than last step
                    now_new = est_predict_call(ec, now, U_ring[(c - 1) % (lag + 1)], now_spare, ews)  # noqa: F821
                    now_spare, now = now, now_new
            est_output_into(ec, now if late else es, X, X_hat, d_out, P, ews)  # noqa: F821
            if P.shape[0] > 0 and tm.nees:
                out.nees[n] = nees_into(X, X_hat, P, nees_L, nees_work)
        if n % ce == 0:
            ref_step(rc, t, R)  # noqa: F821
            z_new, lim = ctrl_step(cc, z, t, X_hat, R, d_hat, z_spare, U_cmd, S, att, cws)  # noqa: F821
            z_spare, z = z, z_new
            sat = mix_into(U_cmd, X_hat, p, w)
            unmix_into(w, X_hat, p, U_est)  # what the rotors give, as far as the vehicle knows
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
        s_new = plant_step(pc, s_plant, w, t, inp.wind[n] if has_wind else no_wind, dt,  # noqa: F821
                           s_spare, s_now, U, D, pws)
        s_spare, s_plant = s_plant, s_new
        put_row(out.X, n, X)
        put_row(out.X_hat, n, X_hat)
        put_row(out.reference, n, ref_row)
        put_row(out.U_cmd, n, U_cmd)
        put_row(out.U, n, U)
        for j in range(4):
            out.rotor_speeds[n, j] = s_now[12 + j]
        put_row(out.S, n, S)
        put_row(out.disturbance, n, D)
        out.saturated[n] = sat
        out.limited[n] = lim
        if P.shape[0] > 0:
            for i in range(12):
                out.P_diag[n, i] = P[i, i]
        if d_out.size == 6:
            put_row(out.d_hat, n, d_hat)
        if has_noise:
            for i in range(12):
                s_plant[i] += inp.plant_noise[n, i]
        for i in range(12):
            X_next[i] = s_plant[i]
        X_before, X, X_next = X, X_next, X
        if ie > 0:
            imu_truth_into(X_before, X, dt, g, inc)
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
    keep_alive(held)


class Adapted(NamedTuple):
    """A loop role flown by an adapter (`ADAPTERS`) around a component's value-returning
    function (`value`; None for the adapters of work and copy, which need none). `owner`: a
    function of the component, which names the adapter's compiled copy (its types are the
    component's: numba's cache of it must be the component's own)."""

    template: Callable
    value: Callable | None
    owner: Callable


def _adapt_work(cfg, s):  # noqa: ANN001, ANN202 - numba types the adapters
    return s, ()  # a value-returning component writes nothing: its own state is its "spare"


def _adapt_ctrl_step(cc, z, t, X_hat, R, d_hat, zn, U, S, att, work):  # noqa: ANN001, ANN202
    U2, S2, att2, z2, limited = value(cc, z, t, X_hat, R, d_hat)  # noqa: F821 - bound by `bind`
    put(U, U2)
    put(S, S2)
    put2(att, att2)
    return z2, limited


def _adapt_est_predict(ec, s, u, sn, work):  # noqa: ANN001, ANN202
    return value(ec, s, u)  # noqa: F821


def _adapt_est_update(ec, s, y, sn, nu, work):  # noqa: ANN001, ANN202
    s2, nu2, nis, ok, present = value(ec, s, y)  # noqa: F821
    put(nu, nu2)
    return s2, nis, ok, present


def _adapt_est_output(ec, s, X, X_hat, d_hat, P, work):  # noqa: ANN001, ANN202
    X_hat2, d_hat2, P2 = value(ec, s, X)  # noqa: F821
    put(X_hat, X_hat2)
    put(d_hat, d_hat2)
    put2(P, P2)


def _adapt_est_copy(ec, s, sn):  # noqa: ANN001, ANN202
    return s  # a value-returning estimator never writes into a state it is given


def _adapt_plant_step(pc, s, w, t, wind, dt, sn, s_now, U, D, work):  # noqa: ANN001, ANN202
    s0, s1, U2, D2 = value(pc, s, w, t, wind, dt)  # noqa: F821
    put(s_now, s0)
    put(U, U2)
    put(D, D2)
    return s1


def _adapt_ref_step(rc, t, R):  # noqa: ANN001, ANN202
    put2(R, value(rc, t))  # noqa: F821


# loop role -> (adapter, the value role it calls, a value role of the same component)
ADAPTERS: dict[str, tuple[Callable, str | None, str]] = {
    "ctrl_work": (_adapt_work, None, "ctrl_step"),
    "ctrl_step": (_adapt_ctrl_step, "ctrl_step", "ctrl_step"),
    "est_work": (_adapt_work, None, "est_predict"),
    "est_predict": (_adapt_est_predict, "est_predict", "est_predict"),
    "est_update": (_adapt_est_update, "est_update", "est_update"),
    "est_output_into": (_adapt_est_output, "est_output", "est_output"),
    "est_copy": (_adapt_est_copy, None, "est_predict"),
    "plant_work": (_adapt_work, None, "plant_step"),
    "plant_step": (_adapt_plant_step, "plant_step", "plant_step"),
    "ref_step": (_adapt_ref_step, "ref_step", "ref_step"),
}


def loop_roles(values: dict[str, Callable], into: dict[str, Callable | None]
               ) -> dict[str, Callable | Adapted]:
    """The loop's ROLES from the components' value-returning functions (VALUE_ROLES) and the
    functions that write into their outputs (`into`, by loop role; None where a component has
    none: that role is flown by its adapter around the value function)."""
    roles: dict[str, Callable | Adapted] = {}
    for role in ROLES:
        fn = into.get(role)
        if fn is not None:
            roles[role] = fn
        elif role in ADAPTERS:
            template, value_role, owner = ADAPTERS[role]
            roles[role] = Adapted(template, None if value_role is None else values[value_role],
                                  values[owner])
        else:
            roles[role] = values[role]
    return roles


def adapter(a: Adapted, value: Callable | None, tag: str = "") -> types.FunctionType:
    """The adapter `a.template` calling `value` (a's value function, or its compiled twin);
    `tag` makes its qualified name unique (numba's on-disk cache is keyed by it)."""
    g = {**a.template.__globals__, "value": value}
    fn = types.FunctionType(a.template.__code__, g, a.template.__name__)
    fn.__qualname__ = f"{a.template.__qualname__}_{tag}" if tag else a.template.__qualname__
    fn.__module__ = a.template.__module__
    return fn


def bind(functions: dict[str, Callable], kernels: dict[str, Callable] | None = None,
         tag: str = "", hot: dict[str, Callable] | None = None) -> types.FunctionType:
    """`run_flight` with its component names (ROLES) bound to `functions`.

    `kernels` replaces the loop's own callees (mix_into, measure_into, ...) by name: the engine
    passes their compiled twins. `tag` makes the copy's qualified name unique (numba keys its
    on-disk cache by it, so each set of components gets its own cached loop). `hot` replaces
    the HOT roles at their every-step sites (the engine's inlined twins); their other sites
    call `functions`' own (as `<role>_call`). An `Adapted`
    role is bound to its adapter around the plain value function (the Python path's; the
    engine compiles its adapters itself, engine/jit.py).
    """
    g = dict(globals())
    if kernels:
        g.update({k: v for k, v in kernels.items() if k in g})
    g.update({role: adapter(fn, fn.value and plain(fn.value))
              if isinstance(fn, Adapted) else fn for role, fn in functions.items()})
    for role in HOT:  # the not-inlined twin of an inlined role (the same function in Python)
        g[f"{role}_call"] = g[role]
    g.update(hot or {})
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
