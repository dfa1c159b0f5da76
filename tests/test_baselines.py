"""The baseline controllers: equilibrium, linearised poles against their design rule, tracking.

The poles are read off the components' own step functions by finite differences (not from
the gain formulas), and compared with the poles the fair rule asks for (fair.smc_poles).
"""

import numpy as np
import pytest
from conftest import central_jacobian

import quadsmc
from quadsmc.components import BuildContext, build_component
from quadsmc.control.cascade import LATCH
from quadsmc.control.fair import INTEGRATOR_RATIO, smc_poles
from quadsmc.control.lqr import CHAINS, hover_linearisation, matched_weights, output_weights
from quadsmc.control.smc import SMCSpec
from quadsmc.engine import simulate_fast
from quadsmc.scenario import load_scenario

KINDS = ["pid", "lqr", "backstepping", "fl", "sta", "se3", "smc"]
HOVER_REF = np.zeros((4, 5))


def built(kind: str, p: np.ndarray, dt: float = 1e-3, **settings):
    sc = load_scenario("paper", [f"controller={{kind='{kind}'}}"])
    spec = type(sc.controller).model_validate({"kind": kind, **settings})
    ctx = BuildContext(p, dt, dt, dt, np.array([0, 2, 4, 6, 8, 10]), np.zeros(12), sc)
    return build_component("controller", spec, ctx)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.slow
def test_hover_is_an_equilibrium(kind, p):
    c = built(kind, p)
    X = np.zeros(12)
    z = c.init(c.cfg, X)
    U, S, att, z1, limited = c.step(c.cfg, z, 0.0, X, HOVER_REF, np.zeros(6))
    np.testing.assert_allclose(U, [p[0] * p[2], 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(S, 0.0, atol=1e-12)
    # all but the position loop's latch stays put; the latch takes the step's command
    np.testing.assert_allclose(z1[:-(LATCH - 1)], z[:-(LATCH - 1)], atol=1e-12)
    U2, _, _, z2, _ = c.step(c.cfg, z1, 0.0, X, HOVER_REF, np.zeros(6))
    np.testing.assert_allclose(z2, z1, atol=1e-12)  # and from then on the whole state stays put
    np.testing.assert_allclose(U2, U, atol=1e-12)
    assert not limited


def _channel_matrix(c, X_index: int, U_index: int, gain: float) -> np.ndarray:
    """d(second derivative)/d(value, rate) of one channel at hover, from the step function."""

    def u_of(v):
        X = np.zeros(12)
        X[X_index], X[X_index + 1] = v
        z = c.init(c.cfg, np.zeros(12))
        return c.step(c.cfg, z, 0.0, X, HOVER_REF, np.zeros(6))[0][U_index:U_index + 1]

    J = central_jacobian(u_of, np.zeros(2)) / gain
    return np.array([[0.0, 1.0], J[0]])


@pytest.mark.parametrize("kind", ["fl", "backstepping", "se3"])
def test_second_order_laws_place_the_smc_poles(kind, p):
    c = built(kind, p)
    poles = smc_poles(SMCSpec())
    # z channel through the thrust (u = m (a_z + g) at hover), theta channel through tau_theta
    for X_index, U_index, gain, ch in ((4, 0, p[0], 2), (8, 2, 1.0, 4)):
        ev = np.sort(np.linalg.eigvals(_channel_matrix(c, X_index, U_index, gain)).real)
        np.testing.assert_allclose(ev, np.sort(-poles[ch]), rtol=1e-6)


def test_pid_places_the_smc_poles_and_an_integrator_pole(p):
    dt = 1e-3
    c = built("pid", p, dt)
    poles = smc_poles(SMCSpec())
    for X_index, U_index, gain, ch, zi in ((4, 0, p[0], 2, 6), (8, 2, 1.0, 4, 8)):
        def out(v, X_index=X_index, U_index=U_index, gain=gain, zi=zi):
            X = np.zeros(12)
            X[X_index], X[X_index + 1] = v[0], v[1]
            z = c.init(c.cfg, np.zeros(12))
            z[zi] = v[2]
            U, _, _, z1, _ = c.step(c.cfg, z, 0.0, X, HOVER_REF, np.zeros(6))
            return np.array([U[U_index] / gain, (z1[zi] - z[zi]) / dt])

        J = central_jacobian(out, np.zeros(3))
        M = np.array([[0.0, 1.0, 0.0], J[0], J[1]])  # (e, ed, I): edd = a, Idot = ev
        ev = np.sort(np.linalg.eigvals(M).real)
        want = np.sort([-poles[ch, 0], -poles[ch, 1], -INTEGRATOR_RATIO * poles[ch].min()])
        np.testing.assert_allclose(ev, want, rtol=1e-5)


@pytest.mark.slow
def test_lqr_poles_are_the_riccati_eigenvalues_and_match_the_smc(p):
    c = built("lqr", p)
    A, B = hover_linearisation(p)
    K = -central_jacobian(lambda X: c.step(c.cfg, np.zeros(1), 0.0, X, HOVER_REF, np.zeros(6))[0],
                          np.zeros(12))
    np.testing.assert_allclose(K, c.cfg.K, atol=1e-6)
    closed = np.linalg.eigvals(A - B @ K)
    R = np.diag(matched_weights(p, smc_poles(SMCSpec())))
    Ham = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-output_weights(), -A.T]])
    hev = np.linalg.eigvals(Ham)
    stable = list(hev[hev.real < 0])
    assert len(stable) == 12
    for ev in closed:  # the same multiset: match each to its nearest, without replacement
        j = int(np.argmin(np.abs(np.array(stable) - ev)))
        assert abs(stable.pop(j) - ev) < 1e-6
    poles = smc_poles(SMCSpec())
    for states, _, channel in CHAINS:
        idx = np.array(states)
        slowest = -np.max(np.linalg.eigvals((A - B @ K)[np.ix_(idx, idx)]).real)
        assert slowest == pytest.approx(poles[channel].min(), rel=1e-6)


