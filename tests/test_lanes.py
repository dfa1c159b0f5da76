"""The batch kernel (engine/lanes.py): flights in lanes against the one-flight generated kernel
and sim.finish, a flight the same in any lane, block or segmentation, and the branch-free
trigonometry it vectorises with."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsmc.engine import vmath


def test_branch_free_sin_cos_atan_are_within_two_ulp_of_libm() -> None:
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-4.0, 4.0, 40000), rng.uniform(-200.0, 200.0, 20000),
                         rng.normal(0.0, 1e-3, 10000), rng.uniform(-1e5, 1e5, 10000),
                         [0.0, -0.0, 0.4375, 0.6875, 1.1875, 2.4375, math.pi / 4, -math.pi / 2]])
    for ours, libm, bound in ((vmath.vsin, math.sin, 2), (vmath.vcos, math.cos, 2),
                              (vmath.vatan, math.atan, 1)):
        # relative to the result, but with an absolute floor near its zeros (cos(pi/2) =
        # 6e-17 comes out 7 ulp = 4e-32 off: the reduction keeps no tail of pi/2)
        worst = max(abs(ours(x) - libm(x)) / (math.ulp(libm(x)) + 2.0**-100) for x in xs.tolist())
        assert worst <= bound, (ours.__name__, worst)


def _flights(overrides: list[list[str]], duration: float = 2.0, in_kernel: bool = True):
    """Paper flights built for the batch kernel: its noise drawn by the kernel (in_kernel), or
    drawn here and packed into its inputs."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    base = ["metrics.settle_time=0.5", f"simulation.duration={duration}"]
    scs = [load_scenario("paper", [*base, *ov]) for ov in overrides]
    return scs, [build(sc, engine_kernels(), draw_in_kernel=in_kernel) for sc in scs]


def _block(flights, shared: bool = False):
    from quadsmc.engine.generate import compile_generated, program_for
    from quadsmc.engine.lanes import LANES, fly_block

    progs = [program_for(f, lanes=LANES, shared=shared) for f in flights]
    assert len({p.digest for p in progs}) == 1
    kernel, _ = compile_generated(progs[0])
    return fly_block(flights, progs, kernel, 0.5)


def _close(a: dict, b: dict, rtol: float) -> None:
    assert a.keys() == b.keys()
    for k, v in b.items():
        w = a[k]
        if isinstance(v, list):
            np.testing.assert_allclose(w, v, rtol=rtol, atol=0, err_msg=k)
        elif isinstance(v, float) and not isinstance(v, bool):
            assert isinstance(w, float), k
            assert (math.isnan(v) and math.isnan(w)) or abs(w - v) <= rtol * abs(v), (k, w, v)
        else:
            assert w == v, (k, w, v)


