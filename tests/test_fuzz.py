"""Hostile input, fuzzed: 2000 seeded mutations of the packaged scenarios, of --set values and
of --vary draws. Each is either accepted or refused with one ScenarioError line naming a field;
nothing else may escape. Every accepted scenario is built and flown briefly: a flight either
produces finite metrics or says why it failed."""

import math

import numpy as np
import pytest

from quadsmc.components import ComponentError
from quadsmc.montecarlo import parse_variation, plan
from quadsmc.scenario import (
    ScenarioError,
    apply_overrides,
    load_scenario,
    packaged_scenarios,
    validate_scenario,
)

pytestmark = pytest.mark.slow

HOSTILE = ["1.5", "", "x" * 5000, True, False, 0, -1, 1e200, -1e200, 1e-200, 0.0, 2.5, 10**30,
           float("nan"), float("inf"), -float("inf"), [], [1.0], [1.0, 2.0], [0.0] * 20000,
           {"a": 1}, {}, "sign", "paper", [[1.0]], [True, 1.0, 2.0], ["a", "b", "c"]]


def _deep(n: int) -> list:
    v: list = [1.0]
    for _ in range(n):
        v = [v]
    return v


def _leaves(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(node, list) and node and all(isinstance(x, dict) for x in node):
        for i, v in enumerate(node):
            yield from _leaves(v, (*path, i))
    else:
        yield path


def _set(node, path, value):
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def _mutate(rng, data):
    """One hostile change to a resolved scenario's plain data."""
    leaves = list(_leaves(data))
    path = leaves[rng.integers(len(leaves))]
    what = rng.integers(8)
    if what == 0:  # a hostile value
        _set(data, path, HOSTILE[rng.integers(len(HOSTILE))])
    elif what == 1:  # deeply nested
        _set(data, path, _deep(int(rng.integers(20, 3000))))
    elif what == 2:  # an unknown key beside it
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        parent["zzz_" + str(rng.integers(100))] = 1.0
    elif what == 3:  # a key removed (its default comes back)
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        parent.pop(path[-1], None)
    elif what == 4:  # a vector of the wrong length or with one bad entry
        _set(data, path, [float(x) for x in rng.normal(size=int(rng.integers(0, 14)))])
    elif what == 5:  # a physical number scaled far out
        _set(data, path, float(rng.choice([-1, 1]) * 10.0 ** rng.integers(-300, 300)))
    elif what == 6:  # a component kind that does not exist
        data["controller" if rng.random() < 0.5 else "estimator"]["kind"] = "nope" + str(rng.integers(9))
    else:  # many disturbances, or many gusts
        data["disturbances"] = [{"kind": "gust", "start": 1.0, "duration": 0.5, "force": [0.1, 0, 0]}
                                ] * int(rng.integers(1, 30000))
    return data


def _fly_briefly(sc):
    """Build and fly the first 20 steps on the Python path: metrics finite, or failed with a reason."""
    from quadsmc.sim import simulate

    short = load_scenario("paper")  # the mutated scenario, cut to 20 steps, settling at once
    data = sc.to_dict()
    data["simulation"]["duration"] = 20 * sc.simulation.dt
    data["metrics"]["settle_time"] = 0.0
    short = validate_scenario(data)
    try:
        result = simulate(short)
    except ComponentError:
        return "refused"
    m = result.metrics
    if m["failed"]:
        assert m["failure_reason"], m
        return "failed"
    for k in ("position_rmse_m", "max_tilt_rad", "yaw_rmse_rad"):
        assert math.isfinite(m[k]), (k, m)
    return "flew"


def test_2000_mutated_scenarios_are_refused_in_one_line_or_fly():
    names = sorted(packaged_scenarios())
    bases = {n: load_scenario(n).to_dict() for n in names}
    outcome = {"refused": 0, "accepted": 0}
    flown = {"flew": 0, "failed": 0, "refused": 0}
    accepted = []
    for i in range(2000):
        rng = np.random.default_rng(i)
        import copy

        data = _mutate(rng, copy.deepcopy(bases[names[i % len(names)]]))
        try:
            sc = validate_scenario(data)
        except ScenarioError as exc:
            msg = str(exc)
            assert msg and "\n" not in msg and len(msg) < 1500, (i, msg)
            outcome["refused"] += 1
            continue
        outcome["accepted"] += 1
        accepted.append((i, sc))
    assert outcome["refused"] > 500 and outcome["accepted"] > 200, outcome
    for _i, sc in accepted[::3]:  # a third of them flown, 20 steps each
        flown[_fly_briefly(sc)] += 1
    assert flown["flew"] > 50, flown


def test_fuzzed_set_and_vary_values_are_refused_in_one_line():
    rng = np.random.default_rng(7)
    keys = ["simulation.duration", "controller.k", "controller.k.9", "disturbances.0.force.0.a",
            "wind.dryden.length", "estimator.p0_std", "vehicle.m", "initial.position.1",
            "sensors.faults.outlier_fraction", "simulation.control_every", "a" * 300, "x." * 40]
    values = ["1.5", '"1.5"', "true", "[" * 3000 + "1" + "]" * 3000, "[0,200,50]", "1e400",
              "[1e200]*12", "nan", "-1", "{a=1}", "[]", "0", "inf", "'sat'", "[1,2,3,4,5,6]"]
    for _ in range(300):
        item = f"{keys[rng.integers(len(keys))]}={values[rng.integers(len(values))]}"
        try:
            load_scenario("paper", [item])
        except ScenarioError as exc:
            assert "\n" not in str(exc) and str(exc), item
    base = load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0"])
    for text in ["vehicle.m=uniform(0.5,200)", "vehicle.m=normal(0.5,100)", "vehicle.m=choice(-1,1)",
                 "simulation.control_every=uniform(1,3)", "controller.k.0=uniform(1e300,1e301)",
                 "wind.dryden.length.0=choice(0,1)", "estimator.p0_std.3=normal(0,1)",
                 "vehicle.nope=uniform(0,1)", "controller.switching=choice(1,2)"]:
        try:
            v = parse_variation(text)
            plan(base, 50, [v])
        except ScenarioError as exc:
            assert "\n" not in str(exc) and str(exc), text


def test_overrides_into_values_and_sizes_are_refused():
    for item, msg in [("disturbances.0.force.0.a=1", "is a value, not a table"),
                      ("controller.k.9=1", "not a valid index"),
                      ("simulation.duration=" + "[" * 5000 + "1" + "]" * 5000, "nested"),
                      ("wind.gusts=[" + ",".join(["{start=1.0}"] * 20001) + "]", "entries"),
                      ("name='" + "n" * 200_000 + "'", "characters")]:
        with pytest.raises(ScenarioError, match=msg):
            load_scenario("paper", [item])
    with pytest.raises(ScenarioError, match="characters"):
        load_scenario("p" * 5000)
    data = apply_overrides(load_scenario("paper").to_dict(), ["simulation.duration=3"])
    assert validate_scenario(data).simulation.duration == 3.0


def test_fuzzed_files_on_the_command_line_exit_2_in_one_line_and_write_nothing(tmp_path):
    """A hundred mutated scenario files through `quadsmc run` itself (in-process): exit 2
    with one `error:` line naming a field and nothing written, or a clean flight."""
    import copy

    import tomli_w
    from typer.testing import CliRunner

    from quadsmc.cli import app
    from quadsmc.scenario import _tomlable

    runner = CliRunner()
    names = sorted(packaged_scenarios())
    bases = {n: load_scenario(n, ["simulation.duration=0.02", "metrics.settle_time=0"]).to_dict()
             for n in names}
    counts = {"refused": 0, "flew": 0}
    for i in range(100):
        rng = np.random.default_rng(10_000 + i)
        data = _mutate(rng, copy.deepcopy(bases[names[i % len(names)]]))
        case = tmp_path / f"case{i}"
        case.mkdir()
        try:
            text = tomli_w.dumps(_tomlable(data))
        except (TypeError, ValueError, RecursionError):
            continue  # not expressible as TOML (e.g. nan inside a nested list): not an input
        (case / "s.toml").write_text(text)
        r = runner.invoke(app, ["run", str(case / "s.toml"), "--out", str(case / "out"),
                                "--python", "--no-figures"])
        assert r.exception is None or isinstance(r.exception, SystemExit), (i, repr(r.exception))
        if r.exit_code == 2:
            lines = r.stderr.strip().splitlines() if r.stderr_bytes else r.output.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error: ") and ":" in lines[0][7:], (i, lines)
            assert sorted(p.name for p in case.iterdir()) == ["s.toml"], i  # nothing written
            counts["refused"] += 1
        else:
            assert r.exit_code == 0, (i, r.output[-500:])
            counts["flew"] += 1
    assert counts["refused"] > 40 and counts["flew"] > 8, counts
