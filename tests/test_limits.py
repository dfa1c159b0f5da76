"""The limits study: its bisection, its cells' settings, its document (docs/limits.md)."""

from __future__ import annotations

import math

import pytest

from quadsmc import limits as lm
from quadsmc import robustness as rb


def test_bisection_brackets_the_level_where_success_crosses_the_threshold():
    edge = 17.3  # success 1 below it, falling linearly to 0 over 5 units above it

    def success(v):
        return 1.0 if v <= edge else max(0.0, 1.0 - (v - edge) / 5.0)

    b = lm.bisect(success, 3.0, 30.0, steps=8, threshold=0.99)
    assert b.complete and b.inside is not None and b.outside is not None
    crossing = edge + 0.05  # where the line passes 0.99
    assert b.inside <= crossing < b.outside
    assert b.outside - b.inside == pytest.approx(27.0 / 2**8)
    assert success(b.inside) >= 0.99 > success(b.outside)
    assert len(b.points) == 2 + 8 and b.points[:2] == ((3.0, 1.0), (30.0, 0.0))


def test_bisection_says_when_the_whole_bracket_holds_or_none_of_it_does():
    holds = lm.bisect(lambda v: 1.0, 3.0, 30.0)
    assert (holds.inside, holds.outside, holds.complete) == (30.0, None, True)
    fails = lm.bisect(lambda v: 0.5, 3.0, 30.0)
    assert (fails.inside, fails.outside, fails.complete) == (None, 3.0, True)
    assert len(fails.points) == 1  # nothing past a failing start is flown
    stored = {3.0: 1.0, 30.0: 0.0}  # --no-fly: the search stops at the first missing cell
    part = lm.bisect(stored.get, 3.0, 30.0)
    assert (part.inside, part.outside, part.complete) == (3.0, 30.0, False)


def test_each_cell_is_the_scenario_it_says():
    row = ("rigid_body", "sat", True, "rotated_thrust")
    long = rb.cell_scenario(lm.long_settings("duration", 120.0, row), 6.0)
    assert long.simulation.duration == 120.0 and long.metrics.settle_time == 2.0
    assert long.estimator.process_model == "rotated_thrust" and long.plant.kind == "rigid_body"
    assert long.disturbances == [] and long.plant.mass_scale == pytest.approx(1.2)
    yaw = rb.cell_scenario(lm.long_settings("yaw", 1.5, row), 6.0)
    assert yaw.reference.yaw.kind == "constant" and yaw.reference.yaw.value == 1.5
    assert yaw.initial.attitude[0] == 1.5
    slow = rb.cell_scenario(lm.long_settings("rate", 100.0, ("paper", "sat", True, "paper")), 6.0)
    assert slow.simulation.control_every == 10 and slow.sensors.sample_every == 10
    assert slow.simulation.dt == lm.DT and slow.plant.kind == "paper"
    multi = rb.cell_scenario(lm.long_settings("position_rate", 50.0, row), 6.0)
    assert multi.simulation.position_period == 20 and multi.simulation.control_every == 1
    late = rb.cell_scenario(lm.long_settings("delay", 50.0, row), 6.0)
    assert (late.sensors.delay, late.sensors.sample_every, late.sensors.compensate_delay) == (50, 10, True)
    naive = rb.cell_scenario(lm.long_settings("delay_naive", 10.0, row), 6.0)
    assert (naive.sensors.delay, naive.sensors.compensate_delay) == (10, False)
    edge = rb.cell_scenario(lm.boundary_settings("wind", 16.5, row), 6.0)
    assert edge.wind.mean == (16.5, 0.0, 0.0) and edge.wind.dryden.enabled
    # the nominal point of a boundary and the 6 s, 1 kHz long-flight cell are one cell
    same = [rb._cell_digest(s, 10, 6.0, 0) for s in (
        lm.boundary_settings("mass", 20.0, row), lm.long_settings("duration", 6.0, row),
        lm.long_settings("rate", 1000.0, row))]
    assert len(set(same)) == 1
    # the delay's boundary points are the delay table's cells (10 ms, 50 ms) where they meet
    assert lm.boundary_settings("delay", 50.0, row) == lm.long_settings("delay", 50.0, row)
    sc = rb.cell_scenario(lm.boundary_settings("delay", 72.0, row), 6.0)
    assert sc.sensors.delay == 72 and sc.sensors.sample_every == 10 and sc.sensors.compensate_delay
    assert all(float(v).is_integer() for v in lm.DELAY_BRACKET)  # every midpoint a whole ms


