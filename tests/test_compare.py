"""`quadsmc compare`: every combination on the same seeds; files, fair gains, bad input."""

import csv
import json
import subprocess
import sys

import pytest

from quadsmc.compare import combinations
from quadsmc.control.smc import SMCSpec
from quadsmc.scenario import load_scenario

pytestmark = pytest.mark.slow  # compiles component sets and flies on the engine


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "quadsmc", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=900)


def test_compare_flies_every_combination_on_the_same_seeds(tmp_path):
    r = cli("compare", "paper", "--controllers", "smc,fl", "--estimators", "true_state,luenberger",
            "--runs", "3", "--set", "simulation.duration=1.5", "--set", "metrics.settle_time=0.5",
            "--vary", "vehicle.m=uniform(0.5,0.55)", "--out", "c", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "c" / "flights.csv")))
    assert len(rows) == 12
    by = {}
    for row in rows:
        by.setdefault((row["controller"], row["estimator"]), []).append(
            (row["run"], row["seed"], row["vehicle.m"]))
    draws = list(by.values())
    assert len(draws) == 4 and all(d == draws[0] for d in draws)  # identical seeds and draws
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert set(summary["combinations"]) == {"smc + true_state", "smc + luenberger",
                                            "fl + true_state", "fl + luenberger"}
    # the fair rule's PD gains, printed: kp = lambda (q + k / width), kd = lambda + q + k / width
    assert summary["gains"]["fl"]["kp"][0] == 3.0 * (6.0 + 0.5 / 0.05)
    assert "| fl + luenberger |" in (tmp_path / "c" / "summary.md").read_text()
    for fig in ("position_error.png", "rmse_distributions.png", "chattering.png"):
        assert (tmp_path / "c" / "figures" / fig).stat().st_size > 10_000


def test_compare_refuses_unknown_kinds_in_one_line(tmp_path):
    for args, msg in ((["--controllers", "smc,bang"], "--controllers: unknown kind 'bang'"),
                      (["--estimators", "ekf,ekf"], "--estimators: a kind is listed twice"),
                      (["--tier", "fastest"], "--tier: must be auto, generated or generic")):
        r = cli("compare", "paper", *args, "--out", "c", cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and msg in lines[0], r.stderr
        assert not (tmp_path / "c").exists()


def test_baselines_take_the_smc_they_are_compared_with():
    base = load_scenario("paper", ["controller.k=[1,1,1,2,2,2]", "controller.max_tilt=0.4"])
    combos = combinations(base, ["smc", "pid"], ["ekf", "luenberger"])
    pid = combos[2].scenario.controller
    assert isinstance(pid.match, SMCSpec) and pid.match.k[0] == 1.0 and pid.match.max_tilt == 0.4
    assert combos[3].scenario.estimator.kind == "luenberger"
    assert combos[1].scenario.estimator.p0_std == base.estimator.p0_std  # shared fields carried


def test_every_baselines_gains_are_listed():
    # each built-in controller lists the gains its record holds; SE(3)'s are per axis (3)
    from quadsmc.compare import DEFAULT_CONTROLLERS, fair_gains

    base = load_scenario("paper")
    gains = fair_gains(combinations(base, list(DEFAULT_CONTROLLERS), ["ekf"]))
    assert set(gains) == set(DEFAULT_CONTROLLERS)
    assert all(gains[c] for c in DEFAULT_CONTROLLERS), gains
    lam, c = 3.0, 6.0 + 0.5 / 0.05
    assert gains["se3"]["kx"] == [lam * c] * 3 and gains["se3"]["kv"] == [lam + c] * 3
    assert gains["se3"]["kr"] == [20.0 * (20.0 + 1.0 / 0.05)] * 3
