"""Cost of each compiled kernel, called 20000 times from a compiled loop (ns per call).

    python benchmarks/kernels.py
"""

from __future__ import annotations

import time

import numba
import numpy as np

import quadsmc
from quadsmc.engine.jit import compiled
from quadsmc.sim import build


def main() -> None:
    K = compiled()
    cp = build(quadsmc.load_scenario("paper"))
    p = cp.p
    X = np.zeros(12)
    X[8], X[10] = 0.01, 0.02
    U = np.array([5.1, 0.1, 0.1, 0.1])
    D = np.zeros(6)
    flt = cp.estimator.filter
    P, Q, R, gates, C = flt.P0.copy(), flt.Q, flt.R, flt.gates, cp.estimator.C
    y = np.full(6, 0.001)
    c = cp.controller
    z = np.zeros(4)
    ref = K.reference(1.0, cp.pos_kind, cp.pos_prm, cp.yaw_kind, cp.yaw_prm)
    w = np.full(4, 200.0)
    calls = {
        "rk4_step": (K.rk4_step, (X, U, p, D, 0.001)),
        "rk4_step_jacobian": (K.rk4_step_jacobian, (X, U, p, D, 0.001)),
        "covariance_predict": (K.covariance_predict, (P, P, Q)),
        "ekf_update": (K.ekf_update, (X, P, y, X[:6].copy(), C, R, gates)),
        "nees": (K.nees, (X, X, P)),
        "controller_step": (K.controller_step, (z, X, ref, c.k, c.q, c.lam, c.kind, c.width, c.limits,
                                                c.wn, c.zeta, c.Ad, c.Bd, p, np.zeros(6))),
        "mix": (K.mix, (U, X, p)),
        "unmix": (K.unmix, (w, X, p)),
        "reference": (K.reference, (1.0, cp.pos_kind, cp.pos_prm, cp.yaw_kind, cp.yaw_prm)),
        "disturbance": (K.disturbance, (1.0, cp.dist_table, p)),
    }
    for name, (fn, args) in calls.items():
        @numba.njit
        def loop(n, args, fn=fn):
            for _ in range(n):
                fn(*args)
        loop(10, args)
        n = 20000
        t = time.perf_counter()
        loop(n, args)
        print(f"{name:20s} {(time.perf_counter() - t) / n * 1e9:8.0f} ns")


if __name__ == "__main__":
    main()
