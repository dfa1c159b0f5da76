"""Monte Carlo robustness tables: success rate and position-RMSE percentiles against wind
strength, mass error and outlier rate, for each switching function, with and without
disturbance estimation, on both plants. `quadsmc robustness` writes docs/robustness.md and
its figures.

Each factor is swept with the other two at their nominal level (3 m/s mean wind with Dryden
turbulence, 20% mass error, 1% of position fixes 1 m off: the `robust_rigid` headline). Every
cell is `runs` flights of the `robust_rigid` scenario shortened to `duration`, each with its
own seed (flight_seeds of the base seed) and the cell's settings; the same command gives the
same tables. The rows are the paper's EKF on both plants for every switching function, with and
without disturbance estimation, plus the rotated-thrust EKF on the rigid body. An ablation then
goes from the paper scenario's estimator and controller settings to robust_rigid's, one
departure at a time.

A finished cell is kept as one JSON file named by a digest of everything that decides its
numbers (the cell's resolved scenario, the flight count, the seed and the engine's kernel
sources), in a `cells` folder beside the markdown (docs/robustness/cells for the shipped
document, which is committed with it). A run that is interrupted, even on another machine,
resumes where it stopped; a re-run with nothing changed only re-renders; a change to a kernel
flies everything again. After a complete run the folder holds exactly that run's cells.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import shutil
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadsmc.engine import flight_seeds, simulate_batch
from quadsmc.montecarlo import JOURNAL, Journal, fly_journaled
from quadsmc.scenario import Scenario, load_scenario

FACTORS: dict[str, tuple[str, list[float], Callable[[float], list[str]]]] = {
    "wind": ("mean wind [m/s] (+ Dryden)", [0.0, 3.0, 10.0],
             lambda v: [f"wind.mean=[{v}, 0.0, 0.0]", f"wind.dryden.enabled={'true' if v else 'false'}"]),
    "mass": ("mass error [%]", [0.0, 20.0, 60.0],
             lambda v: [f"plant.mass_scale={1 + v / 100}"]),
    "outliers": ("position outliers [% of fixes]", [0.0, 1.0, 20.0],
                 lambda v: [f"sensors.faults.outlier_fraction={v / 100}"]),
}
NOMINAL = {"wind": 3.0, "mass": 20.0, "outliers": 1.0}
PLANTS = ("paper", "rigid_body")
SWITCHING = ("sign", "sat", "tanh")
# Table rows: (plant, switching, DE, the EKF's process model). The paper's EKF everywhere; the
# rotated-thrust EKF (not in the paper) on the rigid body, whose thrust it models, with sat.
ROWS: tuple[tuple[str, str, bool, str], ...] = (
    *((plant, sw, de, "paper") for plant in PLANTS for sw in SWITCHING for de in (False, True)),
    ("rigid_body", "sat", False, "rotated_thrust"), ("rigid_body", "sat", True, "rotated_thrust"),
)
PERCENTILES = (5, 25, 50, 75, 95)
TRACKING_CM = (1, 2, 5, 10, 20, 50)
CellKey = tuple[str, float, str, str, bool, str]  # factor, level, plant, switching, DE, process model


@dataclass(frozen=True)
class Cell:
    """One cell's flights reduced: success rate, RMSE percentiles [cm] over the flights that
    succeeded (NaN if none did), mean rejected fixes per flight, failure reasons counted."""

    runs: int
    success: float
    rmse_cm: dict[str, float]  # "p5" ... "p95", "mean"
    rejected: float
    failures: dict[str, int]
    seconds: float
    # the share of all flights that stayed in the envelope with a position RMSE of at most
    # B cm, for B in TRACKING_CM (keys str(B)); empty in cells stored before it was kept
    tracking: dict[str, float] = field(default_factory=dict)

    @property
    def p50_cm(self) -> float:
        return self.rmse_cm["p50"]

    @property
    def p95_cm(self) -> float:
        return self.rmse_cm["p95"]


def _config_overrides(plant: str, switching: str, de: bool, process_model: str = "paper") -> list[str]:
    return [f"plant.kind='{plant}'", f"controller.switching='{switching}'",
            f"estimator.estimate_disturbances={'true' if de else 'false'}",
            f"estimator.process_model='{process_model}'",
            f"controller.yaw_compensation={'true' if plant == 'rigid_body' else 'false'}"]


def settle_time(duration: float) -> float:
    """The position RMSE counts from here: 2 s (the headline's), or a third of a short flight."""
    return min(2.0, duration / 3)


def cell_scenario(settings: list[str], duration: float) -> Scenario:
    """robust_rigid shortened to `duration`, its scripted gust removed, with `settings`;
    without the NEES (metrics.nees = false), which a cell does not report: the factor of P
    that computes it is about a tenth of the batch kernel's step on the paper plant (a sixth
    as a Cholesky factor)."""
    return load_scenario("robust_rigid", [f"simulation.duration={duration}",
                                          f"metrics.settle_time={settle_time(duration)}",
                                          "metrics.nees=false", "disturbances=[]", *settings])


def reduce_rows(rows: list[dict], seconds: float = 0.0) -> Cell:
    """A cell from the metrics rows of its flights."""
    ok = [r for r in rows if not r["failed"]]
    rmse = np.array([r["position_rmse_m"] for r in ok], dtype=float) * 100
    stats = {f"p{q}": float(np.percentile(rmse, q)) if rmse.size else math.nan for q in PERCENTILES}
    stats["mean"] = math.fsum(rmse) / rmse.size if rmse.size else math.nan
    reasons = Counter(str(r["failure_reason"]).split(" (")[0] for r in rows if r["failed"])
    tracking = {str(b): int(np.count_nonzero(rmse <= b)) / len(rows) for b in TRACKING_CM}
    return Cell(runs=len(rows), success=len(ok) / len(rows), rmse_cm=stats,
                rejected=math.fsum(float(r["measurements_rejected"]) for r in rows) / len(rows),
                failures=dict(sorted(reasons.items())), seconds=seconds, tracking=tracking)


BatchFn = Callable[..., Any]  # simulate_batch's signature (or engine.distributed's, on a cluster)


# The cells at zero wind and at no outliers fly the batch kernel of the cells with them
# (simulate_batch's keep: the same numbers to the bit): 46 kernels to compile become 18.
KEEP = frozenset({"outliers", "wind"})


def run_cell(settings: list[str], runs: int, duration: float, seed: int,
             batch: BatchFn | None = None) -> Cell:
    """Fly one cell: `runs` seeded flights of `cell_scenario(settings, duration)` (`batch`: how
    to fly them; default simulate_batch on this machine), with KEEP."""
    t = time.perf_counter()
    flown = (batch or simulate_batch)(cell_scenario(settings, duration),
                                      [[f"simulation.seed={s}"] for s in flight_seeds(seed, runs)],
                                      keep=KEEP)
    return reduce_rows(flown.rows, time.perf_counter() - t)


def cells_folder(markdown: Path) -> Path:
    """Where the cells of a document go: `cells` in the folder of its figures."""
    return markdown.with_suffix("") / "cells"


def _engine_version() -> str:
    """What a cell's numbers depend on besides its settings: the kernels' digest (the compiled
    engine's cache folder) and the code that draws, flies in lanes and reduces the flights."""
    import hashlib
    from importlib import import_module

    from quadsmc.engine.jit import cache_dir

    h = hashlib.sha256(cache_dir().name.encode())  # numba-<digest of numba and every kernel>
    for mod in ("quadsmc.sim", "quadsmc.metrics", "quadsmc.engine.generate", "quadsmc.engine.lower",
                "quadsmc.engine.trace", "quadsmc.engine.lanes", "quadsmc.engine.vmath",
                "quadsmc.engine.native"):
        h.update(Path(import_module(mod).__file__).read_bytes())
    return f"{cache_dir().name}+{h.hexdigest()[:12]}"


def cache_folder() -> Path:
    from quadsmc.engine.jit import cache_dir

    return cache_dir().parent / "robustness"


def _cell_digest(settings: list[str], runs: int, duration: float, seed: int) -> str:
    blob = json.dumps({"scenario": cell_scenario(settings, duration).to_dict(), "runs": runs,
                       "seed": seed, "kernels": _engine_version()}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _cached_cell(settings: list[str], runs: int, duration: float, seed: int, fresh: bool,
                 folder: Path | None = None, fly: bool = True, batch: BatchFn | None = None,
                 say: Callable[[str], None] | None = None) -> tuple[Cell | None, bool]:
    """The cell from `folder` (default `cache_folder()`) if it is there and `fresh` is off,
    else flown and stored there (or None if `fly` is off).

    A cell in flight journals each flight as it lands (montecarlo.Journal, in
    `folder/.journal/DIGEST`), so an interrupted or killed run loses no finished flight: the
    next run flies only the cell's missing flights, on the tier the journaled ones flew, and
    stores the same cell an uninterrupted run does. `say` is told when a cell resumes."""
    folder = cache_folder() if folder is None else folder
    digest = _cell_digest(settings, runs, duration, seed)
    path = folder / f"{digest}.json"
    if not fresh and path.exists():
        try:
            return Cell(**json.loads(path.read_text())), True
        except (ValueError, TypeError):
            pass  # a torn or foreign file: fly the cell again
    if not fly:
        return None, False
    journal = Journal(folder, digest, name=digest, marker=False)

    def journaled(base: Scenario, overrides: list[list[str]], **kw: Any) -> Any:
        return fly_journaled(batch or simulate_batch, journal, base, overrides, fresh=fresh,
                             say=say, **kw)[0]

    cell = run_cell(settings, runs, duration, seed, journaled)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(asdict(cell), allow_nan=True))
    tmp.replace(path)
    shutil.rmtree(journal.folder, ignore_errors=True)
    with contextlib.suppress(OSError):
        journal.folder.parent.rmdir()  # .journal, when no other cell is part-flown
    return cell, False


def remove_stale(folder: Path, keep: set[str]) -> list[Path]:
    """Remove the cells in `folder` whose digests are not in `keep` (cells of older kernels,
    flight counts or seeds), their part-flown journals, and the temporary files of killed
    writes; returns what was removed."""
    stale = [p for p in folder.glob("*.json") if p.stem not in keep]
    stale += list(folder.glob(".*.json.tmp"))
    journals = folder / JOURNAL
    stale += [p for p in journals.iterdir() if p.name not in keep] if journals.is_dir() else []
    for p in stale:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        journals.rmdir()
    return stale


class CellsAhead:
    """The batch kernels of the cells still to fly, compiling in child processes beside the
    flights of the cells before them (engine.batch.sweeps_ahead; their compiles were most of
    a run's time); `wait(settings)` before a cell flies. `runs`: the flights of every cell, or
    of each. Nothing when `fly` is off or the batches fly on a cluster (its workers compile
    their own)."""

    def __init__(self, settings: list[list[str]], runs: int | list[int], duration: float, seed: int,
                 fresh: bool, folder: Path | None, progress: Callable[[str], None] | None,
                 fly: bool = True, batch: BatchFn | None = None) -> None:
        from quadsmc.engine.batch import sweeps_ahead

        self._ahead, self._job = None, {}
        if not fly or getattr(batch, "remote", False):
            return
        folder = cache_folder() if folder is None else folder
        counts = [runs] * len(settings) if isinstance(runs, int) else runs
        planned = dict.fromkeys(zip(map(tuple, settings), counts, strict=True))
        todo = [(s, n) for s, n in planned
                if fresh or not (folder / f"{_cell_digest(list(s), n, duration, seed)}.json").exists()]
        if todo:
            self._ahead, jobs = sweeps_ahead([cell_scenario(list(s), duration) for s, _ in todo],
                                             [n for _, n in todo], notice=progress, keep=KEEP)
            self._job = {s: j for (s, _), j in zip(todo, jobs, strict=True)}

    def wait(self, settings: list[str]) -> None:
        job = self._job.get(tuple(settings))
        if self._ahead is not None and job is not None:
            self._ahead.wait(job)

    def __enter__(self) -> CellsAhead:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._ahead is not None:
            self._ahead.close()


def table_configs() -> list[tuple[CellKey, list[str]]]:
    """Every cell of the tables, (factor, level, *row), with its settings; the nominal point
    appears once per sweep, with the same settings each time."""
    configs = []
    for factor, (_, levels, _) in FACTORS.items():
        for level in levels:
            settings = point_settings({**NOMINAL, factor: level})
            configs += [((factor, level, *row), [*settings, *_config_overrides(*row)]) for row in ROWS]
    return configs


def tables(runs: int, duration: float, seed: int = 0,
           progress: Callable[[str], None] | None = None, fresh: bool = False,
           folder: Path | None = None, fly: bool = True, batch: BatchFn | None = None,
           then: Sequence[list[str]] = ()) -> dict[CellKey, Cell]:
    """All cells of `table_configs`; the nominal point, common to the three sweeps, is flown
    once. Cells stored in `folder` (default `cache_folder()`) are reused unless `fresh`. With
    `fly` off nothing is flown and the cells not stored yet are left out. `then`: the
    settings of cells to be flown after these (the ablation's), whose batch kernels compile
    ahead with the tables' (not after them, while a core waits)."""
    configs = table_configs()
    cells: dict[CellKey, Cell] = {}
    done: dict[tuple[str, ...], Cell | None] = {}
    total = len({tuple(settings) for _, settings in configs})
    # the paper's EKF first: the rows the tables exist for are done first if a long run stops
    order = sorted(configs, key=lambda ks: ks[0][5] != "paper")
    with CellsAhead([*(s for _, s in order), *map(list, then)], runs, duration, seed, fresh,
                    folder, progress, fly, batch) as ahead:
        for key, settings in order:
            if tuple(settings) not in done:
                ahead.wait(settings)
                c, cached = _cached_cell(settings, runs, duration, seed, fresh, folder, fly, batch,
                                         say=progress)
                done[tuple(settings)] = c
                if progress is not None:
                    factor, level, *row = key
                    head = f"[{len(done)}/{total}] {factor}={level:g} {_row_label(tuple(row))}: "
                    progress(head + "not flown" if c is None else
                             head + f"{100 * c.success:.1f}% ok, p50 {c.p50_cm:.2f} cm "
                             + ("(cached)" if cached else f"({c.seconds:.1f} s)"))
            if (c := done[tuple(settings)]) is not None:
                cells[key] = c
    return cells


def prune(folder: Path, runs: int, duration: float, seed: int) -> list[Path]:
    """Remove the cell files in `folder` that neither the tables nor the ablation of this run
    use (cells of older kernels, flight counts or seeds); returns what was removed."""
    keep = {_cell_digest(settings, runs, duration, seed)
            for settings in [*(s for _, s in table_configs()), *(s for _, s in ablation_configs())]}
    return remove_stale(folder, keep)


# What robust_rigid changes from the paper scenario's estimator and controller, and the settings
# that undo each change (the paper's values; no gating is gate_probability = 1).
DEPARTURES: dict[str, list[str]] = {
    "chi-square gating (0.999)": ["estimator.gate_probability=1.0"],
    "yaw compensation": ["controller.yaw_compensation=false"],
    "EKF Q density 1 (paper scenario: 0.1)": ["estimator.accel_noise_density=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]"],
    "disturbance estimation": ["estimator.estimate_disturbances=false"],
    "softer attitude loop (lambda = q = 12, 12 rad/s filter; paper scenario: 20, 20, 20)": [
        "controller.lambda=[3.0, 3.0, 3.0, 20.0, 20.0, 20.0]",
        "controller.q=[6.0, 6.0, 6.0, 20.0, 20.0, 20.0]", "controller.filter_wn=20.0"],
    "rotated-thrust EKF (not in the paper; auto on the rigid body)": ["estimator.process_model='paper'"],
}


def point_settings(point: dict[str, float]) -> list[str]:
    """The overrides that set every factor to its level at `point`."""
    return [s for f, (_, _, make) in FACTORS.items() for s in make(point[f])]


def ablation_configs() -> list[tuple[str, list[str]]]:
    """At the nominal perturbation, rigid body, sat: the paper scenario's settings, then each of
    robust_rigid's departures added in turn (the last: robust_rigid's own settings); and
    robust_rigid with each departure alone undone. (label, settings) for each."""
    base = [*point_settings(NOMINAL), *_config_overrides("rigid_body", "sat", True, "rotated_thrust")]
    names = list(DEPARTURES)
    configs: list[tuple[str, list[str]]] = []
    for i in range(len(names) + 1):
        undo = [u for n in names[i:] for u in DEPARTURES[n]]
        configs.append(("paper scenario's settings" if i == 0 else f"+ {names[i - 1]}", [*base, *undo]))
    configs += [(f"robust_rigid without {n}", [*base, *DEPARTURES[n]]) for n in names]
    return configs


def ablation(runs: int, duration: float, seed: int = 0, progress: Callable[[str], None] | None = None,
             fresh: bool = False, folder: Path | None = None, fly: bool = True,
             batch: BatchFn | None = None) -> list[tuple[str, Cell | None]]:
    """The cells of `ablation_configs`, shared with (and stored like) those of `tables`; None
    for a cell not stored yet when `fly` is off."""
    configs = ablation_configs()
    out = []
    with CellsAhead([s for _, s in configs], runs, duration, seed, fresh, folder, progress, fly,
                batch) as ahead:
        for k, (label, settings) in enumerate(configs, 1):
            ahead.wait(settings)
            cell, cached = _cached_cell(settings, runs, duration, seed, fresh, folder, fly, batch,
                                        say=progress)
            if progress is not None:
                head = f"[ablation {k}/{len(configs)}] {label}: "
                progress(head + "not flown" if cell is None else
                         head + f"{100 * cell.success:.1f}% ok"
                         + (" (cached)" if cached else f" ({cell.seconds:.1f} s)"))
            out.append((label, cell))
    return out


def _row_label(row: tuple[str, str, bool, str]) -> str:
    plant, sw, de, pm = row
    return f"{plant} {sw} DE {'on' if de else 'off'}" + (" rotated-thrust EKF" if pm != "paper" else "")


def _fmt(c: Cell | None) -> str:
    if c is None:
        return "not flown"
    if c.success == 0:
        return "0% ok"
    pct = f"{100 * c.success:.1f}".rstrip("0").rstrip(".")
    return f"{pct}% ok, {c.p50_cm:.2f} / {c.p95_cm:.2f}"


def _save_atomically(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def write_figures(folder: Path, cells: dict[CellKey, Cell], runs: int,
                  steps: list[tuple[str, Cell | None]] | None = None) -> list[Path]:
    """One figure per factor (plots/robustness.py: the RMSE of each configuration against the
    factor's levels, DE off and on by plant, success shown where below 100%), and the ablation
    figure when `steps` are given. A cell not flown yet leaves a gap."""
    from quadsmc.plots.robustness import ablation_figure, factor_figure

    folder.mkdir(parents=True, exist_ok=True)
    paths = [factor_figure(folder, factor, label, levels, PLANTS, ROWS, cells, runs,
                           _save_atomically)
             for factor, (label, levels, _) in FACTORS.items()]
    if steps is not None:
        paths.append(ablation_figure(folder, steps, runs, _save_atomically))
    return paths


def summary_lines(cells: dict[CellKey, Cell]) -> list[str]:
    """The findings, computed from the cells (so they stay true when the tables are re-run);
    a finding whose cells are not flown yet is left out."""
    factor = next(iter(FACTORS))
    nominal = NOMINAL[factor]

    def p50(plant: str, sw: str, de: bool, pm: str = "paper", f: str = factor,
            v: float = nominal) -> float | None:
        c = cells.get((f, v, plant, sw, de, pm))
        return None if c is None else c.p50_cm

    out = []
    if cells:
        worst_key, worst = min(cells.items(), key=lambda kv: kv[1].success)
        if worst.success == 1.0:
            out.append("- Every flight in the tables stays in the envelope.")
        else:
            out.append(f"- Lowest success rate of any cell flown: {100 * worst.success:.1f}% "
                       f"({worst_key[0]} = {worst_key[1]:g}, {_row_label(tuple(worst_key[2:]))}).")
    for f, (label, levels, _) in FACTORS.items():
        lo, hi = levels[0], levels[-1]
        for plant in PLANTS:
            ends = {de: (p50(plant, "sat", de, f=f, v=lo), p50(plant, "sat", de, f=f, v=hi))
                    for de in (False, True)}
            parts = [f"DE {'on' if de else 'off'} {a:.2f} -> {b:.2f} cm"
                     for de, (a, b) in ends.items() if a is not None and b is not None]
            if parts:
                name, unit = label.split(" [")[0], label[label.index("[") + 1:label.index("]")]
                out.append(f"- {name.capitalize()} {lo:g} -> {hi:g} {unit}, {plant}, sat: "
                           f"median RMSE {', '.join(parts)}.")
    for plant in PLANTS:
        off, on = p50(plant, "sat", False), p50(plant, "sat", True)
        if off is not None and on is not None:
            out.append(f"- Disturbance estimation at the nominal point, {plant}, sat: median RMSE "
                       f"{off:.2f} -> {on:.2f} cm ({off / on:.1f}x).")
    if ("rigid_body", "sat", True, "rotated_thrust") in ROWS:
        for de in (False, True):
            a, b = p50("rigid_body", "sat", de), p50("rigid_body", "sat", de, "rotated_thrust")
            if a is not None and b is not None:
                out.append(f"- Rotated-thrust EKF instead of the paper's, rigid body, sat, DE "
                           f"{'on' if de else 'off'}: {a:.2f} -> {b:.2f} cm at the nominal point.")
    spread, where = -1.0, None
    for f, v, plant, sw, de, pm in cells:
        group = [cells.get((f, v, plant, s, de, pm)) for s in SWITCHING]
        if pm == "paper" and sw == SWITCHING[0] and None not in group:
            vals = [c.p50_cm for c in group]  # type: ignore[union-attr]
            rel = (max(vals) - min(vals)) / min(vals)
            if rel > spread:
                spread, where = rel, (f, v, plant, de, vals)
    if where is not None:
        f, v, plant, de, vals = where
        out.append(f"- Switching function (sign / sat / tanh): the medians of one point differ by "
                   f"at most {100 * spread:.1f}% between them ({f} = {v:g}, {plant}, DE "
                   f"{'on' if de else 'off'}: " + " / ".join(f"{x:.2f}" for x in vals) + " cm).")
    return out


def write_markdown(path: Path, cells: dict[CellKey, Cell], runs: int, duration: float, seed: int,
                   command: str, elapsed: float,
                   steps: list[tuple[str, Cell | None]] | None = None) -> list[Path]:
    """docs/robustness.md and its figures (in a folder named after it); returns what was written.
    Cells missing from `cells` (and None in `steps`) are shown as not flown yet."""
    fig_dir = path.with_suffix("")
    figures = write_figures(fig_dir, cells, runs, steps)
    flown: list[Cell] = []  # each cell once: a table and the ablation may share one (equal, if read twice)
    for c in [*cells.values(), *(c for _, c in steps or [])]:
        if c is not None and all(c != d for d in flown):
            flown.append(c)
    expected = len(table_configs())
    partial = [] if len(cells) == expected and all(c is not None for _, c in steps or []) else [
        f"**Part-way**: {len(cells)} of the {expected} table cells and "
        f"{sum(c is not None for _, c in steps or [])} of the {len(steps or [])} ablation rows are "
        "flown; the others show *not flown*. Run the command above to fly the rest.", ""]
    cpu = sum(c.seconds for c in flown)
    table_failed = {f"{factor}={level:g}, {_row_label(tuple(row))}": c.failures
                    for (factor, level, *row), c in cells.items() if c.failures}
    # an ablation row that is also a table cell is listed once, under the table's name
    ablation_failed = {f"ablation: {label}": c.failures for label, c in steps or []
                       if c is not None and c.failures and all(c != d for d in cells.values())}
    failed = {**table_failed, **ablation_failed}
    lines = [
        *generated_by("Robustness", command),
        f"({elapsed / 60:.1f} minutes of wall time for this rendering; the {len(flown)} cells "
        f"({sum(c.runs for c in flown)} flights) took {cpu / 60:.1f} minutes to fly on this "
        "project's 2-core machine, perhaps over several runs. Each cell is a "
        f"JSON file in `{cells_folder(path).as_posix()}`, named by a digest of its scenario, flight "
        "count, seed and the engine's sources (here the kernels of "
        f"`{_engine_version()}`): the same command re-renders from them, and flies again only "
        "what a change to those touches; `--fresh` flies everything.) Base: the "
        f"`robust_rigid` scenario (helix, yaw ramp) shortened to {duration:g} s (position RMSE after "
        f"{settle_time(duration):.3g} s), its scripted gust removed; every cell is **{runs} flights** "
        f"with their own seeds (base seed {seed}). One factor is swept at a time, the others at "
        "their nominal level: 3 m/s mean wind with Dryden turbulence, 20% mass error, 1% of "
        "position fixes 1 m off. Gating (chi-square, 0.999) is on everywhere; yaw compensation is "
        "on for the rigid body. A flight fails when it leaves the envelope (tilt > 1.3 rad, or 50 m "
        "from the reference) or its numbers stop being finite: a flight that stays inside it counts "
        f"as a success however poorly it tracks (read the RMSE beside it), and one that would fail "
        f"after {duration:g} s is not seen here (the README's 20 s flights show such cases).",
        "",
        "Each cell: success rate, then the median / 95th percentile of the position RMSE over the "
        "flights that succeeded, in **cm**. DE = disturbance estimation (augmented EKF). EKF: "
        "`paper` is eq. 14, whose thrust direction ignores yaw; `rotated` models the thrust along "
        "the rigid body's R e3 (`estimator.process_model = \"rotated_thrust\"`, not in the paper).",
        "",
        "What these 6 s flights cannot show (longer flights, a yaw far from 0, slower loops) and "
        "where each factor ends the envelope: [limits.md](limits.md) (`quadsmc limits`).",
        "",
        *partial,
        "## What the tables say",
        "",
        *summary_lines(cells),
        "",
    ]
    for (factor, (label, levels, _)), fig in zip(FACTORS.items(), figures[:len(FACTORS)],
                                                  strict=True):
        lines += [f"## {label}", "", f"![{factor}]({fig_dir.name}/{fig.name})", "",
                  "| plant | switching | DE | EKF | " + " | ".join(f"{v:g}" for v in levels) + " |",
                  "|---|---|---|---|" + "---|" * len(levels)]
        for row in ROWS:
            plant, sw, de, pm = row
            entries = [_fmt(cells.get((factor, v, *row))) for v in levels]
            lines.append(f"| {plant} | {sw} | {'on' if de else 'off'} | {pm.split('_')[0]} | "
                         + " | ".join(entries) + " |")
        lines.append("")
    if steps:
        lines += ["## From the paper scenario's settings to robust_rigid", "",
                  "The nominal perturbation on the rigid body (sat): first with the paper scenario's "
                  "estimator and controller settings, then adding robust_rigid's departures one at a "
                  "time; below, robust_rigid with one departure undone.", "",
                  f"![ablation]({fig_dir.name}/{figures[-1].name})", "",
                  "| configuration | success | RMSE p50 / p95 [cm] | fixes rejected per flight |",
                  "|---|---|---|---|"]
        for label, c in steps:
            if c is None:
                lines.append(f"| {label} | not flown | | |")
                continue
            rmse = f"{c.p50_cm:.2f} / {c.p95_cm:.2f}" if c.success > 0 else "-"
            lines.append(f"| {label} | {100 * c.success:.1f}% | {rmse} | {c.rejected:.0f} |")
        lines.append("")
    lines += ["## Failures", ""]
    if ablation_failed and not table_failed:
        lines += ["No flight in the tables failed; the ablation's failures:", ""]
    if failed:
        lines += ["| cell | reasons (flights) |", "|---|---|"]
        lines += [f"| {k} | " + ", ".join(f"{r}: {n}" for r, n in v.items()) + " |"
                  for k, v in failed.items()]
    else:
        lines.append(f"None: every one of the {sum(c.runs for c in flown)} flights completed.")
    lines.append("")
    write_lines(path, lines)
    return [*figures, path]


def generated_by(title: str, command: str) -> list[str]:
    """A generated document's first lines: its title and the command that writes it."""
    return [f"# {title}", "", "Generated by", "", "```bash", command, "```", ""]


def write_lines(path: Path, lines: list[str]) -> None:
    """Write a document atomically (a reader never sees half of it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
