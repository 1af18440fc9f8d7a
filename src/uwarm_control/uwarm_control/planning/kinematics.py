"""Planar 2-link kinematics for planning: FK (vectorised), IK with both elbows, reachability,
singularities, joint limits and the Jacobian. Pure numpy, no ROS.

Frame and angles as in ``uwarm_core.model`` (paper Fig. 1, Table 2): vertical task plane, x
horizontal, y up, base at the origin; q1 from the base x axis, q2 relative to link 1.
Link lengths come from ``uwarm_core.model.ArmParams`` (one source of truth). ``forward``
vectorises the same equations as ``ArmModel.forward_kinematics`` for the planner's hot loop;
a test keeps the two equal.

Elbow naming: for q1 measured from x and the arm reaching "outwards", ``elbow="up"`` is the
solution with q2 < 0 (the elbow lies on the left of the base->tip line, i.e. above it for a tip
on the +x side); ``elbow="down"`` has q2 > 0. At q2 = 0 or +-pi (straight or folded arm,
both on the annulus boundary) the two coincide.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from uwarm_core.model import ArmParams

Elbow = Literal["up", "down"]
ELBOWS: tuple[Elbow, Elbow] = ("up", "down")

# Assumption (not in the paper): the arm's joint limits. q1 may turn a full half-turn either
# way; |q2| <= 2.8 rad (160 deg) keeps the 60 mm links (arm.yaml water.link_diameter) from
# folding onto each other: at |q2| = 2.8 the link axes are 0.32 * 2 sin(0.17) = 0.108 m apart at
# the tips, well above one link diameter.
DEFAULT_LOWER = (-math.pi, -2.8)
DEFAULT_UPPER = (math.pi, 2.8)
# Tolerance on the annulus boundary [m]: a target this close to |l1 - l2| or l1 + l2 is snapped
# onto the boundary (straight/folded arm) instead of being refused for rounding.
BOUNDARY_TOL = 1e-9


class KinematicsError(ValueError):
    """An IK/limits request that has no answer; ``reason`` is a stable code for callers."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class IKSolution:
    q: np.ndarray          # (2,) rad
    elbow: Elbow
    singular: bool         # straight or folded arm: the elbows coincide, the Jacobian is rank 1
    within_limits: bool


class Kinematics:
    """Kinematics of the 2-link arm with joint limits; link lengths from ``ArmParams``."""

    def __init__(self, params: ArmParams | None = None,
                 lower: Sequence[float] = DEFAULT_LOWER, upper: Sequence[float] = DEFAULT_UPPER) -> None:
        params = params or ArmParams()
        self.l1, self.l2 = (float(x) for x in params.link_length)
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)
        if self.lower.shape != (2,) or self.upper.shape != (2,) or not np.all(np.isfinite(self.lower)) \
                or not np.all(np.isfinite(self.upper)) or np.any(self.lower >= self.upper):
            raise ValueError(f"joint limits must be 2 finite pairs with lower < upper, got {lower}, {upper}")

    # ------------------------------------------------------------------ forward
    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Elbow and tip positions for q of shape (2,) or (N, 2): arrays (..., 2) [m]."""
        q = np.asarray(q, dtype=float)
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        elbow = np.stack((self.l1 * np.cos(q1), self.l1 * np.sin(q1)), axis=-1)
        tip = elbow + np.stack((self.l2 * np.cos(q12), self.l2 * np.sin(q12)), axis=-1)
        return elbow, tip

    def tip(self, q: np.ndarray) -> np.ndarray:
        return self.forward(q)[1]

    def jacobian(self, q: Sequence[float]) -> np.ndarray:
        """d(tip)/dq, shape (2, 2); det = l1 l2 sin q2 (zero when straight or folded)."""
        q1, q2 = float(q[0]), float(q[1])
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        return np.array(((-self.l1 * s1 - self.l2 * s12, -self.l2 * s12),
                         (self.l1 * c1 + self.l2 * c12, self.l2 * c12)))

    def is_singular(self, q: Sequence[float], tol: float = 1e-6) -> bool:
        """Straight (q2 = 0) or folded (q2 = +-pi) arm: |sin q2| below ``tol``."""
        return abs(math.sin(float(q[1]))) < tol

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: np.ndarray) -> np.ndarray | bool:
        q = np.asarray(q, dtype=float)
        ok = np.all((q >= self.lower) & (q <= self.upper), axis=-1)
        return bool(ok) if ok.ndim == 0 else ok

    def limit_violation(self, q: Sequence[float]) -> str | None:
        """None if q is within the limits, else a message naming the joint."""
        for i in range(2):
            if not self.lower[i] <= q[i] <= self.upper[i]:
                return (f"joint{i + 1} = {q[i]:.4f} rad is outside its limits "
                        f"[{self.lower[i]:.4f}, {self.upper[i]:.4f}]")
        return None

    # ------------------------------------------------------------------ reachability
    @property
    def r_min(self) -> float:
        return abs(self.l1 - self.l2)

    @property
    def r_max(self) -> float:
        return self.l1 + self.l2

    def reachable(self, point: Sequence[float]) -> bool:
        """Inside the annulus |l1 - l2| <= r <= l1 + l2 (joint limits not applied)."""
        r = math.hypot(float(point[0]), float(point[1]))
        return self.r_min - BOUNDARY_TOL <= r <= self.r_max + BOUNDARY_TOL

    # ------------------------------------------------------------------ inverse
    def inverse(self, point: Sequence[float]) -> list[IKSolution]:
        """Both elbow solutions (``up`` first). Singular targets (on the annulus boundary)
        give the one configuration twice, flagged ``singular``; a target at the base itself with
        l1 = l2 has infinitely many q1: q1 = 0 is returned, flagged singular. Raises
        ``KinematicsError('unreachable', ...)`` outside the annulus and ``('invalid', ...)``
        for a non-finite point. Never returns NaN."""
        x, y = float(point[0]), float(point[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise KinematicsError("invalid", f"target ({x}, {y}) is not finite")
        r = math.hypot(x, y)
        if not self.reachable((x, y)):
            raise KinematicsError(
                "unreachable", f"target ({x:.4f}, {y:.4f}) m is at r = {r:.4f} m, outside the reachable "
                f"annulus [{self.r_min:.4f}, {self.r_max:.4f}] m (|l1 - l2| <= r <= l1 + l2)")
        l1, l2 = self.l1, self.l2
        # Law of cosines, clipped so a target on the boundary (rounding) gives exactly 0 or pi
        # instead of acos(1 + eps) = NaN.
        c2 = min(1.0, max(-1.0, (r * r - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)))
        base = math.atan2(y, x) if r > 0.0 else 0.0  # r = 0 (l1 = l2 folded): any q1; choose 0
        out: list[IKSolution] = []
        for elbow, sign in (("up", -1.0), ("down", 1.0)):
            q2 = sign * math.acos(c2)
            q1 = base - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2)) if r > 0.0 else 0.0
            q1 = math.atan2(math.sin(q1), math.cos(q1))  # wrap to (-pi, pi]
            q = np.array((q1, q2))
            out.append(IKSolution(q=q, elbow=elbow, singular=self.is_singular(q),
                                  within_limits=bool(self.within_limits(q))))
        return out

    def inverse_elbow(self, point: Sequence[float], elbow: Elbow) -> IKSolution:
        if elbow not in ELBOWS:
            raise KinematicsError("invalid", f"elbow {elbow!r} must be one of {ELBOWS}")
        return self.inverse(point)[ELBOWS.index(elbow)]
