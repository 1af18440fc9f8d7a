"""JointTrajectory following, the way ros2_control's joint_trajectory_controller (JTC) samples
trajectory_msgs/JointTrajectory (its trajectory.cpp / joint_trajectory_controller.cpp). Pure
Python + numpy, no ROS: the node converts messages to the plain structures below.

Kept from JTC:
- per segment, cubic Hermite when velocities are given, quintic Hermite when accelerations are
  given too (same boundary conditions as JTC's ``interpolate_between_points``);
- ``stamp == 0`` means "start now"; absolute knot times are ``start + time_from_start``;
- before the first point, the segment runs from the reference's current state (position,
  velocity, acceleration at the moment the trajectory takes over) to the first point;
- times must be strictly increasing; a stamped trajectory that ends in the past is refused;
- joint names may come in any order and are sorted to the local order; after the last point
  the last position is held.

Differences, chosen for a torque controller that feeds forward the reference's derivatives:
- Position-only points: JTC interpolates linearly (its docs discourage it: velocity jumps).
  Here the default ``position_only="spline"`` fills velocities and accelerations from a C2
  cubic spline through the knots (start velocity = current reference velocity, end at rest),
  so position, velocity and acceleration are continuous at the knots. ``"linear"`` gives JTC's.
- Start in the future (``stamp > now``): the current reference keeps running until ``stamp``
  and the new trajectory is spliced there (ROS 1 JTC semantics; ROS 2 JTC would replace at
  once). ``stamp <= now`` (or 0) replaces the current reference now.
- After the end the hold has zero velocity and acceleration (JTC repeats the last point's
  velocities, inconsistent with a held position).
- Stricter validation: partial joint sets, duplicates, accelerations without velocities,
  fields present on some points only, NaN/inf and negative times are refused with a reason;
  a refused trajectory changes nothing (the current reference keeps going).
- An empty point list holds the current position from now on (JTC's ``set_hold_position``).

Continuity claimed: position and velocity at every knot (cubic and quintic); acceleration at
every knot when accelerations are given or filled by the spline. At the take-over instant,
position and velocity are continuous with the previous reference when the first point lies
after it; acceleration too with accelerations given.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

PositionOnly = Literal["spline", "linear"]


@dataclass(frozen=True)
class TrajectoryPoint:
    """trajectory_msgs/JointTrajectoryPoint: empty velocities/accelerations mean 'not given'."""

    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()
    time_from_start: float = 0.0  # s


@dataclass(frozen=True)
class JointTrajectory:
    """trajectory_msgs/JointTrajectory; ``stamp`` is header.stamp in seconds (0: start now)."""

    joint_names: Sequence[str]
    points: Sequence[TrajectoryPoint] = field(default_factory=tuple)
    stamp: float = 0.0


@dataclass(frozen=True)
class Submission:
    """Outcome of ``submit``: accepted (with mode and take-over time) or rejected with a reason."""

    accepted: bool
    reason: str = ""
    mode: Literal["replace", "append", "hold"] | None = None
    start_time: float | None = None  # when the new trajectory takes over [s]
    end_time: float | None = None    # its last knot [s]


class TrajectoryError(ValueError):
    """A JointTrajectory that cannot be followed; ``reason`` is a stable code."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass
class _Piece:
    start: float          # when the piece becomes active [s]
    origin: float         # polynomial time origin [s] (may be < start when a replace cuts in)
    coeffs: np.ndarray    # (n_joints, 6): q(t) = sum_k c_k (t - origin)^k


def hermite(q0, v0, a0, q1, v1, a1, T: float, order: int) -> np.ndarray:
    """Coefficients (n, 6) of the segment; JTC's closed forms (linear / cubic / quintic)."""
    n = len(q0)
    c = np.zeros((n, 6))
    c[:, 0] = q0
    if T <= 0.0:
        return c
    if order == 1:
        c[:, 1] = (q1 - q0) / T
    elif order == 3:
        c[:, 1] = v0
        c[:, 2] = (-3.0 * q0 + 3.0 * q1 - 2.0 * v0 * T - v1 * T) / T**2
        c[:, 3] = (2.0 * q0 - 2.0 * q1 + v0 * T + v1 * T) / T**3
    else:
        c[:, 1] = v0
        c[:, 2] = 0.5 * a0
        c[:, 3] = (-20.0 * q0 + 20.0 * q1 - 3.0 * a0 * T**2 + a1 * T**2 - 12.0 * v0 * T - 8.0 * v1 * T) / (2 * T**3)
        c[:, 4] = (30.0 * q0 - 30.0 * q1 + 3.0 * a0 * T**2 - 2.0 * a1 * T**2 + 16.0 * v0 * T + 14.0 * v1 * T) \
            / (2 * T**4)
        c[:, 5] = (-12.0 * q0 + 12.0 * q1 - a0 * T**2 + a1 * T**2 - 6.0 * v0 * T - 6.0 * v1 * T) / (2 * T**5)
    return c


