"""State estimators for the quadrotor loop: the paper's EKF, the oracle, and naive differencing.

Each is a component (components.py): `init(cfg) -> s`, `predict(cfg, s, U) -> s` once per
control step, `update(cfg, s, y) -> (s, innovation, nis, accepted, present)` when a measurement
arrives (entries may be NaN: missing), `output(cfg, s, X) -> (X_hat, d_hat, P)`.
`QuadrotorEKF` is the same EKF on the generic, model-agnostic filter of estimation/ekf.py.

EKF (the paper, eq. 15-21): the process model is eq. 14 discretised by one classical RK4 step
of the control period (the same integrator as the plant), with its exact Jacobian
(`model.rk4_step_jacobian`); the measurement model is y = C X for the configured layout.
Q is the discrete white-acceleration covariance (`model.white_accel_covariance`).
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

import numpy as np
from pydantic import Field, model_validator

from quadsmc.components import BuildContext, ComponentSpec
from quadsmc.estimation.ekf import (
    EKFState,
    ExtendedKalmanFilter,
    UpdateInfo,
    UpdateWork,
    covariance_predict_into,
    ekf_update_into,
    gate_thresholds,
    update_work,
)
from quadsmc.linalg import cholesky_into, matmul_into, put, put2, solve_lower_into, sum_squares
from quadsmc.model import (
    jacobian_work,
    rk4_step_into,
    rk4_step_jacobian_D_into,
    rk4_step_jacobian_into,
    white_accel_covariance,
)
from quadsmc.ops import select
from quadsmc.sensors import NoiseStd, selection_matrix

Vec6 = tuple[float, float, float, float, float, float]
Vec12 = tuple[float, float, float, float, float, float, float, float, float, float, float, float]


class EstimatorBase(ComponentSpec):
    """What every estimator section has: its kind and the initial estimate."""

    initial_offset: Vec12 = Field((0.0,) * 12, description="x0 - X(0), eq. 12 order [SI]")
    p0_std: Vec12 = Field((0.05, 0.1, 0.05, 0.1, 0.05, 0.1, 0.02, 0.05, 0.02, 0.05, 0.02, 0.05),
                          description="sqrt of P0's diagonal, eq. 12 order [SI]")
    sample_initial_error: bool = Field(
        False, description="draw x0 - X(0) from N(initial_offset, P0) with the scenario seed")

    @property
    def predicts_with_imu(self) -> bool:
        """Whether predict takes the IMU's mean and the input (10) rather than U (4): an
        estimator's section says so, and sensors.imu must then be on (and off otherwise)."""
        return False

    @model_validator(mode="after")
    def _p0(self) -> EstimatorBase:
        if any(not 1e-9 <= v <= 1e6 for v in self.p0_std):
            raise ValueError("p0_std: each in [1e-9, 1e6] (P0 positive-definite and representable)")
        return self


ProcessModel = Literal["auto", "paper", "rotated_thrust"]


def rotated_thrust(process_model: str, plant_kind: str) -> bool:
    """Whether the process model turns the thrust with yaw (R(psi, theta, phi) e3) rather than
    eq. 14's yaw-blind direction. "auto" picks the model that fits the plant: eq. 14 on the
    paper's plant (eq. 3, the same dynamics), the rotated thrust on the rigid body, where eq. 14
    is wrong once psi is far from 0 (robust_rigid with the yaw held at 1.5 rad tracks 5 cm, at
    2 rad and beyond it fails: tests/test_long_flight.py)."""
    if process_model == "auto":
        return plant_kind != "paper"
    return process_model == "rotated_thrust"


