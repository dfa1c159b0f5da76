"""references.py: each derivative is the time derivative of the one before (finite differences),
plus closed-form spot values."""

import math

import numpy as np
import pytest

from quadsmc.references import (
    Circle,
    Climb,
    Helix,
    Hover,
    Lemniscate,
    Step,
    Waypoints,
    YawConstant,
    YawRamp,
    YawSinusoid,
    reference,
)

SPECS = [Hover(), Step(), Waypoints(), Climb(), Circle(), Helix(), Lemniscate()]
YAWS = [YawConstant(value=0.3), YawRamp(), YawSinusoid()]


def ref(spec, yaw, t):
    pk, pp = spec.encode()
    yk, yp = yaw.encode()
    return reference(t, pk, pp, yk, yp)


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.kind)
@pytest.mark.parametrize("yaw", YAWS, ids=lambda s: s.kind)
def test_derivative_chain(spec, yaw):
    h = 1e-5
    for t in [0.37, 1.9, 2.6, 5.3, 7.1, 11.7]:
        R = ref(spec, yaw, t)
        dR = (ref(spec, yaw, t + h) - ref(spec, yaw, t - h)) / (2 * h)
        np.testing.assert_allclose(dR[:, :4], R[:, 1:], atol=2e-5 * max(1.0, np.abs(R).max()))


def test_closed_forms():
    R = ref(Helix(radius=2.0, omega=0.5, climb_rate=0.2), YawRamp(initial=0.1, rate=0.3), 2.0)
    assert R[0, 0] == pytest.approx(2 * math.cos(1.0))
    assert R[1, 0] == pytest.approx(2 * math.sin(1.0))
    assert R[2, 0] == pytest.approx(0.4) and R[2, 1] == pytest.approx(0.2)
    assert R[1, 2] == pytest.approx(-2 * 0.25 * math.sin(1.0))
    assert R[3, 0] == pytest.approx(0.7)
    L = ref(Lemniscate(size=1.0, omega=0.4), YawConstant(), 1.0)
    assert L[0, 0] == pytest.approx(math.sin(0.4)) and L[1, 0] == pytest.approx(0.5 * math.sin(0.8))


def test_waypoints_pass_through_points_at_rest():
    wp = Waypoints(points=[(0, 0, 0), (1, 2, 3), (-1, 0, 1)], times=[1.0, 3.0, 6.0])
    for t, pt in [(0.0, (0, 0, 0)), (1.0, (0, 0, 0)), (3.0, (1, 2, 3)), (6.0, (-1, 0, 1)), (9.0, (-1, 0, 1))]:
        R = ref(wp, YawConstant(), t)
        np.testing.assert_allclose(R[0:3, 0], pt, atol=1e-12)
        np.testing.assert_allclose(R[0:3, 1:3], 0.0, atol=1e-12)


def test_climb_and_step():
    c = Climb(z_start=0.0, z_end=2.0, start=1.0, duration=4.0)
    assert ref(c, YawConstant(), 3.0)[2, 0] == pytest.approx(1.0)  # half-way by symmetry
    assert ref(c, YawConstant(), 3.0)[2, 1] == pytest.approx(2.0 * 30 / 16 / 4.0)
    s = Step(start=(0, 0, 0), end=(1, 2, 3), time=2.0)
    assert np.all(ref(s, YawConstant(), 1.999)[0:3, 0] == 0)
    assert np.all(ref(s, YawConstant(), 2.0)[0:3, 0] == [1, 2, 3])


def test_waypoint_validation():
    with pytest.raises(ValueError, match="increasing"):
        Waypoints(points=[(0, 0, 0), (1, 1, 1)], times=[1.0, 1.0])
    with pytest.raises(ValueError, match="same length"):
        Waypoints(points=[(0, 0, 0)], times=[1.0, 2.0])
