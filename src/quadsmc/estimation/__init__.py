"""Estimation: a generic discrete EKF and the quadrotor's estimators built on it."""

from quadsmc.estimation.ekf import (
    EKFState,
    ExtendedKalmanFilter,
    UpdateInfo,
    covariance_predict,
    gate_thresholds,
    kalman_update,
)
from quadsmc.estimation.quadrotor import (
    EKF,
    EstimatorBase,
    EstimatorSpec,
    FiniteDifference,
    QuadrotorEKF,
    TrueState,
    nees,
)

__all__ = [
    "EKFState",
    "EKF",
    "EstimatorBase",
    "EstimatorSpec",
    "ExtendedKalmanFilter",
    "FiniteDifference",
    "QuadrotorEKF",
    "TrueState",
    "UpdateInfo",
    "covariance_predict",
    "gate_thresholds",
    "kalman_update",
    "nees",
]