class EstimatorSpec(EstimatorBase):
    """The [estimator] section of the built-in estimators (they share the EKF's settings)."""

    kind: Literal["ekf", "true_state", "finite_difference"] = Field(
        "ekf", description="ekf (the paper), true_state (oracle) or finite_difference (naive)")
    measurement_std: NoiseStd = Field(default_factory=NoiseStd,
                                      description="the noise std the filter assumes (its R)")
    accel_noise_density: Vec6 = Field(
        (0.1, 0.1, 0.1, 0.1, 0.1, 0.1),
        description="Q: white-acceleration density per axis x, y, z, psi, theta, phi "
        "[m/s^2/sqrt(Hz), rad/s^2/sqrt(Hz)]")
    gate_probability: float | None = Field(
        None, gt=0.0, le=1.0,
        description="chi-square gate on the NIS: reject a sample beyond this quantile (1 or unset: none)")
    process_model: ProcessModel = Field(
        "auto", description="paper: eq. 14, whose thrust direction ignores yaw; rotated_thrust: "
        "the thrust along the rigid body's R(psi, theta, phi) e3, so yaw turns it (not in the "
        "paper); auto: the one that fits the plant flown (paper on plant.kind = paper, whose eq. 3 "
        "is eq. 14's; rotated_thrust on rigid_body)")
    estimate_disturbances: bool = Field(
        False, description="augment the EKF with the additive disturbance D of eq. 14 (random walk; "
        "not in the paper) and let the controller cancel it")
    disturbance_density: Vec6 = Field(
        (1.0, 1.0, 1.0, 5.0, 5.0, 5.0),
        description="random-walk density of D per axis x, y, z, psi, theta, phi "
        "[m/s^3/sqrt(Hz), rad/s^3/sqrt(Hz)]")
    disturbance_p0_std: Vec6 = Field((0.5, 0.5, 0.5, 2.0, 2.0, 2.0),
                                     description="sqrt of P0 for D [m/s^2, rad/s^2]")

    @model_validator(mode="after")
    def _check(self) -> EstimatorSpec:
        # bounds that keep Q, R and P0 (squares of these) positive and finite in float64
        for name in ("accel_noise_density", "disturbance_density"):
            if any(not 0.0 <= v <= 1e6 for v in getattr(self, name)):
                raise ValueError(f"{name}: each in [0, 1e6]")
        if any(not 1e-9 <= v <= 1e6 for v in self.disturbance_p0_std):
            raise ValueError("disturbance_p0_std: each in [1e-9, 1e6]")
        std = self.measurement_std.state_std()
        if std.max() > 1e6:
            raise ValueError("measurement_std: each at most 1e6")
        if self.kind == "ekf" and std.min() < 1e-9:
            raise ValueError("measurement_std: each at least 1e-9 for the EKF (R positive-definite)")
        return self

    @property
    def n_dist(self) -> int:
        """How many disturbance states augment the 12 of eq. 12 (0 or 6)."""
        return 6 if self.estimate_disturbances else 0

    def P0(self) -> np.ndarray:
        s = np.array(self.p0_std + (self.disturbance_p0_std if self.n_dist else ()))
        return np.diag(s * s)

    def Q(self, dt: float) -> np.ndarray:
        """Process noise of the (augmented) state over one control step."""
        n = 12 + self.n_dist
        Q = np.zeros((n, n))
        Q[:12, :12] = white_accel_covariance(np.array(self.accel_noise_density), dt)
        for i in range(self.n_dist):
            Q[12 + i, 12 + i] = self.disturbance_density[i] ** 2 * dt
        return Q


class QuadrotorEKF:
    """The paper's EKF on eq. 14 (or its rotated-thrust variant) with the generic filter of
    estimation/ekf.py."""

    def __init__(self, spec: EstimatorSpec, indices: np.ndarray, p: np.ndarray, dt: float,
                 x0: np.ndarray, plant_kind: str = "paper") -> None:
        nd = spec.n_dist
        self.n_dist = nd
        rot = rotated_thrust(spec.process_model, plant_kind)
        self.rotated = rot
        C = np.zeros((indices.size, 12 + nd))
        C[:, :12] = selection_matrix(indices)
        self.C = C
        r = spec.measurement_std.state_std()[indices]
        self.filter = ExtendedKalmanFilter(
            f=lambda x, u: ekf_process(x, u, p, dt, nd, rot),
            F=lambda x, u: ekf_process_jacobian(x, u, p, dt, nd, rot),
            h=lambda x: C @ x,
            H=lambda x: C,
            Q=spec.Q(dt), R=np.diag(r * r), x0=np.concatenate([x0, np.zeros(nd)]), P0=spec.P0(),
            gate_probability=spec.gate_probability,
        )

    def init(self) -> EKFState:
        return self.filter.init()

    def predict(self, state: EKFState, u: np.ndarray) -> EKFState:
        return self.filter.predict(state, u)

    def update(self, state: EKFState, y: np.ndarray) -> tuple[EKFState, UpdateInfo]:
        return self.filter.update(state, y)

    @staticmethod
    def estimate(state: EKFState) -> np.ndarray:
        return state.x[:12]

    @staticmethod
    def covariance(state: EKFState) -> np.ndarray | None:
        return state.P[:12, :12]

    def disturbance(self, state: EKFState) -> np.ndarray:
        """The estimated additive disturbance D (zeros when it is not estimated)."""
        return state.x[12:18].copy() if self.n_dist else np.zeros(6)


