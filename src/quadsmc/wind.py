"""Wind: a mean wind, 1-cosine gusts and Dryden turbulence (MIL-F-8785C shaping filters).

The wind does not depend on the vehicle, so its whole time series (world frame, m/s, one row
per plant step) is made before the flight from the scenario's seed; both loops read it.

Dryden (MIL-F-8785C), airspeed V, scale lengths L_u, L_v, L_w, intensities sigma_u, v, w:
    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2
    H_w(s) = the same as H_v with L_w, sigma_w,
driven by white noise of two-sided spectral density pi: the output's one-sided spectrum over
w in rad/s is then |H(jw)|^2, the MIL-F-8785C spectrum, and its variance is sigma^2.
Each filter is a linear state-space system, discretised exactly over the plant step (the matrix
exponential and Van Loan's integral for the noise covariance) and started from its stationary
distribution: the discrete output has exactly the variance and spectrum of the model, at any
step size. u, v, w act along the world x, y, z axes.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.linalg import cholesky, expm, solve_discrete_lyapunov

from quadsmc.noise import Draws

Vec3 = tuple[float, float, float]
Speed = Annotated[float, Field(ge=-100.0, le=100.0)]
Speed3 = tuple[Speed, Speed, Speed]  # m/s: a gale is 25
Sigma = Annotated[float, Field(gt=0.0, le=50.0)]
Length = Annotated[float, Field(gt=0.0, le=1e5)]


class WindGust(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    start: float = Field(5.0, ge=0.0, description="gust onset [s]")
    duration: float = Field(2.0, gt=0.0, le=1e4, description="gust length [s]")
    amplitude: Speed3 = Field((2.0, 0.0, 0.0), description="peak gust velocity (x, y, z) [m/s]")


class Dryden(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    enabled: bool = Field(False, description="add Dryden turbulence")
    sigma: tuple[Sigma, Sigma, Sigma] = Field(
        (1.0, 1.0, 0.7), description="intensities sigma_u, sigma_v, sigma_w, each in (0, 50] [m/s]")
    length: tuple[Length, Length, Length] = Field(
        (200.0, 200.0, 50.0), description="scale lengths L_u, L_v, L_w, each in (0, 1e5] [m]")
    airspeed: float = Field(0.0, ge=0.0, le=300.0,
                            description="airspeed V in the filters [m/s] (0: |mean wind|, at least 1)")


class Wind(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    mean: Speed3 = Field((0.0, 0.0, 0.0),
                         description="mean wind velocity (x, y, z), each in [-100, 100] [m/s]")
    gusts: list[WindGust] = Field(default_factory=list, max_length=100,
                                  description="1-cosine gusts, summed (at most 100)")
    dryden: Dryden = Field(default_factory=Dryden, description="Dryden turbulence")

    @property
    def active(self) -> bool:
        return any(self.mean) or bool(self.gusts) or self.dryden.enabled


def dryden_state_space(sigma: float, L: float, V: float, kind: str
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) with ydot... x' = A x + B n, y = C x, n of spectral density pi (see module)."""
    T = L / V
    if kind == "u":
        k = sigma * math.sqrt(2.0 * L / (math.pi * V))
        return np.array([[-1.0 / T]]), np.array([[k / T]]), np.array([[1.0]])
    k = sigma * math.sqrt(L / (math.pi * V))
    A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = np.array([[k / T**2, k * math.sqrt(3.0) / T]])
    return A, B, C


