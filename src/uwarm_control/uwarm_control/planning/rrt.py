"""RRT-Connect in joint space with path shortcutting (Kuffner & LaValle 2000). Pure numpy.

A configuration is valid when it is within the joint limits and no link (capsule) touches an
obstacle. Edges are straight lines in joint space, checked at configurations spaced so that no
point of the arm moves more than ``resolution_m`` between two checks: a point at distance s
along link 2 moves at most (l1 + l2)|dq1| + l2|dq2| (arc length) for a joint step dq, so
n = ceil(((l1 + l2)|dq1| + l2|dq2|) / resolution_m) steps are used. Every point of the
continuous motion is then within resolution_m / 2 of the same material point at a checked
configuration, so checking with radius ``link_radius + margin_m + resolution_m / 2`` proves
the continuous edge free at radius ``link_radius + margin_m``: the check is conservative, not
sampled luck. Nodes are checked the same way, so start and goal need that clearance too.

Determinism: all randomness comes from the numpy Generator passed in, so the same seed gives
the same plan, provided the iteration budget (not the wall-time budget) ends the search.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .collision import CollisionChecker, Obstacle
from .kinematics import Kinematics, KinematicsError

ElbowChoice = Literal["auto", "up", "down"]

REASONS = (
    "invalid_input",        # NaN/inf or wrong shape
    "start_outside_limits",
    "start_in_collision",
    "unreachable_goal",     # outside the annulus, or every IK solution outside the joint limits
    "goal_in_obstacle",     # the target point itself lies in (or within a link radius of) an obstacle
    "goal_in_collision",    # the tip is free but every IK configuration has a link in an obstacle
    "no_path",              # budget (iterations or time) exhausted
)


class PlanningError(Exception):
    """Planning failed; ``reason`` is one of ``REASONS``, the message says what and where."""

    def __init__(self, reason: str, message: str) -> None:
        assert reason in REASONS, reason
        super().__init__(f"{reason}: {message}")
        self.reason = reason


@dataclass(frozen=True)
class PlannerConfig:
    # Extension step in joint space [rad]. Assumption: 0.15 rad moves the tip <= 0.1 m, about
    # an obstacle's size in paper_rrt, so trees can pass between obstacles.
    step_rad: float = 0.15
    # Edge check resolution [m] (see module docstring). Assumption: 10 mm, a third of the link
    # radius; it inflates the checked radius by 5 mm.
    resolution_m: float = 0.01
    margin_m: float = 0.0        # extra clearance beyond the link radius [m]
    link_radius: float | None = None  # m; None: half of ArmParams water.link_diameter (60 mm -> 0.03)
    max_iterations: int = 5000   # RRT-Connect iterations (one sample each)
    max_time_s: float = 10.0     # wall-time safety stop; the iteration budget should bind
    shortcut_iterations: int = 200
    elbow: ElbowChoice = "auto"

    def __post_init__(self) -> None:
        for name in ("step_rad", "resolution_m", "max_time_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"planner {name} = {v!r} must be finite and > 0")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ValueError(f"planner margin_m = {self.margin_m!r} must be finite and >= 0")
        if self.link_radius is not None and not (math.isfinite(self.link_radius) and self.link_radius >= 0):
            raise ValueError(f"planner link_radius = {self.link_radius!r} must be finite and >= 0")
        for name in ("max_iterations", "shortcut_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"planner {name} = {v!r} must be an integer >= 0")
        if self.elbow not in ("auto", "up", "down"):
            raise ValueError(f"planner elbow = {self.elbow!r} must be 'auto', 'up' or 'down'")


@dataclass
class PlanResult:
    path: np.ndarray            # (K, 2) joint waypoints after shortcutting [rad], start ... goal
    raw_path: np.ndarray        # (K0, 2) the RRT-Connect path before shortcutting
    goal_q: np.ndarray          # (2,) the goal configuration reached
    elbow: str                  # its elbow ("up" / "down")
    iterations: int
    nodes: int
    planning_time_s: float
    direct: bool = False        # the straight joint-space edge was free (no tree grown)
    tip_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # FK of path


class _Tree:
    def __init__(self, roots: np.ndarray) -> None:
        cap = 1024
        self.q = np.empty((cap, 2))
        self.parent = np.empty(cap, dtype=int)
        self.n = len(roots)
        self.q[: self.n] = roots
        self.parent[: self.n] = -1

    def add(self, q: np.ndarray, parent: int) -> int:
        if self.n == len(self.q):
            self.q = np.vstack((self.q, np.empty_like(self.q)))
            self.parent = np.concatenate((self.parent, np.empty_like(self.parent)))
        self.q[self.n] = q
        self.parent[self.n] = parent
        self.n += 1
        return self.n - 1

    def nearest(self, q: np.ndarray) -> int:
        d = self.q[: self.n] - q
        return int(np.argmin(np.einsum("ij,ij->i", d, d)))

    def branch(self, i: int) -> list[np.ndarray]:
        out = []
        while i >= 0:
            out.append(self.q[i].copy())
            i = int(self.parent[i])
        return out  # node ... root


class JointSpacePlanner:
    """Plans collision-free joint paths for the 2-link arm among task-plane obstacles."""

    def __init__(self, kinematics: Kinematics, obstacles: Iterable[Obstacle],
                 config: PlannerConfig | None = None, link_radius_default: float = 0.03) -> None:
        self.kin = kinematics
        self.config = config or PlannerConfig()
        base_radius = self.config.link_radius if self.config.link_radius is not None else link_radius_default
        self.link_radius = float(base_radius)
        self.clearance = self.link_radius + self.config.margin_m  # what the path is proven to keep
        self.checker = CollisionChecker(obstacles, kinematics.forward,
                                        radius=self.clearance + 0.5 * self.config.resolution_m)
        self._sweep = np.array((kinematics.l1 + kinematics.l2, kinematics.l2))

    # ------------------------------------------------------------------ validity
    def edge_configs(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        """The configurations an edge check visits (both ends included)."""
        dq = qb - qa
        n = max(1, math.ceil(float(self._sweep @ np.abs(dq)) / self.config.resolution_m))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        return qa + s * dq

    def edge_free(self, qa: np.ndarray, qb: np.ndarray) -> bool:
        """Straight joint-space edge; limits are a box (convex), so its ends suffice for them."""
        if not (self.kin.within_limits(qa) and self.kin.within_limits(qb)):
            return False
        return not bool(np.any(self.checker.collides(self.edge_configs(qa, qb))))

    def path_free(self, path: np.ndarray) -> bool:
        return all(self.edge_free(path[i], path[i + 1]) for i in range(len(path) - 1))

    # ------------------------------------------------------------------ goals
    def goal_configurations(self, goal_xy: Sequence[float]) -> list[tuple[str, np.ndarray]]:
        """Valid IK configurations for a task-plane target, or PlanningError with the reason."""
        g = np.asarray(goal_xy, dtype=float)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise PlanningError("invalid_input", f"goal {goal_xy!r} must be 2 finite numbers (x, y) [m]")
        try:
            sols = self.kin.inverse(g)
        except KinematicsError as exc:
            raise PlanningError("unreachable_goal", str(exc)) from exc
        hit = self.checker.point_in_obstacle(g, margin=self.clearance)
        if hit is not None:
            raise PlanningError("goal_in_obstacle", f"goal ({g[0]:.4f}, {g[1]:.4f}) m lies in obstacle "
                                f"'{hit.name}' or within the link clearance {self.clearance:.3f} m of it")
        wanted = [s for s in sols if self.config.elbow in ("auto", s.elbow)]
        if sols[0].singular:
            wanted = wanted[:1]  # both elbows coincide
        in_limits = [s for s in wanted if s.within_limits]
        if not in_limits:
            why = "; ".join(f"elbow {s.elbow}: {self.kin.limit_violation(s.q)}" for s in wanted)
            raise PlanningError("unreachable_goal", f"goal ({g[0]:.4f}, {g[1]:.4f}) m needs joint angles "
                                f"outside the limits ({why})")
        free = [s for s in in_limits if not self.checker.collides(s.q)]
        if not free:
            why = "; ".join(f"elbow {s.elbow}: {self.checker.explain(s.q)}" for s in in_limits)
            raise PlanningError("goal_in_collision", f"every IK solution for goal ({g[0]:.4f}, {g[1]:.4f}) m "
                                f"collides ({why})")
        return [(s.elbow, s.q) for s in free]

    def check_start(self, start: Sequence[float]) -> np.ndarray:
        q = np.asarray(start, dtype=float)
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise PlanningError("invalid_input", f"start {start!r} must be 2 finite joint angles [rad]")
        why = self.kin.limit_violation(q)
        if why:
            raise PlanningError("start_outside_limits", f"start {q.tolist()}: {why}")
        if self.checker.collides(q):
            raise PlanningError("start_in_collision", f"start {q.tolist()}: {self.checker.explain(q)}")
        return q

    # ------------------------------------------------------------------ planning
    def plan_to_point(self, start: Sequence[float], goal_xy: Sequence[float],
                      rng: np.random.Generator) -> PlanResult:
        """Start configuration -> a configuration whose tip is at ``goal_xy``."""
        q0 = self.check_start(start)
        goals = self.goal_configurations(goal_xy)
        return self._plan(q0, goals, rng)

    def plan(self, start: Sequence[float], goal_q: Sequence[float], rng: np.random.Generator) -> PlanResult:
        """Start configuration -> goal configuration."""
        q0 = self.check_start(start)
        g = np.asarray(goal_q, dtype=float)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise PlanningError("invalid_input", f"goal configuration {goal_q!r} must be 2 finite angles")
        why = self.kin.limit_violation(g)
        if why:
            raise PlanningError("unreachable_goal", f"goal configuration {g.tolist()}: {why}")
        if self.checker.collides(g):
            raise PlanningError("goal_in_collision", f"goal configuration {g.tolist()}: {self.checker.explain(g)}")
        return self._plan(q0, [("up" if g[1] < 0 else "down", g)], rng)

    def _plan(self, q0: np.ndarray, goals: list[tuple[str, np.ndarray]], rng: np.random.Generator) -> PlanResult:
        t_start = time.perf_counter()
        cfg = self.config
        # Shortest straight edge first: often the answer, and it keeps "no obstacle" trivial.
        for elbow, g in sorted(goals, key=lambda eg: float(np.linalg.norm(eg[1] - q0))):
            if self.edge_free(q0, g):
                path = np.array([q0, g])
                return self._result(path, path, g, elbow, 0, 2, t_start, direct=True)

        trees = [_Tree(q0[None, :]), _Tree(np.array([g for _, g in goals]))]
        a, b = 0, 1  # tree indices: a extends, b connects
        it = 0
        for it in range(1, cfg.max_iterations + 1):
            if time.perf_counter() - t_start > cfg.max_time_s:
                break
            q_rand = rng.uniform(self.kin.lower, self.kin.upper)
            status, i_new = self._extend(trees[a], q_rand)
            if status != "trapped":
                q_new = trees[a].q[i_new]
                status_b, j = self._connect(trees[b], q_new)
                if status_b == "reached":
                    branch_a, branch_b = trees[a].branch(i_new), trees[b].branch(j)
                    # Start tree's branch reversed (start -> meeting node), then the goal tree's.
                    raw = branch_a[::-1] + branch_b[1:] if a == 0 else branch_b[::-1] + branch_a[1:]
                    raw_path = np.array(raw)
                    goal_q = raw_path[-1]
                    elbow = next(e for e, g in goals if np.array_equal(g, goal_q))
                    path = self.shortcut(raw_path, rng)
                    return self._result(path, raw_path, goal_q, elbow, it, trees[0].n + trees[1].n, t_start)
            a, b = b, a
        elapsed = time.perf_counter() - t_start
        raise PlanningError("no_path", f"no path within the budget: {it} of {cfg.max_iterations} iterations, "
                            f"{elapsed:.2f} s of {cfg.max_time_s:g} s, {trees[0].n + trees[1].n} nodes")

    def _result(self, path, raw, goal_q, elbow, it, nodes, t_start, direct=False) -> PlanResult:
        return PlanResult(path=path, raw_path=raw, goal_q=np.array(goal_q), elbow=elbow, iterations=it,
                          nodes=nodes, planning_time_s=time.perf_counter() - t_start, direct=direct,
                          tip_path=self.kin.tip(path))

    def _steer(self, q_from: np.ndarray, q_to: np.ndarray) -> tuple[np.ndarray, bool]:
        d = q_to - q_from
        dist = float(np.hypot(d[0], d[1]))
        if dist <= self.config.step_rad:
            return q_to.copy(), True
        return q_from + d * (self.config.step_rad / dist), False

    def _extend(self, tree: _Tree, q: np.ndarray) -> tuple[str, int]:
        i = tree.nearest(q)
        q_new, reached = self._steer(tree.q[i], q)
        if not self.edge_free(tree.q[i], q_new):
            return "trapped", -1
        j = tree.add(q_new, i)
        return ("reached" if reached else "advanced"), j

    def _connect(self, tree: _Tree, q: np.ndarray) -> tuple[str, int]:
        while True:
            status, j = self._extend(tree, q)
            if status != "advanced":
                return status, j

    # ------------------------------------------------------------------ shortcutting
    def shortcut(self, path: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Random shortcutting between points anywhere on the path (not only waypoints): pick
        two arc-length positions, and if the straight edge between them is free, splice it in.
        Every accepted edge is checked, so the result stays collision-free."""
        path = np.asarray(path, dtype=float)
        for _ in range(self.config.shortcut_iterations):
            if len(path) < 3:
                break
            seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
            cum = np.concatenate(([0.0], np.cumsum(seg)))
            s1, s2 = np.sort(rng.uniform(0.0, cum[-1], size=2))
            i = min(int(np.searchsorted(cum, s1, side="right")) - 1, len(seg) - 1)
            j = min(int(np.searchsorted(cum, s2, side="right")) - 1, len(seg) - 1)
            if i == j:
                continue
            p1 = path[i] + (s1 - cum[i]) / max(seg[i], 1e-12) * (path[i + 1] - path[i])
            p2 = path[j] + (s2 - cum[j]) / max(seg[j], 1e-12) * (path[j + 1] - path[j])
            # The two stubs are sub-edges of free edges, hence free in the continuum, but they are
            # checked too so the result re-validates exactly with ``path_free``.
            if self.edge_free(p1, p2) and self.edge_free(path[i], p1) and self.edge_free(p2, path[j + 1]):
                path = np.vstack((path[: i + 1], p1, p2, path[j + 1:]))
        # Then drop every waypoint the previous kept one can see past (greedy, deterministic).
        out = [path[0]]
        k = 0
        while k < len(path) - 1:
            nxt = len(path) - 1
            while nxt > k + 1 and not self.edge_free(path[k], path[nxt]):
                nxt -= 1
            out.append(path[nxt])
            k = nxt
        pruned = [out[0]] + [p for prev, p in itertools.pairwise(out) if np.linalg.norm(p - prev) > 1e-9]
        return np.array(pruned)