class EKFConfig(NamedTuple):
    """The EKF component's record: the process model's settings and the filter's matrices."""

    p: np.ndarray
    dt: float          # estimator period: one RK4 step of the process model
    n_dist: int        # 0, or 6 disturbance states appended to eq. 12's
    rotated: bool      # the thrust turns with yaw (rotated_thrust(process_model, plant kind))
    C: np.ndarray      # y = C x (a selection of x)
    R: np.ndarray
    Q: np.ndarray
    gates: np.ndarray  # NIS thresholds by entries present (ekf.gate_thresholds)
    x0: np.ndarray
    P0: np.ndarray


def ekf_config(spec: EstimatorSpec, indices: np.ndarray, p: np.ndarray, dt: float,
               x0: np.ndarray, plant_kind: str = "paper") -> EKFConfig:
    """The record of the quadrotor EKF for the scenario's settings (`plant_kind`: the plant
    flown, which an "auto" process model fits)."""
    nd = spec.n_dist
    C = np.zeros((indices.size, 12 + nd))
    C[:, :12] = selection_matrix(indices)
    r = spec.measurement_std.state_std()[indices]
    return EKFConfig(np.asarray(p, dtype=float), float(dt), nd,
                     rotated_thrust(spec.process_model, plant_kind),
                     C, np.diag(r * r), spec.Q(dt), gate_thresholds(indices.size, spec.gate_probability),
                     np.concatenate([x0, np.zeros(nd)]), spec.P0())


def ekf_init(cfg: EKFConfig) -> tuple[np.ndarray, np.ndarray]:
    return cfg.x0.copy(), cfg.P0.copy()


class EKFWork(NamedTuple):
    """The EKF component's scratch, made once per flight (`ekf_work`)."""

    F: np.ndarray        # (n, n) the process Jacobian
    kv: np.ndarray       # model.jacobian_work's
    km: np.ndarray
    kd: np.ndarray
    cov: np.ndarray      # (2, n, n) covariance_predict_into's
    y_pred: np.ndarray   # (m,)
    update: UpdateWork
    zero6: np.ndarray    # the D of a filter without disturbance states


def ekf_work(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray]
             ) -> tuple[tuple[np.ndarray, np.ndarray], EKFWork]:
    """(a second state to write into, the scratch): what the loop makes once per flight."""
    n, m = cfg.x0.size, cfg.C.shape[0]
    kv, km, kd = jacobian_work(6)
    work = EKFWork(np.eye(n), kv, km, kd, np.empty((2, n, n)), np.empty(m), update_work(n, m),
                   np.zeros(6))
    return (s[0].copy(), s[1].copy()), work


def ekf_predict(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], U: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """eq. 16, 18 (`ekf_predict_into`)."""
    sn, work = ekf_work(cfg, s)
    return ekf_predict_into(cfg, s, U, sn, work)


def ekf_predict_into(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], U: np.ndarray,
                     sn: tuple[np.ndarray, np.ndarray], work: EKFWork
                     ) -> tuple[np.ndarray, np.ndarray]:
    """eq. 16, 18: x- = f(x+, U), P- = F P+ F^T + Q, F the exact Jacobian at the posterior;
    written into sn (returned)."""
    x, P = s
    ekf_process_jacobian_into(x, U, cfg.p, cfg.dt, cfg.n_dist, cfg.rotated, work.F, work.kv,
                              work.km, work.kd, work.zero6, sn[0])
    covariance_predict_into(work.F, P, cfg.Q, sn[1], work.cov)
    return sn


def ekf_correct(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], y: np.ndarray
                ) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, float, bool, int]:
    """eq. 17, 19-21 with missing entries and gating (`ekf_correct_into`)."""
    sn, work = ekf_work(cfg, s)
    nu = np.empty(y.size)
    sn, nis, ok, present = ekf_correct_into(cfg, s, y, sn, nu, work)
    return sn, nu, nis, ok, present


