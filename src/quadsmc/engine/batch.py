"""Many flights of one scenario on the compiled engine, in parallel threads.

Each flight is the base scenario with its own overrides (a seed, varied parameters) applied
and validated, built, flown by the compiled loop (which releases the GIL, so threads run on
all cores), reduced to its metrics, and dropped: memory grows with the number of flights'
metrics rows, not with flights x steps. Decimated time series are kept only when asked for.
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from typing import Any, Self

import numpy as np

from quadsmc.engine import native as native_types
from quadsmc.engine.single import decide_tier, engine_wrap, fly_records
from quadsmc.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    available_memory,
    validate_scenario,
)
from quadsmc.sim import build, draws_in_kernel, finish, reseeder

# the batch kernel's arguments (engine/lanes.py fly_block): params, mem, wacc, noise, wind,
# plant noise, dt, the steps it flies (first, last), n0, wlen, nwin, the sensor delay (lag),
# the lanes it flies (nl)
_LANES_SIGNATURE = "void(" + ", ".join(["float64[::1]"] * 6 + ["float64"] + ["int64"] * 7) + ")"
_LANES_ARGS = (*[native_types.ArrT(native_types.F64, 1)] * 6, native_types.F64,
               *[native_types.I64] * 7)  # the same, for engine/native.py

# what one validated scenario of a batch holds (measured with tracemalloc: 18.5 KB)
SCENARIO_BYTES = 20_000


def check_budget(flights: int) -> None:
    """Refuse (ScenarioError, one line) a batch whose validated scenarios would not fit in half
    of this machine's available memory, before anything is planned or flown."""
    have = available_memory()
    need = flights * SCENARIO_BYTES
    if have is not None and need > have / 2:
        raise ScenarioError(f"--runs: {flights} flights would hold {need / 2**30:.1f} GiB of "
                            f"validated scenarios, more than half of the {have / 2**30:.1f} GiB "
                            f"available; fly at most {int(have / 2 / SCENARIO_BYTES)} at a time")


@dataclass(frozen=True)
class BatchResult:
    """One metrics row per flight (in order), and decimated series when requested."""

    rows: list[dict[str, Any]]
    series: list[dict[str, np.ndarray]] | None = None
    overrides: list[list[str]] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)  # wall time of each flight's loop
    engines: list[str] = field(default_factory=list)  # the tier that flew each (fly_records)

    @property
    def failures(self) -> int:
        return sum(1 for r in self.rows if r.get("failed"))

    def column(self, name: str) -> np.ndarray:
        """One metric across flights (None becomes NaN)."""
        return np.array([np.nan if r.get(name) is None else r[name] for r in self.rows], dtype=float)


def flight_seeds(base_seed: int, n: int) -> list[int]:
    """n independent, reproducible seeds derived from one base seed (numpy SeedSequence.spawn)."""
    return [int(s.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
            for s in np.random.SeedSequence(base_seed).spawn(n)]


def _fly(scenario: Scenario, record_every: int, keys: Sequence[str] | None, tier: str
         ) -> tuple[dict[str, Any], dict[str, np.ndarray] | None, float, str]:
    from quadsmc.engine.fill import kernels as engine_kernels

    flight = build(scenario, engine_kernels())
    # seconds: the loop alone, the compute time a flight step costs
    # planned 0: a structure whose kernel the batch did not compile up front flies generic
    rec, failure, engine, seconds = fly_records(flight, tier, planned_steps=0)
    result = finish(scenario, flight, rec, failure)
    series = None
    if record_every > 0:
        series = {k: v[::record_every].copy() for k, v in result.arrays.items()
                  if keys is None or k in keys}
    return result.metrics, series, seconds, engine


_SEED = re.compile(r"simulation\.seed=(\d{1,19})")


def _seed_of(overrides: Sequence[str]) -> int | None:
    """The seed of overrides that only set simulation.seed (a Monte Carlo's flights), else None."""
    if len(overrides) != 1:
        return None
    match = _SEED.fullmatch(overrides[0].strip())
    if match is None or int(match.group(1)) > 2**63 - 1:
        return None
    return int(match.group(1))


def _with_seed(base: Scenario, seed: int) -> Scenario:
    """What validating base with simulation.seed = seed gives, at a thousandth of its cost."""
    return base.model_copy(update={"simulation": base.simulation.model_copy(update={"seed": seed})})


class BatchScenarios(Sequence[Scenario]):
    """A batch's validated scenarios, in the order of its overrides: a flight whose overrides
    only set the seed is held as its seed and made (`_with_seed`) when it is first asked for,
    which a seed sweep's flights after its first never are (sim.reseeder makes their flights
    from the seed). `shape(i)`: what the flight's scenario shares with it where the seed is
    all it changes (its components, time base and metrics), without making it."""

    def __init__(self, base: Scenario, items: list[Scenario | int]) -> None:
        self.base = base
        self._items = items

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i: int | slice) -> Any:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        item = self._items[i]
        if isinstance(item, int):  # made once; two threads making it make the same scenario
            item = self._items[i] = _with_seed(self.base, item)
        return item

    def seed(self, i: int) -> int:
        item = self._items[i]
        return item if isinstance(item, int) else item.simulation.seed

    def shape(self, i: int) -> Scenario:
        item = self._items[i]
        return self.base if isinstance(item, int) else item


