"""One controller for B alike runs: the offline studies' many plants under one law, stepped as rows. Pure.

``stack(controllers)`` gives a copy of the first controller whose ``update`` takes (B, n) rows (one per
run: q, dq, applied; the reference (n,), the runs' alike) and returns (B, n) torques, each row what that
run's own controller would have returned, to the bit (tests/test_offline_batch.py). It is the same law,
the same code: a law whose arithmetic is elementwise on its state (``Controller.BATCHABLE``) keeps a row
per run by numpy's broadcasting. Only controllers that are alike in everything, gains, model, limits,
period, state, stack (None otherwise, and the runs are stepped each with its own). A refused sample in
any row (``base.BatchRefusedError``) is the caller's to answer by stepping the runs alone.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from .base import Controller

_DEPTH = 6  # how deep ``alike`` looks into nested objects (a law, its model, the model's parameters)


def alike(a: Any, b: Any, depth: int = _DEPTH) -> bool:
    """Whether a and b hold the same values: arrays equal in shape and bits, numbers and strings equal,
    containers and objects (their attributes) alike item by item. Unknown kinds compare by identity."""
    if a is b:
        return True
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, (bool, int, float, complex, str, bytes, type(None))):
        return a == b or (a != a and b != b)  # NaN alike NaN
    if depth <= 0:
        return False
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(alike(x, y, depth - 1) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(alike(a[k], b[k], depth - 1) for k in a)
    state_a, state_b = getattr(a, "__dict__", None), getattr(b, "__dict__", None)
    if state_a is None or state_b is None:
        return False
    return alike(state_a, state_b, depth)  # the attributes: a level of their own (the dict's)


def mass_rows(model: Any, q: np.ndarray) -> np.ndarray:
    """M(q) of every row of q (B, n): ``model.mass_matrix`` row by row, (B, n, n)."""
    return np.array([model.mass_matrix(qb) for qb in q])


def matvec_rows(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M[b] @ v[b]`` for every row b, one stacked product (each row the bits of its product alone)."""
    return (M @ v[..., None])[..., 0]


def solve_rows(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(M[b], v[b])`` for every row b, as one stacked LAPACK call."""
    return np.linalg.solve(M, v[..., None])[..., 0]


def stack(controllers: Sequence[Controller]) -> Controller | None:
    """A controller stepping ``controllers``' runs as rows, or None when their law cannot or they differ."""
    first = controllers[0]
    if len(controllers) < 2 or not first.batchable or first.batch is not None:
        return None
    key = first._alike_key()
    if not all(type(c) is type(first) and alike(key, c._alike_key()) for c in controllers[1:]):
        return None
    out = copy.deepcopy(first)
    out.batch = len(controllers)
    out._stack_rows(controllers)
    return out
