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
from quadsmc.model import rk4_step, rk4_step_jacobian, white_accel_covariance
from quadsmc.sensors import NoiseStd, selection_matrix

Vec6 = tuple[float, float, float, float, float, float]
Vec12 = tuple[float, float, float, float, float, float, float, float, float, float, float, float]
_ZERO6 = np.zeros(6)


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
        None, gt=0.0, lt=1.0, description="chi-square gate on the NIS (None: no gating)")

    @model_validator(mode="after")
    def _check(self) -> EstimatorSpec:
        if any(v <= 0.0 for v in self.p0_std):
            raise ValueError("p0_std: must be > 0 (P0 positive-definite)")
        if any(v < 0.0 for v in self.accel_noise_density):
            raise ValueError("accel_noise_density: must be >= 0")
        if self.kind == "ekf" and self.measurement_std.state_std().min() <= 0.0:
            raise ValueError("measurement_std: must be > 0 for the EKF (R positive-definite)")
        return self

    def P0(self) -> np.ndarray:
        s = np.array(self.p0_std)
        return np.diag(s * s)


class QuadrotorEKF:
    """The paper's EKF on eq. 14 with the generic filter of estimation/ekf.py."""

    oracle = False

    def __init__(self, spec: EstimatorSpec, indices: np.ndarray, p: np.ndarray, dt: float,
                 x0: np.ndarray) -> None:
        C = selection_matrix(indices)
        self.C = C
        r = spec.measurement_std.state_std()[indices]
        Q = white_accel_covariance(np.array(spec.accel_noise_density), dt)
        self.filter = ExtendedKalmanFilter(
            f=lambda x, u: rk4_step(x, u, p, _ZERO6, dt),
            F=lambda x, u: rk4_step_jacobian(x, u, p, _ZERO6, dt),
            h=lambda x: C @ x,
            H=lambda x: C,
            Q=Q, R=np.diag(r * r), x0=x0, P0=spec.P0(),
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
        return state.x

    @staticmethod
    def covariance(state: EKFState) -> np.ndarray | None:
        return state.P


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
