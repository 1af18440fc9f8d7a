"""Planning cores (uwarm_control.planning): kinematics, collision, RRT-Connect, timing, the
paper_rrt factory. Collision-freedom of plans is verified by an independent checker written
here (dense link points, winding-number inclusion, point-to-edge distance), not the planner's."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from uwarm_control.planning import (
    PlanningError,
    obstacles_from_params,
    planned_reference,
    planner_from_params,
)
from uwarm_control.planning.collision import (
    Circle,
    CollisionChecker,
    Polygon,
    circle_from_list,
    point_segment_distance,
    polygon_from_list,
    segment_segment_distance,
)
from uwarm_control.planning.kinematics import Kinematics, KinematicsError
from uwarm_control.planning.rrt import JointSpacePlanner, PlannerConfig
from uwarm_control.planning.timing import (
    ACTUATOR_MAX_SPEED,
    TimedPath,
    TimingLimits,
    torque_acceleration_limit,
)
from uwarm_core.config import ConfigError, load_params
from uwarm_core.model import ArmModel, ArmParams

KIN = Kinematics()


# ------------------------------------------------------------------ kinematics
def test_fk_equals_arm_model():
    model = ArmModel(ArmParams())
    rng = np.random.default_rng(0)
    qs = rng.uniform(-math.pi, math.pi, size=(200, 2))
    elbow, tip = KIN.forward(qs)
    for q, e, t in zip(qs, elbow, tip, strict=True):
        e_ref, t_ref = model.forward_kinematics(q)
        np.testing.assert_allclose(e, e_ref, atol=1e-14)
        np.testing.assert_allclose(t, t_ref, atol=1e-14)


def test_fk_uses_configured_link_lengths():
    kin = Kinematics(ArmParams(link_length=(0.5, 0.2)))
    np.testing.assert_allclose(kin.tip([0.0, 0.0]), [0.7, 0.0])
    assert kin.r_min == pytest.approx(0.3)


@pytest.mark.parametrize("elbow", ["up", "down"])
def test_ik_round_trip_over_workspace(elbow):
    # Grid over the annulus, including points near (not on) both boundaries.
    n = 0
    for r in np.linspace(1e-3, 0.64 - 1e-9, 25):
        for phi in np.linspace(-math.pi, math.pi, 37):
            p = (r * math.cos(phi), r * math.sin(phi))
            sol = KIN.inverse_elbow(p, elbow)
            assert np.all(np.isfinite(sol.q))
            np.testing.assert_allclose(KIN.tip(sol.q), p, atol=1e-9)
            assert sol.q[1] <= 1e-12 if elbow == "up" else sol.q[1] >= -1e-12
            n += 1
    assert n == 25 * 37


def test_ik_of_fk_recovers_configuration_with_its_elbow():
    rng = np.random.default_rng(1)
    for q in rng.uniform([-math.pi, -2.8], [math.pi, 2.8], size=(300, 2)):
        if abs(q[1]) < 1e-3:
            continue
        elbow = "up" if q[1] < 0 else "down"
        sol = KIN.inverse_elbow(KIN.tip(q), elbow)
        np.testing.assert_allclose(sol.q, q, atol=1e-8)
        assert sol.within_limits


def test_ik_elbow_up_is_above_the_line_for_a_tip_on_the_right():
    up, down = KIN.inverse((0.4, 0.0))
    assert KIN.forward(up.q)[0][1] > 0 > KIN.forward(down.q)[0][1]


def test_ik_singular_straight_and_folded():
    straight = KIN.inverse((0.0, 0.64))
    assert all(s.singular for s in straight)
    np.testing.assert_allclose(straight[0].q, [math.pi / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(straight[0].q, straight[1].q, atol=1e-12)
    # Rounding just outside the annulus is snapped, not NaN.
    sol = KIN.inverse((0.64 + 1e-10, 0.0))
    assert np.all(np.isfinite(sol[0].q))
    # Folded (r = 0 with l1 = l2): q1 arbitrary -> 0, flagged singular, outside |q2| <= 2.8.
    folded = KIN.inverse((0.0, 0.0))
    assert folded[0].singular and not folded[0].within_limits
    assert np.all(np.isfinite(folded[0].q))
    assert abs(np.linalg.det(KIN.jacobian(straight[0].q))) < 1e-12


def test_ik_unreachable_and_invalid():
    with pytest.raises(KinematicsError) as exc:
        KIN.inverse((0.7, 0.0))
    assert exc.value.reason == "unreachable" and "annulus" in str(exc.value)
    kin = Kinematics(ArmParams(link_length=(0.4, 0.2)))
    with pytest.raises(KinematicsError, match="annulus"):
        kin.inverse((0.1, 0.0))  # inside the hole r < |l1 - l2|
    with pytest.raises(KinematicsError) as exc:
        KIN.inverse((math.nan, 0.0))
    assert exc.value.reason == "invalid"


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    for q in rng.uniform(-3, 3, size=(20, 2)):
        h = 1e-6
        num = np.column_stack([(KIN.tip(q + h * e) - KIN.tip(q - h * e)) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(KIN.jacobian(q), num, atol=1e-8)
        assert np.linalg.det(KIN.jacobian(q)) == pytest.approx(0.32 * 0.32 * math.sin(q[1]), abs=1e-12)


def test_joint_limits():
    assert KIN.within_limits([0.0, 2.7]) and not KIN.within_limits([0.0, 2.9])
    assert "joint2" in KIN.limit_violation([0.0, 2.9])
    assert KIN.limit_violation([0.0, 0.0]) is None
    with pytest.raises(ValueError):
        Kinematics(lower=(0, 0), upper=(0, 1))


# ------------------------------------------------------------------ collision primitives
def test_point_and_segment_distances():
    a, b = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    assert point_segment_distance(np.array([0.5, 0.3]), a, b) == pytest.approx(0.3)
    assert point_segment_distance(np.array([2.0, 0.0]), a, b) == pytest.approx(1.0)
    assert segment_segment_distance(a, b, np.array([0.5, -1.0]), np.array([0.5, 1.0])) == 0.0  # crossing
    assert segment_segment_distance(a, b, np.array([0.5, 0.2]), np.array([0.5, 1.0])) == pytest.approx(0.2)
    assert segment_segment_distance(a, b, np.array([0.5, 0.0]), np.array([3.0, 0.0])) == 0.0  # collinear overlap


def test_segment_circle():
    c = Circle((0.5, 0.2), 0.1)
    a, b = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.2]]), np.array([[1.0, 0.0], [1.0, 0.3], [0.5, 0.21]])
    d = c.segment_distance(a, b)
    assert d[0] == pytest.approx(0.1)
    assert d[1] == 0.0      # passes through the disc
    assert d[2] == 0.0      # wholly inside


def test_segment_concave_polygon():
    # A "U" (concave): the notch between x = 0.1..0.2, y > 0.1 is free.
    u = Polygon(((0, 0), (0.3, 0), (0.3, 0.3), (0.2, 0.3), (0.2, 0.1), (0.1, 0.1), (0.1, 0.3), (0, 0.3)))
    notch = u.segment_distance(np.array([[0.15, 0.2]]), np.array([[0.15, 0.5]]))
    assert notch[0] == pytest.approx(0.05)
    inside = u.segment_distance(np.array([[0.05, 0.05]]), np.array([[0.06, 0.06]]))
    assert inside[0] == 0.0
    across = u.segment_distance(np.array([[-1.0, 0.2]]), np.array([[1.0, 0.2]]))
    assert across[0] == 0.0
    assert u.contains(np.array([[0.05, 0.2], [0.15, 0.2], [0.25, 0.05]])).tolist() == [True, False, True]


def test_bad_obstacles_rejected():
    with pytest.raises(ValueError, match="radius"):
        circle_from_list([0, 0, -1])
    with pytest.raises(ValueError, match="flat list"):
        polygon_from_list([0, 0, 1, 1])
    with pytest.raises(ValueError, match="cross"):
        polygon_from_list([0, 0, 1, 1, 1, 0, 0, 1])  # bow-tie
    with pytest.raises(ValueError, match="zero area"):
        polygon_from_list([0, 0, 1, 0, 2, 0])


def test_checker_checks_links_not_only_tip():
    # Obstacle across link 1's middle, far from the tip.
    chk = CollisionChecker([Circle((0.16, 0.0), 0.02, "post")], KIN.forward, radius=0.03)
    q = np.array([0.0, math.pi / 2])  # link 1 along +x, link 2 straight up from (0.32, 0)
    assert chk.collides(q)
    assert "link 1" in chk.explain(q) and "post" in chk.explain(q)
    assert not chk.collides(np.array([math.pi / 2, 0.0]))
    batch = chk.collides(np.array([q, [math.pi / 2, 0.0]]))
    assert batch.tolist() == [True, False]


# ------------------------------------------------------------------ independent geometry (test-only)
# Written separately from uwarm_control.planning.collision: winding-number inclusion instead of
# ray casting, and a loop over dense points on each link instead of segment-segment distances.
def _winding_inside(p, verts) -> np.ndarray:
    """Winding number != 0 for points p (N, 2) (Sunday's crossing rule)."""
    p = np.atleast_2d(p)
    wn = np.zeros(len(p), dtype=int)
    n = len(verts)
    for i in range(n):
        (x0, y0), (x1, y1) = verts[i], verts[(i + 1) % n]
        is_left = (x1 - x0) * (p[:, 1] - y0) - (p[:, 0] - x0) * (y1 - y0)
        wn += ((y0 <= p[:, 1]) & (p[:, 1] < y1) & (is_left > 0)).astype(int)
        wn -= ((y1 <= p[:, 1]) & (p[:, 1] < y0) & (is_left < 0)).astype(int)
    return wn != 0


def _dist_point_edge(p, a, b) -> np.ndarray:
    ax, ay, bx, by = *a, *b
    vx, vy = bx - ax, by - ay
    t = np.clip(((p[:, 0] - ax) * vx + (p[:, 1] - ay) * vy) / (vx * vx + vy * vy), 0.0, 1.0)
    return np.hypot(p[:, 0] - ax - t * vx, p[:, 1] - ay - t * vy)


def independent_clearance(qs, circles, polygons, points_per_link=161) -> float:
    """Min distance from dense points on both link axes, over configurations qs (N, 2) or one
    (2,), to any obstacle (0 inside). FK written out here, not taken from the planner."""
    q = np.atleast_2d(np.asarray(qs, dtype=float))
    l1 = l2 = 0.32
    ex, ey = l1 * np.cos(q[:, 0]), l1 * np.sin(q[:, 0])
    tx, ty = ex + l2 * np.cos(q[:, 0] + q[:, 1]), ey + l2 * np.sin(q[:, 0] + q[:, 1])
    s = np.linspace(0.0, 1.0, points_per_link)[None, :]
    pts = np.concatenate([
        np.stack((ex[:, None] * s, ey[:, None] * s), axis=-1),
        np.stack((ex[:, None] + (tx - ex)[:, None] * s, ey[:, None] + (ty - ey)[:, None] * s), axis=-1),
    ], axis=1).reshape(-1, 2)
    best = math.inf
    for cx, cy, r in circles:
        best = min(best, float(np.max((np.min(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)) - r, 0.0))))
    for verts in polygons:
        if np.any(_winding_inside(pts, verts)):
            return 0.0
        best = min(best, min(float(np.min(_dist_point_edge(pts, verts[i], verts[(i + 1) % len(verts)])))
                             for i in range(len(verts))))
    return best


