"""Side by side: every controller x estimator combination on the same seeds and draws.

`quadsmc compare SCENARIO --controllers smc,pid,... --estimators ekf,ukf,... --runs N` flies
each combination on the compiled engine with identical flight seeds and `--vary` draws (the
plan of montecarlo.py, made once), and writes

    flights.csv   one row per flight: combination, run, seed, drawn values, metrics, compute time
    summary.json  per combination: success rate, percentiles of each metric, failure reasons
    summary.md    the table, and the gains the fair rule gave each baseline
    figures/      position error against time for every controller on one seed, the RMSE
                  distributions, and the chattering (commanded thrust, and its total variation)

Fairness: the scenario's controller section is the SMC every baseline is matched to (its
bounds, command filter and linearised closed-loop poles: control/fair.py); the scenario's
estimator section gives every estimator its settings (the fields each kind has).
"""

from __future__ import annotations

import contextlib
import csv
import functools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.components import available
from quadsmc.control.smc import SMCSpec
from quadsmc.montecarlo import (
    Variation,
    compute_us_per_step,
    fly_journaled,
    plan,
    plan_digest,
    summarize,
)
from quadsmc.scenario import Scenario, ScenarioError, apply_overrides, validate_scenario

DEFAULT_CONTROLLERS = ("smc", "pid", "lqr", "se3", "backstepping", "fl", "sta")
DEFAULT_ESTIMATORS = ("ekf", "ukf", "true_state")
TABLE_METRICS = (("position_rmse_m", "RMSE p50 / p95 [cm]", 100.0),
                 ("yaw_rmse_rad", "yaw RMSE p50 [mrad]", 1000.0),
                 ("max_tilt_rad", "max tilt p50 [rad]", 1.0),
                 ("thrust_total_variation_N_per_s", "thrust TV p50 [N/s]", 1.0),
                 ("torque_rms_radps2", "torque RMS p50 [rad/s^2]", 1.0),
                 ("rotor_saturation_fraction", "saturated p50 [%]", 100.0))


@dataclass(frozen=True)
class Combination:
    controller: str
    estimator: str
    scenario: Scenario

    @property
    def label(self) -> str:
        return f"{self.controller} + {self.estimator}"


def parse_kinds(text: str, group: str) -> list[str]:
    """'smc,pid' -> ['smc', 'pid'], each checked against the kinds (or an import path)."""
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    if not kinds:
        raise ScenarioError(f"--{group}s: give at least one kind")
    if len(set(kinds)) != len(kinds):
        raise ScenarioError(f"--{group}s: a kind is listed twice")
    known = available(group)
    for k in kinds:
        if k not in known and ":" not in k and not k.endswith(".py"):
            raise ScenarioError(f"--{group}s: unknown kind {k!r} (kinds: {', '.join(known)}; "
                                "or 'package.module:Name')")
    return kinds


def combinations(base: Scenario, controllers: list[str], estimators: list[str]) -> list[Combination]:
    """The scenario of each combination: the base with its controller and estimator replaced."""
    data = base.to_dict()
    smc = base.controller if isinstance(base.controller, SMCSpec) else SMCSpec()
    smc_data = smc.model_dump(mode="python", by_alias=True)
    est_data = {k: v for k, v in data["estimator"].items() if k != "kind"}
    out = []
    for c in controllers:
        if c == "smc":
            ctrl = smc_data
        elif c in available("controller"):
            ctrl = {"kind": c, "match": smc_data}
        else:
            ctrl = {"kind": c}
        for e in estimators:
            probe = validate_scenario({**data, "controller": ctrl, "estimator": {"kind": e}})
            fields = set(type(probe.estimator).model_fields)
            est = {"kind": e, **{k: v for k, v in est_data.items() if k in fields}}
            out.append(Combination(c, e, validate_scenario({**data, "controller": ctrl, "estimator": est})))
    return out


