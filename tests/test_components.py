"""The component protocol: user components on both paths, by file, module or entry point;
the public builders used outside quadsmc's loop; bad components named in one line."""

import csv
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from test_engine import assert_same

import quadsmc
from quadsmc import components
from quadsmc.components import ComponentError
from quadsmc.engine import simulate_batch, simulate_fast
from quadsmc.mixer import mix
from quadsmc.scenario import load_scenario
from quadsmc.sim import build_controller, build_plant, build_reference, initial_state

ROOT = Path(__file__).resolve().parents[1]
PD = f"{ROOT / 'examples' / 'pd_controller.py'}:PD"
SHORT = ["simulation.duration=3.0", "metrics.settle_time=1.0"]


@pytest.mark.slow
def test_user_controller_flies_the_same_on_both_paths_and_in_a_batch():
    sc = load_scenario("paper", [*SHORT, f"controller={{kind='{PD}', kp=[3,3,3,90,90,90]}}"])
    assert sc.controller.kp[0] == 3.0  # its own typed section
    fast, slow = simulate_fast(sc), quadsmc.simulate(sc)
    assert_same(fast, slow)
    assert not fast.metrics["failed"] and fast.metrics["position_rmse_m"] < 0.1
    # the generic tier, pinned: in "auto" the batch flies in lanes when a test before this one
    # compiled that kernel, and lanes' metrics are sums in another order (equal to 1e-11,
    # tests/test_lanes.py), not these floats
    batch = simulate_batch(sc, [["simulation.seed=1"], ["simulation.seed=2"]], tier="generic")
    assert batch.engines == ["generic", "generic"]
    single = simulate_fast(load_scenario("paper", [*SHORT, f"controller={{kind='{PD}', "
                                                   "kp=[3,3,3,90,90,90]}", "simulation.seed=2"]),
                           tier="generic")
    assert batch.rows[1] == single.metrics


def _write(tmp_path: Path, name: str, body: str) -> str:
    (tmp_path / name).write_text(textwrap.dedent(body))
    return str(tmp_path / name)


@pytest.mark.slow
def test_user_estimator_from_a_file_runs_on_the_engine(tmp_path):
    path = _write(tmp_path, "dead_reckoning.py", """
        import math
        import numpy as np

        def init(cfg):
            return np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])

        def predict(cfg, s, U):
            return s

        def update(cfg, s, y):
            return s, np.full(y.size, math.nan), math.nan, True, 0

        def output(cfg, s, X):
            return s.copy(), np.zeros(0), np.zeros((0, 0))
        """)
    sc = load_scenario("hover", ["simulation.duration=1.0", "metrics.settle_time=0.5",
                                 "disturbances=[]", f"estimator={{kind='{path}'}}"])
    fast, slow = simulate_fast(sc), quadsmc.simulate(sc)
    assert_same(fast, slow)
    np.testing.assert_array_equal(fast.X_hat, np.tile(fast.X_hat[0], (fast.X_hat.shape[0], 1)))


def test_wrong_shape_is_named(tmp_path):
    path = _write(tmp_path, "short_u.py", """
        import numpy as np

        def init(cfg, X_hat):
            return np.zeros(1)

        def step(cfg, z, t, X_hat, ref, d_hat):
            return np.zeros(3), np.zeros(6), np.zeros((3, 3)), z, False
        """)
    sc = load_scenario("paper", [*SHORT, f"controller={{kind='{path}'}}"])
    for fly in (quadsmc.simulate, simulate_fast):
        with pytest.raises(ComponentError, match=r"'.*short_u.py': step's U returned shape \(3,\)"):
            fly(sc)


def cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "quadsmc", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_a_component_that_does_not_compile_or_import_gives_one_line(tmp_path):
    path = _write(tmp_path, "dicty.py", """
        import numpy as np

        def init(cfg, X_hat):
            return np.zeros(1)

        def step(cfg, z, t, X_hat, ref, d_hat):
            gains = {"kp": 1.0}
            print(gains, object())
            return np.zeros(4), np.zeros(6), np.zeros((3, 3)), z, False
        """)
    cases = [
        (["run", "paper", "--compiled", "--set", f"controller={{kind='{path}'}}"],
         "controller '" + path),
        (["run", "paper", "--set", "controller={kind='no_such_module:PD'}"],
         "controller.kind: cannot import 'no_such_module' (ModuleNotFoundError"),
        (["run", "paper", "--set", "estimator.kind='nope'"], "estimator.kind: unknown kind 'nope'"),
    ]
    for args, msg in cases:
        r = cli(*args, "--out", "o", cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and msg in lines[0], r.stderr
        assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_entry_points_name_installed_components(monkeypatch):
    class EP:
        name, group = "mypd", "quadsmc.controllers"

        def load(self):
            return components._import_path(PD, "controller")

    real = components.entry_points
    monkeypatch.setattr(components, "entry_points",
                        lambda group: [EP()] if group == "quadsmc.controllers" else real(group=group))
    assert "mypd" in components.available("controller")
    sc = load_scenario("paper", [*SHORT, "controller={kind='mypd'}"])
    assert type(sc.controller).__name__.startswith("PDSettings")
    assert not quadsmc.simulate(sc).metrics["failed"]


def test_builders_fly_quadsmc_controller_in_a_loop_of_ones_own():
    # the SMC, the plant and the reference from the public builders, in a 12-line loop written
    # here: the same trajectory as the Python path with the oracle
    sc = load_scenario("paper", ["simulation.duration=2.0", "metrics.settle_time=1.0",
                                 "estimator.kind='true_state'"])
    c, pl, r = build_controller(sc), build_plant(sc), build_reference(sc)
    p, dt = sc.vehicle.vector(), sc.simulation.dt
    X = initial_state(sc)
    z = c.init(c.cfg, X)
    s = None
    xs = []
    for n in range(sc.n_steps):
        xs.append(X)
        U, *_, z, _ = c.step(c.cfg, z, n * dt, X, r.step(r.cfg, n * dt), np.zeros(6))
        w, _ = mix(U, X, p)
        if n == 0:
            s = pl.init(pl.cfg, X, w)
        _, s, _, _ = pl.step(pl.cfg, s, w, n * dt, np.zeros(3), dt)
        X = s[0:12].copy()
    np.testing.assert_allclose(np.array(xs), quadsmc.simulate(sc).X, atol=1e-12)


@pytest.mark.slow
def test_montecarlo_flies_the_user_controller(tmp_path):
    r = cli("montecarlo", "paper", "--runs", "4", "--set", f"controller={{kind='{PD}'}}",
            "--set", "simulation.duration=2.0", "--set", "metrics.settle_time=1.0", "--out", "mc",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "mc" / "runs.csv")))
    assert len(rows) == 4 and all(row["failed"] == "False" for row in rows)


def test_changing_kind_with_the_old_kinds_fields_says_how():
    with pytest.raises(quadsmc.ScenarioError) as e:
        load_scenario("paper", ["controller.kind='pid'"])  # paper.toml sets the SMC's switching
    assert str(e.value).startswith("controller.switching: unknown field of kind 'pid'")
    assert "--set \"controller={kind='pid'}\"" in str(e.value)


def test_a_seed_sweep_makes_a_built_in_record_once_and_a_changed_section_anew():
    """LQR's record (248 Riccati solves) is made once for flights that differ in their seed;
    another input weight, or a user's component, is recorded again."""
    from quadsmc.sim import build

    base = ["simulation.duration=0.1", "metrics.settle_time=0", "controller={kind='lqr'}"]
    a, b = (build(load_scenario("paper", [*base, f"simulation.seed={s}"])).controller.cfg
            for s in (1, 2))
    assert a is b
    other = build(load_scenario("paper", [*base[:2], "controller={kind='lqr', "
                                          "input_weights=[1.0, 1.0, 1.0, 1.0]}"])).controller.cfg
    assert other is not a and not np.array_equal(other.K, a.K)
    pd = [f"controller={{kind='{PD}'}}", *base[:2]]
    u1, u2 = (build(load_scenario("paper", [*pd, f"simulation.seed={s}"])).controller.cfg
              for s in (1, 2))
    assert u1 is not u2  # a user's record() is called for every flight
