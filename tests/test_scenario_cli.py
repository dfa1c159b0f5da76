"""Scenario validation and the CLI: one-line errors with exit 2, atomic results, round trips."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import quadsmc
from quadsmc.scenario import Scenario, ScenarioError, load_scenario, packaged_scenarios


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "quadsmc", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_packaged_default_and_toml_round_trip(tmp_path):
    sc = load_scenario("paper")
    assert sc.name == "paper" and sc.simulation.duration == 20.0 and sc.simulation.dt == 0.001
    assert sc.reference.position.kind == "helix" and len(sc.disturbances) >= 1
    f = tmp_path / "s.toml"
    f.write_text(sc.to_toml())
    assert load_scenario(f) == sc
    assert {"paper", "climb", "hover"} <= set(packaged_scenarios())


def test_every_field_has_a_description():
    from quadsmc import disturbances as dm
    from quadsmc import references as rm
    from quadsmc.params import QuadParams

    specs = [getattr(mod, n) for mod in (rm, dm) for n in dir(mod)
             if isinstance(getattr(mod, n), type) and "encode" in vars(getattr(mod, n))]
    sections = [Scenario, QuadParams, *specs, *[Scenario.model_fields[n].annotation for n in
                                              ("simulation", "initial", "reference", "controller",
                                               "metrics")]]
    assert len(specs) == 14
    for model in sections:
        for name, fld in model.model_fields.items():
            assert name == "kind" or fld.description, f"{model.__name__}.{name} has no description"


def test_overrides_and_seed():
    sc = load_scenario("paper", ["controller.switching=sign", "controller.k=[1,1,1,2,2,2]",
                                 "disturbances.0.start=3.5"], seed=7)
    assert sc.controller.switching == "sign" and sc.controller.k == (1, 1, 1, 2, 2, 2)
    assert sc.disturbances[0].start == 3.5 and sc.simulation.seed == 7


BAD = {
    "wrong_type.toml": ('[simulation]\nduration = "long"\n', "simulation.duration"),
    "unknown_key.toml": ("[controller]\ngain = 3\n", "controller.gain"),
    "negative_dt.toml": ("[simulation]\ndt = -0.001\n", "simulation.dt"),
    "nan.toml": ("[simulation]\nduration = nan\n", "simulation.duration"),
    "inf.toml": ("[initial]\nposition = [inf, 0.0, 0.0]\n", "initial.position"),
    "syntax.toml": ("[simulation\nduration = 3\n", "not valid TOML"),
    "switching.toml": ('[controller]\nswitching = "bang"\n', "controller.switching"),
    "gains.toml": ("[controller]\nk = [1.0, 2.0]\n", "controller.k"),
    "ref_kind.toml": ('[reference.position]\nkind = "spiral"\n', "reference.position"),
    "negative_lambda.toml": ("[controller]\nlambda = [1, 1, -1, 1, 1, 1]\n", "lambda"),
    "settle.toml": ("[metrics]\nsettle_time = 30.0\n", "metrics.settle_time"),
    "unknown_section.toml": ("[wind]\nspeed = 3\n", "wind"),
    "negative_r.toml": ("[estimator.measurement_std]\nposition = [0.01, -0.01, 0.01]\n",
                        "estimator.measurement_std"),
    "p0.toml": ("[estimator]\np0_std = [0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]\n", "estimator"),
    "sample_rate.toml": ("[simulation]\ncontrol_every = 2\n[sensors]\nsample_every = 3\n",
                         "sensors.sample_every"),
    "estimator_kind.toml": ('[estimator]\nkind = "kalman"\n', "estimator.kind"),
    "process_model.toml": ('[estimator]\nprocess_model = "euler"\n', "estimator.process_model"),
}


@pytest.mark.parametrize("name", sorted(BAD))
@pytest.mark.slow
def test_malformed_scenarios_give_one_line_and_exit_2(tmp_path, name):
    text, field = BAD[name]
    (tmp_path / name).write_text(text)
    r = cli("run", name, "--out", "out", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert field in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir()] == [name]  # nothing half-written
    with pytest.raises(ScenarioError):
        load_scenario(tmp_path / name)


@pytest.mark.parametrize("args,field", [
    (["missing.toml"], "not found"),
    (["paper", "--set", "controller.k"], "key=value"),
    (["paper", "--set", "simulation.dt=0"], "simulation.dt"),
    (["nonexistent_name"], "packaged"),
])
def test_bad_command_lines(tmp_path, args, field):
    r = cli("run", *args, "--out", "out", cwd=tmp_path)
    assert r.returncode == 2 and field in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_montecarlo_refuses_an_unknown_tier(tmp_path):
    r = cli("montecarlo", "paper", "--runs", "2", "--tier", "fast", "--out", "out", cwd=tmp_path)
    assert r.returncode == 2 and "--tier" in r.stderr and "generated" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_run_writes_results_and_scenario_reproduces(tmp_path):
    r = cli("run", "paper", "--set", "simulation.duration=3.0", "--out", "a", "--python",
            "--format", "npz,csv,mat,parquet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    a = tmp_path / "a"
    for f in ["metrics.json", "timeseries.csv", "timeseries.npz", "timeseries.mat",
              "timeseries.parquet", "scenario.toml"]:
        assert (a / f).is_file()
    figs = sorted(p.name for p in (a / "figures").iterdir())
    assert figs == ["estimation_error.png", "fig3_position_tracking.png", "fig4_attitude_tracking.png",
                    "fig5_control_inputs.png", "fig6_trajectory_3d.png", "nis.png",
                    "sliding_surfaces.png"]
    m = json.loads((a / "metrics.json").read_text())
    for key in ["position_rmse_m", "yaw_rmse_rad", "max_tilt_rad", "thrust_total_variation_N_per_s",
                "rotor_saturation_fraction"]:
        assert np.isfinite(m[key])
    npz = np.load(a / "timeseries.npz")
    assert {"t", "X", "X_hat", "reference", "U_cmd", "U", "rotor_speeds", "S"} <= set(npz.files)
    # the CSV, the Parquet table and the MATLAB file read back exactly what the NPZ holds
    header = (a / "timeseries.csv").read_text().splitlines()[0].split(",")
    per_step = [k for k in npz.files if npz[k].shape[0] == npz["t"].shape[0]]
    blocks = [npz[k].reshape(npz["t"].shape[0], -1).astype(float) for k in per_step]
    assert header[:3] == ["t", "x", "xd"] and len(header) == sum(b.shape[1] for b in blocks)
    csv = np.loadtxt(a / "timeseries.csv", delimiter=",", skiprows=1)
    assert np.array_equal(csv, np.hstack(blocks), equal_nan=True)
    assert set(csv[:, header.index("saturated")]) <= {0.0, 1.0}
    import pyarrow.parquet as pq
    from scipy.io import loadmat

    table = pq.read_table(a / "timeseries.parquet")
    assert table.column_names == header
    assert np.array_equal(table.column("z_hat").to_numpy(), npz["X_hat"][:, 4])
    assert table.schema.field("saturated").type == "bool"
    mat = loadmat(a / "timeseries.mat")
    assert np.array_equal(mat["X"], npz["X"]) and mat["t"].shape == (npz["t"].size, 1)
    assert [str(c[0]) for c in mat["columns"]["X"][0, 0].ravel()][:2] == ["x", "xd"]
    assert mat["metrics"]["position_rmse_m"][0, 0].item() == m["position_rmse_m"]
    r2 = cli("run", str(a / "scenario.toml"), "--out", "b", "--no-figures", "--python", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [
        ".quadsmc", "metrics.json", "scenario.toml", "timeseries.npz"]  # npz is the default
    npz2 = np.load(tmp_path / "b" / "timeseries.npz")
    for k in npz.files:
        assert np.array_equal(npz[k], npz2[k], equal_nan=True), k
    assert json.loads((tmp_path / "b" / "metrics.json").read_text()) == m
    r3 = cli("run", str(a / "scenario.toml"), "--out", "c", "--no-figures", cwd=tmp_path)
    assert r3.returncode == 0, r3.stderr
    assert "engine: generated" in r3.stdout or "engine: generic" in r3.stdout  # compiled by default
    npz3 = np.load(tmp_path / "c" / "timeseries.npz")
    for k in npz.files:  # the engine flies the same numbers
        np.testing.assert_allclose(npz3[k].astype(float), npz[k].astype(float), rtol=1e-9, atol=1e-9)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "c"]  # no temporary leftovers
    r4 = cli("run", "paper", "--format", "npz,xlsx", "--out", "d", cwd=tmp_path)
    assert r4.returncode == 2 and "--format" in r4.stderr and "npz, csv, mat, parquet" in r4.stderr
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
def test_help_explains_options(tmp_path):
    r = cli("run", "--help", cwd=tmp_path)
    assert r.returncode == 0
    for opt in ["--out", "--set", "--seed", "SCENARIO"]:
        assert opt in r.stdout
    r = cli("scenarios", cwd=tmp_path)
    assert r.returncode == 0 and "paper" in r.stdout


def test_help_and_import_do_not_load_the_heavy_modules():
    # `quadsmc --help` and `import quadsmc` stay light: scipy, numba, matplotlib and the
    # scenario models load when something asks for them (the names still resolve)
    code = ("import sys, quadsmc, quadsmc.cli; "
            "heavy = [m for m in ('scipy', 'numba', 'matplotlib', 'pydantic', 'quadsmc.scenario') "
            "if m in sys.modules]; "
            "assert not heavy, heavy; "
            "assert quadsmc.load_scenario('paper').name == 'paper'; "
            "assert 'numba' not in sys.modules and 'scipy.stats' not in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "load_scenario" in dir(quadsmc)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        quadsmc.nope  # noqa: B018


def test_out_never_replaces_what_quadsmc_did_not_write(tmp_path, monkeypatch):
    from quadsmc.results import OutError, check_out, is_results_folder, write_folder_atomically

    monkeypatch.chdir(tmp_path)
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "chapter1.tex").write_text("months of work")
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me")
    for path, msg in ((foreign, "did not write"), (a_file, "is a file"), (Path("."), "current folder"),
                      (tmp_path.parent, "current folder"), (a_file / "sub", "cannot write in")):
        with pytest.raises(OutError, match=msg):
            check_out(path)
    check_out(foreign, force=True)  # --force: the user says so
    check_out(tmp_path / "new" / "deeper")  # not there yet: fine
    (tmp_path / "empty").mkdir()
    check_out(tmp_path / "empty")
    # what quadsmc wrote carries the marker and may be replaced; stale temporaries of a
    # killed writer (a pid that is not running) are removed, a live writer's are not
    stale = tmp_path / ".res.999999999.abc.tmp"
    stale.mkdir()
    live = tmp_path / f".res.{os.getpid()}.abc.tmp"
    live.mkdir()
    write_folder_atomically(tmp_path / "res", lambda d: (d / "metrics.json").write_text("{}"))
    assert is_results_folder(tmp_path / "res") and check_out(tmp_path / "res")
    assert not stale.exists() and live.exists()
    assert (foreign / "chapter1.tex").read_text() == "months of work"


def test_out_is_checked_before_flying(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "data.csv").write_text("1,2,3\n")
    (tmp_path / "f.txt").write_text("x")
    cases = [(["run", "paper"], out, msg) for out, msg in
             (("mine", "did not write"), ("f.txt", "is a file"), (".", "current folder"))]
    cases += [(["montecarlo", "paper", "--runs", "2"], "mine", "did not write"),
              (["compare", "paper", "--runs", "1"], "f.txt", "is a file")]
    for cmd, out, msg in cases:
        r = cli(*cmd, "--out", out, cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and msg in lines[0], (cmd, out, r.stderr)
    assert (tmp_path / "mine" / "data.csv").read_text() == "1,2,3\n"
    assert (tmp_path / "f.txt").read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt", "mine"]


def test_commented_starting_file_reads_back_for_every_scenario_and_kind(tmp_path):
    from quadsmc.scenario import commented_toml

    cases = [load_scenario(n) for n in packaged_scenarios()]
    cases += [load_scenario("paper", [f"controller={{kind='{k}'}}", "estimator={kind='ukf'}"])
              for k in ("pid", "lqr", "se3", "sta")]
    for sc in cases:
        text = commented_toml(sc)
        path = tmp_path / f"{sc.name}.toml"
        path.write_text(text)
        assert load_scenario(path) == sc, sc.name
    paper = commented_toml(load_scenario("paper"))
    assert "dt = 0.001 # plant (RK4) step [s]; > 0, <= 0.1" in paper  # units, ranges, inline
    assert "k = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0] #" in paper


def test_field_listing_has_types_units_ranges_and_defaults():
    from quadsmc.scenario import field_rows

    rows = {r.path: r for r in field_rows(load_scenario("robust_rigid"))}
    dt = rows["simulation.dt"]
    assert (dt.type, dt.unit, dt.bounds, dt.value, dt.default) == ("float", "s", "> 0, <= 0.1",
                                                                   0.001, 0.001)
    assert rows["vehicle.m"].unit == "kg"  # the last [unit] in 'total mass [kg] (Table 1)'
    assert rows["controller.k"].type == "6 floats"
    assert rows["controller.switching"].type == "one of 'sign', 'sat', 'tanh'"
    assert rows["plant.mass_scale"].value == 1.2 and rows["plant.mass_scale"].default == 1.0
    assert "disturbances.0.start" in rows and "estimator.gate_probability" in rows
    assert [r.path for r in field_rows(load_scenario("paper"), "disturbances.1")] == [
        "disturbances.1.force", "disturbances.1.torque", "disturbances.1.kind",
        "disturbances.1.start", "disturbances.1.duration"]


@pytest.mark.parametrize("overrides,msg", [
    (["simulation.durration=2"], "simulation.durration: unknown field (did you mean 'duration'?)"),
    (["disturbances.0.strat=1"], "disturbances.0.strat: unknown field (did you mean 'start'?)"),
    (["reference.position.radus=2"], "(did you mean 'radius'?)"),
    (["controller.swiching='sign'"], "(did you mean 'switching'?)"),
    (["wind.mean=[3,0]"], "wind.mean: expected 3 values (x, y, z), got 2"),
    (["wind.mean=[3,0,0,0]"], "wind.mean: expected 3 values (x, y, z), got 4"),
    (["controller.k=[1,2]"], "controller.k: expected 6 values (x, y, z, psi, theta, phi), got 2"),
    (["controller.k.9=1"], "9 is not a valid index of controller.k (0..5)"),
])
def test_errors_name_what_is_allowed(overrides, msg):
    with pytest.raises(ScenarioError) as exc:
        load_scenario("paper", overrides)
    assert msg in str(exc.value)


def test_index_into_a_defaulted_vector_and_errors_with_file_and_line(tmp_path):
    sc = load_scenario("paper", ["controller.k.0=2", "initial.position.2=0.5"])
    assert sc.controller.k == (2.0, 0.5, 0.5, 1.0, 1.0, 1.0) and sc.initial.position == (1.0, 0.0, 0.5)
    with pytest.raises(ScenarioError, match="did you mean 'paper'"):
        load_scenario("papr")
    f = tmp_path / "mine.toml"
    f.write_text('name = "mine"\n[simulation]\nduration = 3.0\n\n[[disturbances]]\nkind = "gust"\n'
                 '[[disturbances]]\nkind = "step"\nstart = -1.0\n')
    with pytest.raises(ScenarioError) as exc:
        load_scenario(f)
    assert str(exc.value).startswith("disturbances.1.start:") and f"({f}, line 9)" in str(exc.value)
    f.write_text('[simulation]\nduration = 3.0\n[controller]\n# gains\nk = [1.0, 2.0]\n')
    with pytest.raises(ScenarioError, match=r"expected 6 values .*, got 2 \(.*mine.toml, line 5\)"):
        load_scenario(f)
    with pytest.raises(ScenarioError) as exc:  # set on the command line: no file line to name
        load_scenario(f, ["controller.k=[1]"])
    assert "line" not in str(exc.value)


@pytest.mark.slow
def test_version_fields_show_and_the_default_out(tmp_path):
    r = cli("--version", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("quadsmc ")
    r = cli("fields", "estimator.measurement_std", cwd=tmp_path)
    assert r.returncode == 0 and "estimator.measurement_std.position" in r.stdout and "[m]" in r.stdout
    r = cli("fields", "contrler", cwd=tmp_path)
    assert r.returncode == 2 and "did you mean 'controller'" in r.stderr
    r = cli("show", "paper", "--set", "simulation.duration=0.5", "--set", "metrics.settle_time=0.1",
            cwd=tmp_path)
    assert r.returncode == 0
    (tmp_path / "my_flight.toml").write_text(r.stdout)
    assert load_scenario(tmp_path / "my_flight.toml").simulation.duration == 0.5
    r = cli("run", "my_flight.toml", "--python", "--no-figures", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    # the folder is named after the file, not after the name inside it (paper)
    assert (tmp_path / "results" / "my_flight" / "metrics.json").is_file()
    assert not (tmp_path / "results" / "paper").exists()


@pytest.mark.parametrize("command", ["run", "montecarlo"])
def test_an_error_validation_did_not_foresee_is_one_line_and_writes_nothing(command, tmp_path,
                                                                            monkeypatch):
    from typer.testing import CliRunner

    import quadsmc.engine
    from quadsmc.cli import app

    def broken(*args, **kw):  # what a build step that validation missed would raise
        return 1 / 0

    monkeypatch.setattr(quadsmc.engine, "simulate_fast", broken)
    monkeypatch.setattr(quadsmc.engine, "simulate_batch", broken)
    out = tmp_path / "out"
    args = [command, "paper", "--out", str(out), *(["--runs", "3"] if command == "montecarlo" else [])]
    monkeypatch.delenv("QUADSMC_DEBUG", raising=False)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        "error: the flight cannot be flown: ZeroDivisionError: division by zero "
        "(QUADSMC_DEBUG=1 shows where)"]
    assert not out.exists()
    monkeypatch.setenv("QUADSMC_DEBUG", "1")
    res = CliRunner().invoke(app, args)
    assert isinstance(res.exception, ZeroDivisionError)  # the traceback, for a bug report
