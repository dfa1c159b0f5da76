"""Heap blocks a step on the generic compiled loop for every built-in component (numba's NRT
statistics: a 2 s flight's blocks minus a 1 s flight's, per step), each controller with the
EKF and each estimator with the SMC, on both plants. Not part of the test suite (each set of
components compiles its own generic loop, about 35 s): tests/test_allocation.py checks the
paper's set and its options.

    python benchmarks/allocations.py        # about 8 minutes on 2 cores with an empty cache
"""

from __future__ import annotations

import time

from numba.core.runtime import _nrt_python, rtsys

import quadsmc
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.engine.single import fly_records
from quadsmc.sim import build

CASES = [
    *((f"controller {c}", "paper", [f"controller={{kind='{c}'}}"])
      for c in ("smc", "pid", "lqr", "se3", "backstepping", "fl", "sta")),
    *((f"estimator {e}", "paper", [f"estimator={{kind='{e}'}}"])
      for e in ("ukf", "luenberger", "true_state", "finite_difference")),
    ("estimator ins (IMU)", "paper", ["estimator={kind='ins'}", "sensors.imu.enabled=true"]),
    ("rigid body, EKF", "robust_rigid", []),
]


def blocks_per_step(name: str, sets: list[str]) -> float:
    taken = []
    for seconds in (1.0, 2.0):
        sc = quadsmc.load_scenario(name, [f"simulation.duration={seconds}", "metrics.settle_time=0",
                                          *sets])
        flight = build(sc, engine_kernels())
        fly_records(flight, "generic")
        before = rtsys.get_allocation_stats().alloc
        fly_records(flight, "generic")
        taken.append((rtsys.get_allocation_stats().alloc - before, flight.timing.n_steps))
    (a, na), (b, nb) = taken
    return (b - a) / (nb - na)


def main() -> None:
    _nrt_python.memsys_enable_stats()
    print("| components | heap blocks a step |\n|---|---|")
    for label, name, sets in CASES:
        t = time.perf_counter()
        n = blocks_per_step(name, sets)
        print(f"| {label} | {n:g} |  ({time.perf_counter() - t:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
