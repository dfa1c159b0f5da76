"""One self-contained HTML page for a results folder: `quadsmc report DIR` (and `run --report`).

The page carries plotly.js inline, so it opens offline and can be mailed as one file. For a
flight (metrics.json + a time series): the metrics, interactive tracking, attitude, inputs and
estimation plots, and the 3-D path with the vehicle's attitude animated along it. For a Monte
Carlo folder (runs.csv) or a compare folder (flights.csv): the summary table, the metrics'
distributions, and each metric against each drawn field. Reports read results; they never fly.
"""

from __future__ import annotations

import csv
import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.results import COLUMNS

REPORT = "report.html"


class ReportError(ValueError):
    """A folder a report cannot be made from; one line naming it and why."""


def _series(folder: Path) -> dict[str, np.ndarray]:
    """The flight's arrays from whichever time-series file the folder has."""
    if (folder / "timeseries.npz").is_file():
        with np.load(folder / "timeseries.npz") as z:
            return {k: z[k] for k in z.files}
    if (folder / "timeseries.mat").is_file():
        from scipy.io import loadmat

        m = loadmat(folder / "timeseries.mat")
        return {k: (v.ravel() if v.ndim == 2 and v.shape[1] == 1 else v) for k, v in m.items()
                if not k.startswith("__") and k not in ("columns", "metrics")}
    for name in ("timeseries.parquet", "timeseries.csv"):
        path = folder / name
        if not path.is_file():
            continue
        if name.endswith(".parquet"):
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            cols = {c: table.column(c).to_numpy() for c in table.column_names}
        else:
            data = np.genfromtxt(path, delimiter=",", names=True)
            cols = {c: np.asarray(data[c], float) for c in data.dtype.names}
        out = {}
        for key, names in COLUMNS.items():
            if all(n in cols for n in names):
                block = np.column_stack([cols[n] for n in names])
                out[key] = block[:, 0] if len(names) == 1 else block
        return out
    raise ReportError(f"{folder}: no timeseries.npz, .mat, .parquet or .csv to report on")