@pytest.mark.parametrize("kind", ["pid", "lqr", "backstepping", "fl", "sta", "se3"])
@pytest.mark.slow
def test_baseline_tracks_the_helix_with_the_true_state(kind):
    sc = load_scenario("paper", [f"controller={{kind='{kind}'}}", "estimator.kind='true_state'"])
    m = simulate_fast(sc).metrics
    assert not m["failed"]
    assert m["position_rmse_m"] < 0.02, m["position_rmse_m"]


@pytest.mark.slow
def test_super_twisting_reaches_the_surface_in_finite_time():
    # nominal model, true state, no disturbance: on the directly actuated channels (z, psi,
    # theta, phi) S reaches a band of the discretisation's size (dt = 1 ms) and stays there
    base = ["estimator.kind='true_state'", "disturbances=[]", "simulation.duration=6",
            "metrics.settle_time=1"]
    sta = simulate_fast(load_scenario("paper", [*base, "controller={kind='sta'}"]))
    assert not sta.metrics["failed"]
    S, t = np.abs(sta.S), sta.t
    for ch in (2, 3, 4, 5):
        above = np.nonzero(S[:, ch] > 1e-2)[0]
        t_reach = t[above[-1]] if above.size else 0.0
        assert t_reach < 1.0, (ch, t_reach)
        assert np.max(S[t > 3.0, ch]) < 1e-2
    # Sdot: zero to the same order once there (finite-time reaching of S = Sdot = 0, up to dt)
    dS = np.abs(np.diff(sta.S[t > 3.0][:, [2, 3]], axis=0)) / 1e-3
    assert np.median(dS) < 1e-2


