"""engine.batch.CompileAhead: the kernels of batches still to fly, compiled by children."""

import json
import os
import time

import pytest

from quadsmc.engine import flight_seeds, simulate_batch
from quadsmc.engine.batch import CompileAhead, _sweep_program, batch_job
from quadsmc.engine.generate import is_compiled
from quadsmc.scenario import load_scenario

pytestmark = pytest.mark.slow  # compiles two batch kernels in children

BASE = ["simulation.duration=1", "metrics.settle_time=0.5"]


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("QUADSMC_CACHE_DIR", str(tmp_path / "cache"))
    log = tmp_path / "compile.log"
    monkeypatch.setenv("QUADSMC_COMPILE_LOG", str(log))
    return log


def plans():
    # two structures: the paper's SMC with sat and with tanh switching
    scs = [load_scenario("paper", BASE),
           load_scenario("paper", [*BASE, "controller.switching='tanh'"])]
    ov = [[f"simulation.seed={s}"] for s in flight_seeds(1, 40)]
    return scs, ov


def on_disk(gen):
    """The kernel in the on-disk cache (not this process's memo, which is_compiled reads too)."""
    from quadsmc.engine.generate import backend
    from quadsmc.engine.jit import cache_dir

    if backend() == "native":
        return any((cache_dir() / "native").glob(f"{gen.digest}-*.o"))
    return any(cache_dir().glob(f"*/gen_{gen.digest}.kernel-*.nbc"))


def compiles(log):
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def test_each_batch_is_compiled_by_a_child_and_the_batch_compiles_nothing(fresh_cache):
    scs, ov = plans()
    progs = [_sweep_program(sc) for sc in scs]
    assert progs[0].digest != progs[1].digest
    assert not any(is_compiled(g) or on_disk(g) for g in progs)
    with CompileAhead([batch_job(sc, ov, "prefer") for sc in scs]) as ahead:
        ahead.wait(0)
        assert on_disk(progs[0])
        ahead.wait(1)
        assert on_disk(progs[1])
    logged = compiles(fresh_cache)
    assert sorted(c["what"] for c in logged) == sorted(g.digest for g in progs)
    assert os.getpid() not in {c["pid"] for c in logged}  # the children compiled them
    b = simulate_batch(scs[1], ov, tier="prefer")
    assert set(b.engines) == {"lanes"} and b.failures == 0
    assert len(compiles(fresh_cache)) == 2  # nothing compiled again: loaded from the cache


def test_a_batch_not_started_is_left_to_itself_and_close_stops_the_children(fresh_cache):
    scs, ov = plans()
    progs = [_sweep_program(sc) for sc in scs]
    ahead = CompileAhead([batch_job(sc, ov, "prefer") for sc in scs], processes=1)
    try:
        t0 = time.perf_counter()
        ahead.wait(1)  # queued behind batch 0: dropped, the batch would compile it itself
        assert time.perf_counter() - t0 < 0.5
        assert ahead.pending(0)
    finally:
        ahead.close()
    assert not ahead.pending(0)
    time.sleep(1.0)  # a child left running would go on compiling
    assert not any(on_disk(g) for g in progs)
    assert compiles(fresh_cache) == []
    cache = fresh_cache.parent / "cache"
    assert not [p for p in cache.rglob("*") if ".tmp" in p.name]


@pytest.fixture
def forgotten(fresh_cache):
    """fresh_cache, and this process's memory of the kernels it compiled or loaded forgotten
    (is_compiled reads it): as in a new process."""
    from quadsmc.engine import generate, native

    generate._kernels.clear()
    native._loaded.clear()
    return fresh_cache


def test_sweeps_compile_ahead_in_a_thread_of_this_process_what_their_batches_load(forgotten):
    """The native backend: sweeps_ahead compiles in a thread (CompileThread), from the
    programs it traced, into the on-disk cache, all but the first sweep's kernel, which that
    sweep compiles itself meanwhile; the second sweep then loads its kernel, and both give,
    to the bit, the rows of batches that compiled their kernels themselves."""
    from quadsmc.engine.batch import CompileThread, sweeps_ahead
    from quadsmc.engine.generate import backend

    if backend() != "native":
        pytest.skip("the numba backend compiles ahead in children")
    scs, ov = plans()
    progs = [_sweep_program(sc) for sc in scs]
    ahead, jobs = sweeps_ahead(scs, runs=[10**6, 10**6])
    assert isinstance(ahead, CompileThread) and jobs == [0, 1]
    with ahead:
        t0 = time.perf_counter()
        ahead.wait(0)  # left to its sweep
        assert time.perf_counter() - t0 < 0.5 and not on_disk(progs[0])
        ahead.wait(1)
        assert on_disk(progs[1])
    logged = compiles(forgotten)
    assert [c["what"] for c in logged] == [progs[1].digest]
    assert {c["pid"] for c in logged} == {os.getpid()}  # this process, not a child
    rows = [simulate_batch(sc, ov, tier="prefer").rows for sc in scs]
    assert [c["what"] for c in compiles(forgotten)] == [progs[1].digest, progs[0].digest]
    cache = forgotten.parent / "cache"
    objects = list(cache.rglob("*.o"))
    assert len(objects) >= 2
    for p in objects:  # compiled again, by the batches themselves
        p.unlink()
    from quadsmc.engine import generate, native

    generate._kernels.clear()
    native._loaded.clear()
    assert [simulate_batch(sc, ov, tier="prefer").rows for sc in scs] == rows
    assert len(compiles(forgotten)) == 4


def test_a_compile_thread_closed_drops_what_it_has_not_started(forgotten):
    from quadsmc.engine.batch import CompileThread

    scs, _ = plans()
    scs.append(load_scenario("paper", [*BASE, "controller.switching='sign'"]))
    progs = [_sweep_program(sc) for sc in scs]
    assert len({g.digest for g in progs}) == 3
    with CompileThread(progs) as ahead:
        deadline = time.perf_counter() + 10
        while not ahead.pending(1) and time.perf_counter() < deadline:
            time.sleep(0.01)  # the thread has started on 1 (0 is its sweep's own)
        t0 = time.perf_counter()
        ahead.wait(2)  # queued behind 1: dropped, its sweep would compile it itself
        assert time.perf_counter() - t0 < 0.5
    ahead.wait(1)  # closed: returns at once, the compile under way finishes on its own
    deadline = time.perf_counter() + 60
    while ahead.pending(1) and time.perf_counter() < deadline:
        time.sleep(0.1)
    assert on_disk(progs[1]) and not on_disk(progs[0]) and not on_disk(progs[2])
    cache = forgotten.parent / "cache"
    assert not [p for p in cache.rglob("*") if ".tmp" in p.name]
