"""Where the envelope ends: long flights, held yaw, loop rates, and each factor's failure boundary.

docs/robustness.md sweeps wind, mass error and outliers over 6 s flights at 1 kHz in which psi
stays under 0.6 rad. This study looks where those tables cannot:

- flight length, 6 / 30 / 120 s: a flight that holds for 6 s may diverge at 25;
- yaw held at 0 / 1.5 / 3 rad (reference and initial yaw) instead of the ramp: eq. 14's thrust
  direction ignores yaw, which the paper's plant shares and the rigid body does not;
- control rate, 100 / 250 / 500 / 1000 Hz (the controller, the estimator and the sensors at that
  rate, the plant at 1 kHz, zero-order hold between);
- the position loop alone at 25 / 50 / 100 / 1000 Hz (multirate: the attitude loop, the
  estimator and the sensors stay at 1 kHz);
- a late pose sensor (100 Hz, 0 / 10 / 50 ms), fused at its time of validity and, the naive
  filter, on arrival as if it were current;
- the failure boundary of wind, mass error, outlier rate and the pose's delay: the largest level at which at
  least `THRESHOLD` of a cell's flights succeed, found by bisection between the nominal level
  (inside) and a level past the edge. A success here is a flight that stays in the envelope
  *and* tracks within `TRACK_CM` (position RMSE): the envelope alone (50 m, 1.3 rad) counts a
  vehicle too heavy to hover, sinking 15 m in 6 s, as a success. Bisection assumes success falls
  as the level rises; the flown points are listed, so a reader can see whether it did.

Rows: the sat SMC with disturbance estimation, on the paper's plant with the paper's EKF, and
on the rigid body with the paper's (yaw-blind) EKF and with the rotated-thrust one (what
`process_model = "auto"` picks there, robust_rigid's default). The base is robustness.py's: the
robust_rigid scenario without its scripted gust, 6 s, at the nominal perturbation, and every
cell is stored the same way (a JSON file named by the digest of its scenario, flight count, seed
and engine), in the cells folder beside the document.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from quadsmc import robustness as rb

Row = tuple[str, str, bool, str]  # plant, switching, disturbance estimation, process model
DT = 1e-3  # the base scenario's plant step, which the control rates divide


def _rate(hz: float) -> list[str]:
    every = round(1.0 / (hz * DT))
    return [f"simulation.control_every={every}", f"sensors.sample_every={every}"]


def _position_rate(hz: float) -> list[str]:
    return [f"simulation.position_loop_every={round(1.0 / (hz * DT))}"]


DELAY_SAMPLE_EVERY = 10  # the delay tables' pose sensor: 100 Hz, as a motion-capture system


def _delay(ms: float, compensate: bool = True) -> list[str]:
    return [f"sensors.sample_every={DELAY_SAMPLE_EVERY}", f"sensors.delay={round(ms * 1e-3 / DT)}",
            f"sensors.compensate_delay={'true' if compensate else 'false'}"]


LONG_FACTORS: dict[str, tuple[str, list[float], Callable[[float], list[str]]]] = {
    "duration": ("flight length [s]", [6.0, 30.0, 120.0],
                 lambda v: [f"simulation.duration={v}", f"metrics.settle_time={rb.settle_time(v)}"]),
    "yaw": ("yaw held at psi [rad] (instead of the ramp)", [0.0, 1.5, 3.0],
            lambda v: [f"reference.yaw={{kind='constant', value={v}}}", f"initial.attitude=[{v}, 0.0, 0.0]"]),
    "rate": ("control, estimator and sensor rate [Hz]", [100.0, 250.0, 500.0, 1000.0], _rate),
    "position_rate": ("position loop rate [Hz] (attitude loop, estimator, sensors at 1 kHz)",
                      [25.0, 50.0, 100.0, 1000.0], _position_rate),
    "delay": ("pose sensor delay [ms] (100 Hz), fused at its time of validity", [0.0, 10.0, 50.0],
              _delay),
    "delay_naive": ("pose sensor delay [ms] (100 Hz), fused on arrival as if current",
                    [0.0, 10.0, 50.0], lambda ms: _delay(ms, False)),
}
ROWS: tuple[Row, ...] = (("paper", "sat", True, "paper"), ("rigid_body", "sat", True, "paper"),
                         ("rigid_body", "sat", True, "rotated_thrust"))
# (the nominal level, a level expected past the edge): the mass bracket ends beyond the rotors'
# thrust-to-weight ratio (4 b w_max^2 / (m g) = 3.7)
BRACKETS: dict[str, tuple[float, float]] = {"wind": (3.0, 60.0), "mass": (20.0, 300.0),
                                            "outliers": (1.0, 99.0)}
TRACK_CM = 10  # of robustness.TRACKING_CM: about 7x the nominal point's median
BOUNDARY_ROWS: tuple[Row, ...] = (("paper", "sat", True, "paper"),
                                  ("rigid_body", "sat", True, "rotated_thrust"))
THRESHOLD = 0.99
STEPS = 5  # bisection steps: the boundary to 1/32 of its bracket
# The delay's boundary, for the delay tables' sensor (100 Hz pose, fused at its time of
# validity): every level a whole millisecond, 4 ms apart at the end (DELAY_STEPS). A late
# flight flies in lanes with its delay an argument of the kernel (one compile for every
# level), but the delayed filter predicts again over the delay after every fusion: a cell at
# 1 s costs about 50 times one without delay.
DELAY_BRACKET = (8.0, 1032.0)
DELAY_STEPS = 8
BOUNDARY_LABELS = {**{f: rb.FACTORS[f][0] for f in BRACKETS},
                   "delay": "pose sensor delay [ms] (100 Hz, fused at its time of validity)"}


def bracket(factor: str) -> tuple[float, float]:
    """The bisection's bracket of a boundary factor (BRACKETS, or DELAY_BRACKET)."""
    return DELAY_BRACKET if factor == "delay" else BRACKETS[factor]


