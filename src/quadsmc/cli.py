"""The `quadsmc` command: fly scenarios, list them, write results folders."""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

app = typer.Typer(
    add_completion=False,
    no_args_is_help=False,
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
    help="Sliding-mode control of a quadrotor with an EKF observer (the seed paper, made real).",
    context_settings={"help_option_names": ["-h", "--help"]},
)
err = Console(stderr=True)
out = Console()


FORCE_HELP = ("Replace --out even if it is a non-empty folder quadsmc did not write (a results "
              "folder quadsmc wrote is replaced without it).")


def checked_out(target: Path, force: bool) -> Path:
    """The --out folder, refused (exit 2) before anything is flown if quadsmc must not replace
    it or cannot write it (results.check_out)."""
    from quadsmc.results import OutError, check_out

    try:
        check_out(target, force)
    except OutError as exc:
        fail(str(exc))
    return target


FigureFormatOpt = Annotated[str, typer.Option(
    "--figure-format", metavar="F,F,...",
    help="Figure files: png (the default), pdf, svg, e.g. --figure-format png,pdf.")]
def default_out(source: str, name: str, suffix: str = "") -> Path:
    """results/<file name> for a scenario file (a copy of paper.toml saved as my_flight.toml
    writes results/my_flight, not over results/paper), results/<name> for a packaged one."""
    path = Path(source)
    stem = path.stem if path.suffix == ".toml" or path.is_file() else name
    return Path("results") / f"{stem}{suffix}"


FreshOpt = Annotated[bool, typer.Option(
    "--fresh", help="Fly every flight again, ignoring those an interrupted run of the same "
    "command left in --out (by default they are kept and only the others fly).")]
FreshCellsOpt = Annotated[bool, typer.Option(
    "--fresh", help="Fly every cell again, ignoring the cells an earlier (or interrupted) run left "
    "in the cells folder beside --out.")]
NoFlyOpt = Annotated[bool, typer.Option(
    "--no-fly", help="Fly nothing: render from the cells already in the cells folder, the others "
    "shown as not flown (to read a long run part-way; a boundary search stops at the first).")]
TierOpt = Annotated[str, typer.Option(
    "--tier", metavar="TIER",
    help="Engine tier: auto (the generated kernel, flights in lanes, where its compile "
    "pays), generated (wherever the flights trace, compiled if need be), generic (the "
    "compiled loop.py).")]
TIERS = ("auto", "generated", "generic")


def _batch_tier(tier: str) -> str:
    """--tier as simulate_batch takes it (one line and exit 2 for anything else)."""
    if tier not in TIERS:
        fail(f"--tier: must be auto, generated or generic, got {tier!r}")
    return {"generated": "prefer"}.get(tier, tier)


ThreadsOpt = Annotated[int | None, typer.Option(
    "--threads", metavar="K", min=1, help="Parallel threads on this machine (default: all cores).")]
WorkersOpt = Annotated[int | None, typer.Option(
    "--workers", metavar="N", min=1,
    help="Fly on a local dask cluster of N worker processes (pip install 'quadsmc[dask]').")]
SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", metavar="ADDRESS",
    help="Fly on a running dask.distributed scheduler, e.g. tcp://HOST:8786 (start one with "
    "`dask scheduler`, and `dask worker ADDRESS` on each machine; pip install 'quadsmc[dask]').")]


def _say(line: str) -> None:
    err.print(line, markup=False, highlight=False)


