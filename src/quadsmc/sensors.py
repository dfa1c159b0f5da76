"""Sensors: noisy measurements of the true state.

y = X[idx] + v, v ~ N(0, diag(std^2)), sampled every `sample_every` plant steps.
Layouts: "pose" (default: x, y, z, psi, theta, phi: a position fix and an attitude; the rates
are what the paper calls the unmeasured states), "position" (x, y, z only) and "full" (all 12).
The noise injected here and the R the estimator assumes are separate settings.

IMU (sensors.imu, off by default): an accelerometer and a gyro strapped to the body, sampled
every `imu.every` plant steps. Each sample is what an integrating IMU reports, the mean over
its period of the specific force f = R^T (a + g e3) [m/s^2] and of the body rates Omega
[rad/s] (frames.py conventions), plus white noise and a bias that walks: per sample of period
T, the white part has std N / sqrt(T) for a noise density N (datasheet units, m/s^2/sqrt(Hz),
rad/s/sqrt(Hz)), and the bias steps by K sqrt(T) for a random-walk density K (m/s^3/sqrt(Hz),
rad/s^2/sqrt(Hz)), from its turn-on value.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from quadsmc.model import euler_rate_entries
from quadsmc.noise import Draws
from quadsmc.rigid_body import rotation_entries

POSITION = (0, 2, 4)  # x, y, z in eq. 12's order
LAYOUTS: dict[str, tuple[int, ...]] = {
    "pose": (0, 2, 4, 6, 8, 10),
    "position": POSITION,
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


class Imu(BaseModel):
    """The IMU's period and its error model, in a datasheet's units. The defaults are of the
    order of a consumer MEMS part (the MPU-6000's datasheet gives 400 ug/sqrt(Hz) for the
    accelerometer and 0.005 deg/s/sqrt(Hz) for the gyro); take yours from the datasheet or an
    Allan-variance plot."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    enabled: bool = Field(False, description="fly an IMU (an estimator such as kind = ins uses it)")
    every: int = Field(1, ge=1, le=1000, description="IMU period in plant steps")
    accel_noise_density: float = Field(3.9e-3, ge=0.0, le=10.0,
                                       description="accelerometer white noise [m/s^2/sqrt(Hz)]")
    gyro_noise_density: float = Field(8.7e-5, ge=0.0, le=10.0,
                                      description="gyro white noise [rad/s/sqrt(Hz)]")
    accel_random_walk: float = Field(1e-3, ge=0.0, le=10.0,
                                     description="accelerometer bias random walk [m/s^3/sqrt(Hz)]")
    gyro_random_walk: float = Field(1e-5, ge=0.0, le=10.0,
                                    description="gyro bias random walk [rad/s^2/sqrt(Hz)]")
    accel_bias: Std3 = Field((0.0, 0.0, 0.0),
                             description="accelerometer turn-on bias, body x, y, z [m/s^2]")
    gyro_bias: Std3 = Field((0.0, 0.0, 0.0), description="gyro turn-on bias, body x, y, z [rad/s]")

    @model_validator(mode="after")
    def _bias(self) -> Imu:
        if max(map(abs, self.accel_bias)) > 100.0 or max(map(abs, self.gyro_bias)) > 10.0:
            raise ValueError("accel_bias, gyro_bias: at most 100 m/s^2 and 10 rad/s in magnitude")
        return self


