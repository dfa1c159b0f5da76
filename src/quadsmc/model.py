"""The quadrotor model of the paper (eq. 3 / 14), its Jacobians and an RK4 step.

State (eq. 12): X = [x, xd, y, yd, z, zd, psi, psid, theta, thetad, phi, phid].
Input:          U = [u, tau_psi, tau_theta, tau_phi]: total thrust [N] and the normalised
                angular accelerations of eq. 9-11 [rad/s^2].
z points up; gravity acts along -z.

Every function here is pure, works on flat float64 arrays, and is written in the subset of
Python that numba compiles, so one source serves the API, the loop and a compiled engine.
The disturbance D = [ax, ay, az, a_psi, a_theta, a_phi] is an additive generalised
acceleration (external force / m, external torque / principal inertia), see disturbances.py.
"""

from __future__ import annotations

import math

import numpy as np

from quadsmc.linalg import add_into, plus_scaled_into, rk4_combine_into, scaled_into
from quadsmc.params import P_G, P_IXX, P_IYY, P_IZZ, P_M

N_STATE = 12
N_INPUT = 4

# Indices into X (eq. 12) and U.
X_X, X_XD, X_Y, X_YD, X_Z, X_ZD, X_PSI, X_PSID, X_THETA, X_THETAD, X_PHI, X_PHID = range(12)
U_THRUST, U_TAU_PSI, U_TAU_THETA, U_TAU_PHI = range(4)

STATE_NAMES = ("x", "xd", "y", "yd", "z", "zd", "psi", "psid", "theta", "thetad", "phi", "phid")
STATE_UNITS = ("m", "m/s", "m", "m/s", "m", "m/s", "rad", "rad/s", "rad", "rad/s", "rad", "rad/s")
INPUT_NAMES = ("u", "tau_psi", "tau_theta", "tau_phi")
INPUT_UNITS = ("N", "rad/s^2", "rad/s^2", "rad/s^2")


def thrust_axis(X: np.ndarray, rotated: bool) -> tuple[float, float, float]:
    """Direction of the thrust in the world frame, per unit thrust.

    rotated False (eq. 3 / 14): (-sin theta, cos theta sin phi, cos theta cos phi), which
    ignores yaw. rotated True (not in the paper): the third column of the rigid-body plant's
    R = Rz(psi) Ry(-theta) Rx(-phi) (rigid_body.rotation_matrix), so yaw turns the thrust's
    horizontal part; at psi = 0 the two agree to first order in theta and phi.
    """
    st, ct = math.sin(X[X_THETA]), math.cos(X[X_THETA])
    sp, cp = math.sin(X[X_PHI]), math.cos(X[X_PHI])
    if not rotated:
        return -st, ct * sp, ct * cp
    ss, cs = math.sin(X[X_PSI]), math.cos(X[X_PSI])
    return -cs * st * cp - ss * sp, -ss * st * cp + cs * sp, ct * cp


def thrust_axis_partials(X: np.ndarray, rotated: bool) -> tuple[float, float, float, float, float,
                                                                 float, float, float, float]:
    """d thrust_axis / d (psi, theta, phi), row by row: (ax_psi, ax_theta, ax_phi, ay_psi, ...)."""
    st, ct = math.sin(X[X_THETA]), math.cos(X[X_THETA])
    sp, cp = math.sin(X[X_PHI]), math.cos(X[X_PHI])
    if not rotated:
        return 0.0, -ct, 0.0, 0.0, -st * sp, ct * cp, 0.0, -st * cp, -ct * sp
    ss, cs = math.sin(X[X_PSI]), math.cos(X[X_PSI])
    ax, ay = -cs * st * cp - ss * sp, -ss * st * cp + cs * sp
    return (-ay, -cs * ct * cp, cs * st * sp - ss * cp,
            ax, -ss * ct * cp, ss * st * sp + cs * cp,
            0.0, -st * cp, -ct * sp)


def f(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray, rotated: bool = False) -> np.ndarray:
    """Xdot = f(X, U) + D: the state equations (14), from eq. 3 and 11 (`f_into`)."""
    Xd = np.empty(N_STATE)
    f_into(X, U, p, D, rotated, Xd)
    return Xd


