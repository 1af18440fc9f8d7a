"""Linear tracking differentiator (Tang et al. 2023, Eq. 7, misprint corrected), exact at dt.

Continuous form per joint: ``v1' = v2``, ``v2' = fh = -r^2 (v1 - qd) - 2 r v2`` (a critically
damped second-order prefilter, double pole at -r). The paper integrates it with explicit
Euler at h = 0.01 s; at our 20 Hz period Euler would be a different (and for r dt > 1,
oscillating) filter, so the linear system is discretized exactly with qd held over the
period (ZOH), in closed form (the double pole's exponential; tests check it against
scipy.linalg.expm, which is not imported here: 0.4 s of a node's start-up).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def td_matrices(r: float, dt: float) -> tuple[FloatArray, FloatArray]:
    """ZOH discretization ``(Ad, Bd)`` of the TD with speed factor r over dt.

    With the double pole at -r, ``e^(A t) = e^(-rt) [[1 + rt, t], [-r^2 t, 1 - rt]]`` and
    ``Bd = int_0^dt e^(A s) B ds = [1 - e^(-r dt) (1 + r dt), r^2 dt e^(-r dt)]``.
    """
    phi = np.array(_td_phi(float(r), float(dt))).reshape(2, 3)
    return phi[:, :2].copy(), phi[:, 2].copy()


@lru_cache(maxsize=256)
def _td_phi(r: float, dt: float) -> tuple[float, ...]:
    # Cached: every run-time gain change rebuilds (and so validates) every hosted controller.
    rt = r * dt
    e = math.exp(-rt)
    return (e * (1.0 + rt), e * dt, 1.0 - e * (1.0 + rt),
            -e * r * r * dt, e * (1.0 - rt), e * r * r * dt)


class Td:
    """Vectorized over joints: ``r`` has one entry per joint; state ``v1, v2`` shape (n,)."""

    def __init__(self, r: ArrayLike, dt: float) -> None:
        self.r = np.atleast_1d(np.asarray(r, dtype=float))
        self.dt = float(dt)
        mats = [td_matrices(float(ri), self.dt) for ri in self.r]
        # Unpacked per-entry coefficients: four multiply-adds on (n,) arrays per step,
        # cheaper than a batched matmul for n = 2.
        self._a11 = np.array([m[0][0, 0] for m in mats])
        self._a12 = np.array([m[0][0, 1] for m in mats])
        self._a21 = np.array([m[0][1, 0] for m in mats])
        self._a22 = np.array([m[0][1, 1] for m in mats])
        self._b1 = np.array([m[1][0] for m in mats])
        self._b2 = np.array([m[1][1] for m in mats])
        n = self.r.size
        self.v1 = np.zeros(n)
        self.v2 = np.zeros(n)

    def reset(self, v1: ArrayLike, v2: ArrayLike | None = None) -> None:
        """At v1 (v2, default 0): per joint, or rows of joints (B, n) (``batched``)."""
        shape = np.broadcast_shapes(np.shape(v1), self.r.shape)
        self.v1 = np.array(np.broadcast_to(np.asarray(v1, dtype=float), shape))
        self.v2 = np.zeros_like(self.v1) if v2 is None else np.array(
            np.broadcast_to(np.asarray(v2, dtype=float), shape))

    def step(self, qd: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Advance one period dt with ``qd`` held constant over it; returns ``(v1, v2)``."""
        qd = np.asarray(qd, dtype=float)
        v1 = self._a11 * self.v1 + self._a12 * self.v2 + self._b1 * qd
        v2 = self._a21 * self.v1 + self._a22 * self.v2 + self._b2 * qd
        self.v1, self.v2 = v1, v2
        return v1, v2

    def accel(self, qd: ArrayLike) -> FloatArray:
        """``fh`` at the current state: the TD's own acceleration, consistent with v1, v2."""
        qd = np.asarray(qd, dtype=float)
        return -self.r * self.r * (self.v1 - qd) - 2.0 * self.r * self.v2