class Sensors(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    measured: Literal["pose", "position", "full"] = Field(
        "pose", description="what is measured: pose = x, y, z, psi, theta, phi; position; full")
    noise: NoiseStd = Field(default_factory=NoiseStd, description="injected noise std per channel")
    sample_every: int = Field(1, ge=1, le=100000,
                              description="sensor period in plant steps (a multiple of the estimator's, "
                              "simulation.estimator_every or control_every)")
    faults: Faults = Field(default_factory=Faults, description="outliers, dropouts, bias, lower rates")
    delay: int = Field(0, ge=0, le=10000,
                       description="plant steps between a sample's time of validity and its arrival "
                       "at the estimator (a multiple of the estimator's period), which fuses it "
                       "at its time of validity")
    position_delay: int | None = Field(
        None, ge=0, le=10000,
        description="plant steps between a sample's time of validity and the arrival of its "
        "position entries (x, y, z), when they come from a sensor of their own delay (GNSS, "
        "say); none: sensors.delay, as the other entries")
    compensate_delay: bool = Field(
        True, description="fuse a late sample at its time of validity (a filter sensors.delay "
        "behind, propagated to now); false: on arrival, as if it were current (the naive filter)")
    imu: Imu = Field(default_factory=Imu, description="accelerometer and gyro (off by default)")

    @property
    def indices(self) -> np.ndarray:
        return np.array(LAYOUTS[self.measured], dtype=np.int64)

    def entry_delays(self) -> np.ndarray:
        """Each measured entry's delay in plant steps (position entries: position_delay)."""
        pos = self.delay if self.position_delay is None else self.position_delay
        return np.array([pos if i in POSITION else self.delay for i in LAYOUTS[self.measured]],
                        dtype=np.int64)

    def std(self) -> np.ndarray:
        """Injected noise std of each measured entry."""
        return self.noise.state_std()[self.indices]


def measurement_errors(sensors: Sensors, n_samples: int, draws: Draws) -> np.ndarray:
    """All that is added to the measured states, one row per sample: Gaussian noise, bias,
    outliers, and NaN for dropouts and for position entries between their (lower-rate) samples.
    The noise is stream "sensor" (row: the sample, column: the measured entry) times each
    entry's std, plus its bias, in that order, then an outlier added where one hits: the batch
    kernel draws them so (engine/generate.py)."""
    idx = sensors.indices
    err = draws.normals("sensor", n_samples, idx.size) * sensors.std()
    fl = sensors.faults
    err += np.asarray(fl.bias)[idx]
    pos = np.array([j for j, i in enumerate(idx) if i in POSITION], dtype=np.int64)
    if fl.outlier_fraction > 0.0 and pos.size:
        hit = draws.uniforms("outlier_hit", n_samples) < fl.outlier_fraction
        d = draws.normals("outlier_direction", n_samples, pos.size)
        # |d| summed in column order (a norm's reduction order is numpy's to choose): the
        # batch kernel draws the same outliers with this arithmetic, to the bit
        ss = d[:, 0] * d[:, 0]
        for j in range(1, pos.size):
            ss = ss + d[:, j] * d[:, j]
        d *= (fl.outlier_magnitude / np.sqrt(ss))[:, None]
        err[np.ix_(hit, pos)] += d[hit]
    if fl.dropout_fraction > 0.0:
        err[draws.uniforms("dropout", n_samples) < fl.dropout_fraction] = np.nan
    if fl.position_every > 1 and pos.size:
        late = (np.arange(n_samples) % fl.position_every) != 0
        err[np.ix_(late, pos)] = np.nan
    return err


def imu_errors(imu: Imu, n_samples: int, period: float, draws: Draws) -> np.ndarray:
    """What is added to each IMU sample (n_samples, 6: accelerometer x, y, z, then gyro): white
    noise of std N / sqrt(period) and the bias, which starts at its turn-on value and steps by
    K sqrt(period) per sample (module docstring)."""
    white = draws.normals("imu_white", n_samples, 6)
    steps = draws.normals("imu_walk", n_samples, 6)
    N = np.array([imu.accel_noise_density] * 3 + [imu.gyro_noise_density] * 3)
    K = np.array([imu.accel_random_walk] * 3 + [imu.gyro_random_walk] * 3)
    bias = np.concatenate([imu.accel_bias, imu.gyro_bias])
    walk = np.zeros((n_samples, 6))
    if n_samples > 1:
        walk[1:] = np.cumsum(steps[:-1] * (K * np.sqrt(period)), axis=0)
    return white * (N / np.sqrt(period)) + bias + walk


def imu_truth(X0: np.ndarray, X1: np.ndarray, dt: float, g: float) -> np.ndarray:
    """What an ideal integrating IMU reports over the plant step from X0 to X1 (eq. 12
    states): the mean specific force R^T (dv / dt + g e3) [m/s^2] and the mean body rates
    W(eta_s) deta_s / dt [rad/s] (6), with R and W at the step's mid-point attitude
    (`imu_truth_into`)."""
    out = np.empty(6)
    imu_truth_into(X0, X1, dt, g, out)
    return out


def imu_truth_into(X0: np.ndarray, X1: np.ndarray, dt: float, g: float, out: np.ndarray) -> None:
    """`imu_truth` written into out (6)."""
    psi = 0.5 * (X0[6] + X1[6])
    theta = 0.5 * (X0[8] + X1[8])
    phi = 0.5 * (X0[10] + X1[10])
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_entries(psi, theta, phi)
    a0 = (X1[1] - X0[1]) / dt
    a1 = (X1[3] - X0[3]) / dt
    a2 = (X1[5] - X0[5]) / dt + g
    out[0] = r00 * a0 + r10 * a1 + r20 * a2
    out[1] = r01 * a0 + r11 * a1 + r21 * a2
    out[2] = r02 * a0 + r12 * a1 + r22 * a2
    # the body rates in the standard angles eta_s = (psi, -theta, -phi)
    out[3], out[4], out[5], _, _, _ = euler_rate_entries(-theta, -phi, (X1[6] - X0[6]) / dt,
                                                         -(X1[8] - X0[8]) / dt,
                                                         -(X1[10] - X0[10]) / dt)


def selection_matrix(indices: np.ndarray) -> np.ndarray:
    """C with y = C X for the measured state indices."""
    C = np.zeros((indices.size, 12))
    C[np.arange(indices.size), indices] = 1.0
    return C


def measure(X: np.ndarray, indices: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """One measurement: the selected states plus a pre-drawn noise sample (`measure_into`)."""
    y = np.empty(indices.size)
    measure_into(X, indices, noise, y)
    return y


def measure_into(X: np.ndarray, indices: np.ndarray, noise: np.ndarray, y: np.ndarray) -> None:
    """`measure` written into y (the indices' size)."""
    for j in range(indices.size):
        y[j] = X[indices[j]] + noise[j]
