"""Scalar figures of merit computed from a flight's arrays (never inside the loop)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

POS = [0, 2, 4]


# Sums use math.fsum (correctly rounded): numpy's reductions can round differently depending
# on where an array happens to sit in memory, and the same seed must give the same numbers.


def _mean(a: np.ndarray) -> float:
    return math.fsum(a.ravel().tolist()) / a.size if a.size else float("nan")


def _rms(a: np.ndarray) -> float:
    return math.sqrt(_mean(a * a)) if a.size else float("nan")


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def flight_metrics(arrays: dict[str, np.ndarray], settle_time: float,
                   control_dt: float) -> dict[str, Any]:
    """Tracking, tilt, chattering and saturation metrics.

    position_rmse_m: RMS of the 3-D position error |p - p_ref| over t >= settle_time.
    thrust_total_variation_N_per_s: sum |u_cmd[k+1] - u_cmd[k]| over control updates, per
    second of flight (a chattering measure: sign() switching makes it large).
    rotor_saturation_fraction: fraction of control updates at which a rotor was clipped.
    torque_rms_radps2: RMS of the commanded angular accelerations |(tau_psi, tau_theta, tau_phi)|
    over t >= settle_time (the attitude loop's control effort).
    """
    t = arrays["t"]
    X, R = arrays["X"], arrays["reference"]
    keep = t >= settle_time - 1e-12
    perr = X[keep][:, POS] - R[keep][:, POS]
    yerr = wrap_angle(X[keep, 6] - R[keep, 6])
    tilt = np.arccos(np.clip(np.cos(X[:, 8]) * np.cos(X[:, 10]), -1.0, 1.0))
    u = arrays["U_cmd"][:, 0]
    span = max(float(t[-1] - t[0]), control_dt) if t.size > 1 else control_dt
    finite = bool(np.all(np.isfinite(X)))
    E = arrays["X_hat"][keep] - X[keep]
    nees_k = arrays["nees"][keep]
    nis_k = arrays["nis"][keep]
    return {
        "position_rmse_m": _rms(np.linalg.norm(perr, axis=1)),
        "position_max_error_m": float(np.max(np.linalg.norm(perr, axis=1))) if perr.size else math.nan,
        "position_rmse_xyz_m": [_rms(perr[:, i]) for i in range(3)],
        "yaw_rmse_rad": _rms(yerr),
        "max_tilt_rad": float(np.max(tilt)),
        "thrust_total_variation_N_per_s": math.fsum(np.abs(np.diff(u)).tolist()) / span,
        "torque_rms_radps2": _rms(np.linalg.norm(arrays["U_cmd"][keep, 1:4], axis=1)),
        "rotor_saturation_fraction": float(np.count_nonzero(arrays["saturated"])) / t.size,
        "limit_active_fraction": float(np.count_nonzero(arrays["limited"])) / t.size,
        "max_rotor_speed_radps": float(np.max(arrays["rotor_speeds"])),
        "velocity_estimate_rmse_mps": _rms(np.linalg.norm(E[:, 1:6:2], axis=1)),
        "angle_estimate_rmse_rad": _rms(np.linalg.norm(E[:, 6:12:2], axis=1)),
        "rate_estimate_rmse_radps": _rms(np.linalg.norm(E[:, 7:12:2], axis=1)),
        "position_estimate_rmse_m": _rms(np.linalg.norm(E[:, 0:6:2], axis=1)),
        "nees_mean": _mean_or_none(nees_k),
        "nis_mean": _mean_or_none(nis_k),
        "measurements_rejected": int(np.sum(arrays["rejected"])),
        "finite": finite,
        "settle_time_s": settle_time,
    }


def _mean_or_none(a: np.ndarray) -> float | None:
    """Mean of the finite entries; None (JSON null) when there are none, e.g. no covariance."""
    a = a[np.isfinite(a)]
    return _mean(a) if a.size else None
