"""One robustness cell end to end, on this machine: `simulate_batch` of 1000 seeded flights of
6 s (docs/robustness.md's cells), for the heaviest row (rigid body, sat, DE on, rotated-thrust
EKF) and the lightest (paper plant, sign, DE off), at the nominal wind, mass error and outliers.

    python benchmarks/cell.py            # about 2 minutes warm (compiles twice when cold)

Prints each cell's wall time (best of 2, after a warm-up cell that compiles the batch kernel),
the time spent building the flights on the main thread, and the kernel's speed alone in one
thread (a block of 32 prebuilt flights, best of 3). Not part of the test suite.
"""

from __future__ import annotations

import cProfile
import pstats
import time

from quadsmc import robustness as rb
from quadsmc.engine import flight_seeds, simulate_batch
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.engine.generate import compile_generated, program_for
from quadsmc.engine.lanes import LANES, fly_block
from quadsmc.sim import build

ROWS = {"rigid_body sat DE rotated_thrust": ("rigid_body", "sat", True, "rotated_thrust"),
        "paper sign no-DE paper": ("paper", "sign", False, "paper")}


def kernel_alone(settings: list[str]) -> tuple[float, int]:
    scs = [rb.cell_scenario([*settings, f"simulation.seed={i}"], 2.0) for i in range(LANES)]
    flights = [build(sc, engine_kernels(), draw_in_kernel=True) for sc in scs]
    progs = [program_for(flights[0], lanes=LANES, shared=True)] * LANES
    kernel, _ = compile_generated(progs[0])
    fly_block(flights, progs, kernel, 0.5)
    best = 1e9
    for _ in range(3):
        t = time.perf_counter()
        fly_block(flights, progs, kernel, 0.5)
        best = min(best, time.perf_counter() - t)
    return LANES * flights[0].n_steps / best, progs[0].n_ops


def main() -> None:
    for label, row in ROWS.items():
        settings = [*rb.point_settings(rb.NOMINAL), *rb._config_overrides(*row)]
        sc = rb.cell_scenario(settings, 6.0)
        overrides = [[f"simulation.seed={s}"] for s in flight_seeds(0, 1000)]
        simulate_batch(sc, overrides)  # compiles the batch kernel if it is not cached
        walls = []
        for _ in range(2):
            t = time.perf_counter()
            simulate_batch(sc, overrides)
            walls.append(time.perf_counter() - t)
        prof = cProfile.Profile()
        prof.enable()
        simulate_batch(sc, overrides)
        prof.disable()
        building = next(v[3] for k, v in pstats.Stats(prof).stats.items()  # type: ignore[attr-defined]
                        if k[0].endswith("sim.py") and k[2] == "build")
        speed, ops = kernel_alone(settings)
        print(f"{label}: cell {min(walls):.2f} s (runs {', '.join(f'{w:.2f}' for w in walls)}); "
              f"building the flights {building:.2f} s of the main thread (under cProfile); "
              f"kernel alone {speed / 1e6:.2f} M vehicle-steps/s in one thread ({ops} statements a step)",
              flush=True)


if __name__ == "__main__":
    main()