def batch_scenarios(base: Scenario, overrides: Sequence[Sequence[str]]
                    ) -> tuple[BatchScenarios, list[bool]]:
    """Each flight's validated scenario (BatchScenarios: a seed-only override is its seed), and
    whether the flight flies `base`'s program (`like_base`: it differs from base only in its
    seed, and its seed draws nothing its components are built from), for the
    shared-configuration kernel."""
    data = base.to_dict()
    seeds = [_seed_of(ov) for ov in overrides]
    items: list[Scenario | int] = [
        seed if seed is not None else validate_scenario(apply_overrides(data, list(ov)))
        for seed, ov in zip(seeds, overrides, strict=True)]
    like = not base.estimator.sample_initial_error
    return BatchScenarios(base, items), [seed is not None and like for seed in seeds]


def _shapes(scenarios: Sequence[Scenario]) -> list[Scenario]:
    """What each flight's scenario shares with the flight (BatchScenarios.shape)."""
    if isinstance(scenarios, BatchScenarios):
        return [scenarios.shape(i) for i in range(len(scenarios))]
    return list(scenarios)


def block_sizes(n: int, workers: int, lanes: int, quantum: int) -> list[int]:
    """How many of n flights of one kind each block holds, in order: as many blocks as whole
    rounds of `workers` blocks of at most `lanes` need, the flights shared out among them in
    whole vectors of `quantum` (lanes.lanes_flown), so that every worker's last block lands
    together (1000 flights on 2 workers: 26 blocks of 32 and 6 of 28, not 31 of 32 and one
    of 8 that flies 32 lanes' time at the end on one core)."""
    if n <= 0:
        return []
    units = -(-n // quantum)
    blocks = min(-(-n // (lanes * workers)) * workers, units)
    sizes = [quantum * (units // blocks + (b < units % blocks)) for b in range(blocks)]
    sizes[-1] -= sum(sizes) - n  # the last block holds what is left of the last vector
    return sizes


def _fly_one(scenario: Scenario, record_every: int, keys: Sequence[str] | None, tier: str
             ) -> list[tuple[dict[str, Any], dict[str, np.ndarray] | None, float, str]]:
    return [_fly(scenario, record_every, keys, tier)]


def _lane_blocks(scenarios: Sequence[Scenario], todo: list[int], tier: str,
                 notice: Callable[[str], None] | None, like_base: Sequence[bool] = (),
                 keep: frozenset[str] = frozenset(), workers: int = 1
                 ) -> Iterator[tuple[list[int], list[Any], list[Any]]]:
    """The flights of `todo` built and grouped into blocks of the batch kernel (engine/lanes.py
    block_key), each as (indices, flights, programs), a block as soon as it holds its share
    (block_sizes: `workers` blocks fly at once; the rest at the end). A flight that does not
    trace is a block of its own, flown on the generic tier (None for its program), and so is
    one whose structure's batch kernel is not compiled when `tier` is "auto" (choose_tiers
    compiled the first flight's; a structure a few flights of a sweep have would cost more to
    compile than it saves); other tiers compile each new structure's kernel here, before its
    first block flies. The flights marked in `like_base` share one program (its parameters and
    first state too: they differ from the batch's base only in draws their components do not
    see), each checked to be flyable by it (a draw with a missing sample is not; one made from
    the first by sim.reseeder has the first's inputs and timing, checked and keyed once, and
    no scenario of its own is made). keep: sim.build's."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import _check_flyable, is_compiled, program_for
    from quadsmc.engine.lanes import LANES, block_key
    from quadsmc.engine.native import lane_width
    from quadsmc.engine.trace import TraceError

    sizes = block_sizes(len(todo), workers, LANES, lane_width())
    open_blocks: dict[tuple, tuple[list[int], list[Any], list[Any]]] = {}
    made: dict[tuple, int] = {}  # a block key -> its blocks yielded
    ready: dict[str, bool] = {}  # a program's digest -> whether its blocks fly in lanes
    shared = None  # the program of the flights like the base
    first = None  # the first of them, built: the others are it with their own seed
    first_key = None  # the block key of the flights made from `first` (its own)
    reseed = None  # seed -> the flight like the base with that seed (sim.reseeder), or None
    seed_of = scenarios.seed if isinstance(scenarios, BatchScenarios) \
        else (lambda i: scenarios[i].simulation.seed)

    def join(key: tuple, i: int, flight: Any, gen: Any) -> tuple | None:
        """Flight i into its open block: the block, once it holds its share."""
        idx, fl, progs = open_blocks.setdefault(key, ([], [], []))
        idx.append(i)
        fl.append(flight)
        progs.append(gen)
        c = made.get(key, 0)
        if len(idx) < (sizes[c] if c < len(sizes) else LANES):
            return None
        made[key] = c + 1
        del open_blocks[key]
        return idx, fl, progs

    for i in todo:
        same = i < len(like_base) and like_base[i]
        if same and reseed is not None and first_key is not None:
            # the kernel draws the sensor and plant noise itself: only the seed is this flight's
            full = join(first_key, i, reseed(seed_of(i)), shared)
            if full is not None:
                yield full
            continue
        sc = scenarios[i]
        flight = build(sc, engine_kernels(), draw_in_kernel=draws_in_kernel(sc), keep=keep)
        if same and first is None:
            first = flight
            reseed = reseeder(flight, sc, engine_kernels())
        try:
            if same and shared is not None:
                _check_flyable(flight)
                gen = shared
            else:  # the flights like the base fly its configuration once, not per lane
                gen = program_for(flight, lanes=LANES, shared=same)
                shared = gen if same else shared
        except TraceError:  # this flight's draws do not trace (missing samples, say)
            yield [i], [flight], [None]
            continue
        if gen.digest not in ready:
            ready[gen.digest] = tier != "auto" or is_compiled(gen)
            if ready[gen.digest]:
                _compile_lanes(gen, notice)
        if not ready[gen.digest]:
            yield [i], [flight], [None]
            continue
        key = block_key(flight, gen, sc.metrics.settle_time)
        if flight is first and gen is shared:
            first_key = key
        full = join(key, i, flight, gen)
        if full is not None:
            yield full
    yield from open_blocks.values()


class _AbandonedError(Exception):
    """A block stopped between two of its segments (Ctrl-C): none of its flights landed."""


def _fly_lanes(indices: list[int], flights: list[Any], programs: list[Any],
               scenarios: Sequence[Scenario], stop: threading.Event | None = None
               ) -> list[tuple[dict[str, Any], None, float, str]]:
    """A block of flights (flight j is scenarios[indices[j]]'s) on its batch kernel (each
    flight's row, its share of the kernel's time); a flight the kernel cannot finish as
    sim.finish would (no program, or a failure at its first step) flies alone on the generic
    tier. `stop` set: the block is abandoned at its next segment (lanes.SEGMENT_STEPS steps, a
    fraction of a second), so that Ctrl-C does not wait for a block of long flights to land."""
    from quadsmc.engine.generate import compile_generated
    from quadsmc.engine.lanes import fly_block

    scenario = scenarios[indices[0]]  # the block's time base and metrics are its first flight's
    if programs[0] is None:
        return [_fly_alone(scenario, flights[0])]
    compiled, _ = compile_generated(programs[0])

    def kernel(*args: Any) -> None:  # fly_block calls it once per segment
        if stop is not None and stop.is_set():
            raise _AbandonedError
        compiled(*args)

    t0 = time.perf_counter()
    metrics = fly_block(flights, programs, kernel, scenario.metrics.settle_time)
    share = (time.perf_counter() - t0) / len(flights)
    return [_fly_alone(scenarios[i], flight) if m is None else (m, None, share, "lanes")
            for i, flight, m in zip(indices, flights, metrics, strict=True)]


def _fly_alone(scenario: Scenario, flight: Any) -> tuple[dict[str, Any], None, float, str]:
    """A built flight on the generic tier: its row, loop time and tier (the block's fallback;
    a flight built for the kernel to draw its noise is built again with the noise drawn)."""
    if flight.draws is not None:
        from quadsmc.engine.fill import kernels as engine_kernels

        flight = build(scenario, engine_kernels())
    rec, failure, engine, sec = fly_records(flight, "generic")
    return finish(scenario, flight, rec, failure).metrics, None, sec, engine


def choose_tiers(scenarios: Sequence[Scenario], tier: str = "auto", compile_now: bool = False,
                 notice: Callable[[str], None] | None = None, lanes: bool = False,
                 like_base: Sequence[bool] = (), keep: frozenset[str] = frozenset()) -> list[str]:
    """The engine tier of each flight of a batch, decided once per set of components from its
    first flight (engine.single.decide_tier, with the steps of all its flights planned):
    "generic", or the tier asked for ("auto": the generated kernel where one is compiled for
    a flight's structure, compiled here for the first flight's). lanes (a batch that keeps
    metrics only): "lanes" instead of a generated tier, the batch kernel (engine/lanes.py)
    decided by the same rule. The user's components are checked here, up front. compile_now:
    compile what was chosen (before the threads, outside the flights' timing). like_base:
    the flights that fly the base's configuration (simulate_batch), whose batch kernel is the
    shared-configuration one. keep: sim.build's, for the batch kernel."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.lanes import LANES

    shapes = _shapes(scenarios)  # a seed sweep's scenarios are not made for this
    kinds = [(sc.controller.kind, sc.estimator.kind) for sc in shapes]
    chosen: dict[tuple[str, str], str] = {}
    first: dict[tuple[str, str], int] = {}
    for i, k in enumerate(kinds):
        first.setdefault(k, i)
    for kind, i in first.items():
        sc = scenarios[i]
        flight = build(sc, engine_kernels(), draw_in_kernel=lanes and draws_in_kernel(sc),
                       keep=keep if lanes else frozenset())
        flight.check(engine_wrap)
        planned = sum(s.n_steps for k, s in zip(kinds, shapes, strict=True) if k == kind)
        gen, _ = decide_tier(flight, tier, planned_steps=planned, lanes=LANES if lanes else 0,
                             shared=i < len(like_base) and like_base[i])
        if lanes and gen is not None:
            chosen[kind] = "lanes"
            if compile_now:
                _compile_lanes(gen, notice)
            continue
        chosen[kind] = "generic" if gen is None else ("auto" if tier == "auto" else tier)
        if compile_now:
            empty = replace(flight, timing=flight.timing._replace(n_steps=0))
            fly_records(empty, chosen[kind], planned_steps=planned, notice=notice)
    return [chosen[k] for k in kinds]


def _compile_lanes(gen: Any, notice: Callable[[str], None] | None) -> Any:
    """The batch kernel of a program, compiled (told first when it is not in the cache)."""
    from quadsmc.engine.generate import backend, compile_generated, is_compiled
    from quadsmc.engine.single import compile_estimate, remember_compile

    cold = not is_compiled(gen)
    if notice is not None and cold:
        notice(f"compiling the batch kernel of {gen.lanes} flights once ({gen.n_ops} statements, "
               f"about {compile_estimate('lanes', gen.n_ops):.0f} s)")
    # the compiling thread's CPU time: numba compiles in it, and the wall time of a compile
    # beside other work (the other core's compile, a test run) made the next decisions think
    # compiles 2-3x dearer than they are (a structure's cells then flew the generic loop)
    t0 = time.thread_time()
    kernel, _ = compile_generated(gen)
    kernel.compile(_LANES_SIGNATURE if backend() == "numba" else _LANES_ARGS)
    if cold:
        remember_compile("lanes", time.thread_time() - t0, gen.n_ops, gen.digest)
    return kernel


def _sweep_program(base: Scenario, keep: frozenset[str] = frozenset()) -> Any:
    """The batch kernel's program a seed sweep of `base` flies (simulate_batch with seed-only
    overrides and `keep`: the shared-configuration kernel unless each seed draws the filter's
    start), or None for flights that do not trace."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import program_for
    from quadsmc.engine.lanes import LANES
    from quadsmc.engine.trace import TraceError

    flight = build(base, engine_kernels(), draw_in_kernel=draws_in_kernel(base), keep=keep)
    try:
        return program_for(flight, lanes=LANES, shared=not base.estimator.sample_initial_error)
    except TraceError:
        return None


def _compile_sweep_main() -> None:
    """A child of sweeps_ahead (CompileAhead): the scenario and `keep` (JSON) on stdin."""
    import json
    import sys

    job = json.loads(sys.stdin.read())
    gen = _sweep_program(validate_scenario(job["scenario"]), frozenset(job["keep"]))
    if gen is not None:
        _compile_lanes(gen, None)


def sweeps_ahead(bases: Sequence[Scenario], runs: int | Sequence[int], processes: int | None = None,
                 notice: Callable[[str], None] | None = None, keep: frozenset[str] = frozenset()
                 ) -> tuple[CompileAhead | CompileThread | None, list[int | None]]:
    """The batch kernels that seed sweeps of `runs` flights (one count, or one per base) of
    each of `bases` will fly, set to compile ahead (below: how), each new structure once, in
    the order of `bases`, where the steps all the sweeps of a
    structure fly pay for its compile (by "auto"'s rule, engine.single.worth_compiling; a
    batch alone sees only its own). Returns the compiler (None with fewer than two new
    structures: nothing to gain) and, for each base, the job its sweep waits for (None: none).
    With the native backend (the default) a thread of this process compiles them, one at a
    time, from the programs traced here (CompileThread); with numba's, each compiles in a
    child interpreter (CompileAhead, `processes` at a time, default one per core; `python -c`,
    not multiprocessing: no main module to re-import). Either way into the shared on-disk
    cache, beside the flights of the sweeps before it.
    keep: sim.build's, as the sweeps will fly with it (simulate_batch's)."""
    import json

    from quadsmc.engine.generate import backend, is_compiled
    from quadsmc.engine.single import compile_estimate, worth_compiling

    counts = [runs] * len(bases) if isinstance(runs, int) else list(runs)
    if len(counts) != len(bases):
        raise ValueError(f"runs: {len(counts)} counts for {len(bases)} sweeps")
    structures: dict[str, tuple[Scenario, Any]] = {}
    steps: dict[str, int] = {}  # what each structure will fly, over all the sweeps
    digests: list[str | None] = []
    for base, n_runs in zip(bases, counts, strict=True):
        gen = _sweep_program(base, keep)
        digests.append(None if gen is None or is_compiled(gen) else gen.digest)
        if digests[-1] is not None:
            structures.setdefault(gen.digest, (base, gen))
            steps[gen.digest] = steps.get(gen.digest, 0) + n_runs * base.n_steps
    pending = [d for d, v in structures.items() if worth_compiling(v[1].n_ops, steps[d], "lanes")]
    if len(pending) < 2:
        return None, [None] * len(bases)
    threaded = backend() == "native"
    n = 1 if threaded else min(processes or os.cpu_count() or 1, len(pending))
    if notice is not None:
        est = sum(compile_estimate("lanes", structures[d][1].n_ops) for d in pending) / n
        how = "in a thread, one at a time" if threaded else f"{n} at a time"
        notice(f"compiling the batch kernels of {len(pending)} structures, {how} (about {est:.0f} s)")
    job = {d: k for k, d in enumerate(pending)}
    ahead: CompileAhead | CompileThread
    if threaded:
        ahead = CompileThread([structures[d][1] for d in pending])
    else:
        ahead = CompileAhead([json.dumps({"scenario": structures[d][0].to_dict(),
                                          "keep": sorted(keep)}) for d in pending],
                             "_compile_sweep_main", n)
    return ahead, [None if d is None else job.get(d) for d in digests]


def batch_job(base: Scenario, overrides: Sequence[Sequence[str]], tier: str = "auto",
              alone: Scenario | None = None) -> str:
    """A CompileAhead job: what simulate_batch(base, overrides, tier=tier) with metrics only
    compiles before its first flight, then what simulate_fast(alone) compiles (if not None)."""
    import json

    return json.dumps({"scenario": base.to_dict(), "tier": tier,
                       "overrides": [list(o) for o in overrides],
                       "alone": None if alone is None else alone.to_dict()})


def _compile_batch_main() -> None:
    """A child of CompileAhead: a batch_job on stdin, compiled."""
    import json
    import sys

    job = json.loads(sys.stdin.read())
    scenarios, like_base = batch_scenarios(validate_scenario(job["scenario"]), job["overrides"])
    choose_tiers(scenarios, job["tier"], compile_now=True, lanes=True, like_base=like_base)
    if job["alone"] is not None:  # a flight with its records, as simulate_fast flies it
        choose_tiers([validate_scenario(job["alone"])], compile_now=True)


class _Queued:
    """What CompileAhead and CompileThread share: compiles queued in the order the batches
    will fly (`_queue`), an event per batch set when it may fly (`_done`), `wait`, and the
    context manager that closes them."""

    _queue: list[int]
    _done: list[threading.Event]
    _lock: threading.Lock

    def close(self) -> None:
        raise NotImplementedError

    def wait(self, k: int) -> None:
        """Return when batch k may fly: its compile finished, or it was not started (dropped
        from the queue: the batch compiles its kernel itself)."""
        with self._lock:
            if k in self._queue:
                self._queue.remove(k)
                self._done[k].set()
        self._done[k].wait()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CompileAhead(_Queued):
    """The kernels of batches still to fly, compiled by child interpreters while the batches
    before them fly (compare's combinations: each new structure is a compile of 2-35 s,
    which, done between the batches, left a core idle for minutes of a run).

    `jobs`: what each child is given on stdin, in the order the batches will fly; `entry`: the
    function of this module a child runs on it (`_compile_batch_main`: batch_job's plans,
    `_compile_sweep_main`: sweeps_ahead's); `processes` children at a time (default one per
    core: the compiles and the flights share the cores, so neither waits while the other has
    work). Call `wait(k)` before flying batch k: it returns when k's compile finished (a child
    that failed leaves the batch to compile it itself), at once if k was not started (the
    batch compiles it, as without this). A context manager: leaving it stops the children
    (Ctrl-C), which write the cache atomically."""

    ENTRIES = ("_compile_batch_main", "_compile_sweep_main")

    def __init__(self, jobs: Sequence[str], entry: str = "_compile_batch_main",
                 processes: int | None = None) -> None:
        if entry not in self.ENTRIES:
            raise ValueError(f"entry: {entry!r} is not one of {', '.join(self.ENTRIES)}")
        self._jobs = list(jobs)
        self._entry = entry
        self._queue = list(range(len(self._jobs)))
        self._done = [threading.Event() for _ in self._jobs]
        self._running: dict[int, Any] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._n = max(1, processes or os.cpu_count() or 1)
        self._thread = threading.Thread(target=self._run, name="quadsmc-compile-ahead",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import subprocess
        import sys

        code = f"from quadsmc.engine.batch import {self._entry}; {self._entry}()"
        while True:
            with self._lock:
                for k, p in list(self._running.items()):
                    if p is not None and p.poll() is not None:
                        del self._running[k]
                        self._done[k].set()
                if self._closed or not (self._queue or self._running):
                    return
                k = self._queue.pop(0) if self._queue and len(self._running) < self._n else None
                if k is not None:
                    self._running[k] = None  # started: wait(k) waits for it
            if k is None:
                time.sleep(0.05)
                continue
            try:  # spawned outside the lock: wait() and pending() are not held up by it
                p = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     text=True)
                p.stdin.write(self._jobs[k])  # type: ignore[union-attr]
                p.stdin.close()  # type: ignore[union-attr]
            except OSError:  # no child: the batch compiles its kernel itself
                p = None
            with self._lock:
                if p is None or self._closed:
                    self._running.pop(k, None)
                    self._done[k].set()
                else:
                    self._running[k] = p
            if p is not None and self._closed:  # close() came while it was spawned
                p.kill()
                p.wait()

    @property
    def size(self) -> int:
        return len(self._jobs)

    def pending(self, k: int) -> bool:
        """Whether batch k's compile is running in a child (wait(k) would wait)."""
        with self._lock:
            return k in self._running

    def close(self) -> None:
        """Stop: the queue dropped, the running children killed (their kernels are written to
        the cache atomically, so a killed compile leaves nothing half-written)."""
        with self._lock:
            self._closed = True
            self._queue.clear()
            running = [p for p in self._running.values() if p is not None]
            self._running.clear()
        for p in running:
            p.kill()
            p.wait()
        for ev in self._done:
            ev.set()
        self._thread.join()


def write_lanes_object(gen: Any) -> None:
    """A batch kernel's program compiled into the on-disk cache, not loaded (the native
    backend: native.Kernel.write_object, the same kernel compile_generated makes); its
    compile time remembered as _compile_lanes remembers it."""
    from quadsmc.engine import native
    from quadsmc.engine.generate import is_compiled
    from quadsmc.engine.jit import cache_dir
    from quadsmc.engine.single import remember_compile

    if is_compiled(gen):
        return
    t0 = time.thread_time()
    # compile_generated's kernel for gen (its folder, lanes, no SLP): the same cache key, or
    # the sweep would compile it again (tests/test_compile_ahead.py counts the compiles)
    native.Kernel(gen.source, "kernel", gen.digest, cache_dir() / "native",
                  lanes=True).write_object(_LANES_ARGS)
    remember_compile("lanes", time.thread_time() - t0, gen.n_ops, gen.digest)


class CompileThread(_Queued):
    """The batch kernels of sweeps still to fly, compiled one after another by a thread of
    this process while the sweeps before them fly (sweeps_ahead, native backend): from the
    programs the sweeps traced already, into the on-disk cache (write_lanes_object), where a
    sweep's first block loads its kernel. A child interpreter per kernel (CompileAhead)
    imports quadsmc and traces its sweep again first: 2 s of CPU a kernel more (measured with
    the kernel cached); the robustness study's CPU went from 617 to 546 s. LLVM runs here
    without the GIL (ctypes releases it) and in an LLVM context of its own
    (native.Kernel.write_object). The interface is CompileAhead's:
    `wait(k)` before flying sweep k, `pending(k)`, `close()`, a context manager; a kernel
    that fails to compile here is left to its sweep, which compiles it (and says why). The
    first kernel is left to its sweep too, which compiles it while this thread compiles the
    second: both cores busy from the start, not one waiting for a compile."""

    def __init__(self, programs: Sequence[Any]) -> None:
        from quadsmc.engine import native
        from quadsmc.engine.generate import _vectoriser_options

        native._llvm()
        _vectoriser_options()  # process-wide LLVM options: set here, not beside a compile
        self._programs = list(programs)
        self._done = [threading.Event() for _ in self._programs]
        self._queue = list(range(1, len(self._programs)))
        if self._done:
            self._done[0].set()
        self._running: int | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="quadsmc-compile-ahead",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            with self._lock:
                if self._closed or not self._queue:
                    return
                k = self._running = self._queue.pop(0)
            try:
                write_lanes_object(self._programs[k])
            except Exception:  # noqa: BLE001 - the sweep compiles it itself, and raises there
                pass
            finally:
                with self._lock:
                    self._running = None
                self._done[k].set()

    @property
    def size(self) -> int:
        return len(self._programs)

    def pending(self, k: int) -> bool:
        """Whether sweep k's kernel is compiling (wait(k) would wait)."""
        with self._lock:
            return self._running == k

    def close(self) -> None:
        """Stop: the queue dropped. A compile under way finishes in its (daemon) thread: LLVM
        cannot be stopped halfway, and what it writes lands atomically; nothing waits for it."""
        with self._lock:
            self._closed = True
            self._queue.clear()
        for ev in self._done:
            ev.set()


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C during a batch: the flights still queued were dropped, those in the air landed;
    `done` is how many flights of the batch are finished (each was given to `on_row`)."""

    def __init__(self, done: int, total: int) -> None:
        super().__init__(f"{done} of {total} flights finished")
        self.done, self.total = done, total


def simulate_batch(base: Scenario, overrides: Sequence[Sequence[str]], record_every: int = 0,
                   workers: int | None = None, progress: Callable[[int, int], None] | None = None,
                   series_keys: Sequence[str] | None = None, tier: str = "auto",
                   notice: Callable[[str], None] | None = None,
                   done: dict[int, tuple[dict[str, Any], float, str]] | None = None,
                   on_row: Callable[[int, dict[str, Any], float, str], None] | None = None,
                   keep: frozenset[str] = frozenset()) -> BatchResult:
    """Fly len(overrides) variations of `base` (each a list of 'key=value' overrides).

    record_every > 0 keeps every record_every-th row of the time series (of `series_keys`
    only, if given: e.g. ("t", "nees")); 0 keeps metrics only.

    Every variation is validated before any flight starts, so a bad one fails the batch at once
    with a ScenarioError naming the field. Rows come back in the order of `overrides`. `tier`:
    engine.single.fly_records (the generated kernel where the components trace and the batch
    pays for compiling it); `notice(message)` is told before anything is compiled.

    Resuming: `done` maps the index of a flight already flown to its (row, seconds, engine),
    which are taken as they are; the others fly. `on_row(index, row, seconds, engine)` is
    called in this thread as each flight lands (to journal it). Ctrl-C drops the flights not
    started, lets those flying alone land (each is given to `on_row`), stops the blocks in
    lanes at their next segment (their flights fly again on resuming) and raises
    BatchInterrupted: within a flight's or a segment's time, not the batch's.

    keep (sim.KEEPABLE): what the batch kernel draws even for flights without it, outliers
    or wind, so that a sweep from zero flies the kernel of the sweep's other levels: the same
    numbers to the bit, one compile fewer.
    """
    done = done or {}
    check_budget(len(overrides))
    scenarios, like_base = batch_scenarios(base, overrides)
    todo = [i for i in range(len(scenarios)) if i not in done]
    # the tier is decided from every flight of the batch, flown or not: a resumed batch flies
    # on the tier the whole batch would (and so the same numbers)
    tiers = choose_tiers(scenarios, tier, compile_now=bool(todo), notice=notice,
                         lanes=record_every == 0, like_base=like_base, keep=keep) if scenarios else []
    n = len(scenarios)
    workers = workers or min(os.cpu_count() or 1, max(len(todo), 1))
    rows: list[dict[str, Any] | None] = [None] * n
    series: list[dict[str, np.ndarray] | None] = [None] * n
    seconds = [0.0] * n
    engines = [""] * n
    for i, (row, sec, eng) in done.items():
        if 0 <= i < n:
            rows[i], seconds[i], engines[i] = row, sec, eng
    count = n - len(todo)
    pool = ThreadPoolExecutor(max_workers=workers)
    stop = threading.Event()  # Ctrl-C: blocks in the air stop at their next segment
    futures: dict[Any, list[int]] = {}  # a future -> the flights it lands
    flying: dict[Any, None] = {}  # the futures not landed yet, in the order they were submitted
    lane_todo = [i for i in todo if tiers[i] == "lanes"]
    for i in todo:
        if tiers[i] != "lanes":
            fut = pool.submit(_fly_one, scenarios[i], record_every, series_keys, tiers[i])
            futures[fut] = [i]
            flying[fut] = None

    def land(fut: Any) -> None:
        nonlocal count
        del flying[fut]
        for i, (row, ser, sec, eng) in zip(futures[fut], fut.result(), strict=True):
            rows[i], series[i], seconds[i], engines[i] = row, ser, sec, eng
            count += 1
            if on_row is not None:
                on_row(i, row, sec, eng)
            if progress is not None:
                progress(count, n)

    def land_finished() -> None:  # the blocks that landed while the next ones were built
        for fut in [f for f in flying if f.done()]:  # not every future: a batch's blocks
            land(fut)

    try:
        if lane_todo:  # built here, flown in blocks in the pool while the next ones are built
            pending: list[Any] = []
            for block in _lane_blocks(scenarios, lane_todo, tier, notice, like_base, keep,
                                      workers):
                fut = pool.submit(_fly_lanes, *block, scenarios, stop)
                futures[fut] = block[0]
                flying[fut] = None
                pending.append(fut)
                if len(pending) > 2 * workers:  # a block holds its flights' inputs: keep few
                    pending.pop(0).result()
                land_finished()
        for fut in as_completed(list(flying)):
            land(fut)
    except KeyboardInterrupt:
        stop.set()
        for fut in futures:
            fut.cancel()  # those not started
        pool.shutdown(wait=True)  # those in the air land (a flight's time, or a segment's)
        for fut in list(flying):
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                land(fut)
        raise BatchInterrupted(count, n) from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return BatchResult(rows=rows, series=series if record_every > 0 else None,  # type: ignore[arg-type]
                       overrides=[list(o) for o in overrides], seconds=seconds, engines=engines)
