"""One flight on the compiled loop."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from quadsmc.components import is_user_function, plain
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.engine.jit import cache_dir, compiled_loop, jit_function, loop_is_compiled
from quadsmc.results import Result
from quadsmc.scenario import Scenario
from quadsmc.sim import Flight, build, finish, run


def engine_wrap(fn):  # noqa: ANN001, ANN201
    """How the engine checks a component function: compiled if it is a user's."""
    return jit_function(fn) if is_user_function(fn) else plain(fn)


def compile_loop(flight: Flight) -> None:
    """Compile (or load) the loop for the flight's components: a flight of no steps."""
    empty = replace(flight, timing=flight.timing._replace(n_steps=0))
    run(empty, compiled_loop(flight.loop_functions()))


TIERS = ("auto", "generated", "generic", "prefer", "soonest")
# Compiling a new generated kernel takes 2-35 s (compile_estimate: this machine's last measured
# rate per statement) and saves about 6 us per step against the generic loop (the default
# flight: 1.0 against 7.1 us; robust_rigid in lanes 1.3 us per flight-step against 10.8 us
# generic): in "auto" it is compiled when the steps a structure has to fly save at
# least the compile's time, and never below COMPILE_AT_STEPS; a kernel already compiled is
# always used. (A generated kernel serves one structure, the generic loop every structure of a
# set of components: compiling one per structure for short flights would cost more than it
# saves, as in a test suite or a sweep over switching kinds or loop rates.) Below that, while
# the generic loop of the components is not compiled either, the generated kernel is compiled
# when it is the cheaper of the two (engine/native.py's 2-4 s against numba's 10-50 s for the
# loop), until this process has spent the generic loop's compile on such kernels: a sweep over
# many structures then compiles the one loop that flies them all.
COMPILE_AT_STEPS = 1_000_000
_cheap = {"seconds": 0.0}  # estimated compile time of the generated kernels "auto" chose so
_cheap_lock = threading.Lock()
SAVED_PER_STEP_S = 6e-6
LANES_SAVED_PER_STEP_S = 9.5e-6  # robust_rigid: 10.8 us/step generic, 1.3 per flight-step in lanes


def worth_compiling(n_ops: int, steps: int, kind: str = "generated") -> bool:
    """Whether `steps` to fly pay for compiling a generated kernel of `n_ops` statements (kind
    "lanes": the batch kernel, which saves about the generic loop's whole step)."""
    saved = SAVED_PER_STEP_S if kind == "generated" else LANES_SAVED_PER_STEP_S
    return steps >= COMPILE_AT_STEPS and steps * saved >= compile_estimate(kind, n_ops)


def fly_compiled(flight: Flight, scenario: Scenario) -> Result:
    """Fly a built flight on the loop compiled for its components (the generic tier)."""
    return finish(scenario, flight, *run(flight, compiled_loop(flight.loop_functions())))


Notice = Callable[[str], None]


def decide_tier(flight: Flight, tier: str = "auto", planned_steps: int | None = None,
                lanes: int = 0, shared: bool = False) -> tuple[Any, str]:
    """(the generated program to fly, or None; why not) by `fly_records`'s rule, compiling
    nothing: what a batch and a cluster's client decide once for all their flights (lanes:
    the rule for the batch kernel of that many flights, engine/lanes.py; shared: flights
    with this flight's configuration)."""
    if tier not in TIERS:
        raise ValueError(f"tier: must be one of {', '.join(TIERS)}, got {tier!r}")
    if tier == "generic":
        return None, "generic"
    from quadsmc.engine.generate import is_compiled, program_for
    from quadsmc.engine.trace import TraceError

    try:
        gen = program_for(flight, lanes=lanes, shared=shared)
    except TraceError as exc:
        if tier == "generated":
            raise
        return None, f"generic ({exc})"
    if tier == "prefer":
        return gen, "generated"
    if tier == "soonest" and not is_compiled(gen):
        if loop_is_compiled(flight.loop_functions()):
            return None, ("generic (the generated kernel of this structure is not compiled; "
                          "the generic loop is)")
        return gen, "generated"  # compiles in about a tenth of the generic loop's time
    if tier == "auto" and not is_compiled(gen):
        steps = flight.n_steps if planned_steps is None else planned_steps
        kind = "lanes" if lanes else "generated"
        if not worth_compiling(gen.n_ops, steps, kind) and not _cheaper_than_the_loop(flight, gen, kind):
            return None, ("generic (the generated kernel of this structure is not compiled, "
                          "and too few steps are planned to pay for compiling it)")
    return gen, "generated"