def test_the_delay_boundary_is_searched_to_4_ms_and_its_cells_kept(tmp_path):
    flown = []

    def cell(settings, label, tracked):  # success falls past 41 ms
        sc = rb.cell_scenario(settings, 6.0)
        flown.append(sc.sensors.delay)
        share = 1.0 if sc.sensors.delay <= 41 else 0.5
        return rb.Cell(runs=10, success=share, rmse_cm={}, rejected=0.0, failures={}, seconds=1.0,
                       tracking={str(lm.TRACK_CM): share})

    edges = lm.boundaries(cell, ("delay",))
    assert set(edges) == {("delay", row) for row in lm.BOUNDARY_ROWS}
    b = edges[("delay", lm.BOUNDARY_ROWS[0])]
    assert (b.inside, b.outside) == (40.0, 44.0) and b.complete
    assert flown[:4] == [8, 1032, 520, 264] and len(b.points) == 2 + lm.DELAY_STEPS
    # keep(): a delay point's cell is the one flown with the boundary's count
    for s in {tuple(lm.boundary_settings("delay", v, row)) for (_, row), e in edges.items()
              for v, _ in e.points}:
        (tmp_path / f"{rb._cell_digest(list(s), 99, 6.0, 0)}.json").write_text("{}")
    at_40 = lm.boundary_settings("delay", 40.0, lm.BOUNDARY_ROWS[0])
    stray = tmp_path / f"{rb._cell_digest(at_40, 10, 6.0, 0)}.json"  # the tables' count
    stray.write_text("{}")
    assert lm.keep(tmp_path, 10, 0, edges, boundary_runs=99) == [stray]


def _cell(success: float, p50: float) -> rb.Cell:
    stats = {f"p{q}": p50 * (0.8 + 0.004 * q) for q in rb.PERCENTILES}
    stats["mean"] = p50
    return rb.Cell(runs=10, success=success, rmse_cm=stats if success else dict.fromkeys(stats, math.nan),
                   rejected=3.0, failures={} if success == 1 else {"tilt beyond": 1}, seconds=1.0)


def test_the_document_reports_every_cell_and_boundary(tmp_path):
    cells = {("duration", v, *row): _cell(1.0 if row[3] != "paper" or row[0] == "paper" or v < 30
                                          else 0.0, 1.0 + v / 100)
             for v in lm.LONG_FACTORS["duration"][1] for row in lm.ROWS}
    b = lm.Boundary(11.4375, 12.28125, ((3.0, 1.0), (30.0, 0.2), (16.5, 0.9), (9.75, 1.0),
                                        (13.125, 0.95), (11.4375, 0.995), (12.28125, 0.97)), True)
    edges = {("wind", lm.BOUNDARY_ROWS[1]): b,
             ("mass", lm.BOUNDARY_ROWS[1]): lm.Boundary(300.0, None, ((20.0, 1.0), (300.0, 1.0)), True)}
    path = tmp_path / "limits.md"
    written = lm.write_markdown(path, cells, edges, 10, 0, "quadsmc limits --runs 10", 1.0)
    text = path.read_text()
    assert {p.name for p in written} == {"duration.png", "yaw.png", "rate.png", "position_rate.png",
                                         "delay.png", "delay_naive.png", "boundaries.png",
                                         "limits.md"}
    assert "| rigid_body plant, sat, DE on, paper's EKF | 100% ok, 1.06 / " in text
    assert "| rigid_body plant, sat, DE on, paper's EKF | 100% ok, 1.06 / 1.25 | 0% ok | 0% ok |" in text
    assert "| 11.4 m/s | 12.3 m/s | 3 - 60 |" in text
    assert "| 300 % | beyond 300 % | 20 - 300 |" in text
    assert "9.75: 100.0%, 11.44: 99.5%, 12.28: 97.0%" in text
    # the yaw, rate, position-rate and two delay tables, 3 rows each
    assert text.count("not flown") == 3 * (3 + 4 + 4 + 3 + 3)


