"""The compiled engine: loop.py's closed loop compiled by numba for any set of components.

`simulate_fast(scenario)` gives the same Result as `quadsmc.simulate(scenario)` (to 1e-9; the
tests check every packaged scenario), in a fraction of the time, for built-in and user
components alike. `simulate_batch` flies many
variations in parallel threads (the compiled loop releases the GIL) and returns one row of
metrics per flight, with decimated time series only when asked for.
"""


from quadsmc.engine.batch import BatchResult, flight_seeds, simulate_batch
from quadsmc.engine.single import simulate_fast, warm_up

__all__ = ["BatchResult", "flight_seeds", "simulate_batch", "simulate_fast", "warm_up"]
