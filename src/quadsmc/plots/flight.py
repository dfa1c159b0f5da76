"""One flight's figures: the paper's Figs. 3-6 made readable, the sliding surfaces, the
estimator's consistency and its disturbance estimate.

What each figure must let a reader see: the tracking error at its own scale (cm, not lost under
metre-scale curves), the disturbance windows, the gap between commanded and applied inputs, the
boundary layer around S, and whether the EKF's innovations are chi-square distributed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.metrics import chi2_ppf as _chi2_ppf
from quadsmc.plots import style as st
from quadsmc.plots.style import plt


def _chi2_pdf(x: np.ndarray, dof: float) -> np.ndarray:
    from scipy.special import gammaln

    k = dof / 2.0
    with np.errstate(divide="ignore"):
        return np.exp((k - 1.0) * np.log(x) - x / 2.0 - k * np.log(2.0) - gammaln(k))


def _settle(result: Any) -> float:
    return float(result.scenario.metrics.settle_time)


def _rmse_after(t: np.ndarray, e: np.ndarray, settle: float) -> float:
    keep = (t >= settle) & np.isfinite(e)
    return float(np.sqrt(np.mean(e[keep] ** 2))) if keep.any() else float("nan")


def _has_estimate(result: Any, c: int) -> bool:
    Xh = result.arrays.get("X_hat")
    return Xh is not None and not np.array_equal(Xh[:, c], result.X[:, c], equal_nan=True)


def _tracking(result: Any, folder: Path, formats: tuple[str, ...], axes_cols: tuple[int, int, int],
              title: str, stem: str) -> list[Path]:
    """Three columns (one per coordinate): the coordinate with its reference and estimate, the
    tracking error at small scale with its RMSE after settling, and the rate."""
    t, X, R = result.t, result.X, result.reference
    Xh = result.arrays.get("X_hat")
    settle = _settle(result)
    windows = st.disturbance_windows(result.scenario)
    fig, axes = plt.subplots(3, 3, figsize=(11, 7.2), sharex=True,
                             gridspec_kw={"height_ratios": [1.2, 1.0, 1.0]})
    for j, c in enumerate(axes_cols):
        sym, unit = st.STATE_SYMBOLS[c], st.STATE_UNITS[c]
        scale, eunit = st.ERROR_UNITS[c]
        top, mid, bot = axes[:, j]
        st.plot_thin(top, t, R[:, c], label="reference", **st.REFERENCE)
        st.plot_thin(top, t, X[:, c], label="actual", **st.ACTUAL)
        if _has_estimate(result, c):
            st.plot_thin(top, t, Xh[:, c], label="EKF estimate", **st.ESTIMATE)
        top.set_ylabel(st.label(sym, unit))
        e = (X[:, c] - R[:, c]) * scale
        st.plot_thin(mid, t, e, color=st.ACTUAL["color"], lw=0.8)
        mid.axhline(0.0, color="k", lw=0.5)
        st.clip_transient(mid, t, e, settle)
        mid.set_ylabel(st.label(f"{sym} - {sym}_d", eunit))
        mid.set_title(f"tracking error, RMSE {_rmse_after(t, e, settle):.3g} {eunit} "
                      f"($t \\geq {settle:g}$ s)", fontsize=8.5)
        v = c + 1
        st.plot_thin(bot, t, R[:, v], **st.REFERENCE)
        st.plot_thin(bot, t, X[:, v], **st.ACTUAL)
        if _has_estimate(result, v):
            st.plot_thin(bot, t, Xh[:, v], **st.ESTIMATE)
        bot.set_ylabel(st.label(st.STATE_SYMBOLS[v], st.STATE_UNITS[v]))
        bot.set_xlabel("$t$ [s]")
        for k, ax in enumerate((top, mid, bot)):
            st.shade(ax, windows, float(t[-1]), text=(k == 0))
    axes[0, 0].legend(loc="best")
    fig.suptitle(title)
    st.tidy(fig, wspace=0.28)
    return st.save(fig, folder, stem, formats)


def _inputs(result: Any, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """Commanded and applied inputs, each with the difference (applied - commanded) beside it,
    and the rotor speeds in their own colours with their spread about the mean."""
    t = result.t
    sc = result.scenario
    lag = sc.plant.kind == "rigid_body" and sc.plant.motor_time_constant > 0
    applied = ("applied (after rotor limits and motor lag, "
               f"$\\tau_m$ = {sc.plant.motor_time_constant * 1e3:g} ms)" if lag
               else "applied (after rotor limits)")
    windows = st.disturbance_windows(sc)
    fig, axes = plt.subplots(5, 2, figsize=(11, 10), sharex=True)
    for i in range(4):
        sym, unit = st.INPUT_SYMBOLS[i], st.INPUT_UNITS[i]
        left, right = axes[i]
        st.plot_thin(left, t, result.U_cmd[:, i], color="#f4a582", lw=2.6, label="commanded")
        st.plot_thin(left, t, result.U[:, i], color="#053061", lw=0.7, label=applied)
        left.set_ylabel(st.label(sym, unit))
        d = result.U[:, i] - result.U_cmd[:, i]
        big = float(np.nanmax(np.abs(d))) if d.size else 0.0
        size = float(np.nanmax(np.abs(result.U_cmd[:, i]))) if d.size else 0.0
        right.axhline(0.0, color="k", lw=0.5)
        if big <= 1e-9 * max(size, 1e-300):  # rounding only: a band of 1e-15 would mislead
            right.text(0.5, 0.5, f"applied = commanded\n(largest difference {big:.1e} {unit})",
                       transform=right.transAxes, ha="center", va="center", fontsize=8.5)
            right.set_ylim(-1, 1)
        else:
            st.plot_thin(right, t, d, color="#053061", lw=0.7)
        right.set_ylabel(st.label(f"{sym} - {sym}^{{cmd}}", unit))
        for ax in (left, right):
            st.shade(ax, windows, float(t[-1]), text=(i == 0))
    axes[0, 0].legend(loc="best")
    axes[0, 1].set_title("applied $-$ commanded")
    w = result.rotor_speeds
    dt = float(result.scenario.simulation.dt)
    k = max(1, int(round(0.1 / dt)))  # the 100 ms mean tells the rotors apart under chattering
    for i in range(4):
        st.plot_thin(axes[4, 0], t, w[:, i], color=st.ROTOR_COLOURS[i], lw=0.6,
                     label=f"$\\omega_{i + 1}$")
        if w.shape[0] >= k:
            mean = np.convolve(w[:, i], np.ones(k) / k, mode="valid")
            st.plot_thin(axes[4, 1], t[k - 1:], mean, color=st.ROTOR_COLOURS[i], lw=1.1)
    axes[4, 0].axhline(sc.vehicle.w_max, color="#b2182b", ls=":", lw=1.2,
                       label=f"$\\omega_{{max}}$ = {sc.vehicle.w_max:g} rad/s")
    axes[4, 0].set_ylabel(st.label(r"\omega_i", "rad/s"))
    axes[4, 1].set_ylabel(st.label(r"\bar{\omega}_i", "rad/s"))
    axes[4, 1].set_title(f"rotor speeds, mean over {k * dt * 1e3:g} ms")
    axes[4, 0].legend(loc="lower right", ncol=5)
    for ax in axes[4]:
        ax.set_xlabel("$t$ [s]")
    fig.suptitle("Fig. 5: control inputs (eq. 11) and rotor speeds")
    st.tidy(fig, top=0.94, bottom=0.055, hspace=0.25)
    return st.save(fig, folder, "fig5_control_inputs", formats)


def _trajectory(result: Any, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    R, X = result.reference, result.X
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    n = R.shape[0]
    step = max(1, n // 3000)
    ax.plot(R[::step, 0], R[::step, 2], R[::step, 4], label="reference", **st.REFERENCE)
    ax.plot(X[::step, 0], X[::step, 2], X[::step, 4], label="actual", **st.ACTUAL)
    ax.scatter([X[0, 0]], [X[0, 2]], [X[0, 4]], color="#1b7837", s=25, label="start")
    ax.scatter([X[-1, 0]], [X[-1, 2]], [X[-1, 4]], color="#b2182b", s=25, marker="s", label="end")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.set_zlabel("$z$ [m]")
    ax.legend(loc="upper left")
    ax.set_title("Fig. 6: global trajectory")
    st.tidy(fig, left=0.02, bottom=0.03, top=0.95)
    return st.save(fig, folder, "fig6_trajectory_3d", formats)


def _sliding_surfaces(result: Any, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """S of eq. 25 per channel, with the boundary layer |S| <= Phi shaded (sat and tanh), at the
    scale of the flight after settling."""
    t = result.t
    ctrl = result.scenario.controller
    switching = getattr(ctrl, "switching", None)
    phi = float(ctrl.boundary_layer) if switching in ("sat", "tanh") else None
    settle = _settle(result)
    names = ("x", "y", "z", r"\psi", r"\theta", r"\phi")
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        s = result.S[:, i]
        if phi is not None:
            ax.axhspan(-phi, phi, color="#92c5de", alpha=0.45, lw=0,
                       label=f"boundary layer $|S| \\leq \\Phi$ = {phi:g}")
        st.plot_thin(ax, t, s, color="#1b7837", lw=0.7, label="$S$")
        ax.axhline(0.0, color="k", lw=0.5)
        st.clip_transient(ax, t, s, settle, floor=2.0 * phi if phi is not None else 0.0)
        ax.set_ylabel(f"$S_{{{names[i]}}}$")
        st.shade(ax, st.disturbance_windows(result.scenario), float(t[-1]))
        if phi is not None:
            keep = t >= settle
            inside = float(np.mean(np.abs(s[keep]) <= phi)) if keep.any() else float("nan")
            ax.set_title(f"inside the layer {100 * inside:.0f}% of $t \\geq {settle:g}$ s",
                         fontsize=8.5)
    for ax in axes[-1]:
        ax.set_xlabel("$t$ [s]")
    axes[0, 0].legend(loc="upper right")
    what = f"switching = {switching}" if switching else f"controller {ctrl.kind}"
    fig.suptitle(f"Sliding surfaces $S$ (eq. 25), {what}")
    st.tidy(fig)
    return st.save(fig, folder, "sliding_surfaces", formats)


def _estimation_error(result: Any, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """Per state, the EKF's error with its +-3 sigma band from P's diagonal."""
    t = result.t
    E = result.X_hat - result.X
    sig = np.sqrt(result.P_diag)
    settle = _settle(result)
    fig, axes = plt.subplots(6, 2, figsize=(11, 12), sharex=True)
    inside = []
    for c, ax in enumerate(axes.ravel()):
        scale, unit = st.ERROR_UNITS[c]
        e, s = E[:, c] * scale, 3.0 * sig[:, c] * scale
        tt, hi = st.thin(t, s)
        ax.fill_between(tt, -hi, hi, color="#92c5de", alpha=0.6, lw=0, label=r"$\pm 3\sigma$")
        st.plot_thin(ax, t, e, color="#b2182b", lw=0.6, label=r"$\hat{X} - X$")
        keep = (t >= settle) & np.isfinite(e) & np.isfinite(s)
        lim = max(np.max(np.abs(e[keep])), np.max(s[keep])) * 1.2 if keep.any() else np.nan
        if np.isfinite(lim) and lim > 0:
            ax.set_ylim(-lim, lim)
        inside.append(float(np.mean(np.abs(e[keep]) <= s[keep])) if keep.any() else np.nan)
        sym = st.STATE_SYMBOLS[c]
        ax.set_ylabel(st.label(f"\\hat{{{sym}}} - {sym}", unit))
        st.shade(ax, st.disturbance_windows(result.scenario), float(t[-1]))
    axes[0, 0].legend(loc="upper right", ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("$t$ [s]")
    fig.suptitle(f"EKF estimation error with $\\pm 3\\sigma$ bands; fraction inside after "
                 f"{settle:g} s: {np.nanmin(inside):.3f} .. {np.nanmax(inside):.3f} "
                 "(0.997 if consistent)")
    st.tidy(fig, top=0.95, bottom=0.05, hspace=0.25)
    return st.save(fig, folder, "estimation_error", formats)


def _nis(result: Any, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """The NIS: its distribution against the chi-square density of m degrees of freedom, and
    its mean over windows of N samples against that mean's 95% interval, chi2(N m) / N."""
    t, nis = result.t, result.nis
    ok = np.isfinite(nis) & (t >= _settle(result))
    dof = result.arrays["y"].shape[1]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8),
                                      gridspec_kw={"width_ratios": [1, 1.6]})
    v = nis[ok]
    if v.size:
        top = float(np.percentile(v, 99.5))
        left.hist(v, bins=80, range=(0, max(top, _chi2_ppf(0.999, dof))), density=True,
                  color="#92c5de", edgecolor="#4393c3", lw=0.3, label=f"NIS ({v.size} samples)")
    x = np.linspace(0, max(_chi2_ppf(0.999, dof), 1.0), 300)
    left.plot(x, _chi2_pdf(x, dof), color="k", lw=1.2, label=f"$\\chi^2_{{{dof}}}$ density")
    left.set_xlabel("NIS $\\nu^T S^{-1} \\nu$")
    left.set_ylabel("probability density")
    left.legend(loc="upper right")
    dt_sample = float(np.median(np.diff(t[ok]))) if v.size > 1 else 1.0
    N = max(1, int(round(0.5 / dt_sample)))  # half-second windows
    nw = v.size // N
    if nw:
        means = v[:nw * N].reshape(nw, N).mean(axis=1)
        tw = t[ok][:nw * N].reshape(nw, N).mean(axis=1)
        lo, hi = _chi2_ppf(np.array([0.025, 0.975]), N * dof) / N
        right.axhspan(lo, hi, color="#d9f0d3", lw=0, label=f"95% interval of a {N}-sample mean")
        right.axhline(dof, color="#1b7837", lw=1.0, label=f"expected value {dof}")
        frac = float(np.mean((means >= lo) & (means <= hi)))
        right.plot(tw, means, color="#053061", lw=1.0, marker=".", ms=3,
                   label=f"mean over {N} samples ({100 * frac:.0f}% of windows inside)")
    st.shade(right, st.disturbance_windows(result.scenario), float(t[-1]), text=True)
    right.set_xlabel("$t$ [s]")
    right.set_ylabel("mean NIS")
    right.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2, frameon=False, fontsize=7.5)
    fig.suptitle(f"Normalised innovation squared after {_settle(result):g} s "
                 f"(mean {np.mean(v) if v.size else float('nan'):.2f}, expected {dof})")
    st.tidy(fig, top=0.80, bottom=0.13, left=0.06, wspace=0.2)
    return st.save(fig, folder, "nis", formats)