def ekf_correct_into(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], y: np.ndarray,
                     sn: tuple[np.ndarray, np.ndarray], nu: np.ndarray, work: EKFWork
                     ) -> tuple[tuple[np.ndarray, np.ndarray], float, bool, int]:
    """eq. 17, 19-21 with missing entries and gating (ekf.ekf_update_into), written into sn
    (returned; the prior when nothing is fused) and nu."""
    x, P = s
    matmul_into(cfg.C, x, work.y_pred)
    nis, ok, present = ekf_update_into(x, P, y, work.y_pred, cfg.C, cfg.R, cfg.gates, sn[0], sn[1],
                                       nu, work.update)
    return sn, nis, ok, present


def ekf_output(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], X: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x, P = s
    d_hat = x[12:18].copy() if cfg.n_dist > 0 else np.zeros(0)
    return x[0:12].copy(), d_hat, P[0:12, 0:12]


def ekf_output_into(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], X: np.ndarray,
                    X_hat: np.ndarray, d_hat: np.ndarray, P_out: np.ndarray, work: tuple) -> None:
    """`ekf_output` written into X_hat (12), d_hat (6 or 0) and P_out (12 x 12) (work: unused)."""
    x, P = s
    put(X_hat, x[0:12])
    put2(P_out, P[0:12, 0:12])
    put(d_hat, x[12:12 + d_hat.size])


def ekf_copy(cfg: EKFConfig, s: tuple[np.ndarray, np.ndarray], sn: tuple[np.ndarray, np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray]:
    """s copied into sn (returned)."""
    put(sn[0], s[0])
    put2(sn[1], s[1])
    return sn


class EKF:
    """The paper's EKF (eq. 15-22) as a component: the process model is eq. 14 (or its
    rotated-thrust variant) discretised by one RK4 step of the control period, with the exact
    Jacobian of that discrete map (eq. 18 corrected); y = C x; eq. 20's update in square-root
    form (S's Cholesky factor, no gain formed), missing entries and optional chi-square gating
    (estimation/ekf.py).
    State: (x, P), x of 12 (+ 6 disturbance) entries."""

    Config = EstimatorSpec
    init = staticmethod(ekf_init)
    predict = staticmethod(ekf_predict)
    update = staticmethod(ekf_correct)
    output = staticmethod(ekf_output)
    work = staticmethod(ekf_work)
    predict_into = staticmethod(ekf_predict_into)
    update_into = staticmethod(ekf_correct_into)
    output_into = staticmethod(ekf_output_into)
    copy_into = staticmethod(ekf_copy)

    @staticmethod
    def record(spec: EstimatorSpec, ctx: BuildContext) -> EKFConfig:
        return ekf_config(spec, ctx.sensor_idx, ctx.p, ctx.estimator_dt, ctx.x0_hat, ctx.plant_kind)


class InitialEstimate(NamedTuple):
    """The record of estimators that need only their first estimate (and the sensor layout)."""

    x0: np.ndarray
    indices: np.ndarray
    sensor_dt: float


def initial_estimate(spec: EstimatorBase, ctx: BuildContext) -> InitialEstimate:
    return InitialEstimate(np.asarray(ctx.x0_hat, dtype=float).copy(), ctx.sensor_idx, ctx.sensor_dt)


def no_innovation(m: int) -> tuple[np.ndarray, float, bool, int]:
    """What `update` reports for an estimator that forms no innovation."""
    return np.full(m, math.nan), math.nan, True, 0


def no_innovation_into(nu: np.ndarray) -> tuple[float, bool, int]:
    """`no_innovation` writing the innovation (NaNs) into nu: (nis, accepted, present)."""
    for j in range(nu.size):
        nu[j] = math.nan
    return math.nan, True, 0


def oracle_init(cfg: InitialEstimate) -> np.ndarray:
    return cfg.x0.copy()


def hold_predict(cfg: InitialEstimate, s: Any, U: np.ndarray) -> Any:
    return s  # nothing to propagate: the estimate holds between samples


def oracle_update(cfg: InitialEstimate, s: np.ndarray, y: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float, bool, int]:
    nu, nis, ok, present = no_innovation(y.size)
    return s, nu, nis, ok, present


def oracle_output(cfg: InitialEstimate, s: np.ndarray, X: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return X.copy(), np.zeros(0), np.zeros((0, 0))


def oracle_work(cfg: InitialEstimate, s: np.ndarray) -> tuple[np.ndarray, tuple]:
    return s.copy(), ()


def oracle_copy(cfg: InitialEstimate, s: np.ndarray, sn: np.ndarray) -> np.ndarray:
    put(sn, s)
    return sn


def oracle_predict_into(cfg: InitialEstimate, s: np.ndarray, U: np.ndarray, sn: np.ndarray,
                        work: tuple) -> np.ndarray:
    return oracle_copy(cfg, s, sn)


def oracle_update_into(cfg: InitialEstimate, s: np.ndarray, y: np.ndarray, sn: np.ndarray,
                       nu: np.ndarray, work: tuple) -> tuple[np.ndarray, float, bool, int]:
    nis, ok, present = no_innovation_into(nu)
    return oracle_copy(cfg, s, sn), nis, ok, present


def oracle_output_into(cfg: InitialEstimate, s: np.ndarray, X: np.ndarray, X_hat: np.ndarray,
                       d_hat: np.ndarray, P: np.ndarray, work: tuple) -> None:
    put(X_hat, X)


class TrueState:
    """The oracle: the controller sees the true state (the loop hands it to `output`)."""

    Config = EstimatorSpec
    record = staticmethod(initial_estimate)
    init = staticmethod(oracle_init)
    predict = staticmethod(hold_predict)
    update = staticmethod(oracle_update)
    output = staticmethod(oracle_output)
    work = staticmethod(oracle_work)
    predict_into = staticmethod(oracle_predict_into)
    update_into = staticmethod(oracle_update_into)
    output_into = staticmethod(oracle_output_into)
    copy_into = staticmethod(oracle_copy)


def fd_init(cfg: InitialEstimate) -> tuple[np.ndarray, np.ndarray]:
    return cfg.x0.copy(), np.full(cfg.indices.size, math.nan)


def fd_update(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray], y: np.ndarray
              ) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, float, bool, int]:
    sn, _ = fd_work(cfg, s)
    nu = np.empty(y.size)
    sn, nis, ok, present = fd_update_into(cfg, s, y, sn, nu, ())
    return sn, nu, nis, ok, present


