"""The reference starts at engagement, from where the arm is (pure core of reference_node).

Phases, driven by the plant's engagement and the operator's start / hold:

- ``disengaged``: the plant is not armed; the reference is the measured pose at rest, so the
  controller (which sends nothing now) will find no error when the plant is armed.
- ``holding``: armed, not started; the pose at the arming (or where a hold stopped) at rest. An
  arming with a pose to recover to (the plant's ``recover_to``: the arm was outside its position
  limits) goes there first, as a stop does, then holds there.
- ``approach``: after a start, a quintic from the current reference (position, velocity,
  acceleration) to the source's first point (its position, velocity and acceleration at t = 0),
  as slow as the joint velocity and acceleration limits need; then the source from its t = 0.
- ``running``: the source (``ReferenceMux``) at its own time, which counts from the end of the
  approach (or from the start, for trajectories and plans, which begin where the reference is).
- ``stopping``: after a hold, a quintic to rest within the limits, then ``holding`` there.

A trajectory, goal or start while the plant is not armed is refused with the reason. With
``immediate`` (the lockstep sim, whose time does not run until the plant is armed) the source
runs from t = 0 as the run starts: the engagement is sim time 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from uwarm_core.engagement import NO_POSE
from uwarm_core.params import Param, ParamGroup

from .reference_sources import SOURCES, Outcome, ReferenceMux, Sample
from .trajectory import JointTrajectory, Submission, hermite, poly_eval

PHASES = ("disengaged", "holding", "approach", "running", "stopping")
_SAMPLES = 101  # points a candidate segment is checked at against the limits
_GROW = 1.08    # a segment too fast for the limits is stretched by this factor until it fits
_TRIES = 90     # stretches before giving up (1.08^90 ~ 1000x): past a point a longer quintic with an
                # end velocity travels further, not slower


APPROACH = ParamGroup("the approach and the stop (uwarm_control.engaged_reference)", (
    Param("approach.velocity_limit", "floats", (0.5, 0.5), "joint speed limits of the approach and the stop "
          "[rad/s]", lo=1e-3, hi=2 * math.pi, n=2),
    Param("approach.acceleration_limit", "floats", (1.0, 1.0), "joint acceleration limits of the approach and "
          "the stop [rad/s^2]", lo=1e-3, hi=100.0, n=2),
))


@dataclass(frozen=True)
class ApproachLimits:
    """Joint velocity and acceleration bounds of the approach and the stop (rad/s, rad/s^2)."""

    velocity: np.ndarray
    acceleration: np.ndarray

    @staticmethod
    def from_params(params: Mapping[str, Any], n: int = 2) -> ApproachLimits:
        v = APPROACH["approach.velocity_limit"].read(params, n=n)
        a = APPROACH["approach.acceleration_limit"].read(params, n=n)
        return ApproachLimits(np.asarray(v, dtype=float), np.asarray(a, dtype=float))


@dataclass(frozen=True)
class Segment:
    """A quintic from ``t0`` over ``T`` s; ``sample`` holds its end state after ``t0 + T``."""

    t0: float
    T: float
    coeffs: np.ndarray

    @property
    def end(self) -> float:
        return self.t0 + self.T

    def sample(self, t: float) -> Sample:
        return poly_eval(self.coeffs, min(max(t - self.t0, 0.0), self.T))


def quintic_within(start: Sample, goal: Sample, limits: ApproachLimits, t0: float,
                   goal_at: Any = None) -> Segment:
    """The shortest quintic (stretched in steps of 8 %) from ``start`` to ``goal`` within ``limits``.

    ``goal_at(T)``, if given, moves the goal position with the duration (a stop lands where the
    motion's own deceleration takes it). An end state that itself exceeds a limit (a source
    starting faster than the approach limit) raises that joint's limit to it, not a failure.
    """
    q0, v0, a0 = (np.asarray(x, dtype=float) for x in start)
    q1, v1, a1 = (np.asarray(x, dtype=float) for x in goal)
    vlim = np.maximum(limits.velocity, np.maximum(np.abs(v0), np.abs(v1)))
    alim = np.maximum(limits.acceleration, np.maximum(np.abs(a0), np.abs(a1)))

    def coeffs(T: float) -> np.ndarray:
        q_end = goal_at(T) if goal_at is not None else q1
        return hermite(q0, v0, a0, q_end, v1, a1, T, 5)

    def fits(c: np.ndarray, T: float) -> bool:
        for tau in np.linspace(0.0, T, _SAMPLES):
            _, dq, ddq = poly_eval(c, float(tau))
            if np.any(np.abs(dq) > vlim * (1 + 1e-9)) or np.any(np.abs(ddq) > alim * (1 + 1e-9)):
                return False
        return True

    q_far = goal_at(0.0) if goal_at is not None else q1
    dist = np.abs(q_far - q0)
    if np.all(dist < 1e-9) and np.allclose(v0, v1, atol=1e-9) and np.allclose(a0, a1, atol=1e-9):
        return Segment(t0, 0.0, coeffs(0.0))
    # A rest-to-rest quintic's peaks (15/8 d/T, 10/sqrt(3) d/T^2) give the first guess.
    T = max(0.05, float(np.max(np.maximum(15 / 8 * dist / vlim, np.sqrt(10 / math.sqrt(3) * dist / alim)))),
            float(np.max(np.abs(v1 - v0) / alim)))
    for _ in range(_TRIES):
        c = coeffs(T)
        if fits(c, T):
            return Segment(t0, T, c)
        T *= _GROW
    raise ValueError(f"no motion within the limits {vlim.tolist()} rad/s, {alim.tolist()} rad/s^2 "
                     f"from {start} to {goal}")


def approach_segments(start: Sample, goal: Sample, limits: ApproachLimits, t0: float) -> list[Segment]:
    """From ``start`` to ``goal`` within ``limits``: one quintic where one fits; else, for a goal that
    moves (a source starting at speed) far from the start, a rest-to-rest quintic to a staging point
    behind the goal, then a quintic that accelerates from rest there into the goal's motion."""
    try:
        return [quintic_within(start, goal, limits, t0)]
    except ValueError:
        pass
    q1, v1, _ = (np.asarray(x, dtype=float) for x in goal)
    ramp = max(0.2, float(np.max(2.0 * np.abs(v1) / limits.acceleration)))  # s: rest -> v1 within the limit
    for _ in range(_TRIES):
        staging = _at_rest(q1 - 0.5 * v1 * ramp)  # where a uniform acceleration to v1 over ``ramp`` starts
        try:
            move = quintic_within(start, staging, limits, t0)
            return [move, quintic_within(staging, goal, limits, move.end)]
        except ValueError:
            ramp *= _GROW
    raise ValueError(f"no approach within the limits {limits.velocity.tolist()} rad/s, "
                     f"{limits.acceleration.tolist()} rad/s^2 from {start[0].tolist()} to {goal[0].tolist()}")