@pytest.mark.slow
def test_a_block_gives_each_flight_the_metrics_of_its_own_flight() -> None:
    """Eight flights of one structure side by side: six seeds, one that leaves its envelope
    (the others fly on), one whose filter is overconfident (its NEES diverges from the first
    window): every metric as sim.finish gives it from the one-flight kernel's records. A mean
    wind, which the batch kernel makes itself and the one-flight kernel reads from its array."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import compile_generated, program_for, run_generated
    from quadsmc.sim import build, finish

    overrides = [[f"simulation.seed={s}"] for s in range(6)]
    overrides.append(["simulation.seed=6", "simulation.envelope_error=0.002"])
    # ten times overconfident: its NEES diverges, the flight holds (thirty times tips half the seeds over)
    overrides.append(["simulation.seed=7", "estimator.measurement_std.position=[1e-3, 1e-3, 1e-3]"])
    overrides = [[*ov, "wind.mean=[2.0, -1.0, 0.5]"] for ov in overrides]
    scs, flights = _flights(overrides, duration=5.0)  # four divergence windows after settling
    assert flights[0].draws.wind_mean.size == 3 and flights[0].inputs.wind.shape == (0, 3)
    got = _block(flights)
    for sc, row in zip(scs, got, strict=True):
        flight = build(sc, engine_kernels())  # its noise drawn before the flight
        gen = program_for(flight)
        rec, failure = run_generated(flight, gen, compile_generated(gen))
        _close(row, finish(sc, flight, rec, failure).metrics, 1e-11)
    assert got[6]["failed"] and "envelope_error" in got[6]["failure_reason"]
    assert not any(r["failed"] for r in got[:6] + got[7:])
    assert got[7]["divergence_indicator"] == "NEES"


@pytest.mark.slow
def test_a_flight_is_the_same_in_any_lane_block_and_segmentation_and_draws_its_own_noise(
        monkeypatch) -> None:
    """With plant noise, outliers (one fix in ten: about ten a flight) and Dryden turbulence:
    the kernel's own draws (quadsmc.noise in the loop over flights) and its own wind (the
    Dryden filters stepped in the kernel) are bitwise the arrays sim.build draws for every
    other tier."""
    import quadsmc.engine.lanes as lanes

    ov = [[f"simulation.seed={s}", "plant_noise.accel_noise_density=[0.2, 0.2, 0.2, 0.5, 0.5, 0.5]",
           "sensors.faults.outlier_fraction=0.01", "sensors.faults.outlier_magnitude=0.5",
           "estimator.gate_probability=0.999", "wind.mean=[3.0, -1.0, 0.0]",
           "wind.dryden.enabled=true"]
          for s in (0, 1, 2, 3, 2**63 - 1)]
    _, flights = _flights(ov, duration=1.0)
    d = flights[0].draws
    assert d.outliers.size == 2 and d.dryden.size == 21 and flights[0].inputs.wind.shape == (0, 3)
    a = _block(flights[:3])
    b = _block([flights[2], flights[4], flights[0]])
    monkeypatch.setattr(lanes, "SEGMENT_STEPS", 137)
    c = _block(flights[:1])
    assert a[0] == b[2] == c[0]  # bitwise: the same floats
    assert a[2] == b[0]
    # a full block flies all its lanes, a block of 3 the first vector's (lanes.lanes_flown)
    assert lanes.lanes_flown(3) < lanes.LANES == lanes.lanes_flown(lanes.LANES)
    full = _block([*flights, *flights[:1] * (lanes.LANES - len(flights))])
    assert full[:3] == a and full[4] == b[1] and full[-1] == c[0]
    _, drawn = _flights(ov, duration=1.0, in_kernel=False)
    assert drawn[0].inputs.plant_noise.shape == (1000, 12) and drawn[0].draws is None
    assert drawn[0].inputs.wind.shape == (1000, 3)
    assert _block([drawn[2], drawn[4], drawn[0]]) == b
    # the outliers hit where the arrays say: the gate rejects each (50 sigma off) and the odd
    # fix of plain noise (one in a thousand)
    for f, row in zip(drawn[:3], a, strict=True):
        hits = np.count_nonzero(np.linalg.norm(f.inputs.sensor_noise[:, :3], axis=1) > 0.3)
        assert 0 < hits <= row["measurements_rejected"] <= hits + 4, (hits, row["measurements_rejected"])
    # a seed sweep's block: one configuration, computed once for all its flights
    assert _block([flights[2], flights[4], flights[0]], shared=True) == b
    assert len({r["position_rmse_m"] for r in b}) == 3


@pytest.mark.slow
def test_late_measurements_fly_in_lanes_as_on_their_own() -> None:
    """A 100 Hz pose 20 ms late, fused at its time of validity (the rings of true states and
    inputs in the block's memory, the delayed filter propagated over the 20 steps since after
    each fusion), flown in segments of 130 steps (the rings carry over): every metric as the one-flight
    kernel's records give it, the late samples' NIS counted on the rows they are valid for."""
    import quadsmc.engine.lanes as lanes
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import compile_generated, program_for, run_generated
    from quadsmc.sim import build, finish

    late = ["sensors.sample_every=10", "sensors.delay=20", "sensors.faults.outlier_fraction=0.02",
            "estimator.gate_probability=0.999"]
    scs, flights = _flights([[f"simulation.seed={s}", *late] for s in range(4)], duration=1.5)
    assert flights[0].timing.delay == 20
    lanes_before = lanes.SEGMENT_STEPS
    try:
        lanes.SEGMENT_STEPS = 130  # the rings carry over from one segment to the next
        got = _block(flights)
    finally:
        lanes.SEGMENT_STEPS = lanes_before
    for sc, row in zip(scs, got, strict=True):
        flight = build(sc, engine_kernels())
        gen = program_for(flight)
        rec, failure = run_generated(flight, gen, compile_generated(gen))
        ref = finish(sc, flight, rec, failure).metrics
        _close(row, ref, 1e-11)
        assert ref["measurements_rejected"] > 0 and not ref["failed"]
    assert _block(flights[1:3]) == got[1:3]  # the same in other lanes


@pytest.mark.slow
def test_the_batch_kernel_allocates_nothing_per_step() -> None:
    """The native kernel's own count of heap blocks (engine/native.py): a block's memory is
    the caller's, and a segment of 1000 steps takes no more than one of 10: none."""
    from quadsmc.engine.generate import compile_generated, lane_rows, program_for
    from quadsmc.engine.lanes import LANES
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    sc = load_scenario("paper", ["simulation.duration=1.0", "metrics.settle_time=0.5"])
    gen = program_for(build(sc), lanes=LANES)
    kernel, _ = compile_generated(gen, "native")
    rows = lane_rows(gen.init.size, gen.binit.size)
    mem = np.zeros((rows["pro"] + gen.n_pro) * LANES)
    mem[:gen.init.size * LANES] = np.repeat(gen.init, LANES)
    params = np.repeat(gen.params, LANES)
    noise = np.zeros(1000 * 6 * LANES)
    one = np.zeros(1000 * 12 * LANES)

    def allocations(steps: int) -> tuple[int, int]:
        before = kernel.allocations()
        kernel(params, mem.copy(), np.zeros(8 * LANES), noise, one, one, 1e-3, 0, steps, 0, 1000, 1, 0,
                   LANES)
        after = kernel.allocations()
        return after[0] - before[0], after[1] - before[1]

    assert allocations(10) == allocations(1000) == (0, 0)


