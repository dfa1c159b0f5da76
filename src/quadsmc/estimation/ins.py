"""A strapdown inertial navigation EKF: it predicts with the IMU and corrects with the pose.

Not in the paper (whose EKF predicts with the model, eq. 14, and the rotor inputs); this is how
flight stacks (PX4's EKF2, ArduPilot's EKF3) estimate: the accelerometer and the gyro drive the
kinematics, and a position and attitude fix (motion capture, GNSS and a compass) at 10-100 Hz
corrects them. It needs no model of the vehicle, so mass, thrust and drag errors do not enter.

State (15): position p (3, world), velocity v (3, world), the paper's angles eta = (psi, theta,
phi), accelerometer bias b_a (3, body) and gyro bias b_g (3, body). Inputs: the IMU's mean
specific force f_m and body rates w_m over the estimator's period (sensors.imu; the loop
averages its samples, loop.py), then the period's rotor input U (the loop hands 10 entries).
Mechanisation, frames as in frames.py (R = Rz(psi) Ry(-theta) Rx(-phi) body to world,
Omega = W(eta_s) eta_s_dot with eta_s = (psi, -theta, -phi)):

    p_dot = v,   v_dot = R(eta) (f_m - b_a) - g e3,
    eta_s_dot = W(eta_s)^-1 (w_m - b_g)  (psi_dot = eta_s_dot[0], theta_dot = -eta_s_dot[1],
                                          phi_dot = -eta_s_dot[2]),
    b_a_dot = 0 + random walk,  b_g_dot = 0 + random walk,

discretised by one RK4 step of the estimator period with the inputs held. F is the exact
Jacobian of that discrete map, by complex-step differentiation (F e_k = Im f(x + i h e_k) / h,
h = 1e-30: no subtraction, so exact to rounding; Martins, Sturdza and Alonso, "The complex-step
derivative approximation", ACM TOMS 2003), from the same function that propagates the state.
Q: the accelerometer's white noise N_a integrated into velocity and position (the white-
acceleration blocks, isotropic, so R drops out), the gyro's N_g mapped into the angles by
M = S W(eta_s)^-1 (S = diag(1, -1, -1)), and the biases' random walks K_a, K_g.

Disturbance estimate (estimate_disturbances, for a controller that cancels it, as with the
pose EKF's option): the IMU measures the acceleration the model of eq. 14 only predicts, so
their difference is the additive disturbance D of eq. 14's translation, measured each period:
z = R(eta)(f_m - b_a) - a_axis(eta) U_1 / m (a_axis the model's thrust direction, model.
thrust_axis, the one that fits the plant as the EKF's process_model "auto" chooses), low-pass
filtered with time constant tau, d <- d + T / (tau + T) (z - d). The rotational part is left at
0: the gyro gives no angular acceleration without differencing its noise.

Measurements: the pose layout (position and angles) or position only; y = H x with H a
selection; the update, with missing entries and chi-square gating, is estimation/ekf.py's.
Output, in eq. 12 order: position, velocity, angles, and the angle rates M (w_m - b_g) from the
bias-corrected gyro; its covariance P12 = A P A^T + M (N_g^2 / T) M^T, A the map from the state
(rates: -M on b_g), T the estimator period (the gyro noise of the period's mean).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from pydantic import Field, model_validator

from quadsmc.components import BuildContext
from quadsmc.estimation.ekf import (
    UpdateWork,
    covariance_predict_into,
    ekf_update_into,
    gate_thresholds,
    update_work,
)
from quadsmc.estimation.quadrotor import EstimatorBase, rotated_thrust
from quadsmc.linalg import (
    matmul_into,
    matmul_nt_into,
    plus_scaled_into,
    put,
    put2,
    rk4_combine_into,
)
from quadsmc.model import thrust_axis
from quadsmc.params import P_G, P_M
from quadsmc.rigid_body import rotation_entries
from quadsmc.sensors import NoiseStd

N_INS = 15
# (eq. 12 index, INS state index) for x, y, z, xd, yd, zd, psi, theta, phi; rates are not states
EQ12_PAIRS = ((0, 0), (2, 1), (4, 2), (1, 3), (3, 4), (5, 5), (6, 6), (8, 7), (10, 8))
FROM_EQ12 = dict(EQ12_PAIRS)
COMPLEX_STEP = 1e-30


class InsSpec(EstimatorBase):
    """The [estimator] section for kind = "ins" (sensors.imu must be enabled)."""

    kind: Literal["ins"] = Field("ins", description="strapdown EKF: predicts with the IMU, "
                                 "corrects with the pose (not in the paper)")
    measurement_std: NoiseStd = Field(default_factory=NoiseStd,
                                      description="the pose noise std the filter assumes (its R)")
    accel_noise_density: float = Field(
        3.9e-3, gt=0.0, le=10.0, description="the accelerometer white noise it assumes [m/s^2/sqrt(Hz)]")
    gyro_noise_density: float = Field(
        8.7e-5, gt=0.0, le=10.0, description="the gyro white noise it assumes [rad/s/sqrt(Hz)]")
    accel_random_walk: float = Field(
        1e-3, gt=0.0, le=10.0, description="the accelerometer bias walk it assumes [m/s^3/sqrt(Hz)]")
    gyro_random_walk: float = Field(
        1e-5, gt=0.0, le=10.0, description="the gyro bias walk it assumes [rad/s^2/sqrt(Hz)]")
    accel_bias_p0_std: float = Field(0.2, gt=0.0, le=100.0,
                                     description="sqrt of P0 for each accelerometer bias [m/s^2]")
    gyro_bias_p0_std: float = Field(0.01, gt=0.0, le=10.0,
                                    description="sqrt of P0 for each gyro bias [rad/s]")
    gate_probability: float | None = Field(
        None, gt=0.0, le=1.0,
        description="chi-square gate on the NIS: reject a sample beyond this quantile (1 or unset: none)")
    estimate_disturbances: bool = Field(
        False, description="estimate eq. 14's translational disturbance from the accelerometer and "
        "the rotor input, for the controller to cancel (module docstring)")
    disturbance_time_constant: float = Field(
        0.1, gt=0.0, le=100.0, description="low-pass time constant of that estimate [s]")

    @property
    def predicts_with_imu(self) -> bool:
        return True

    @model_validator(mode="after")
    def _std(self) -> InsSpec:
        std = self.measurement_std.state_std()
        if std.max() > 1e6 or std.min() < 1e-9:
            raise ValueError("measurement_std: each in [1e-9, 1e6] (R positive-definite)")
        return self


class InsConfig(NamedTuple):
    dt: float          # estimator period: one RK4 step
    g: float
    m: float           # the nominal mass, for the disturbance estimate
    rotated: bool      # the model's thrust turns with yaw (the rigid body's), model.thrust_axis
    alpha: float       # the estimate's low-pass gain T / (tau + T); 0: not estimated
    H: np.ndarray      # (m, 15) selection
    R: np.ndarray
    gates: np.ndarray
    noise: np.ndarray  # [N_a^2, N_g^2, K_a^2, K_g^2] (continuous densities squared)
    x0: np.ndarray
    P0: np.ndarray


def ins_config(spec: InsSpec, indices: np.ndarray, p: np.ndarray, dt: float,
               x0_hat: np.ndarray, plant_kind: str = "paper") -> InsConfig:
    """The record for the sensor layout `indices` (eq. 12), estimator period dt, first
    estimate, and the plant flown (the thrust direction the disturbance estimate assumes)."""
    bad = [int(i) for i in indices if int(i) not in FROM_EQ12]
    if bad:
        raise ValueError("estimator.kind: ins fuses positions, velocities and angles; the angle "
                         "rates of sensors.measured = 'full' are not its states (use pose or position)")
    H = np.zeros((indices.size, N_INS))
    for r, i in enumerate(indices):
        H[r, FROM_EQ12[int(i)]] = 1.0
    std = spec.measurement_std.state_std()[indices]
    x0 = np.zeros(N_INS)
    s0 = np.empty(N_INS)
    p0 = np.array(spec.p0_std)
    for i, j in FROM_EQ12.items():
        x0[j] = x0_hat[i]
        s0[j] = p0[i]
    s0[9:12] = spec.accel_bias_p0_std
    s0[12:15] = spec.gyro_bias_p0_std
    noise = np.array([spec.accel_noise_density, spec.gyro_noise_density, spec.accel_random_walk,
                      spec.gyro_random_walk]) ** 2
    alpha = dt / (spec.disturbance_time_constant + dt) if spec.estimate_disturbances else 0.0
    return InsConfig(float(dt), float(p[P_G]), float(p[P_M]),
                     rotated_thrust("auto", plant_kind), float(alpha), H, np.diag(std * std),
                     gate_thresholds(indices.size, spec.gate_probability), noise, x0,
                     np.diag(s0 * s0))


def ins_derivative(x: np.ndarray, imu: np.ndarray, g: float) -> np.ndarray:
    """x_dot of the mechanisation (module docstring) for the IMU's (f_m, w_m) (`ins_derivative_into`)."""
    xd = np.empty_like(x)
    ins_derivative_into(x, imu, g, xd)
    return xd


