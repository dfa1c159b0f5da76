"""`quadsmc robustness`: the cells, their cache, the Markdown and figures it writes."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from quadsmc import robustness as rb
from quadsmc.engine import flight_seeds, simulate_fast

pytestmark = pytest.mark.slow  # compiles component sets and flies on the engine


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cells")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rb, "cache_folder", lambda: folder)
        return folder, rb.tables(runs=3, duration=1.0, seed=7)


@pytest.fixture(scope="module")
def steps(flown):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rb, "cache_folder", lambda: flown[0])
        return rb.ablation(runs=3, duration=1.0, seed=7)


@pytest.fixture()
def small(flown):
    return flown[1]


@pytest.fixture()
def cache(flown, tmp_path, monkeypatch):
    """A private copy of the module's cache, in use for the test."""
    folder = tmp_path / "cells"
    shutil.copytree(flown[0], folder)
    monkeypatch.setattr(rb, "cache_folder", lambda: folder)
    return folder


def test_every_cell_is_there_and_the_nominal_point_is_flown_once(small, cache):
    n_levels = sum(len(levels) for _, levels, _ in rb.FACTORS.values())
    assert len(small) == n_levels * len(rb.ROWS)
    assert len(set(rb.ROWS)) == len(rb.PLANTS) * len(rb.SWITCHING) * 2 + 2
    nominal = [small[(f, rb.NOMINAL[f], "rigid_body", "sat", True, "paper")] for f in rb.FACTORS]
    assert nominal[0] is nominal[1] is nominal[2]
    distinct = 1 + sum(len(levels) - 1 for _, levels, _ in rb.FACTORS.values())
    assert len(list(cache.glob("*.json"))) == distinct * len(rb.ROWS)
    assert all(c.runs == 3 for c in small.values())


def test_a_cell_is_the_percentiles_of_its_flights_flown_one_by_one(small):
    point = {**rb.NOMINAL, "mass": 60.0}
    settings = rb.point_settings(point)
    settings += rb._config_overrides("rigid_body", "sat", False, "rotated_thrust")
    base = rb.cell_scenario(settings, 1.0)
    rmse = []
    for s in flight_seeds(7, 3):
        m = simulate_fast(rb.cell_scenario([*settings, f"simulation.seed={s}"], 1.0)).metrics
        assert not m["failed"]
        rmse.append(100 * m["position_rmse_m"])
    cell = small[("mass", 60.0, "rigid_body", "sat", False, "rotated_thrust")]
    assert base.plant.mass_scale == pytest.approx(1.6) and base.simulation.duration == 1.0
    assert base.plant.kind == "rigid_body" and base.estimator.process_model == "rotated_thrust"
    assert cell.success == 1.0
    assert cell.p50_cm == pytest.approx(np.median(rmse), rel=1e-12)
    assert cell.rmse_cm["p95"] == pytest.approx(np.percentile(rmse, 95), rel=1e-12)


