"""The cascade the position-loop controllers share: acceleration -> thrust and tilt -> attitude.

eq. 14's translational part is inverted exactly (feedback linearisation): for a commanded
acceleration a = (a_x, a_y, a_z) and the estimated attitude,

    theta_d = atan(-(a_x / (a_z + g)) cos(phi)),  phi_d = atan(a_y / (a_z + g))     (eq. 32, 33)
    u = m (a_z + g) / (cos(theta) cos(phi))                                           (eq. 23, u)

(eq. 32 corrected: the actual roll, see control/smc.py). Singularities are bounded by
`limits` = [max_tilt, az_min, cos_min, u_max, yaw compensation]: a_z + g >= az_min,
cos(theta) cos(phi) >= cos_min, |theta_d|, |phi_d| <= max_tilt, u <= u_max. With yaw
compensation, (a_x, a_y) is first rotated into the yaw frame.

theta_d and phi_d then pass through the second-order command filter (command_filter.py),
whose state and acceleration are the attitude reference the attitude law tracks.

Multirate (simulation.position_loop_every): the position loop's output (u, theta_d, phi_d and
whether a bound was active) is latched at its own rate, every `every` control steps, and held
in between (zero-order hold), while the command filter and the attitude law run at every
control step, as an autopilot's position and attitude loops do. The latch lives in the last
`LATCH` entries of the controller's state: [control steps since the position loop last ran,
the four held outputs]. The position law is evaluated at every control step and its output
taken only when the latch opens (`latch`): the same numbers as evaluating it only then, and
branch-free, so the generated tier traces it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from quadsmc.control.command_filter import (
    command_filter_init,
    command_filter_matrices,
    command_filter_output_into,
    command_filter_step_into,
)
from quadsmc.ops import select
from quadsmc.params import P_B, P_G, P_M, P_WMAX

LIM_MAX_TILT, LIM_AZ_MIN, LIM_COS_MIN, LIM_U_MAX, LIM_YAW_COMP = range(5)
LATCH = 5  # the position loop's latch at the end of a controller's state: counter, 4 outputs


def latch(z: np.ndarray, zn: np.ndarray, v: np.ndarray, every: int) -> np.ndarray:
    """The position loop's output held over `every` control steps: v (4) when the latch in z's
    last LATCH entries opens (its counter is 0), the held values otherwise. Writes the latch's
    next state into zn's last LATCH entries and returns the output in force (4) (`latch_into`)."""
    bn = zn.size - LATCH
    for j in range(LATCH - 1):
        zn[bn + 1 + j] = v[j]
    latch_into(z, zn, every)
    out = np.empty(LATCH - 1)
    for j in range(LATCH - 1):
        out[j] = zn[bn + 1 + j]
    return out


def latch_into(z: np.ndarray, zn: np.ndarray, every: int) -> None:
    """`latch` in place: zn's last LATCH - 1 entries hold the position loop's new output, which
    the latch keeps when it opens and replaces by z's held values otherwise; zn's counter is
    set. After it, zn's last LATCH - 1 entries are the output in force (z is not zn)."""
    b = z.size - LATCH
    bn = zn.size - LATCH
    if every == 1:  # a configuration branch, not the state's: every step is a position step
        zn[bn] = 0.0
        return
    due = z[b] < 0.5
    for j in range(LATCH - 1):
        zn[bn + 1 + j] = select(due, zn[bn + 1 + j], z[b + 1 + j])
    nxt = z[b] + 1.0
    zn[bn] = select(nxt > every - 0.5, 0.0, nxt)


def latched_command(z: np.ndarray, zn: np.ndarray, u: float, theta_d: float, phi_d: float,
                    limited: bool, every: int) -> tuple[float, float, float, bool]:
    """(u, theta_d, phi_d, limited) in force this control step (`latch_into`)."""
    bn = zn.size - LATCH
    zn[bn + 1], zn[bn + 2], zn[bn + 3] = u, theta_d, phi_d
    zn[bn + 4] = select(limited, 1.0, 0.0)
    latch_into(z, zn, every)
    return zn[bn + 1], zn[bn + 2], zn[bn + 3], zn[bn + 4] > 0.5


