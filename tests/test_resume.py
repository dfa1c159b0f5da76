"""Interruptible, resumable Monte Carlo: draws keyed by (seed, flight, field), a journal in --out
that survives SIGKILL, Ctrl-C that stops within a second, and a resumed run whose runs.csv is
bitwise the uninterrupted one's."""

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from quadsmc.montecarlo import parse_variation, plan
from quadsmc.scenario import load_scenario


def test_draws_depend_on_seed_flight_and_field_only():
    base = load_scenario("paper")
    m, k = parse_variation("vehicle.m=uniform(0.45,0.6)"), parse_variation("controller.k.0=normal(1,0.1)")
    w = parse_variation("wind.mean.0=choice(0,1,2)")
    _, small, _ = plan(base, 10, [m, k])
    _, large, _ = plan(base, 300, [m, k])
    assert np.array_equal(small, large[:10])  # extending a sweep keeps its flights
    _, swapped, _ = plan(base, 10, [w, k, m])
    assert np.array_equal(swapped[:, [2, 1]], small)  # other fields and their order do not matter
    _, other, _ = plan(load_scenario("paper", seed=1), 10, [m, k])
    assert not np.array_equal(other, small)


ARGS = ["montecarlo", "paper", "--runs", "80", "--set", "simulation.duration=3",
        "--set", "metrics.settle_time=1", "--vary", "vehicle.m=uniform(0.45,0.6)",
        "--vary", "controller.k.0=choice(0.2,1)",
        "--tier", "generic"]  # a flight at a time, whatever the cache holds (lanes land 64 at once)


def _start(out, cwd):
    return subprocess.Popen([sys.executable, "-m", "quadsmc", *ARGS, "--out", out], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_lines(path, n, proc, timeout=600):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.exists() and path.read_text().count("\n") >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before {n} flights landed: {proc.stderr.read()}")
        time.sleep(0.05)
    pytest.fail("no flights landed")


@pytest.mark.slow
def test_killed_and_interrupted_runs_resume_to_the_same_runs_csv(tmp_path):
    full = subprocess.run([sys.executable, "-m", "quadsmc", *ARGS, "--out", "full"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=900)
    assert full.returncode == 0, full.stderr
    reference = (tmp_path / "full" / "runs.csv").read_bytes()
    assert not (tmp_path / "full" / ".journal").exists()  # a finished folder keeps no journal

    journal = tmp_path / "killed" / ".journal" / "flights.jsonl"
    proc = _start("killed", tmp_path)
    _wait_for_lines(journal, 30, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = journal.read_text().count("\n")
    assert 30 <= kept < 80
    again = subprocess.run([sys.executable, "-m", "quadsmc", *ARGS, "--out", "killed"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {kept} of 80 flights" in again.stderr
    assert (tmp_path / "killed" / "runs.csv").read_bytes() == reference  # nothing lost, same rows

    journal = tmp_path / "stopped" / ".journal" / "flights.jsonl"
    proc = _start("stopped", tmp_path)
    _wait_for_lines(journal, 20, proc)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.perf_counter() - t0 < 1.5 and proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert "interrupted:" in lines[-1] and "run the same command again" in lines[-1]
    assert "Traceback" not in err
    again = subprocess.run([sys.executable, "-m", "quadsmc", *ARGS, "--out", "stopped"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "stopped" / "runs.csv").read_bytes() == reference


@pytest.mark.slow
@pytest.mark.parametrize("out", [["--out", "o"], ["--out", "a/b/c"], []])  # [] is results/...
def test_a_bad_draw_leaves_nothing_behind(tmp_path, out):
    r = subprocess.run([sys.executable, "-m", "quadsmc", "montecarlo", "paper", "--runs", "20",
                        "--set", "simulation.duration=1", "--set", "metrics.settle_time=0.5",
                        "--vary", "vehicle.m=uniform(0.5,200)",
                        *out], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "vehicle.m" in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_an_interrupted_compare_resumes_to_the_same_flights(tmp_path):
    import csv

    args = [sys.executable, "-m", "quadsmc", "compare", "paper", "-c", "smc,pid", "-e", "ekf",
            "--runs", "40", "--set", "simulation.duration=2", "--set", "metrics.settle_time=1",
            "--tier", "generic"]  # a flight at a time: on a compiled kernel they all land at once
    full = subprocess.run([*args, "--out", "full"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=900)
    assert full.returncode == 0, full.stderr
    proc = subprocess.Popen([*args, "--out", "cut"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    journals = tmp_path / "cut" / ".journal"
    t0 = time.time()
    while time.time() - t0 < 600 and proc.poll() is None:  # the second combination part-way
        files = list(journals.rglob("flights.jsonl")) if journals.exists() else []
        if sum(f.read_text().count("\n") for f in files) >= 50:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted:" in err.strip().splitlines()[-1], err
    again = subprocess.run([*args, "--out", "cut"], cwd=tmp_path, capture_output=True, text=True,
                           timeout=900)
    assert again.returncode == 0, again.stderr
    assert "resuming: 40 of 40 flights" in again.stderr  # the first combination is not flown again

    def rows(folder):  # every column but the compute time, which no two runs share
        with open(tmp_path / folder / "flights.csv") as fh:
            return [{k: v for k, v in r.items() if "compute" not in k} for r in csv.DictReader(fh)]

    assert rows("cut") == rows("full") and len(rows("full")) == 80