def ins_derivative_into(x: np.ndarray, imu: np.ndarray, g: float, xd: np.ndarray) -> None:
    """`ins_derivative` written into xd (x's size and kind; not x). x may be complex (complex-
    step differentiation): only operations defined on complex numbers are used."""
    psi, theta, phi = x[6], x[7], x[8]
    cs, ss = np.cos(psi), np.sin(psi)
    ct, st = np.cos(theta), -np.sin(theta)  # of -theta, -phi: the standard ZYX angles
    cp, sp = np.cos(phi), -np.sin(phi)
    f0, f1, f2 = imu[0] - x[9], imu[1] - x[10], imu[2] - x[11]
    # R = Rz(psi) Ry(-theta) Rx(-phi), as rigid_body.rotation_matrix
    xd[0], xd[1], xd[2] = x[3], x[4], x[5]
    xd[3] = cs * ct * f0 + (cs * st * sp - ss * cp) * f1 + (cs * st * cp + ss * sp) * f2
    xd[4] = ss * ct * f0 + (ss * st * sp + cs * cp) * f1 + (ss * st * cp - cs * sp) * f2
    xd[5] = -st * f0 + ct * sp * f1 + ct * cp * f2 - g
    w0, w1, w2 = imu[3] - x[12], imu[4] - x[13], imu[5] - x[14]
    # eta_s_dot = W(eta_s)^-1 Omega (ZYX): psi_s' = (sp w1 + cp w2) / ct, theta_s' = cp w1 - sp w2,
    # phi_s' = w0 + (st / ct)(sp w1 + cp w2)
    a = (sp * w1 + cp * w2) / ct
    xd[6] = a
    xd[7] = -(cp * w1 - sp * w2)
    xd[8] = -(w0 + st * a)
    for i in range(9, x.size):  # the biases' random walks
        xd[i] = 0.0


