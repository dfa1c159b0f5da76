"""A user controller in about 40 lines: a PD position loop over a PD attitude loop.

Select it in a scenario by import path (the file's folder on PYTHONPATH, or a file path):

    quadsmc run paper --set "controller={kind='examples/pd_controller.py:PD'}"
    quadsmc montecarlo paper --runs 1000 --set "controller={kind='examples/pd_controller.py:PD'}"

Law (a textbook cascaded PD on eq. 14, inverted as eq. 32, 33 are):
    a_i = rdd_i - kd_i (xd_i - rd_i) - kp_i (x_i - r_i)            for x, y, z
    theta_d = atan(-(a_x / (a_z + g)) cos phi),  phi_d = atan(a_y / (a_z + g)),
    u = m (a_z + g) / (cos theta cos phi)
    tau_j = -kd_j (etad_j - etad_j,d) - kp_j (eta_j - eta_j,d)      for psi, theta, phi
(the desired pitch and roll rates are taken as zero: no command filter).

The functions are plain Python on flat arrays; the engine compiles them with numba (with
the module's other functions), so the same code runs on `quadsmc.simulate` and at engine
speed in `simulate_fast`, `simulate_batch`, `montecarlo` and `compare`.
"""

import math
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, Field


class PDSettings(BaseModel):
    """The [controller] section beside kind = "...:PD"."""

    kp: tuple[float, float, float, float, float, float] = Field(
        (4.0, 4.0, 4.0, 100.0, 100.0, 100.0),
        description="proportional gains x, y, z, psi, theta, phi [1/s^2]")
    kd: tuple[float, float, float, float, float, float] = Field(
        (4.0, 4.0, 4.0, 20.0, 20.0, 20.0), description="derivative gains [1/s]")
    max_tilt: float = Field(0.6, gt=0.0, lt=1.5, description="bound on theta_d, phi_d [rad]")


class PDConfig(NamedTuple):
    kp: np.ndarray
    kd: np.ndarray
    m: float
    g: float
    max_tilt: float


def clip(v, bound):
    return max(-bound, min(bound, v))


def init(cfg, X_hat):
    return np.zeros(1)  # a PD has no state


def step(cfg, z, t, X_hat, ref, d_hat):
    a = np.empty(3)
    for i in range(3):
        a[i] = ref[i, 2] - cfg.kd[i] * (X_hat[2 * i + 1] - ref[i, 1]) - cfg.kp[i] * (X_hat[2 * i] - ref[i, 0])
    azg = max(a[2] + cfg.g, 1.0)
    theta, phi = X_hat[8], X_hat[10]
    att = np.zeros((3, 3))
    att[0, 0], att[0, 1], att[0, 2] = ref[3, 0], ref[3, 1], ref[3, 2]
    att[1, 0] = clip(math.atan(-(a[0] / azg) * math.cos(phi)), cfg.max_tilt)
    att[2, 0] = clip(math.atan(a[1] / azg), cfg.max_tilt)
    U = np.empty(4)
    U[0] = cfg.m * azg / max(math.cos(theta) * math.cos(phi), 0.5)
    S = np.empty(6)
    for j in range(3):
        e, ed = X_hat[6 + 2 * j] - att[j, 0], X_hat[7 + 2 * j] - att[j, 1]
        U[1 + j] = att[j, 2] - cfg.kd[3 + j] * ed - cfg.kp[3 + j] * e
        S[3 + j] = e
    for i in range(3):
        S[i] = X_hat[2 * i] - ref[i, 0]  # reported: the tracking errors
    return U, S, att, z, False


class PD:
    """The component: its settings, how to make its record, its functions."""

    Config = PDSettings
    init = staticmethod(init)
    step = staticmethod(step)

    @staticmethod
    def record(spec, ctx):
        return PDConfig(np.array(spec.kp), np.array(spec.kd), float(ctx.p[0]), float(ctx.p[2]),
                        float(spec.max_tilt))
