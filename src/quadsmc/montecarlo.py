"""Monte Carlo over a scenario: seeds and distributions on numeric fields, run on the engine.

`--vary FIELD=DIST` with DIST one of
    uniform(a, b)      normal(mu, sigma)      choice(v1, v2, ...)
on any numeric scenario field (`vehicle.m`, `controller.k.0`, `disturbances.0.force.1`, ...).
All draws come from the scenario's seed: the variation values from one stream, each flight's
own seed from `engine.flight_seeds`, so the same command gives the same numbers.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.scenario import Scenario, ScenarioError, apply_overrides, validate_scenario

_DIST = re.compile(r"^\s*(uniform|normal|choice)\s*\((.*)\)\s*$")
SUMMARY_PERCENTILES = (5, 25, 50, 75, 95)


@dataclass(frozen=True)
class Variation:
    """One --vary: a scenario field and the distribution its values are drawn from."""

    field: str
    kind: str
    args: tuple[float, ...]

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "uniform":
            return rng.uniform(self.args[0], self.args[1], n)
        if self.kind == "normal":
            return rng.normal(self.args[0], self.args[1], n)
        return np.asarray(self.args, dtype=float)[rng.integers(0, len(self.args), n)]


def parse_variation(text: str) -> Variation:
    """'vehicle.m=uniform(0.4, 0.6)' -> Variation; one-line ScenarioError when malformed."""
    if "=" not in text:
        raise ScenarioError(f"--vary {text!r}: expected FIELD=DIST, e.g. vehicle.m=uniform(0.4,0.6)")
    fld, dist = (s.strip() for s in text.split("=", 1))
    m = _DIST.match(dist)
    if not fld or m is None:
        raise ScenarioError(f"--vary {text!r}: DIST must be uniform(a,b), normal(mu,sigma) or "
                            "choice(v1,v2,...)")
    kind = m.group(1)
    try:
        args = tuple(float(v) for v in tomllib.loads(f"v = [{m.group(2)}]")["v"])
    except (tomllib.TOMLDecodeError, TypeError, ValueError):
        raise ScenarioError(f"--vary {text!r}: arguments must be numbers") from None
    if not all(math.isfinite(a) for a in args):
        raise ScenarioError(f"--vary {text!r}: arguments must be finite")
    if kind in ("uniform", "normal") and len(args) != 2:
        raise ScenarioError(f"--vary {text!r}: {kind} takes two numbers")
    if kind == "uniform" and not args[0] < args[1]:
        raise ScenarioError(f"--vary {text!r}: uniform(a, b) needs a < b")
    if kind == "normal" and args[1] < 0:
        raise ScenarioError(f"--vary {text!r}: normal(mu, sigma) needs sigma >= 0")
    if kind == "choice" and not args:
        raise ScenarioError(f"--vary {text!r}: choice needs at least one value")
    return Variation(fld, kind, args)


def field_stream(seed: int, field: str) -> np.random.Generator:
    """The draws of one --vary field: a stream of its own, keyed by the base seed and the
    field's name, so that flight i's value depends on (seed, i, field) only: not on --runs
    (numpy's generators draw a sequence whose first n values do not depend on how many are
    asked for), nor on the other fields varied, nor on their order."""
    key = int.from_bytes(hashlib.sha256(field.encode()).digest()[:8], "little")
    return np.random.default_rng([seed, 0x5EED, key])


def plan(base: Scenario, runs: int, variations: list[Variation]) -> tuple[list[int], np.ndarray,
                                                                         list[list[str]]]:
    """Flight seeds, drawn values (runs x variations) and each flight's overrides.

    Every variation is applied once to the base before drawing, so an unknown or non-numeric
    field is reported at once.
    """
    from quadsmc.engine.batch import flight_seeds

    data = base.to_dict()
    for v in variations:
        if not isinstance(_lookup(data, v.field), int | float):
            raise ScenarioError(f"--vary {v.field}: not a numeric field of the scenario")
        validate_scenario(apply_overrides(data, [f"{v.field}={v.args[0]!r}"]))
    seeds = flight_seeds(base.simulation.seed, runs)
    values = np.column_stack([v.draw(field_stream(base.simulation.seed, v.field), runs)
                              for v in variations]) if variations else np.zeros((runs, 0))
    overrides = []
    for i in range(runs):
        ov = [f"simulation.seed={seeds[i]}"]
        for j, v in enumerate(variations):
            current = _lookup(data, v.field)
            val = int(round(values[i, j])) if isinstance(current, int) and not isinstance(
                current, bool) else float(values[i, j])
            ov.append(f"{v.field}={val!r}")
        overrides.append(ov)
    return seeds, values, overrides


def _lookup(data: Any, dotted: str) -> Any:
    node = data
    for k in dotted.split("."):
        if isinstance(node, list | tuple):
            try:
                node = node[int(k)]
            except (ValueError, IndexError):
                return None
        elif isinstance(node, dict) and k in node:
            node = node[k]
        else:
            return None
    return node


def _scalar_metrics(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in row.items():
        if isinstance(v, list | tuple):
            for i, x in enumerate(v):
                out[f"{k}_{i}"] = x
        else:
            out[k] = v
    return out


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean, std and percentiles of every numeric metric over the flights that did not fail,
    and the failure count with the reasons."""
    flat = [_scalar_metrics(r) for r in rows]
    ok = [r for r in flat if not r.get("failed")]
    stats: dict[str, Any] = {}
    keys = [k for k, v in flat[0].items() if isinstance(v, int | float) and not isinstance(v, bool)
            ] if flat else []
    for k in keys:
        a = np.array([r[k] for r in ok if r.get(k) is not None], dtype=float)
        a = a[np.isfinite(a)]
        if a.size == 0:
            continue
        stats[k] = {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
                    "min": float(a.min()), "max": float(a.max()),
                    **{f"p{q}": float(np.percentile(a, q)) for q in SUMMARY_PERCENTILES}}
    reasons: dict[str, int] = {}
    for r in flat:
        if r.get("failed"):
            reasons[str(r.get("failure_reason"))] = reasons.get(str(r.get("failure_reason")), 0) + 1
    return {"runs": len(rows), "failures": sum(reasons.values()), "failure_reasons": reasons,
            "metrics": stats}


