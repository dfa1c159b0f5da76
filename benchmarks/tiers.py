"""The engine's two tiers side by side: the generated straight-line kernel and the generic
compiled loop, with the Python path as the baseline. Not part of the test suite.

    python benchmarks/tiers.py              # about 3 minutes on 2 cores (cold compiles included)
    python benchmarks/tiers.py --repeats 3 --batch 200

Prints one markdown table, every figure from this one run:
- one flight of the default scenario (20 s at 1 kHz, EKF on), loop alone, thread CPU time,
  min of `repeats`: generated (NEES after the loop, and the NEES pass), generated with NEES
  in the loop, generic compiled loop, Python path (one run);
- a batch of `batch` two-second flights (simulate_batch, 2 threads), wall time, both tiers;
- compilation of the default run's kernels with an empty cache, and loading them cached, in
  child processes (each tier on its own).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def _child(code: str, cache: str) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "QUADSMC_CACHE_DIR": cache})
    return json.loads(out.stdout.strip().splitlines()[-1])


COMPILE = """
import json, time
t0 = time.perf_counter()
from quadsmc.scenario import load_scenario
from quadsmc.engine import simulate_fast
sc = load_scenario("paper", ["simulation.duration=0.01", "metrics.settle_time=0"])
t1 = time.perf_counter()
r = simulate_fast(sc, tier="{tier}")
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "compile_s": t2 - t1, "engine": r.engine}}))
"""


def _cpu(fn) -> float:  # noqa: ANN001
    t = time.thread_time()
    fn()
    return time.thread_time() - t


def single(repeats: int) -> dict:
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import compile_generated, generate
    from quadsmc.engine.jit import compiled_loop
    from quadsmc.loop import Records
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build, new_records, run, simulate

    sc = load_scenario("paper")
    fl = build(sc, engine_kernels())
    tm, inp = fl.timing, fl.inputs
    n = tm.n_steps
    out: dict[str, float] = {"steps": n}
    for nees_in_loop in (False, True):
        gen = generate(fl, nees_in_loop)
        loop, after = compile_generated(gen)
        best_loop = best_after = float("inf")
        for _ in range(repeats):
            rec = new_records(n, inp.sensor_idx.size, tm.dt)
            pp = np.empty((n, max(gen.n_packed, 1)))
            status = np.zeros(2, dtype=np.int64)
            best_loop = min(best_loop, _cpu(lambda loop=loop, gen=gen, rec=rec, pp=pp, status=status: loop(
                gen.params, gen.init, inp.sensor_noise, np.zeros((1, 3)), np.zeros((1, 12)), tm.dt,
                n, Records(**rec), pp, status, 0)))
            if after is not None:
                best_after = min(best_after, _cpu(lambda: after(pp, rec["X"], rec["X_hat"],  # noqa: B023
                                                                rec["nees"], n)))  # noqa: B023
        key = "gen_nees_loop" if nees_in_loop else "gen"
        out[f"{key}_us"] = best_loop / n * 1e6
        if after is not None:
            out["gen_nees_pass_us"] = best_after / n * 1e6
        out[f"{key}_ops"] = gen.n_ops
    loop = compiled_loop(fl.loop_functions())
    run(fl, loop)
    out["generic_us"] = min(_cpu(lambda: run(fl, loop)) for _ in range(repeats)) / n * 1e6
    t = time.perf_counter()
    simulate(sc)
    out["python_us"] = (time.perf_counter() - t) / n * 1e6
    return out


def batch(n: int) -> dict:
    from quadsmc.engine import flight_seeds, simulate_batch
    from quadsmc.scenario import load_scenario

    base = load_scenario("paper", ["simulation.duration=2.0", "metrics.settle_time=0.5"])
    ov = [[f"simulation.seed={s}"] for s in flight_seeds(1, n)]
    out = {}
    for tier in ("generated", "generic"):
        simulate_batch(base, ov[:2], tier=tier)  # compiled outside the timing
        t = time.perf_counter()
        b = simulate_batch(base, ov, tier=tier, workers=2)
        dt = time.perf_counter() - t
        assert b.failures == 0
        out[tier] = n * base.n_steps / dt
        out[f"{tier}_loop_us"] = float(np.median(b.seconds)) / base.n_steps * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--batch", type=int, default=1000)
    args = ap.parse_args()
    comp = {}
    for tier in ("generated", "generic"):
        with tempfile.TemporaryDirectory() as cache:
            cold = _child(COMPILE.format(tier=tier), cache)
            warm = _child(COMPILE.format(tier=tier), cache)
        comp[tier] = (cold, warm)
        assert cold["engine"].startswith(tier), cold
    s = single(args.repeats)
    b = batch(args.batch)
    g = s["gen_us"]
    print(f"load average: {os.getloadavg()[0]:.2f}; one flight = {s['steps']} steps\n")
    print("| what | us/step | vs generic | vs Python |")
    print("|---|---|---|---|")
    rows = [("one flight, generated, NEES after the loop (loop alone)", g),
            ("  + the NEES pass over the flight", s["gen_nees_pass_us"]),
            ("one flight, generated, NEES in the loop", s["gen_nees_loop_us"]),
            ("one flight, generic compiled loop (NEES in the loop)", s["generic_us"]),
            ("one flight, Python path", s["python_us"])]
    for name, v in rows:
        print(f"| {name} | {v:.3f} | x{s['generic_us'] / v:.1f} | x{s['python_us'] / v:.0f} |")
    print(f"\nstatements in the generated loop: {s['gen_ops']} (NEES after), "
          f"{s['gen_nees_loop_ops']} (NEES in the loop)\n")
    print(f"| batch of {args.batch} two-second flights, 2 threads | vehicle-steps/s "
          "| loop us/step (median) |")
    print("|---|---|---|")
    for tier in ("generated", "generic"):
        print(f"| {tier} | {b[tier]:,.0f} | {b[tier + '_loop_us']:.2f} |")
    print(f"\nratio generated / generic: x{b['generated'] / b['generic']:.2f}\n")
    print("| default run's kernels | empty cache (s) | cached (s) | imports (s) |")
    print("|---|---|---|---|")
    for tier, (cold, warm) in comp.items():
        print(f"| {tier} | {cold['compile_s']:.1f} | {warm['compile_s']:.2f} | {warm['import_s']:.2f} |")


if __name__ == "__main__":
    main()