def ins_step(x: np.ndarray, imu: np.ndarray, g: float, dt: float) -> np.ndarray:
    """One classical RK4 step of the mechanisation with the IMU held over dt (`ins_step_into`)."""
    out = np.empty_like(x)
    ins_step_into(x, imu, g, dt, out, np.empty((4, x.size), dtype=x.dtype))
    return out


def ins_step_into(x: np.ndarray, imu: np.ndarray, g: float, dt: float, out: np.ndarray,
                  kv: np.ndarray) -> None:
    """`ins_step` written into out (not x), kv (4, n) of x's kind as scratch for the stages:
    k1 = f(x), k2 = f(x + dt/2 k1), k3 = f(x + dt/2 k2), k4 = f(x + dt k3),
    x+ = x + dt/6 (k1 + 2 k2 + 2 k3 + k4); out holds each stage's state on the way."""
    k1, k2, k3, k4 = kv[0], kv[1], kv[2], kv[3]
    hh = 0.5 * dt
    ins_derivative_into(x, imu, g, k1)
    plus_scaled_into(x, hh, k1, out)
    ins_derivative_into(out, imu, g, k2)
    plus_scaled_into(x, hh, k2, out)
    ins_derivative_into(out, imu, g, k3)
    plus_scaled_into(x, dt, k3, out)
    ins_derivative_into(out, imu, g, k4)
    rk4_combine_into(x, dt / 6.0, k1, k2, k3, k4, out)