@contextlib.contextmanager
def _journaled(target: Path) -> Iterator[None]:
    """Around the journaled batches of a command writing `target`: a bad flight before any
    landed leaves no trace (the folder, if this run made it, or else its journal); Ctrl-C keeps
    every flight that landed and says how to resume (exit 130)."""
    import shutil

    from quadsmc.components import ComponentError
    from quadsmc.engine.batch import BatchInterrupted
    from quadsmc.montecarlo import JOURNAL
    from quadsmc.scenario import ScenarioError

    created = not target.exists()
    top = target  # the outermost folder this run makes (results/ too, if it is new)
    while not top.parent.exists():
        top = top.parent

    def forget() -> None:  # what a batch that stopped with an error leaves, if no flight landed
        kept = sum(f.read_text().count("\n") for f in (target / JOURNAL).rglob("flights.jsonl"))
        if not kept:
            shutil.rmtree(top if created else target / JOURNAL, ignore_errors=True)

    try:
        yield
    except (ScenarioError, ComponentError) as exc:
        forget()
        fail(str(exc))
    except BatchInterrupted as stop:
        fail(f"interrupted: {stop.done} of {stop.total} flights of this batch are kept in "
             f"{target}; run the same command again to fly the rest", code=130)
    except OSError as exc:
        fail(f"--out {target}: cannot write: {exc.strerror or exc}", code=1)
    except (typer.Exit, KeyboardInterrupt):
        raise
    except Exception as exc:
        forget()
        unexpected(exc)


def unexpected(exc: Exception) -> None:
    """An error the scenario's validation did not foresee, raised while a flight was built or
    flown: one line (exit 2) like any other bad input; QUADSMC_DEBUG=1 re-raises it, for the
    traceback of what is then a quadsmc bug."""
    from quadsmc.components import first_line

    if os.environ.get("QUADSMC_DEBUG"):
        raise exc
    fail(f"the flight cannot be flown: {first_line(exc)} "
         "(QUADSMC_DEBUG=1 shows where)")


@contextlib.contextmanager
def _cells_kept(folder: Path) -> Iterator[None]:
    """Around a run of stored cells (robustness, limits): Ctrl-C keeps every finished cell and
    every landed flight of the cell in flight (its journal) and says how to resume (exit 130)."""
    from quadsmc.engine.batch import BatchInterrupted

    try:
        yield
    except BatchInterrupted as stop:
        fail(f"interrupted: the finished cells and {stop.done} of {stop.total} flights of the cell "
             f"in flight are kept in {folder}; run the same command again to fly the rest",
             code=130)
    except KeyboardInterrupt:
        fail(f"interrupted: the finished cells are kept in {folder}; run the same command again "
             "to fly the rest", code=130)


@contextlib.contextmanager
def _cells_run(out_file: Path, fresh: bool, no_fly: bool, threads: int | None,
               workers: int | None, scheduler: str | None) -> Iterator[tuple[Path, Any]]:
    """A document of stored cells (robustness, limits): its options checked, then its cells
    folder and how to fly a batch (None with --no-fly: no cluster for a run that flies
    nothing), with Ctrl-C keeping what landed (_cells_kept)."""
    from quadsmc import robustness as rb

    if out_file.suffix != ".md":
        fail(f"--out: expected a .md file, got {str(out_file)!r}")
    if fresh and no_fly:
        fail("--fresh and --no-fly: choose one (--fresh flies every cell, --no-fly none)")
    folder = rb.cells_folder(out_file)
    flying = contextlib.nullcontext(None) if no_fly else _batches(threads, workers, scheduler)
    with _cells_kept(folder), flying as fly_batch:
        yield folder, fly_batch


def _write_document(out_file: Path, elapsed: float, write: Any) -> None:
    """`write()` (the markdown and its figures: the paths written), then a line saying so."""
    try:
        written = write()
    except OSError as exc:
        fail(f"--out {out_file}: cannot write: {exc.strerror or exc}", code=1)
    out.print(f"wrote {', '.join(map(str, written))} ({elapsed / 60:.1f} min)", markup=False,
              highlight=False)


def _one_cluster(workers: int | None, scheduler: str | None) -> None:
    if scheduler is not None and workers is not None:
        fail("--scheduler, --workers: give one (a running scheduler, or a local cluster of N workers)")


