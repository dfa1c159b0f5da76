"""Conversions between the eq. 12 state and the pose as other simulators hold it.

The attitude of the eq. 12 state is the paper's (psi, theta, phi); the rotation they describe is
R = Rz(psi) Ry(-theta) Rx(-phi) (body to world, rigid_body.rotation_matrix): the standard ZYX
rotation of the standard angles (psi, -theta, -phi), so that at small angles and zero yaw the
thrust direction R e3 is eq. 3's (-theta, phi, 1). Body rates are Omega = W(eta_s) eta_s_dot
(model.euler_rate_matrix) with eta_s = (psi, -theta, -phi). Quaternions are scalar-first
(w, x, y, z), unit norm, body to world. The ZYX angles are singular at a pitch of +-90 deg.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc.linalg import solve3
from quadsmc.model import euler_rate_matrix
from quadsmc.rigid_body import rotation_matrix


def _vec3(name: str, v: object) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected 3 finite numbers, got shape {a.shape}")
    return a


def angles_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """The paper's (psi, theta, phi) of a body-to-world rotation matrix."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError("R: expected a 3 x 3 rotation matrix")
    theta_s = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    phi_s = math.atan2(R[2, 1], R[2, 2])
    psi = math.atan2(R[1, 0], R[0, 0])
    return psi, -theta_s, -phi_s


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Body-to-world R of a unit quaternion (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (4,) or abs(np.linalg.norm(q) - 1.0) > 1e-9:
        raise ValueError("q: expected a unit quaternion (w, x, y, z)")
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = [tr, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(cands))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4])
    return q if q[0] >= 0 else -q


def state_from_pose(position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray,
                    body_rates: np.ndarray) -> np.ndarray:
    """The eq. 12 state from a world position [m], world velocity [m/s], attitude (a 3 x 3
    body-to-world R or a unit quaternion (w, x, y, z)) and body rates Omega [rad/s]."""
    p, v, om = _vec3("position", position), _vec3("velocity", velocity), _vec3("body_rates", body_rates)
    att = np.asarray(attitude, dtype=float)
    R = rotation_from_quaternion(att) if att.shape == (4,) else att
    psi, theta, phi = angles_from_rotation(R)
    eta_s = np.array([psi, -theta, -phi])
    rates_s = solve3(euler_rate_matrix(eta_s), om)
    X = np.empty(12)
    X[0:6:2], X[1:6:2] = p, v
    X[6], X[8], X[10] = psi, theta, phi
    X[7], X[9], X[11] = rates_s[0], -rates_s[1], -rates_s[2]
    return X


def pose_from_state(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, body-to-world R, body rates Omega) of an eq. 12 state."""
    X = np.asarray(X, dtype=float)
    if X.shape != (12,):
        raise ValueError(f"X: expected the 12 entries of eq. 12, got shape {X.shape}")
    eta_s = np.array([X[6], -X[8], -X[10]])
    rates_s = np.array([X[7], -X[9], -X[11]])
    return (X[0:6:2].copy(), X[1:6:2].copy(), rotation_matrix(X[6], X[8], X[10]),
            euler_rate_matrix(eta_s) @ rates_s)


def body_moments(U: np.ndarray, X: np.ndarray, inertia: np.ndarray) -> tuple[float, np.ndarray]:
    """(thrust [N], body moments M_b [N m]) that make a rigid body of principal inertia
    (Ixx, Iyy, Izz) [kg m^2] follow the normalised inputs U = [u, psidd, thetadd, phidd] at X:
    Omegadot = W etadd_s + Wdot etad_s, M_b = I Omegadot + Omega x I Omega (Euler's equation)."""
    from quadsmc.model import euler_rate_terms

    I = _vec3("inertia", inertia)
    eta_s = np.array([X[6], -X[8], -X[10]])
    rates_s = np.array([X[7], -X[9], -X[11]])
    om, wd = euler_rate_terms(eta_s, rates_s)
    acc_s = np.array([U[1], -U[2], -U[3]])
    omd = euler_rate_matrix(eta_s) @ acc_s + wd
    return float(U[0]), I * omd + np.cross(om, I * om)


def inputs_from_body_moments(u: float, M_b: np.ndarray, X: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Inverse of `body_moments`: U for thrust u [N] and body moments M_b [N m] at X."""
    from quadsmc.model import euler_rate_terms

    I = _vec3("inertia", inertia)
    eta_s = np.array([X[6], -X[8], -X[10]])
    rates_s = np.array([X[7], -X[9], -X[11]])
    om, wd = euler_rate_terms(eta_s, rates_s)
    omd = (_vec3("M_b", M_b) - np.cross(om, I * om)) / I
    acc_s = solve3(euler_rate_matrix(eta_s), omd - wd)
    return np.array([u, acc_s[0], -acc_s[1], -acc_s[2]])
