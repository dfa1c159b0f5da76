"""Figures from a Result, mirroring the paper's Figs. 3-6, plus the sliding surfaces.

Plotting reads a finished Result; it is never called inside the loop.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from quadsmc.results import Result  # noqa: E402

_LABELS = ["x [m]", "xd [m/s]", "y [m]", "yd [m/s]", "z [m]", "zd [m/s]",
           "psi [rad]", "psid [rad/s]", "theta [rad]", "thetad [rad/s]", "phi [rad]",
           "phid [rad/s]"]


def _tracking(result: Result, cols: list[int], title: str, path: Path) -> Path:
    t, X, R = result.t, result.X, result.reference
    Xh = result.arrays.get("X_hat")
    fig, axes = plt.subplots(len(cols) // 2, 2, figsize=(11, 2.4 * len(cols) // 2), sharex=True)
    for ax, c in zip(axes.ravel(), cols, strict=True):
        ax.plot(t, R[:, c], "k--", lw=1.2, label="reference")
        ax.plot(t, X[:, c], "C0", lw=1.0, label="actual")
        if Xh is not None and not np.array_equal(Xh[:, c], X[:, c]):
            ax.plot(t, Xh[:, c], "C1", lw=0.6, alpha=0.8, label="estimate")
        ax.set_ylabel(_LABELS[c])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def make_figures(result: Result, folder: str | Path) -> list[Path]:
    """Write the PNG figures into `folder` and return their paths."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _tracking(result, [0, 1, 2, 3, 4, 5], "Fig. 3: tracking of x, y, z (and velocities)",
                  out / "fig3_position_tracking.png"),
        _tracking(result, [6, 7, 8, 9, 10, 11],
                  "Fig. 4: psi, theta, phi and their rates (theta, phi refs: command filter)",
                  out / "fig4_attitude_tracking.png"),
    ]
    t = result.t
    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=True)
    names = ["u [N]", "tau_psi [rad/s^2]", "tau_theta [rad/s^2]", "tau_phi [rad/s^2]"]
    for i, ax in enumerate(axes[:4]):
        ax.plot(t, result.U_cmd[:, i], "C1", lw=0.8, label="commanded")
        ax.plot(t, result.U[:, i], "C0", lw=0.8, label="applied (after rotor limits)")
        ax.set_ylabel(names[i])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    for i in range(4):
        axes[4].plot(t, result.rotor_speeds[:, i], lw=0.8, label=f"w{i + 1}")
    axes[4].axhline(result.scenario.vehicle.w_max, color="r", ls=":", lw=1, label="w_max")
    axes[4].set_ylabel("rotor speed [rad/s]")
    axes[4].set_xlabel("t [s]")
    axes[4].legend(loc="best", fontsize=8, ncol=5)
    axes[4].grid(alpha=0.3)
    fig.suptitle("Fig. 5: control inputs and rotor speeds")
    fig.tight_layout()
    p5 = out / "fig5_control_inputs.png"
    fig.savefig(p5, dpi=110)
    plt.close(fig)
    paths.append(p5)

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    R, X = result.reference, result.X
    ax.plot(R[:, 0], R[:, 2], R[:, 4], "k--", lw=1.2, label="reference")
    ax.plot(X[:, 0], X[:, 2], X[:, 4], "C0", lw=1.0, label="actual")
    ax.scatter([X[0, 0]], [X[0, 2]], [X[0, 4]], color="g", label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Fig. 6: global trajectory")
    fig.tight_layout()
    p6 = out / "fig6_trajectory_3d.png"
    fig.savefig(p6, dpi=110)
    plt.close(fig)
    paths.append(p6)

    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    snames = ["S_x", "S_y", "S_z", "S_psi", "S_theta", "S_phi"]
    for i, ax in enumerate(axes.T.ravel()):
        ax.plot(t, result.S[:, i], "C2", lw=0.8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(snames[i])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    ctrl = result.scenario.controller
    what = f"switching = {ctrl.switching}" if hasattr(ctrl, "switching") else f"controller {ctrl.kind}"
    fig.suptitle(f"Sliding surfaces S (eq. 25), {what}")
    fig.tight_layout()
    ps = out / "sliding_surfaces.png"
    fig.savefig(ps, dpi=110)
    plt.close(fig)
    paths.append(ps)
    if np.any(np.isfinite(result.arrays.get("P_diag", np.array([np.nan])))):
        paths.extend(_estimation_figures(result, out))
    if np.any(np.isfinite(result.arrays.get("d_hat", np.array([np.nan])))):
        paths.append(_disturbance_figure(result, out))
    return paths


def _disturbance_figure(result: Result, out: Path) -> Path:
    """The EKF's estimate of the additive disturbance D against the scripted one (which does
    not include model error, drag or turbulence: those the estimate takes up too)."""
    t = result.t
    names = ["x [m/s^2]", "y [m/s^2]", "z [m/s^2]", "psi [rad/s^2]", "theta [rad/s^2]",
             "phi [rad/s^2]"]
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        ax.plot(t, result.arrays["d_hat"][:, i], "C1", lw=0.7, label="estimate d_hat")
        ax.plot(t, result.disturbance[:, i], "k--", lw=1.0, label="scripted D + wind force")
        ax.set_ylabel(names[i])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Disturbance estimation: the additive D of eq. 14 as the EKF sees it")
    fig.tight_layout()
    path = out / "disturbance_estimate.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _estimation_figures(result: Result, out: Path) -> list[Path]:
    """Estimation error per state with +-3 sigma bands, and the NIS with its chi-square bounds."""
    from scipy.stats import chi2

    t = result.t
    E = result.X_hat - result.X
    sig = np.sqrt(result.P_diag)
    fig, axes = plt.subplots(6, 2, figsize=(11, 13), sharex=True)
    for i, ax in enumerate(axes.ravel()):
        ax.fill_between(t, -3 * sig[:, i], 3 * sig[:, i], color="C0", alpha=0.2, lw=0,
                        label="+-3 sigma")
        ax.plot(t, E[:, i], "C3", lw=0.5, label="X_hat - X")
        ax.set_ylabel(_LABELS[i])
        ax.grid(alpha=0.3)
        lim = np.nanpercentile(np.abs(E[t >= min(1.0, t[-1]), i]), 99.5) if t.size else 1.0
        if np.isfinite(lim) and lim > 0:
            ax.set_ylim(-4 * max(lim, np.nanmedian(sig[:, i])), 4 * max(lim, np.nanmedian(sig[:, i])))
    axes[0, 0].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    inside = np.mean(np.abs(E) <= 3 * sig, axis=0)
    fig.suptitle("EKF estimation error with +-3 sigma bands (fraction inside: "
                 f"{np.nanmin(inside):.3f} .. {np.nanmax(inside):.3f})")
    fig.tight_layout()
    pe = out / "estimation_error.png"
    fig.savefig(pe, dpi=110)
    plt.close(fig)

    nis = result.nis
    ok = np.isfinite(nis)
    dof = result.arrays["y"].shape[1]
    lo, hi = chi2.ppf([0.025, 0.975], dof)
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(t[ok], nis[ok], "C0", lw=0.4, label="NIS")
    ax.axhline(lo, color="k", ls="--", lw=1, label=f"95% chi-square bounds ({dof} dof)")
    ax.axhline(hi, color="k", ls="--", lw=1)
    ax.axhline(dof, color="g", lw=1, label=f"expected value {dof}")
    frac = np.mean((nis[ok] >= lo) & (nis[ok] <= hi)) if ok.any() else float("nan")
    ax.set_title(f"Normalised innovation squared (inside 95% bounds: {frac:.3f}; "
                 f"mean {np.nanmean(nis):.2f})")
    ax.set_xlabel("t [s]")
    ax.set_yscale("log")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    pn = out / "nis.png"
    fig.savefig(pn, dpi=110)
    plt.close(fig)
    return [pe, pn]
