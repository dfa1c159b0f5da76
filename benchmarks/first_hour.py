"""A newcomer's first commands, timed: `import quadsmc`, `quadsmc --help`, the default
`quadsmc run` with an empty cache (compiling) and warm, and what the run leaves on disk.
Not part of the test suite.

    python benchmarks/first_hour.py                                  # this checkout
    python benchmarks/first_hour.py --src /tmp/before/src --run "run --compiled"   # another one

Every command runs in a child process (`python -m quadsmc`, the checkout's src first on the
path), wall time, the best of `--repeats` where the command is repeatable; the cold run gets a
fresh QUADSMC_CACHE_DIR. The calibration line is one generated-tier flight's loop per step in
this run, so that runs on a machine whose speed drifts can be compared as ratios.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _time(args: list[str], env: dict[str, str], cwd: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(args, env=env, cwd=cwd, check=True, capture_output=True)
    return time.perf_counter() - t0


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--src", default=str(Path(__file__).resolve().parents[1] / "src"))
    ap.add_argument("--run", default="run", help="the run command's words after `quadsmc`")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="quadsmc_first_hour_")
    cache = tempfile.mkdtemp(prefix="quadsmc_cache_")
    env = {**os.environ, "PYTHONPATH": a.src, "QUADSMC_CACHE_DIR": cache}
    py = [sys.executable]
    q = [*py, "-m", "quadsmc"]
    rows = []
    rows.append(("`import quadsmc`", min(_time([*py, "-c", "import quadsmc"], env, work)
                                         for _ in range(a.repeats))))
    rows.append(("`quadsmc --help`", min(_time([*q, "--help"], env, work) for _ in range(a.repeats))))
    run = [*q, *shlex.split(a.run), "--out", "out"]
    rows.append((f"`quadsmc {a.run}`, empty cache", _time(run, env, work)))
    rows.append((f"`quadsmc {a.run}`, warm", min(_time(run, env, work) for _ in range(a.repeats))))
    size = _size(Path(work) / "out")
    code = ("import time; from quadsmc.scenario import load_scenario; "
            "from quadsmc.engine import simulate_fast; sc = load_scenario('paper'); "
            "simulate_fast(sc, tier='generated'); import quadsmc.engine.single as s; "
            "from quadsmc.engine.fill import kernels as engine_kernels; from quadsmc.sim import build; "
            "f = build(sc, engine_kernels(), None, None); "
            "print(min(s.fly_records(f, 'generated')[3] for _ in range(5)) / sc.n_steps * 1e6)")
    cal = subprocess.run([*py, "-c", code], env=env, cwd=work, capture_output=True, text=True)
    print(f"source: {a.src}\n")
    print("| command | wall [s] |\n|---|---|")
    for name, sec in rows:
        print(f"| {name} | {sec:.2f} |")
    print(f"| bytes the run wrote | {size / 1e6:.1f} MB |")
    if cal.returncode == 0:
        print(f"\ncalibration: a generated-tier flight of the default scenario, "
              f"{float(cal.stdout.strip()):.2f} us/step (loop alone)")
    shutil.rmtree(work, ignore_errors=True)
    shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