def test_a_boundary_success_is_a_flight_in_the_envelope_that_tracks():
    rows = [{"failed": False, "position_rmse_m": r, "measurements_rejected": 0}
            for r in (0.005, 0.03, 0.3)]
    rows.append({"failed": True, "position_rmse_m": 0.001, "measurements_rejected": 0,
                 "failure_reason": "tilt beyond envelope_tilt = 1.3 rad"})
    c = rb.reduce_rows(rows)
    assert c.success == 0.75
    assert c.tracking == {"1": 0.25, "2": 0.25, "5": 0.5, "10": 0.5, "20": 0.5, "50": 0.75}
    assert str(lm.TRACK_CM) in c.tracking


def _cli(*args: str):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "quadsmc", "limits", *args], capture_output=True,
                          text=True)


@pytest.mark.slow
def test_the_command_refuses_what_it_cannot_do_in_one_line_and_writes_nothing(tmp_path):
    for args, field in ((("--out", str(tmp_path / "limits.txt")), "--out"),
                        (("--fresh", "--no-fly", "--out", str(tmp_path / "l.md")), "--fresh"),
                        (("--boundary-runs", "0", "--out", str(tmp_path / "l.md")), "--boundary-runs")):
        r = _cli(*args)
        assert r.returncode == 2, r.stderr
        assert field in r.stderr and "Traceback" not in r.stderr
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_no_fly_renders_the_document_from_nothing_stored(tmp_path):
    r = _cli("--no-fly", "--out", str(tmp_path / "limits.md"))
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "limits.md").read_text()
    boundaries = len(lm.BOUNDARY_ROWS) * len(lm.BOUNDARY_LABELS)  # wind, mass, outliers, delay
    cells = sum(len(levels) for _, levels, _ in lm.LONG_FACTORS.values())
    assert cells == 3 + 3 + 4 + 4 + 3 + 3
    assert text.count("not flown") == len(lm.ROWS) * cells + 2 * boundaries
    assert "below the nominal level" not in text  # a search not begun says so, not a verdict
    assert (tmp_path / "limits" / "boundaries.png").read_bytes()[:4] == b"\x89PNG"


def test_the_cells_compiled_ahead_are_the_ones_flown_in_the_order_flown(monkeypatch, tmp_path):
    """compiling_ahead plans every long-flight cell and each boundary search's two ends, with
    their flight counts, in the order long_cells and boundaries fly them (a cell planned out of
    order would compile after it is needed, one missing not at all)."""
    planned = {}

    class Recorder:
        def __init__(self, settings, runs, *args) -> None:
            planned["settings"], planned["runs"] = settings, runs

    monkeypatch.setattr(rb, "CellsAhead", Recorder)
    lm.compiling_ahead(7, 11, 0, tmp_path)
    flown: list[tuple[list[str], int]] = []

    def cell(runs):
        def fly(settings, label, tracked=False):
            flown.append((settings, runs))
            return rb.Cell(runs, 1.0, {"p50": 0.5, "p95": 0.6, "mean": 0.5}, 0.0, {}, 0.0,
                           {str(lm.TRACK_CM): 1.0})
        return fly

    lm.long_cells(cell(7))
    n_long = len(flown)
    lm.boundaries(cell(11))
    ends = []  # each search's first two points: its bracket's ends (the whole bracket holds here)
    for k in range(n_long, len(flown), 2):
        ends += flown[k:k + 2]
    assert planned["settings"] == [s for s, _ in flown[:n_long] + ends]
    assert planned["runs"] == [n for _, n in flown[:n_long] + ends]
    assert n_long == len(lm.ROWS) * sum(len(v[1]) for v in lm.LONG_FACTORS.values())
