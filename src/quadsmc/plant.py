"""The true plant the loop integrates: the paper's model (eq. 14) or the rigid body.

Plant state s (16): X in the eq. 12 order, then the four rotor speeds. On the paper plant the
rotors follow their commands at once; on the rigid body they lag (rigid_body.py). The plant
uses its own parameters pp (model error: they may differ from the controller's and the EKF's).
Wind acts through drag on the rigid body, and as the force k_t v_wind on the paper plant.
"""

from __future__ import annotations

import numpy as np

from quadsmc.disturbances import disturbance_wrench, wrench_to_accel
from quadsmc.mixer import unmix
from quadsmc.model import rk4_step
from quadsmc.params import P_KT, P_M
from quadsmc.rigid_body import rigid_body_rk4_step

PLANT_PAPER, PLANT_RIGID = 0, 1
PLANT_CODES = {"paper": PLANT_PAPER, "rigid_body": PLANT_RIGID}


def plant_step(kind: int, s: np.ndarray, w_cmd: np.ndarray, pp: np.ndarray, t: float,
               table: np.ndarray, wind: np.ndarray, dt: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One plant step of dt with the rotor commands held.

    Returns (s at the start of the step as flown, new s, the inputs U the rotors give at the
    start, the external generalised acceleration D at the start, wind force included).
    """
    s0 = s.copy()
    if kind == PLANT_PAPER:
        s0[12:16] = w_cmd
    X = s0[0:12]
    wrench = disturbance_wrench(t, table)
    D = wrench_to_accel(wrench, pp)
    kt_m = pp[P_KT] / pp[P_M]
    for i in range(3):
        D[i] += kt_m * wind[i]
    U = unmix(s0[12:16], X, pp)
    if kind == PLANT_PAPER:
        s1 = np.empty(16)
        s1[0:12] = rk4_step(X, U, pp, D, dt)
        s1[12:16] = w_cmd
    else:
        s1 = rigid_body_rk4_step(s0, w_cmd, pp, wrench[0:3], wrench[3:6], wind, dt)
    return s0, s1, U, D