# ------------------------------------------------------------------ RRT-Connect on paper_rrt
ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "config" / "scenarios" / "paper_rrt.yaml"


@pytest.fixture(scope="module")
def rrt_params() -> dict:
    return load_params([ROOT / "config" / "arm.yaml", ROOT / "config" / "reference.yaml", SCEN], "reference_node")


def _geometry(params):
    circles, polygons = [], []
    for obs in obstacles_from_params(params):
        if isinstance(obs, Circle):
            circles.append((*obs.center, obs.radius))
        else:
            polygons.append([tuple(v) for v in obs.vertices])
    return circles, polygons


def test_paper_rrt_scenario_is_consistent(rrt_params):
    sim = load_params(SCEN, "sim_node")
    assert sim["initial_position"] == rrt_params["reference.planned.start"]
    assert sim["disturbance.kind"] == "none" and rrt_params["reference.kind"] == "planned"
    planner, _ = planner_from_params(rrt_params)
    circles, polygons = _geometry(rrt_params)
    assert circles and polygons
    start = np.array(rrt_params["reference.planned.start"])
    # The straight joint-space motion to either IK goal collides (checked independently), so
    # the scenario really needs the planner; and the start itself is clear.
    assert independent_clearance(start, circles, polygons) > planner.clearance
    for sol in KIN.inverse(rrt_params["reference.planned.goal"]):
        edge = start + np.linspace(0, 1, 400)[:, None] * (sol.q - start)
        assert independent_clearance(edge, circles, polygons) < planner.clearance


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 7])
def test_planned_trajectory_collision_free_independent_check(rrt_params, seed):
    params = dict(rrt_params, **{"reference.planned.seed": seed})
    ref = planned_reference(params)
    planner, _ = planner_from_params(params)
    circles, polygons = _geometry(params)
    # Sample the timed trajectory so the tip moves <= 2 mm per sample (0.64 m * 0.4 rad/s * dt).
    dt = 0.002 / (0.64 * 0.4 * 2)
    ts = np.arange(0.0, ref.end_time + 0.5, dt)
    worst = independent_clearance(np.array([ref.sample(t)[0] for t in ts]), circles, polygons, 129)
    # The planner proves link_radius + margin for the continuous path; allow 2 mm for sampling.
    assert worst >= planner.clearance - 0.002, worst
    np.testing.assert_allclose(KIN.tip(ref.sample(ref.end_time + 1.0)[0]), rrt_params["reference.planned.goal"],
                               atol=1e-9)
    np.testing.assert_allclose(ref.sample(0.0)[0], rrt_params["reference.planned.start"])


