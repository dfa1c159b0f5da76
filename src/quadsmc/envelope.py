"""The flight envelope: when a flight must be stopped and marked failed."""

from __future__ import annotations

import math

import numpy as np

from quadsmc.ops import select

FAIL_NONE, FAIL_NONFINITE, FAIL_TILT, FAIL_ERROR = 0, 1, 2, 3


def envelope_violation(X: np.ndarray, ref_row: np.ndarray, env_tilt: float, env_err: float) -> int:
    """FAIL_NONFINITE if the state is not finite, FAIL_TILT if |theta| or |phi| > env_tilt,
    FAIL_ERROR if the position is farther than env_err from its reference, else FAIL_NONE."""
    finite = True
    for i in range(X.size):
        finite = finite & math.isfinite(X[i])
    tilted = (abs(X[8]) > env_tilt) | (abs(X[10]) > env_tilt)
    err = math.sqrt((X[0] - ref_row[0]) ** 2 + (X[2] - ref_row[2]) ** 2 + (X[4] - ref_row[4]) ** 2)
    # one expression, no early returns: the same code, and traceable (engine/trace.py)
    return select(finite, select(tilted, FAIL_TILT, select(err > env_err, FAIL_ERROR, FAIL_NONE)),
                  FAIL_NONFINITE)


def failure_message(code: int, env_tilt: float, env_err: float) -> str:
    """The reason written to metrics.json for a failure code."""
    return {
        FAIL_NONFINITE: "state is not finite",
        FAIL_TILT: f"tilt beyond envelope_tilt = {env_tilt} rad",
        FAIL_ERROR: f"position error beyond envelope_error = {env_err} m",
    }[code]
