"""Scalar figures of merit computed from a flight's arrays (never inside the loop)."""

from __future__ import annotations

import functools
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
    rms = np.sqrt(np.mean(S[idx] ** 2, axis=1))  # windows x channels
    e = nees[idx]
    finite = np.isfinite(e)
    return _divergence_onset(starts, rms, np.where(finite, e, 0.0).sum(axis=1), finite.sum(axis=1))


def _divergence_onset(starts: np.ndarray, rms: np.ndarray, nees_sum: np.ndarray,
                      nees_count: np.ndarray) -> dict[str, Any]:
    """`divergence` from its windows: their start times [s], the RMS of each S_i (windows x 6),
    and the sum and count of the finite NEES values in each."""
    none: dict[str, Any] = {"diverging_from_s": None, "divergence_indicator": None}
    onsets: dict[str, int] = {}
    base = np.median(rms[:3], axis=0)
    ok = base > 0
    if ok.any() and np.all(np.isfinite(rms[:, ok])):
        k = _onset(np.max(rms[:, ok] / base[ok], axis=1) > DIVERGENCE_FACTOR)
        if k is not None:
            onsets["sliding surfaces"] = k
    if np.all(nees_count > 0):
        mean = nees_sum / nees_count
        upper = chi2_ppf(0.999, nees_count * 12) / nees_count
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


# -- the same metrics from sums accumulated in a batch kernel (engine/generate.py, lanes) ---------
#
# A batch kernel keeps no series: per flight it adds row n into these sums, where the flight
# has not failed (every row of the flight, or those at t >= settle_time, as flight_metrics
# keeps them), and metrics_from_sums gives flight_metrics' numbers from them (to rounding: the
# sums are in row order, not correctly rounded).
SUMS = ("e2", "ex2", "ey2", "ez2", "e2max", "yaw2", "tq2", "ep2", "ev2", "ea2", "er2",
        "nees", "nees_n", "nis", "nis_n", "tv", "u_prev", "sat", "lim", "rejected", "cmin",
        "wmax", "finite")
# per divergence window (DIVERGENCE_WINDOW_S) after settle_time: sum S_i^2 (6), then the sum
# and count of the finite NEES values
WINDOW_SUMS = 8
ROW_VALUES = ("nees", "nis", "rejected")  # a row's values the estimator blocks leave for the sums


def sums_start(windows: int) -> np.ndarray:
    """The sums of one flight before its first row."""
    s = np.zeros(len(SUMS) + windows * WINDOW_SUMS)
    for name, v in (("e2max", -math.inf), ("cmin", math.inf), ("wmax", -math.inf), ("finite", 1.0)):
        s[SUMS.index(name)] = v
    return s


@functools.lru_cache(maxsize=256)
def settle_row(n_steps: int, dt: float, settle_time: float) -> int:
    """The first row flight_metrics keeps (t = n dt >= settle_time, as sim.new_records).
    Cached: a batch asks it for every flight, and it counts over the flight's rows."""
    return int(np.count_nonzero(np.arange(n_steps) * dt < settle_time - 1e-12))


def window_rows(dt: float) -> int:
    """The rows of one divergence window."""
    return max(1, int(round(DIVERGENCE_WINDOW_S / dt)))


def metrics_from_sums(sums: np.ndarray, rows: int, n_steps: int, dt: float, settle_time: float,
                      control_dt: float) -> dict[str, Any]:
    """flight_metrics' figures for a flight whose first `rows` rows (>= 1) were added into
    `sums` (SUMS, then the divergence windows)."""
    v = dict(zip(SUMS, sums[:len(SUMS)].tolist(), strict=True))
    n0 = settle_row(n_steps, dt, settle_time)
    k = max(rows - n0, 0)

    def rms(name: str) -> float:
        return math.sqrt(v[name] / k) if k else math.nan

    span = max((rows - 1) * dt, control_dt) if rows > 1 else control_dt
    out = {
        "position_rmse_m": rms("e2"),
        "position_max_error_m": math.sqrt(v["e2max"]) if k else math.nan,
        "position_rmse_xyz_m": [rms("ex2"), rms("ey2"), rms("ez2")],
        "yaw_rmse_rad": rms("yaw2"),
        # clipped as np.clip clips (NaN stays NaN), without numpy's array path for one number
        "max_tilt_rad": float(np.arccos(min(max(v["cmin"], -1.0), 1.0))),
        "thrust_total_variation_N_per_s": v["tv"] / span,
        "torque_rms_radps2": rms("tq2"),
        "rotor_saturation_fraction": v["sat"] / rows,
        "limit_active_fraction": v["lim"] / rows,
        "max_rotor_speed_radps": v["wmax"],
        "velocity_estimate_rmse_mps": rms("ev2"),
        "angle_estimate_rmse_rad": rms("ea2"),
        "rate_estimate_rmse_radps": rms("er2"),
        "position_estimate_rmse_m": rms("ep2"),
        "nees_mean": v["nees"] / v["nees_n"] if v["nees_n"] else None,
        "nis_mean": v["nis"] / v["nis_n"] if v["nis_n"] else None,
        "measurements_rejected": int(v["rejected"]),
        "finite": bool(v["finite"]),
        "settle_time_s": settle_time,
    }
    w = window_rows(dt)
    nw = k // w
    if k < 2 or nw < 4:
        out.update({"diverging_from_s": None, "divergence_indicator": None})
        return out
    win = sums[len(SUMS):len(SUMS) + nw * WINDOW_SUMS].reshape(nw, WINDOW_SUMS)
    starts = (n0 + np.arange(nw) * w) * dt
    with np.errstate(over="ignore", invalid="ignore"):
        out.update(_divergence_onset(starts, np.sqrt(win[:, :6] / w), win[:, 6], win[:, 7]))
    return out