@contextlib.contextmanager
def _batches(threads: int | None, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """How to fly a batch: threads here, or a dask cluster (simulate_batch's results either way)."""
    from quadsmc.engine import simulate_batch

    _one_cluster(workers, scheduler)
    if scheduler is None and workers is None:
        yield functools.partial(simulate_batch, workers=threads)
        return
    from quadsmc.engine.distributed import ClusterError, close_client, connect, simulate_distributed

    try:
        client = connect(scheduler, workers)
    except ClusterError as exc:
        fail(str(exc))
    n = len(client.scheduler_info().get("workers", {}))
    err.print(f"flying on {scheduler or 'a local cluster'} ({n} workers)", markup=False,
              highlight=False)

    def fly(base: Any, overrides: Any, progress: Any = None, notice: Any = None, **kw: Any) -> Any:
        return simulate_distributed(base, overrides, client, progress=progress, notice=notice,
                                    **kw)

    fly.remote = True  # type: ignore[attr-defined] - the runs that compile ahead skip it
    try:
        yield fly
    finally:
        close_client(client)


class _Compiling:
    """The engine's notice before it compiles: the message on stderr, then (on a terminal) a
    spinner with the seconds elapsed until `stop()` (compiling takes a while, once)."""

    def __init__(self) -> None:
        self.bar: Any = None

    def __call__(self, message: str) -> None:
        self.stop()
        err.print(message + "...", markup=False, highlight=False)
        if not err.is_terminal:
            return
        from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.bar = Progress(SpinnerColumn(), TextColumn("compiling"), TimeElapsedColumn(),
                            console=err, transient=True)
        self.bar.start()
        self.bar.add_task("compiling", total=None)

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def fail(message: str, code: int = 2) -> None:
    """One line on stderr and a non-zero exit, no traceback."""
    err.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


class _LazyProgress:
    """A progress bar that appears only once a run has taken more than `delay` seconds."""

    def __init__(self, label: str, delay: float = 1.0, compiling: _Compiling | None = None) -> None:
        self.label, self.delay, self.compiling = label, delay, compiling
        self.start = time.perf_counter()
        self.bar: Any = None
        self.task = None

    def __call__(self, done: int, total: int) -> None:
        if self.compiling is not None:  # a flight is done: nothing is compiling any more
            self.compiling.stop()
        if self.bar is None:
            if time.perf_counter() - self.start < self.delay or done >= total:
                return
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                TextColumn("{task.percentage:>3.0f}%"), TimeRemainingColumn(),
                                console=err, transient=True)
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=total)
        self.bar.update(self.task, completed=done)

    def close(self) -> None:
        if self.compiling is not None:
            self.compiling.stop()
        if self.bar is not None:
            self.bar.stop()


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(
        metavar="SCENARIO",
        help="Scenario: a TOML file, or the name of a packaged scenario (see `quadsmc scenarios`).",
    )] = "paper",
    out_dir: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Results folder (default: results/<file or scenario name>). A folder quadsmc wrote is "
        "replaced atomically once the new one is complete; anything else is refused (--force).",
    )] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Override a field, e.g. --set controller.switching=sign "
        "--set controller.k=[1,1,1,2,2,2] (values are TOML; repeatable).",
    )] = None,
    seed: Annotated[int | None, typer.Option(
        metavar="N", help="Seed of every random draw (overrides simulation.seed).", min=0)] = None,
    figures: Annotated[bool, typer.Option(help="Write the figures into <out>/figures.")] = True,
    compiled: Annotated[bool, typer.Option(
        "--compiled/--python",
        help="Fly on the compiled engine (the default: the same numbers to 1e-12, compiled once "
        "per structure, then about 1 us per step) or on the plain Python reference path.")] = True,
    figure_formats: FigureFormatOpt = "png",
    animation: Annotated[bool, typer.Option(
        "--animation", help="Also write figures/flight_3d.gif (the 3-D flight, animated).")] = False,
    report: Annotated[bool, typer.Option(
        "--report", help="Also write report.html: one self-contained interactive page (quadsmc "
        "report).")] = False,
    formats: Annotated[str, typer.Option(
        "--format", "-f", metavar="F,F,...",
        help="Time-series files to write: npz (the default), csv, mat (MATLAB), parquet "
        "(needs pyarrow), e.g. --format npz,csv.")] = "npz",
    force: Annotated[bool, typer.Option("--force", help=FORCE_HELP)] = False,
) -> None:
    """Fly a scenario; write metrics.json, scenario.toml, timeseries.npz (--format) and figures/."""
    from quadsmc.plots import parse_figure_formats
    from quadsmc.results import OutError, parse_formats
    from quadsmc.scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(scenario, set_ or [], seed)
        kinds = parse_formats(formats)
        figure_kinds = parse_figure_formats(figure_formats)
    except (ScenarioError, OutError, ValueError) as exc:
        fail(str(exc))
    target = checked_out(out_dir if out_dir is not None else default_out(scenario, sc.name), force)
    from quadsmc.components import ComponentError
    from quadsmc.results import write_results
    from quadsmc.sim import simulate

    try:
        if compiled:
            from quadsmc.engine import simulate_fast

            notice = _Compiling()
            try:
                result = simulate_fast(sc, tier="soonest", notice=notice)
            finally:
                notice.stop()
        else:
            bar = _LazyProgress(f"flying {sc.name}")
            try:
                result = simulate(sc, progress=bar)
            finally:
                bar.close()
    except ComponentError as exc:
        fail(str(exc))
    except (typer.Exit, KeyboardInterrupt):
        raise
    except Exception as exc:
        unexpected(exc)

    def _figs(folder: Path) -> None:
        if figures:  # two processes: matplotlib's drawing is Python, one figure per core
            from quadsmc.plots import make_figures

            make_figures(result, folder / "figures", figure_kinds,
                         processes=min(2, os.cpu_count() or 1))
        if animation:
            from quadsmc.plots.animation import write_animation

            write_animation(result, folder / "figures" / "flight_3d.gif")
        if report:
            from quadsmc.report import write_report

            write_report(folder, folder / "report.html")

    try:
        write_results(result, target, extra=_figs, formats=kinds)
    except OSError as exc:
        fail(f"--out {target}: cannot write results: {exc.strerror or exc}", code=1)
    out.print(result.summary(), markup=False, highlight=False)
    out.print(f"engine: {result.engine}", markup=False, highlight=False)
    out.print(f"results: {target}", markup=False, highlight=False)


