"""Scalar operations that keep a kernel traceable (engine/trace.py).

A kernel that branches on the state (`if fr < 0.0: ...`) cannot be turned into straight-line
code; written with `min`, `max` and `select` it computes the same numbers and can. numba
compiles `select` to a branch-free select; the tracer records it as one node.
"""

from __future__ import annotations

from typing import TypeVar

T = TypeVar("T")


def select(c: bool, a: T, b: T) -> T:
    """a if c else b (both already evaluated)."""
    return a if c else b


def put_row(A, n: int, v) -> None:  # noqa: ANN001 - numba types it
    """A[n, :] = v, element by element (an array assignment in numba may take a heap block)."""
    for i in range(v.size):
        A[n, i] = v[i]


def put(dst, src) -> None:  # noqa: ANN001
    """dst[:] = src for 1-D arrays of one size, element by element."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


def put2(dst, src) -> None:  # noqa: ANN001
    """dst[:, :] = src for 2-D arrays of one shape, element by element."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]
