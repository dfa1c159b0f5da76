"""Second-order command filter for the desired pitch and roll angles.

The attitude law (eq. 23) needs thetad_d, thetadd_d, phid_d, phidd_d. Differentiating
theta_d (eq. 32) would need reference jerk and snap and the derivative of sign(S), so the
desired angles are passed through a critically damped (by default) linear filter

    c_dd = wn^2 (r - c) - 2 zeta wn c_d,

whose state (c, c_d) and c_dd are the attitude reference. It is discretised exactly for an
input held constant over the control step (zero-order hold), so the reference the attitude
law tracks is a true trajectory with exactly these derivatives.

Filter state: z = [theta_c, thetad_c, phi_c, phid_c].
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm


def command_filter_matrices(wn: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation (Ad, Bd) of one channel [c, c_d] with input r over step dt."""
    Ad, Bd = _zoh(float(wn), float(zeta), float(dt))
    return Ad.copy(), Bd.copy()


@lru_cache(maxsize=256)
def _zoh(wn: float, zeta: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    # an expm per flight otherwise, the same for every flight of a batch
    A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    B = np.array([0.0, wn * wn])
    M = np.zeros((3, 3))
    M[:2, :2] = A * dt
    M[:2, 2] = B * dt
    E = expm(M)
    return E[:2, :2].copy(), E[:2, 2].copy()


def command_filter_init(theta0: float, phi0: float) -> np.ndarray:
    """Filter state at rest on the given angles."""
    return np.array([theta0, 0.0, phi0, 0.0])


def command_filter_output(z: np.ndarray, r_theta: float, r_phi: float, wn: float,
                          zeta: float) -> np.ndarray:
    """Attitude references (2 x 3): rows theta, phi; columns value, first, second derivative."""
    out = np.empty((2, 3))
    command_filter_output_into(z, r_theta, r_phi, wn, zeta, out)
    return out


def command_filter_output_into(z: np.ndarray, r_theta: float, r_phi: float, wn: float,
                               zeta: float, out: np.ndarray) -> None:
    """`command_filter_output` written into out (2 x 3)."""
    out[0, 0], out[0, 1] = z[0], z[1]
    out[0, 2] = wn * wn * (r_theta - z[0]) - 2.0 * zeta * wn * z[1]
    out[1, 0], out[1, 1] = z[2], z[3]
    out[1, 2] = wn * wn * (r_phi - z[2]) - 2.0 * zeta * wn * z[3]


def command_filter_step(z: np.ndarray, r_theta: float, r_phi: float, Ad: np.ndarray,
                        Bd: np.ndarray) -> np.ndarray:
    """Advance the filter state by one control step with inputs held (returns a new array)."""
    zn = np.empty(4)
    command_filter_step_into(z, r_theta, r_phi, Ad, Bd, zn)
    return zn


def command_filter_step_into(z: np.ndarray, r_theta: float, r_phi: float, Ad: np.ndarray,
                             Bd: np.ndarray, zn: np.ndarray) -> None:
    """`command_filter_step` written into zn's first four entries (not z's)."""
    for j, r in ((0, r_theta), (2, r_phi)):  # written out: the same arithmetic compiled or not
        zn[j] = Ad[0, 0] * z[j] + Ad[0, 1] * z[j + 1] + Bd[0] * r
        zn[j + 1] = Ad[1, 0] * z[j] + Ad[1, 1] * z[j + 1] + Bd[1] * r