def write_runs_csv(path: Path, seeds: list[int], values: np.ndarray, variations: list[Variation],
                   rows: list[dict[str, Any]]) -> None:
    flat = [_scalar_metrics(r) for r in rows]
    keys = list(flat[0]) if flat else []
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "seed", *[v.field for v in variations], *keys])
        for i, r in enumerate(flat):
            w.writerow([i, seeds[i], *[repr(float(x)) for x in values[i]],
                        *["" if r.get(k) is None else r.get(k) for k in keys]])


def compute_us_per_step(seconds: list[float], n_steps: int) -> float:
    """The median over flights of a flight's loop time per step [us] (the compute cost of a
    step, compilation and I/O excluded)."""
    return float(np.median(seconds)) / n_steps * 1e6 if seconds else float("nan")


def write_outputs(folder: Path, base: Scenario, seeds: list[int], values: np.ndarray,
                  variations: list[Variation], rows: list[dict[str, Any]],
                  seconds: list[float] | None = None,
                  figure_formats: tuple[str, ...] = ("png",)) -> None:
    """runs.csv, summary.json, scenario.toml (the base) and figures/ (histograms, and each drawn
    field's metrics against its values) in folder."""
    from quadsmc.results import json_safe

    write_runs_csv(folder / "runs.csv", seeds, values, variations, rows)
    summary = summarize(rows)
    if seconds:
        summary["compute_us_per_step_median"] = compute_us_per_step(seconds, base.n_steps)
    summary["variations"] = [{"field": v.field, "distribution": v.kind, "args": list(v.args)}
                             for v in variations]
    summary["base_seed"] = base.simulation.seed
    (folder / "summary.json").write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False)
                                         + "\n")
    (folder / "scenario.toml").write_text(base.to_toml())
    from quadsmc.plots.batch import against_draws, histograms
    from quadsmc.scenario import field_rows

    (folder / "figures").mkdir()
    histograms(folder / "figures", rows, figure_formats)
    units = []
    for v in variations:
        parts = v.field.split(".")
        field = ".".join(parts[:-1]) if parts[-1].isdigit() else v.field  # controller.k.0
        found = field_rows(base, field)
        units.append((v.field, found[0].unit if len(found) == 1 else ""))
    against_draws(folder / "figures", rows, values, units, figure_formats)


