"""Cold compile times of the engine's kernels, with numba's typing memoised and without.

    python benchmarks/compile.py            # about 10 minutes: every kernel compiled twice

Each kernel is compiled in a child process with an empty kernel cache (QUADSMC_CACHE_DIR in a
temporary folder), once with QUADSMC_TYPING_MEMO=0 (numba as it comes) and once with the memo
of engine/typing_memo.py; the child times the compile and first call and prints a digest of
the flight's records, which must agree between the two. Run it on an idle machine: the two
children of a row run one after the other. Not part of the test suite.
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

ROWS = [("generated", "paper"), ("generic", "paper"), ("lanes", "paper"),
        ("generated", "robust_rigid"), ("lanes", "robust_rigid")]


def child(what: str, name: str, memo: bool) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "QUADSMC_CACHE_DIR": cache, "QUADSMC_TYPING_MEMO": "1" if memo else "0"}
        out = subprocess.run([sys.executable, "-c", CHILD, what, name], env=env, check=True,
                             capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    print("| kernel | scenario | statements | numba as it comes | typing memoised | ratio | same records |")
    print("|---|---|---|---|---|---|---|")
    for what, name in ROWS:
        off, on = child(what, name, False), child(what, name, True)
        same = "yes" if off["digest"] == on["digest"] else "NO"
        print(f"| {what} | {name} | {on['ops'] or '-'} | {off['seconds']:.1f} s | {on['seconds']:.1f} s "
              f"| x{off['seconds'] / on['seconds']:.2f} | {same} |", flush=True)


if __name__ == "__main__":
    main()