@app.command()
def montecarlo(
    scenario: Annotated[str, typer.Argument(
        metavar="SCENARIO", help="Scenario file or packaged name (see `quadsmc scenarios`).")] = "paper",
    runs: Annotated[int, typer.Option("--runs", "-n", metavar="N", min=1, max=10_000_000,
                                      help="Number of flights.")] = 100,
    vary: Annotated[list[str] | None, typer.Option(
        "--vary", "-v", metavar="FIELD=DIST",
        help="Draw a numeric field per flight: uniform(a,b), normal(mu,sigma) or choice(v1,v2,...), "
        "e.g. --vary vehicle.m=uniform(0.45,0.6) (repeatable).")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Override a field of the base scenario (repeatable).",
    )] = None,
    seed: Annotated[int | None, typer.Option(
        metavar="N", min=0,
        help="Base seed (overrides simulation.seed): flight seeds and draws derive from it.",
    )] = None,
    out_dir: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Output folder (default: results/<file or scenario name>-montecarlo).",
    )] = None,
    threads: ThreadsOpt = None,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    figure_formats: FigureFormatOpt = "png",
    fresh: FreshOpt = False,
    force: Annotated[bool, typer.Option("--force", help=FORCE_HELP)] = False,
    tier: TierOpt = "auto",
) -> None:
    """Fly N variations on the compiled engine; write runs.csv, summary.json and figures (the
    metrics' distributions, and each metric against each --vary field).

    Each flight is journaled in --out as it lands: Ctrl-C (or a kill) keeps every finished
    flight, and running the same command again flies only the others (--resume says so)."""
    from quadsmc import montecarlo as mc
    from quadsmc.plots import parse_figure_formats
    from quadsmc.scenario import ScenarioError, load_scenario

    batch_tier = _batch_tier(tier)
    try:
        base = load_scenario(scenario, set_ or [], seed)
        variations = [mc.parse_variation(v) for v in vary or []]
        from quadsmc.engine.batch import check_budget

        check_budget(runs)
        seeds, values, overrides = mc.plan(base, runs, variations)
        figure_kinds = parse_figure_formats(figure_formats)
    except (ScenarioError, ValueError) as exc:
        fail(str(exc))
    target = checked_out(out_dir if out_dir is not None
                         else default_out(scenario, base.name, "-montecarlo"), force)
    from quadsmc.results import write_folder_atomically

    _one_cluster(workers, scheduler)  # before anything is written
    journal = mc.Journal(target, mc.plan_digest(base, variations))
    t0 = time.perf_counter()
    with _journaled(target), _batches(threads, workers, scheduler) as fly_batch:
        notice = _Compiling()
        bar = _LazyProgress(f"{runs} flights of {base.name}", compiling=notice)
        try:
            # here or on a cluster: each flight journaled as it (or its chunk) lands
            batch, resumed = mc.fly_journaled(fly_batch, journal, base, overrides, fresh,
                                              say=_say, progress=bar, notice=notice,
                                              tier=batch_tier)
        finally:
            bar.close()
    elapsed = time.perf_counter() - t0
    try:
        write_folder_atomically(target, lambda d: mc.write_outputs(
            d, base, seeds, values, variations, batch.rows, batch.seconds, figure_kinds))
    except OSError as exc:
        fail(f"--out {target}: cannot write results: {exc.strerror or exc}", code=1)
    summary = mc.summarize(batch.rows)
    steps = (runs - resumed) * base.n_steps  # the rate of what flew now, not what resumed
    out.print(f"{runs} flights, {summary['failures']} failed, {elapsed:.2f} s "
              f"({steps / elapsed:,.0f} vehicle-steps/s); a flight's loop "
              f"{mc.compute_us_per_step(batch.seconds, base.n_steps):.2f} us/step (median)",
              markup=False, highlight=False, soft_wrap=True)
    for key in ("position_rmse_m", "velocity_estimate_rmse_mps", "max_tilt_rad"):
        s = summary["metrics"].get(key)
        if s:
            out.print(f"{key:32s} mean {s['mean']:.4g}  p50 {s['p50']:.4g}  p95 {s['p95']:.4g}",
                      markup=False, highlight=False)
    out.print(f"results: {target}", markup=False, highlight=False)


