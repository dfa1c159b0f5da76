"""The compiled engine against the Python path, the batch, and Monte Carlo."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

import quadsmc
from quadsmc.engine import flight_seeds, simulate_batch, simulate_fast
from quadsmc.scenario import load_scenario

pytestmark = pytest.mark.slow  # compiles component sets and flies on the engine


def assert_same(a, b, tol=1e-9):
    assert a.arrays.keys() == b.arrays.keys()
    for k in a.arrays:
        x, y = a.arrays[k].astype(float), b.arrays[k].astype(float)
        assert x.shape == y.shape, k
        both_nan = np.isnan(x) & np.isnan(y)
        assert not np.any(np.isnan(x) ^ np.isnan(y)), k
        err = np.abs(np.where(both_nan, 0.0, x - y))
        # relative to the magnitude: a failed flight's states grow large before it is stopped
        assert np.all(err <= tol * np.maximum(1.0, np.abs(np.where(both_nan, 0.0, y)))), k
    for k, v in b.metrics.items():
        if isinstance(v, float) or isinstance(v, list):
            assert a.metrics[k] == pytest.approx(v, rel=1e-9, abs=1e-12, nan_ok=True), k
        else:
            assert a.metrics[k] == v, k


@pytest.mark.parametrize("estimator", ["ekf", "true_state", "finite_difference"])
@pytest.mark.parametrize("name", sorted(quadsmc.packaged_scenarios()))
def test_fast_engine_matches_python_path(name, estimator):
    sc = load_scenario(name, ["simulation.duration=4.0", f"estimator.kind='{estimator}'"])
    assert_same(simulate_fast(sc), quadsmc.simulate(sc))


def test_fast_engine_matches_with_every_option():
    # slower control and sensor rates, gating, plant noise, a sampled initial error, position fix
    sc = load_scenario("lemniscate", [
        "simulation.duration=3.0", "simulation.control_every=2", "sensors.sample_every=4",
        "sensors.measured='position'", "estimator.gate_probability=0.99",
        "estimator.sample_initial_error=true", "controller.switching='sign'",
        "estimator.process_model='rotated_thrust'", "reference.yaw={kind='ramp', rate=0.3}",
        "plant_noise.accel_noise_density=[0.1, 0.1, 0.1, 0.1, 0.1, 0.1]"])
    fast, slow = simulate_fast(sc), quadsmc.simulate(sc)
    assert_same(fast, slow)
    assert slow.metrics["measurements_rejected"] > 0  # gating really ran on both paths


def test_batch_rows_equal_single_flights_in_order():
    base = load_scenario("paper", ["simulation.duration=2.0", "metrics.settle_time=1.0"])
    seeds = flight_seeds(7, 4)
    assert len(set(seeds)) == 4 and seeds == flight_seeds(7, 4)
    overrides = [[f"simulation.seed={s}", f"vehicle.m={m}"] for s, m in zip(seeds, [0.5, 0.52, 0.55, 0.6],
                                                                             strict=True)]
    batch = simulate_batch(base, overrides, record_every=10, workers=2)
    assert len(batch.rows) == 4 and batch.failures == 0
    for ov, row, ser in zip(overrides, batch.rows, batch.series, strict=True):
        single = simulate_fast(load_scenario("paper", ["simulation.duration=2.0",
                                                       "metrics.settle_time=1.0", *ov]))
        assert row == single.metrics
        assert ser["X"].shape == (200, 12)
        np.testing.assert_array_equal(ser["X"], single.X[::10])
    assert len({r["position_rmse_m"] for r in batch.rows}) == 4


def test_batch_keeps_failures_and_goes_on():
    base = load_scenario("paper", ["simulation.duration=5.0", "metrics.settle_time=0.5"])
    batch = simulate_batch(base, [[], ["estimator.kind='finite_difference'"], []])
    assert [r["failed"] for r in batch.rows] == [False, True, False]
    assert batch.rows[1]["failure_time_s"] < 5.0 and "envelope" in batch.rows[1]["failure_reason"]


def test_montecarlo_cli_writes_and_reproduces(tmp_path):
    args = [sys.executable, "-m", "quadsmc", "montecarlo", "paper", "--runs", "6",
            "--set", "simulation.duration=2.0", "--set", "metrics.settle_time=1.0",
            "--vary", "vehicle.m=uniform(0.45, 0.6)", "--vary", "controller.k.0=choice(0.2, 1.0)"]
    r1 = subprocess.run([*args, "--out", "a"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r1.returncode == 0, r1.stderr
    r2 = subprocess.run([*args, "--out", "b"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r2.returncode == 0, r2.stderr
    a = (tmp_path / "a" / "runs.csv").read_text()
    assert a == (tmp_path / "b" / "runs.csv").read_text()
    rows = list(csv.DictReader(a.splitlines()))
    assert len(rows) == 6 and all(0.45 <= float(r["vehicle.m"]) <= 0.6 for r in rows)
    assert {float(r["controller.k.0"]) for r in rows} <= {0.2, 1.0}
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["failures"] == 0
    pr = summary["metrics"]["position_rmse_m"]
    vals = [float(r["position_rmse_m"]) for r in rows]
    assert pr["mean"] == pytest.approx(np.mean(vals)) and pr["p50"] == pytest.approx(np.median(vals))
    # the distributions, and each metric against each drawn field
    assert sorted(f.name for f in (tmp_path / "a" / "figures").iterdir()) == [
        "histograms.png", "vary_controller_k_0.png", "vary_vehicle_m.png"]
    # the compute cost per step is reported, and is a flight's loop time (a 2-s flight of
    # 2000 steps: its share of its block in lanes, 0.3-2 us/step, up to 1000 on its own), not
    # the wall time of the whole command (seconds: thousands of us/step)
    us = summary["compute_us_per_step_median"]
    assert 0.1 < us < 1000.0
    assert f"{us:.2f} us/step" in r1.stdout


@pytest.mark.parametrize("vary,msg", [
    ("vehicle.mass=uniform(1,2)", "not a numeric field"),
    ("vehicle.m=uniform(2,1)", "a < b"),
    ("vehicle.m=gauss(1,2)", "DIST must be"),
    ("vehicle.m=uniform(-2,-1)", "vehicle.m"),
    ("vehicle.m", "FIELD=DIST"),
])
def test_montecarlo_bad_vary(tmp_path, vary, msg):
    r = subprocess.run([sys.executable, "-m", "quadsmc", "montecarlo", "--runs", "2", "--vary", vary,
                        "--out", "o"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_a_flight_that_raises_fails_the_same_way_on_both_paths():
    from dataclasses import replace

    from quadsmc.engine.single import fly_compiled
    from quadsmc.sim import build, finish, python_loop, run

    sc = load_scenario("paper", ["simulation.duration=1.0", "metrics.settle_time=0.5"])
    cp = build(sc)
    est = replace(cp.estimator, cfg=cp.estimator.cfg._replace(R=-np.eye(6)))  # S not positive-definite
    cp = replace(cp, estimator=est)
    fast = fly_compiled(cp, sc).metrics
    slow = finish(sc, cp, *run(cp, python_loop(cp))).metrics
    for m in (fast, slow):
        assert m["failed"] and m["failure_reason"].startswith("LinAlgError")
        assert m["failure_time_s"] == 0.0
    assert fast["failure_reason"] == slow["failure_reason"]


@pytest.mark.parametrize("controller,estimator", [
    ("pid", "true_state"), ("lqr", "true_state"), ("backstepping", "true_state"), ("fl", "true_state"),
    ("sta", "true_state"), ("se3", "true_state"), ("smc", "ukf"), ("smc", "luenberger")])
def test_fast_engine_matches_python_path_for_the_baselines(controller, estimator):
    sc = load_scenario("paper", ["simulation.duration=1.5", "metrics.settle_time=0.5",
                                 f"controller={{kind='{controller}'}}", f"estimator.kind='{estimator}'"])
    assert_same(simulate_fast(sc), quadsmc.simulate(sc))


def test_auto_compiles_a_cheap_generated_kernel_until_it_has_spent_the_loops_compile(monkeypatch):
    """A short flight whose components' generic loop is not compiled: "auto" compiles the
    generated kernel while it is the cheaper compile, until the process has spent the generic
    loop's compile on such kernels (a sweep over many structures then compiles the loop)."""
    from quadsmc.engine import single

    estimates = {"generic": 10.0, "generated": 3.0}
    monkeypatch.setattr(single, "compile_estimate", lambda kind, n_ops=1: estimates[kind])
    monkeypatch.setattr("quadsmc.engine.generate.is_compiled", lambda gen: False)
    monkeypatch.setattr(single, "_cheap", {"seconds": 0.0})
    flight = single.build(quadsmc.load_scenario("paper", ["simulation.duration=0.5",
                                                         "metrics.settle_time=0"]))
    compiled_loop = {"yes": False}
    monkeypatch.setattr(single, "loop_is_compiled", lambda functions: compiled_loop["yes"])
    tiers = [single.decide_tier(flight, "auto")[1] for _ in range(4)]
    assert tiers[:3] == ["generated"] * 3 and tiers[3].startswith("generic (")  # 3 x 3 s <= 10 s
    monkeypatch.setattr(single, "_cheap", {"seconds": 0.0})
    compiled_loop["yes"] = True  # the loop is compiled: short flights fly it
    assert single.decide_tier(flight, "auto")[1].startswith("generic (")
    compiled_loop["yes"] = False
    estimates["generated"] = 12.0  # dearer than the loop
    assert single.decide_tier(flight, "auto")[1].startswith("generic (")