class JacobianWork(NamedTuple):
    """`ins_step_jacobian_into`'s complex scratch (`ins_jacobian_work`)."""

    xc: np.ndarray   # (15,) the perturbed state
    col: np.ndarray  # (15,) its step
    kv: np.ndarray   # (4, 15) the stages


def ins_jacobian_work() -> JacobianWork:
    return JacobianWork(np.zeros(N_INS, dtype=np.complex128), np.zeros(N_INS, dtype=np.complex128),
                        np.zeros((4, N_INS), dtype=np.complex128))


def ins_step_jacobian(x: np.ndarray, imu: np.ndarray, g: float, dt: float) -> np.ndarray:
    """d ins_step / dx (15 x 15) by complex step: exact to rounding (`ins_step_jacobian_into`)."""
    F = np.empty((N_INS, N_INS))
    ins_step_jacobian_into(x, imu, g, dt, F, ins_jacobian_work())
    return F


def ins_step_jacobian_into(x: np.ndarray, imu: np.ndarray, g: float, dt: float, F: np.ndarray,
                           work: JacobianWork) -> None:
    """`ins_step_jacobian` written into F (15 x 15): column k is Im ins_step(x + i h e_k) / h."""
    xc, col = work.xc, work.col
    for k in range(N_INS):
        for i in range(N_INS):
            xc[i] = x[i]
        xc[k] = x[k] + COMPLEX_STEP * 1j
        ins_step_into(xc, imu, g, dt, col, work.kv)
        for i in range(N_INS):
            F[i, k] = col[i].imag / COMPLEX_STEP


def rate_map(x: np.ndarray) -> np.ndarray:
    """M (3 x 3): the paper's angle rates (psid, thetad, phid) from body rates, at x's angles:
    the matrix of the rows ins_derivative writes out for xd[6:9] (`rate_map_into`)."""
    M = np.empty((3, 3))
    rate_map_into(x, M)
    return M


def rate_map_into(x: np.ndarray, M: np.ndarray) -> None:
    """`rate_map` written into M (3 x 3)."""
    theta, phi = x[7], x[8]
    ct, st = math.cos(theta), -math.sin(theta)
    cp, sp = math.cos(phi), -math.sin(phi)
    M[0, 0], M[0, 1], M[0, 2] = 0.0, sp / ct, cp / ct
    M[1, 0], M[1, 1], M[1, 2] = 0.0, -cp, sp
    M[2, 0], M[2, 1], M[2, 2] = -1.0, -st * sp / ct, -st * cp / ct


def ins_process_noise(cfg: InsConfig, x: np.ndarray) -> np.ndarray:
    """Q over one period (module docstring; `ins_process_noise_into`)."""
    Q = np.empty((N_INS, N_INS))
    ins_process_noise_into(cfg, x, Q, np.empty((3, 3)))
    return Q


def ins_process_noise_into(cfg: InsConfig, x: np.ndarray, Q: np.ndarray, M: np.ndarray) -> None:
    """`ins_process_noise` written into Q (15 x 15), M (3 x 3) scratch for the rate map."""
    dt = cfg.dt
    na, ng, ka, kg = cfg.noise[0], cfg.noise[1], cfg.noise[2], cfg.noise[3]
    for i in range(N_INS):
        for j in range(N_INS):
            Q[i, j] = 0.0
    for i in range(3):
        Q[i, i] = na * dt ** 3 / 3.0
        Q[i, 3 + i] = Q[3 + i, i] = na * dt * dt / 2.0
        Q[3 + i, 3 + i] = na * dt
        Q[9 + i, 9 + i] = ka * dt
        Q[12 + i, 12 + i] = kg * dt
    rate_map_into(x, M)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += M[i, k] * M[j, k]
            Q[6 + i, 6 + j] = ng * dt * acc