@app.command()
def robustness(
    runs: Annotated[int, typer.Option("--runs", "-n", metavar="N", min=1,
                                      help="Flights per table cell.")] = 1000,
    duration: Annotated[float, typer.Option(metavar="SECONDS", min=1.0,
                                            help="Length of each flight [s].")] = 10.0,
    seed: Annotated[int, typer.Option(metavar="N", min=0, help="Base seed.")] = 0,
    out_file: Annotated[Path, typer.Option("--out", "-o", metavar="FILE",
                                           help="Markdown file to write; its figures go in the "
                                                "folder of the same name.")] = Path("docs/robustness.md"),
    fresh: FreshCellsOpt = False,
    no_fly: NoFlyOpt = False,
    threads: ThreadsOpt = None,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
) -> None:
    """Monte Carlo robustness tables and figures (wind, mass error, outliers x switching x DE x plant)."""
    from quadsmc import robustness as rb

    t0 = time.perf_counter()
    with _cells_run(out_file, fresh, no_fly, threads, workers, scheduler) as (folder, fly_batch):
        cells = rb.tables(runs, duration, seed, fresh=fresh, progress=_say, folder=folder,
                          fly=not no_fly, batch=fly_batch,
                          then=[s for _, s in rb.ablation_configs()])
        steps = rb.ablation(runs, duration, seed, fresh=fresh, progress=_say, folder=folder,
                            fly=not no_fly, batch=fly_batch)
    elapsed = time.perf_counter() - t0
    command = f"quadsmc robustness --runs {runs} --duration {duration:g} --seed {seed} --out {out_file}"
    _write_document(out_file, elapsed, lambda: rb.write_markdown(
        out_file, cells, runs, duration, seed, command, elapsed, steps))
    if not no_fly:  # a complete run: the folder keeps exactly its cells
        rb.prune(folder, runs, duration, seed)