def test_auto_compiles_a_generated_kernel_only_when_its_steps_pay_for_it(monkeypatch):
    from quadsmc.engine import single

    monkeypatch.setattr(single, "compile_estimate", lambda kind, n_ops=1: 30.0)
    assert not single.worth_compiling(7000, 1_200_000)  # 7 s saved, 30 s to compile
    assert not single.worth_compiling(7000, 4_500_000)  # 27 s saved
    assert single.worth_compiling(7000, 6_000_000)  # 36 s
    monkeypatch.setattr(single, "compile_estimate", lambda kind, n_ops=1: 2.0)
    assert not single.worth_compiling(7000, 500_000)  # never below COMPILE_AT_STEPS
    assert single.worth_compiling(7000, single.COMPILE_AT_STEPS)


def test_compiles_are_remembered_and_logged_where_asked(tmp_path, monkeypatch):
    from quadsmc.engine import single

    monkeypatch.setenv("QUADSMC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("QUADSMC_COMPILE_LOG", str(tmp_path / "log.jsonl"))
    single.remember_compile("generated", 12.0, 3000, "abc123")
    single.remember_compile("generic", 30.0, what="smc+ekf")
    assert single.compile_estimate("generated", 6000) == pytest.approx(24.0)
    assert single.compile_estimate("generic") == pytest.approx(30.0)
    lines = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [(x["kind"], x["what"], x["seconds"]) for x in lines] == [
        ("generated", "abc123", 12.0), ("generic", "smc+ekf", 30.0)]
    assert "test_compiles_are_remembered" in lines[0]["test"]