def _at_rest(q: np.ndarray) -> Sample:
    return q.copy(), np.zeros_like(q), np.zeros_like(q)


class EngagedReference:
    """``sample(now)``: the reference at ``now`` (reference_node's time, s), or None before a pose is known."""

    def __init__(self, mux: ReferenceMux, limits: ApproachLimits, source: str = "analytic",
                 immediate: bool = False) -> None:
        if source not in SOURCES:
            raise ValueError(f"source {source!r} is not one of {SOURCES}")
        self.mux = mux
        self.limits = limits
        self.source = source  # what ``start`` starts when none is named
        self.immediate = immediate
        self.phase = "running" if immediate else "disengaged"
        self.offset = 0.0  # the source's time is now - offset
        self.armed = False
        self.epoch = 0
        self.measured: np.ndarray | None = None
        self.hold_q: np.ndarray | None = None
        self.segments: list[Segment] = []  # the approach or the stop under way
        self.recover_to: np.ndarray | None = None  # where this arming's hold must first go (planned at a sample)

    # ------------------------------------------------------------------ inputs
    def on_measured(self, q: Sequence[float]) -> None:
        self.measured = np.asarray(q, dtype=float).copy()

    def on_engagement(self, armed: bool, epoch: int, recover_to: Sequence[float] = ()) -> str | None:
        """The plant's state; returns what changed, for the log (None: nothing). ``recover_to``: the
        arming's pose inside the limits, to bring the arm to before holding."""
        new = armed and (not self.armed or epoch != self.epoch)
        lost = self.armed and not armed
        self.armed, self.epoch = armed, epoch
        if self.immediate:
            return None
        if new:
            self.segments = []
            self.recover_to = np.asarray(recover_to, dtype=float) if len(recover_to) else None
            if self.recover_to is not None:
                self.phase, self.hold_q = "holding", None if self.measured is None else self.measured.copy()
                return (f"plant armed outside its limits: returning to {np.round(self.recover_to, 4).tolist()} "
                        "rad, then holding there until started")
            if self.measured is None:  # hold where the arm is first seen (sample)
                self.phase, self.hold_q = "holding", None
                return "plant armed before any joint state: holding the arm's pose once it is known"
            self.phase, self.hold_q = "holding", self.measured.copy()
            return f"plant armed: holding the arm's pose {np.round(self.hold_q, 4).tolist()} rad until started"
        if lost:
            self.phase, self.segments, self.hold_q, self.recover_to = "disengaged", [], None, None
            return "plant not armed: following the measured pose until armed and started"
        return None

    # ------------------------------------------------------------------ the reference
    def sample(self, now: float) -> Sample | None:
        if self.phase == "disengaged":
            if self.measured is None:
                return None
            return _at_rest(self.measured)
        if self.phase == "holding":
            if self.hold_q is None:  # armed before the first state: hold where it is first seen
                if self.measured is None:
                    return None
                self.hold_q = self.measured.copy()
            if self.recover_to is None:
                return _at_rest(self.hold_q)
            goal, self.recover_to = self.recover_to, None  # a stop's move, from here at rest to the pose inside
            self.phase, self.segments = "stopping", [quintic_within(_at_rest(self.hold_q), _at_rest(goal),
                                                                    self.limits, now)]
        if self.phase in ("approach", "stopping"):
            last = self.segments[-1]
            if now < last.end:
                return next(seg for seg in self.segments if now < seg.end).sample(now)
            if self.phase == "stopping":
                self.phase, self.hold_q, self.segments = "holding", last.sample(last.end)[0], []
                return _at_rest(self.hold_q)
            self.phase, self.segments = "running", []
        return self.mux.sample(now - self.offset)

    @property
    def scenario_zero(self) -> float | None:
        """When the started analytic source's t = 0 is (the approach's end), on the node's time: the
        scenario clock's origin; None when the analytic source is not what runs (not started, held,
        disengaged, another source)."""
        if self.phase in ("approach", "running") and self.source == "analytic" and self.mux.source == "analytic":
            return self.offset
        return None

    def analytic_time(self, now: float) -> float | None:
        """The started analytic source's own time (negative during its approach), or None when the
        analytic source is not what runs."""
        zero = self.scenario_zero
        return None if zero is None else now - zero

    def _refusal(self, what: str) -> str | None:
        if not self.armed:
            return f"{what}: the plant is not armed (arm it first: uwarm arm)"
        if self.phase == "disengaged" or (self.phase == "holding" and self.hold_q is None and self.measured is None):
            return f"{what}: {NO_POSE}"
        return None

    def start(self, now: float, source: str | None = None) -> Outcome:
        """Start ``source`` (default: the configured one) from the current reference."""
        source = source or self.source
        if source not in SOURCES:
            return Outcome(False, f"unknown reference source '{source}'; sources: {', '.join(SOURCES)}")
        if self.immediate:
            return Outcome(True, f"lockstep: '{self.mux.source}' runs from the engagement (sim time 0)")
        why = self._refusal("start refused")
        if why is not None:
            return Outcome(False, why)
        current = self.sample(now)
        assert current is not None
        moving = self.phase != "holding"
        if source == "analytic":
            first = self.mux.analytic.sample(0.0)
            try:
                segments = approach_segments(current, first, self.limits, now)
            except ValueError as exc:
                return Outcome(False, f"start refused: {exc}")
            self.segments, self.offset = segments, segments[-1].end
            self.mux.select("analytic", 0.0)
            self.phase = "approach" if self.offset > now else "running"
            self.source = source
            return Outcome(True, f"started 'analytic': approach {self.offset - now:.2f} s to its first point "
                                 f"{np.round(first[0], 4).tolist()} rad, then its t = 0")
        if moving:
            return Outcome(False, f"start '{source}' refused: the reference is moving ({self.phase}); hold first")
        if source == "planned":
            return Outcome(False, "start 'planned' refused: send a tip goal on /reference/goal (it plans from here)")
        self.offset = now
        self.mux.hold_at(current[0])
        self.phase, self.segments, self.source = "running", [], source
        return Outcome(True, "started 'trajectory': holding here until a JointTrajectory arrives")

    def hold(self, now: float) -> Outcome:
        """Bring the reference to rest where it is, within the limits."""
        why = self._refusal("hold refused")
        if why is not None:
            return Outcome(False, why)
        current = self.sample(now)
        assert current is not None
        if self.phase == "holding":
            return Outcome(True, "holding already")
        q, v, _ = current

        def stop_at(T: float) -> np.ndarray:  # where a symmetric deceleration over T ends
            return q + 0.5 * v * T

        try:
            stop = quintic_within(current, _at_rest(q), self.limits, now, goal_at=stop_at)
        except ValueError as exc:  # not expected (a stop can always take longer), but never a dead node
            return Outcome(False, f"hold refused: {exc}")
        self.segments, self.phase = [stop], "stopping"
        end = stop.sample(stop.end)[0]
        return Outcome(True, f"holding: to rest in {stop.T:.2f} s at {np.round(end, 4).tolist()} rad")

    def select(self, source: str, now: float) -> Outcome:
        """The ``source`` parameter: the source ``start`` uses; while running it starts it now."""
        if source not in SOURCES:
            return Outcome(False, f"unknown reference source '{source}'; sources: {', '.join(SOURCES)}")
        if self.immediate:
            return self.mux.select(source, now - self.offset)
        if self.phase in ("running", "approach") and self.armed:
            return self.start(now, source)
        self.source = source
        return Outcome(True, f"source '{source}' is what the next start runs")

    def _ready_for_input(self, what: str) -> str | None:
        why = self._refusal(what)
        if why is None and self.phase in ("approach", "stopping"):
            why = f"{what}: the reference is moving ({self.phase}); wait for it or hold"
        return why

    def submit_trajectory(self, traj: JointTrajectory, now: float) -> Submission:
        why = self._ready_for_input("refused")
        if why is not None:
            return Submission(False, why)
        if self.phase == "holding":  # the follower starts from the held pose, the source's time from now
            assert self.hold_q is not None
            self.offset = now
            self.mux.hold_at(self.hold_q)
        result = self.mux.submit_trajectory(replace(traj, stamp=traj.stamp - self.offset if traj.stamp else 0.0),
                                            now - self.offset)
        if result.accepted:
            self.phase, self.source = "running", "trajectory"
        return result

    def plan_to(self, goal_xy: Sequence[float], now: float) -> Outcome:
        why = self._ready_for_input(f"goal {list(goal_xy)} refused")
        if why is not None:
            return Outcome(False, why)
        start = None
        if self.phase == "holding":
            assert self.hold_q is not None
            start, self.offset = self.hold_q, now
        outcome = self.mux.plan_to(goal_xy, now - self.offset, start=start)
        if outcome.accepted:
            self.phase, self.source = "running", "planned"
        return outcome
