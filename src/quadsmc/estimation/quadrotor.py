"""State estimators for the quadrotor loop: the paper's EKF, the oracle, and naive differencing.

Each estimator threads an explicit state: `init() -> state`, `predict(state, u) -> state`
(between control steps), `update(state, y) -> (state, info)` when a measurement arrives
(entries may be NaN: missing), `estimate(state) -> X_hat` and `covariance(state) -> P | None`.

EKF (the paper, eq. 15-21): the process model is eq. 14 discretised by one classical RK4 step
of the control period (the same integrator as the plant), with its exact Jacobian
(`model.rk4_step_jacobian`); the measurement model is y = C X for the configured layout.
Q is the discrete white-acceleration covariance (`model.white_accel_covariance`).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from quadsmc.estimation.ekf import EKFState, ExtendedKalmanFilter, UpdateInfo
from quadsmc.linalg import cholesky, solve_lower
from quadsmc.model import rk4_step, rk4_step_jacobian, rk4_step_jacobian_D, white_accel_covariance
from quadsmc.sensors import NoiseStd, selection_matrix

Vec6 = tuple[float, float, float, float, float, float]
Vec12 = tuple[float, float, float, float, float, float, float, float, float, float, float, float]


class EstimatorSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    kind: Literal["ekf", "true_state", "finite_difference"] = Field(
        "ekf", description="ekf (the paper), true_state (oracle) or finite_difference (naive)")
    measurement_std: NoiseStd = Field(default_factory=NoiseStd,
                                      description="the noise std the filter assumes (its R)")
    accel_noise_density: Vec6 = Field(
        (0.1, 0.1, 0.1, 0.1, 0.1, 0.1),
        description="Q: white-acceleration density per axis x, y, z, psi, theta, phi "
        "[m/s^2/sqrt(Hz), rad/s^2/sqrt(Hz)]")
    initial_offset: Vec12 = Field((0.0,) * 12, description="x0 - X(0), eq. 12 order [SI]")
    p0_std: Vec12 = Field((0.05, 0.1, 0.05, 0.1, 0.05, 0.1, 0.02, 0.05, 0.02, 0.05, 0.02, 0.05),
                          description="sqrt of P0's diagonal, eq. 12 order [SI]")
    sample_initial_error: bool = Field(
        False, description="draw x0 - X(0) from N(initial_offset, P0) with the scenario seed")
    gate_probability: float | None = Field(
        None, gt=0.0, le=1.0,
        description="chi-square gate on the NIS: reject a sample beyond this quantile (1 or unset: none)")
    process_model: Literal["paper", "rotated_thrust"] = Field(
        "paper", description="paper: eq. 14, whose thrust direction ignores yaw; rotated_thrust: "
        "the thrust along the rigid body's R(psi, theta, phi) e3, so yaw turns it (not in the paper)")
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
        if any(v <= 0.0 for v in self.p0_std):
            raise ValueError("p0_std: must be > 0 (P0 positive-definite)")
        if any(v < 0.0 for v in self.accel_noise_density):
            raise ValueError("accel_noise_density: must be >= 0")
        if self.kind == "ekf" and self.measurement_std.state_std().min() <= 0.0:
            raise ValueError("measurement_std: must be > 0 for the EKF (R positive-definite)")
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

    oracle = False

    def __init__(self, spec: EstimatorSpec, indices: np.ndarray, p: np.ndarray, dt: float,
                 x0: np.ndarray) -> None:
        nd = spec.n_dist
        self.n_dist = nd
        rot = spec.process_model == "rotated_thrust"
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


class TrueState:
    """The oracle: the controller sees the true state (the loop hands it over)."""

    oracle = True

    def __init__(self, x0: np.ndarray) -> None:
        self.x0 = np.asarray(x0, dtype=float).copy()

    def init(self) -> np.ndarray:
        return self.x0.copy()

    def predict(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        return state

    def update(self, state: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, None]:
        return state, None

    @staticmethod
    def estimate(state: np.ndarray) -> np.ndarray:
        return state

    @staticmethod
    def covariance(state: Any) -> None:
        return None


class FiniteDifference:
    """The naive alternative: measured values as they come, rates by differencing consecutive
    measurements over the sensor period. Needs every value it differences to be measured."""

    oracle = False

    def __init__(self, indices: np.ndarray, sensor_dt: float, x0: np.ndarray) -> None:
        self.indices = np.asarray(indices)
        self.sensor_dt = float(sensor_dt)
        self.x0 = np.asarray(x0, dtype=float).copy()
        self.full = self.indices.size == 12

    def init(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x0.copy(), np.full(self.indices.size, np.nan)

    def predict(self, state: tuple, u: np.ndarray) -> tuple:
        return state  # holds between samples

    def update(self, state: tuple, y: np.ndarray) -> tuple[tuple, None]:
        return finite_difference_update(state[0], state[1], y, self.indices, self.sensor_dt,
                                        self.full), None

    @staticmethod
    def estimate(state: tuple) -> np.ndarray:
        return state[0]

    @staticmethod
    def covariance(state: Any) -> None:
        return None


def ekf_process(x: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float, n_dist: int,
                rotated: bool = False) -> np.ndarray:
    """The EKF's process model: one RK4 step of eq. 14 (with `rotated`, the thrust along the
    rigid body's R e3: model.thrust_axis); with n_dist = 6 the state carries the additive
    disturbance D (x[12:18]) as a random walk that enters eq. 14."""
    out = x.copy()
    D = np.zeros(6)
    if n_dist > 0:
        D[:] = x[12:18]
    out[0:12] = rk4_step(x[0:12], U, p, D, dt, rotated)
    return out


def ekf_process_jacobian(x: np.ndarray, U: np.ndarray, p: np.ndarray, dt: float,
                         n_dist: int, rotated: bool = False) -> np.ndarray:
    """Exact Jacobian of `ekf_process` (the discrete map, at the posterior)."""
    n = 12 + n_dist
    D = np.zeros(6)
    if n_dist > 0:
        D[:] = x[12:18]
    F = np.eye(n)
    F[0:12, 0:12] = rk4_step_jacobian(x[0:12], U, p, D, dt, rotated)
    if n_dist > 0:
        F[0:12, 12:18] = rk4_step_jacobian_D(x[0:12], U, p, D, dt, rotated)
    return F


def finite_difference_update(X: np.ndarray, last: np.ndarray, y: np.ndarray, indices: np.ndarray,
                             sensor_dt: float, full: bool) -> tuple[np.ndarray, np.ndarray]:
    """Measured entries replace the estimate; with a pose or position fix the rate of each
    measured value is (y - y_last) / sensor_dt. Missing (NaN) entries keep the old estimate,
    and the next sample after a gap gives no rate."""
    Xn = X.copy()
    lastn = last.copy()
    for j in range(y.size):
        if math.isnan(y[j]):
            lastn[j] = math.nan  # no rate across a gap
            continue
        i = indices[j]
        Xn[i] = y[j]
        if not full and not math.isnan(last[j]):
            Xn[i + 1] = (y[j] - last[j]) / sensor_dt
        lastn[j] = y[j]
    return Xn, lastn


def nees(X: np.ndarray, X_hat: np.ndarray, P: np.ndarray) -> float:
    """Normalised estimation error squared e^T P^-1 e (chi-square with 12 dof if consistent)."""
    w = solve_lower(cholesky(P), X - X_hat)
    return float(np.sum(w * w))
