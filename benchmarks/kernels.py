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
    fl = build(quadsmc.load_scenario("paper"))
    p = fl.p
    X = np.zeros(12)
    X[8], X[10] = 0.01, 0.02
    U = np.array([5.1, 0.1, 0.1, 0.1])
    D = np.zeros(6)
    e = fl.estimator.cfg
    P, Q, R, gates, C = e.P0.copy(), e.Q, e.R, e.gates, e.C
    y = np.full(6, 0.001)
    c = fl.controller.cfg
    z = np.zeros(4)
    r = fl.reference.cfg
    ref = K.reference(1.0, r.pos_kind, r.pos_prm, r.yaw_kind, r.yaw_prm)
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
        "reference": (K.reference, (1.0, r.pos_kind, r.pos_prm, r.yaw_kind, r.yaw_prm)),
        "disturbance": (K.disturbance, (1.0, fl.plant.cfg.table, p)),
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