JOURNAL = ".journal"  # inside --out while a batch flies: plan.json and flights.jsonl


def plan_digest(base: Scenario, variations: list[Variation]) -> str:
    """What decides every flight of a Monte Carlo batch but not how many there are: the
    resolved base scenario (its seed included) and the variations."""
    blob = json.dumps({"scenario": base.to_toml(),
                       "variations": [[v.field, v.kind, list(v.args)] for v in variations]})
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


class Journal:
    """The flights of a batch as they land, one JSON line each, appended to
    OUT/.journal/flights.jsonl (flushed per line: a killed process loses at most the line it
    was writing, which is ignored on reading). A rerun of the same plan reads it back and flies
    only what is missing; a different plan starts a new journal."""

    def __init__(self, out: Path, digest: str, name: str = "", marker: bool = True) -> None:
        # marker: mark `out` as a quadsmc results folder (not for a document's cells folder,
        # which quadsmc never replaces as a whole)
        self.out, self.digest, self.marker = Path(out), digest, marker
        # one journal per batch of a command (compare flies one batch per combination)
        self.folder = self.out / JOURNAL / re.sub(r"[^A-Za-z0-9_.-]+", "_", name) if name \
            else self.out / JOURNAL
        self.fh: Any = None
        self.appended = 0

    def load(self) -> dict[int, tuple[dict[str, Any], float, str]]:
        """The flights already flown for this plan (index -> (row, seconds, engine))."""
        try:
            plan_ = json.loads((self.folder / "plan.json").read_text())
            lines = (self.folder / "flights.jsonl").read_text().splitlines()
        except (OSError, ValueError):
            return {}
        if plan_.get("digest") != self.digest:
            return {}
        done = {}
        for line in lines:
            try:
                rec = json.loads(line)
                done[int(rec["i"])] = (rec["row"], float(rec["seconds"]), str(rec["engine"]))
            except (ValueError, KeyError, TypeError):
                continue  # the torn last line of a killed run
        return done

    def open(self, keep: bool) -> None:
        """Start appending (keep: after the flights load() returned; else a new journal)."""
        from quadsmc.results import MARKER

        self.folder.mkdir(parents=True, exist_ok=True)
        if self.marker:
            (self.out / MARKER).write_text("a quadsmc results folder: quadsmc may replace it\n")
        if not keep:
            (self.folder / "flights.jsonl").unlink(missing_ok=True)
        tmp = self.folder / f".plan.{os.getpid()}.tmp"
        tmp.write_text(json.dumps({"digest": self.digest}))
        os.replace(tmp, self.folder / "plan.json")
        self.fh = open(self.folder / "flights.jsonl", "a")

    def append(self, i: int, row: dict[str, Any], seconds: float, engine: str) -> None:
        self.fh.write(json.dumps({"i": i, "row": row, "seconds": seconds, "engine": engine}) + "\n")
        self.fh.flush()
        self.appended += 1

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()
            self.fh = None


def fly_journaled(fly: Any, journal: Journal, base: Scenario, overrides: list[list[str]],
                  fresh: bool = False, say: Any = None, tier: str = "auto", **kw: Any) -> Any:
    """`fly(base, overrides, done=, on_row=, tier=, **kw)` (simulate_batch's signature) with
    the flights `journal` already holds taken as flown (unless `fresh`) and each new one
    appended as it lands. A resumed batch flies on the tier its journaled flights flew, so that
    every row is the one an uninterrupted run gives (`tier`: a new batch's, "auto", "prefer"
    or "generic"). `say(line)` is told what is resumed."""
    runs = len(overrides)
    done = {} if fresh else {i: v for i, v in journal.load().items() if i < runs}
    journal.open(keep=bool(done))
    if done and say is not None:
        say(f"resuming: {len(done)} of {runs} flights already flown in {journal.out} "
            "(--fresh flies them again)")
    engines = {e for _, _, e in done.values()}
    # a flight flown in lanes or on the generated kernel: the batch chose that tier (its other
    # flights fall back to the generic tier by themselves, as they did)
    if done:
        tier = "prefer" if engines & {"lanes", "generated"} else "generic"
    try:
        return fly(base, overrides, done=done, on_row=journal.append, tier=tier, **kw), len(done)
    finally:
        journal.close()
