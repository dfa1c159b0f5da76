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
    """Tracking, tilt, chattering and saturation metrics (`_flight_metrics`): a flight whose
    numbers grew past float64 has inf or NaN metrics, said without numpy's warnings."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _flight_metrics(arrays, settle_time, control_dt)


def _flight_metrics(arrays: dict[str, np.ndarray], settle_time: float,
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
        **divergence(t, arrays["S"], arrays["nees"], settle_time),
    }


def chi2_ppf(p: Any, dof: Any) -> Any:
    """The chi-square quantile, 2 P^-1(dof / 2, p) (scipy.special: scipy.stats takes a second
    to import)."""
    from scipy.special import gammaincinv

    return 2.0 * gammaincinv(np.asarray(dof, float) / 2.0, p)


DIVERGENCE_WINDOW_S = 1.0
DIVERGENCE_FACTOR = 3.0


def _onset(above: np.ndarray) -> int | None:
    """The first window from which every later window is flagged, or None."""
    if above.size == 0 or not above[-1]:
        return None
    clear = np.flatnonzero(~above)
    return int(clear[-1] + 1) if clear.size else 0


def divergence(t: np.ndarray, S: np.ndarray, nees: np.ndarray, settle_time: float) -> dict[str, Any]:
    """When a flight started to diverge, even if it stayed inside the envelope.

    The flight after settle_time is cut into windows of DIVERGENCE_WINDOW_S. Two indicators are
    kept per window:
    - the sliding-surface envelope: the largest, over the six channels, of the window's RMS of
      S_i divided by that channel's median window RMS over the first three windows;
    - the NEES: the window's mean NEES divided by the upper end of its 99.9% interval,
      chi2(N n) / N for N samples of an n = 12 state.
    A flight diverges from the first window after which an indicator stays above
    DIVERGENCE_FACTOR to the end: a disturbance that passes does not count, growth that never
    recovers does. diverging_from_s is that window's start [s] (None if neither indicator
    does); divergence_indicator names the earlier one.
    """
    keep = np.flatnonzero(t >= settle_time - 1e-12)
    none: dict[str, Any] = {"diverging_from_s": None, "divergence_indicator": None}
    if keep.size < 2:
        return none
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    w = max(1, int(round(DIVERGENCE_WINDOW_S / dt)))
    nw = keep.size // w
    if nw < 4:  # too short to tell growth from a baseline
        return none
    idx = keep[:nw * w].reshape(nw, w)
    starts = t[idx[:, 0]]
    onsets: dict[str, int] = {}
    rms = np.sqrt(np.mean(S[idx] ** 2, axis=1))  # windows x channels
    base = np.median(rms[:3], axis=0)
    ok = base > 0
    if ok.any() and np.all(np.isfinite(rms[:, ok])):
        k = _onset(np.max(rms[:, ok] / base[ok], axis=1) > DIVERGENCE_FACTOR)
        if k is not None:
            onsets["sliding surfaces"] = k
    e = nees[idx]
    finite = np.isfinite(e)
    count = finite.sum(axis=1)
    if np.all(count > 0):
        mean = np.where(finite, e, 0.0).sum(axis=1) / count
        upper = chi2_ppf(0.999, count * 12) / count
        k = _onset(mean / upper > DIVERGENCE_FACTOR)
        if k is not None:
            onsets["NEES"] = k
    if not onsets:
        return none
    name = min(onsets, key=lambda n: onsets[n])
    return {"diverging_from_s": float(starts[onsets[name]]), "divergence_indicator": name}


def _mean_or_none(a: np.ndarray) -> float | None:
    """Mean of the finite entries; None (JSON null) when there are none, e.g. no covariance."""
    a = a[np.isfinite(a)]
    return _mean(a) if a.size else None