def invert_acceleration(a: np.ndarray, X: np.ndarray, limits: np.ndarray, p: np.ndarray
                        ) -> tuple[float, float, float, bool]:
    """(u, theta_d, phi_d, limited) that give the acceleration a on eq. 14 (see module docstring)."""
    m, g = p[P_M], p[P_G]
    azg = a[2] + g
    limited = azg < limits[LIM_AZ_MIN]
    azg = max(azg, limits[LIM_AZ_MIN])
    phi = X[10]
    theta = X[8]
    max_tilt = limits[LIM_MAX_TILT]
    ax, ay = a[0], a[1]
    if limits.size > LIM_YAW_COMP and limits[LIM_YAW_COMP] > 0.0:
        cs, sn = math.cos(X[6]), math.sin(X[6])
        ax, ay = cs * ax + sn * ay, -sn * ax + cs * ay
    theta_d = math.atan(-(ax / azg) * math.cos(phi))
    phi_d = math.atan(ay / azg)
    # bounds as min / max, not branches: the same numbers, and traceable (engine/trace.py)
    limited = limited | (abs(theta_d) > max_tilt) | (abs(phi_d) > max_tilt)
    theta_d = min(max(theta_d, -max_tilt), max_tilt)
    phi_d = min(max(phi_d, -max_tilt), max_tilt)
    c = math.cos(theta) * math.cos(phi)
    limited = limited | (c < limits[LIM_COS_MIN])
    c = max(c, limits[LIM_COS_MIN])
    u = m * azg / c
    limited = limited | (u > limits[LIM_U_MAX])
    u = min(u, limits[LIM_U_MAX])
    return u, theta_d, phi_d, limited