def _thin(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time and values thinned to about 2000 samples (min/max per bucket, as the figures do:
    no peak is lost), values as float32: plotly writes numpy arrays as base64 typed arrays, a
    fifth of the page that decimal text would take."""
    from quadsmc.plots.style import thin

    tt, yy = thin(t, y, points=2000)
    return tt, yy.astype(np.float32)


def _flight_figures(a: dict[str, np.ndarray], metrics: dict[str, Any]) -> list[tuple[str, Any]]:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from quadsmc.plots.style import ERROR_UNITS, ROTOR_COLOURS

    t = np.asarray(a["t"], float)
    X, R = a["X"], a["reference"]
    Xh = a.get("X_hat")
    names = ("x", "y", "z", "ψ", "θ", "φ")
    units = ("m", "m", "m", "rad", "rad", "rad")
    figs: list[tuple[str, Any]] = []
    for title, cols in (("Position tracking (Fig. 3)", (0, 2, 4)),
                        ("Attitude tracking (Fig. 4)", (6, 8, 10))):
        fig = make_subplots(rows=2, cols=3, shared_xaxes=True, vertical_spacing=0.08,
                            subplot_titles=[f"{names[c // 2]} [{units[c // 2]}]" for c in cols]
                            + [f"{names[c // 2]} − {names[c // 2]}_d [{ERROR_UNITS[c][1]}]"
                               for c in cols])
        for j, c in enumerate(cols, 1):
            first = j == 1

            def line(y: np.ndarray, **kw: Any) -> Any:
                tt, yy = _thin(t, y)
                return go.Scatter(x=tt, y=yy, **kw)

            fig.add_trace(line(R[:, c], name="reference", line={"color": "black", "dash": "dash"},
                               legendgroup="r", showlegend=first), 1, j)
            fig.add_trace(line(X[:, c], name="actual", line={"color": "#1f5fa8"}, legendgroup="a",
                               showlegend=first), 1, j)
            if Xh is not None and not np.array_equal(Xh[:, c], X[:, c], equal_nan=True):
                fig.add_trace(line(Xh[:, c], name="estimate", line={"color": "#e08214", "width": 1},
                                   legendgroup="e", showlegend=first), 1, j)
            e = (X[:, c] - R[:, c]) * ERROR_UNITS[c][0]
            fig.add_trace(line(e, name="error", line={"color": "#1f5fa8", "width": 1},
                               showlegend=False), 2, j)
        fig.update_xaxes(title_text="t [s]", row=2)
        fig.update_layout(title=title, height=560)
        figs.append((title, fig))
    fig = make_subplots(rows=5, cols=1, shared_xaxes=True, vertical_spacing=0.04,
                        subplot_titles=[f"{s} [{u}]" for s, u in zip(
                            ("u", "τ_ψ", "τ_θ", "τ_φ"), ("N", "rad/s²", "rad/s²", "rad/s²"),
                            strict=True)] + ["rotor speeds ω_i [rad/s]"])
    for i in range(4):
        for key, colour, label, width in (("U_cmd", "#f4a582", "commanded", 3), ("U", "#053061",
                                                                                   "applied", 1)):
            tt, yy = _thin(t, a[key][:, i])
            fig.add_trace(go.Scatter(x=tt, y=yy, name=label, line={"color": colour, "width": width},
                                     legendgroup=label, showlegend=i == 0), i + 1, 1)
    for i in range(4):
        tt, yy = _thin(t, a["rotor_speeds"][:, i])
        fig.add_trace(go.Scatter(x=tt, y=yy, name=f"ω{i + 1}", line={"color": ROTOR_COLOURS[i],
                                                                      "width": 1}), 5, 1)
    fig.update_xaxes(title_text="t [s]", row=5)
    fig.update_layout(title="Control inputs and rotor speeds (Fig. 5)", height=900)
    figs.append(("Control inputs", fig))
    if "P_diag" in a and np.isfinite(a["P_diag"]).any() and Xh is not None:
        E = Xh - X
        sig = np.sqrt(a["P_diag"])
        fig = make_subplots(rows=2, cols=3, shared_xaxes=True, subplot_titles=[
            f"{n} error [{ERROR_UNITS[c][1]}]" for n, c in zip(
                ("x", "y", "z", "ẋ", "ẏ", "ż"), (0, 2, 4, 1, 3, 5), strict=True)])
        for k, c in enumerate((0, 2, 4, 1, 3, 5)):
            r, col = k // 3 + 1, k % 3 + 1
            scale = ERROR_UNITS[c][0]
            tt, hi = _thin(t, 3 * sig[:, c] * scale)
            fig.add_trace(go.Scatter(x=tt, y=hi, line={"width": 0}, showlegend=False,
                                     hoverinfo="skip"), r, col)
            fig.add_trace(go.Scatter(x=tt, y=-hi,
                                     fill="tonexty", fillcolor="rgba(146,197,222,0.5)",
                                     line={"width": 0}, name="±3σ", showlegend=k == 0), r, col)
            te, ye = _thin(t, E[:, c] * scale)
            fig.add_trace(go.Scatter(x=te, y=ye, name="X̂ − X", line={"color": "#b2182b", "width": 1},
                                     showlegend=k == 0), r, col)
        fig.update_layout(title="EKF estimation error with its ±3σ band", height=560)
        figs.append(("Estimation", fig))
    figs.append(("3-D flight", _flight_3d(a)))
    return figs


def _flight_3d(a: dict[str, np.ndarray]) -> Any:
    """The reference and flown paths, and the vehicle (two arms and its thrust axis, scaled
    to the path) animated along the flown path at its recorded attitude."""
    import plotly.graph_objects as go

    from quadsmc.frames import pose_from_state

    X, R = a["X"], a["reference"]
    n = X.shape[0]
    step = max(1, n // 3000)
    span = float(np.nanmax(np.ptp(X[:, 0:6:2], axis=0))) if n else 1.0
    arm = 0.06 * max(span, 0.5)

    def body(i: int) -> tuple[list[float | None], ...]:
        pos, _, Rb, _ = pose_from_state(X[i])
        pts: list[list[float | None]] = [[], [], []]
        d = np.sqrt(0.5)
        for seg in (((d, d, 0.0), (-d, -d, 0.0)), ((d, -d, 0.0), (-d, d, 0.0)),
                    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.8))):
            for p in seg:
                w = pos + arm * (Rb @ np.array(p))
                for k in range(3):
                    pts[k].append(float(w[k]))
            for k in range(3):
                pts[k].append(None)
        return tuple(pts)

    frames_at = np.linspace(0, n - 1, min(120, n)).astype(int) if n else np.array([], int)
    t = np.asarray(a["t"], float)
    bx, by, bz = body(int(frames_at[0])) if n else ([], [], [])
    fig = go.Figure(
        data=[go.Scatter3d(x=R[::step, 0], y=R[::step, 2], z=R[::step, 4], mode="lines",
                           name="reference", line={"color": "black", "dash": "dash", "width": 3}),
              go.Scatter3d(x=X[::step, 0], y=X[::step, 2], z=X[::step, 4], mode="lines",
                           name="flown", line={"color": "#1f5fa8", "width": 4}),
              go.Scatter3d(x=bx, y=by, z=bz, mode="lines", name="vehicle (arms, thrust axis)",
                           line={"color": "#d95f02", "width": 7})],
        frames=[go.Frame(data=[go.Scatter3d(x=f[0], y=f[1], z=f[2])], traces=[2], name=f"{t[i]:.2f}")
                for i in frames_at for f in [body(int(i))]])
    fig.update_layout(
        title="3-D flight: drag to rotate; play to fly the vehicle along its path",
        height=650, scene={"xaxis_title": "x [m]", "yaxis_title": "y [m]", "zaxis_title": "z [m]",
                           "aspectmode": "data"},
        updatemenus=[{"type": "buttons", "showactive": False, "x": 0.02, "y": 0.02,
                      "buttons": [{"label": "play", "method": "animate",
                                   "args": [None, {"frame": {"duration": 60, "redraw": True},
                                                   "fromcurrent": True}]},
                                  {"label": "pause", "method": "animate",
                                   "args": [[None], {"frame": {"duration": 0}, "mode": "immediate"}]}]}],
        sliders=[{"currentvalue": {"prefix": "t = ", "suffix": " s"}, "pad": {"t": 30},
                  "steps": [{"label": fr.name, "method": "animate",
                             "args": [[fr.name], {"mode": "immediate", "frame": {"duration": 0,
                                                                                 "redraw": True}}]}
                            for fr in fig.frames]}])
    return fig


def _read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _batch_figures(rows: list[dict[str, str]], fields: list[str], group: str | None
                   ) -> list[tuple[str, Any]]:
    import plotly.graph_objects as go

    from quadsmc.plots.style import metric_label

    def num(r: dict[str, str], k: str) -> float:
        try:
            return float(r.get(k) or "nan")
        except ValueError:
            return float("nan")

    ok = [r for r in rows if r.get("failed", "False") not in ("True", "true", "1")]
    figs = []
    keys = [k for k in ("position_rmse_m", "velocity_estimate_rmse_mps",
                        "thrust_total_variation_N_per_s", "max_tilt_rad") if rows and k in rows[0]]
    for k in keys:
        label, scale = metric_label(k)
        fig = go.Figure()
        groups = sorted({r[group] for r in ok}) if group else [None]
        for g in groups:
            vals = [num(r, k) * scale for r in ok if group is None or r[group] == g]
            if group:
                fig.add_trace(go.Box(y=vals, name=str(g), boxpoints="outliers"))
            else:
                fig.add_trace(go.Histogram(x=vals, name=label, nbinsx=50))
        fig.update_layout(title=f"{label}: {len(ok)} of {len(rows)} flights stayed in the envelope",
                          xaxis_title=None if group else label, yaxis_title=label if group else
                          "flights", height=420, showlegend=False)
        figs.append((label, fig))
    for f in fields:
        label, scale = metric_label("position_rmse_m")
        fig = go.Figure(go.Scatter(x=[num(r, f) for r in ok], y=[num(r, "position_rmse_m") * scale
                                                                  for r in ok],
                                   mode="markers", marker={"size": 5, "opacity": 0.6}))
        fig.update_layout(title=f"position RMSE against the drawn {f}", xaxis_title=f,
                          yaxis_title=label, height=420)
        figs.append((f, fig))
    return figs


def _table(pairs: list[tuple[str, str]]) -> str:
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in pairs)
    return f"<table class='metrics'>{rows}</table>"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else str(v)


def build(folder: str | Path) -> str:
    """The report page of a results folder, as HTML text."""
    import plotly.io as pio
    from plotly.offline import get_plotlyjs

    folder = Path(folder)
    if not folder.is_dir():
        raise ReportError(f"{folder}: not a folder (expected a results folder quadsmc wrote)")
    title = folder.name
    intro: list[str] = []
    if (folder / "metrics.json").is_file():
        metrics = json.loads((folder / "metrics.json").read_text())
        figs = _flight_figures(_series(folder), metrics)
        intro.append(_table([(k, _fmt(v)) for k, v in metrics.items()
                             if not isinstance(v, dict | list)]))
        kind = "flight"
    elif (folder / "runs.csv").is_file() or (folder / "flights.csv").is_file():
        summary = json.loads((folder / "summary.json").read_text()) if \
            (folder / "summary.json").is_file() else {}
        if (folder / "runs.csv").is_file():
            rows = _read_rows(folder / "runs.csv")
            fields = [v["field"] for v in summary.get("variations", [])]
            figs = _batch_figures(rows, fields, None)
            stats = summary.get("metrics", {})
            intro.append(_table([("flights", _fmt(summary.get("runs"))),
                                 ("failed", _fmt(summary.get("failures")))]
                                + [(f"{k} (mean / p50 / p95)", " / ".join(
                                    _fmt(s.get(q)) for q in ("mean", "p50", "p95")))
                                   for k, s in stats.items()]))
            kind = "Monte Carlo"
        else:
            rows = _read_rows(folder / "flights.csv")
            group = "combination" if rows and "combination" in rows[0] else None
            if group is None and rows and {"controller", "estimator"} <= set(rows[0]):
                for r in rows:
                    r["combination"] = f"{r['controller']} + {r['estimator']}"
                group = "combination"
            figs = _batch_figures(rows, [], group)
            if (folder / "summary.md").is_file():
                intro.append(f"<pre>{html.escape((folder / 'summary.md').read_text())}</pre>")
            kind = "compare"
    else:
        raise ReportError(f"{folder}: neither a flight (metrics.json), a Monte Carlo (runs.csv) "
                          "nor a compare (flights.csv) results folder")
    if (folder / "scenario.toml").is_file():
        intro.append("<details><summary>scenario.toml</summary><pre>"
                     f"{html.escape((folder / 'scenario.toml').read_text())}</pre></details>")
    parts = ["<section>" + pio.to_html(fig, include_plotlyjs=False, full_html=False, auto_play=False,
                           div_id=f"plot{i}") + "</section>"
             for i, (_, fig) in enumerate(figs)]
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'>"
            f"<title>quadsmc report: {html.escape(title)}</title>"
            "<style>body{font-family:sans-serif;margin:1.5em;max-width:1200px}"
            "table.metrics{border-collapse:collapse;font-size:0.9em}"
            "table.metrics th,table.metrics td{border:1px solid #ccc;padding:2px 8px;text-align:left}"
            "pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}</style>"
            f"<script>{get_plotlyjs()}</script></head><body>"
            f"<h1>quadsmc {kind} report: {html.escape(title)}</h1>"
            + "".join(intro) + "".join(parts) + "</body></html>")


def write_report(folder: str | Path, out: str | Path | None = None) -> Path:
    """Write the report page (default DIR/report.html, written under a temporary name and
    renamed, so that a reader never sees half a page); returns its path."""
    import os

    folder = Path(folder)
    text = build(folder)
    path = Path(out) if out is not None else folder / REPORT
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