def fair_gains(combos: list[Combination]) -> dict[str, dict[str, list[float]]]:
    """Each controller's gains as its record holds them (the fair rule's, unless given): its
    vectors of one entry per channel (6) or per axis (3, SE(3)'s)."""
    from quadsmc.sim import build_controller

    out: dict[str, dict[str, list[float]]] = {}
    for cb in combos:
        if cb.controller in out:
            continue
        cfg = build_controller(cb.scenario).cfg
        out[cb.controller] = {k: np.asarray(v).round(6).tolist() for k, v in cfg._asdict().items()
                              if isinstance(v, np.ndarray) and v.ndim == 1 and v.size in (3, 6)
                              and k not in ("lam",)}
        if cb.controller == "lqr":
            out[cb.controller]["K_row_tau_theta"] = np.asarray(cfg.K[2]).round(4).tolist()
    return out


def run_compare(base: Scenario, controllers: list[str], estimators: list[str], runs: int,
                variations: list[Variation], workers: int | None = None,
                progress: Callable[[int, int], None] | None = None,
                notice: Callable[[str], None] | None = None,
                batch: Callable[..., Any] | None = None,
                journal: Callable[[str, str], Any] | None = None, fresh: bool = False,
                say: Callable[[str], None] | None = None, tier: str = "auto",
                ahead: bool | None = None) -> dict[str, Any]:
    """Fly every combination on the same plan; returns rows, per-combination summaries (with
    the engine tier that flew it: its compute time depends on it), the one-seed time series
    for the figures, and the gains. `notice`: told before the engine compiles. `batch`: how to
    fly a batch (simulate_batch's signature; default simulate_batch with `workers` threads,
    or engine.distributed.simulate_distributed on a cluster). `journal(label, digest)`: the
    montecarlo.Journal of a combination, whose flights land in it and are not flown again by a
    rerun (unless `fresh`; `say` is told what is resumed). `tier`: simulate_batch's. `ahead`
    (default: unless `batch` flies on a cluster, i.e. has `remote` set; never with tier
    "generic"): the combinations' kernels compiled by child processes while the combinations
    before them fly (engine.batch.CompileAhead), instead of each between two combinations, a
    core idle."""
    from quadsmc.engine import simulate_batch, simulate_fast
    from quadsmc.engine.batch import CompileAhead, batch_job

    seeds, values, overrides = plan(base, runs, variations)
    combos = combinations(base, controllers, estimators)
    total = runs * len(combos)
    done = 0
    rows: list[dict[str, Any]] = []
    summaries: dict[str, Any] = {}
    series: dict[str, dict[str, np.ndarray]] = {}
    if ahead is None:  # a cluster's workers compile their own
        ahead = not getattr(batch, "remote", False)
    with contextlib.ExitStack() as stack:
        compiler = None
        if ahead and tier != "generic":
            compiler = stack.enter_context(CompileAhead(
                [batch_job(cb.scenario, overrides, tier, _figure_flight(cb, overrides, estimators))
                 for cb in combos]))
        for index, cb in enumerate(combos):
            if compiler is not None:
                if notice is not None and compiler.pending(index):
                    notice(f"waiting for the kernels of {cb.label}, compiling beside the flights")
                compiler.wait(index)
            def tick(d: int, n: int, offset: int = done) -> None:
                if progress is not None:
                    progress(offset + d, total)

            fly = batch or functools.partial(simulate_batch, workers=workers)
            if journal is not None:
                flown, _ = fly_journaled(fly, journal(cb.label, plan_digest(cb.scenario, variations)),
                                         cb.scenario, overrides, fresh, say, tier=tier, progress=tick,
                                         notice=notice)
            else:
                flown = fly(cb.scenario, overrides, progress=tick, notice=notice, tier=tier)
            done += runs
            for i, r in enumerate(flown.rows):
                drawn = {v.field: float(values[i, j]) for j, v in enumerate(variations)}
                rows.append({"controller": cb.controller, "estimator": cb.estimator, "run": i,
                             "seed": seeds[i], **drawn,
                             **r, "compute_us_per_step": flown.seconds[i] / cb.scenario.n_steps * 1e6})
            s = summarize(flown.rows)
            s["compute_us_per_step_median"] = compute_us_per_step(flown.seconds, cb.scenario.n_steps)
            s["engine"] = max(set(flown.engines), key=flown.engines.count) if flown.engines else ""
            summaries[cb.label] = s
            first = _figure_flight(cb, overrides, estimators)
            if first is not None:
                res = simulate_fast(first)
                series[cb.controller] = {k: res.arrays[k] for k in ("t", "X", "reference", "U_cmd")}
    return {"rows": rows, "summaries": summaries, "series": series, "gains": fair_gains(combos),
            "combinations": [(cb.controller, cb.estimator) for cb in combos], "runs": runs,
            "seeds": seeds}


