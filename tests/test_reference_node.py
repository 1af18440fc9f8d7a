"""reference_node over DDS, alone, on the wall clock, beside a stand-in plant (its engagement and
one joint state): it follows the measured pose while the plant is disarmed and refuses input then;
armed, it holds the pose until started, then approaches Eq. 17's first point within the approach
limits without a jump. Its run-time sources: a JointTrajectory takes over without a jump and is
followed to its end; a bad one is rejected with the reason logged and the reference keeps going; a
reachable tip goal is planned and reached, an unreachable one rejected; a hold brings it to rest."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import call_trigger, engagement_msg, fake_plant_engagement
from uwarm_core.engagement import HOLD_SERVICE, START_SERVICE
from uwarm_ros.rosutil import spin_until

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.05
L1, L2 = 0.32, 0.32  # config/arm.yaml arm.link_length (paper Table 1)


def _spin(rclpy, node, cond, timeout: float) -> bool:
    """Spin the test's node on the global executor (rclpy_context) until ``cond()``."""
    return spin_until(node, cond, timeout, step_s=0.01)


def _tip(q) -> np.ndarray:
    return np.array([L1 * math.cos(q[0]) + L2 * math.cos(q[0] + q[1]),
                     L1 * math.sin(q[0]) + L2 * math.sin(q[0] + q[1])])


