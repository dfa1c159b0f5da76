"""The batch kernel (flights in lanes) against the batches before it, on this machine.

    python benchmarks/lanes.py              # about 3 minutes on 2 cores
    python benchmarks/lanes.py --quick      # N = 1000 only

Default scenario (`paper`, EKF on), flights of 2 s at 1 kHz, metrics only:
- the kernel alone: blocks of 64 prebuilt flights, in 1 and 2 threads, vehicle-steps/s;
- end to end (`simulate_batch`, scenario building and noise included) at N = 1000 and 10000;
- the same batch on the per-flight generated kernel (the batch before lanes) and on the
  generic compiled loop, at N = 1000;
- the kernel's state per flight (bytes) and the inputs it packs per block (the kernel draws
  the sensor and plant noise itself: quadsmc.noise).
Compilation is excluded (a warm-up batch first). Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor


def kernel_alone(blocks: int, threads: int) -> float:
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.generate import compile_generated, program_for
    from quadsmc.engine.lanes import LANES, fly_block
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    base = ["simulation.duration=2", "metrics.settle_time=0.5"]
    flights = [build(load_scenario("paper", [*base, f"simulation.seed={i}"]), engine_kernels(),
                     draw_in_kernel=True) for i in range(LANES)]
    progs = [program_for(flights[0], lanes=LANES, shared=True)] * LANES  # a seed sweep's block
    kernel, _ = compile_generated(progs[0])
    fly_block(flights, progs, kernel, 0.5)
    best = 0.0
    for _ in range(5):
        t0 = time.perf_counter()
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(lambda _: fly_block(flights, progs, kernel, 0.5), range(blocks)))
        best = max(best, blocks * LANES * flights[0].n_steps / (time.perf_counter() - t0))
    return best


def end_to_end(n: int, tier: str, record_every: int = 0) -> dict:
    from quadsmc.engine import flight_seeds, simulate_batch
    from quadsmc.scenario import load_scenario

    base = load_scenario("paper", ["simulation.duration=2", "metrics.settle_time=0.5"])
    ov = [[f"simulation.seed={s}"] for s in flight_seeds(1, n)]
    keys = ("t",) if record_every else None
    simulate_batch(base, ov[:64], tier=tier, record_every=record_every, series_keys=keys)
    t0 = time.perf_counter()
    b = simulate_batch(base, ov, tier=tier, record_every=record_every, series_keys=keys)
    dt = time.perf_counter() - t0
    return {"n": n, "seconds": dt, "steps_per_s": n * base.n_steps / dt,
            "engines": sorted(set(b.engines)), "failures": b.failures}


def state_bytes() -> dict:
    from quadsmc.engine.generate import lane_rows, program_for
    from quadsmc.engine.lanes import LANES, SEGMENT_STEPS
    from quadsmc.metrics import WINDOW_SUMS, settle_row, window_rows
    from quadsmc.scenario import load_scenario
    from quadsmc.sim import build

    sc = load_scenario("paper", ["simulation.duration=2", "metrics.settle_time=0.5"])
    flight = build(sc, draw_in_kernel=True)  # as a batch builds it: the kernel draws the noise
    gen = program_for(flight, lanes=LANES, shared=True)  # a seed sweep: one configuration
    rows = lane_rows(gen.init.size, gen.binit.size)
    n = sc.n_steps
    windows = max(1, (n - settle_row(n, sc.simulation.dt, 0.5)) // window_rows(sc.simulation.dt))
    per_flight = 8 * (rows["pro"] + gen.n_pro + windows * WINDOW_SUMS)  # params: once a block
    steps = min(n, SEGMENT_STEPS)
    inp = flight.inputs  # what is packed per segment: only what the kernel does not draw
    inputs = 8 * steps * (inp.sensor_noise.shape[1] * (inp.sensor_noise.shape[0] > 0)
                          + 3 * (inp.wind.shape[0] > 0) + 12 * (inp.plant_noise.shape[0] > 0))
    return {"state_bytes_per_flight": per_flight, "of_which_state_st": 8 * gen.init.size,
            "configuration_per_block": 8 * (gen.n_pro + gen.params.size),
            "inputs_bytes_per_flight_per_segment": inputs, "statements": gen.n_ops}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    out: dict = {"kernel_1_thread": kernel_alone(16, 1), "kernel_2_threads": kernel_alone(32, 2)}
    print(json.dumps(out), flush=True)
    for n in (1000,) if args.quick else (1000, 10000):
        out[f"lanes_{n}"] = end_to_end(n, "prefer")
        print(json.dumps(out[f"lanes_{n}"]), flush=True)
    out["generated_1000"] = end_to_end(1000, "prefer", record_every=10**9)
    print(json.dumps(out["generated_1000"]), flush=True)
    out["generic_1000"] = end_to_end(1000, "generic")
    print(json.dumps(out["generic_1000"]), flush=True)
    out.update(state_bytes())
    out["second_core"] = out["kernel_2_threads"] / out["kernel_1_thread"]
    print(json.dumps(out, indent=1))
    for k in ("lanes_1000", "generated_1000", "generic_1000"):
        print(f"{k}: {out[k]['steps_per_s'] / 1e6:.3f} M vehicle-steps/s end to end")
    print(f"kernel: {out['kernel_1_thread'] / 1e6:.2f} M (1 thread), "
          f"{out['kernel_2_threads'] / 1e6:.2f} M (2 threads, x{out['second_core']:.2f})")


if __name__ == "__main__":
    main()