def _cheaper_than_the_loop(flight: Flight, gen: Any, kind: str) -> bool:
    """Whether "auto" compiles this generated kernel for a flight too short to pay for it: the
    components' generic loop is not compiled, the kernel costs less to compile than the loop,
    and this process has not yet spent the loop's compile on such kernels (then it is counted)."""
    if loop_is_compiled(flight.loop_functions()):
        return False
    cost, loop = compile_estimate(kind, gen.n_ops), compile_estimate("generic")
    with _cheap_lock:
        if cost >= loop or _cheap["seconds"] + cost > loop:
            return False
        _cheap["seconds"] += cost
        return True


def fly_records(flight: Flight, tier: str = "auto", planned_steps: int | None = None,
                notice: Notice | None = None
                ) -> tuple[dict[str, np.ndarray], tuple[str, float] | None, str, float]:
    """Fly a built flight on the engine: (records, failure, the tier that flew it, the loop's
    wall time in seconds).

    tier "auto": the generated straight-line kernel when the flight's components trace
    (engine/generate.py) and its kernel is compiled, or worth compiling: `planned_steps`, the
    steps to be flown with this structure (default: this flight's), pay for the compile
    (`worth_compiling`).
    Else the generic compiled loop, which is compiled once per set of components and serves
    every structure. "generated" compiles whatever it takes and raises TraceError instead of
    falling back; "generic": the compiled loop.py; "prefer": the generated kernel whenever the
    flight traces, compiled if need be (what a cluster's workers are told: the same choice on
    every machine, whatever its cache holds); "soonest": whatever flies one flight soonest, a
    compiled generated kernel, else a compiled generic loop, else the generated kernel compiled
    (about half the generic loop's compile time; what `quadsmc run` uses). `notice(message)`
    is told before anything is compiled (what, and about how long it takes).
    """
    if tier not in TIERS:
        raise ValueError(f"tier: must be one of {', '.join(TIERS)}, got {tier!r}")
    reason = "generic"
    if tier != "generic":
        from quadsmc.engine.generate import compile_generated, is_compiled, run_generated

        gen, reason = decide_tier(flight, tier, planned_steps)
        if gen is not None:
            cold = not is_compiled(gen)
            if notice is not None and cold:
                notice(f"compiling the flight's generated kernel once ({gen.n_ops} statements, "
                       f"about {compile_estimate('generated', gen.n_ops):.0f} s)")
            kernels = compile_generated(gen)
            t0 = time.perf_counter()
            rec, failure = run_generated(flight, gen, kernels)  # numba compiles on the first call
            seconds = time.perf_counter() - t0
            if cold:
                remember_compile("generated", seconds, gen.n_ops, gen.digest)
            return rec, failure, "generated", seconds
    cold = not loop_is_compiled(flight.loop_functions())
    if notice is not None and cold:
        notice(f"compiling the engine's loop for {flight.controller.kind} + "
               f"{flight.estimator.kind} once (about {compile_estimate('generic'):.0f} s)")
    t0 = time.perf_counter()
    loop = compiled_loop(flight.loop_functions())
    rec, failure = run(flight, loop)
    seconds = time.perf_counter() - t0
    if cold:
        remember_compile("generic", seconds, what=f"{flight.controller.kind}+{flight.estimator.kind}")
    return rec, failure, reason, seconds