def _disturbance(result: Any, folder: Path, formats: tuple[str, ...]) -> list[Path]:
    """The EKF's estimate of the additive D against the scripted one (which does not include
    model error, drag or turbulence: those the estimate takes up too)."""
    t = result.t
    units = ("m/s$^2$",) * 3 + ("rad/s$^2$",) * 3
    names = ("x", "y", "z", r"\psi", r"\theta", r"\phi")
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        st.plot_thin(ax, t, result.disturbance[:, i], label="scripted $D$ + wind force",
                     **st.REFERENCE)
        st.plot_thin(ax, t, result.arrays["d_hat"][:, i], color="#e08214", lw=0.7,
                     label=r"estimate $\hat{D}$")
        ax.set_ylabel(st.label(f"D_{{{names[i]}}}", units[i]))
        st.shade(ax, st.disturbance_windows(result.scenario), float(t[-1]))
    axes[0, 0].legend(loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("$t$ [s]")
    fig.suptitle("Disturbance estimation: the additive $D$ of eq. 14 as the EKF sees it")
    st.tidy(fig)
    return st.save(fig, folder, "disturbance_estimate", formats)


def _figures(result: Any) -> list[tuple[Any, tuple]]:
    """The figures a flight gets, as (function, extra arguments) after (result, folder, formats)."""
    jobs: list[tuple[Any, tuple]] = [
        (_tracking, ((0, 2, 4), "Fig. 3: tracking of $x$, $y$, $z$", "fig3_position_tracking")),
        (_tracking, ((6, 8, 10), r"Fig. 4: $\psi$, $\theta$, $\phi$ ($\theta_d$, $\phi_d$: the "
                     "command filter's output)", "fig4_attitude_tracking")),
        (_inputs, ()), (_trajectory, ()), (_sliding_surfaces, ())]
    if np.any(np.isfinite(result.arrays.get("P_diag", np.array([np.nan])))):
        jobs += [(_estimation_error, ()), (_nis, ())]
    if np.any(np.isfinite(result.arrays.get("d_hat", np.array([np.nan])))):
        jobs.append((_disturbance, ()))
    return jobs


def draw_group(result: Any, folder: Path, formats: tuple[str, ...], indices: list[int]
               ) -> list[Path]:
    """Draw the figures `indices` (positions in _figures(result)); what one process does."""
    jobs = _figures(result)
    out: list[Path] = []
    for i in indices:
        fn, extra = jobs[i]
        out += fn(result, folder, formats, *extra)
    return out


def groups(result: Any, n: int) -> list[list[int]]:
    """The figures split into `n` groups of about equal drawing time (longest first)."""
    jobs = _figures(result)
    order = sorted(range(len(jobs)), key=lambda i: -_COST.get(jobs[i][0].__name__, 1))
    load = [0.0] * n
    out: list[list[int]] = [[] for _ in range(n)]
    for i in order:
        k = load.index(min(load))
        out[k].append(i)
        load[k] += _COST.get(jobs[i][0].__name__, 1)
    return [sorted(g) for g in out if g]


_COST = {"_estimation_error": 12, "_inputs": 10, "_tracking": 9, "_nis": 3, "_sliding_surfaces": 6,
         "_disturbance": 6, "_trajectory": 2}  # about the number of axes: drawing time


_SHARED: dict[str, Any] = {}  # what a forked drawing process reads (it inherits it unpickled)


def _draw_shared(indices: list[int]) -> list[Path]:
    return draw_group(*_SHARED["args"], indices)


def make_figures(result: Any, folder: str | Path, formats: tuple[str, ...] = ("png",),
                 processes: int = 1) -> list[Path]:
    """Write the flight's figures into `folder`, once per format; returns their paths.

    `processes` > 1 draws them in that many forked processes, one group of figures each:
    matplotlib spends its time in Python, so two processes draw in a little over half the
    time (what `quadsmc run` does). The figures are the same either way.
    """
    import multiprocessing as mp

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    formats = tuple(formats)
    n = len(_figures(result))
    if processes <= 1 or "fork" not in mp.get_all_start_methods():
        return draw_group(result, out, formats, list(range(n)))
    from concurrent.futures import ProcessPoolExecutor

    parts = groups(result, processes)
    _SHARED["args"] = (result, out, formats)
    try:
        with ProcessPoolExecutor(len(parts), mp_context=mp.get_context("fork")) as pool:
            done = list(pool.map(_draw_shared, parts))
    finally:
        _SHARED.clear()
    drawn: dict[int, list[Path]] = {}
    for g, paths in zip(parts, done, strict=True):
        per = len(paths) // len(g)
        for k, i in enumerate(g):
            drawn[i] = paths[k * per:(k + 1) * per]
    return [p for i in range(n) for p in drawn[i]]
