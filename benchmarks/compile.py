"""Cold compile times of the engine's kernels: the generated ones by numba and by
engine/native.py (LLVM directly), the generic loop by numba with its typing memoised and not.

    python benchmarks/compile.py            # about 12 minutes

Each kernel is compiled in a child process with an empty kernel cache (QUADSMC_CACHE_DIR in a
temporary folder); the child times the compile and first flight (half a second) and prints a
digest of the flight's records (the one-flight kernels' X, the lanes' metrics), which must
agree between the two columns. A generated row runs a third child on the native cache the
second left: the cached load. Run it on an idle machine: the children of a row run one after
the other. Not part of the test suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import hashlib, json, sys, time
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.engine.generate import compile_generated, program_for, run_generated
from quadsmc.engine.lanes import LANES, fly_block
from quadsmc.scenario import load_scenario
from quadsmc.sim import build

what, name = sys.argv[1], sys.argv[2]
from quadsmc.engine import generate
generate.MAX_OPS = int(sys.argv[3])
sc = load_scenario(name, ["simulation.duration=0.5", "metrics.settle_time=0.2"])
t = time.perf_counter()
if what == "generic":
    from quadsmc.engine import simulate_fast
    res = simulate_fast(sc, tier="generic")
    digest = hashlib.sha256(res.arrays["X"].tobytes()).hexdigest()[:16]
    ops = 0
elif what == "generated":
    flight = build(sc, engine_kernels())
    gen = program_for(flight)
    rec, _ = run_generated(flight, gen, compile_generated(gen))
    digest = hashlib.sha256(rec["X"].tobytes()).hexdigest()[:16]
    ops = gen.n_ops
else:
    scs = [load_scenario(name, ["simulation.duration=0.5", "metrics.settle_time=0.2",
                                f"simulation.seed={i}"]) for i in range(LANES)]
    flights = [build(s, engine_kernels(), draw_in_kernel=True) for s in scs]
    gen = program_for(flights[0], lanes=LANES, shared=True)
    rows = fly_block(flights, [gen] * LANES, compile_generated(gen)[0], 0.2)
    digest = hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()[:16]
    ops = gen.n_ops
print(json.dumps({"seconds": time.perf_counter() - t, "digest": digest, "ops": ops}))
"""

ROWS = [("generated", "paper"), ("lanes", "paper"), ("generated", "robust_rigid"),
        ("lanes", "robust_rigid"), ("generated", "autopilot")]
GENERIC = ["paper"]


def child(what: str, name: str, cache: str, memo: bool = True, backend: str = "native",
          max_ops: int = 14000) -> dict:
    env = {**os.environ, "QUADSMC_CACHE_DIR": cache, "QUADSMC_TYPING_MEMO": "1" if memo else "0",
           "QUADSMC_BACKEND": backend}
    out = subprocess.run([sys.executable, "-c", CHILD, what, name, str(max_ops)], env=env,
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    print("| kernel | scenario | statements | numba (typing memoised) | native | ratio | native, cached "
          "| same records |")
    print("|---|---|---|---|---|---|---|---|")
    for what, name in ROWS:
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            nb = child(what, name, a, backend="numba")
            nat = child(what, name, b)
            warm = child(what, name, b)
        same = "yes" if nb["digest"] == nat["digest"] == warm["digest"] else "NO"
        print(f"| {what} | {name} | {nat['ops']} | {nb['seconds']:.1f} s | {nat['seconds']:.1f} s "
              f"| x{nb['seconds'] / nat['seconds']:.1f} | {warm['seconds']:.2f} s | {same} |", flush=True)
    print()
    print("| kernel | scenario | numba as it comes | typing memoised | ratio | same records |")
    print("|---|---|---|---|---|---|")
    for name in GENERIC:
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            off, on = child("generic", name, a, memo=False), child("generic", name, b)
        same = "yes" if off["digest"] == on["digest"] else "NO"
        print(f"| generic | {name} | {off['seconds']:.1f} s | {on['seconds']:.1f} s "
              f"| x{off['seconds'] / on['seconds']:.2f} | {same} |", flush=True)


if __name__ == "__main__":
    main()
