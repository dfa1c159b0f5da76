"""Reference trajectories for x, y, z and yaw, with their derivatives up to the fourth.

`reference(t, pos_kind, pos_prm, yaw_kind, yaw_prm)` is pure and returns a (4, 5) array:
rows x, y, z, psi; columns value, first, second, third and fourth time derivative (SI units).
Each generator is a typed spec (validated at the edge) that encodes itself into an integer
kind and a flat parameter vector, which is all the pure function needs.

Position kinds: hover, step (a jump: its derivatives are zero), waypoints (rest-to-rest
quintic segments), climb (vertical climb, the paper's title), circle, helix (climbing circle,
Fig. 6) and lemniscate (Gerono figure-eight). Yaw kinds: constant, ramp, sinusoid.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from quadsmc.ops import select

POS_HOVER, POS_STEP, POS_WAYPOINTS, POS_CLIMB, POS_CIRCLE, POS_HELIX, POS_LEMNISCATE = range(7)
YAW_CONSTANT, YAW_RAMP, YAW_SINUSOID = range(3)

Vec3 = tuple[float, float, float]


def _quintic_entries(t: float, t0: float, T: float) -> tuple[float, float, float, float, float]:
    """s = 10 r^3 - 15 r^4 + 6 r^5, r = (t - t0) / T, and its four derivatives in t."""
    # r clipped to [0, 1] and the jerk and snap masked outside: the blend's values at rest,
    # without branches (the same numbers, and traceable: engine/trace.py)
    r_raw = (t - t0) / T
    moving = (r_raw > 0.0) & (r_raw < 1.0)
    r = min(max(r_raw, 0.0), 1.0)
    return (r**3 * (10.0 - 15.0 * r + 6.0 * r * r),
            30.0 * r * r * (1.0 - r) ** 2 / T,
            60.0 * r * (1.0 - 3.0 * r + 2.0 * r * r) / T**2,
            select(moving, 60.0 * (1.0 - 6.0 * r + 6.0 * r * r) / T**3, 0.0),
            select(moving, 360.0 * (2.0 * r - 1.0) / T**4, 0.0))


def _harmonic(A: float, w: float, ph: float, t: float, out: np.ndarray) -> None:
    """Add A cos(w t + ph) and its four derivatives to out[0:5]."""
    c, s = math.cos(w * t + ph), math.sin(w * t + ph)
    out[0] += A * c
    out[1] += -A * w * s
    out[2] += -A * w**2 * c
    out[3] += A * w**3 * s
    out[4] += A * w**4 * c


class ReferenceConfig(NamedTuple):
    """The reference component's record: the encoded position and yaw generators."""

    pos_kind: int
    pos_prm: np.ndarray
    yaw_kind: int
    yaw_prm: np.ndarray


def reference_step(cfg: ReferenceConfig, t: float) -> np.ndarray:
    """The reference component's step: `reference` at t."""
    return reference(t, cfg.pos_kind, cfg.pos_prm, cfg.yaw_kind, cfg.yaw_prm)


def reference_step_into(cfg: ReferenceConfig, t: float, R: np.ndarray) -> None:
    """`reference_step` written into R (4 x 5)."""
    reference_into(t, cfg.pos_kind, cfg.pos_prm, cfg.yaw_kind, cfg.yaw_prm, R)


class Trajectory:
    """The packaged reference generators as a component."""

    step = staticmethod(reference_step)
    step_into = staticmethod(reference_step_into)


def reference(t: float, pos_kind: int, pp: np.ndarray, yaw_kind: int, yp: np.ndarray) -> np.ndarray:
    """Reference rows x, y, z, psi with derivatives 0..4 at time t (see module docstring)
    (`reference_into`)."""
    R = np.empty((4, 5))
    reference_into(t, pos_kind, pp, yaw_kind, yp, R)
    return R


