"""The one style of quadsmc's figures: mathtext symbols with units, colours, thinning, saving.

Every figure module draws through these helpers so that a symbol, a unit or a rotor's colour
means the same thing in every figure. Plotting reads finished results; it never runs in a loop.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from quadsmc.plots import FIGURE_FORMATS  # noqa: E402

# eq. 12's state order, as mathtext symbols and SI units
STATE_SYMBOLS = (r"x", r"\dot{x}", r"y", r"\dot{y}", r"z", r"\dot{z}", r"\psi", r"\dot{\psi}",
                 r"\theta", r"\dot{\theta}", r"\phi", r"\dot{\phi}")
STATE_UNITS = ("m", "m/s", "m", "m/s", "m", "m/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s")
# small quantities (errors) in units where they read as ordinary numbers: (scale, unit)
ERROR_UNITS = ((100.0, "cm"), (100.0, "cm/s")) * 3 + ((1000.0, "mrad"), (1000.0, "mrad/s")) * 3
INPUT_SYMBOLS = (r"u", r"\tau_\psi", r"\tau_\theta", r"\tau_\phi")
INPUT_UNITS = ("N", "rad/s$^2$", "rad/s$^2$", "rad/s$^2$")  # eq. 11: torques per unit inertia
ROTOR_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a")  # rotor 1..4 in every figure
# the estimate (often the noisiest) underneath, the reference on top
REFERENCE = {"color": "k", "ls": "--", "lw": 1.1, "zorder": 3}
ACTUAL = {"color": "#1f5fa8", "lw": 1.0, "zorder": 2}
ESTIMATE = {"color": "#e08214", "lw": 0.7, "alpha": 0.8, "zorder": 1}
WINDOW = {"color": "#b2182b", "alpha": 0.08, "lw": 0}

plt.rcParams.update({
    "font.size": 9, "axes.titlesize": 9.5, "axes.labelsize": 9, "legend.fontsize": 8,
    "xtick.labelsize": 8, "ytick.labelsize": 8, "axes.grid": True, "grid.alpha": 0.3,
    "mathtext.fontset": "cm", "savefig.dpi": 130, "figure.dpi": 100, "legend.framealpha": 0.85,
    "path.simplify": True, "agg.path.chunksize": 10000,
})


def label(symbol: str, unit: str) -> str:
    """An axis label: the mathtext symbol and its unit, e.g. '$\\dot{x}$ [m/s]'."""
    return f"${symbol}$ [{unit}]"


def thin(t: np.ndarray, y: np.ndarray, points: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """At most about `points` samples that draw the same picture: per bucket of consecutive
    samples its minimum and maximum, in time order, at their own times (so chattering shows
    as the band it is, and no peak is lost). NaN samples are kept out of the extremes."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = t.size
    if n <= points:
        return t, y
    k = int(np.ceil(n / (points // 2)))
    nb = n // k
    m = nb * k
    yb = y[:m].reshape(nb, k)
    lo = np.argmin(np.where(np.isnan(yb), np.inf, yb), axis=1)
    hi = np.argmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    rows = np.arange(nb) * k
    idx = np.stack([rows + first, rows + second], axis=1).ravel()
    idx = np.concatenate([idx, np.arange(m, n)])
    return t[idx], y[idx]


def plot_thin(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> Any:
    """ax.plot of `thin(t, y)`."""
    tt, yy = thin(t, y)
    return ax.plot(tt, yy, **kw)


def shade(ax: Any, windows: Iterable[tuple[float, float, str]], t_end: float,
          text: bool = False) -> None:
    """Shade the disturbance windows (start, end, what); `text` names them at the top."""
    for k, (start, end, what) in enumerate(windows):
        ax.axvspan(start, min(end, t_end), **WINDOW)
        if text:  # staggered, so that neighbouring windows' names do not collide
            ax.text(start, 0.98 - 0.09 * (k % 2), " " + what, transform=ax.get_xaxis_transform(),
                    va="top", ha="left", fontsize=7, color=WINDOW["color"])


def disturbance_windows(scenario: Any) -> list[tuple[float, float, str]]:
    """The scripted disturbances that act in a window of time (steps and gusts), as
    (start [s], end [s], a short description)."""
    out = []
    for d in scenario.disturbances:
        if d.kind not in ("step", "gust"):
            continue
        parts = []
        if any(d.force):
            parts.append("force")
        if any(d.torque):
            parts.append("torque")
        out.append((float(d.start), float(d.start + d.duration), f"{d.kind} ({' + '.join(parts)})"))
    return out


def clip_transient(ax: Any, t: np.ndarray, y: np.ndarray, settle: float,
                   floor: float = 0.0) -> None:
    """y-limits that show the error after `settle` (what the metrics measure) at full scale;
    an earlier transient beyond them is clipped and the settling span greyed."""
    keep = (t >= settle) & np.isfinite(y)
    if not keep.any():
        return
    lim = max(float(np.max(np.abs(y[keep]))) * 1.25, floor)
    if not np.isfinite(lim) or lim <= 0:
        return
    ax.set_ylim(-lim, lim)
    before = (t < settle) & np.isfinite(y)
    if before.any() and float(np.max(np.abs(y[before]))) > lim:
        ax.axvspan(t[0], settle, color="0.85", alpha=0.5, lw=0)
        ax.text(t[0], 0.02, " transient\n clipped", transform=ax.get_xaxis_transform(),
                fontsize=6.5, color="0.35", va="bottom")


def tidy(fig: Any, top: float = 0.92, left: float = 0.075, wspace: float = 0.3,
         hspace: float = 0.32, bottom: float = 0.07) -> None:
    """Fixed margins (constrained layout draws every figure twice) and few ticks: ticks are
    most of matplotlib's drawing time, and four or five per axis read as well."""
    from matplotlib.ticker import MaxNLocator

    for ax in fig.axes:
        if ax.name != "3d":
            ax.yaxis.set_major_locator(MaxNLocator(nbins=4))
            ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
    fig.subplots_adjust(left=left, right=0.985, top=top, bottom=bottom, wspace=wspace,
                        hspace=hspace)


def save(fig: Any, folder: Path, stem: str, formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write the figure once per format (FIGURE_FORMATS) as folder/stem.FMT and close it."""
    paths = []
    for fmt in formats:
        if fmt not in FIGURE_FORMATS:
            plt.close(fig)
            raise ValueError(f"figure format: expected one of {', '.join(FIGURE_FORMATS)}, got {fmt!r}")
        path = Path(folder) / f"{stem}.{fmt}"
        # PNG deflate level 1: a third of the time of the default, a few % larger
        fig.savefig(path, **({"pil_kwargs": {"compress_level": 1}} if fmt == "png" else {}))
        paths.append(path)
    plt.close(fig)
    return paths


# metrics as a reader wants them on an axis: (name, scale from the stored SI value, unit)
METRICS = {
    "position_rmse_m": ("position RMSE", 100.0, "cm"),
    "position_max_error_m": ("largest position error", 100.0, "cm"),
    "yaw_rmse_rad": (r"yaw RMSE", 1000.0, "mrad"),
    "velocity_estimate_rmse_mps": ("velocity estimate RMSE", 100.0, "cm/s"),
    "thrust_total_variation_N_per_s": ("thrust total variation (chattering)", 1.0, "N/s"),
    "max_tilt_rad": ("largest tilt", 180.0 / np.pi, "deg"),
    "rotor_saturation_fraction": ("time at a rotor limit", 100.0, "%"),
    "nees_mean": ("mean NEES", 1.0, "-"),
}


def metric_label(key: str) -> tuple[str, float]:
    """('position RMSE [cm]', 100.0): the axis label of a stored metric and the factor from
    its stored (SI) value to the label's unit."""
    name, scale, unit = METRICS.get(key, (key, 1.0, ""))
    return (f"{name} [{unit}]" if unit else name), scale