def test_independent_checker_sees_a_collision():
    # Sanity of the test's own geometry: link 1 through a circle, a point inside the L.
    assert independent_clearance((0.0, 0.0), [(0.2, 0.0, 0.01)], []) == 0.0
    ledge = [(0.10, 0.30), (0.25, 0.30), (0.25, 0.45), (0.20, 0.45), (0.20, 0.36), (0.10, 0.36)]
    assert _winding_inside(np.array([[0.22, 0.40], [0.15, 0.40]]), ledge).tolist() == [True, False]


def test_same_seed_same_plan(rrt_params):
    a = planned_reference(rrt_params).plan
    b = planned_reference(rrt_params).plan
    np.testing.assert_array_equal(a.path, b.path)
    np.testing.assert_array_equal(a.raw_path, b.raw_path)
    c = planned_reference(dict(rrt_params, **{"reference.planned.seed": 8})).plan
    assert not np.array_equal(a.raw_path, c.raw_path)


def test_shortcutting_shortens_and_keeps_free(rrt_params):
    planner, _ = planner_from_params(rrt_params)
    res = planner.plan_to_point(rrt_params["reference.planned.start"], rrt_params["reference.planned.goal"],
                                np.random.default_rng(0))
    length = lambda p: float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))  # noqa: E731
    assert length(res.path) < length(res.raw_path)
    assert len(res.path) <= len(res.raw_path)
    assert planner.path_free(res.path) and planner.path_free(res.raw_path)


