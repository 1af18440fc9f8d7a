"""Time parameterization of a joint-space polyline within joint velocity and acceleration
limits. Pure numpy.

Each segment of the planned polyline is traversed on its straight line q = qa + s (qb - qa),
starting and ending at rest. Why stop at the waypoints instead of blending: a blend cuts the
corner, leaving the polyline the planner proved collision-free; after shortcutting a plan has
only a few waypoints, so the stops cost little. Two profiles for s(t):

- ``quintic`` (default): s = 10 u^3 - 15 u^4 + 6 u^5, u = t / T. Position, velocity and
  acceleration are continuous everywhere (acceleration is 0 at the waypoints), which suits a
  controller that feeds forward ddq. Peaks: s' = 15/8 / T, s'' = 10 / sqrt(3) / T^2, so
  T = max_j max(15/8 |dq_j| / v_j, sqrt(10/sqrt(3) |dq_j| / a_j)) meets every limit exactly.
- ``trapezoid``: time-optimal for stop-at-waypoint motion; velocity continuous, acceleration
  piecewise constant (steps at phase changes).

Limits: velocity defaults to the actuators' maximum output speed, 60 r/min = 2 pi rad/s
(Harmonic Drive FHA-C mini catalog, FHA-11C/14C-100). Acceleration defaults to
``torque_acceleration_limit``: the largest equal per-joint acceleration that the rigid + added
mass M(q) can produce with half of each joint's torque headroom (torque limit minus the worst
gravity-minus-buoyancy torque), over all q; the other half is kept for drag, Coriolis terms
and disturbance rejection (assumption). For the paper's arm this is about 8.3 rad/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from uwarm_core.model import ArmModel, ArmParams

Profile = Literal["quintic", "trapezoid"]

ACTUATOR_MAX_SPEED = 60.0 * 2.0 * math.pi / 60.0  # rad/s: 60 r/min, FHA-C mini catalog
_QP = 15.0 / 8.0                  # quintic peak s' * T
_QA = 10.0 / math.sqrt(3.0)       # quintic peak |s''| * T^2


def torque_acceleration_limit(params: ArmParams | None = None, torque_fraction: float = 0.5,
                              grid: int = 73) -> np.ndarray:
    """Equal per-joint acceleration limit a (returned for both joints) such that for all q and
    all |ddq_j| <= a: |(M(q) ddq)_i| <= torque_fraction * (tau_max_i - max_q |G_i(q)|)."""
    params = params or ArmParams()
    model = ArmModel(params)
    angles = np.linspace(-math.pi, math.pi, grid)
    g_max = np.max([np.abs(model.gravity((a, b))) for a in angles for b in angles], axis=0)
    m_abs = np.max([np.abs(model.mass_matrix((0.0, b))) for b in angles], axis=0)  # M depends on q2 only
    headroom = torque_fraction * (params.torque_limit - g_max)
    if np.any(headroom <= 0):
        raise ValueError(f"no torque headroom for acceleration: torque limits {params.torque_limit} "
                         f"vs worst gravity torque {g_max}")
    a = float(np.min(headroom / m_abs.sum(axis=1)))
    return np.array((a, a))


@dataclass(frozen=True)
class TimingLimits:
    velocity: np.ndarray       # (2,) rad/s
    acceleration: np.ndarray   # (2,) rad/s^2

    @staticmethod
    def of(velocity: Sequence[float] | None = None, acceleration: Sequence[float] | None = None,
           params: ArmParams | None = None) -> TimingLimits:
        v = np.full(2, ACTUATOR_MAX_SPEED) if velocity is None else np.asarray(velocity, dtype=float)
        a = torque_acceleration_limit(params) if acceleration is None else np.asarray(acceleration, dtype=float)
        for name, x in (("velocity", v), ("acceleration", a)):
            if x.shape != (2,) or not np.all(np.isfinite(x)) or np.any(x <= 0):
                raise ValueError(f"{name} limits {x.tolist()} must be 2 finite numbers > 0")
        if np.any(v > ACTUATOR_MAX_SPEED + 1e-9):
            raise ValueError(f"velocity limits {v.tolist()} exceed the actuators' {ACTUATOR_MAX_SPEED:.3f} rad/s")
        return TimingLimits(v, a)


class TimedPath:
    """A joint polyline traversed within limits, starting at ``t0``; ``sample(t)`` at any t
    (holds the first waypoint before t0 and the last after the end)."""

    def __init__(self, waypoints: np.ndarray, limits: TimingLimits, profile: Profile = "quintic",
                 t0: float = 0.0) -> None:
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 1 or not np.all(np.isfinite(w)):
            raise ValueError("waypoints must be a finite (K, 2) array with K >= 1")
        if profile not in ("quintic", "trapezoid"):
            raise ValueError(f"profile {profile!r} must be 'quintic' or 'trapezoid'")
        if not math.isfinite(t0):
            raise ValueError(f"t0 {t0!r} must be finite")
        self.waypoints, self.limits, self.profile, self.t0 = w, limits, profile, float(t0)
        self._delta = np.diff(w, axis=0)
        self._dur = np.array([self._segment(d) for d in self._delta])
        self.knots = self.t0 + np.concatenate(([0.0], np.cumsum(self._dur)))

    @property
    def duration(self) -> float:
        return float(self.knots[-1] - self.t0)

    @property
    def end_time(self) -> float:
        return float(self.knots[-1])

    def _segment(self, d: np.ndarray) -> float:
        ad = np.abs(d)
        moving = ad > 0
        if not np.any(moving):
            return 0.0
        v, a = self.limits.velocity[moving], self.limits.acceleration[moving]
        ad = ad[moving]
        if self.profile == "quintic":
            return float(np.max(np.maximum(_QP * ad / v, np.sqrt(_QA * ad / a))))
        sv, sa = float(np.min(v / ad)), float(np.min(a / ad))  # limits on s' and s''
        if sv * sv / sa >= 1.0:  # triangular: never reaches sv
            return 2.0 * math.sqrt(1.0 / sa)
        return 1.0 / sv + sv / sa

    def _s(self, k: int, tau: float) -> tuple[float, float, float]:
        """s, s', s'' on segment k at local time tau in [0, T]."""
        T = float(self._dur[k])
        if self.profile == "quintic":
            u = tau / T
            s = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
            ds = 30.0 * u * u * (1.0 - u) ** 2 / T
            dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T)
            return s, ds, dds
        ad = np.abs(self._delta[k])
        moving = ad > 0
        sv = float(np.min(self.limits.velocity[moving] / ad[moving]))
        sa = float(np.min(self.limits.acceleration[moving] / ad[moving]))
        vp = min(sv, math.sqrt(sa))   # peak s' (triangular if sqrt(sa) < sv)
        ta = vp / sa                  # acceleration phase
        if tau < ta:
            return 0.5 * sa * tau * tau, sa * tau, sa
        if tau <= T - ta:
            return 0.5 * sa * ta * ta + vp * (tau - ta), vp, 0.0
        r = T - tau
        return 1.0 - 0.5 * sa * r * r, sa * r, -sa

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, dq, ddq)`` at time t [s]."""
        zero = np.zeros(2)
        if len(self._dur) == 0 or t <= self.t0:
            return self.waypoints[0].copy(), zero, zero.copy()
        if t >= self.knots[-1]:
            return self.waypoints[-1].copy(), zero, zero.copy()
        k = min(int(np.searchsorted(self.knots, t, side="right")) - 1, len(self._dur) - 1)
        if self._dur[k] <= 0.0:
            return self.waypoints[k + 1].copy(), zero, zero.copy()
        s, ds, dds = self._s(k, t - float(self.knots[k]))
        d = self._delta[k]
        return self.waypoints[k] + s * d, ds * d, dds * d
