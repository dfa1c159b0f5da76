"""The generated tier (engine/generate.py) against the generic compiled loop, which is itself
checked against the Python path (tests/test_engine.py).

Every packaged scenario and each option that changes the generated code is flown on both
tiers; every recorded series must agree to 1e-12 of its column's scale, every metric to 1e-12
relative: the default flight over its 20 s, the others over 2 s. Since 2026-12-25 the generic
EKF (estimation/ekf.py) adds the terms of its covariance predict and update in the generated
tier's order, and every series but the NEES came out the same to the bit on every scenario
and option here (the NEES: Cholesky on the generic tier, symmetric elimination on the
generated, 2e-16 to 5e-16 of its scale); the default flight is held to that, bitwise. Before,
the orders differed and the closed loop amplified rounding slowly: the default flight under
6e-13 over 20 s, the 18-state disturbance EKF 2e-12 in its rotor speeds at 4 s (2026-12-13).
"""

from __future__ import annotations

import numpy as np
import pytest

from quadsmc.engine import simulate_fast
from quadsmc.engine.generate import generate, program_for
from quadsmc.engine.trace import SHIMS, Graph, TraceError, Tracing, evaluate
from quadsmc.scenario import load_scenario
from quadsmc.sim import build

TOL = 1e-12

# (scenario, overrides): every packaged scenario, and the options that change the code
VARIANTS = [
    ("paper", []),
    ("paper_sign", []),
    ("hover", []),
    ("climb", []),
    ("lemniscate", []),
    ("robust_rigid", []),
    ("autopilot", []),  # its rates, and its late sensor fused at its time of validity
    # each option once, combined so that each combination is one compiled kernel
    ("paper", ["controller={kind='pid'}", "estimator.kind='true_state'"]),
    ("paper", ["controller={kind='lqr'}", "estimator.kind='finite_difference'"]),
    ("paper", ["controller={kind='se3'}", "estimator.kind='luenberger'"]),
    ("paper", ["estimator.kind='ukf'"]),  # 25 sigma points through RK4: 23,535 statements
    ("paper", ["controller={kind='backstepping'}", "estimator.process_model='rotated_thrust'"]),
    ("paper", ["controller={kind='fl'}", "estimator.estimate_disturbances=true"]),
    ("paper", ["controller={kind='sta'}", "estimator.gate_probability=0.99",
               "sensors.faults.outlier_fraction=0.05"]),
    ("paper", ["controller.switching='tanh'", "simulation.control_every=4", "sensors.sample_every=8",
               "plant_noise.accel_noise_density=[0.2,0.2,0.2,0.5,0.5,0.5]", "sensors.delay=8",
               "sensors.compensate_delay=false"]),
    ("robust_rigid", ["controller.yaw_compensation=false"]),
    ("paper", ["controller={kind='examples/pd_controller.py:PD'}"]),  # a user's component
]


def worst_error(a, b) -> float:
    """The largest disagreement: per recorded column, relative to that column's scale; per
    metric, relative. Rotor speeds are compared squared, as the mixer computes them (rotor
    forces): a speed is the square root of its force, and near zero speed the root turns a
    rounding of the force into a much larger one of the speed (a rotor at 5.6 of 264 rad/s
    in a saturating gust: 1.3e-12 in speed for 6e-14 in force)."""
    worst = 0.0
    for key, ref in b.arrays.items():
        got = a.arrays[key]
        if key == "rotor_speeds":
            got, ref = got**2, ref**2
        assert got.shape == ref.shape, key
        if ref.dtype == bool:
            assert np.array_equal(got, ref), key
            continue
        assert np.array_equal(np.isnan(got), np.isnan(ref)), key
        if ref.size == 0 or np.isnan(ref).all():
            continue
        ref2 = ref.reshape(ref.shape[0], -1)
        diff = np.abs(got.reshape(ref2.shape) - ref2)
        scale = np.maximum(np.nanmax(np.abs(ref2), axis=0), 1e-300)
        with np.errstate(invalid="ignore"):
            worst = max(worst, float(np.nanmax(diff / scale)))
    for key, ref in b.metrics.items():
        got = a.metrics[key]
        if isinstance(ref, (list, tuple)) or (isinstance(ref, float) and not np.isnan(ref)):
            r, g = np.atleast_1d(np.asarray(ref, dtype=float)), np.atleast_1d(np.asarray(got, dtype=float))
            worst = max(worst, float(np.max(np.abs(g - r) / np.maximum(np.abs(r), 1e-300))))
        else:
            assert got == ref or (got != got and ref != ref), key
    return worst


def _both(name: str, overrides: list[str]):
    sc = load_scenario(name, overrides)
    gen = simulate_fast(sc, tier="generated")
    ref = simulate_fast(sc, tier="generic")
    assert gen.engine == "generated" and ref.engine == "generic"
    return gen, ref


def test_default_flight_agrees_over_20_s() -> None:
    gen, ref = _both("paper", [])
    assert not ref.metrics["failed"]
    assert worst_error(gen, ref) < TOL
    for key, series in ref.arrays.items():  # the same sums in the same order: to the bit
        if key != "nees":
            assert np.array_equal(gen.arrays[key], series, equal_nan=True), key


@pytest.mark.slow
@pytest.mark.parametrize(("name", "overrides"), VARIANTS[1:],
                         ids=[f"{n}{'-' + '-'.join(o) if o else ''}" for n, o in VARIANTS[1:]])
def test_every_scenario_and_option_agrees(name: str, overrides: list[str]) -> None:
    gen, ref = _both(name, [*overrides, "simulation.duration=2.0", "metrics.settle_time=0.5"])
    assert worst_error(gen, ref) < TOL