def f_into(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray, rotated: bool,
           Xd: np.ndarray) -> None:
    """`f` written into Xd (12; not X itself).

    m xdd = -u sin(theta), m ydd = u cos(theta) sin(phi), m zdd = u cos(theta) cos(phi) - m g,
    psidd = tau_psi, thetadd = tau_theta, phidd = tau_phi.
    With `rotated`, the thrust acts along `thrust_axis(X, True)` instead (not in the paper).
    """
    m = p[P_M]
    u = U[U_THRUST]
    ax, ay, az = thrust_axis(X, rotated)
    Xd[X_X] = X[X_XD]
    Xd[X_XD] = u * ax / m + D[0]
    Xd[X_Y] = X[X_YD]
    Xd[X_YD] = u * ay / m + D[1]
    Xd[X_Z] = X[X_ZD]
    Xd[X_ZD] = u * az / m - p[P_G] + D[2]
    Xd[X_PSI] = X[X_PSID]
    Xd[X_PSID] = U[U_TAU_PSI] + D[3]
    Xd[X_THETA] = X[X_THETAD]
    Xd[X_THETAD] = U[U_TAU_THETA] + D[4]
    Xd[X_PHI] = X[X_PHID]
    Xd[X_PHID] = U[U_TAU_PHI] + D[5]


def dfdX(X: np.ndarray, U: np.ndarray, p: np.ndarray, rotated: bool = False) -> np.ndarray:
    """Analytic Jacobian d f / d X of eq. 14 (12 x 12); D is additive and drops out."""
    return dfdX_matmul(X, U, p, np.eye(N_STATE), rotated)


def dfdU(X: np.ndarray, U: np.ndarray, p: np.ndarray, rotated: bool = False) -> np.ndarray:
    """Analytic Jacobian d f / d U of eq. 14 (12 x 4)."""
    m = p[P_M]
    ax, ay, az = thrust_axis(X, rotated)
    B = np.zeros((N_STATE, N_INPUT))
    B[X_XD, U_THRUST] = ax / m
    B[X_YD, U_THRUST] = ay / m
    B[X_ZD, U_THRUST] = az / m
    B[X_PSID, U_TAU_PSI] = 1.0
    B[X_THETAD, U_TAU_THETA] = 1.0
    B[X_PHID, U_TAU_PHI] = 1.0
    return B


def rk4_step(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray, h: float,
             rotated: bool = False) -> np.ndarray:
    """One classical fourth-order Runge-Kutta step of eq. 14, U and D held over the step
    (`rk4_step_into`)."""
    out = np.empty(N_STATE)
    rk4_step_into(X, U, p, D, h, rotated, out, np.empty((4, N_STATE)))
    return out


def rk4_step_into(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray, h: float,
                  rotated: bool, out: np.ndarray, kv: np.ndarray) -> None:
    """`rk4_step` written into out (12; not X), with kv (4, 12) as scratch for the stages'
    derivatives. out holds each stage's state on the way, so no other scratch is needed:

        k1 = f(X), k2 = f(X + h/2 k1), k3 = f(X + h/2 k2), k4 = f(X + h k3),
        X+ = X + h/6 (k1 + 2 k2 + 2 k3 + k4)
    """
    k1, k2, k3, k4 = kv[0], kv[1], kv[2], kv[3]
    hh = 0.5 * h
    f_into(X, U, p, D, rotated, k1)
    plus_scaled_into(X, hh, k1, out)
    f_into(out, U, p, D, rotated, k2)
    plus_scaled_into(X, hh, k2, out)
    f_into(out, U, p, D, rotated, k3)
    plus_scaled_into(X, h, k3, out)
    f_into(out, U, p, D, rotated, k4)
    rk4_combine_into(X, h / 6.0, k1, k2, k3, k4, out)


def dfdX_matmul(X: np.ndarray, U: np.ndarray, p: np.ndarray, M: np.ndarray,
                rotated: bool = False) -> np.ndarray:
    """dfdX(X, U, p) @ M, using the Jacobian's structure (at most 15 non-zeros) instead of a
    dense product (`dfdX_matmul_into`)."""
    out = np.empty((N_STATE, M.shape[1]))
    dfdX_matmul_into(X, U, p, M, rotated, out)
    return out