@pytest.mark.slow
def test_super_twisting_chatters_less_than_the_sat_smc_with_the_ekf():
    # the paper scenario on its nominal plant, EKF in the loop: thrust total variation below sat's
    sta = simulate_fast(load_scenario("paper", ["controller={kind='sta'}"])).metrics
    sat = simulate_fast(load_scenario("paper")).metrics
    assert not sta["failed"]
    assert sta["thrust_total_variation_N_per_s"] < sat["thrust_total_variation_N_per_s"]
    assert sta["position_rmse_m"] < 1.2 * sat["position_rmse_m"]


def test_explicit_gains_override_the_rule(p):
    c = built("fl", p, kp=(1.0,) * 6, kd=(2.0,) * 6)
    np.testing.assert_array_equal(c.cfg.kp, np.ones(6))
    M = _channel_matrix(c, 4, 0, p[0])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(M).real), [-1.0, -1.0], atol=1e-4)


def test_unknown_controller_kind_lists_the_kinds():
    with pytest.raises(quadsmc.ScenarioError) as e:
        load_scenario("paper", ["controller={kind='bang'}"])
    msg = str(e.value)
    assert msg.startswith("controller.kind: unknown kind")
    for kind in KINDS:
        assert kind in msg
    assert "\n" not in msg


def test_se3_attitude_error_is_lees_on_large_rotations():
    # e_R = vee(Rd^T R - R^T Rd) / 2 against scipy's rotations: |e_R| = sin(angle) along the axis
    from scipy.spatial.transform import Rotation

    from quadsmc.control.se3 import attitude_error, desired_rotation

    rng = np.random.default_rng(3)
    for _ in range(20):
        Rd = Rotation.random(random_state=rng)
        rel = Rotation.from_rotvec(rng.uniform(-1.2, 1.2, 3))
        eR = attitude_error(Rd.as_matrix(), (Rd * rel).as_matrix())
        v = rel.as_rotvec()
        np.testing.assert_allclose(eR, np.sin(np.linalg.norm(v)) * v / np.linalg.norm(v), atol=1e-12)
    # R_d's third column is the thrust direction, its first the heading's projection
    F = np.array([0.3, -0.4, 5.0])
    Rd = desired_rotation(F, 0.7)
    np.testing.assert_allclose(Rd @ Rd.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(Rd[:, 2], F / np.linalg.norm(F), atol=1e-14)
    b1c = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    proj = b1c - (b1c @ Rd[:, 2]) * Rd[:, 2]
    np.testing.assert_allclose(Rd[:, 0], proj / np.linalg.norm(proj), atol=1e-14)
    assert np.linalg.det(Rd) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize("yaw", [0.0, 1.0, 2.5])
def test_se3_gets_the_commanded_horizontal_acceleration_on_either_thrust_model(yaw, p):
    # at a yaw psi, the tilt the law commands must push the plant the way the position loop
    # asks: on the yaw-blind paper plant as on the rigid body (model.thrust_axis)
    from quadsmc.model import thrust_axis

    for rotated in (False, True):
        c = built("se3", p, match={"yaw_compensation": rotated})
        X = np.zeros(12)
        X[0] = -0.01  # 1 cm behind in x: the law asks for +x acceleration
        ref = np.zeros((4, 5))
        ref[3, 0] = yaw
        X[6] = yaw
        U, _, att, _, _ = c.step(c.cfg, c.init(c.cfg, X), 0.0, X, ref, np.zeros(6))
        Xd = X.copy()
        Xd[6], Xd[8], Xd[10] = att[0, 0], att[1, 0], att[2, 0]
        # at the attitude it asks for, the thrust it asks for gives the acceleration wanted
        U = c.step(c.cfg, c.init(c.cfg, Xd), 0.0, Xd, ref, np.zeros(6))[0]
        a = np.array(thrust_axis(Xd, rotated)) * U[0] / p[0] - [0.0, 0.0, p[2]]
        np.testing.assert_allclose(a, [c.cfg.kx[0] * 0.01, 0.0, 0.0], atol=1e-9)
