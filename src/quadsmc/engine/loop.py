"""The closed loop of sim.py for the built-in components, as one kernel that numba compiles.

Same order of operations as `sim.simulate` (which is the reference and the path for user
components): at a control step, EKF predict with the previous input, then the sensor update if
a sample is due, then the controller on X_hat, the mixer, and the input the rotors give as the
estimator believes it; every plant step, the disturbance, the input the held rotor speeds give
at the true state, one plant step (plant.py) and the injected process noise. The envelope is checked at the
start of each step after the first.
"""

from __future__ import annotations

import numpy as np

from quadsmc.control.smc import controller_step
from quadsmc.envelope import FAIL_NONE, envelope_violation
from quadsmc.estimation.ekf import covariance_predict, ekf_update
from quadsmc.estimation.quadrotor import (
    ekf_process,
    ekf_process_jacobian,
    finite_difference_update,
    nees,
)
from quadsmc.linalg import matmul
from quadsmc.mixer import mix, unmix
from quadsmc.plant import plant_step
from quadsmc.references import reference
from quadsmc.sensors import measure

EST_EKF, EST_TRUE, EST_FD = 0, 1, 2


def run_flight(p, pos_kind, pos_prm, yaw_kind, yaw_prm, dist_table,
               k, q, lam, sw_kind, width, limits, wn, zeta, Ad, Bd,
               est_kind, sensor_idx, C, R, Q, gates, x0_hat, P0, sensor_dt,
               sensor_noise, plant_noise, X0, dt, every, sample_every, n_steps, env_tilt, env_err,
               plant_kind, pp, wind, n_dist, rotated,
               o_X, o_Xh, o_ref, o_Ucmd, o_U, o_w, o_S, o_D, o_sat, o_lim, o_y, o_innov, o_nis, o_rej,
               o_Pd, o_nees, o_dhat, status):  # untyped: numba types it from the call
    """Fly n_steps; fill the o_* rows; status = [rows written, failure code]."""
    dt_c = dt * every
    X = X0.copy()
    s_plant = np.zeros(16)
    s_plant[0:12] = X
    no_wind = np.zeros(3)
    has_wind = wind.shape[0] > 0
    xh = x0_hat.copy()
    P = P0.copy()
    last = np.full(sensor_idx.size, np.nan)
    X_hat = X.copy() if est_kind == EST_TRUE else xh[0:12].copy()
    d_hat = np.zeros(6)
    z = np.empty(4)
    z[0], z[1], z[2], z[3] = X_hat[8], 0.0, X_hat[10], 0.0
    ref_row = np.empty(12)
    U_cmd = np.zeros(4)
    U_est = np.zeros(4)
    S = np.zeros(6)
    w = np.zeros(4)
    sat = False
    lim = False
    has_noise = plant_noise.shape[0] > 0
    status[0] = 0
    status[1] = FAIL_NONE
    for n in range(n_steps):
        if n > 0:
            code = envelope_violation(X, ref_row, env_tilt, env_err)
            if code != FAIL_NONE:
                status[1] = code
                return
        t = n * dt
        if n % every == 0:
            if est_kind == EST_EKF and n > 0:
                Fm = ekf_process_jacobian(xh, U_est, p, dt_c, n_dist, rotated)
                xh = ekf_process(xh, U_est, p, dt_c, n_dist, rotated)
                P = covariance_predict(Fm, P, Q)
            if n % sample_every == 0:
                y = measure(X, sensor_idx, sensor_noise[n // sample_every])
                o_y[n] = y
                if est_kind == EST_EKF:
                    xh, P, nu, _, nis, ok, present = ekf_update(xh, P, y, matmul(C, xh), C, R, gates)
                    o_innov[n] = nu
                    o_nis[n] = nis
                    o_rej[n] = (not ok) and present > 0
                elif est_kind == EST_FD:
                    xh, last = finite_difference_update(xh, last, y, sensor_idx, sensor_dt,
                                                        sensor_idx.size == 12)
            if est_kind == EST_TRUE:
                X_hat = X.copy()
            else:
                X_hat = xh[0:12].copy()
            if est_kind == EST_EKF:
                o_nees[n] = nees(X, X_hat, P[0:12, 0:12])
                if n_dist > 0:
                    d_hat = xh[12:18].copy()
            Rf = reference(t, pos_kind, pos_prm, yaw_kind, yaw_prm)
            U_cmd, S, att, z, lim = controller_step(z, X_hat, Rf, k, q, lam, sw_kind, width, limits,
                                                    wn, zeta, Ad, Bd, p, d_hat)
            w, sat = mix(U_cmd, X_hat, p)
            U_est = unmix(w, X_hat, p)
            for i in range(3):
                ref_row[2 * i] = Rf[i, 0]
                ref_row[2 * i + 1] = Rf[i, 1]
                ref_row[6 + 2 * i] = att[i, 0]
                ref_row[7 + 2 * i] = att[i, 1]
        if n == 0:
            s_plant[12:16] = w
        s_now, s_plant, U, D = plant_step(plant_kind, s_plant, w, pp, t, dist_table,
                                          wind[n] if has_wind else no_wind, dt)
        o_X[n] = X
        o_Xh[n] = X_hat
        o_ref[n] = ref_row
        o_Ucmd[n] = U_cmd
        o_U[n] = U
        o_w[n] = s_now[12:16]
        o_S[n] = S
        o_D[n] = D
        o_sat[n] = sat
        o_lim[n] = lim
        if est_kind == EST_EKF:
            for i in range(12):
                o_Pd[n, i] = P[i, i]
            if n_dist > 0:
                o_dhat[n] = d_hat
        if has_noise:
            for i in range(12):
                s_plant[i] += plant_noise[n, i]
        X = s_plant[0:12].copy()
        status[0] = n + 1