@app.command()
def limits(
    runs: Annotated[int, typer.Option("--runs", "-n", metavar="N", min=1,
                                      help="Flights per cell of the long-flight tables.")] = 200,
    boundary_runs: Annotated[int, typer.Option(
        "--boundary-runs", metavar="N", min=1,
        help="Flights per point of the failure-boundary search.")] = 1000,
    seed: Annotated[int, typer.Option(metavar="N", min=0, help="Base seed.")] = 0,
    out_file: Annotated[Path, typer.Option("--out", "-o", metavar="FILE",
                                           help="Markdown file to write; its figures and cells go "
                                                "in the folder of the same name.")] = Path("docs/limits.md"),
    fresh: FreshCellsOpt = False,
    no_fly: NoFlyOpt = False,
    threads: ThreadsOpt = None,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
) -> None:
    """Where the envelope ends: flight length, held yaw, loop rates and a late sensor, and the
    failure boundary of wind, mass error, outlier rate and sensor delay (bisection over Monte
    Carlo cells)."""
    from quadsmc import limits as lm

    t0 = time.perf_counter()
    with _cells_run(out_file, fresh, no_fly, threads, workers, scheduler) as (folder, fly_batch), \
            lm.compiling_ahead(runs, boundary_runs, seed, folder, fresh, not no_fly, fly_batch,
                               _say) as ahead:
        cells = lm.long_cells(lm.cell_function(runs, seed, folder, fresh=fresh, fly=not no_fly,
                                               batch=fly_batch, progress=_say, ahead=ahead))
        edges = lm.boundaries(lm.cell_function(boundary_runs, seed, folder, fresh=fresh,
                                               fly=not no_fly, batch=fly_batch, progress=_say,
                                               ahead=ahead))
    elapsed = time.perf_counter() - t0
    command = (f"quadsmc limits --runs {runs} --boundary-runs {boundary_runs} --seed {seed} "
               f"--out {out_file}")
    _write_document(out_file, elapsed, lambda: lm.write_markdown(
        out_file, cells, edges, runs, seed, command, elapsed, boundary_runs))
    if not no_fly:
        lm.keep(folder, runs, seed, edges, boundary_runs)