def test_no_obstacle_gives_direct_path():
    planner = JointSpacePlanner(KIN, [], PlannerConfig())
    res = planner.plan_to_point((0.0, 0.5), (0.3, 0.3), np.random.default_rng(0))
    assert res.direct and len(res.path) == 2


def test_edge_resolution_bound():
    planner = JointSpacePlanner(KIN, [], PlannerConfig(resolution_m=0.01))
    qs = planner.edge_configs(np.array([0.0, 0.0]), np.array([1.0, -0.5]))
    elbow, tip = KIN.forward(qs)
    # No point of the arm moves more than resolution_m between checks (tip and elbow bound it).
    assert np.max(np.linalg.norm(np.diff(tip, axis=0), axis=1)) <= 0.01 + 1e-12
    assert np.max(np.linalg.norm(np.diff(elbow, axis=0), axis=1)) <= 0.01 + 1e-12


def _reason(params, **over) -> str:
    with pytest.raises(PlanningError) as exc:
        planned_reference(dict(params, **{f"reference.planned.{k}": v for k, v in over.items()}))
    return exc.value.reason


def test_failure_reasons(rrt_params):
    p = rrt_params
    assert _reason(p, goal=[0.8, 0.0]) == "unreachable_goal"
    assert _reason(p, goal=[0.03, 0.03]) == "unreachable_goal"   # in the annulus but needs |q2| > 2.8
    assert _reason(p, goal=[0.52, 0.0]) == "goal_in_obstacle"    # the pipe's centre
    assert _reason(p, goal=[0.52, 0.07]) == "goal_in_obstacle"   # within link clearance of it
    assert _reason(p, elbow="up") == "goal_in_collision"         # elbow up hits the ledge
    assert _reason(p, start=[0.0, 0.0]) == "start_in_collision"  # straight arm through the pipe
    assert _reason(p, start=[0.0, 3.0]) == "start_outside_limits"
    assert _reason(p, **{"rrt.max_iterations": 3}) == "no_path"
    with pytest.raises(PlanningError) as exc:
        planned_reference(p, start=[math.nan, 0.0])
    assert exc.value.reason == "invalid_input"
    with pytest.raises(PlanningError, match="link 2 hits 'pipe'"):
        planned_reference(p, start=[0.0, 0.0])


