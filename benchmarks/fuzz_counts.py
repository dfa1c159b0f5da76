"""The 2000-case fuzz run of tests/test_fuzz.py, counted instead of asserted.

    python benchmarks/fuzz_counts.py

The same generator and seeds as the test (seeds 0-1999, one of eight mutations of a packaged
scenario's resolved data each: tests/test_fuzz.py `_mutate`): how many `validate_scenario`
refused with one ScenarioError line, how many it accepted, and how many raised anything else
(a crash); then every accepted one flown for 20 steps on the Python path (the test flies a
third): finite metrics, a failure with its reason, or a crash. Not part of the test suite.
"""

from __future__ import annotations

import collections
import copy
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_fuzz  # noqa: E402 - the generator lives beside the test that asserts on it

from quadsmc.scenario import (  # noqa: E402
    ScenarioError,
    load_scenario,
    packaged_scenarios,
    validate_scenario,
)


def main() -> None:
    names = sorted(packaged_scenarios())
    bases = {n: load_scenario(n).to_dict() for n in names}
    outcome: collections.Counter = collections.Counter()
    flown: collections.Counter = collections.Counter()
    crashes = []
    accepted = []
    for i in range(2000):
        data = test_fuzz._mutate(np.random.default_rng(i), copy.deepcopy(bases[names[i % len(names)]]))
        try:
            sc = validate_scenario(data)
        except ScenarioError as exc:
            one_line = bool(str(exc)) and "\n" not in str(exc)
            outcome["rejected in one line" if one_line else "rejected, not in one line"] += 1
            continue
        except Exception as exc:  # noqa: BLE001 - what is counted
            outcome["crashed"] += 1
            crashes.append((i, repr(exc)[:200]))
            continue
        outcome["accepted"] += 1
        accepted.append((i, sc))
    for i, sc in accepted:
        try:
            flown[test_fuzz._fly_briefly(sc)] += 1
        except Exception as exc:  # noqa: BLE001
            flown["crashed"] += 1
            crashes.append((i, repr(exc)[:200]))
    print(f"2000 mutations of {len(names)} packaged scenarios: {dict(outcome)}")
    print(f"the {len(accepted)} accepted, flown 20 steps: {dict(flown)}")
    print(f"crashes: {len(crashes)} {crashes[:10]}")


if __name__ == "__main__":
    main()
