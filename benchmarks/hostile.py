"""Hostile input through the command line, replayed: each case's exit code, stderr's lines and
whether anything was written.

    python benchmarks/hostile.py

Each case runs `python -m quadsmc ...` in a fresh empty folder (with a 0.2 s flight where a
case would otherwise fly, so the accepted ones finish fast) and prints one line: the case,
the exit code, the number of stderr lines, whether a traceback appeared, what the folder
holds afterwards besides the inputs the case put there, and the first stderr line. A case
passes when it exits 2 with one line and no traceback and leaves nothing (or, for a case
that is accepted, exits 0). Not part of the test suite (tests/test_fuzz.py and
tests/test_scenario_cli.py check the same cases).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

SHORT = ["--set", "simulation.duration=0.2", "--set", "metrics.settle_time=0.1"]
DEEP = "[" * 3000 + "1" + "]" * 3000

# (label, arguments, files to create first {name: text}, exit codes allowed)
CASES: list[tuple[str, list[str], dict[str, str], tuple[int, ...]]] = [
    ("nested 3000 deep in a file", ["run", "s.toml"], {"s.toml": f"name = 'x'\na = {DEEP}\n"}, (2,)),
    ("nested 3000 deep in --set", ["run", "--set", f"simulation.duration={DEEP}"], {}, (2,)),
    ("--set into a value", ["run", "--set", "disturbances.0.force.0.a=1"], {}, (2,)),
    ("a 5000-character scenario name", ["run", "p" * 5000], {}, (2,)),
    ("--vary outside the mass range", ["montecarlo", "paper", "--runs", "3", *SHORT, "--vary",
                                       "vehicle.m=uniform(0.5,200)"], {}, (2,)),
    ("a 0.4-step flight", ["run", "--set", "simulation.duration=0.0004", "--set",
                           "metrics.settle_time=0"], {}, (2,)),
    ("settling inside the last step", ["run", "--set", "simulation.duration=1", "--set",
                                       "metrics.settle_time=0.9999"], {}, (2,)),
    ("Dryden length 0", ["run", "--set", "wind.dryden={enabled=true, length=[0,200,50]}"], {}, (2,)),
    ("Dryden sigma negative", ["run", "--set", "wind.dryden={enabled=true, sigma=[-1,1,1]}"], {}, (2,)),
    ("p0_std 1e200", ["run", "--set", "estimator.p0_std=[1e200,1,1,1,1,1,1,1,1,1,1,1]"], {}, (2,)),
    ("measurement std 1e-200", ["run", "--set", "estimator.measurement_std.position=[1e-200,1,1]"],
     {}, (2,)),
    ("accel noise density 1e200", ["run", "--set",
                                   "plant_noise.accel_noise_density=[1e200,0,0,0,0,0]"], {}, (2,)),
    ("disturbance density 1e200", ["run", "--set",
                                   "estimator.disturbance_density=[1e200,1,1,1,1,1]"], {}, (2,)),
    ("20,000 disturbances (a 1.6 MB file)", ["run", "s.toml"], {"s.toml": "name = 'x'\n" + (
        "[[disturbances]]\nkind = 'gust'\nstart = 1.0\nduration = 0.5\n"
        "force = [0.1, 0.0, 0.0]\n") * 20000}, (2,)),
    ("101 disturbances (the count's limit)", ["run", "s.toml"], {"s.toml": "name = 'x'\n" + (
        "[[disturbances]]\nkind = 'gust'\nstart = 1.0\nduration = 0.5\n"
        "force = [0.1, 0.0, 0.0]\n") * 101}, (2,)),
    ("a 10-hour flight", ["run", "--set", "simulation.duration=36000"], {}, (2,)),
    ("a million flights", ["montecarlo", "paper", "--runs", "1000000"], {}, (2,)),
    ("a number in quotes", ["run", "--set", "simulation.duration='1.5'"], {}, (2,)),
    ("true for a number", ["run", "--set", "simulation.duration=true"], {}, (2,)),
    ("--out .", ["run", *SHORT, "--out", "."], {"keep.txt": "mine"}, (2,)),
    ("--out a folder quadsmc did not write", ["run", *SHORT, "--out", "mine"],
     {"mine/notes.txt": "mine"}, (2,)),
    ("--out a file", ["run", *SHORT, "--out", "f.txt"], {"f.txt": "mine"}, (2,)),
    ("a well-formed short flight (accepted)", ["run", *SHORT, "--out", "ok", "--no-figures"], {},
     (0,)),
]


def main() -> None:
    root = Path(tempfile.mkdtemp(prefix="quadsmc-hostile-"))
    env = {**os.environ, "QUADSMC_CACHE_DIR": str(root / ".cache")}
    bad = 0
    for k, (label, args, files, codes) in enumerate(CASES):
        cwd = root / f"case{k}"
        cwd.mkdir()
        for name, text in files.items():
            (cwd / name).parent.mkdir(parents=True, exist_ok=True)
            (cwd / name).write_text(text)
        before = {p for p in cwd.rglob("*")}
        r = subprocess.run([sys.executable, "-m", "quadsmc", *args], cwd=cwd, capture_output=True,
                           text=True, env=env, timeout=600)
        lines = r.stderr.strip().splitlines()
        written = sorted(str(p.relative_to(cwd)) for p in set(cwd.rglob("*")) - before)
        traceback = "Traceback" in r.stderr
        ok = r.returncode in codes and not traceback and (
            r.returncode == 0 or (len(lines) == 1 and not written))
        bad += not ok
        first = lines[0][:110] if lines else ""
        print(f"{'ok ' if ok else 'BAD'} {label}: exit {r.returncode}, {len(lines)} line(s), "
              f"traceback {traceback}, written {written[:3] if r.returncode else '(results)'}: {first}")
    print(f"{len(CASES) - bad} of {len(CASES)} cases as they should be")


if __name__ == "__main__":
    main()