# Seconds to compile, as first guesses (this project's 2-core machine, cold cache): the generic
# loop for one set of components, and a generated kernel per statement (engine/native.py's,
# or numba's with QUADSMC_BACKEND=numba). Each compile measured here replaces the guess in
# compile_times.json beside the cache, so that "about N s" is this machine's own figure.
_COMPILE_GUESS = {"generic": 35.0, "generated": 4.0 / 4200, "lanes": 6.0 / 4200,
                  "generated:numba": 20.0 / 4200, "lanes:numba": 30.0 / 4200}
_PER_STATEMENT = ("generated", "lanes")


def _rate_key(kind: str) -> str:
    from quadsmc.engine.generate import backend

    return f"{kind}:numba" if kind in _PER_STATEMENT and backend() == "numba" else kind


def _times_file() -> Any:
    return cache_dir().parent / "compile_times.json"


def compile_estimate(kind: str, n_ops: int = 1) -> float:
    """About how many seconds compiling takes: the generic loop ("generic"), or a generated
    kernel of `n_ops` statements ("generated"), from the last compile measured here."""
    import json

    rate = _COMPILE_GUESS[_rate_key(kind)]
    try:
        rate = float(json.loads(_times_file().read_text())[_rate_key(kind)])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return max(1.0, rate * (n_ops if kind in _PER_STATEMENT else 1))


def remember_compile(kind: str, seconds: float, n_ops: int = 1, what: str = "") -> None:
    """Keep a measured compile time for compile_estimate (best effort: a read-only cache
    folder or a concurrent writer only loses the measurement). With QUADSMC_COMPILE_LOG set,
    each compile is also appended to that file as a JSON line (kind, what was compiled,
    seconds, process, and the test that asked when under pytest): to see where a test
    suite's or a study's time goes, and whether two processes compiled the same kernel."""
    import json
    import os

    log = os.environ.get("QUADSMC_COMPILE_LOG")
    if log:
        try:
            with open(log, "a") as fh:
                fh.write(json.dumps({"kind": kind, "what": what, "seconds": round(seconds, 2),
                                     "n_ops": n_ops, "pid": os.getpid(),
                                     "test": os.environ.get("PYTEST_CURRENT_TEST", "")}) + "\n")
        except OSError:
            pass
    path = _times_file()
    try:
        times = json.loads(path.read_text()) if path.is_file() else {}
        if not isinstance(times, dict):
            times = {}
        times[_rate_key(kind)] = seconds / (n_ops if kind in _PER_STATEMENT else 1)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_text(json.dumps(times))
        os.replace(tmp, path)
    except (OSError, ValueError):
        pass


def simulate_fast(scenario: Scenario, controller: Any = None, estimator: Any = None,
                  tier: str = "auto", notice: Notice | None = None) -> Result:
    """`quadsmc.simulate` on the compiled engine: the same loop and components, compiled.

    `controller` / `estimator` replace the scenario's with your own components, as in
    `quadsmc.simulate`; they are checked once on the Python path, then compiled. `tier`: see
    `fly_records` (by default the generated kernel where the components trace); the Result's
    `engine` says which flew; `notice(message)` is told before anything is compiled.
    """
    flight = build(scenario, engine_kernels(), controller, estimator)
    flight.check(engine_wrap)
    rec, failure, engine, _ = fly_records(flight, tier, notice=notice)
    return replace(finish(scenario, flight, rec, failure), engine=engine)


def warm_up() -> float:
    """Compile (or load from numba's cache) the engine, both tiers, for the default scenario
    and its built-in estimators; returns the seconds it took."""
    import time

    from quadsmc.scenario import load_scenario

    t0 = time.perf_counter()
    for kind in ("ekf", "true_state", "finite_difference"):
        for tier in ("generated", "generic"):
            simulate_fast(load_scenario("paper", ["simulation.duration=0.01", "metrics.settle_time=0",
                                                  f"estimator.kind='{kind}'"]), tier=tier)
    return time.perf_counter() - t0
