"""Killed and interrupted Monte Carlo runs, measured: what is lost and how fast Ctrl-C answers.

    python benchmarks/interrupt.py                 # 200 flights of 10 s, two --vary fields
    python benchmarks/interrupt.py --runs 400      # another size

1. The run uninterrupted: its runs.csv is the reference.
2. The same command killed with SIGKILL once about half its flights are journaled, then run
   again: the flights journaled before the kill, the flights the rerun flew, and whether its
   runs.csv is bitwise the reference's (`cmp`).
3. The same command (into a new folder) sent SIGINT part-way: the seconds from the signal to
   the process's exit, its exit code and its last line; then resumed, and compared again.

Each run is `python -m quadsmc montecarlo ...` in a folder under a temporary directory, with
its own kernel cache (compiled by step 1). Not part of the test suite (tests/test_resume.py
checks the same on a smaller batch).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def command(runs: int, out: Path) -> list[str]:
    return [sys.executable, "-m", "quadsmc", "montecarlo", "paper", "--runs", str(runs),
            "--set", "simulation.duration=10", "--vary", "vehicle.m=uniform(0.45,0.6)",
            "--vary", "controller.k.0=choice(0.2,1)", "--out", str(out)]


def journaled(out: Path) -> int:
    path = out / ".journal" / "flights.jsonl"
    return path.read_text().count("\n") if path.exists() else 0


def start_and_wait(cmd: list[str], out: Path, lines: int, env: dict) -> subprocess.Popen:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    while journaled(out) < lines:
        if proc.poll() is not None:
            sys.exit(f"the run ended before {lines} flights were journaled: {proc.stderr.read()}")
        time.sleep(0.01)
    return proc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="quadsmc-interrupt-"))
    env = {**os.environ, "QUADSMC_CACHE_DIR": str(root / "cache")}
    t = time.perf_counter()
    subprocess.run(command(args.runs, root / "full"), check=True, capture_output=True, env=env)
    print(f"1. uninterrupted: {args.runs} flights in {time.perf_counter() - t:.1f} s "
          "(kernels compiled on the way)")
    reference = (root / "full" / "runs.csv").read_bytes()

    killed = root / "killed"
    proc = start_and_wait(command(args.runs, killed), killed, args.runs // 2, env)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = journaled(killed)
    again = subprocess.run(command(args.runs, killed), capture_output=True, text=True, env=env)
    resumed = [ln for ln in again.stderr.splitlines() if ln.startswith("resuming")]
    taken = int(resumed[0].split()[1]) if resumed else 0  # "resuming: K of N flights ..."
    same = (killed / "runs.csv").read_bytes() == reference
    print(f"2. SIGKILL with {before} of {args.runs} flights journaled; rerun exit {again.returncode}, "
          f"took {taken} from the journal and flew {args.runs - taken}; flights lost "
          f"{before - taken}; runs.csv bitwise equal: {same}")

    stopped = root / "interrupted"
    proc = start_and_wait(command(args.runs, stopped), stopped, args.runs // 3, env)
    t = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate()
    answer = time.perf_counter() - t
    kept = journaled(stopped)
    again = subprocess.run(command(args.runs, stopped), capture_output=True, text=True, env=env)
    same = (stopped / "runs.csv").read_bytes() == reference
    print(f"3. SIGINT: exit {proc.returncode} {answer:.2f} s after the signal, {kept} flights kept, "
          f"said {err.strip().splitlines()[-1]!r}; resumed exit {again.returncode}; "
          f"runs.csv bitwise equal: {same}")
    print(f"(folders in {root})")


if __name__ == "__main__":
    main()