def poly_eval(c: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.array([tau**k for k in range(6)])
    q = c @ p
    dq = c[:, 1:] @ (np.arange(1, 6) * p[:5])
    ddq = c[:, 2:] @ (np.array([2.0, 6.0, 12.0, 20.0]) * p[:4])
    return q, dq, ddq


def _finite(values: Sequence[float]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)


def validate(traj: JointTrajectory, joint_names: Sequence[str], now: float) -> list[int]:
    """Check ``traj`` against the local joints; returns the index of each local joint in the
    message's order. Raises ``TrajectoryError`` with a reason code and a message."""
    names = list(traj.joint_names)
    local = list(joint_names)
    if len(set(names)) != len(names):
        raise TrajectoryError("joint_names", f"duplicate joint names {names}")
    if sorted(names) != sorted(local):
        unknown = sorted(set(names) - set(local))
        missing = sorted(set(local) - set(names))
        raise TrajectoryError("joint_names", f"joint names {names} do not match the controlled joints {local} "
                              f"(unknown {unknown}, missing {missing})")
    if not (isinstance(traj.stamp, (int, float)) and math.isfinite(traj.stamp) and traj.stamp >= 0.0):
        raise TrajectoryError("stamp", f"header stamp {traj.stamp!r} must be finite and >= 0 s (0 = now)")
    n = len(local)
    have_v = [len(p.velocities) > 0 for p in traj.points]
    have_a = [len(p.accelerations) > 0 for p in traj.points]
    if len(set(have_v)) > 1 or len(set(have_a)) > 1:
        raise TrajectoryError("fields", "velocities/accelerations must be given on every point or on none")
    prev = -math.inf
    for i, p in enumerate(traj.points):
        for fname in ("positions", "velocities", "accelerations"):
            vals = list(getattr(p, fname))
            if fname == "positions" or vals:
                if len(vals) != n:
                    raise TrajectoryError("size", f"point {i}: {len(vals)} {fname} for {n} joints")
                if not _finite(vals):
                    raise TrajectoryError("nan", f"point {i}: {fname} {vals} contain NaN/inf or non-numbers")
        if have_a[i] and not have_v[i]:
            raise TrajectoryError("fields", f"point {i}: accelerations given without velocities")
        t = p.time_from_start
        if not _finite([t]) or t < 0.0:
            raise TrajectoryError("time", f"point {i}: time_from_start {t!r} must be finite and >= 0 s")
        if t <= prev:
            raise TrajectoryError("time", f"time_from_start not strictly increasing: point {i - 1} at "
                                  f"{prev:g} s, point {i} at {t:g} s")
        prev = t
    if traj.stamp != 0.0 and traj.points and traj.stamp + traj.points[-1].time_from_start < now:
        raise TrajectoryError("past", f"trajectory stamped {traj.stamp:g} s ends at "
                              f"{traj.stamp + traj.points[-1].time_from_start:g} s, before now ({now:g} s)")
    return [names.index(j) for j in local]


class JointTrajectoryFollower:
    """The reference from accepted JointTrajectories: ``sample(t) -> (q, dq, ddq)`` at any t.

    Starts by holding ``initial_position``. Internally a list of polynomial pieces, each active
    from its ``start`` to the next piece's; the last piece is always a hold.
    """

    def __init__(self, joint_names: Sequence[str], initial_position: Sequence[float],
                 position_only: PositionOnly = "spline") -> None:
        self.joint_names = tuple(joint_names)
        q0 = np.asarray(initial_position, dtype=float)
        if q0.shape != (len(self.joint_names),) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial_position {initial_position!r} must be {len(self.joint_names)} finite numbers")
        if position_only not in ("spline", "linear"):
            raise ValueError(f"position_only {position_only!r} must be 'spline' or 'linear'")
        self.position_only = position_only
        self._pieces: list[_Piece] = [self._hold(-math.inf, q0)]
        self._starts: list[float] = [-math.inf]

    @staticmethod
    def _hold(start: float, q: np.ndarray) -> _Piece:
        c = np.zeros((len(q), 6))
        c[:, 0] = q
        return _Piece(start, start if math.isfinite(start) else 0.0, c)

    # ------------------------------------------------------------------ sampling
    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, dq, ddq)`` at time t [s], each shape (n_joints,)."""
        k = bisect.bisect_right(self._starts, t) - 1
        piece = self._pieces[max(k, 0)]
        return poly_eval(piece.coeffs, t - piece.origin)

    @property
    def end_time(self) -> float:
        """Start of the final hold (the last knot of the last accepted trajectory)."""
        return self._starts[-1]

    # ------------------------------------------------------------------ submission
    def submit(self, traj: JointTrajectory, now: float) -> Submission:
        """Accept (replace or append) or reject ``traj``; a rejection leaves the reference as is."""
        try:
            order = validate(traj, self.joint_names, now)
        except TrajectoryError as exc:
            return Submission(False, f"{exc.reason}: {exc}")
        start = float(traj.stamp) if traj.stamp != 0.0 else float(now)
        cut = max(start, float(now))  # take-over instant: now (replace) or the future stamp (append)
        mode: Literal["replace", "append", "hold"] = "append" if start > now else "replace"
        q_b, v_b, a_b = self.sample(cut)
        self._prune(float(now))
        self._truncate(cut)
        if not traj.points:
            self._push(self._hold(cut, q_b))
            return Submission(True, mode="hold", start_time=cut, end_time=cut)

        times = np.array([start + p.time_from_start for p in traj.points])
        Q = np.array([[p.positions[j] for j in order] for p in traj.points], dtype=float)
        has_v = len(traj.points[0].velocities) > 0
        has_a = len(traj.points[0].accelerations) > 0
        V = np.array([[p.velocities[j] for j in order] for p in traj.points], dtype=float) if has_v else None
        A = np.array([[p.accelerations[j] for j in order] for p in traj.points], dtype=float) if has_a else None
        lead_in = times[0] > cut  # a segment from the current state to the first point
        order_poly = 5 if has_a else 3 if has_v else 1
        if not has_v and self.position_only == "spline":
            V, A = self._spline_derivatives(cut, q_b, v_b, times, Q, lead_in)
            order_poly = 5

        # Knot list: the current state (lead-in), then the points. Missing derivatives are 0 and
        # unused by the lower-order segments.
        V = V if V is not None else np.zeros_like(Q)
        A = A if A is not None else np.zeros_like(Q)
        kt, kq, kv, ka = times, Q, V, A
        if lead_in:
            kt = np.concatenate(([cut], times))
            kq, kv, ka = np.vstack((q_b, Q)), np.vstack((v_b, V)), np.vstack((a_b, A))
        for i in range(len(kt) - 1):
            c = hermite(kq[i], kv[i], ka[i], kq[i + 1], kv[i + 1], ka[i + 1], kt[i + 1] - kt[i], order_poly)
            if kt[i + 1] > cut:  # segments wholly in the past are skipped (stamp in the past)
                self._push(_Piece(max(kt[i], cut), kt[i], c))
        self._push(self._hold(max(kt[-1], cut), kq[-1]))
        return Submission(True, mode=mode, start_time=cut, end_time=float(times[-1]))

    def _spline_derivatives(self, cut: float, q_b: np.ndarray, v_b: np.ndarray, times: np.ndarray,
                            Q: np.ndarray, lead_in: bool) -> tuple[np.ndarray, np.ndarray]:
        """Knot velocities/accelerations of a C2 cubic spline; starts with the current velocity
        (when there is a lead-in segment), ends at rest."""
        if len(times) + int(lead_in) < 2:
            return np.zeros_like(Q), np.zeros_like(Q)
        t = np.concatenate(([cut], times)) if lead_in else times
        q = np.vstack((q_b, Q)) if lead_in else Q
        bc_start = (1, v_b) if lead_in else (2, np.zeros(Q.shape[1]))
        from scipy.interpolate import CubicSpline  # here: 0.7 s to import, only for position-only points

        spline = CubicSpline(t, q, axis=0, bc_type=(bc_start, (1, np.zeros(Q.shape[1]))))
        return spline(times, 1), spline(times, 2)

    def _truncate(self, cut: float) -> None:
        """Drop every piece that starts at or after ``cut`` (the previous one now runs to it)."""
        k = bisect.bisect_left(self._starts, cut)
        k = max(k, 1)  # keep the piece active before the cut (it runs up to the cut)
        del self._pieces[k:]
        del self._starts[k:]

    def _prune(self, now: float) -> None:
        """Forget pieces that ended before ``now`` (bounded memory on a long run; samples
        before the latest submission's ``now`` then extrapolate the oldest kept piece)."""
        k = bisect.bisect_right(self._starts, now) - 1
        if k > 0:
            del self._pieces[:k]
            del self._starts[:k]

    def _push(self, piece: _Piece) -> None:
        if self._starts and piece.start <= self._starts[-1]:
            # Same start (zero-length lead-in or hold): the newer piece wins.
            self._pieces[-1] = piece
            self._starts[-1] = piece.start
            return
        self._pieces.append(piece)
        self._starts.append(piece.start)