def dfdX_matmul_into(X: np.ndarray, U: np.ndarray, p: np.ndarray, M: np.ndarray, rotated: bool,
                     out: np.ndarray) -> None:
    """`dfdX_matmul` written into out (12 x M's columns; not M)."""
    g = U[U_THRUST] / p[P_M]
    a1s, a1t, a1p, a3s, a3t, a3p, a5s, a5t, a5p = thrust_axis_partials(X, rotated)
    for c in range(M.shape[1]):
        ms, mt, mp = g * M[X_PSI, c], g * M[X_THETA, c], g * M[X_PHI, c]
        for i in range(0, N_STATE, 2):
            out[i, c] = M[i + 1, c]
        out[X_XD, c] = a1s * ms + a1t * mt + a1p * mp
        out[X_YD, c] = a3s * ms + a3t * mt + a3p * mp
        out[X_ZD, c] = a5s * ms + a5t * mt + a5p * mp
        out[X_PSID, c] = 0.0
        out[X_THETAD, c] = 0.0
        out[X_PHID, c] = 0.0


def jacobian_work(n_cols: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scratch for `rk4_step_jacobian_into` and `rk4_step_jacobian_D_into`: (kv (4, 12),
    km (5, 12, 12) whose first matrix is the identity and stays so, kd (4, 12, n_cols) whose
    first is E, D's injection into the rate rows, and stays so)."""
    km = np.zeros((5, N_STATE, N_STATE))
    for i in range(N_STATE):
        km[0, i, i] = 1.0
    kd = np.zeros((4, N_STATE, n_cols))
    for i in range(min(n_cols, 6)):
        kd[0, 2 * i + 1, i] = 1.0
    return np.empty((4, N_STATE)), km, kd


def rk4_step_jacobian(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray, h: float,
                      rotated: bool = False) -> np.ndarray:
    """Exact Jacobian d rk4_step / d X of the discrete map (`rk4_step_jacobian_into`)."""
    out = np.empty((N_STATE, N_STATE))
    kv, km, _ = jacobian_work(0)
    rk4_step_jacobian_into(X, U, p, D, h, rotated, out, kv, km)
    return out


def rk4_step_jacobian_into(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray, h: float,
                           rotated: bool, out: np.ndarray, kv: np.ndarray, km: np.ndarray,
                           x_out: np.ndarray | None = None) -> None:
    """d rk4_step / d X written into out (12 x 12), by the chain rule through the stages:

        J1 = A(X), J2 = A(X2) (I + h/2 J1), J3 = A(X3) (I + h/2 J2), J4 = A(X4) (I + h J3),
        F = I + h/6 (J1 + 2 J2 + 2 J3 + J4),   A = d f / d X at each stage's state.

    This is the F of eq. 16 done right (paper-notes, eq. 18 misprint): the Jacobian of the
    *discrete* map that the filter actually propagates, not of the continuous model.
    kv, km: `jacobian_work`'s scratch (km[0] the identity). With x_out (12; not X), the step
    itself is written there too, from the same stages: `rk4_step_into`'s operations (its k4
    taken in x_out), so the filter's predict evaluates them once.
    """
    k1, k2, k3, Xs = kv[0], kv[1], kv[2], kv[3]
    eye, J1, J2, J3, M = km[0], km[1], km[2], km[3], km[4]
    hh = 0.5 * h
    f_into(X, U, p, D, rotated, k1)
    dfdX_matmul_into(X, U, p, eye, rotated, J1)
    plus_scaled_into(X, hh, k1, Xs)
    f_into(Xs, U, p, D, rotated, k2)
    plus_scaled_into(eye, hh, J1, M)
    dfdX_matmul_into(Xs, U, p, M, rotated, J2)
    plus_scaled_into(X, hh, k2, Xs)
    f_into(Xs, U, p, D, rotated, k3)
    plus_scaled_into(eye, hh, J2, M)
    dfdX_matmul_into(Xs, U, p, M, rotated, J3)
    plus_scaled_into(X, h, k3, Xs)
    if x_out is not None:
        f_into(Xs, U, p, D, rotated, x_out)  # k4
        rk4_combine_into(X, h / 6.0, k1, k2, k3, x_out, x_out)
    plus_scaled_into(eye, h, J3, M)
    dfdX_matmul_into(Xs, U, p, M, rotated, out)  # J4, combined in place
    rk4_combine_into(eye, h / 6.0, J1, J2, J3, out, out)


def rk4_step_jacobian_D(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray,
                        h: float, rotated: bool = False) -> np.ndarray:
    """Exact Jacobian d rk4_step / d D (12 x 6) of the discrete map (`rk4_step_jacobian_D_into`)."""
    out = np.empty((N_STATE, 6))
    kv, _, kd = jacobian_work(6)
    rk4_step_jacobian_D_into(X, U, p, D, h, rotated, out, kv, kd)
    return out


def rk4_step_jacobian_D_into(X: np.ndarray, U: np.ndarray, p: np.ndarray, D: np.ndarray,
                             h: float, rotated: bool, out: np.ndarray, kv: np.ndarray,
                             kd: np.ndarray) -> None:
    """d rk4_step / d D (12 x 6) written into out: the additive disturbance D enters eq. 14 on
    the rate rows (xd, yd, zd, psid, thetad, phid), E = d f / d D, and through the stages

        G1 = E, G2 = A(X2) h/2 G1 + E, G3 = A(X3) h/2 G2 + E, G4 = A(X4) h G3 + E,
        d X+ / d D = h/6 (G1 + 2 G2 + 2 G3 + G4).

    kv, kd: `jacobian_work(6)`'s scratch (kd[0] is E).
    """
    k1, k2, k3, Xs = kv[0], kv[1], kv[2], kv[3]
    E, G2, G3, M = kd[0], kd[1], kd[2], kd[3]
    hh = 0.5 * h
    f_into(X, U, p, D, rotated, k1)
    plus_scaled_into(X, hh, k1, Xs)
    f_into(Xs, U, p, D, rotated, k2)
    scaled_into(hh, E, M)
    dfdX_matmul_into(Xs, U, p, M, rotated, G2)
    add_into(G2, E, G2)
    plus_scaled_into(X, hh, k2, Xs)
    scaled_into(hh, G2, M)
    dfdX_matmul_into(Xs, U, p, M, rotated, G3)
    add_into(G3, E, G3)
    f_into(Xs, U, p, D, rotated, k3)
    plus_scaled_into(X, h, k3, Xs)
    scaled_into(h, G3, M)
    dfdX_matmul_into(Xs, U, p, M, rotated, out)
    add_into(out, E, out)  # G4
    rk4_combine_into(None, h / 6.0, E, G2, G3, out, out)


def euler_rate_matrix(eta: np.ndarray) -> np.ndarray:
    """W(eta) with body rates Omega = W(eta) eta_dot, eta = (psi, theta, phi) (ZYX Euler angles).

    eq. 2 prints eta = (phi, psi, theta); the order used throughout is (psi, theta, phi),
    matching eq. 1 and 12 (paper-notes, eq. 2 misprint). (`euler_rate_matrix_entries`)
    """
    W = np.empty((3, 3))
    (W[0, 0], W[0, 1], W[0, 2], W[1, 0], W[1, 1], W[1, 2],
     W[2, 0], W[2, 1], W[2, 2]) = euler_rate_matrix_entries(eta[1], eta[2])
    return W


def euler_rate_matrix_entries(theta: float, phi: float) -> tuple[float, ...]:
    """W(eta) row by row (9 values; it depends on theta and phi only)."""
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    return -st, 0.0, 1.0, ct * sp, cp, 0.0, ct * cp, -sp, 0.0


def inertia_matrix(eta: np.ndarray, p: np.ndarray) -> np.ndarray:
    """J(eta) = W^T I W of eq. 8, the inertia matrix in Euler-angle coordinates (`inertia_entries`)."""
    J = np.empty((3, 3))
    (J[0, 0], J[0, 1], J[0, 2], J[1, 0], J[1, 1], J[1, 2],
     J[2, 0], J[2, 1], J[2, 2]) = inertia_entries(eta[1], eta[2], p)
    return J


def inertia_entries(theta: float, phi: float, p: np.ndarray) -> tuple[float, ...]:
    """J(eta) of eq. 8 row by row (9 values; J depends on theta and phi only), in closed form:

    J = [[Ixx s_th^2 + Iyy c_th^2 s_ph^2 + Izz c_th^2 c_ph^2, (Iyy - Izz) c_th s_ph c_ph, -Ixx s_th],
         [(Iyy - Izz) c_th s_ph c_ph, Iyy c_ph^2 + Izz s_ph^2, 0],
         [-Ixx s_th, 0, Ixx]]
    """
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    Ix, Iy, Iz = p[P_IXX], p[P_IYY], p[P_IZZ]
    j00 = Ix * st * st + Iy * ct * ct * sp * sp + Iz * ct * ct * cp * cp
    j01 = (Iy - Iz) * ct * sp * cp
    j02 = -Ix * st
    j11 = Iy * cp * cp + Iz * sp * sp
    return j00, j01, j02, j01, j11, 0.0, j02, 0.0, Ix


def euler_rate_terms(eta: np.ndarray, etad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body rates Omega = W(eta) etad and Wdot(eta, etad) etad, in closed form (eta = (psi, theta, phi))
    (`euler_rate_entries`)."""
    om = np.empty(3)
    a = np.empty(3)
    om[0], om[1], om[2], a[0], a[1], a[2] = euler_rate_entries(eta[1], eta[2], etad[0], etad[1],
                                                               etad[2])
    return om, a


def euler_rate_entries(theta: float, phi: float, psd: float, thd: float, phd: float
                       ) -> tuple[float, float, float, float, float, float]:
    """(Omega, Wdot etad) of `euler_rate_terms` as six values, from theta, phi and the rates."""
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    om0 = -st * psd + phd
    om1 = ct * sp * psd + cp * thd
    om2 = ct * cp * psd - sp * thd
    a0 = -ct * thd * psd
    a1 = (-st * sp * thd + ct * cp * phd) * psd - sp * phd * thd
    a2 = (-st * cp * thd - ct * sp * phd) * psd - cp * phd * thd
    return om0, om1, om2, a0, a1, a2


def coriolis_vector(eta: np.ndarray, etad: np.ndarray, p: np.ndarray) -> np.ndarray:
    """C(eta, etad) etad of eq. 8, in closed form (`coriolis_entries`)."""
    c = np.empty(3)
    c[0], c[1], c[2] = coriolis_entries(eta[1], eta[2], etad[0], etad[1], etad[2], p)
    return c


def coriolis_entries(theta: float, phi: float, psd: float, thd: float, phd: float,
                     p: np.ndarray) -> tuple[float, float, float]:
    """C(eta, etad) etad of eq. 8 as three values.

    From the body-frame Euler equations I Omega_dot + Omega x I Omega = tau_b with
    Omega = W etad and the generalised torque tau = W^T tau_b:
    tau = J etadd + W^T (I Wdot etad + Omega x I Omega), so
    C etad = W^T (I Wdot etad + Omega x I Omega).
    """
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(phi), math.cos(phi)
    Ix, Iy, Iz = p[P_IXX], p[P_IYY], p[P_IZZ]
    wx, wy, wz, a0, a1, a2 = euler_rate_entries(theta, phi, psd, thd, phd)
    # b = I Wdot etad + Omega x I Omega
    bx = Ix * a0 + (Iz - Iy) * wy * wz
    by = Iy * a1 + (Ix - Iz) * wz * wx
    bz = Iz * a2 + (Iy - Ix) * wx * wy
    return -st * bx + ct * sp * by + ct * cp * bz, cp * by - sp * bz, bx


def white_accel_covariance(density: np.ndarray, h: float) -> np.ndarray:
    """Discrete covariance (12 x 12) of continuous white acceleration noise over a step h.

    Each (value, rate) pair of eq. 12 is a double integrator driven by white acceleration of
    density sigma_i (i = x, y, z, psi, theta, phi): Q_i = sigma_i^2 [[h^3/3, h^2/2], [h^2/2, h]].
    The same model serves the EKF's Q and the process noise injected into the plant.
    """
    Q = np.zeros((N_STATE, N_STATE))
    for i in range(6):
        s2 = density[i] * density[i]
        Q[2 * i, 2 * i] = s2 * h**3 / 3.0
        Q[2 * i, 2 * i + 1] = Q[2 * i + 1, 2 * i] = s2 * h * h / 2.0
        Q[2 * i + 1, 2 * i + 1] = s2 * h
    return Q
