"""Cost per step of each controller and estimator on the compiled engine, and of a user's.

    python benchmarks/components.py                 # one flight each, then the batches
    python benchmarks/components.py --runs 1000     # montecarlo-size batches (the issue's)
    python benchmarks/components.py --baseline DIR  # also time an older checkout's engine

One flight of the default scenario (20 s at 1 kHz) per controller x estimator, the median of
`--repeats` timed flights after a warm-up flight (compilation excluded), then a batch of
`--runs` 2-s flights of the built-in SMC and of examples/pd_controller.py (a user component
selected by its file path) with the EKF, as `quadsmc montecarlo` flies them. With
`--baseline DIR` (a checkout of an earlier commit, e.g. made by `git worktree add`), the same
default-scenario flight is timed on that checkout's engine in a child process, for the
"no slower than before" ratio. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PD = f"{ROOT / 'examples' / 'pd_controller.py'}:PD"

OLD = """
import json, statistics, time, quadsmc
from quadsmc.engine import simulate_fast, warm_up
warm_up()
sc = quadsmc.load_scenario("paper")
ts = []
for _ in range({repeats}):
    t = time.perf_counter(); simulate_fast(sc); ts.append(time.perf_counter() - t)
print(json.dumps({{"us_per_step": statistics.median(ts) / sc.n_steps * 1e6}}))
"""


def one_flight(controller: str, estimator: str, repeats: int) -> float:
    import quadsmc
    from quadsmc.engine import simulate_fast

    sc = quadsmc.load_scenario("paper", [f"controller={{kind='{controller}'}}",
                                         f"estimator.kind='{estimator}'"])
    simulate_fast(sc)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        simulate_fast(sc)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts) / sc.n_steps * 1e6


def batch(controller: str, runs: int) -> float:
    import quadsmc
    from quadsmc.engine import flight_seeds, simulate_batch

    base = quadsmc.load_scenario("paper", [f"controller={{kind='{controller}'}}",
                                           "simulation.duration=2.0", "metrics.settle_time=0.5"])
    ov = [[f"simulation.seed={s}"] for s in flight_seeds(1, runs)]
    simulate_batch(base, ov[:2])
    t = time.perf_counter()
    simulate_batch(base, ov)
    return (time.perf_counter() - t) / (runs * base.n_steps) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", type=int, default=200, help="flights per batch (default 200)")
    ap.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                    help="an older checkout whose engine to time on the same flight")
    args = ap.parse_args()
    from quadsmc.engine import warm_up

    warm_up()
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    print("one flight, default scenario (20 s at 1 kHz), us/step on the engine:")
    controllers = ["smc", "pid", "lqr", "se3", "backstepping", "fl", "sta", PD]
    estimators = ["ekf", "ukf", "luenberger", "true_state"]
    table = {}
    for c in controllers:
        table[c] = [one_flight(c, e, args.repeats) for e in estimators]
    print(f"  {'controller':14s} " + " ".join(f"{e:>11s}" for e in estimators))
    for c, row in table.items():
        name = "user PD" if c == PD else c
        print(f"  {name:14s} " + " ".join(f"{v:11.2f}" for v in row))
    if args.baseline is not None:
        env = {**os.environ, "PYTHONPATH": str(args.baseline / "src")}
        out = subprocess.run([sys.executable, "-c", OLD.format(repeats=args.repeats)], env=env,
                             capture_output=True, text=True, check=True)
        old = json.loads(out.stdout.strip().splitlines()[-1])["us_per_step"]
        new = table["smc"][0]
        print(f"SMC + EKF, this engine {new:.2f} us/step, {args.baseline} {old:.2f} us/step: "
              f"ratio {new / old:.2f}")
    smc, pd = batch("smc", args.runs), batch(PD, args.runs)
    print(f"batch of {args.runs} 2-s flights with the EKF (as montecarlo flies them), wall us/step "
          f"per flight on 2 threads: SMC {smc:.2f}, user PD {pd:.2f} (ratio {pd / smc:.2f})")


if __name__ == "__main__":
    main()
