"""disturbances.py against closed-form values."""

import math

import numpy as np
import pytest

from quadsmc.disturbances import Constant, Gust, Sinusoid, StepDist, disturbance, encode_table
from quadsmc.params import QuadParams


def test_each_kind_closed_form():
    q = QuadParams()
    p = q.vector()
    table = encode_table([
        Constant(force=(0.52, 0, 0)),
        StepDist(start=1.0, duration=2.0, force=(0, 1.04, 0)),
        Sinusoid(frequency=0.5, phase=0.0, torque=(q.Izz, 0, 0)),
        Gust(start=4.0, duration=2.0, torque=(0, 2 * q.Iyy, 0), force=(0, 0, 0.52)),
    ])
    D = disturbance(0.5, table, p)
    np.testing.assert_allclose(D, [1.0, 0, 0, math.sin(math.pi * 0.5), 0, 0], atol=1e-12)
    D = disturbance(2.0, table, p)
    np.testing.assert_allclose(D, [1.0, 2.0, 0, math.sin(2 * math.pi), 0, 0], atol=1e-12)
    assert disturbance(3.0, table, p)[1] == 0.0  # step over at start + duration
    D = disturbance(5.0, table, p)  # gust peak at the middle of its window
    assert D[2] == pytest.approx(1.0) and D[4] == pytest.approx(2.0)
    assert disturbance(4.5, table, p)[2] == pytest.approx(0.5 * (1 - math.cos(math.pi / 2)))
    assert disturbance(6.01, table, p)[2] == 0.0


def test_empty_table_is_zero():
    assert np.all(disturbance(1.0, encode_table([]), QuadParams().vector()) == 0.0)