def test_a_second_run_reuses_the_cache_and_fresh_or_a_new_seed_flies_again(small, cache, monkeypatch):
    calls = []
    real = rb.run_cell

    def counting(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(rb, "run_cell", counting)
    again = rb.tables(runs=3, duration=1.0, seed=7)
    assert calls == [] and again == small
    victim = sorted(cache.glob("*.json"))[0]
    victim.write_text("{torn")
    rb.tables(runs=3, duration=1.0, seed=7)
    assert len(calls) == 1  # only the unreadable cell is flown again
    calls.clear()
    rb.tables(runs=2, duration=1.0, seed=8)
    assert len(calls) == len(list(cache.glob("*.json"))) // 2
    calls.clear()
    monkeypatch.setattr(rb, "FACTORS", {"mass": rb.FACTORS["mass"]})
    rb.tables(runs=3, duration=1.0, seed=7, fresh=True)
    assert len(calls) == 3 * len(rb.ROWS)


def test_the_ablation_goes_from_the_paper_settings_to_robust_rigid(small, steps):
    configs = rb.ablation_configs()
    assert [label for label, _ in configs] == [label for label, _ in steps]
    n = len(rb.DEPARTURES)
    assert len(steps) == 1 + n + n
    first = rb.cell_scenario(configs[0][1], 1.0)
    paper = rb.load_scenario("paper")
    assert first.plant.kind == "rigid_body" and first.plant.mass_scale == pytest.approx(1.2)
    assert first.controller.yaw_compensation is False and not first.estimator.estimate_disturbances
    assert first.estimator.gate_probability == 1.0
    assert first.estimator.accel_noise_density == paper.estimator.accel_noise_density
    assert (first.controller.lambda_, first.controller.q, first.controller.filter_wn) == (
        paper.controller.lambda_, paper.controller.q, paper.controller.filter_wn)
    full = rb.cell_scenario(configs[n][1], 1.0)
    robust = rb.load_scenario("robust_rigid")
    assert robust.estimator.process_model == "auto" and full.estimator.process_model == "rotated_thrust"
    assert full.estimator == robust.estimator.model_copy(update={"process_model": "rotated_thrust"})
    assert full.controller == robust.controller
    # the full set, "without DE" and "without the rotated thrust" are cells of the tables: the
    # same flights, the same numbers
    by_label = dict(steps)
    nominal = ("wind", 3.0, "rigid_body", "sat")
    assert steps[n][1] == small[(*nominal, True, "rotated_thrust")]
    without_de = by_label["robust_rigid without disturbance estimation"]
    assert without_de == small[(*nominal, False, "rotated_thrust")]
    undo_rotation = next(label for label in by_label if label.startswith("robust_rigid without rotated"))
    assert by_label[undo_rotation] == small[(*nominal, True, "paper")]


def test_failures_are_counted_by_reason():
    rows = [{"failed": False, "position_rmse_m": 0.01, "measurements_rejected": 2},
            {"failed": True, "position_rmse_m": 9.0, "measurements_rejected": 4,
             "failure_reason": "tilt beyond envelope_tilt = 1.3 rad"}]
    c = rb.reduce_rows(rows)
    assert c.success == 0.5 and c.p50_cm == pytest.approx(1.0) and c.rejected == 3.0
    assert c.failures == {"tilt beyond envelope_tilt = 1.3 rad": 1}
    none_ok = rb.reduce_rows(rows[1:])
    assert none_ok.success == 0.0 and np.isnan(none_ok.p50_cm)


def test_markdown_and_figures(flown, small, steps, tmp_path):
    md = tmp_path / "docs" / "robustness.md"
    written = rb.write_markdown(md, small, 3, 1.0, 7, "quadsmc robustness ...", 12.0, steps)
    text = md.read_text()
    # a cell shared by a table and the ablation is counted once: the folder holds each cell once
    stored = [json.loads(p.read_text()) for p in flown[0].glob("*.json")]
    assert (f"the {len(stored)} cells ({3 * len(stored)} flights) took "
            f"{sum(c['seconds'] for c in stored) / 60:.1f} minutes") in text
    assert [p.name for p in written] == ["wind.png", "mass.png", "outliers.png", "ablation.png",
                                         "robustness.md"]
    for p in written[:4]:
        assert p.parent == tmp_path / "docs" / "robustness" and p.read_bytes()[:4] == b"\x89PNG"
        assert f"](robustness/{p.name})" in text
    assert "**3 flights**" in text
    nominal = small[("wind", 3.0, "paper", "sat", False, "paper")]
    de = small[("wind", 3.0, "paper", "sat", True, "paper")]
    assert (f"- Disturbance estimation at the nominal point, paper, sat: median RMSE "
            f"{nominal.p50_cm:.2f} -> {de.p50_cm:.2f} cm") in text
    rows = [ln for ln in text.splitlines() if ln.startswith(("| paper |", "| rigid_body |"))]
    assert len(rows) == len(rb.FACTORS) * len(rb.ROWS)
    assert sum(" | rotated | " in ln for ln in rows) == 2 * len(rb.FACTORS)
    assert all(ln.count("% ok") == 3 for ln in rows)
    assert not list(tmp_path.rglob(".*tmp*"))
    assert "## From the paper scenario's settings to robust_rigid" in text
    assert sum(ln.startswith("| + ") or ln.startswith("| robust_rigid without") for ln in text.splitlines()) \
        == 2 * len(rb.DEPARTURES)


def test_cli_rejects_an_out_file_that_is_not_markdown(tmp_path):
    r = subprocess.run([sys.executable, "-m", "quadsmc", "robustness", "--runs", "1", "--out",
                        str(tmp_path / "x.txt")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"error: --out: expected a .md file, got '{tmp_path / 'x.txt'}'"]
    assert not list(tmp_path.iterdir())


def test_cells_live_beside_the_document_and_prune_keeps_exactly_this_runs(steps, cache, tmp_path):
    assert rb.cells_folder(tmp_path / "docs" / "robustness.md") == tmp_path / "docs" / "robustness" / "cells"
    before = {p.name for p in cache.glob("*.json")}
    old = cache / "0123456789abcdef01234567.json"  # a cell of an older run
    old.write_text("{}")
    assert rb.prune(cache, runs=3, duration=1.0, seed=7) == [old]
    assert {p.name for p in cache.glob("*.json")} == before
    # the same tables read from an explicit folder, and a different seed's run keeps none of them
    moved = tmp_path / "elsewhere"
    shutil.move(cache, moved)
    calls = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rb, "run_cell", lambda *a: calls.append(a))
        rb.tables(runs=3, duration=1.0, seed=7, folder=moved)
    assert calls == []
    assert len(rb.prune(moved, runs=3, duration=1.0, seed=8)) == len(before)
    assert not list(moved.glob("*.json"))


def test_no_fly_renders_part_way_from_the_cells_present(small, steps, cache, tmp_path, monkeypatch):
    configs = dict(rb.table_configs())
    nominal = ("wind", rb.NOMINAL["wind"], "rigid_body", "sat", True, "rotated_thrust")  # robust_rigid itself
    for key in (next(iter(configs)), nominal):
        (cache / f"{rb._cell_digest(configs[key], 3, 1.0, 7)}.json").unlink()
    monkeypatch.setattr(rb, "run_cell", lambda *a: pytest.fail("--no-fly must not fly"))
    part = rb.tables(runs=3, duration=1.0, seed=7, fly=False)
    part_steps = rb.ablation(runs=3, duration=1.0, seed=7, fly=False)
    assert 0 < len(part) < len(small)
    assert all(part[k] == small[k] for k in part)
    gone = rb._cell_digest(configs[nominal], 3, 1.0, 7)
    assert [c for _, c in part_steps] == [
        None if rb._cell_digest(settings, 3, 1.0, 7) == gone else c
        for (_, settings), (_, c) in zip(rb.ablation_configs(), steps, strict=True)]
    assert len(part) == len(small) - 1 - len(rb.FACTORS)
    md = tmp_path / "part.md"
    rb.write_markdown(md, part, 3, 1.0, 7, "quadsmc robustness ...", 1.0, part_steps)
    text = md.read_text()
    n_cells = len(small)
    assert f"**Part-way**: {len(part)} of the {n_cells} table cells" in text
    table_rows = [ln for ln in text.splitlines() if ln.startswith(("| paper |", "| rigid_body |"))]
    assert sum(ln.count("not flown") for ln in table_rows) == n_cells - len(part)
    ablation_rows = [ln for ln in text.splitlines()
                     if ln.startswith(("| + ", "| robust_rigid", "| paper scenario"))]
    assert len(ablation_rows) == len(steps)
    assert sum("| not flown |" in ln for ln in ablation_rows) == sum(c is None for _, c in part_steps) == 1
    assert all((md.with_suffix("") / f"{f}.png").read_bytes()[:4] == b"\x89PNG" for f in rb.FACTORS)
    # with every cell present the same render is not marked part-way
    full = tmp_path / "full.md"
    rb.write_markdown(full, small, 3, 1.0, 7, "quadsmc robustness ...", 1.0, steps)
    assert "Part-way" not in full.read_text() and "not flown" not in full.read_text()


def test_cli_rejects_fresh_with_no_fly(tmp_path):
    r = subprocess.run([sys.executable, "-m", "quadsmc", "robustness", "--fresh", "--no-fly", "--out",
                        str(tmp_path / "r.md")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["error: --fresh and --no-fly: choose one (--fresh flies every "
                                             "cell, --no-fly none)"]
    assert not list(tmp_path.iterdir())


def test_failures_section_lists_the_ablation_and_findings_cover_each_sweep(small, steps, tmp_path):
    bad = rb.reduce_rows([{"failed": True, "position_rmse_m": 9.0, "measurements_rejected": 0,
                           "failure_reason": "tilt beyond envelope_tilt = 1.3 rad"}] * 2)
    md = tmp_path / "robustness.md"
    rb.write_markdown(md, small, 3, 1.0, 7, "quadsmc robustness ...", 1.0,
                      [("a failing step", bad), *steps[1:]])
    text = md.read_text()
    failures = text.split("## Failures")[1]
    assert "| ablation: a failing step | tilt beyond envelope_tilt = 1.3 rad: 2 |" in failures
    assert "None: every one" not in failures
    for f, (label, levels, _) in rb.FACTORS.items():
        a = small[(f, levels[0], "rigid_body", "sat", True, "paper")]
        b = small[(f, levels[-1], "rigid_body", "sat", True, "paper")]
        line = next(ln for ln in text.splitlines()
                    if ln.startswith(f"- {label.split(' [')[0].capitalize()} {levels[0]:g} -> "
                                     f"{levels[-1]:g}") and ", rigid_body, sat:" in ln)
        assert f"DE on {a.p50_cm:.2f} -> {b.p50_cm:.2f} cm" in line


def test_an_interrupted_cell_keeps_its_landed_flights_and_resumes_to_the_same_cell(flown, tmp_path):
    from dataclasses import asdict

    from quadsmc.engine import simulate_batch
    from quadsmc.engine.batch import BatchInterrupted

    settings = next(iter(dict(rb.table_configs()).values()))
    landed = []

    def interrupted(base, overrides, on_row=None, **kw):  # Ctrl-C as the third flight lands
        def row(i, *rest):
            on_row(i, *rest)
            landed.append(i)
            if len(landed) == 3:
                raise KeyboardInterrupt
        return simulate_batch(base, overrides, on_row=row, workers=1, **kw)

    part = tmp_path / "part"
    with pytest.raises(BatchInterrupted):
        rb._cached_cell(settings, 6, 1.0, 7, False, part, True, interrupted)
    digest = rb._cell_digest(settings, 6, 1.0, 7)
    assert not (part / f"{digest}.json").exists()
    journaled = (part / ".journal" / digest / "flights.jsonl").read_text().splitlines()
    assert 3 <= len(journaled) < 6
    said = []
    flew = []

    def counting(base, overrides, done=None, **kw):
        flew.extend(i for i in range(len(overrides)) if i not in done)
        return simulate_batch(base, overrides, done=done, **kw)

    resumed, cached = rb._cached_cell(settings, 6, 1.0, 7, False, part, True, counting,
                                      say=said.append)
    assert not cached and len(flew) == 6 - len(journaled)
    assert said and said[0].startswith(f"resuming: {len(journaled)} of 6 flights")
    whole, _ = rb._cached_cell(settings, 6, 1.0, 7, False, tmp_path / "whole")
    assert {**asdict(resumed), "seconds": 0} == {**asdict(whole), "seconds": 0}
    assert not (part / ".journal").exists()  # the journal goes once its cell is stored
    # a killed run's leftovers are pruned with the cells no run uses
    (part / ".journal" / "0123456789abcdef01234567").mkdir(parents=True)
    (part / f".{digest}.json.tmp").write_text("{")
    removed = rb.remove_stale(part, {digest})
    assert len(removed) == 2 and not (part / ".journal").exists()
    assert (part / f"{digest}.json").exists()


def test_ctrl_c_in_a_cells_run_says_what_is_kept_and_exits_130(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from quadsmc.cli import app
    from quadsmc.engine.batch import BatchInterrupted

    def stop(*args, **kw):
        raise BatchInterrupted(12, 40)

    monkeypatch.setattr(rb, "tables", stop)
    res = CliRunner().invoke(app, ["robustness", "--runs", "40", "--out", str(tmp_path / "r.md")])
    assert res.exit_code == 130
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "12 of 40 flights of the cell in flight are kept" in lines[0]
    assert not (tmp_path / "r.md").exists()
