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
from uwarm_core.config import ConfigError
from uwarm_core.model import ArmParams
from uwarm_core.params import Param, ParamGroup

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
_D = PlannerConfig()


def _rrt(key: str, text: str, lo_open: bool = True, default_doc: str = "") -> Param:
    kind = "int" if key in _RRT_INTS else "float"
    return Param(f"{P}rrt.{key}", kind, getattr(_D, key), text, lo=0.0, lo_open=lo_open and kind == "float",
                 default_doc=default_doc)


PLANNER = ParamGroup("the planned reference (uwarm_control.planning, reference.kind planned)", (
    Param(P + "start", "floats", None, "the arm's configuration when planning (= the sim's initial_position) "
          "[rad]", n=2, default_doc="required"),
    Param(P + "goal", "floats", None, "the tip's target in the task plane, base at the origin [m]", n=2,
          default_doc="required"),
    Param(P + "elbow", "str", _D.elbow, "which IK solution may be the goal (auto: either)",
          choices=("auto", "up", "down")),
    Param(P + "seed", "int", 0, "the planner's random seed: the same seed, the same plan", lo=0),
    Param(P + "start_delay_s", "float", 0.0, "hold the start this long before moving [s]", lo=0.0),
    Param(P + "profile", "str", "quintic", "time scaling of each segment", choices=("quintic", "trapezoid")),
    Param(P + "velocity_limit", "floats", (ACTUATOR_MAX_SPEED, ACTUATOR_MAX_SPEED), "joint speed limits of "
          "the plan [rad/s]", lo=0.0, hi=ACTUATOR_MAX_SPEED, lo_open=True, n=2),
    Param(P + "acceleration_limit", "floats", None, "joint acceleration limits of the plan [rad/s^2]", lo=0.0,
          lo_open=True, n=2, default_doc="the torque headroom's (planning.timing)"),
    Param(P + "joint_limits.lower", "floats", DEFAULT_LOWER, "lower joint limits [rad]", n=2),
    Param(P + "joint_limits.upper", "floats", DEFAULT_UPPER, "upper joint limits [rad]", n=2),
    Param(P + "obstacles", "strs", (), "the obstacles' names, each with a circle or a polygon below",
          distinct=True),
    Param(P + "obstacle.<name>.circle", "floats", None, "a circular obstacle [x, y, r] [m]", n=3,
          default_doc="one of circle, polygon"),
    Param(P + "obstacle.<name>.polygon", "floats", None, "a simple polygon [x0, y0, x1, y1, ...] [m]",
          default_doc="one of circle, polygon"),
    _rrt("step_rad", "RRT-Connect's extension step in joint space [rad]"),
    _rrt("resolution_m", "no arm point moves more than this between checked configurations [m]"),
    _rrt("margin_m", "clearance beyond the link radius [m]", lo_open=False),
    _rrt("link_radius", "the links' radius for collisions [m]", lo_open=False,
         default_doc="half of water.link_diameter"),
    _rrt("max_time_s", "wall-time safety stop of the search [s]"),
    _rrt("max_iterations", "RRT-Connect iterations"),
    _rrt("shortcut_iterations", "shortcutting iterations on the path found"),
), "planner", (P,))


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
    PLANNER.check_known(params, {f"{P}obstacle.{n}.{kind}" for n in names for kind in ("circle", "polygon")})


def obstacles_from_params(params: Mapping[str, Any]) -> list[Obstacle]:
    """``reference.planned.obstacles`` names, each with exactly one ``circle`` or ``polygon``."""
    names = PLANNER[P + "obstacles"].read(params)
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
    lower = PLANNER[P + "joint_limits.lower"].read(params)
    upper = PLANNER[P + "joint_limits.upper"].read(params)
    try:
        kin = Kinematics(arm, lower, upper)
    except ValueError as exc:
        raise ConfigError(f"config keys '{P}joint_limits.*': {exc}") from exc
    kw: dict[str, Any] = {}
    for k in (*_RRT_FLOATS, *_RRT_INTS):
        decl = PLANNER[f"{P}rrt.{k}"]
        # link_radius: the 60 mm cylinders of arm.yaml
        kw[k] = decl.read(params, float(arm.link_diameter.max()) / 2.0) if k == "link_radius" else decl.read(params)
    kw["elbow"] = PLANNER[P + "elbow"].read(params)
    return JointSpacePlanner(kin, obstacles_from_params(params), PlannerConfig(**kw)), arm


def planned_reference(params: Mapping[str, Any], start: Sequence[float] | None = None,
                      t0: float | None = None) -> PlannedReference:
    """Plan and time-parameterize from a ``reference_node`` params section.

    ``start`` overrides ``reference.planned.start`` (e.g. the measured joint state);
    ``t0`` overrides ``start_delay_s`` as the time the motion begins. Raises ``ConfigError``
    for bad config and ``PlanningError`` (with ``reason``) when no plan exists.
    """
    planner, arm = planner_from_params(params)
    q0 = start if start is not None else PLANNER[P + "start"].read(params)
    goal = PLANNER[P + "goal"].read(params)
    seed = PLANNER[P + "seed"].read(params)
    delay = PLANNER[P + "start_delay_s"].read(params) if t0 is None else float(t0)
    profile = PLANNER[P + "profile"].read(params)
    vel = PLANNER[P + "velocity_limit"].read(params)
    acc_key = P + "acceleration_limit"
    acc = PLANNER[acc_key].read(params) if params.get(acc_key) is not None else None
    limits = TimingLimits.of(vel, acc, arm)
    plan = planner.plan_to_point(q0, goal, np.random.default_rng(seed))
    return PlannedReference(plan, TimedPath(plan.path, limits, profile, t0=delay), planner.kin, goal)