@pytest.mark.timeout(90)
def test_trajectory_and_goal_sources_at_run_time(ros_workspace, domain, rclpy_context):
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from uwarm_msgs.msg import JointReference

    node = rclpy_context.create_node("reference_test_peer")
    plant = fake_plant_engagement(node, "DISARMED", 0)
    pub_state = node.create_publisher(JointState, "/joint_states", 10)
    refs: list[JointReference] = []
    node.create_subscription(JointReference, "/reference", refs.append, 1000)
    pub_traj = node.create_publisher(JointTrajectory, "/reference/trajectory", 10)
    pub_goal = node.create_publisher(PointStamped, "/reference/goal", 10)
    proc = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_control", "reference_node",
                             "--ros-args", "--params-file", str(ROOT / "config" / "arm.yaml"),
                             "--params-file", str(ROOT / "config" / "reference.yaml")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def wait_matched(pub) -> None:
        assert _spin(rclpy_context, node, lambda: pub.get_subscription_count() > 0, 30), "no reader"

    def pos(i: int = -1) -> np.ndarray:
        return np.asarray(refs[i].position, dtype=float)

    def spin_for(n: int) -> None:  # n more references (the node's own rate, not a wall-time claim)
        k = len(refs) + n
        assert _spin(rclpy_context, node, lambda: len(refs) >= k, 30), "reference stopped"

    pose = [1.0, 0.2]
    try:
        wait_matched(pub_state)
        # As a plant does, until the node uses one: it uses no state before it follows a plant's
        # engagement (uwarm_core.plant_source), and the two topics match in either order.
        state = JointState(name=["joint1", "joint2"], position=pose, velocity=[0.0, 0.0])
        assert _spin(rclpy_context, node, lambda: len(refs) >= 10 or pub_state.publish(state), 30), \
            "reference_node did not publish"
        wait_matched(pub_traj)
        wait_matched(pub_goal)
        assert list(refs[-1].name) == ["joint1", "joint2"]
        # 0. Disarmed: the measured pose at rest; input and starts are refused.
        np.testing.assert_allclose(pos(), pose, atol=1e-12)
        assert list(refs[-1].velocity) == [0.0, 0.0]
        ok, msg = call_trigger(node, START_SERVICE)
        assert not ok and "not armed" in msg, msg
        pub_traj.publish(JointTrajectory(joint_names=["joint1", "joint2"], points=[
            JointTrajectoryPoint(positions=[0.6, 0.0], time_from_start=Duration(sec=1))]))
        spin_for(10)
        np.testing.assert_allclose(pos(), pose, atol=1e-12)
        # Armed: it holds there until started; started, it approaches Eq. 17's first point smoothly,
        # within the approach limits (config/reference.yaml approach.*), then runs Eq. 17 from t = 0.
        plant.publish(engagement_msg("ARMED", 1))
        spin_for(10)
        np.testing.assert_allclose(pos(), pose, atol=1e-12)
        n_start = len(refs)
        ok, msg = call_trigger(node, START_SERVICE)
        assert ok and "approach" in msg, msg
        spin_for(100)  # 5 s: the ~1.5 s approach and Eq. 17's first seconds
        moving = refs[n_start - 3:]
        assert _kink(moving) < 0.01
        assert np.abs([r.velocity for r in moving[:30]]).max() <= 0.5 + 1e-9
        assert np.abs([r.acceleration for r in moving[:30]]).max() <= 1.0 + 1e-9
        assert np.abs(np.array([r.position for r in moving]) - pose).max() > 0.1  # it did go somewhere

        # 1. A JointTrajectory takes over from where Eq. 17 is, continuously, and is followed.
        target = [0.3, -0.4]
        traj = JointTrajectory(joint_names=["joint1", "joint2"], points=[
            JointTrajectoryPoint(positions=[0.6, 0.0], velocities=[0.0, 0.0], time_from_start=Duration(sec=1)),
            JointTrajectoryPoint(positions=target, velocities=[0.0, 0.0], time_from_start=Duration(sec=2))])
        n_before = len(refs)
        pub_traj.publish(traj)
        spin_for(60)  # past the trajectory's 2 s end
        np.testing.assert_allclose(pos(), target, atol=1e-9)  # there, and holding
        # No jump at the take-over (or anywhere): each message follows from the previous one's
        # position, velocity and acceleration over the stamp interval up to the acceleration steps
        # at knots (cubic segments; measured 0.02 rad), never by the ~0.7 rad from Eq. 17 to the
        # first point.
        assert _kink(refs[n_before - 5:]) < 0.05
        assert np.abs(pos(n_before - 1) - [0.6, 0.0]).max() > 0.2  # it did have somewhere to go

        # 2. Wrong joint names: rejected, the reference keeps going (holding the target).
        n_before = len(refs)
        pub_traj.publish(JointTrajectory(joint_names=["shoulder", "elbow"], points=[
            JointTrajectoryPoint(positions=[0.0, 0.0], time_from_start=Duration(sec=1))]))
        spin_for(30)
        assert len(refs) >= n_before + 30
        np.testing.assert_allclose(np.array([r.position for r in refs[n_before:]]),
                                   np.tile(target, (len(refs) - n_before, 1)), atol=1e-9)

        # 3. An unreachable goal (beyond l1 + l2 = 0.64 m): rejected, the reference unchanged.
        n_before = len(refs)
        pub_goal.publish(PointStamped(point=_point(1.0, 1.0)))
        spin_for(20)
        np.testing.assert_allclose(pos(), target, atol=1e-9)

        # 4. A reachable goal: planned from the current reference, and the tip gets there.
        goal = (0.35, 0.3)
        n_before = len(refs)
        pub_goal.publish(PointStamped(point=_point(*goal)))
        assert _spin(rclpy_context, node, lambda: np.linalg.norm(_tip(pos()) - goal) < 1e-3
                     and len(refs) > n_before + 5, 60), (pos(), _tip(pos()))
        assert _kink(refs[n_before - 5:]) < 0.03  # the plan starts where, and as, the reference was

        # 5. A hold brings it to rest where it is, and it stays there.
        ok, msg = call_trigger(node, HOLD_SERVICE)
        assert ok and "holding" in msg, msg
        spin_for(40)
        assert list(refs[-1].velocity) == [0.0, 0.0] and list(refs[-1].acceleration) == [0.0, 0.0]
        held = pos()
        spin_for(10)
        np.testing.assert_allclose(pos(), held, atol=1e-12)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert "trajectory accepted" in out, out
    assert "trajectory rejected: refused: the plant is not armed" in out, out
    rejected = [line for line in out.splitlines() if "trajectory rejected" in line and "not armed" not in line]
    assert rejected and "shoulder" in rejected[0] and "the reference keeps going" in rejected[0], out
    unreachable = [line for line in out.splitlines() if "(1.000, 1.000)" in line or "unreachable" in line]
    assert unreachable and "the reference keeps going" in unreachable[0], out
    assert "goal (0.350, 0.300) m planned" in out, out


def _kink(refs: list) -> float:
    """Largest position jump between messages, beyond what each message's own velocity and
    acceleration predict over the stamp interval (so timer jitter under load does not count)."""
    t = np.array([r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in refs])
    q = np.array([r.position for r in refs])
    v = np.array([r.velocity for r in refs])
    a = np.array([r.acceleration for r in refs])
    h = np.diff(t)[:, None]
    predicted = q[:-1] + v[:-1] * h + 0.5 * a[:-1] * h * h
    return float(np.abs(q[1:] - predicted).max())


def _point(x: float, y: float):
    from geometry_msgs.msg import Point

    return Point(x=x, y=y, z=0.0)
