"""Cost of each compiled kernel, called 20000 times from a compiled loop (ns per call), the
heap blocks it takes per call (numba's NRT statistics), in its value-returning form and in the
form that writes into outputs and scratch made once (what the generic loop calls), and the
generic compiled loop's blocks per step on the default flight (the difference of a 2 s and a
1 s flight, so that what the loop takes once is left out).

    python benchmarks/kernels.py
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numba.core.runtime import _nrt_python, rtsys

import quadsmc
from quadsmc.engine.jit import compiled
from quadsmc.sim import build


def _blocks() -> int:
    return rtsys.get_allocation_stats().alloc


def generic_blocks_per_step() -> float:
    """Heap blocks per step of the generic compiled loop on the default flight."""
    from quadsmc.engine.fill import kernels as engine_kernels
    from quadsmc.engine.single import fly_records

    taken = []
    for seconds in (1.0, 2.0):
        sc = quadsmc.load_scenario("paper", [f"simulation.duration={seconds}", "metrics.settle_time=0"])
        flight = build(sc, engine_kernels())
        fly_records(flight, "generic")  # compiled (or loaded) outside the count
        before = _blocks()
        fly_records(flight, "generic")
        taken.append((_blocks() - before, flight.timing.n_steps))
    (a, na), (b, nb) = taken
    return (b - a) / (nb - na)


def main() -> None:
    _nrt_python.memsys_enable_stats()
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
    from quadsmc.estimation.ekf import update_work
    from quadsmc.model import jacobian_work

    kv, km, _ = jacobian_work(0)
    out12, out1212, out4, out6, out33, out45 = (np.empty(12), np.empty((12, 12)), np.empty(4),
                                                np.empty(6), np.empty((3, 3)), np.empty((4, 5)))
    x_out, P_out, nu = np.empty(12), np.empty((12, 12)), np.empty(6)
    zn = np.empty(z.size + 5)
    z = np.zeros(z.size + 5)
    calls = {
        "rk4_step": (K.rk4_step, (X, U, p, D, 0.001)),
        "  rk4_step_into": (K.rk4_step_into, (X, U, p, D, 0.001, False, out12, kv)),
        "rk4_step_jacobian": (K.rk4_step_jacobian, (X, U, p, D, 0.001)),
        "  rk4_step_jacobian_into": (K.rk4_step_jacobian_into,
                                     (X, U, p, D, 0.001, False, out1212, kv, km)),
        "covariance_predict": (K.covariance_predict, (P, P, Q)),
        "  covariance_predict_into": (K.covariance_predict_into,
                                      (P, P, Q, out1212, np.empty((2, 12, 12)))),
        "ekf_update": (K.ekf_update, (X, P, y, X[:6].copy(), C, R, gates)),
        "  ekf_update_into": (K.ekf_update_into, (X, P, y, X[:6].copy(), C, R, gates, x_out, P_out,
                                                  nu, update_work(12, 6))),
        "nees": (K.nees, (X, X, P)),
        "  nees_into": (K.nees_into, (X, X, P, np.empty((12, 12)), np.empty((2, 12)))),
        "controller_step": (K.controller_step, (z, X, ref, c.k, c.q, c.lam, c.kind, c.width, c.limits,
                                                c.wn, c.zeta, c.Ad, c.Bd, p, np.zeros(6))),
        "  controller_step_into": (K.controller_step_into,
                                   (z, X, ref, c.k, c.q, c.lam, c.kind, c.width, c.limits, c.wn,
                                    c.zeta, c.Ad, c.Bd, p, np.zeros(6), 1, zn, out4, out6, out33,
                                    np.empty(3))),
        "mix": (K.mix, (U, X, p)),
        "  mix_into": (K.mix_into, (U, X, p, out4)),
        "unmix": (K.unmix, (w, X, p)),
        "  unmix_into": (K.unmix_into, (w, X, p, out4)),
        "reference": (K.reference, (1.0, r.pos_kind, r.pos_prm, r.yaw_kind, r.yaw_prm)),
        "  reference_into": (K.reference_into, (1.0, r.pos_kind, r.pos_prm, r.yaw_kind, r.yaw_prm,
                                                out45)),
        "disturbance": (K.disturbance, (1.0, fl.plant.cfg.table, p)),
        "  disturbance_wrench_into": (K.disturbance_wrench_into, (1.0, fl.plant.cfg.table, out6)),
    }
    for name, (fn, args) in calls.items():
        @numba.njit
        def loop(n, args, fn=fn):
            for _ in range(n):
                fn(*args)
        loop(10, args)
        n = 20000
        before = _blocks()
        t = time.perf_counter()
        loop(n, args)
        ns = (time.perf_counter() - t) / n * 1e9
        print(f"{name:28s} {ns:8.0f} ns  {(_blocks() - before) / n:5.1f} heap blocks")
    print(f"generic compiled loop, default flight: {generic_blocks_per_step():.1f} heap blocks per step")


if __name__ == "__main__":
    main()
