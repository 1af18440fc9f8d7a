"""The reference a run follows, from one of three sources switchable at run time (pure core).

- ``analytic``: the configured reference (``reference.kind``: the paper's Eq. 17, ``planned``,
  a plan made once from the params, as the ``paper_rrt`` scenario does, or ``fourier``, the
  identification excitation of the ``commissioning`` scenario);
- ``trajectory``: ``JointTrajectory`` messages, interpolated as ros2_control's joint trajectory
  controller does (``uwarm_control.trajectory``);
- ``planned``: task-space goals, planned (RRT-Connect + time scaling) from where the reference
  is now.

A switch never jumps: the new source takes over from the current reference's position (a
trajectory follower starts holding it; a plan starts from it). A rejected trajectory or a goal
with no plan leaves the current reference running and says why.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
from uwarm_core.params import ParamGroup

from .excitation import fourier_reference
from .planning import PlannedReference, planned_reference
from .reference import KIND, make_reference
from .trajectory import JointTrajectory, JointTrajectoryFollower, Submission

Source = Literal["analytic", "trajectory", "planned"]
SOURCES: tuple[Source, ...] = ("analytic", "trajectory", "planned")
Sample = tuple[np.ndarray, np.ndarray, np.ndarray]
ANALYTIC = ParamGroup("the analytic reference (uwarm_control.reference_sources)", (KIND,))


class Reference(Protocol):
    def sample(self, t: float) -> Sample: ...


def make_analytic(params: Mapping[str, Any]) -> Reference:
    """The configured reference: ``reference.kind`` eq17 (default), planned or fourier."""
    kind = KIND.read(params)
    if kind == "planned":
        return planned_reference(params)
    if kind == "fourier":
        return fourier_reference(params)
    return make_reference(params)


@dataclass(frozen=True)
class Outcome:
    accepted: bool
    reason: str = ""


class ReferenceMux:
    """``sample(t)`` from the active source; ``submit_trajectory`` / ``plan_to`` / ``select`` switch it."""

    def __init__(self, params: Mapping[str, Any], joint_names: Sequence[str]) -> None:
        self.params = dict(params)
        self.joint_names = tuple(joint_names)
        self.analytic = make_analytic(self.params)
        self.source: Source = "analytic"
        self._active: Reference = self.analytic
        self.follower: JointTrajectoryFollower | None = None
        self.plan: PlannedReference | None = None

    def sample(self, t: float) -> Sample:
        return self._active.sample(t)

    def select(self, source: str, now: float) -> Outcome:
        """Switch source; ``trajectory`` holds the current position until a trajectory arrives."""
        if source not in SOURCES:
            return Outcome(False, f"unknown reference source '{source}'; sources: {', '.join(SOURCES)}")
        if source == self.source:
            return Outcome(True)
        if source == "trajectory":
            self.follower = JointTrajectoryFollower(self.joint_names, self.sample(now)[0])
            self._active = self.follower
        elif source == "planned":
            if self.plan is None:
                return Outcome(False, "no plan yet: send a goal (it selects 'planned' when a plan is found)")
            self._active = self.plan
        else:
            self._active = self.analytic
        self.source = source  # type: ignore[assignment]
        return Outcome(True)

    def hold_at(self, q: Sequence[float]) -> None:
        """Select ``trajectory``, holding ``q`` until a trajectory arrives (a fresh follower)."""
        self.follower = JointTrajectoryFollower(self.joint_names, q)
        self._active, self.source = self.follower, "trajectory"

    def submit_trajectory(self, traj: JointTrajectory, now: float) -> Submission:
        """Follow ``traj`` (selecting ``trajectory`` if needed); a rejection changes nothing."""
        follower = self.follower if self.source == "trajectory" and self.follower is not None \
            else JointTrajectoryFollower(self.joint_names, self.sample(now)[0])
        result = follower.submit(traj, now)
        if result.accepted:
            self.follower, self._active, self.source = follower, follower, "trajectory"
        return result

    def plan_to(self, goal_xy: Sequence[float], now: float, start: Sequence[float] | None = None) -> Outcome:
        """Plan from ``start`` (default: the current reference position) to a tip goal [m]; on success follow it."""
        start = self.sample(now)[0] if start is None else np.asarray(start, dtype=float)
        params = {**self.params, "reference.planned.goal": [float(g) for g in goal_xy],
                  "reference.planned.start": start.tolist()}
        params.setdefault("reference.planned.obstacles", [])
        try:
            plan = planned_reference(params, start=start, t0=now)
        except Exception as exc:  # ConfigError or PlanningError: both are a refusal
            return Outcome(False, f"goal {list(goal_xy)} refused: {getattr(exc, 'reason', type(exc).__name__)}: {exc}")
        self.plan, self._active, self.source = plan, plan, "planned"
        return Outcome(True)
