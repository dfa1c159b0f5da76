"""quadsmc benchmark: the compiled engine against the plain Python path and FilterPy.

    python benchmarks/bench.py            # the full run (about 5 minutes on 2 cores)
    python benchmarks/bench.py --quick    # smaller batches, for a smoke test
    python benchmarks/bench.py --sizes 1,100,1000

Prints, side by side on this machine: closed-loop us/step for one flight (default scenario,
20 s at 1 kHz, EKF on) on the engine and on the Python path; vehicle-steps/s for batches of
1, 100, 1000 and 10000 flights; first-call warm-up (empty cache) and cached warm-up; peak
memory of the 10000-flight metrics-only batch; and one 12-state EKF predict+update on the
engine, on quadsmc's Python filter and on FilterPy's. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def _child(code: str, env: dict | None = None) -> dict:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, **(env or {})})
    return json.loads(out.stdout.strip().splitlines()[-1])


WARM = """
import json, time
t = time.perf_counter()
import quadsmc.engine as e
s = e.warm_up()
print(json.dumps({"warm_up_s": s, "with_import_s": time.perf_counter() - t}))
"""

BATCH = """
import json, resource, time, quadsmc
from quadsmc.engine import flight_seeds, simulate_batch, warm_up
warm_up()
n, secs = {n}, {secs}
base = quadsmc.load_scenario("paper", [f"simulation.duration={{secs}}", "metrics.settle_time=0.5"])
ov = [[f"simulation.seed={{s}}"] for s in flight_seeds(1, n)]
simulate_batch(base, ov[:64])  # the batch kernel compiled (or loaded) outside the timing
t = time.perf_counter()
b = simulate_batch(base, ov)
dt = time.perf_counter() - t
print(json.dumps({{"n": n, "seconds": dt, "steps_per_s": n * base.n_steps / dt,
                   "failures": b.failures,
                   "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def single_flight(repeats: int) -> dict:
    import quadsmc
    from quadsmc.engine import simulate_fast, warm_up

    warm_up()
    sc = quadsmc.load_scenario("paper")
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        simulate_fast(sc)
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    quadsmc.simulate(sc)
    py = time.perf_counter() - t
    fast = statistics.median(times)
    return {"steps": sc.n_steps, "fast_s": fast, "fast_us_per_step": fast / sc.n_steps * 1e6,
            "python_s": py, "python_us_per_step": py / sc.n_steps * 1e6}


def ekf_step() -> dict:
    from filterpy.kalman import ExtendedKalmanFilter

    import quadsmc
    from quadsmc.engine.jit import compiled
    from quadsmc.estimation import QuadrotorEKF
    from quadsmc.model import rk4_step, rk4_step_jacobian

    sc = quadsmc.load_scenario("paper")
    p = sc.vehicle.vector()
    dt = sc.simulation.dt
    est = QuadrotorEKF(sc.estimator, sc.sensors.indices, p, dt, np.zeros(12))
    flt = est.filter
    zero = np.zeros(6)
    U = np.array([p[0] * p[2], 0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    n = 5000
    ys = rng.normal(0.0, 0.01, (n, 6))

    # FilterPy: predict_x overridden for the nonlinear model, F set before each predict.
    class NL(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            self.x = rk4_step(self.x.ravel(), u, p, zero, dt).reshape(-1, 1)

    fp = NL(12, 6)
    fp.x = np.zeros((12, 1))
    fp.P, fp.Q, fp.R = flt.P0.copy(), flt.Q.copy(), flt.R.copy()
    C = est.C
    t = time.perf_counter()
    for k in range(n):
        fp.F = rk4_step_jacobian(fp.x.ravel(), U, p, zero, dt)
        fp.predict(U)
        fp.update(ys[k].reshape(-1, 1), lambda x: C, lambda x: C @ x)
    t_fp = (time.perf_counter() - t) / n

    st = est.init()
    t = time.perf_counter()
    for k in range(n):
        st = est.predict(st, U)
        st, _ = est.update(st, ys[k])
    t_py = (time.perf_counter() - t) / n

    K = compiled()
    import numba

    jac, rk4, cov, upd = K.rk4_step_jacobian, K.rk4_step, K.covariance_predict, K.ekf_update
    from quadsmc.linalg import matmul

    @numba.njit
    def loop(x, P, Q, R, gates, C, ys, U, p, dt):
        z6 = np.zeros(6)
        for k in range(ys.shape[0]):
            Fm = jac(x, U, p, z6, dt)
            x = rk4(x, U, p, z6, dt)
            P = cov(Fm, P, Q)
            x, P, _, _, _, _, _ = upd(x, P, ys[k], matmul(C, x), C, R, gates)
        return x, P

    args = (np.zeros(12), flt.P0.copy(), flt.Q, flt.R, flt.gates, C, ys, U, p, dt)
    loop(*args)
    t = time.perf_counter()
    loop(*args)
    t_jit = (time.perf_counter() - t) / n
    return {"filterpy_us": t_fp * 1e6, "quadsmc_python_us": t_py * 1e6, "engine_us": t_jit * 1e6}


def _cpu() -> str:
    """The CPU's model and its widest vectors: this project's machines differ from day to day
    (an Intel core with AVX-512 one day, an AMD one with AVX2 the next), and the batch
    kernel's speed follows the vector width."""
    import llvmlite.binding as llvm

    llvm.initialize_native_target()
    model = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    feats = llvm.get_host_cpu_features().flatten().split(",")
    width = "AVX-512" if "+avx512f" in feats else "AVX2" if "+avx2" in feats else "SSE"
    return f"{model} ({llvm.get_host_cpu_name()}, {width})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="batches of 1, 10, 100 only")
    ap.add_argument("--sizes", default=None, metavar="N,N,...",
                    help="batch sizes (default 1,100,1000,10000; --quick: 1,10,100)")
    ap.add_argument("--flight-seconds", type=float, default=2.0,
                    help="flight length in the batch runs [s] (default 2)")
    args = ap.parse_args()

    import numba

    print(f"machine: {_cpu()}, {os.cpu_count()} cores, Python {sys.version.split()[0]}, "
          f"numpy {np.__version__}, numba {numba.__version__}")
    with tempfile.TemporaryDirectory() as cache:
        cold = _child(WARM, {"QUADSMC_CACHE_DIR": cache})
        warm = _child(WARM, {"QUADSMC_CACHE_DIR": cache})
    print(f"warm-up, empty cache:   {cold['warm_up_s']:.2f} s (with imports {cold['with_import_s']:.2f} s)")
    print(f"warm-up, cached:        {warm['warm_up_s']:.2f} s (with imports {warm['with_import_s']:.2f} s)")

    s = single_flight(3 if args.quick else 5)
    print(f"one flight, 20 s at 1 kHz, EKF on ({s['steps']} steps):")
    print(f"  engine       {s['fast_s']:.3f} s  = {s['fast_us_per_step']:.2f} us/step")
    print(f"  Python path  {s['python_s']:.3f} s  = {s['python_us_per_step']:.1f} us/step"
          f"  (engine x{s['python_s'] / s['fast_s']:.0f} faster)")

    e = ekf_step()
    print("one 12-state EKF predict + update (RK4 model, exact Jacobian; eq. 20 from S = U D U^T,"
          " FilterPy's in Joseph form):")
    print(f"  engine       {e['engine_us']:.2f} us")
    print(f"  quadsmc Python filter {e['quadsmc_python_us']:.1f} us")
    ratio = e["filterpy_us"] / e["engine_us"]
    print(f"  FilterPy 2.0 {e['filterpy_us']:.1f} us  (engine x{ratio:.0f} faster)")

    if args.sizes:
        sizes = tuple(int(v) for v in args.sizes.split(","))
    else:
        sizes = (1, 10, 100) if args.quick else (1, 100, 1000, 10000)
    print(f"batches of {args.flight_seconds:g} s flights (default scenario, EKF on), metrics only:")
    for n in sizes:
        r = _child(BATCH.format(n=n, secs=args.flight_seconds))
        print(f"  N = {n:6d}: {r['seconds']:8.2f} s, {r['steps_per_s']:12,.0f} vehicle-steps/s, "
              f"peak RSS {r['peak_rss_mb']:.0f} MB, {r['failures']} failed")


if __name__ == "__main__":
    main()