def steps(factor: str) -> int:
    """The bisection's steps of a boundary factor."""
    return DELAY_STEPS if factor == "delay" else STEPS


def long_settings(factor: str, level: float, row: Row) -> list[str]:
    """A long-flight cell: the nominal perturbation, the row's configuration, the factor's level."""
    return [*rb.point_settings(rb.NOMINAL), *rb._config_overrides(*row), *LONG_FACTORS[factor][2](level)]


def boundary_settings(factor: str, level: float, row: Row) -> list[str]:
    """A boundary cell: the nominal perturbation with one factor (of robustness.FACTORS) at
    `level`; for "delay", the delay table's cell at that many milliseconds."""
    if factor == "delay":
        return long_settings("delay", level, row)
    return [*rb.point_settings({**rb.NOMINAL, factor: level}), *rb._config_overrides(*row)]


@dataclass(frozen=True)
class Boundary:
    """A factor's edge for one row: `inside` is the largest level flown with success >= the
    threshold, `outside` the smallest flown below it (None: the bracket's end held, or its start
    failed); `points` every (level, success) flown, in the order flown; `complete` False when a
    cell was not flown (--no-fly)."""

    inside: float | None
    outside: float | None
    points: tuple[tuple[float, float], ...]
    complete: bool


def bisect(success_at: Callable[[float], float | None], lo: float, hi: float,
           steps: int = STEPS, threshold: float = THRESHOLD) -> Boundary:
    """The boundary between `lo` (expected inside) and `hi` (expected outside) by bisection
    on success_at(level), the share of a cell's flights that stayed in the envelope (None: not
    flown, which stops the search)."""
    points: list[tuple[float, float]] = []

    def at(v: float) -> float | None:
        s = success_at(v)
        if s is not None:
            points.append((v, s))
        return s

    s_lo = at(lo)
    if s_lo is None:
        return Boundary(None, None, tuple(points), False)
    if s_lo < threshold:
        return Boundary(None, lo, tuple(points), True)
    s_hi = at(hi)
    if s_hi is None:
        return Boundary(lo, None, tuple(points), False)
    if s_hi >= threshold:
        return Boundary(hi, None, tuple(points), True)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        s = at(mid)
        if s is None:
            return Boundary(lo, hi, tuple(points), False)
        lo, hi = (mid, hi) if s >= threshold else (lo, mid)
    return Boundary(lo, hi, tuple(points), True)


CellFn = Callable[[list[str], str, bool], "rb.Cell | None"]


def cell_function(runs: int, seed: int, folder: Path, fresh: bool = False, fly: bool = True,
                  batch: rb.BatchFn | None = None,
                  progress: Callable[[str], None] | None = None,
                  ahead: rb.CellsAhead | None = None) -> CellFn:
    """(settings, label, tracked) -> the cell (stored in `folder`, flown if missing and `fly`),
    as robustness.py keeps its own; `tracked`: a stored cell without its tracking shares (kept
    since 2026-12-13) is flown again. `progress` is told each cell by its label; `ahead`
    (`compiling_ahead`) is waited for before a cell flies."""
    count = [0]

    def cell(settings: list[str], label: str, tracked: bool = False) -> rb.Cell | None:
        if ahead is not None:
            ahead.wait(settings)
        c, cached = rb._cached_cell(settings, runs, 6.0, seed, fresh, folder, fly, batch, progress)
        if tracked and c is not None and not c.tracking:
            c, cached = rb._cached_cell(settings, runs, 6.0, seed, True, folder, fly, batch, progress)
        count[0] += 1
        if progress is not None:
            what = "not flown" if c is None else f"{100 * c.success:.1f}% ok, p50 {c.p50_cm:.2f} cm"
            progress(f"[{count[0]}] {label}: {what}"
                     + ("" if c is None else " (cached)" if cached else f" ({c.seconds:.1f} s)"))
        return c

    return cell


