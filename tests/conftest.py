import numpy as np
import pytest

from quadsmc.params import QuadParams


@pytest.fixture
def p() -> np.ndarray:
    return QuadParams().vector()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def random_state(rng: np.random.Generator, tilt: float = 0.5) -> np.ndarray:
    X = rng.normal(size=12)
    X[8] = rng.uniform(-tilt, tilt)
    X[10] = rng.uniform(-tilt, tilt)
    return X


def central_jacobian(fun, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = eps
        cols.append((fun(x + dx) - fun(x - dx)) / (2 * eps))
    return np.stack(cols, axis=-1)