InsState = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def ins_init(cfg: InsConfig) -> InsState:
    """(x, P, the last period's IMU mean, the disturbance estimate d (3))."""
    return cfg.x0.copy(), cfg.P0.copy(), np.zeros(6), np.zeros(3)


class InsWork(NamedTuple):
    """The INS component's scratch, made once per flight (`ins_work`)."""

    F: np.ndarray          # (15, 15) the process Jacobian
    Q: np.ndarray          # (15, 15) the process noise
    M: np.ndarray          # (3, 3) the rate map
    cov: np.ndarray        # (2, 15, 15) covariance_predict_into's
    jac: JacobianWork
    kv: np.ndarray         # (4, 15) the real step's stages
    y_pred: np.ndarray     # (m,)
    update: UpdateWork
    A: np.ndarray          # (12, 15) the output's map from the state
    AP: np.ndarray         # (12, 15)
    X12: np.ndarray        # (12,) zeros but the angles, for the disturbance's thrust axis


def ins_work(cfg: InsConfig, s: InsState) -> tuple[InsState, InsWork]:
    """(a second state to write into, the scratch): what the loop makes once per flight."""
    m = cfg.H.shape[0]
    work = InsWork(np.empty((N_INS, N_INS)), np.empty((N_INS, N_INS)), np.empty((3, 3)),
                   np.empty((2, N_INS, N_INS)), ins_jacobian_work(), np.empty((4, N_INS)),
                   np.empty(m), update_work(N_INS, m), np.zeros((12, N_INS)),
                   np.empty((12, N_INS)), np.zeros(12))
    return (s[0].copy(), s[1].copy(), s[2].copy(), s[3].copy()), work