def fd_output(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray], X: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return s[0].copy(), np.zeros(0), np.zeros((0, 0))


def fd_work(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray]
            ) -> tuple[tuple[np.ndarray, np.ndarray], tuple]:
    return (s[0].copy(), s[1].copy()), ()


def fd_copy(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray],
            sn: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    put(sn[0], s[0])
    put(sn[1], s[1])
    return sn


def fd_predict_into(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray], U: np.ndarray,
                    sn: tuple[np.ndarray, np.ndarray], work: tuple
                    ) -> tuple[np.ndarray, np.ndarray]:
    return fd_copy(cfg, s, sn)


def fd_update_into(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray], y: np.ndarray,
                   sn: tuple[np.ndarray, np.ndarray], nu: np.ndarray, work: tuple
                   ) -> tuple[tuple[np.ndarray, np.ndarray], float, bool, int]:
    finite_difference_update_into(s[0], s[1], y, cfg.indices, cfg.sensor_dt,
                                  cfg.indices.size == 12, sn[0], sn[1])
    nis, ok, present = no_innovation_into(nu)
    return sn, nis, ok, present


def fd_output_into(cfg: InitialEstimate, s: tuple[np.ndarray, np.ndarray], X: np.ndarray,
                   X_hat: np.ndarray, d_hat: np.ndarray, P: np.ndarray, work: tuple) -> None:
    put(X_hat, s[0])


class FiniteDifference:
    """The naive alternative: measured values as they come, rates by differencing consecutive
    measurements over the sensor period (`finite_difference_update`). Needs every value it
    differences to be measured. State: (X_hat, the last measurement)."""

    Config = EstimatorSpec
    record = staticmethod(initial_estimate)
    init = staticmethod(fd_init)
    predict = staticmethod(hold_predict)
    update = staticmethod(fd_update)
    output = staticmethod(fd_output)
    work = staticmethod(fd_work)
    predict_into = staticmethod(fd_predict_into)
    update_into = staticmethod(fd_update_into)
    output_into = staticmethod(fd_output_into)
    copy_into = staticmethod(fd_copy)


def ekf_process(x: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float, n_dist: int,
                rotated: bool = False) -> np.ndarray:
    """The EKF's process model: one RK4 step of eq. 14 (with `rotated`, the thrust along the
    rigid body's R e3: model.thrust_axis); with n_dist = 6 the state carries the additive
    disturbance D (x[12:18]) as a random walk that enters eq. 14 (`ekf_process_into`)."""
    out = np.empty(x.size)
    ekf_process_into(x, U, p, dt, n_dist, rotated, out, np.empty((4, 12)), np.zeros(6))
    return out


