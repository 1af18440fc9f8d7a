"""sim_node over DDS, on the wall clock, as a plant: it starts disarmed with the arm resting at the
start pose, arms only through /plant/arm, rejects a NaN command (counted, logged, the last valid one
held), and keeps the rig's command deadline: no fresh command for 3 periods means zero torque,
disarmed, and commands ignored until it is armed again."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import call_trigger
from uwarm_core.engagement import ARM_SERVICE, DISARM_SERVICE, ENGAGEMENT_TOPIC, TORQUE_OFF_SERVICE

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.mark.timeout(120)
def test_engagement_nan_command_and_deadline(ros_workspace, domain, rclpy_context, tmp_path) -> None:
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
    from sensor_msgs.msg import JointState
    from uwarm_core.config import load_params
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_sim.plant import make_plant

    from uwarm_msgs.msg import Engagement, JointTorqueCommand

    rclpy = rclpy_context
    scenario = CONFIG / "scenarios" / "paper_nominal.yaml"
    files = [CONFIG / "arm.yaml", CONFIG / "sim.yaml", scenario]
    # The torque that holds the arm where it starts: it stays slow, so the drive applies it exactly.
    plant = make_plant(load_params(files, "sim_node"))
    q0 = plant.q.tolist()
    hold = plant.model.gravity(plant.q).tolist()

    # Node-named section, last: it overrides the files' sim_node sections (-p would not).
    overrides = tmp_path / "realtime.yaml"
    overrides.write_text("sim_node:\n  ros__parameters:\n    clock_mode: realtime\n    duration_s: 60.0\n")
    cmd = [sys.executable, "-m", "uwarm_sim.sim_node", "--ros-args"]
    for f in [*files, overrides]:
        cmd += ["--params-file", str(f)]
    sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    node = rclpy.create_node("sim_plant_probe")
    answer: list[list[float] | None] = [None]  # what the test's "controller" answers each state with
    try:
        states: list[JointState] = []
        engagement: list[Engagement] = []
        qos = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)
        pub = node.create_publisher(JointTorqueCommand, "/joint_command", qos)

        def on_state(m: JointState) -> None:
            states.append(m)
            if answer[0] is not None:
                msg = JointTorqueCommand(name=["joint1", "joint2"], effort=answer[0], controller="test")
                msg.header.stamp = m.header.stamp
                pub.publish(msg)

        node.create_subscription(JointState, "/joint_states", on_state, qos)
        node.create_subscription(Engagement, ENGAGEMENT_TOPIC, engagement.append, ENGAGEMENT_QOS)

        def spin_until(cond, timeout: float = 30.0) -> None:
            end = time.monotonic() + timeout
            while not cond():
                assert time.monotonic() < end and sim.poll() is None, f"timed out (sim exit {sim.poll()})"
                rclpy.spin_once(node, timeout_sec=0.01)

        def more_states(n: int) -> list[JointState]:
            k = len(states)
            spin_until(lambda: len(states) >= k + n)
            return states[k:]

        # Disarmed at start: the arm rests at the start pose (time runs, the arm does not), no torque.
        spin_until(lambda: engagement and len(states) >= 20 and pub.get_subscription_count() >= 1)
        assert engagement[-1].state == "DISARMED" and engagement[-1].plant == "sim"
        answer[0] = hold  # commands to a disarmed plant are ignored
        for m in more_states(10):
            np.testing.assert_array_equal(m.position, q0)
            assert list(m.effort) == [0.0, 0.0]

        # A person's `uwarm arm` with no controller that follows the plant: refused before it asks,
        # saying what is missing (the test's probe publishes commands but reads no reference).
        # The probe keeps taking states meanwhile, so what it reads next is current, not a backlog.
        person = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "arm", "--wait", "2"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        spin_until(lambda: person.poll() is not None, 60)
        said = person.communicate()[0]
        assert person.returncode == 1, said
        assert "the loop is not ready" in said and "a /reference publisher" in said, said
        more_states(2)
        assert engagement[-1].state == "DISARMED" and engagement[-1].epoch == 0

        ok, msg = call_trigger(node, ARM_SERVICE)
        assert ok and "armed (epoch 1)" in msg, msg
        spin_until(lambda: engagement[-1].state == "ARMED")
        after = more_states(10)[3:]
        for m in after:  # the held pose's torque, applied exactly
            np.testing.assert_allclose(m.effort, hold, atol=1e-12)
        # Two bad answers in a row (within the deadline): rejected, the last valid command held.
        answer[0] = [math.nan, 1.0]
        more_states(1)
        answer[0] = [0.0, math.inf]
        more_states(1)
        answer[0] = hold
        for m in more_states(5):
            np.testing.assert_allclose(m.effort, hold, atol=1e-12)
        assert engagement[-1].state == "ARMED"

        # The controller goes silent: the deadline stops the plant, with the reason, and the simulated
        # drives hold the arm where it was (their own loop: not the last command).
        answer[0] = None
        spin_until(lambda: engagement[-1].state == "HOLDING")
        assert "command deadline" in engagement[-1].reason and engagement[-1].deadline_trips == 1
        assert 29.0 < engagement[-1].hold_left_s <= 30.0 and engagement[-1].hold_timeout_s == 30.0
        held = more_states(20)
        assert np.ptp([m.position for m in held], axis=0).max() < 0.01, [m.position for m in held]
        # It comes back: ignored while holding, until armed again, which takes over from the hold.
        answer[0] = [3.0, -2.0]
        assert not any(np.allclose(m.effort, answer[0]) for m in more_states(10))
        answer[0] = hold
        ok, msg = call_trigger(node, ARM_SERVICE)
        assert ok and "epoch 2" in msg and "taking over from the hold" in msg, msg
        for m in more_states(10)[3:]:
            np.testing.assert_allclose(m.effort, hold, atol=1e-12)
        # A person's disarm holds too; torque off drops the hold at once: zero torque.
        ok, msg = call_trigger(node, DISARM_SERVICE)
        assert ok and msg.startswith("holding: requested"), msg
        ok, msg = call_trigger(node, TORQUE_OFF_SERVICE)
        assert ok and msg.endswith("torque off"), msg
        spin_until(lambda: engagement[-1].state == "DISARMED")
        assert all(list(m.effort) == [0.0, 0.0] for m in more_states(4)[1:])
    finally:
        answer[0] = None
        node.destroy_node()
        sim.send_signal(signal.SIGINT)
        try:
            out, _ = sim.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
            out, _ = sim.communicate()
    assert "rests on its stand at the scenario's start pose" in out, out[-3000:]
    assert "rejected command #1" in out, out[-3000:]
    assert "holding the last valid command" in out
    assert "command deadline: no fresh command" in out and "command ignored" in out
    assert "2 command(s) rejected" in out, out[-3000:]  # both counted (the log is throttled)