def reference_into(t: float, pos_kind: int, pp: np.ndarray, yaw_kind: int, yp: np.ndarray,
                   R: np.ndarray) -> None:
    """`reference` written into R (4 x 5)."""
    for i in range(4):
        for j in range(5):
            R[i, j] = 0.0
    if pos_kind == POS_HOVER:
        for i in range(3):
            R[i, 0] = pp[i]
    elif pos_kind == POS_STEP:
        for i in range(3):
            R[i, 0] = pp[3 + i] if t >= pp[6] else pp[i]
    elif pos_kind == POS_WAYPOINTS:
        n = int(pp[0])
        times = pp[1:1 + n]
        P = pp[1 + n:1 + 4 * n]
        seg = 0
        while seg < n - 2 and t >= times[seg + 1]:
            seg += 1
        if n == 1 or t <= times[0]:
            for i in range(3):
                R[i, 0] = P[i]
        elif t >= times[n - 1]:
            for i in range(3):
                R[i, 0] = P[3 * (n - 1) + i]
        else:
            s = _quintic_entries(t, times[seg], times[seg + 1] - times[seg])
            for i in range(3):
                a, b = P[3 * seg + i], P[3 * (seg + 1) + i]
                for j in range(5):
                    R[i, j] = (b - a) * s[j]
                R[i, 0] += a
    elif pos_kind == POS_CLIMB:
        R[0, 0], R[1, 0] = pp[0], pp[1]
        s = _quintic_entries(t, pp[4], pp[5])
        for j in range(5):
            R[2, j] = (pp[3] - pp[2]) * s[j]
        R[2, 0] += pp[2]
    elif pos_kind == POS_CIRCLE or pos_kind == POS_HELIX:
        cx, cy, z0, rad, w, ph = pp[0], pp[1], pp[2], pp[3], pp[4], pp[5]
        R[0, 0], R[1, 0], R[2, 0] = cx, cy, z0
        _harmonic(rad, w, ph, t, R[0])
        _harmonic(rad, w, ph - 0.5 * math.pi, t, R[1])  # R sin(w t + ph)
        if pos_kind == POS_HELIX:
            R[2, 0] += pp[6] * t
            R[2, 1] += pp[6]
    elif pos_kind == POS_LEMNISCATE:
        cx, cy, z0, a, w = pp[0], pp[1], pp[2], pp[3], pp[4]
        R[0, 0], R[1, 0], R[2, 0] = cx, cy, z0
        _harmonic(a, w, -0.5 * math.pi, t, R[0])  # a sin(w t)
        _harmonic(0.5 * a, 2.0 * w, -0.5 * math.pi, t, R[1])  # (a / 2) sin(2 w t)
    if yaw_kind == YAW_CONSTANT:
        R[3, 0] = yp[0]
    elif yaw_kind == YAW_RAMP:
        R[3, 0] = yp[0] + yp[1] * t
        R[3, 1] = yp[1]
    else:
        R[3, 0] = yp[0]
        _harmonic(yp[1], 2.0 * math.pi * yp[2], yp[3] - 0.5 * math.pi, t, R[3])


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Hover(_Spec):
    """Hold a position."""

    kind: Literal["hover"] = "hover"
    position: Vec3 = Field((0.0, 0.0, 1.0), description="hover point [m]")

    def encode(self) -> tuple[int, np.ndarray]:
        return POS_HOVER, np.array(self.position, dtype=float)


class Step(_Spec):
    """Jump from `start` to `end` at `time` (derivatives are zero: a test of raw SMC)."""

    kind: Literal["step"] = "step"
    start: Vec3 = Field((0.0, 0.0, 0.0), description="position before the step [m]")
    end: Vec3 = Field((1.0, 1.0, 1.0), description="position after the step [m]")
    time: float = Field(1.0, ge=0.0, description="step time [s]")

    def encode(self) -> tuple[int, np.ndarray]:
        return POS_STEP, np.array([*self.start, *self.end, self.time], dtype=float)


class Waypoints(_Spec):
    """Rest-to-rest quintic segments through `points`, reached at `times`."""

    kind: Literal["waypoints"] = "waypoints"
    points: list[Vec3] = Field([(0.0, 0.0, 0.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.0)],
                               min_length=1, description="waypoints [m]")
    times: list[float] = Field([0.0, 4.0, 8.0], min_length=1,
                               description="arrival times [s], strictly increasing")

    @model_validator(mode="after")
    def _check(self) -> Waypoints:
        if len(self.times) != len(self.points):
            raise ValueError("times and points must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times must be strictly increasing")
        return self

    def encode(self) -> tuple[int, np.ndarray]:
        flat = [c for pt in self.points for c in pt]
        return POS_WAYPOINTS, np.array([len(self.points), *self.times, *flat], dtype=float)


