"""Figures of the robustness document: per factor, the RMSE of each configuration against the
factor's level (small multiples: disturbance estimation off / on by plant), success marked only
where some flight failed; and the ablation, one bar per step."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.plots import style as st
from quadsmc.plots.style import plt

# one look per configuration, the same in every panel and figure
_LOOK = {("sign", "paper"): ("#1b9e77", "o"), ("sat", "paper"): ("#d95f02", "s"),
         ("tanh", "paper"): ("#7570b3", "^"), ("sat", "rotated_thrust"): ("#e7298a", "D")}


def _name(sw: str, pm: str) -> str:
    return f"{sw}" + (", rotated-thrust EKF" if pm != "paper" else ", paper EKF")


def factor_figure(folder: Path, factor: str, label: str, levels: Sequence[float],
                  plants: Sequence[str], rows: Sequence[tuple[str, str, bool, str]],
                  cells: dict[Any, Any], runs: int, save: Any) -> Path:
    """RMSE median (marker) and 5-95% range (bar) per configuration against the factor's
    levels; configurations side by side around each level so that equal ones stay visible.
    `save(fig, path)` writes the file (atomically)."""
    des = sorted({de for _, _, de, _ in rows})  # a panel row per DE setting the rows have
    fig, axes = plt.subplots(len(des), len(plants), figsize=(11, 1.5 + 2.75 * len(des)),
                             sharex=True, squeeze=False)
    x = np.arange(len(levels), dtype=float)  # levels evenly spaced, labelled with their value
    looks = sorted({(sw, pm) for _, sw, _, pm in rows}, key=list(_LOOK).index)
    width = 0.5 / max(len(looks), 1)
    failures = 0
    for i, de in enumerate(des):
        for j, plant in enumerate(plants):
            ax = axes[i, j]
            for k, (sw, pm) in enumerate(looks):
                if (plant, sw, de, pm) not in rows:
                    continue
                colour, marker = _LOOK[(sw, pm)]
                dx = (k - (len(looks) - 1) / 2) * width
                cs = [cells.get((factor, v, plant, sw, de, pm)) for v in levels]
                med = np.array([math.nan if c is None else c.rmse_cm["p50"] for c in cs])
                lo = np.array([math.nan if c is None else c.rmse_cm["p5"] for c in cs])
                hi = np.array([math.nan if c is None else c.rmse_cm["p95"] for c in cs])
                ax.errorbar(x + dx, med, yerr=[med - lo, hi - med], color=colour, marker=marker,
                            ms=5, lw=0.9, capsize=2, ls="-", label=_name(sw, pm))
                for xi, c, m in zip(x + dx, cs, med, strict=True):
                    if c is not None and c.success < 1.0:
                        failures += 1
                        where = m if np.isfinite(m) else None
                        ax.annotate(f"{100 * c.success:.3g}%", (xi, where or 0.9),
                                    xycoords=("data", "data" if where else "axes fraction"),
                                    xytext=(3, 3), textcoords="offset points", fontsize=7,
                                    color="#b2182b")
            data = [np.asarray(ln.get_ydata(), float) for ln in ax.get_lines()]
            finite = np.concatenate([d[np.isfinite(d)] for d in data]) if data else np.array([])
            if finite.size and finite.min() > 0 and finite.max() / finite.min() > 4:
                from matplotlib import ticker  # a wide range: log, labelled at 1-2-5

                ax.set_yscale("log")
                ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
                ax.yaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
                ax.yaxis.set_minor_formatter(ticker.NullFormatter())
            ax.set_title(f"plant {plant}, disturbance estimation {'on' if de else 'off'}")
            if j == 0:
                ax.set_ylabel("position RMSE [cm]\nmedian, 5-95% of flights")
    for ax in axes[-1]:
        ax.set_xticks(x, [f"{v:g}" for v in levels])
        ax.set_xlabel(label)
        ax.set_xlim(-0.5, len(levels) - 0.5)
    handles, names = [], []
    for ax in axes.ravel():
        for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
            if n not in names:
                handles.append(h)
                names.append(n)
    if names:
        fig.legend(handles, names, loc="upper center", ncol=len(names),
                   bbox_to_anchor=(0.5, 1 - 0.2 / (1.5 + 2.75 * len(des))), frameon=False)
    missing = sum((factor, v, *row) not in cells for v in levels for row in rows)
    flown = len(levels) * len(rows) - missing
    if flown and not failures:
        success = f"every flight of the {flown} points flown stayed in the envelope"
    else:
        success = "red: the share of flights that stayed in the envelope, where below 100%"
    title = f"{runs} flights per point (others nominal); {success}" + (
        f"; {missing} points not flown yet" if missing else "")
    # the factor's name too where the line holds it (the x axis names it anyway)
    fig.suptitle(title if len(label) + len(title) > 146 else f"{label}: {title}", fontsize=9.5)
    height = 1.5 + 2.75 * len(des)
    fig.subplots_adjust(left=0.09, right=0.985, top=1 - 1.0 / height, bottom=0.56 / height,
                        hspace=0.3, wspace=0.15)
    path = folder / f"{factor}.png"
    save(fig, path)
    return path


def boundary_figure(folder: Path, edges: dict[Any, Any], labels: dict[str, str],
                    rows: Sequence[tuple[str, str, bool, str]], threshold: float, runs: int,
                    save: Any, track_cm: float, log_x: Sequence[str] = ()) -> Path:
    """Per factor, the share of flights that succeeded (in the envelope, RMSE <= track_cm) at
    every level the bisection flew (one line per configuration), the threshold, and the
    boundary found: the bracket [holds up to, fails from] shaded. The factors of `log_x` on a
    logarithmic axis (a bracket of two decades whose edges are a few units wide)."""
    factors = list(labels)
    fig, axes = plt.subplots(1, len(factors), figsize=(11, 3.9), squeeze=False)
    looks = [("#d95f02", "s"), ("#e7298a", "D"), ("#1b9e77", "o"), ("#7570b3", "^")]
    for j, factor in enumerate(factors):
        ax = axes[0, j]
        for k, row in enumerate(rows):
            b = edges.get((factor, row))
            if b is None or not b.points:
                continue
            colour, marker = looks[k % len(looks)]
            pts = sorted(b.points)
            ax.plot([v for v, _ in pts], [100 * s for _, s in pts], color=colour, marker=marker,
                    ms=4.5, lw=0.9, label=_row_name(row))
            if b.inside is not None and b.outside is not None:
                ax.axvspan(b.inside, b.outside, color=colour, alpha=0.18, lw=0)
        ax.axhline(100 * threshold, color="0.3", lw=0.8, ls="--")
        ax.text(0.98, 100 * threshold - 1.5, f"{100 * threshold:g}%", transform=ax.get_yaxis_transform(),
                va="top", ha="right", fontsize=7.5, color="0.3")
        ax.set_xlabel(labels[factor])
        if factor in log_x:
            ax.set_xscale("log")
        ax.set_ylim(-3, 103)
        if j == 0:
            ax.set_ylabel("flights that succeed [%]")
    handles, names = axes[0, 0].get_legend_handles_labels()
    for ax in axes[0, 1:]:
        for h, n in zip(*ax.get_legend_handles_labels(), strict=True):
            if n not in names:
                handles.append(h)
                names.append(n)
    if names:
        fig.legend(handles, names, loc="upper center", ncol=len(names), bbox_to_anchor=(0.5, 0.9),
                   frameon=False, fontsize=8)
    counted = any("flights per point" in label for label in labels.values())
    fig.suptitle(f"Failure boundary per factor (others nominal; a success: in the envelope, RMSE "
                 f"<= {track_cm:g} cm): the levels the bisection flew,\n{runs} flights per point"
                 + (" unless the axis says otherwise" if counted else "") + "; shaded, between "
                 f"the last level with >= {100 * threshold:g}% and the first below", fontsize=9.5)
    fig.subplots_adjust(left=0.07, right=0.985, top=0.74, bottom=0.15, wspace=0.25)
    path = folder / "boundaries.png"
    save(fig, path)
    return path


def _row_name(row: tuple[str, str, bool, str]) -> str:
    plant, sw, de, pm = row
    return f"{plant} plant, {_name(sw, pm)}" + ("" if de else ", DE off")


def ablation_figure(folder: Path, steps: Sequence[tuple[str, Any]], runs: int, save: Any) -> Path:
    """One bar per ablation step: the RMSE median with its 5-95% range, success where below
    100%, steps from the paper's settings to robust_rigid's top to bottom."""
    import textwrap

    height = 0.5 * len(steps) + 1.6
    fig, ax = plt.subplots(figsize=(11, height))
    y = np.arange(len(steps))[::-1]
    top = 1.0
    for yi, (label, c) in zip(y, steps, strict=True):
        if c is None:
            ax.text(0.01, yi, "not flown", va="center", transform=ax.get_yaxis_transform(),
                    fontsize=8, color="0.4")
            continue
        m, lo, hi = c.rmse_cm["p50"], c.rmse_cm["p5"], c.rmse_cm["p95"]
        colour = "#d95f02" if label.startswith(("paper", "+")) else "#7570b3"
        if np.isfinite(m):
            top = max(top, hi)
            ax.barh(yi, m, color=colour, alpha=0.75, height=0.6)
            ax.errorbar(m, yi, xerr=[[m - lo], [hi - m]], color="k", lw=0.9, capsize=3)
            text = (f"{m:.0f}" if m >= 100 else f"{m:.3g}") + " cm"
            if c.success < 1:
                text += f", {100 * c.success:.3g}% of flights ok"
            ax.text(hi * 1.12, yi, text, va="center", fontsize=8,
                    color="#b2182b" if c.success < 1 else "k")
    ax.set_yticks(y, [textwrap.fill(label, 44) for label, _ in steps], fontsize=8)
    ax.set_xscale("log")
    ax.set_xlim(right=top * 30)  # room for the labels right of each bar
    from matplotlib import ticker

    ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
    ax.set_xlabel("position RMSE [cm]: median (bar) and 5-95% of the flights that stayed in "
                  "the envelope; red: some flights left it")
    ax.grid(axis="y", alpha=0)
    fig.suptitle(f"Ablation at the nominal point (rigid body, sat), {runs} flights per bar: from "
                 "the paper scenario's settings to robust_rigid's, one departure at a time "
                 "(orange);\nthen robust_rigid with one departure undone (purple)", fontsize=9,
                 x=0.02, ha="left")
    fig.subplots_adjust(left=0.3, right=0.985, top=1 - 0.75 / height, bottom=0.7 / height)
    path = folder / "ablation.png"
    save(fig, path)
    return path


__all__ = ["ablation_figure", "boundary_figure", "factor_figure", "st"]
