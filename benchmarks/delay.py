"""Late measurements on each tier, on this machine: the delay tables' sensor (a 100 Hz pose,
fused at its time of validity) on docs/limits.md's base (robust_rigid without its gust, the
nominal perturbation), 6 s flights: the rigid body (sat, DE on, rotated-thrust EKF) at 0, 10
and 50 ms, and the paper's plant (sat, DE on, the paper's EKF) at 136 ms, where every flight
still holds (the rigid body's fail within a second there: the generic loop stops a failed
flight, lanes fly it to the end, so its speeds would not compare).

    python benchmarks/delay.py             # about 6 minutes warm (compiles 6 kernels when cold)
    python benchmarks/delay.py --only 136  # the rows of these delays [ms]

For each delay: one flight on the generic compiled loop (what flew late measurements before)
and on the generated kernel, in us per plant step (best of 3, its records included); and a
batch of 200 seeded flights end to end (`simulate_batch`, metrics only) on the generic loop and
in lanes, in vehicle-steps per second. Compilation is excluded (a warm-up first). Not part of
the test suite.
"""

from __future__ import annotations

import argparse
import time

from quadsmc import limits as lm
from quadsmc import robustness as rb
from quadsmc.engine import flight_seeds, simulate_batch, simulate_fast

RIGID = ("rigid_body", "sat", True, "rotated_thrust")
PAPER = ("paper", "sat", True, "paper")
CASES = ((RIGID, 0.0), (RIGID, 10.0), (RIGID, 50.0), (PAPER, 136.0))


def one_flight(sc, tier: str) -> float:
    simulate_fast(sc, tier=tier)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        r = simulate_fast(sc, tier=tier)
        best = min(best, time.perf_counter() - t)
        assert r.engine == tier, r.engine
    return best / sc.n_steps * 1e6


def batch(sc, tier: str, runs: int) -> float:
    overrides = [[f"simulation.seed={s}"] for s in flight_seeds(0, runs)]
    simulate_batch(sc, overrides[:40] if tier == "generic" else overrides, tier=tier)
    t = time.perf_counter()
    flown = simulate_batch(sc, overrides, tier=tier)
    wall = time.perf_counter() - t
    want = "lanes" if tier == "prefer" else "generic"
    assert all(e.startswith(want) for e in flown.engines), set(flown.engines)
    return runs * sc.n_steps / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", type=float, nargs="*", help="the delays [ms] to fly")
    args = parser.parse_args()
    print("| plant | delay | one flight, generic | one flight, generated | ratio | 200 flights, "
          "generic | 200 flights, lanes | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for row, ms in CASES:
        if args.only and ms not in args.only:
            continue
        sc = rb.cell_scenario(lm.long_settings("delay", ms, row), 6.0)
        generic, generated = one_flight(sc, "generic"), one_flight(sc, "generated")
        slow, fast = batch(sc, "generic", 200), batch(sc, "prefer", 200)
        print(f"| {row[0]} | {ms:g} ms | {generic:.1f} us/step | {generated:.2f} us/step | "
              f"x{generic / generated:.1f} | "
              f"{slow / 1e3:.0f}k vehicle-steps/s | {fast / 1e3:.0f}k | x{fast / slow:.0f} |", flush=True)


if __name__ == "__main__":
    main()