class Climb(_Spec):
    """Vertical climb from z_start to z_end, rest to rest, starting at `start` over `duration`."""

    kind: Literal["climb"] = "climb"
    x: float = Field(0.0, description="x [m]")
    y: float = Field(0.0, description="y [m]")
    z_start: float = Field(0.0, description="initial height [m]")
    z_end: float = Field(2.0, description="final height [m]")
    start: float = Field(1.0, ge=0.0, description="climb start time [s]")
    duration: float = Field(5.0, gt=0.0, description="climb duration [s]")

    def encode(self) -> tuple[int, np.ndarray]:
        return POS_CLIMB, np.array(
            [self.x, self.y, self.z_start, self.z_end, self.start, self.duration], dtype=float)


class Circle(_Spec):
    """Level circle: x = cx + r cos(w t + phase), y = cy + r sin(w t + phase)."""

    kind: Literal["circle"] = "circle"
    center: Vec3 = Field((0.0, 0.0, 1.0), description="centre [m]")
    radius: float = Field(1.0, gt=0.0, le=1e4, description="radius [m]")
    omega: float = Field(0.5, ge=-50.0, le=50.0, description="angular rate [rad/s]")
    phase: float = Field(0.0, description="phase at t = 0 [rad]")

    def encode(self) -> tuple[int, np.ndarray]:
        return POS_CIRCLE, np.array([*self.center, self.radius, self.omega, self.phase], dtype=float)


class Helix(_Spec):
    """Climbing helix (Fig. 6): a circle whose height rises at `climb_rate`."""

    kind: Literal["helix"] = "helix"
    center: Vec3 = Field((0.0, 0.0, 0.0), description="centre at t = 0 [m]")
    radius: float = Field(1.0, gt=0.0, le=1e4, description="radius [m]")
    omega: float = Field(0.5, ge=-50.0, le=50.0, description="angular rate [rad/s]")
    phase: float = Field(0.0, description="phase at t = 0 [rad]")
    climb_rate: float = Field(0.1, ge=-100.0, le=100.0, description="vertical speed [m/s]")

    def encode(self) -> tuple[int, np.ndarray]:
        return POS_HELIX, np.array(
            [*self.center, self.radius, self.omega, self.phase, self.climb_rate], dtype=float)


class Lemniscate(_Spec):
    """Gerono figure-eight: x = cx + a sin(w t), y = cy + (a / 2) sin(2 w t)."""

    kind: Literal["lemniscate"] = "lemniscate"
    center: Vec3 = Field((0.0, 0.0, 1.0), description="centre [m]")
    size: float = Field(1.0, gt=0.0, le=1e4, description="half-width a [m]")
    omega: float = Field(0.4, ge=-50.0, le=50.0, description="angular rate [rad/s]")

    def encode(self) -> tuple[int, np.ndarray]:
        return POS_LEMNISCATE, np.array([*self.center, self.size, self.omega], dtype=float)


PositionReference = Annotated[
    Hover | Step | Waypoints | Climb | Circle | Helix | Lemniscate, Field(discriminator="kind")
]


class YawConstant(_Spec):
    kind: Literal["constant"] = "constant"
    value: float = Field(0.0, ge=-10.0, le=10.0, description="yaw [rad]")

    def encode(self) -> tuple[int, np.ndarray]:
        return YAW_CONSTANT, np.array([self.value], dtype=float)


class YawRamp(_Spec):
    kind: Literal["ramp"] = "ramp"
    initial: float = Field(0.0, ge=-10.0, le=10.0, description="yaw at t = 0 [rad]")
    rate: float = Field(0.1, ge=-10.0, le=10.0, description="yaw rate [rad/s]")

    def encode(self) -> tuple[int, np.ndarray]:
        return YAW_RAMP, np.array([self.initial, self.rate], dtype=float)


class YawSinusoid(_Spec):
    kind: Literal["sinusoid"] = "sinusoid"
    mean: float = Field(0.0, ge=-10.0, le=10.0, description="mean yaw [rad]")
    amplitude: float = Field(0.5, ge=0.0, le=10.0, description="amplitude [rad]")
    frequency: float = Field(0.1, ge=0.0, le=10.0, description="frequency [Hz]")
    phase: float = Field(0.0, description="phase [rad]")

    def encode(self) -> tuple[int, np.ndarray]:
        return YAW_SINUSOID, np.array(
            [self.mean, self.amplitude, self.frequency, self.phase], dtype=float)


YawReference = Annotated[YawConstant | YawRamp | YawSinusoid, Field(discriminator="kind")]
