"""Grid-search two controller gains on the batch engine, every point flown over many seeds.

    python examples/tune_gains.py                                   # robust_rigid, attitude lambda x q
    python examples/tune_gains.py paper --runs 20 --duration 10 \\
        --a controller.lambda.3,controller.lambda.4,controller.lambda.5=8,12,20 \\
        --b controller.q.3,controller.q.4,controller.q.5=8,12,20

--a and --b each name one or more scenario fields (set together) and the values to try. Each
grid point is `runs` seeded flights (the same seeds at every point, so points differ only by
their gains); points are ranked by the 95th percentile of the position RMSE among those where
every flight completed and rotors saturated less than 1% of the time. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

import quadsmc
from quadsmc.engine import flight_seeds, simulate_batch


def axis(text: str) -> tuple[list[str], list[float]]:
    fields, values = text.split("=", 1)
    return fields.split(","), [float(v) for v in values.split(",")]


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="robust_rigid")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--a", default="controller.lambda.3,controller.lambda.4,controller.lambda.5=8,12,16,20")
    ap.add_argument("--b", default="controller.q.3,controller.q.4,controller.q.5=8,12,16,20")
    args = ap.parse_args(argv)
    (fa, va), (fb, vb) = axis(args.a), axis(args.b)
    base = quadsmc.load_scenario(args.scenario, [f"simulation.duration={args.duration}",
                                                 f"metrics.settle_time={min(2.0, args.duration / 3)}"])
    seeds = flight_seeds(args.seed, args.runs)
    grid = list(itertools.product(va, vb))
    # one batch for the whole grid: the engine's threads stay busy across points
    overrides = [[*(f"{f}={a}" for f in fa), *(f"{f}={b}" for f in fb), f"simulation.seed={s}"]
                 for a, b in grid for s in seeds]
    t = time.perf_counter()
    batch = simulate_batch(base, overrides)
    elapsed = time.perf_counter() - t
    rows = []
    for i, (a, b) in enumerate(grid):
        flights = batch.rows[i * args.runs:(i + 1) * args.runs]
        ok = [r for r in flights if not r["failed"]]
        rmse = np.array([r["position_rmse_m"] for r in ok]) * 100
        sat = max(r["rotor_saturation_fraction"] for r in flights)
        rows.append({"a": a, "b": b, "success": len(ok) / len(flights),
                     "p50": float(np.median(rmse)) if ok else np.nan,
                     "p95": float(np.percentile(rmse, 95)) if ok else np.nan, "max_sat": sat})
    eligible = [r for r in rows if r["success"] == 1.0 and r["max_sat"] < 0.01]
    best = min(eligible, key=lambda r: r["p95"]) if eligible else None
    print(f"{len(overrides)} flights of {args.scenario} ({args.duration:g} s) in {elapsed:.1f} s\n")
    def head(fields: list[str]) -> str:
        return fields[0] + (f" (+{len(fields) - 1} more)" if len(fields) > 1 else "")

    print(f"| {head(fa)} | {head(fb)} | success | RMSE p50 / p95 [cm] | max rotor saturation |")
    print("|---|---|---|---|---|")
    for r in rows:
        mark = " **best**" if r is best else ""
        print(f"| {r['a']:g} | {r['b']:g} | {100 * r['success']:.0f}% | {r['p50']:.2f} / {r['p95']:.2f}"
              f" | {100 * r['max_sat']:.1f}%{mark} |")
    if best is None:
        print("\nno point had every flight complete with < 1% rotor saturation")
    return rows


if __name__ == "__main__":
    main()
