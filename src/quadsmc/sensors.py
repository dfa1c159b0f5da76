"""Sensors: noisy measurements of the true state.

y = X[idx] + v, v ~ N(0, diag(std^2)), sampled every `sample_every` plant steps.
Layouts: "pose" (default: x, y, z, psi, theta, phi: a position fix and an attitude; the rates
are what the paper calls the unmeasured states), "position" (x, y, z only) and "full" (all 12).
The noise injected here and the R the estimator assumes are separate settings.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

LAYOUTS: dict[str, tuple[int, ...]] = {
    "pose": (0, 2, 4, 6, 8, 10),
    "position": (0, 2, 4),
    "full": tuple(range(12)),
}

Std3 = tuple[float, float, float]


class NoiseStd(BaseModel):
    """Per-channel standard deviations, grouped as in eq. 12 (pairs of value and rate)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    position: Std3 = Field((0.01, 0.01, 0.01), description="x, y, z noise std [m]")
    velocity: Std3 = Field((0.05, 0.05, 0.05), description="xd, yd, zd noise std [m/s] (full layout)")
    attitude: Std3 = Field((0.005, 0.005, 0.005), description="psi, theta, phi noise std [rad]")
    rates: Std3 = Field((0.02, 0.02, 0.02), description="psid, thetad, phid noise std [rad/s] (full)")

    @model_validator(mode="after")
    def _nonneg(self) -> NoiseStd:
        for name in ("position", "velocity", "attitude", "rates"):
            if any(v < 0.0 for v in getattr(self, name)):
                raise ValueError(f"{name}: standard deviations must be >= 0")
        return self

    def state_std(self) -> np.ndarray:
        """The 12 standard deviations in eq. 12 order."""
        s = np.empty(12)
        s[0:6:2], s[1:6:2] = self.position, self.velocity
        s[6:12:2], s[7:12:2] = self.attitude, self.rates
        return s


class Faults(BaseModel):
    """Sensor faults, drawn from the scenario seed and applied to the measurements."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    outlier_fraction: float = Field(0.0, ge=0.0, le=1.0,
                                    description="fraction of samples whose position is off by an outlier")
    outlier_magnitude: float = Field(1.0, ge=0.0, le=1e4,
                                     description="outlier size: a random direction, this long [m]")
    dropout_fraction: float = Field(0.0, ge=0.0, le=1.0,
                                    description="fraction of samples lost entirely (NaN)")
    bias: tuple[float, ...] = Field((0.0,) * 12, min_length=12, max_length=12,
                                    description="constant bias per state, eq. 12 order [SI]")
    position_every: int = Field(1, ge=1, le=100000,
                                description="position entries arrive every k-th sample only (lower rate)")


class Sensors(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    measured: Literal["pose", "position", "full"] = Field(
        "pose", description="what is measured: pose = x, y, z, psi, theta, phi; position; full")
    noise: NoiseStd = Field(default_factory=NoiseStd, description="injected noise std per channel")
    sample_every: int = Field(1, ge=1, le=100000,
                              description="sensor period in plant steps (a multiple of control_every)")
    faults: Faults = Field(default_factory=Faults, description="outliers, dropouts, bias, lower rates")
    delay: int = Field(0, ge=0, le=10000,
                       description="plant steps between a sample's time of validity and its arrival "
                       "at the estimator (a multiple of simulation.control_every), which fuses it "
                       "at its time of validity")
    compensate_delay: bool = Field(
        True, description="fuse a late sample at its time of validity (a filter sensors.delay "
        "behind, propagated to now); false: on arrival, as if it were current (the naive filter)")

    @property
    def indices(self) -> np.ndarray:
        return np.array(LAYOUTS[self.measured], dtype=np.int64)

    def std(self) -> np.ndarray:
        """Injected noise std of each measured entry."""
        return self.noise.state_std()[self.indices]


def measurement_errors(sensors: Sensors, n_samples: int, rng: np.random.Generator,
                       fault_rng: np.random.Generator) -> np.ndarray:
    """All that is added to the measured states, one row per sample: Gaussian noise, bias,
    outliers, and NaN for dropouts and for position entries between their (lower-rate) samples."""
    idx = sensors.indices
    err = rng.standard_normal((n_samples, idx.size)) * sensors.std()
    fl = sensors.faults
    err += np.asarray(fl.bias)[idx]
    pos = np.array([j for j, i in enumerate(idx) if i in (0, 2, 4)], dtype=np.int64)
    if fl.outlier_fraction > 0.0 and pos.size:
        hit = fault_rng.random(n_samples) < fl.outlier_fraction
        d = fault_rng.standard_normal((n_samples, pos.size))
        d *= fl.outlier_magnitude / np.linalg.norm(d, axis=1, keepdims=True)
        err[np.ix_(hit, pos)] += d[hit]
    if fl.dropout_fraction > 0.0:
        err[fault_rng.random(n_samples) < fl.dropout_fraction] = np.nan
    if fl.position_every > 1 and pos.size:
        late = (np.arange(n_samples) % fl.position_every) != 0
        err[np.ix_(late, pos)] = np.nan
    return err


def selection_matrix(indices: np.ndarray) -> np.ndarray:
    """C with y = C X for the measured state indices."""
    C = np.zeros((indices.size, 12))
    C[np.arange(indices.size), indices] = 1.0
    return C


def measure(X: np.ndarray, indices: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """One measurement: the selected states plus a pre-drawn noise sample."""
    return X[indices] + noise