@app.command()
def compare(
    scenario: Annotated[str, typer.Argument(
        metavar="SCENARIO", help="Scenario file or packaged name; its controller section is the SMC "
        "every baseline is matched to.")] = "paper",
    controllers: Annotated[str, typer.Option(
        "--controllers", "-c", metavar="K,K,...",
        help="Controller kinds (built-in: smc, pid, lqr, se3, backstepping, fl, sta; or 'pkg.mod:Name').",
    )] = "smc,pid,lqr,se3,backstepping,fl,sta",
    estimators: Annotated[str, typer.Option(
        "--estimators", "-e", metavar="K,K,...",
        help="Estimator kinds (built-in: ekf, ukf, luenberger, true_state, finite_difference).",
    )] = "ekf,ukf,true_state",
    runs: Annotated[int, typer.Option("--runs", "-n", metavar="N", min=1, max=1_000_000,
                                      help="Flights per combination (the same seeds for each).")] = 100,
    vary: Annotated[list[str] | None, typer.Option(
        "--vary", "-v", metavar="FIELD=DIST", help="As in montecarlo (the same draws for each).")] = None,
    set_: Annotated[list[str] | None, typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Override a field of the base scenario (repeatable).",
    )] = None,
    seed: Annotated[int | None, typer.Option(metavar="N", min=0, help="Base seed.")] = None,
    out_dir: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="DIR",
        help="Output folder (default: results/<file or scenario name>-compare).",
    )] = None,
    threads: ThreadsOpt = None,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    fresh: FreshOpt = False,
    force: Annotated[bool, typer.Option("--force", help=FORCE_HELP)] = False,
    tier: TierOpt = "auto",
) -> None:
    """Fly every controller x estimator combination on identical seeds; write flights.csv,
    summary.json, summary.md and figures. Flights are journaled in --out as they land: an
    interrupted run resumes where it stopped when the same command runs again."""
    from quadsmc import compare as cmp
    from quadsmc import montecarlo as mc
    from quadsmc.components import ComponentError
    from quadsmc.scenario import ScenarioError, load_scenario

    batch_tier = _batch_tier(tier)
    try:
        base = load_scenario(scenario, set_ or [], seed)
        ctrl = cmp.parse_kinds(controllers, "controller")
        est = cmp.parse_kinds(estimators, "estimator")
        variations = [mc.parse_variation(v) for v in vary or []]
        mc.plan(base, 1, variations)
        cmp.combinations(base, ctrl, est)
    except (ScenarioError, ComponentError) as exc:
        fail(str(exc))
    target = checked_out(out_dir if out_dir is not None
                         else default_out(scenario, base.name, "-compare"), force)
    from quadsmc.results import write_folder_atomically

    n = len(ctrl) * len(est)
    _one_cluster(workers, scheduler)  # before anything is written

    def journal(label: str, digest: str) -> Any:
        return mc.Journal(target, digest, name=label)

    t0 = time.perf_counter()
    with _journaled(target), _batches(threads, workers, scheduler) as fly_batch:
        notice = _Compiling()
        bar = _LazyProgress(f"{n} combinations x {runs} flights of {base.name}", compiling=notice)
        try:
            result = cmp.run_compare(base, ctrl, est, runs, variations, progress=bar,
                                     notice=notice, batch=fly_batch,
                                     journal=journal, fresh=fresh, say=_say, tier=batch_tier)
        finally:
            bar.close()
    elapsed = time.perf_counter() - t0
    try:
        write_folder_atomically(target, lambda d: cmp.write_outputs(d, base, result))
    except OSError as exc:
        fail(f"--out {target}: cannot write results: {exc.strerror or exc}", code=1)
    out.print(cmp.summary_markdown(base, result), markup=False, highlight=False, soft_wrap=True)
    out.print(f"{n * runs} flights in {elapsed:.1f} s; results: {target}", markup=False,
              highlight=False)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("quadsmc")
        except PackageNotFoundError:
            v = "unknown (not installed)"
        out.print(f"quadsmc {v}", markup=False, highlight=False)
        raise typer.Exit()


@app.callback()
def _main(version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="Print the version and exit.")] = False,
) -> None:
    """Sliding-mode control of a quadrotor with an EKF observer (the seed paper, made real)."""


