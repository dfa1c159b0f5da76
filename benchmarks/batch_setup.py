"""What a short flight of a batch costs besides its loop: building it (draws, turbulence,
component records) and the batch's wall time, for the robustness cells' flight (robust_rigid,
6 s, rigid body, Dryden wind, gating, disturbance estimation).

    python benchmarks/batch_setup.py                    # this checkout
    python benchmarks/batch_setup.py --src /tmp/wt/src  # another checkout, for a before/after

Each run in its own process with its own kernel cache (QUADSMC_CACHE_DIR under /tmp), the
generated kernel compiled before anything is timed. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = """
import json, statistics, time
from quadsmc import robustness as rb
from quadsmc.engine import flight_seeds, simulate_batch
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.sim import build

row = ("rigid_body", "sat", True, "rotated_thrust")
sc = rb.cell_scenario([*rb.point_settings(rb.NOMINAL), *rb._config_overrides(*row)], 6.0)
ov = [[f"simulation.seed={s}"] for s in flight_seeds(0, RUNS)]
simulate_batch(sc, ov[:2], tier="generated")  # compile (or load) outside the timing
times = []
for _ in range(30):
    t = time.perf_counter()
    build(sc, engine_kernels())
    times.append(time.perf_counter() - t)
t = time.perf_counter()
b = simulate_batch(sc, ov, tier="generated")
wall = time.perf_counter() - t
print(json.dumps({"build_ms": 1e3 * statistics.median(times), "batch_s": wall,
                  "flights_per_s": RUNS / wall,
                  "loop_us_per_step": 1e6 * statistics.median(b.seconds) / sc.n_steps}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", help="the src folder of the checkout to measure (default: this one)")
    ap.add_argument("--runs", type=int, default=200)
    args = ap.parse_args()
    env = dict(os.environ)
    if args.src:
        env["PYTHONPATH"] = args.src
        env["QUADSMC_CACHE_DIR"] = "/tmp/quadsmc_bench_other"
    else:
        env["QUADSMC_CACHE_DIR"] = "/tmp/quadsmc_bench_this"
    out = subprocess.run([sys.executable, "-c", CHILD.replace("RUNS", str(args.runs))], env=env,
                         capture_output=True, text=True, check=True)
    print(json.dumps(json.loads(out.stdout.strip().splitlines()[-1]), indent=1))


if __name__ == "__main__":
    main()