def test_seed_overrides_skip_validation_and_give_the_validated_scenario() -> None:
    from quadsmc.engine.batch import _seed_of, batch_scenarios
    from quadsmc.scenario import apply_overrides, load_scenario, validate_scenario

    base = load_scenario("robust_rigid")
    seeded = (["simulation.seed=17"], [f"simulation.seed={2**63 - 1}"])
    scenarios, like = batch_scenarios(base, seeded)
    assert like == [True, True] and scenarios.seed(1) == 2**63 - 1
    for i, ov in enumerate(seeded):
        assert scenarios.shape(i) is base  # not made until asked for
        assert scenarios[i] == validate_scenario(apply_overrides(base.to_dict(), ov))
    assert scenarios[:] == [scenarios[0], scenarios[1]] and scenarios.shape(1) is scenarios[1]
    for ov in (["simulation.seed=-1"], ["simulation.seed=1.5"], [f"simulation.seed={2**63}"],
               ["simulation.seed=1", "vehicle.m=1.0"], ["vehicle.m=1.0"]):
        assert _seed_of(ov) is None  # validated in full (and refused there if bad)


def test_block_sizes_share_a_batch_in_whole_rounds_of_whole_vectors() -> None:
    """batch.block_sizes: every flight in one block, at most 32 a block, whole vectors but in
    the last block, and the blocks as many as whole rounds of the workers need (fewer only
    when there are not enough vectors for a round), within a vector of each other."""
    from quadsmc.engine.batch import block_sizes

    assert block_sizes(1000, 2, 32, 4) == [32] * 26 + [28] * 6  # not 31 of 32 and one of 8
    assert block_sizes(0, 2, 32, 4) == [] and block_sizes(5, 2, 32, 4) == [4, 1]
    for n in (1, 3, 7, 33, 64, 65, 999, 1000, 10001):
        for workers in (1, 2, 3):
            sizes = block_sizes(n, workers, 32, 4)
            assert sum(sizes) == n and max(sizes) <= 32 and min(sizes) >= 1, (n, workers)
            assert all(k % 4 == 0 for k in sizes[:-1]), (n, workers, sizes)
            rounds = -(-n // (32 * workers))
            assert len(sizes) == min(rounds * workers, -(-n // 4)), (n, workers, sizes)
            assert max(sizes) - min(sizes[:-1] or sizes) <= 4, (n, workers, sizes)


def _same(a, b) -> bool:  # noqa: ANN001 - flights, records, arrays, values
    import dataclasses

    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(_same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.shape == b.shape and a.dtype == b.dtype \
            and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a is b or a == b


@pytest.mark.parametrize(("name", "sets", "reused"), [
    ("paper", [], True),
    ("robust_rigid", [], True),
    ("paper", ["wind.mean=[1.0, 0.5, 0.0]", "wind.dryden.enabled=true"], True),
    ("paper", ["sensors.faults.outlier_fraction=0.05"], True),
    ("paper", ["wind.gusts=[{start=0.2, duration=0.3, amplitude=[1.0, 0.0, 0.0]}]"], False),
    ("paper", ["sensors.imu.enabled=true", "estimator={kind='ins'}"], False),
    ("paper", ["sensors.faults.dropout_fraction=0.1"], False),
])
def test_a_seed_sweeps_flights_are_the_first_one_with_their_own_draws(name, sets, reused) -> None:  # noqa: ANN001
    """A batch builds one flight of a seed sweep and makes the others from it with their own
    draw spec (sim.reseeded): each is field for field the flight build() makes; where the
    seed draws more than the kernel draws (a wind series, the IMU's errors, dropouts), it is
    built."""
    from quadsmc.engine import flight_seeds
    from quadsmc.engine.batch import batch_scenarios
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build, draws_in_kernel, reseeded

    base = load_scenario(name, [*sets, "simulation.duration=1", "metrics.settle_time=0"])
    scenarios, like = batch_scenarios(base, [[f"simulation.seed={s}"] for s in flight_seeds(3, 4)])
    assert all(like)
    first = build(scenarios[0], draw_in_kernel=draws_in_kernel(scenarios[0]))
    for sc in scenarios[1:]:
        made = reseeded(first, sc)
        assert (made is not None) == reused
        if made is not None:
            built = build(sc, draw_in_kernel=True)
            assert _same(made, built)
            assert made.draws.seed == sc.simulation.seed != first.draws.seed
            assert not _same(made.draws.dryden_start, first.draws.dryden_start) or \
                made.draws.dryden_start.size == 0


@pytest.mark.slow
def test_flights_that_differ_only_in_their_seed_share_a_program_and_give_the_same_rows() -> None:
    """A batch of seeds flies the base's program for each (only the draws differ); a draw with
    a missing sample (dropouts at 1e-4: about one flight in five has one) flies alone on the
    generic tier. The rows are bitwise those of the same flights each traced on its own (a
    no-op override makes a flight's scenario not the base's)."""
    from quadsmc.engine import flight_seeds, simulate_batch
    from quadsmc.scenario import load_scenario

    base = load_scenario("paper", ["simulation.duration=1.0", "metrics.settle_time=0.5",
                                   "sensors.faults.dropout_fraction=1e-4"])
    seeds = flight_seeds(11, 24)
    shared = simulate_batch(base, [[f"simulation.seed={s}"] for s in seeds], tier="prefer")
    alone = simulate_batch(base, [[f"simulation.seed={s}", f"vehicle.m={base.vehicle.m}"]
                                  for s in seeds], tier="prefer")
    assert shared.rows == alone.rows
    tiers = [e.split(" ")[0] for e in shared.engines]
    assert tiers == [e.split(" ")[0] for e in alone.engines]
    assert 0 < tiers.count("generic") < tiers.count("lanes")


@pytest.mark.slow
@pytest.mark.parametrize("zero", [["wind.mean=[0.0, 0.0, 0.0]", "wind.dryden.enabled=false"],
                                  ["sensors.faults.outlier_fraction=0.0"]],
                         ids=["no-wind", "no-outliers"])
def test_a_sweep_from_zero_flies_the_kernel_of_its_other_levels_to_the_bit(zero) -> None:  # noqa: ANN001
    """simulate_batch's keep (robustness.KEEP): robust_rigid without wind (or without outliers)
    flies the batch kernel of the flights with them (the same structure: one compile for a
    sweep from zero) and gives, to the bit, the rows of the kernel made for it."""
    from quadsmc.engine import flight_seeds, simulate_batch
    from quadsmc.engine.batch import _sweep_program
    from quadsmc.robustness import KEEP
    from quadsmc.scenario import load_scenario

    short = ["simulation.duration=1.0", "metrics.settle_time=0.5"]
    nominal = load_scenario("robust_rigid", short)
    base = load_scenario("robust_rigid", [*short, *zero])
    kept = _sweep_program(base, KEEP).digest
    assert kept == _sweep_program(nominal).digest == _sweep_program(nominal, KEEP).digest
    assert kept != _sweep_program(base).digest
    seeds = [[f"simulation.seed={s}"] for s in flight_seeds(5, 8)]
    a = simulate_batch(base, seeds, tier="prefer", keep=KEEP)
    b = simulate_batch(base, seeds, tier="prefer")
    assert [e.split(" ")[0] for e in a.engines] == ["lanes"] * 8 == [e.split(" ")[0] for e in b.engines]
    assert a.rows == b.rows
    assert a.rows != simulate_batch(nominal, seeds, tier="prefer").rows  # the factor did change


@pytest.mark.slow
def test_a_flight_without_the_nees_is_the_same_flight_on_every_tier() -> None:
    """metrics.nees = false (the robustness studies' cells): on the generic loop, the
    generated kernel and the batch kernel, every record and metric of robust_rigid is the
    flight's with the NEES, to the bit, but the NEES itself (NaN) and its mean (None); the
    batch kernel without it is shorter (the factor of P is gone)."""
    from quadsmc.engine import flight_seeds, simulate_batch, simulate_fast
    from quadsmc.engine.batch import _sweep_program
    from quadsmc.robustness import cell_scenario
    from quadsmc.scenario import load_scenario

    short = ["simulation.duration=1.0", "metrics.settle_time=0.5"]
    with_nees = load_scenario("robust_rigid", short)
    without = load_scenario("robust_rigid", [*short, "metrics.nees=false"])
    for tier in ("generic", "generated"):
        a, b = simulate_fast(with_nees, tier=tier), simulate_fast(without, tier=tier)
        assert a.engine == b.engine == tier
        assert np.isfinite(a.arrays["nees"][1:]).all() and np.isnan(b.arrays["nees"]).all()
        for key, ref in a.arrays.items():
            if key != "nees":
                assert np.array_equal(b.arrays[key], ref, equal_nan=True), (tier, key)
        assert b.metrics["nees_mean"] is None and a.metrics["nees_mean"] > 0
        assert {k: v for k, v in b.metrics.items() if k != "nees_mean"} == \
            {k: v for k, v in a.metrics.items() if k != "nees_mean"}
    seeds = [[f"simulation.seed={s}"] for s in flight_seeds(3, 8)]
    rows_a = simulate_batch(with_nees, seeds, tier="prefer").rows
    batch = simulate_batch(without, seeds, tier="prefer")
    assert [e.split(" ")[0] for e in batch.engines] == ["lanes"] * 8
    for ra, rb in zip(rows_a, batch.rows, strict=True):
        assert rb["nees_mean"] is None and ra["nees_mean"] > 0
        assert {k: v for k, v in rb.items() if k != "nees_mean"} == \
            {k: v for k, v in ra.items() if k != "nees_mean"}
    assert _sweep_program(without).n_ops < _sweep_program(with_nees).n_ops
    assert not cell_scenario([], 6.0).metrics.nees


def test_keep_names_what_it_can_keep() -> None:
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    sc = load_scenario("paper", ["simulation.duration=0.1", "metrics.settle_time=0"])
    with pytest.raises(ValueError, match="keep: gusts is not one of outliers, wind"):
        build(sc, draw_in_kernel=True, keep=frozenset({"gusts"}))
    spec = build(sc, draw_in_kernel=True, keep=frozenset({"outliers", "wind"})).draws
    assert spec.outliers.tolist() == [0.0, sc.sensors.faults.outlier_magnitude]
    assert spec.wind_mean.tolist() == [0.0] * 3 and not spec.dryden.any() and spec.dryden.size == 21
    assert spec.dryden_start.tolist() == [0.0] * 5


def test_sweeps_compile_ahead_only_what_auto_would_compile() -> None:
    """engine.batch.sweeps_ahead: two seed sweeps of new structures too short to pay for a
    batch kernel (what simulate_batch in "auto" would fly on the generic loop) compile
    nothing; the 2 x 1000 flights of 6 s a robustness run has do."""
    from quadsmc.engine.batch import _sweep_program, sweeps_ahead
    from quadsmc.engine.single import worth_compiling
    from quadsmc.scenario import load_scenario

    bases = [load_scenario("paper", ["simulation.duration=0.5", "metrics.settle_time=0.1",
                                     f"controller.switching='{sw}'"]) for sw in ("sign", "tanh")]
    assert sweeps_ahead(bases, runs=2) == (None, [None, None])
    gen = _sweep_program(bases[0])
    assert gen.shared and not worth_compiling(gen.n_ops, 2 * bases[0].n_steps, "lanes")
    assert worth_compiling(gen.n_ops, 1000 * 6000, "lanes")


@pytest.mark.slow
def test_ctrl_c_stops_the_blocks_in_the_air_at_their_next_segment() -> None:
    """A block of 32 two-minute flights takes seconds to land; Ctrl-C must not wait for it:
    the block stops at its next segment (lanes.SEGMENT_STEPS steps) and its flights are not
    landed (a resumed batch flies them), while the blocks that landed are kept."""
    import os
    import signal
    import threading
    import time

    from quadsmc.engine import flight_seeds, simulate_batch
    from quadsmc.engine.batch import BatchInterrupted
    from quadsmc.scenario import load_scenario

    base = load_scenario("paper", ["simulation.duration=120.0", "metrics.settle_time=1.0"])
    ov = [[f"simulation.seed={s}"] for s in flight_seeds(5, 96)]
    simulate_batch(base, ov[:1], tier="prefer")  # compiled (or loaded) outside the timing
    t = time.perf_counter()
    simulate_batch(base, ov[:32], tier="prefer", workers=1)
    block = time.perf_counter() - t
    landed: list[int] = []
    sent: list[float] = []

    def interrupt() -> None:
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)

    def on_row(i, *rest) -> None:
        landed.append(i)
        if len(landed) == 32:  # the first block is in: Ctrl-C a third into the next one's flight
            threading.Timer(block / 3, interrupt).start()

    with pytest.raises(BatchInterrupted) as stop:
        simulate_batch(base, ov, tier="prefer", workers=1, on_row=on_row)
    answer = time.perf_counter() - sent[0]
    assert stop.value.done == len(landed) == 32 and stop.value.total == 96
    assert answer < 0.3 * block, (answer, block)  # a segment is 8192 of the block's 120,000 steps


@pytest.mark.slow
def test_the_ukf_flies_in_lanes_as_on_its_own() -> None:
    """The UKF's batch kernel (24,400 statements: 25 sigma points through RK4, per flight):
    every metric of four flights as the one-flight kernel's records give it."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import compile_generated, program_for, run_generated
    from quadsmc.sim import build, finish

    scs, flights = _flights([[f"simulation.seed={s}", "estimator.kind='ukf'"] for s in range(4)],
                            duration=1.0)
    got = _block(flights)
    for sc, row in zip(scs, got, strict=True):
        flight = build(sc, engine_kernels())
        gen = program_for(flight)
        rec, failure = run_generated(flight, gen, compile_generated(gen))
        _close(row, finish(sc, flight, rec, failure).metrics, 1e-11)
    assert len({r["position_rmse_m"] for r in got}) == 4


@pytest.mark.parametrize("broken", ["R", "P0"])
def test_a_covariance_that_is_not_positive_definite_fails_the_same_step_on_every_tier(broken) -> None:
    """R not positive-definite: the update's factor of S fails at the first step. P0 not
    positive-definite in two unmeasured states (S stays positive-definite): the NEES's factor
    fails at the first step (without it, the flight would fly on an indefinite P). The generic
    loop's Cholesky, the generated kernel's and the batch kernel's LDL^T elimination of P
    (engine/lower.py) notice it at the same step, settled or not (simulate_batch flies a flight
    the batch kernel gives back on another tier)."""
    from dataclasses import replace

    from quadsmc.engine.single import fly_records

    def breaking(flight):
        cfg = flight.estimator.cfg
        if broken == "R":
            cfg = cfg._replace(R=-np.eye(6))
        else:
            P0 = cfg.P0.copy()
            P0[1, 1] = P0[3, 3] = -1.0
            cfg = cfg._replace(P0=P0)
        return replace(flight, estimator=replace(flight.estimator, cfg=cfg))

    # (P0's flight without its NEES flies on an indefinite P until the tiers' roundings part)
    for nees in (True, False) if broken == "R" else (True,):
        ov = [f"metrics.nees={str(nees).lower()}"]
        _, flights = _flights([[*ov, f"simulation.seed={s}"] for s in range(2)], duration=1.0)
        flights = [breaking(f) for f in flights]
        # the batch kernel returns no row for a flight that fails at its first step
        assert _block(flights) == [None, None]
        for flight in flights:
            for tier in ("generic", "generated"):
                _, failure, flown, _ = fly_records(flight, tier=tier)
                assert flown == tier
                assert failure == ("LinAlgError: Matrix is not positive definite", 0.0), (tier, failure)


def test_a_flight_the_block_gives_back_flies_alone_from_its_own_scenario() -> None:
    """A flight the batch kernel gives no row for (it fails at its first step) flies again on
    its own from its own scenario, not from its block's first flight's (batch._fly_lanes):
    each row is what flying that flight's scenario alone gives, its seed's."""
    from dataclasses import replace

    from quadsmc.engine.batch import _fly_alone, _fly_lanes
    from quadsmc.engine.generate import program_for
    from quadsmc.engine.lanes import LANES

    scs, flights = _flights([[f"simulation.seed={s}"] for s in range(2)], duration=1.0)
    broken = [replace(f, estimator=replace(f.estimator, cfg=f.estimator.cfg._replace(R=-np.eye(6))))
              for f in flights]
    progs = [program_for(f, lanes=LANES) for f in broken]
    rows = [r[0] for r in _fly_lanes([0, 1], broken, progs, scs)]
    alone = [_fly_alone(sc, f)[0] for sc, f in zip(scs, flights, strict=True)]
    assert rows == alone and rows[0]["position_rmse_m"] != rows[1]["position_rmse_m"]
