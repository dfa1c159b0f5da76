"""quadsmc.noise: Philox4x32-10 against randomgen's and Random123's known answers, its normals
against libm's Box-Muller and scipy's normal distribution, the compiled fillers against the
array path, and a flight's draws independent of everything but (seed, stream, row, column)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from quadsmc import noise

U = np.uint64


def _ours(counter: list[int], key: list[int]) -> list[int]:
    return [int(v) for v in noise.philox(*map(U, counter), *map(U, key))]


def test_philox_is_random123s_philox4x32_10() -> None:
    # Random123's kat_vectors for philox4x32_10
    assert _ours([0, 0, 0, 0], [0, 0]) == [0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8]
    assert _ours([0xFFFFFFFF] * 4, [0xFFFFFFFF] * 2) == [0x408F276D, 0x41C83B0E, 0xA20BC7C6,
                                                         0x6D5451FD]
    assert _ours([0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344], [0xA4093822, 0x299F31D0]) \
        == [0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1]


def test_philox_is_randomgens_on_random_keys_and_counters() -> None:
    randomgen = pytest.importorskip("randomgen")
    rng = np.random.default_rng(0)
    for _ in range(50):
        c = [int(x) for x in rng.integers(0, 2**32, 4)]
        k = [int(x) for x in rng.integers(0, 2**32, 2)]
        # randomgen advances its counter before each block: start it one below ours
        ctr = (c[0] + (c[1] << 32) + (c[2] << 64) + (c[3] << 96) - 1) % 2**128
        bg = randomgen.Philox(number=4, width=32, key=k[0] + (k[1] << 32), counter=ctr)
        assert [int(v) for v in bg.random_raw(4)] == _ours(c, k)
    # the array path is the same function on arrays
    c = rng.integers(0, 2**32, (4, 1000)).astype(np.uint64)
    got = noise.philox(*c, U(7), U(9))
    for j in (0, 1, 999):
        assert [int(g[j]) for g in got] == _ours([int(x[j]) for x in c], [7, 9])


def _uniforms_of(seed: int, stream: int, rows: np.ndarray, pairs: np.ndarray):
    k0, k1 = noise.key(seed)
    x = noise.philox(rows, pairs, U(stream), U(0), k0, k1)
    u1 = (1 + (x[0] >> U(5)).astype(float) * 2.0**26 + (x[1] >> U(6))) * 2.0**-53
    u2 = ((x[2] >> U(5)).astype(float) * 2.0**26 + (x[3] >> U(6))) * 2.0**-53
    return u1, u2


def test_normals_are_box_muller_within_a_few_ulp_of_libm() -> None:
    rows = np.arange(200_000, dtype=np.uint64)
    pairs = np.zeros_like(rows)
    z = noise.normals(123, "sensor", rows.size, 2)
    u1, u2 = _uniforms_of(123, noise.STREAMS["sensor"], rows, pairs)
    assert u1.min() > 0.0 and u1.max() <= 1.0 and u2.min() >= 0.0 and u2.max() < 1.0
    r = np.sqrt(-2.0 * np.log(u1))
    for got, want in ((z[:, 0], r * np.cos(2.0 * np.pi * u2)), (z[:, 1], r * np.sin(2.0 * np.pi * u2))):
        # relative to the radius: near a zero of cos or sin, 2 pi u2 itself carries an ulp
        assert np.max(np.abs(got - want) / (r * 2.0**-52)) < 8.0
    # the log kernel alone: within 1 ulp of libm over (0, 1], the powers of two included
    x = np.concatenate([np.random.default_rng(1).random(100_000), 2.0 ** -np.arange(1, 54)])
    ref = np.log(x)
    assert np.max(np.abs(noise._ARRAYS["_log_unit"](x) - ref) / np.spacing(np.abs(ref))) <= 1.0
    assert noise._ARRAYS["_log_unit"](np.array([1.0]))[0] == 0.0


def test_normals_and_uniforms_have_their_distribution() -> None:
    z = noise.normals(2026, "plant", 250_000, 4).ravel()  # a million draws
    assert abs(z.mean()) < 5 / math.sqrt(z.size) and abs(z.var() - 1.0) < 5 * math.sqrt(2 / z.size)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(stats.kurtosis(z)) < 5 * math.sqrt(24 / z.size)
    assert np.mean(np.abs(z) > 4.0) == pytest.approx(2 * stats.norm.sf(4.0), rel=0.3)  # the tails
    cols = noise.normals(5, "sensor", 200_000, 6)
    corr = np.corrcoef(cols.T)[np.triu_indices(6, 1)]
    assert np.max(np.abs(corr)) < 5 / math.sqrt(cols.shape[0])  # the cos and sin halves too
    lag = np.corrcoef(cols[1:, 0], cols[:-1, 0])[0, 1]
    assert abs(lag) < 5 / math.sqrt(cols.shape[0])
    u = noise.uniforms(5, "dropout", 200_000)
    assert u.min() >= 0.0 and u.max() < 1.0 and stats.kstest(u, "uniform").pvalue > 1e-3


def test_a_draw_depends_on_its_seed_stream_row_and_column_only() -> None:
    a = noise.normals(99, "sensor", 300, 5)
    np.testing.assert_array_equal(noise.normals(99, "sensor", 100, 5, first_row=200), a[200:])
    np.testing.assert_array_equal(noise.normals(99, "sensor", 300, 3), a[:, :3])
    for other in (noise.normals(98, "sensor", 300, 5), noise.normals(99, "plant", 300, 5),
                  noise.normals(2**32 + 99, "sensor", 300, 5)):  # the key's high word counts
        assert np.corrcoef(other.ravel(), a.ravel())[0, 1] < 0.1
    assert len(set(noise.STREAMS.values())) == len(noise.STREAMS)
    with pytest.raises(ValueError, match="seed"):
        noise.key(2**63)


def test_the_compiled_fillers_draw_the_arrays_bitwise() -> None:
    """The engine's vectorised fillers (engine/fill.py) and the numpy array path."""
    from quadsmc.engine import fill

    for seed, rows, cols in ((0, 1000, 7), (2**63 - 1, 257, 12), (31337, 3, 1), (8, 4099, 6)):
        d = noise.Draws(seed)
        c = noise.Draws(seed, fill.fill_normals, fill.fill_uniforms)
        np.testing.assert_array_equal(c.normals("wind", rows, cols), d.normals("wind", rows, cols))
        np.testing.assert_array_equal(c.uniforms("outlier_hit", rows), d.uniforms("outlier_hit", rows))