def test_bad_planner_config(rrt_params):
    p = rrt_params
    with pytest.raises(ConfigError, match="unknown planner config"):
        planner_from_params(dict(p, **{"reference.planned.rrt.stepsize": 0.1}))
    with pytest.raises(ConfigError, match="exactly one"):
        obstacles_from_params({"reference.planned.obstacles": ["x"]})
    with pytest.raises(ConfigError, match="radius"):
        obstacles_from_params({"reference.planned.obstacles": ["x"], "reference.planned.obstacle.x.circle": [0, 0, 0]})
    with pytest.raises(ConfigError, match="velocity_limit"):
        planned_reference(dict(p, **{"reference.planned.velocity_limit": [10.0, 1.0]}))
    with pytest.raises(ConfigError, match="max_iterations"):
        planner_from_params(dict(p, **{"reference.planned.rrt.max_iterations": 1.5}))


# ------------------------------------------------------------------ timing
def _dense(tp: TimedPath, dt=1e-4):
    ts = np.arange(tp.t0 - 0.1, tp.end_time + 0.1, dt)
    return ts, np.array([np.concatenate(tp.sample(t)) for t in ts])


@pytest.mark.parametrize("profile", ["quintic", "trapezoid"])
def test_timed_path_within_limits_and_continuous(profile):
    wp = np.array([[-0.9, 0.9], [-1.0, 1.7], [-0.2, 1.3], [-0.1, 1.3], [-0.1, 1.3], [0.5, -0.2]])
    lim = TimingLimits.of([0.4, 0.6], [0.5, 0.3])
    tp = TimedPath(wp, lim, profile, t0=1.0)
    ts, s = _dense(tp)
    dt = ts[1] - ts[0]
    assert np.all(np.abs(s[:, 2:4]) <= lim.velocity * (1 + 1e-9))
    assert np.all(np.abs(s[:, 4:6]) <= lim.acceleration * (1 + 1e-9))
    # Each segment saturates some limit (no needless slowness), and waypoints are hit at rest.
    for k in range(len(wp) - 1):
        q, dq, _ = tp.sample(tp.knots[k + 1])
        np.testing.assert_allclose(q, wp[k + 1], atol=1e-12)
        assert not dq.any()
    # Continuity: position and velocity change by at most (bounded derivative) * dt per sample.
    assert np.max(np.abs(np.diff(s[:, 0:2], axis=0))) <= np.max(np.abs(s[:, 2:4])) * dt * 1.001
    assert np.max(np.abs(np.diff(s[:, 2:4], axis=0))) <= np.max(np.abs(s[:, 4:6])) * dt * 1.001
    np.testing.assert_allclose(np.gradient(s[:, 0], dt)[1:-1], s[1:-1, 2], atol=2e-4)
    if profile == "quintic":  # acceleration continuous too (jerk bounded)
        assert np.max(np.abs(np.diff(s[:, 4:6], axis=0))) < 1e-2
    # Stays on the polyline: every sample lies on its segment.
    for t, row in zip(ts[::50], s[::50], strict=True):
        k = min(max(int(np.searchsorted(tp.knots, t, side="right")) - 1, 0), len(wp) - 2)
        a, b = wp[k], wp[k + 1]
        cross = (b - a)[0] * (row[1] - a[1]) - (b - a)[1] * (row[0] - a[0])
        assert abs(cross) < 1e-9