@app.command()
def fields(
    prefix: Annotated[str, typer.Argument(
        metavar="[PREFIX]", help="Only fields under this dotted prefix, e.g. controller or "
        "estimator.measurement_std.")] = "",
    scenario: Annotated[str, typer.Option(
        "--scenario", metavar="SCENARIO", help="Whose fields and values (its controller and "
        "estimator kinds decide which fields exist).")] = "paper",
    set_: Annotated[list[str] | None, typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Override a field first, e.g. "
        "--set \"controller={kind='pid'}\" to see PID's fields.")] = None,
) -> None:
    """List every scenario field: path (as --set takes it), type, value here, default, range,
    unit and what it means."""
    from quadsmc.scenario import ScenarioError, did_you_mean, field_rows, load_scenario

    try:
        sc = load_scenario(scenario, set_ or [])
    except ScenarioError as exc:
        fail(str(exc))
    rows = field_rows(sc, prefix)
    if not rows:
        every = sorted({p for r in field_rows(sc) for p in _prefixes(r.path)})
        fail(f"fields: no field under {prefix!r}{did_you_mean(prefix, every)}")

    def show(v: Any) -> str:
        if isinstance(v, tuple | list):
            return "[" + ", ".join(show(x) for x in v) + "]"
        return repr(v) if isinstance(v, str) else f"{v:g}" if isinstance(v, float) else str(v)

    width = max(len(r.path) for r in rows)
    for r in rows:
        if r.path == "description":
            continue
        value = show(r.value)
        default = "" if show(r.default) == value else f"  (default {show(r.default)})"
        unit = f" [{r.unit}]" if r.unit else ""
        bounds = f"  range {r.bounds}" if r.bounds else ""
        out.print(f"{r.path:{width}s}  {r.type}{unit} = {value}{default}{bounds}", markup=False,
                  highlight=False, soft_wrap=True)
        if r.description:
            out.print(f"{'':{width}s}    {' '.join(r.description.split())}", markup=False,
                      highlight=False, soft_wrap=True)


def _prefixes(path: str) -> list[str]:
    parts = path.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


@app.command()
def show(
    scenario: Annotated[str, typer.Argument(
        metavar="SCENARIO", help="Scenario file or packaged name (see `quadsmc scenarios`).")] = "paper",
    set_: Annotated[list[str] | None, typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Override a field first (repeatable).")] = None,
) -> None:
    """Print a scenario as a commented TOML starting file: quadsmc show paper > my_flight.toml."""
    from quadsmc.scenario import ScenarioError, commented_toml, load_scenario

    try:
        sc = load_scenario(scenario, set_ or [])
    except ScenarioError as exc:
        fail(str(exc))
    sys.stdout.write(commented_toml(sc))


@app.command("report")
def report_cmd(
    folder: Annotated[Path, typer.Argument(
        metavar="RESULTS_DIR", help="A folder `quadsmc run`, `montecarlo` or `compare` wrote.")],
    out_file: Annotated[Path | None, typer.Option(
        "--out", "-o", metavar="FILE", help="Where to write the page (default RESULTS_DIR/report.html).",
    )] = None,
) -> None:
    """Write one self-contained HTML page (plotly, no network needed to view it): the metrics,
    interactive plots and, for a flight, its 3-D path with the vehicle's attitude animated."""
    from quadsmc.report import ReportError, write_report

    if out_file is not None and (out_file.is_dir() or out_file.suffix.lower() not in (".html", ".htm")):
        fail(f"--out {out_file}: expected a .html file name")
    if out_file is not None and out_file.exists():
        from quadsmc.results import is_results_folder

        if not (out_file.parent.resolve() == folder.resolve() or is_results_folder(out_file.parent)):
            fail(f"--out {out_file}: exists and quadsmc did not write it; choose another name")
    try:
        path = write_report(folder, out_file)
    except ReportError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"report: cannot write: {exc.strerror or exc}", code=1)
    out.print(f"report: {path}", markup=False, highlight=False)


@app.command("scenarios")
def scenarios_cmd() -> None:
    """List the scenarios shipped with quadsmc (usable by name in `quadsmc run NAME`)."""
    from quadsmc.scenario import packaged_scenarios

    for name, desc in packaged_scenarios().items():
        out.print(f"{name:16s} {desc}", markup=False, highlight=False, soft_wrap=True)


def main() -> None:
    """Entry point of the `quadsmc` console script."""
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
