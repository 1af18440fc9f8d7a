"""Task-space planning for the 2-link arm (pure cores, no ROS): kinematics, obstacles and
collision, RRT-Connect in joint space, time parameterization, and ``planned_reference``, the
factory that turns a ``reference_node`` params section (``reference.kind: planned``) into an
object with ``sample(t) -> (q, dq, ddq)`` like ``uwarm_control.reference.Eq17Reference``.

Config keys (flat, dotted, as rclpy names them; all under ``reference.planned.``):

    start: [q1, q2]            rad, the arm's configuration when planning (the sim's initial_position)
    goal: [x, y]               m, task-plane target of the tip (x horizontal, y up, base at origin)
    elbow: auto | up | down    which IK solution(s) may be the goal (auto: either)
    seed: int                  numpy Generator seed (same seed, same plan)
    start_delay_s: float       hold the start this long before moving [s]
    profile: quintic | trapezoid
    velocity_limit: [v1, v2]   rad/s (default: 60 r/min actuator maximum)
    acceleration_limit: [a1, a2]  rad/s^2 (default: timing.torque_acceleration_limit)
    joint_limits.lower / .upper: [q1, q2]  rad (default: kinematics.DEFAULT_LOWER/UPPER)
    rrt.step_rad, rrt.resolution_m, rrt.margin_m, rrt.link_radius, rrt.max_iterations,
    rrt.max_time_s, rrt.shortcut_iterations     (see rrt.PlannerConfig)
    obstacles: [name, ...]
    obstacle.<name>.circle: [x, y, r]            m
    obstacle.<name>.polygon: [x0, y0, x1, y1, ...]  m, simple polygon, convex or concave

Arm geometry (link lengths, link diameter, torque limits) comes from ``arm.*`` keys in the same
params when present (config/arm.yaml's ``/**`` section), else the paper's arm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError, check_known, get_float, get_floats, get_str
from uwarm_core.model import ArmParams

from .collision import Circle, CollisionChecker, Obstacle, Polygon, circle_from_list, polygon_from_list
from .kinematics import DEFAULT_LOWER, DEFAULT_UPPER, Kinematics, KinematicsError
from .rrt import REASONS, JointSpacePlanner, PlannerConfig, PlanningError, PlanResult
from .timing import ACTUATOR_MAX_SPEED, TimedPath, TimingLimits, torque_acceleration_limit

__all__ = [
    "ACTUATOR_MAX_SPEED", "DEFAULT_LOWER", "DEFAULT_UPPER", "REASONS", "Circle", "CollisionChecker",
    "JointSpacePlanner", "Kinematics", "KinematicsError", "Obstacle", "PlanResult", "PlannedReference",
    "PlannerConfig", "PlanningError", "Polygon", "TimedPath", "TimingLimits", "obstacles_from_params",
    "planned_reference", "planner_from_params", "torque_acceleration_limit",
]

P = "reference.planned."
_RRT_FLOATS = ("step_rad", "resolution_m", "margin_m", "link_radius", "max_time_s")
_RRT_INTS = ("max_iterations", "shortcut_iterations")
_SCALAR_KEYS = ("start", "goal", "elbow", "seed", "start_delay_s", "profile", "velocity_limit",
                "acceleration_limit", "joint_limits.lower", "joint_limits.upper", "obstacles")


class PlannedReference:
    """Hold ``start`` until ``t0``, follow the timed plan, then hold the goal."""

    def __init__(self, plan: PlanResult, timed: TimedPath, kinematics: Kinematics,
                 goal_xy: Sequence[float] | None = None) -> None:
        self.plan = plan
        self.timed = timed
        self.kinematics = kinematics
        self.goal_xy = None if goal_xy is None else np.asarray(goal_xy, dtype=float)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(qd, dqd, ddqd)`` at time t [s], each shape (2,)."""
        return self.timed.sample(t)

    @property
    def end_time(self) -> float:
        return self.timed.end_time

    def tip_path(self, dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
        """Times and planned tip positions (N, 2) [m], for plotting against the tracked path."""
        ts = np.arange(self.timed.t0, self.timed.end_time + dt, dt)
        q = np.array([self.sample(t)[0] for t in ts])
        return ts, self.kinematics.tip(q)

    def __repr__(self) -> str:
        return (f"PlannedReference(goal={None if self.goal_xy is None else self.goal_xy.tolist()}, "
                f"waypoints={len(self.plan.path)}, t0={self.timed.t0:g} s, end={self.end_time:.3f} s)")


def _check_known(params: Mapping[str, Any], names: Sequence[str]) -> None:
    known = {P + k for k in _SCALAR_KEYS} | {P + "rrt." + k for k in (*_RRT_FLOATS, *_RRT_INTS)}
    known |= {f"{P}obstacle.{n}.{kind}" for n in names for kind in ("circle", "polygon")}
    check_known(params, known, "planner", P)


def _get_int(params: Mapping[str, Any], key: str, default: int, lo: int = 0) -> int:
    v = params.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ConfigError(f"config key '{key}' = {v!r} is invalid; allowed: an integer >= {lo}")
    return int(v)


def obstacles_from_params(params: Mapping[str, Any]) -> list[Obstacle]:
    """``reference.planned.obstacles`` names, each with exactly one ``circle`` or ``polygon``."""
    names = params.get(P + "obstacles", [])
    if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) and n for n in names) \
            or len(set(names)) != len(names):
        raise ConfigError(f"config key '{P}obstacles' = {names!r} must be a list of distinct names")
    out: list[Obstacle] = []
    for n in names:
        ck, pk = f"{P}obstacle.{n}.circle", f"{P}obstacle.{n}.polygon"
        if (ck in params) == (pk in params):
            raise ConfigError(f"obstacle '{n}' needs exactly one of '{ck}' ([x, y, r]) or '{pk}' "
                              f"([x0, y0, x1, y1, ...])")
        key = ck if ck in params else pk
        vals = params[key]
        if not isinstance(vals, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            raise ConfigError(f"config key '{key}' = {vals!r} must be a list of numbers [m]")
        try:
            out.append(circle_from_list(vals, n) if key == ck else polygon_from_list(vals, n))
        except ValueError as exc:
            raise ConfigError(f"config key '{key}': {exc}") from exc
    return out


def planner_from_params(params: Mapping[str, Any]) -> tuple[JointSpacePlanner, ArmParams]:
    """Kinematics (with joint limits), obstacles and RRT settings from flat params."""
    names = params.get(P + "obstacles", [])
    _check_known(params, names if isinstance(names, (list, tuple)) else [])
    arm = ArmParams.from_params(params)
    lower = get_floats(params, P + "joint_limits.lower", 2, default=DEFAULT_LOWER)
    upper = get_floats(params, P + "joint_limits.upper", 2, default=DEFAULT_UPPER)
    try:
        kin = Kinematics(arm, lower, upper)
    except ValueError as exc:
        raise ConfigError(f"config keys '{P}joint_limits.*': {exc}") from exc
    d = PlannerConfig()
    kw: dict[str, Any] = {}
    for k in _RRT_FLOATS:
        default = getattr(d, k)
        if k == "link_radius":
            default = float(arm.link_diameter.max()) / 2.0  # the 60 mm cylinders of arm.yaml
        kw[k] = get_float(params, P + "rrt." + k, 0.0, default=default, lo_open=k not in ("margin_m", "link_radius"))
    for k in _RRT_INTS:
        kw[k] = _get_int(params, P + "rrt." + k, getattr(d, k))
    kw["elbow"] = get_str(params, P + "elbow", ("auto", "up", "down"), default="auto")
    return JointSpacePlanner(kin, obstacles_from_params(params), PlannerConfig(**kw)), arm


def planned_reference(params: Mapping[str, Any], start: Sequence[float] | None = None,
                      t0: float | None = None) -> PlannedReference:
    """Plan and time-parameterize from a ``reference_node`` params section.

    ``start`` overrides ``reference.planned.start`` (e.g. the measured joint state);
    ``t0`` overrides ``start_delay_s`` as the time the motion begins. Raises ``ConfigError``
    for bad config and ``PlanningError`` (with ``reason``) when no plan exists.
    """
    planner, arm = planner_from_params(params)
    q0 = start if start is not None else get_floats(params, P + "start", 2)
    goal = get_floats(params, P + "goal", 2)
    seed = _get_int(params, P + "seed", 0)
    delay = get_float(params, P + "start_delay_s", 0.0, default=0.0) if t0 is None else float(t0)
    profile = get_str(params, P + "profile", ("quintic", "trapezoid"), default="quintic")
    vel = get_floats(params, P + "velocity_limit", 2, 0.0, ACTUATOR_MAX_SPEED, lo_open=True,
                     default=(ACTUATOR_MAX_SPEED, ACTUATOR_MAX_SPEED))
    acc = params.get(P + "acceleration_limit")
    acc = None if acc is None else get_floats(params, P + "acceleration_limit", 2, 0.0, lo_open=True)
    limits = TimingLimits.of(vel, acc, arm)
    plan = planner.plan_to_point(q0, goal, np.random.default_rng(seed))
    return PlannedReference(plan, TimedPath(plan.path, limits, profile, t0=delay), planner.kin, goal)