def _figure_flight(cb: Combination, overrides: list[list[str]], estimators: list[str]
                   ) -> Scenario | None:
    """The flight a combination flies alone for the figures (one seed of every controller,
    with the first estimator), or None."""
    if cb.estimator != estimators[0]:
        return None
    return validate_scenario(apply_overrides(cb.scenario.to_dict(), overrides[0]))


def _fmt(s: dict[str, Any], key: str, scale: float, p95: bool = False) -> str:
    m = s["metrics"].get(key)
    if not m:
        return "-"
    v = f"{m['p50'] * scale:.3g}"
    return f"{v} / {m['p95'] * scale:.3g}" if p95 else v


def summary_markdown(base: Scenario, result: dict[str, Any]) -> str:
    runs = result["runs"]
    lines = [f"# compare: {base.name}, {runs} flights per combination", "",
             f"Every combination flew the same {runs} seeds (base seed {base.simulation.seed}); "
             "success = stayed in the flight envelope.", "",
             "| controller + estimator | success | " + " | ".join(t for _, t, _ in TABLE_METRICS)
             + " | compute [us/step] (engine tier) |",
             "|---" * (3 + len(TABLE_METRICS)) + "|"]
    for label, s in result["summaries"].items():
        ok = 100.0 * (s["runs"] - s["failures"]) / s["runs"]
        cells = [_fmt(s, k, sc, p95=(k == "position_rmse_m")) for k, _, sc in TABLE_METRICS]
        tier = s.get("engine", "").split(" ")[0]
        lines.append(f"| {label} | {ok:.1f}% | " + " | ".join(cells)
                     + f" | {s['compute_us_per_step_median']:.1f}{' (' + tier + ')' if tier else ''} |")
    lines += ["", "Percentiles are over the flights that succeeded. Gains (the fair rule of "
              "control/fair.py unless the scenario gives them; channels x, y, z, psi, theta, phi; "
              "SE(3)'s kx, kv per world axis x, y, z and kr, kw per body axis x, y, z):", ""]
    for c, g in result["gains"].items():
        lines.append(f"- {c}: " + "; ".join(f"{k} = {v}" for k, v in g.items()))
    return "\n".join(lines) + "\n"


def write_flights_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    from quadsmc.montecarlo import _scalar_metrics

    flat = [_scalar_metrics(r) for r in rows]
    keys: list[str] = []
    for r in flat:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in flat:
            w.writerow(["" if r.get(k) is None else r.get(k) for k in keys])


def _mark_empty(ax: Any, data: list[np.ndarray]) -> None:
    """Say why a box plot's column is empty: none of its flights succeeded."""
    for i, a in enumerate(data):
        if not np.isfinite(a).any():
            ax.text(i + 1, 0.5, "no flight\nsucceeded", transform=ax.get_xaxis_transform(),
                    ha="center", va="center", fontsize=7, color="C3", rotation=90)