LongKey = tuple[str, float, str, str, bool, str]


def compiling_ahead(runs: int, boundary_runs: int, seed: int, folder: Path, fresh: bool = False,
                    fly: bool = True, batch: rb.BatchFn | None = None,
                    progress: Callable[[str], None] | None = None) -> rb.CellsAhead:
    """The batch kernels of the cells known before any flies, compiling beside the flights of
    the cells before them (robustness.CellsAhead): every long-flight cell, in the order flown, then
    each boundary search's two ends (the points between depend on what the ends give; a
    wind, mass or outlier level is a parameter of its end's kernel, a delay a new structure)."""
    settings = [long_settings(f, v, row) for f, (_, levels, _) in LONG_FACTORS.items()
                for row in ROWS for v in levels]
    ends = [boundary_settings(f, v, row) for row in BOUNDARY_ROWS for f in (*BRACKETS, "delay")
            for v in bracket(f)]
    return rb.CellsAhead([*settings, *ends], [runs] * len(settings) + [boundary_runs] * len(ends), 6.0,
                     seed, fresh, folder, progress, fly, batch)


def long_cells(cell: CellFn) -> dict[LongKey, rb.Cell]:
    """Every cell of the long-flight tables that is (or gets) flown, keyed like robustness.py's."""
    out: dict[LongKey, rb.Cell] = {}
    for factor, (_, levels, _) in LONG_FACTORS.items():
        for row in ROWS:
            for v in levels:
                c = cell(long_settings(factor, v, row), f"{factor}={v:g}, {_row_label(row)}", False)
                if c is not None:
                    out[(factor, v, *row)] = c
    return out


def boundaries(cell: CellFn, factors: tuple[str, ...] = (*BRACKETS, "delay")
               ) -> dict[tuple[str, Row], Boundary]:
    """The failure boundary of each of `factors` (of BRACKETS, or "delay") for each row of
    BOUNDARY_ROWS."""
    out = {}
    for row in BOUNDARY_ROWS:
        for factor in factors:
            def success(v: float, factor: str = factor, row: Row = row) -> float | None:
                c = cell(boundary_settings(factor, v, row),
                         f"boundary {factor}={v:.4g}, {_row_label(row)}", True)
                return None if c is None else c.tracking[str(TRACK_CM)]

            out[(factor, row)] = bisect(success, *bracket(factor), steps=steps(factor))
    return out


def _row_label(row: Row) -> str:
    plant, sw, de, pm = row
    ekf = "rotated-thrust EKF" if pm == "rotated_thrust" else "paper's EKF"
    return f"{plant} plant, {sw}, DE {'on' if de else 'off'}, {ekf}"


def _level(factor: str, v: float | None) -> str:
    if v is None:
        return "-"
    unit = BOUNDARY_LABELS[factor]
    unit = unit[unit.index("[") + 1:unit.index("]")].split(" of")[0]
    return f"{v:.3g} {unit}"