def test_a_flight_draws_the_same_on_the_python_path_and_the_engine() -> None:
    """Every stream of a flight, with faults, wind, plant noise and a sampled initial error."""
    from quadsmc.engine.fill import kernels
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    sc = load_scenario("paper", [
        "simulation.duration=1.0", "metrics.settle_time=0.5", "simulation.seed=77",
        "estimator.sample_initial_error=true",
        "sensors.faults.outlier_fraction=0.1", "sensors.faults.dropout_fraction=0.05",
        "plant_noise.accel_noise_density=[0.1, 0.1, 0.1, 0.2, 0.2, 0.2]",
        "wind={mean=[1.0, 0.0, 0.0], dryden={enabled=true}}"])
    a, b = build(sc), build(sc, kernels())
    for name in ("sensor_noise", "plant_noise", "wind"):
        x, y = getattr(a.inputs, name), getattr(b.inputs, name)
        assert x.size > 0 and np.isnan(x).any() == (name == "sensor_noise")
        np.testing.assert_array_equal(x, y, err_msg=name)
    x0_hat = a.estimator.init(a.estimator.cfg)[0]  # the EKF's first estimate: stream "initial"
    np.testing.assert_array_equal(x0_hat, b.estimator.init(b.estimator.cfg)[0])
    assert 0 < np.max(np.abs(x0_hat - a.inputs.X0)) < 1.0
    # the sensor noise is stream "sensor" times the entry's std, plus its bias
    clean = load_scenario("paper", ["simulation.duration=1.0", "metrics.settle_time=0.5",
                                    "simulation.seed=77"])
    z = noise.normals(77, "sensor", clean.n_steps, clean.sensors.indices.size)
    np.testing.assert_array_equal(build(clean).inputs.sensor_noise, z * clean.sensors.std()
                                  + np.asarray(clean.sensors.faults.bias)[clean.sensors.indices])