def ins_disturbance(cfg: InsConfig, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
    """d low-pass filtered towards R (f_m - b_a) - a_axis U_1 / m (`ins_disturbance_into`)."""
    dn = np.empty(3)
    ins_disturbance_into(cfg, x, u, d, dn, np.zeros(12))
    return dn


def ins_disturbance_into(cfg: InsConfig, x: np.ndarray, u: np.ndarray, d: np.ndarray,
                         dn: np.ndarray, X: np.ndarray) -> None:
    """`ins_disturbance` written into dn (3; not d); X: 12 zeros, where x's angles are put in
    eq. 12 order for the model's thrust axis."""
    R = rotation_entries(x[6], x[7], x[8])  # row by row, rigid_body.rotation_matrix's
    X[6], X[8], X[10] = x[6], x[7], x[8]
    axis = thrust_axis(X, cfg.rotated)
    for i in range(3):
        z = R[3 * i] * (u[0] - x[9]) + R[3 * i + 1] * (u[1] - x[10]) + R[3 * i + 2] * (u[2] - x[11])
        z -= axis[i] * u[6] / cfg.m
        dn[i] = d[i] + cfg.alpha * (z - d[i])


def ins_predict(cfg: InsConfig, s: InsState, u: np.ndarray) -> InsState:
    """x- = f(x+, imu), P- = F P+ F^T + Q, F the exact Jacobian at the posterior; u is the
    IMU's mean (6) then the period's rotor input (4) (`ins_predict_into`)."""
    sn, work = ins_work(cfg, s)
    return ins_predict_into(cfg, s, u, sn, work)


def ins_predict_into(cfg: InsConfig, s: InsState, u: np.ndarray, sn: InsState,
                     work: InsWork) -> InsState:
    """`ins_predict` written into sn (returned)."""
    x, P, _, d = s
    imu = sn[2]
    for i in range(6):
        imu[i] = u[i]
    ins_step_jacobian_into(x, imu, cfg.g, cfg.dt, work.F, work.jac)
    ins_process_noise_into(cfg, x, work.Q, work.M)
    if cfg.alpha > 0.0:
        ins_disturbance_into(cfg, x, u, d, sn[3], work.X12)
    else:
        put(sn[3], d)
    ins_step_into(x, imu, cfg.g, cfg.dt, sn[0], work.kv)
    covariance_predict_into(work.F, P, work.Q, sn[1], work.cov)
    return sn


def ins_correct(cfg: InsConfig, s: InsState, y: np.ndarray
                ) -> tuple[InsState, np.ndarray, float, bool, int]:
    """The pose update (estimation/ekf.py: eq. 20 in square-root form, missing entries, gating;
    `ins_correct_into`)."""
    sn, work = ins_work(cfg, s)
    nu = np.empty(y.size)
    sn, nis, ok, present = ins_correct_into(cfg, s, y, sn, nu, work)
    return sn, nu, nis, ok, present


def ins_correct_into(cfg: InsConfig, s: InsState, y: np.ndarray, sn: InsState, nu: np.ndarray,
                     work: InsWork) -> tuple[InsState, float, bool, int]:
    """`ins_correct` written into sn (returned; the prior when nothing is fused) and nu."""
    x, P, imu, d = s
    matmul_into(cfg.H, x, work.y_pred)
    nis, ok, present = ekf_update_into(x, P, y, work.y_pred, cfg.H, cfg.R, cfg.gates, sn[0],
                                       sn[1], nu, work.update)
    put(sn[2], imu)
    put(sn[3], d)
    return sn, nis, ok, present


def ins_output(cfg: InsConfig, s: InsState, X: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X_hat in eq. 12 order, the rates from the bias-corrected gyro, and its covariance; the
    disturbance estimate (6, rotational part 0) when it is estimated (`ins_output_into`)."""
    X_hat, P12 = np.empty(12), np.empty((12, 12))
    d_hat = np.zeros(6 if cfg.alpha > 0.0 else 0)
    ins_output_into(cfg, s, X, X_hat, d_hat, P12, ins_work(cfg, s)[1])
    return X_hat, d_hat, P12


def ins_output_into(cfg: InsConfig, s: InsState, X: np.ndarray, X_hat: np.ndarray,
                    d_hat: np.ndarray, P12: np.ndarray, work: InsWork) -> None:
    """`ins_output` written into X_hat (12), d_hat (6 or 0) and P12 (12 x 12); work: the
    component's scratch (its A, AP and M)."""
    x, P, imu, d = s
    M, A = work.M, work.A
    rate_map_into(x, M)
    for i in range(12):
        for j in range(N_INS):
            A[i, j] = 0.0
    for i, j in EQ12_PAIRS:
        X_hat[i] = x[j]
        A[i, j] = 1.0
    for r in range(3):
        acc = 0.0
        for k in range(3):
            acc += M[r, k] * (imu[3 + k] - x[12 + k])
            A[7 + 2 * r, 12 + k] = -M[r, k]
        X_hat[7 + 2 * r] = acc
    matmul_into(A, P, work.AP)
    matmul_nt_into(work.AP, A, P12)
    white = cfg.noise[1] / cfg.dt  # the gyro's white noise in the period's mean
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += M[r, k] * M[c, k]
            P12[7 + 2 * r, 7 + 2 * c] += white * acc
    if d_hat.size == 6:
        d_hat[0], d_hat[1], d_hat[2] = d[0], d[1], d[2]
        d_hat[3], d_hat[4], d_hat[5] = 0.0, 0.0, 0.0


def ins_copy(cfg: InsConfig, s: InsState, sn: InsState) -> InsState:
    """s copied into sn (returned)."""
    put(sn[0], s[0])
    put2(sn[1], s[1])
    put(sn[2], s[2])
    put(sn[3], s[3])
    return sn


class INS:
    """The strapdown EKF as a component (see the module docstring). State: (x of 15, P, the
    IMU mean of the last period, the disturbance estimate)."""

    Config = InsSpec
    init = staticmethod(ins_init)
    predict = staticmethod(ins_predict)
    update = staticmethod(ins_correct)
    output = staticmethod(ins_output)
    work = staticmethod(ins_work)
    predict_into = staticmethod(ins_predict_into)
    update_into = staticmethod(ins_correct_into)
    output_into = staticmethod(ins_output_into)
    copy_into = staticmethod(ins_copy)

    @staticmethod
    def record(spec: InsSpec, ctx: BuildContext) -> InsConfig:
        return ins_config(spec, ctx.sensor_idx, ctx.p, ctx.estimator_dt, ctx.x0_hat, ctx.plant_kind)
