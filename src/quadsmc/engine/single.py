"""One flight on the compiled loop."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from quadsmc.components import is_user_function, plain
from quadsmc.engine.jit import compiled, compiled_loop, jit_function
from quadsmc.results import Result
from quadsmc.scenario import Scenario
from quadsmc.sim import Flight, build, finish, run


def engine_wrap(fn):  # noqa: ANN001, ANN201
    """How the engine checks a component function: compiled if it is a user's."""
    return jit_function(fn) if is_user_function(fn) else plain(fn)


def compile_loop(flight: Flight) -> None:
    """Compile (or load) the loop for the flight's components: a flight of no steps."""
    empty = replace(flight, timing=flight.timing._replace(n_steps=0))
    run(empty, compiled_loop(flight.functions()))


def fly_compiled(flight: Flight, scenario: Scenario) -> Result:
    """Fly a built flight on the loop compiled for its components."""
    return finish(scenario, flight, *run(flight, compiled_loop(flight.functions())))


def simulate_fast(scenario: Scenario, controller: Any = None, estimator: Any = None) -> Result:
    """`quadsmc.simulate` on the compiled engine: the same loop and components, compiled.

    `controller` / `estimator` replace the scenario's with your own components, as in
    `quadsmc.simulate`; they are checked once on the Python path, then compiled.
    """
    flight = build(scenario, compiled().filter_series, controller, estimator)
    flight.check(engine_wrap)
    return fly_compiled(flight, scenario)


def warm_up() -> float:
    """Compile (or load from numba's cache) the engine; returns the seconds it took."""
    import time

    from quadsmc.scenario import load_scenario

    t0 = time.perf_counter()
    for kind in ("ekf", "true_state", "finite_difference"):
        simulate_fast(load_scenario("paper", ["simulation.duration=0.01", "metrics.settle_time=0",
                                              f"estimator.kind='{kind}'"]))
    return time.perf_counter() - t0