def write_figures(folder: Path, base: Scenario, result: dict[str, Any]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    ser = result["series"]
    styles = ("-", "--", "-.", ":")
    duration = base.simulation.duration
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for d in base.disturbances:  # shade when each disturbance acts
        start = getattr(d, "start", 0.0)
        end = min(start + getattr(d, "duration", math.inf), duration)
        if start < duration:
            ax.axvspan(start, end, color="0.85", zorder=0)
    for i, (c, s) in enumerate(ser.items()):
        err = np.linalg.norm(s["X"][:, 0:6:2] - s["reference"][:, 0:6:2], axis=1) * 100.0
        ax.semilogy(s["t"], np.maximum(err, 1e-4), color=f"C{i}", ls=styles[i % 4], lw=1.0, label=c)
    ax.set_xlabel(r"$t$ [s]")
    ax.set_ylabel(r"$\|p - p_{ref}\|$ [cm]")
    est = result["combinations"][0][1]
    ax.set_title(f"{base.name}: position error of flight 0, estimator {est} "
                 "(grey: disturbances acting)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(ncol=min(len(ser), 7), fontsize=8)
    fig.tight_layout()
    paths.append(folder / "position_error.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    labels = list(result["summaries"])
    data = []
    for c, e in result["combinations"]:
        a = np.array([r["position_rmse_m"] for r in result["rows"] if r["controller"] == c
                      and r["estimator"] == e and not r["failed"] and r["position_rmse_m"] is not None])
        data.append(a[np.isfinite(a)] * 100.0 if a.size else np.array([np.nan]))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(labels)), 4.5))
    ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, ha="right", fontsize=8)
    ax.set_yscale("log")
    _mark_empty(ax, data)
    ax.set_ylabel("position RMSE [cm] (whiskers: p5, p95)")
    ax.set_title(f"{base.name}: {result['runs']} flights per combination")
    ax.grid(alpha=0.3, axis="y", which="both")
    fig.tight_layout()
    paths.append(folder / "rmse_distributions.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    t0 = 0.5 * duration
    t1 = min(t0 + 0.25, duration)
    for i, (c, s) in enumerate(ser.items()):
        keep = (s["t"] >= t0) & (s["t"] <= t1)
        axes[0].plot(s["t"][keep], s["U_cmd"][keep, 0], color=f"C{i}", ls=styles[i % 4], lw=0.9,
                     label=c)
    axes[0].set_xlabel(r"$t$ [s]")
    axes[0].set_ylabel(r"commanded thrust $u$ [N]")
    axes[0].set_title(f"commanded thrust, flight 0, {t1 - t0:.2g} s mid-flight")
    axes[0].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    tv = []
    for c, e in result["combinations"]:
        a = np.array([r["thrust_total_variation_N_per_s"] for r in result["rows"]
                      if r["controller"] == c and r["estimator"] == e and not r["failed"]])
        tv.append(a if a.size else np.array([np.nan]))
    axes[1].boxplot(tv, whis=(5, 95), showfliers=False)
    _mark_empty(axes[1], tv)
    axes[1].set_xticks(range(1, len(labels) + 1), labels, rotation=45, ha="right", fontsize=8)
    axes[1].set_yscale("log")
    axes[1].set_ylabel(r"thrust total variation [N/s]")
    axes[1].set_title("chattering")
    axes[1].grid(alpha=0.3, axis="y", which="both")
    fig.tight_layout()
    paths.append(folder / "chattering.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def write_outputs(folder: Path, base: Scenario, result: dict[str, Any]) -> None:
    from quadsmc.results import json_safe

    write_flights_csv(folder / "flights.csv", result["rows"])
    summary = {"scenario": base.name, "runs": result["runs"], "base_seed": base.simulation.seed,
               "combinations": result["summaries"], "gains": result["gains"]}
    (folder / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    (folder / "summary.md").write_text(summary_markdown(base, result))
    (folder / "scenario.toml").write_text(base.to_toml())
    (folder / "figures").mkdir()
    write_figures(folder / "figures", base, result)

