"""Fly one scenario with each estimator and print a Markdown table of the metrics.

    python examples/compare_estimators.py [SCENARIO] [--set key=value ...]
"""

from __future__ import annotations

import sys

import quadsmc

KEYS = ["position_rmse_m", "velocity_estimate_rmse_mps", "angle_estimate_rmse_rad",
        "rate_estimate_rmse_radps", "nees_mean", "nis_mean", "thrust_total_variation_N_per_s",
        "rotor_saturation_fraction", "failed", "failure_time_s"]


def main(argv: list[str]) -> None:
    scenario = argv[0] if argv and not argv[0].startswith("--") else "paper"
    overrides = [a for a, prev in zip(argv, ["", *argv], strict=False) if prev == "--set"]
    rows = []
    for kind in ("ekf", "true_state", "finite_difference"):
        sc = quadsmc.load_scenario(scenario, [*overrides, f"estimator.kind='{kind}'"])
        rows.append((kind, quadsmc.simulate(sc).metrics))
    print("| metric | " + " | ".join(k for k, _ in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for key in KEYS:
        cells = []
        for _, m in rows:
            v = m.get(key)
            cells.append("-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v)))
        print(f"| {key} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
