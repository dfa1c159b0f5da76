"""The compiled engine: loop.py's closed loop compiled for any set of components.

`simulate_fast(scenario)` gives the same Result as `quadsmc.simulate(scenario)` (to 1e-9; the
tests check every packaged scenario), in a fraction of the time, for built-in and user
components alike. `simulate_batch` flies many
variations in parallel threads (the compiled loop releases the GIL) and returns one row of
metrics per flight, with decimated time series only when asked for.
"""


import os
import sys


def _wide_vectors() -> None:
    """512-bit vectors where the CPU has AVX-512: LLVM prefers 256 bits on such cores by
    default (a tuning flag from CPUs that slowed their clock for 512-bit code), and the batch
    kernel's loops over flights gain 1.3x from the wider ones (docs/benchmarks.md). Set
    before numba is imported (numba reads NUMBA_CPU_FEATURES once); a user's
    NUMBA_CPU_FEATURES, or numba already imported, is left as it is. The numbers do not change:
    each lane does the same IEEE operations at either width (numba contracts no FMA)."""
    if "numba" in sys.modules or os.environ.get("NUMBA_CPU_FEATURES"):
        return
    try:
        import llvmlite.binding as llvm

        features = llvm.get_host_cpu_features().flatten()
    except (ImportError, RuntimeError, OSError):  # pragma: no cover - no usable llvmlite
        return
    if "+avx512f" in features.split(","):
        os.environ["NUMBA_CPU_FEATURES"] = features + ",-prefer-256-bit"


_wide_vectors()

from quadsmc.engine.batch import BatchResult, flight_seeds, simulate_batch  # noqa: E402
from quadsmc.engine.single import simulate_fast, warm_up  # noqa: E402

__all__ = ["BatchResult", "flight_seeds", "simulate_batch", "simulate_fast", "warm_up"]
