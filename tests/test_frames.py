"""frames.py against scipy's rotations and the rigid-body plant's own dynamics."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadsmc.frames import (
    body_moments,
    inputs_from_body_moments,
    pose_from_state,
    quaternion_from_rotation,
    rotation_from_quaternion,
    state_from_pose,
)
from quadsmc.params import P_IXX, P_IYY, P_IZZ, P_JR, P_KR, P_KT, P_TAU_M, QuadParams
from quadsmc.plant import PlantSpec
from quadsmc.rigid_body import rigid_body_derivative, rotation_matrix


def random_X(rng):
    X = rng.normal(size=12)
    X[6] = rng.uniform(-3, 3)
    X[8], X[10] = rng.uniform(-1.2, 1.2, 2)
    return X


def test_rotation_is_scipys_zyx_of_the_standard_angles(rng):
    for _ in range(50):
        psi, theta, phi = rng.uniform(-3, 3), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)
        want = Rotation.from_euler("ZYX", [psi, -theta, -phi]).as_matrix()
        np.testing.assert_allclose(rotation_matrix(psi, theta, phi), want, atol=1e-14)


def test_quaternions_agree_with_scipy_and_round_trip(rng):
    for _ in range(50):
        r = Rotation.random(random_state=int(rng.integers(1 << 31)))
        xyzw = r.as_quat()
        q = np.array([xyzw[3], *xyzw[:3]])
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(rotation_from_quaternion(q), r.as_matrix(), atol=1e-14)
        np.testing.assert_allclose(quaternion_from_rotation(r.as_matrix()), q, atol=1e-12)


def test_state_and_pose_round_trip_and_body_rates_are_RT_Rdot(rng):
    for _ in range(50):
        X = random_X(rng)
        p, v, R, om = pose_from_state(X)
        np.testing.assert_allclose(state_from_pose(p, v, R, om), X, atol=1e-10)
        np.testing.assert_allclose(state_from_pose(p, v, quaternion_from_rotation(R), om), X, atol=1e-10)
        # Omega^ = R^T Rdot, Rdot by central differences along the Euler rates
        h = 1e-6
        Xp, Xm = X.copy(), X.copy()
        for i in (6, 8, 10):
            Xp[i] += h * X[i + 1]
            Xm[i] -= h * X[i + 1]
        Rd = (rotation_matrix(Xp[6], Xp[8], Xp[10]) - rotation_matrix(Xm[6], Xm[8], Xm[10])) / (2 * h)
        Om = R.T @ Rd
        np.testing.assert_allclose([Om[2, 1], Om[0, 2], Om[1, 0]], om, atol=1e-7)


def test_body_moments_make_the_rigid_body_follow_U(rng):
    # the rigid body's own derivative, rotors off (no rotor torques or gyroscopics, no drag):
    # the body moments applied as its external torque give etadd = U exactly
    pp = PlantSpec().vector(QuadParams())
    pp[P_TAU_M] = pp[P_JR] = pp[P_KR] = pp[P_KT] = 0.0
    inertia = pp[[P_IXX, P_IYY, P_IZZ]]
    for _ in range(30):
        X = random_X(rng)
        U = rng.normal(size=4)
        u, M = body_moments(U, X, inertia)
        np.testing.assert_allclose(inputs_from_body_moments(u, M, X, inertia), U, atol=1e-10)
        s = np.concatenate([X, np.zeros(4)])
        tau_ext = np.array([M[2], -M[1], -M[0]])  # its generalised-torque convention
        sd = rigid_body_derivative(s, np.zeros(4), pp, np.zeros(3), tau_ext, np.zeros(3))
        np.testing.assert_allclose(sd[[7, 9, 11]], U[1:4], atol=1e-9)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="position"):
        state_from_pose([0, 0], [0, 0, 0], np.eye(3), [0, 0, 0])
    with pytest.raises(ValueError, match="quaternion"):
        state_from_pose([0, 0, 0], [0, 0, 0], [1, 1, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="rotation"):
        state_from_pose([0, 0, 0], [0, 0, 0], 2 * np.eye(3), [0, 0, 0])