def test_trapezoid_is_time_optimal_single_segment():
    lim = TimingLimits.of([0.5, 0.5], [1.0, 1.0])
    tp = TimedPath(np.array([[0.0, 0.0], [1.0, 0.25]]), lim, "trapezoid")
    assert tp.duration == pytest.approx(1.0 / 0.5 + 0.5 / 1.0)  # D/v + v/a on joint 1
    tri = TimedPath(np.array([[0.0, 0.0], [0.1, 0.0]]), lim, "trapezoid")
    assert tri.duration == pytest.approx(2 * math.sqrt(0.1 / 1.0))
    quin = TimedPath(np.array([[0.0, 0.0], [1.0, 0.25]]), lim, "quintic")
    _, s = _dense(quin, 1e-4)
    assert np.max(np.abs(s[:, 2])) == pytest.approx(0.5, rel=1e-3)  # velocity-limited segment


def test_default_limits_from_actuators():
    lim = TimingLimits.of()
    np.testing.assert_allclose(lim.velocity, [ACTUATOR_MAX_SPEED] * 2)
    assert pytest.approx(6.2832, abs=1e-4) == ACTUATOR_MAX_SPEED
    a = torque_acceleration_limit()
    np.testing.assert_allclose(lim.acceleration, a)
    assert 5.0 < a[0] < 12.0
    # By construction: half the torque headroom suffices at the worst q for |ddq| = a.
    model = ArmModel(ArmParams())
    grid = np.linspace(-math.pi, math.pi, 37)
    g_max = np.max([np.abs(model.gravity((q1, q2))) for q1 in grid for q2 in grid], axis=0)
    for q2 in grid:
        M = np.abs(model.mass_matrix((0.0, q2)))
        assert np.all(M @ a <= 0.5 * (np.array([28.0, 11.0]) - g_max) + 1e-9)
    with pytest.raises(ValueError, match="exceed"):
        TimingLimits.of([7.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError):
        TimingLimits.of([1.0, 1.0], [0.0, 1.0])


def test_planned_reference_holds_before_and_after(rrt_params):
    ref = planned_reference(rrt_params)
    q, dq, ddq = ref.sample(0.5)
    np.testing.assert_allclose(q, rrt_params["reference.planned.start"])
    assert not dq.any() and not ddq.any()
    ts, tips = ref.tip_path(0.05)
    assert ts[0] == pytest.approx(1.0) and tips.shape == (len(ts), 2)
    override = planned_reference(rrt_params, t0=3.0)
    np.testing.assert_allclose(override.sample(2.9)[0], rrt_params["reference.planned.start"])


def test_fast_collides_equals_exact_distances(rrt_params):
    planner, _ = planner_from_params(rrt_params)
    chk = planner.checker
    qs = np.random.default_rng(5).uniform([-math.pi, -2.8], [math.pi, 2.8], size=(5000, 2))
    exact = np.any(chk.link_distances(qs) <= chk.radius, axis=(1, 2))
    np.testing.assert_array_equal(chk.collides(qs), exact)
    assert 0 < exact.sum() < len(qs)