def test_a_step_too_large_to_compile_quickly_flies_on_the_generic_tier(monkeypatch) -> None:
    from quadsmc.engine import generate as gen_module

    sc = load_scenario("paper", ["simulation.duration=0.2", "metrics.settle_time=0",
                                 "estimator.kind='ukf'"])
    assert 20000 < generate(build(sc)).n_ops < gen_module.MAX_OPS  # the UKF: 23,535
    monkeypatch.setattr(gen_module, "MAX_OPS", 20000)
    with pytest.raises(TraceError, match="statements"):
        generate(build(sc))


def test_a_branch_on_the_state_is_refused_and_the_generic_tier_flies() -> None:
    # waypoints: the segment search is a loop on time, which the tracer cannot record
    sc = load_scenario("waypoints", ["simulation.duration=0.5", "metrics.settle_time=0"])
    with pytest.raises(TraceError, match="branch on the state"):
        generate(build(sc))
    res = simulate_fast(sc)
    assert res.engine.startswith("generic (") and "references.py" in res.engine
    with pytest.raises(TraceError):
        simulate_fast(sc, tier="generated")


def test_missing_measurements_fly_on_the_generic_tier() -> None:
    sc = load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0",
                                 "sensors.faults.dropout_fraction=0.2"])
    assert simulate_fast(sc).engine.startswith("generic (missing measurements")


def test_flights_of_one_structure_share_a_program_and_values_are_read_at_run_time() -> None:
    base = build(load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0"]))
    other = build(load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0",
                                          "simulation.seed=3", "vehicle.m=0.6",
                                          "controller.q=[5,6,6,20,20,20]"]))
    g1, g2 = program_for(base), program_for(other)
    assert g1.digest == g2.digest
    assert not np.array_equal(g1.params, g2.params)
    # a structural value (a gain of exactly 0 is baked into the code) gives a new program
    g3 = program_for(build(load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0",
                                                   "controller.k=[0,0.5,0.5,1,1,1]"])))
    assert g3.digest != g1.digest
    # a 1 is structure only in a 0/1 array (a selection): a gain of 1 is a value
    g4 = program_for(build(load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0",
                                                   "controller.k=[1,0.5,0.5,1,1,1]"])))
    assert g4.digest == g1.digest


def test_the_tracer_folds_exact_identities_shares_subexpressions_and_guards_branches() -> None:
    g = Graph()
    with Tracing(g):
        a, b = g.sym("a", 2.0), g.sym("b", 3.0)
        k = g.param(1.5)
        assert a * 1.0 is a and a + 0.0 is a and (a * 0.0).val == 0.0  # exact identities
        assert a * b is b * a  # one node: the product is the same IEEE number either way
        assert g.param(0.0).op == "const" and g.param(1.0, bake_one=True).op == "const"  # structure
        assert g.param(1.0).op == "param"  # a 1 outside a 0/1 array is a value
        x = k * a + b
        assert x.val == 1.5 * 2.0 + 3.0  # the value is computed alongside
        if k > 1.0:  # a branch on a parameter: taken, and recorded as a guard
            y = x
        assert y is x and len(g.guards) == 1
        node, taken = g.guards[0]
        assert taken is True and evaluate(node, [0.5]) is False and evaluate(node, [2.0]) is True
        with pytest.raises(TraceError, match="branch on the state"):
            if a > b:
                pass
        m = SHIMS["min"](a, b)  # the kernels' min, as numba computes it: b if b < a else a
        assert m.op == "min" and m.val == 2.0


@pytest.mark.parametrize("delay", [0, 20])
def test_the_generated_loop_allocates_nothing_per_step(delay: int) -> None:
    """The native kernel's own count of the heap blocks it takes and gives back
    (engine/native.py): a flight of 5000 steps takes as many as one of 10 (the state's copy,
    and with a late pose the two rings of true states and inputs), and gives each back."""
    from quadsmc.engine.generate import compile_generated
    from quadsmc.loop import Records
    from quadsmc.sim import new_records

    sc = load_scenario("paper", [f"sensors.delay={delay}", "sensors.sample_every=10"])
    fl = build(sc)
    gen = program_for(fl)
    loop, _ = compile_generated(gen, "native")

    def fly(n: int) -> tuple[int, int]:
        rec = new_records(n, 6, fl.timing.dt)
        pp = np.empty((n, gen.n_packed))
        st = np.zeros(2, np.int64)
        before = loop.allocations()
        loop(gen.params, gen.init, fl.inputs.sensor_noise, np.zeros((1, 3)), np.zeros((1, 12)),
             fl.timing.dt, n, Records(**rec), pp, st, fl.timing.delay)
        assert st[0] == n and st[1] == 0
        after = loop.allocations()
        return after[0] - before[0], after[1] - before[1]

    few, many = fly(10), fly(5000)
    assert few == many == ((3, 3) if delay else (1, 1)), (few, many)


def test_a_failing_flight_fails_at_the_same_step_for_the_same_reason() -> None:
    # the default structure (a gust's force is a value): a gust 100 times the paper's
    sc = load_scenario("paper", ["disturbances=[{kind='gust', start=1.0, duration=2.0, force=[30,-20,10]},"
                                 "{kind='step', start=12.0, torque=[0,0.002,-0.002]}]"])
    gen = simulate_fast(sc, tier="generated")
    ref = simulate_fast(sc, tier="generic")
    assert ref.metrics["failed"] and gen.metrics["failed"]
    assert gen.metrics["failure_reason"] == ref.metrics["failure_reason"]
    assert gen.metrics["failure_time_s"] == ref.metrics["failure_time_s"] < 3.0
    assert gen.arrays["X"].shape == ref.arrays["X"].shape
    assert worst_error(gen, ref) < TOL