def ekf_process_into(x: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float, n_dist: int,
                     rotated: bool, out: np.ndarray, kv: np.ndarray, zero6: np.ndarray) -> None:
    """`ekf_process` written into out (not x); kv (4, 12) scratch, zero6 six zeros (the D of a
    filter without disturbance states)."""
    D = x[12:18] if n_dist > 0 else zero6
    for i in range(12, x.size):
        out[i] = x[i]
    rk4_step_into(x[0:12], U, p, D, dt, rotated, out[0:12], kv)


def ekf_process_jacobian(x: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float,
                         n_dist: int, rotated: bool = False) -> np.ndarray:
    """Exact Jacobian of `ekf_process` (the discrete map, at the posterior)."""
    F = np.eye(12 + n_dist)
    kv, km, kd = jacobian_work(6)
    ekf_process_jacobian_into(x, U, p, dt, n_dist, rotated, F, kv, km, kd, np.zeros(6))
    return F


def ekf_process_jacobian_into(x: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float,
                              n_dist: int, rotated: bool, F: np.ndarray, kv: np.ndarray,
                              km: np.ndarray, kd: np.ndarray, zero6: np.ndarray,
                              x_out: np.ndarray | None = None) -> None:
    """`ekf_process_jacobian` written into F (n x n), which must hold the identity outside its
    first 12 rows (the random walk's; as `ekf_work` makes it); kv, km, kd: model.jacobian_work(6);
    zero6: six zeros (the D of a filter without disturbance states). With x_out (n; not x),
    `ekf_process` is written there too, from the Jacobian's own RK4 stages."""
    D = x[12:18] if n_dist > 0 else zero6
    if x_out is not None:
        for i in range(12, x.size):
            x_out[i] = x[i]
        rk4_step_jacobian_into(x[0:12], U, p, D, dt, rotated, F[0:12, 0:12], kv, km, x_out[0:12])
    else:
        rk4_step_jacobian_into(x[0:12], U, p, D, dt, rotated, F[0:12, 0:12], kv, km)
    if n_dist > 0:
        rk4_step_jacobian_D_into(x[0:12], U, p, D, dt, rotated, F[0:12, 12:18], kv, kd)


def finite_difference_update(X: np.ndarray, last: np.ndarray, y: np.ndarray, indices: np.ndarray,
                             sensor_dt: float, full: bool) -> tuple[np.ndarray, np.ndarray]:
    """Measured entries replace the estimate; with a pose or position fix the rate of each
    measured value is (y - y_last) / sensor_dt. Missing (NaN) entries keep the old estimate,
    and the next sample after a gap gives no rate (`finite_difference_update_into`)."""
    Xn, lastn = np.empty(X.size), np.empty(last.size)
    finite_difference_update_into(X, last, y, indices, sensor_dt, full, Xn, lastn)
    return Xn, lastn


def finite_difference_update_into(X: np.ndarray, last: np.ndarray, y: np.ndarray,
                                  indices: np.ndarray, sensor_dt: float, full: bool,
                                  Xn: np.ndarray, lastn: np.ndarray) -> None:
    """`finite_difference_update` written into Xn and lastn (not X, last)."""
    put(Xn, X)
    put(lastn, last)
    for j in range(y.size):
        if math.isnan(y[j]):
            lastn[j] = math.nan  # no rate across a gap
            continue
        i = indices[j]
        Xn[i] = y[j]
        if not full:  # no rate from a gap: a select, not a branch (traceable, engine/trace.py)
            Xn[i + 1] = select(math.isnan(last[j]), Xn[i + 1], (y[j] - last[j]) / sensor_dt)
        lastn[j] = y[j]


def nees(X: np.ndarray, X_hat: np.ndarray, P: np.ndarray) -> float:
    """Normalised estimation error squared e^T P^-1 e (chi-square with 12 dof if consistent)."""
    return nees_into(X, X_hat, P, np.empty(P.shape), np.empty((2, X.size)))


def nees_into(X: np.ndarray, X_hat: np.ndarray, P: np.ndarray, L: np.ndarray,
              work: np.ndarray) -> float:
    """`nees` with scratch L (P's shape, its Cholesky factor) and work (2, 12): |L^-1 e|^2."""
    e, w = work[0], work[1]
    for i in range(X.size):
        e[i] = X[i] - X_hat[i]
    cholesky_into(P, L)
    solve_lower_into(L, e, w)
    return sum_squares(w)