def attitude_reference(z: np.ndarray, ref: np.ndarray, theta_d: float, phi_d: float, wn: float,
                       zeta: float, Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(attitude reference (3, 3), the command filter's next state) for the commands theta_d,
    phi_d held over this control period.

    Rows psi (from the reference), theta, phi; columns value, rate, acceleration. The filter is
    advanced over the period first and its state and acceleration at the end of the period are
    the reference: the command issued now reaches the attitude loop in this step. Reading the
    state before advancing (the order before 2026-12-13) hands the attitude loop a reference
    that has not seen the current command, one control period behind; at 1 kHz that costs
    nothing measurable, at 100-250 Hz with a 50 rad/s filter it made the paper's scenario
    diverge (tests/test_smc.py, tests/test_sim.py).
    """
    att, zn = np.empty((3, 3)), np.empty(4)
    attitude_reference_into(z, ref, theta_d, phi_d, wn, zeta, Ad, Bd, att, zn)
    return att, zn


def attitude_reference_into(z: np.ndarray, ref: np.ndarray, theta_d: float, phi_d: float,
                            wn: float, zeta: float, Ad: np.ndarray, Bd: np.ndarray,
                            att: np.ndarray, zn: np.ndarray) -> None:
    """`attitude_reference` written into att (3 x 3) and zn's first four entries (the command
    filter's next state; z's first four are its state now, z is not zn)."""
    command_filter_step_into(z, theta_d, phi_d, Ad, Bd, zn)
    for j in range(3):
        att[0, j] = ref[3, j]
    command_filter_output_into(zn, theta_d, phi_d, wn, zeta, att[1:3])


class CascadeConfig(NamedTuple):
    """What the shared cascade reads: the bounds, the command filter, the nominal vehicle."""

    limits: np.ndarray
    wn: float
    zeta: float
    Ad: np.ndarray
    Bd: np.ndarray
    p: np.ndarray
    every: int = 1  # the position loop's period in control steps (`latch`)


def cascade_config(p: np.ndarray, dt: float, max_tilt: float = 0.6, az_min: float = 1.0,
                   cos_min: float = 0.5, filter_wn: float = 20.0, filter_zeta: float = 1.0,
                   yaw_compensation: bool = False, position_every: int = 1) -> CascadeConfig:
    """The record for the nominal vehicle p and the control period dt (u_max = 4 b w_max^2);
    position_every: the position loop's period in control steps."""
    p = np.asarray(p, dtype=float)
    Ad, Bd = command_filter_matrices(float(filter_wn), float(filter_zeta), dt)
    u_max = 4.0 * p[P_B] * p[P_WMAX] ** 2
    return CascadeConfig(np.array([max_tilt, az_min, cos_min, u_max, float(yaw_compensation)]),
                         float(filter_wn), float(filter_zeta), Ad, Bd, p, int(position_every))


def surfaces(X: np.ndarray, ref: np.ndarray, att: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """The SMC's surfaces S_i = ed_i + lambda_i e_i (eq. 25) of the state against the position
    reference and the attitude reference: what a baseline reports as S, so that its S is
    comparable with the SMC's it is matched to (`surfaces_into`)."""
    S = np.empty(6)
    surfaces_into(X, ref, att, lam, S)
    return S


def surfaces_into(X: np.ndarray, ref: np.ndarray, att: np.ndarray, lam: np.ndarray,
                  S: np.ndarray) -> None:
    """`surfaces` written into S (6)."""
    for i in range(3):
        S[i] = (X[2 * i + 1] - ref[i, 1]) + lam[i] * (X[2 * i] - ref[i, 0])
        S[3 + i] = (X[7 + 2 * i] - att[i, 1]) + lam[3 + i] * (X[6 + 2 * i] - att[i, 0])


def thrust_and_attitude_reference(a: np.ndarray, z: np.ndarray, zn: np.ndarray, X: np.ndarray,
                                  ref: np.ndarray, cas: CascadeConfig
                                  ) -> tuple[np.ndarray, np.ndarray, bool]:
    """The cascade for a commanded acceleration a: (U with the thrust set and the torques left
    to the attitude law, the attitude reference (3, 3), limited). z[0:4] is the command
    filter's state and z's last LATCH entries the position loop's latch; their next values are
    written into zn (the caller's new state, of z's size) (`thrust_and_attitude_reference_into`)."""
    U, att = np.empty(4), np.empty((3, 3))
    limited = thrust_and_attitude_reference_into(a, z, zn, X, ref, cas, U, att)
    return U, att, limited


def thrust_and_attitude_reference_into(a: np.ndarray, z: np.ndarray, zn: np.ndarray,
                                       X: np.ndarray, ref: np.ndarray, cas: CascadeConfig,
                                       U: np.ndarray, att: np.ndarray) -> bool:
    """`thrust_and_attitude_reference` written into U (4: the thrust, zero torques), att
    (3 x 3) and zn (not z): returns limited."""
    u, theta_d, phi_d, limited = invert_acceleration(a, X, cas.limits, cas.p)
    u, theta_d, phi_d, limited = latched_command(z, zn, u, theta_d, phi_d, limited, cas.every)
    attitude_reference_into(z, ref, theta_d, phi_d, cas.wn, cas.zeta, cas.Ad, cas.Bd, att, zn)
    U[0] = u
    for j in range(1, 4):
        U[j] = 0.0
    return limited


def controller_work(cfg: tuple, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a second state to write into, 12 entries of scratch): a controller's `work` (the
    built-in controllers' allocation-free protocol, components.py)."""
    return z.copy(), np.empty(12)


def step_outputs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fresh (U, S, att, z' of n entries, work) for a controller's value-returning step around
    its step_into."""
    return np.empty(4), np.empty(6), np.empty((3, 3)), np.empty(n), np.empty(12)


def filter_at_rest(X_hat: np.ndarray, size: int) -> np.ndarray:
    """A controller state of size + LATCH entries: the command filter at rest on the estimated
    pitch and roll, zeros (a baseline's own memory, to `size`), then the position loop's latch
    (open: its counter is 0)."""
    z = np.zeros(size + LATCH)
    z[0:4] = command_filter_init(X_hat[8], X_hat[10])
    return z