def discretize(A: np.ndarray, B: np.ndarray, intensity: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation: Ad = e^{A h}, Qd = int_0^h e^{A t} B q B^T e^{A^T t} dt (Van Loan)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = intensity * (B @ B.T)
    M[n:, n:] = A.T
    E = expm(M * h)
    Ad = E[n:, n:].T
    Qd = Ad @ E[:n, n:]
    return Ad, 0.5 * (Qd + Qd.T)


def filter_series(Ad: np.ndarray, C: np.ndarray, x0: np.ndarray, z: np.ndarray) -> np.ndarray:
    """y_k = C x_k with x_{k+1} = Ad x_k + z_k, from x_0 = x0 (z is n x states)."""
    n, m = z.shape
    y = np.empty(n)
    x = x0.copy()
    xn = np.empty(m)
    for k in range(n):
        s = 0.0
        for i in range(m):
            s += C[0, i] * x[i]
        y[k] = s
        for i in range(m):
            acc = z[k, i]
            for j in range(m):
                acc += Ad[i, j] * x[j]
            xn[i] = acc
        for i in range(m):
            x[i] = xn[i]
    return y


def dryden_series(spec: Dryden, V: float, h: float, n: int, draws: Draws,
                  run=filter_series) -> np.ndarray:
    """n samples (n x 3) of Dryden turbulence (u, v, w) at step h, stationary from the start.

    Axis a's filter (one or two states) is driven by columns 2a, 2a + 1 of stream "wind" (row:
    the step), times the Cholesky factor of its step's covariance, and started from
    `dryden_start`. `run` is `filter_series` or its compiled twin (the engine passes it): same
    arithmetic. The batch kernel steps the same filters with the same arithmetic
    (engine/generate.py), so its wind is bitwise this.
    """
    out = np.zeros((n, 3))
    z_all = draws.normals("wind", n, 6)
    x0 = dryden_start(spec, V, h, draws)
    for axis, kind in enumerate("uvw"):
        Ad, C, _, Lq = _dryden_axis(float(spec.sigma[axis]), float(spec.length[axis]), float(V),
                                    kind, float(h))
        za, zb = z_all[:, 2 * axis], z_all[:, 2 * axis + 1]
        # element by element, not z @ Lq.T: a matrix product may fuse its multiply-adds, and
        # the kernel's wind is these numbers to the bit (Lq is lower triangular)
        z = (za * Lq[0, 0])[:, None] if Ad.shape[0] == 1 else \
            np.stack([za * Lq[0, 0], za * Lq[1, 0] + zb * Lq[1, 1]], axis=1)
        first = _AXIS_STATES[axis]
        out[:, axis] = run(Ad, C, x0[first:first + Ad.shape[0]], z)
    return out


# where each axis's filter states start among the five (u: 1, v: 2, w: 2)
_AXIS_STATES = (0, 1, 3)
DRYDEN_STATES = 5
DRYDEN_FACTORS = 21  # dryden_factors' length


def dryden_start(spec: Dryden, V: float, h: float, draws: Draws) -> np.ndarray:
    """The five filter states at t = 0 (u, then v's two, then w's two), drawn from their
    stationary distribution: the Cholesky factor of its covariance times columns 2a, 2a + 1 of
    stream "wind_initial" (row 0)."""
    x0_all = draws.normals("wind_initial", 1, 6)[0]
    x0 = np.empty(DRYDEN_STATES)
    for axis, kind in enumerate("uvw"):
        _, _, Lp, _ = _dryden_axis(float(spec.sigma[axis]), float(spec.length[axis]), float(V),
                                   kind, float(h))
        m = Lp.shape[0]
        x0[_AXIS_STATES[axis]:_AXIS_STATES[axis] + m] = Lp @ x0_all[2 * axis:2 * axis + m]
    return x0


def dryden_factors(spec: Dryden, V: float, h: float) -> np.ndarray:
    """What a kernel needs to step the three filters (21 values): per axis Ad (row-major), C,
    and Lq's lower triangle (u: 1 + 1 + 1; v, w: 4 + 2 + 3 each), as dryden_series uses them."""
    parts = []
    for axis, kind in enumerate("uvw"):
        Ad, C, _, Lq = _dryden_axis(float(spec.sigma[axis]), float(spec.length[axis]), float(V),
                                    kind, float(h))
        parts += [Ad.reshape(-1), C.reshape(-1), Lq[np.tril_indices(Ad.shape[0])]]
    return np.concatenate(parts)


def airspeed(spec: Wind) -> float:
    """The airspeed V of the Dryden filters: dryden.airspeed, else |mean wind|, at least 1."""
    return spec.dryden.airspeed or max(float(np.linalg.norm(spec.mean)), 1.0)


def drawn_in_kernel(spec: Wind) -> bool:
    """Whether a batch kernel can make this wind itself (mean and turbulence; not gusts)."""
    return spec.active and not spec.gusts


@lru_cache(maxsize=256)
def _dryden_axis(sigma: float, L: float, V: float, kind: str, h: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Ad, C, chol of the stationary covariance, chol of Qd) of one axis: the same for every
    flight of a batch, and an expm and a Lyapunov solve each time (a third of a short flight's
    setup) if not kept. Callers only read the arrays."""
    A, B, C = dryden_state_space(sigma, L, V, kind)
    Ad, Qd = discretize(A, B, math.pi, h)
    P = solve_discrete_lyapunov(Ad, Qd)
    return Ad, C, cholesky(0.5 * (P + P.T), lower=True), cholesky(Qd, lower=True)


def wind_series(spec: Wind, n: int, h: float, draws: Draws,
                run=filter_series) -> np.ndarray:
    """The wind velocity (n x 3, world frame) at t = k h: mean + gusts + turbulence."""
    t = np.arange(n) * h
    w = np.tile(np.asarray(spec.mean, dtype=float), (n, 1))
    for g in spec.gusts:
        on = (t >= g.start) & (t <= g.start + g.duration)
        shape = np.where(on, 0.5 * (1.0 - np.cos(2.0 * np.pi * (t - g.start) / g.duration)), 0.0)
        w += shape[:, None] * np.asarray(g.amplitude)
    if spec.dryden.enabled:
        w += dryden_series(spec.dryden, airspeed(spec), h, n, draws, run)
    return w
