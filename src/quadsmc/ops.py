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