def write_markdown(path: Path, cells: dict[LongKey, rb.Cell], edges: dict[tuple[str, Row], Boundary],
                   runs: int, seed: int, command: str, elapsed: float,
                   boundary_runs: int | None = None) -> list[Path]:
    """docs/limits.md and its figures (in a folder named after it); returns what was written.
    `runs`: flights per long-flight cell; `boundary_runs` (default `runs`) per boundary cell."""
    b_runs = runs if boundary_runs is None else boundary_runs
    from quadsmc.plots.robustness import boundary_figure, factor_figure

    fig_dir = path.with_suffix("")
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures = [factor_figure(fig_dir, f, label, levels, ("paper", "rigid_body"), ROWS, cells, runs,
                             rb._save_atomically)
               for f, (label, levels, _) in LONG_FACTORS.items()]
    labels = {**{f: BOUNDARY_LABELS[f] for f in BRACKETS},
              "delay": "pose sensor delay [ms], log scale\n(100 Hz, fused at its time of validity)"}
    figures.append(boundary_figure(fig_dir, edges, labels, BOUNDARY_ROWS, THRESHOLD, b_runs,
                                   rb._save_atomically, TRACK_CM, log_x=("delay",)))
    flown = {id(c): c for c in cells.values()}
    cpu = sum(c.seconds for c in flown.values())
    lines = [
        *rb.generated_by("Where the envelope ends", command),
        f"({elapsed / 60:.1f} minutes of wall time for this rendering; the long-flight cells took "
        f"{cpu / 60:.1f} minutes to fly on this project's 2-core machine. Cells are stored in "
        f"`{rb.cells_folder(path).as_posix()}` as in [robustness.md](robustness.md), under the "
        f"kernels of `{rb._engine_version()}`.) Base: robustness.md's, the `robust_rigid` "
        "scenario without its scripted gust at the nominal perturbation (3 m/s mean wind with "
        "Dryden turbulence, 20% mass error, 1% of position fixes 1 m off), 6 s, 1 kHz, position "
        f"RMSE after 2 s; **{runs} flights** per cell of the tables and **{b_runs}** per point of "
        f"the boundary search, base seed {seed}. The rows are the sat SMC "
        "with disturbance estimation: on the paper's plant with the paper's EKF (eq. 14, exact "
        "there), and on the rigid body with the paper's yaw-blind EKF and with the rotated-thrust "
        "one, which `estimator.process_model = \"auto\"` (the default) picks on the rigid body. "
        "On the paper's plant the thrust direction does not turn with yaw (eq. 3), so a held yaw "
        "changes nothing there: its row is the same at every yaw, to the digit.",
        "",
        "Each cell: the share of flights that stayed in the envelope (tilt <= 1.3 rad, within "
        "50 m of the reference), then the median / 95th percentile position RMSE of those, in cm.",
        "",
    ]
    for (factor, (label, levels, _)), fig in zip(LONG_FACTORS.items(), figures, strict=False):
        lines += [f"## {label}", "", f"![{factor}]({fig_dir.name}/{fig.name})", "",
                  "| configuration | " + " | ".join(f"{v:g}" for v in levels) + " |",
                  "|---|" + "---|" * len(levels)]
        for row in ROWS:
            lines.append(f"| {_row_label(row)} | "
                         + " | ".join(rb._fmt(cells.get((factor, v, *row))) for v in levels) + " |")
        lines.append("")
    lines += [
        "## Failure boundaries",
        "",
        f"The largest level of each factor (the others nominal, 6 s flights) at which at least "
        f"{100 * THRESHOLD:g}% of {b_runs} flights succeed, by bisection ({STEPS} steps; the delay's "
        f"{DELAY_STEPS}) between the "
        f"nominal level and the bracket's end. A success: the flight stays in the envelope and "
        f"its position RMSE is at most {TRACK_CM} cm (the envelope alone counts a vehicle too "
        "heavy to hover, sinking 15 m in 6 s, as a success). With "
        f"{b_runs} flights a cell at {100 * THRESHOLD:g}% has a binomial standard error of "
        f"{100 * math.sqrt(THRESHOLD * (1 - THRESHOLD) / b_runs):.2g} points. The pose sensor's "
        f"delay (the delay table's 100 Hz pose, fused at its time of validity) is searched "
        f"between {DELAY_BRACKET[0]:g} and {DELAY_BRACKET[1]:g} ms, to whole milliseconds.",
        "",
        f"![boundaries]({fig_dir.name}/{figures[-1].name})",
        "",
        "| configuration | factor | holds up to | fails from | bracket | points flown (level: success) |",
        "|---|---|---|---|---|---|",
    ]
    for (factor, row), b in edges.items():
        lo, hi = bracket(factor)
        inside = _level(factor, b.inside) if b.inside is not None else (
            "below the nominal level" if b.complete else "not flown yet")
        outside = _level(factor, b.outside) if b.outside is not None else (
            f"beyond {_level(factor, hi)}" if b.complete else "not flown yet")
        pts = ", ".join(f"{v:.4g}: {100 * s:.1f}%" for v, s in sorted(b.points))
        lines.append(f"| {_row_label(row)} | {BOUNDARY_LABELS[factor].split(' [')[0]} | {inside} | "
                     f"{outside} | {lo:g} - {hi:g} | {pts} |")
    lines.append("")
    rb.write_lines(path, lines)
    return [*figures, path]


def keep(cells_dir: Path, runs: int, seed: int, edges: dict[tuple[str, Row], Boundary],
         boundary_runs: int | None = None) -> list[Path]:
    """Remove the cell files this run did not use; returns what was removed."""
    long = [long_settings(f, v, row) for f, (_, levels, _) in LONG_FACTORS.items()
            for row in ROWS for v in levels]
    b_runs = runs if boundary_runs is None else boundary_runs
    names = {rb._cell_digest(s, runs, 6.0, seed) for s in long}
    names |= {rb._cell_digest(boundary_settings(f, v, row), b_runs, 6.0, seed)
              for (f, row), b in edges.items() for v, _ in b.points}
    return rb.remove_stale(cells_dir, names)
