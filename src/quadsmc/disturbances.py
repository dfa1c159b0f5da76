"""Additive external disturbances: forces [N] and generalised torques [N m].

Each disturbance is a typed spec; a list of them is encoded into a table (one row each) that
the pure function `disturbance(t, table, p)` evaluates. The result D is the generalised
acceleration that model.f adds to eq. 14: force / m on (xdd, ydd, zdd) and torque divided by
the principal inertia (Izz, Iyy, Ixx) on (psidd, thetadd, phidd), the near-hover value of
J(eta)^-1 for the Castillo model.

Kinds: constant; step (on from `start`, off at `start + duration`); sinusoid
(amplitude * sin(2 pi f t + phase)); gust (1-cosine pulse of length `duration` from `start`).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from quadsmc.ops import select
from quadsmc.params import P_IXX, P_IYY, P_IZZ, P_M

D_CONSTANT, D_STEP, D_SINUSOID, D_GUST = range(4)
COL_KIND, COL_START, COL_DURATION, COL_FREQ, COL_PHASE = range(5)
COL_FORCE, COL_TORQUE = 5, 8
N_COLS = 11

Vec3 = tuple[float, float, float]


def disturbance(t: float, table: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Sum of the table's disturbances at time t, as generalised accelerations (6,)."""
    return wrench_to_accel(disturbance_wrench(t, table), p)


def wrench_to_accel(wrench: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(force [N], generalised torque [N m]) -> the generalised acceleration D of model.f
    (`wrench_to_accel_into`)."""
    D = np.empty(6)
    wrench_to_accel_into(wrench, p, D)
    return D


def wrench_to_accel_into(wrench: np.ndarray, p: np.ndarray, D: np.ndarray) -> None:
    """`wrench_to_accel` written into D (6)."""
    for i in range(3):
        D[i] = wrench[i] / p[P_M]
    D[3] = wrench[3] / p[P_IZZ]
    D[4] = wrench[4] / p[P_IYY]
    D[5] = wrench[5] / p[P_IXX]


def disturbance_wrench(t: float, table: np.ndarray) -> np.ndarray:
    """Sum of the table's disturbances at time t: (force x, y, z [N], torque psi, theta, phi [N m])
    (`disturbance_wrench_into`)."""
    wrench = np.empty(6)
    disturbance_wrench_into(t, table, wrench)
    return wrench


def disturbance_wrench_into(t: float, table: np.ndarray, wrench: np.ndarray) -> None:
    """`disturbance_wrench` written into wrench (6)."""
    for j in range(6):
        wrench[j] = 0.0
    for r in range(table.shape[0]):
        kind = int(table[r, COL_KIND])
        t0, T = table[r, COL_START], table[r, COL_DURATION]
        if kind == D_CONSTANT:
            s = 1.0
        elif kind == D_STEP:
            s = select((t >= t0) & (t < t0 + T), 1.0, 0.0)
        elif kind == D_SINUSOID:
            s = math.sin(2.0 * math.pi * table[r, COL_FREQ] * t + table[r, COL_PHASE])
        else:
            s = select((t0 <= t) & (t <= t0 + T),
                       0.5 * (1.0 - math.cos(2.0 * math.pi * (t - t0) / T)), 0.0)
        for j in range(6):
            wrench[j] = wrench[j] + s * table[r, COL_FORCE + j]


class _Dist(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    force: Vec3 = Field((0.0, 0.0, 0.0), description="force (x, y, z) [N]")
    torque: Vec3 = Field((0.0, 0.0, 0.0),
                         description="generalised torque (psi, theta, phi) [N m]")

    def _row(self, kind: int, start: float = 0.0, duration: float = math.inf, freq: float = 0.0,
             phase: float = 0.0) -> np.ndarray:
        return np.array([kind, start, duration, freq, phase, *self.force, *self.torque], dtype=float)


class Constant(_Dist):
    kind: Literal["constant"] = "constant"

    def encode(self) -> np.ndarray:
        return self._row(D_CONSTANT)


class StepDist(_Dist):
    kind: Literal["step"] = "step"
    start: float = Field(5.0, ge=0.0, description="onset time [s]")
    duration: float = Field(math.inf, gt=0.0, allow_inf_nan=True,
                            description="how long it lasts [s] (inf: for good)")

    def encode(self) -> np.ndarray:
        return self._row(D_STEP, self.start, self.duration)


class Sinusoid(_Dist):
    kind: Literal["sinusoid"] = "sinusoid"
    frequency: float = Field(0.5, ge=0.0, le=1e3, description="frequency [Hz]")
    phase: float = Field(0.0, description="phase [rad]")

    def encode(self) -> np.ndarray:
        return self._row(D_SINUSOID, freq=self.frequency, phase=self.phase)


class Gust(_Dist):
    kind: Literal["gust"] = "gust"
    start: float = Field(8.0, ge=0.0, description="gust onset [s]")
    duration: float = Field(2.0, gt=0.0, le=1e4, description="gust length [s]")

    def encode(self) -> np.ndarray:
        return self._row(D_GUST, self.start, self.duration)


Disturbance = Annotated[Constant | StepDist | Sinusoid | Gust, Field(discriminator="kind")]


def encode_table(specs: list) -> np.ndarray:
    """Stack the specs' rows into the (n, N_COLS) table `disturbance` reads."""
    if not specs:
        return np.zeros((0, N_COLS))
    return np.vstack([s.encode() for s in specs])
