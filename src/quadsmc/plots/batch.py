"""Figures of a Monte Carlo batch: the distributions of its metrics, and each metric against
every drawn (--vary) value, failed flights marked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.plots import style as st
from quadsmc.plots.style import plt

KEYS = ("position_rmse_m", "velocity_estimate_rmse_mps", "thrust_total_variation_N_per_s",
        "max_tilt_rad")


def _column(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows], dtype=float)


def histograms(folder: Path, rows: list[dict[str, Any]], formats: tuple[str, ...]) -> list[Path]:
    """Each metric's distribution over the flights that did not fail, median and p95 marked."""
    failed = np.array([bool(r.get("failed")) for r in rows])
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, k in zip(axes.ravel(), KEYS, strict=True):
        label, scale = st.metric_label(k)
        a = _column(rows, k)[~failed] * scale
        a = a[np.isfinite(a)]
        if a.size:
            ax.hist(a, bins=min(50, max(5, a.size // 5)), color="#92c5de", edgecolor="#4393c3",
                    lw=0.4)
            for q, ls in ((50, "--"), (95, ":")):
                v = np.percentile(a, q)
                ax.axvline(v, color="k", ls=ls, lw=1.1, label=f"p{q} = {v:.3g}")
            ax.legend(loc="upper right")
        else:
            ax.text(0.5, 0.5, "no flight produced this metric", transform=ax.transAxes,
                    ha="center")
        ax.set_xlabel(label)
        ax.set_ylabel("flights")
    fig.suptitle(f"Monte Carlo: {len(rows)} flights, {int(failed.sum())} failed "
                 "(distributions of the flights that did not fail)")
    st.tidy(fig, top=0.92, bottom=0.09, left=0.08, wspace=0.25, hspace=0.3)
    return st.save(fig, folder, "histograms", formats)


def against_draws(folder: Path, rows: list[dict[str, Any]], values: np.ndarray,
                  fields: list[tuple[str, str]], formats: tuple[str, ...]) -> list[Path]:
    """For each drawn field (name, unit): position RMSE and chattering against the drawn
    value, one dot per flight, the binned median as a line and failed flights as red crosses."""
    failed = np.array([bool(r.get("failed")) for r in rows])
    paths: list[Path] = []
    for j, (name, unit) in enumerate(fields):
        x = values[:, j]
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, k in zip(axes, ("position_rmse_m", "thrust_total_variation_N_per_s"), strict=True):
            label, scale = st.metric_label(k)
            y = _column(rows, k) * scale
            ok = ~failed & np.isfinite(y)
            ax.scatter(x[ok], y[ok], s=6, color="#1f5fa8", alpha=0.5, lw=0,
                       label=f"flight ({int(ok.sum())})")
            distinct = np.unique(x[ok])
            if distinct.size > 12:  # a continuous draw: medians of 12 equal-count bins
                edges = np.quantile(x[ok], np.linspace(0, 1, 13))
                which = np.clip(np.searchsorted(edges, x[ok], side="right") - 1, 0, 11)
                mids = [np.median(x[ok][which == b]) for b in range(12) if np.any(which == b)]
                meds = [np.median(y[ok][which == b]) for b in range(12) if np.any(which == b)]
            else:  # a choice: the median at each value
                mids = list(distinct)
                meds = [np.median(y[ok][x[ok] == v]) for v in distinct]
            if mids:
                ax.plot(mids, meds, color="k", lw=1.4, marker="o", ms=3, label="median")
            if failed.any():
                top = np.nanmax(y[ok]) if ok.any() else 1.0
                ax.scatter(x[failed], np.full(failed.sum(), top * 1.05), marker="x", s=18,
                           color="#b2182b", label=f"failed ({int(failed.sum())})")
            ax.set_xlabel(f"{name} [{unit}]" if unit else name)
            ax.set_ylabel(label)
            ax.legend(loc="best")
        fig.suptitle(f"Metrics against the drawn {name}")
        st.tidy(fig, top=0.9, bottom=0.14, left=0.07, wspace=0.25)
        paths += st.save(fig, folder, f"vary_{name.replace('.', '_')}", formats)
    return paths
