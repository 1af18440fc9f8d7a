"""adrc_node over DDS: it commands from joint states while the plant is armed, refuses garbage, stops
when states go stale, and follows the plant's engagement (no torque and no windup while disarmed)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import engagement_msg, fake_plant_engagement

ROOT = Path(__file__).resolve().parents[1]


def _start_adrc() -> subprocess.Popen[str]:
    # Wall clock (no sim): the rig's situation; reference_sync latest, as on the rig.
    files = [a for f in ("arm", "adrc", "pd_fl", "csmc", "pid_fl", "pid")
             for a in ("--params-file", str(ROOT / "config" / f"{f}.yaml"))]
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_control", "adrc_node", "--ros-args", *files,
           "-p", "reference_sync:=latest"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.timeout(90)
def test_commands_then_stops_on_stale_state_and_refuses_nan(ros_workspace, domain, rclpy_context):
    from sensor_msgs.msg import JointState

    from uwarm_msgs.msg import JointReference, JointTorqueCommand

    node = rclpy_context.create_node("adrc_test_peer")
    fake_plant_engagement(node, "ARMED")
    pub_state = node.create_publisher(JointState, "/joint_states", 10)
    pub_ref = node.create_publisher(JointReference, "/reference", 10)
    commands: list[tuple[float, JointTorqueCommand]] = []
    node.create_subscription(JointTorqueCommand, "/joint_command",
                             lambda m: commands.append((time.monotonic(), m)), 100)
    proc = _start_adrc()
    try:
        t_end = time.monotonic() + 30
        while pub_state.get_subscription_count() < 1 or len(node.get_publishers_info_by_topic("/joint_command")) < 1:
            assert time.monotonic() < t_end, "adrc_node did not come up"
            rclpy_context.spin_once(node, timeout_sec=0.05)

        def send(position: list[float]):
            now = node.get_clock().now().to_msg()
            ref = JointReference(name=["joint1", "joint2"], position=[1.2, 0.3], velocity=[0.0, 0.0],
                                 acceleration=[0.0, 0.0])
            ref.header.stamp = now
            pub_ref.publish(ref)
            js = JointState(name=["joint1", "joint2"], position=position, velocity=[0.0, 0.0])
            js.header.stamp = now
            pub_state.publish(js)
            return now

        for _ in range(20):  # 1 s of good states at 20 Hz
            last = send([1.15, 0.28])
            t_next = time.monotonic() + 0.05
            while time.monotonic() < t_next:
                rclpy_context.spin_once(node, timeout_sec=0.01)
        # The answer to the last good state may still be on its way (a loaded machine): count
        # from after it, so only what the node sends after the good states is judged below.
        t_end = time.monotonic() + 10
        while not any(c.header.stamp == last for _, c in commands):
            assert time.monotonic() < t_end, "no command answered the last good state"
            rclpy_context.spin_once(node, timeout_sec=0.01)
        good = len(commands)
        assert good >= 15, f"only {good} commands for 20 states"
        assert all(c.controller == "adrc" and len(c.effort) == 2 for _, c in commands)
        assert any(abs(e) > 0.0 for _, c in commands for e in c.effort)

        send([float("nan"), 0.28])  # refused: no command computed from it
        t_stop = time.monotonic() + 1.0  # then silence: the node must notice (3 periods = 150 ms)
        while time.monotonic() < t_stop:
            rclpy_context.spin_once(node, timeout_sec=0.01)
        after = commands[good:]
        assert after, "no zero-torque command after the states stopped"
        _, zero = after[-1]
        assert list(zero.effort) == [0.0, 0.0]
        assert len(after) == 1, "after the stale stop the node must stop commanding"
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert "joint state refused" in out
    assert "no joint state for" in out and "commanded zero torque" in out


@pytest.mark.timeout(120)
def test_runtime_switch_is_bumpless_and_bad_gains_are_refused(ros_workspace, domain, rclpy_context):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState

    from uwarm_msgs.msg import JointReference, JointTorqueCommand

    node = rclpy_context.create_node("adrc_switch_peer")
    fake_plant_engagement(node, "ARMED")
    pub_state = node.create_publisher(JointState, "/joint_states", 10)
    pub_ref = node.create_publisher(JointReference, "/reference", 10)
    commands: list[JointTorqueCommand] = []
    node.create_subscription(JointTorqueCommand, "/joint_command", commands.append, 100)
    client = node.create_client(SetParameters, "/adrc_node/set_parameters")
    proc = _start_adrc()

    def set_param(name: str, value) -> tuple[bool, str]:
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value) if isinstance(value, str) \
            else ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(value))
        fut = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
        t_end = time.monotonic() + 10
        while not fut.done():  # the arm's states keep coming meanwhile, as on the rig (else: stale)
            assert time.monotonic() < t_end, "no answer to set_parameters"
            run(1)
        res = fut.result().results[0]
        return res.successful, res.reason

    def run(n: int) -> None:  # n samples of a slowly moving arm, one per 50 ms
        for _ in range(n):
            k = len(commands)
            t = k * 0.05
            now = node.get_clock().now().to_msg()
            ref = JointReference(name=["joint1", "joint2"], position=[1.2 + 0.1 * t, 0.3], velocity=[0.1, 0.0],
                                 acceleration=[0.0, 0.0])
            ref.header.stamp = now
            pub_ref.publish(ref)
            js = JointState(name=["joint1", "joint2"], position=[1.19 + 0.1 * t, 0.29], velocity=[0.1, 0.0])
            js.header.stamp = now
            pub_state.publish(js)
            t_next = time.monotonic() + 0.05
            while time.monotonic() < t_next:
                rclpy_context.spin_once(node, timeout_sec=0.01)

    try:
        t_end = time.monotonic() + 30
        while pub_state.get_subscription_count() < 1 or not client.service_is_ready():
            assert time.monotonic() < t_end, "adrc_node did not come up"
            rclpy_context.spin_once(node, timeout_sec=0.05)
        run(40)
        assert commands and all(c.controller == "adrc" for c in commands)
        # A gain outside its range is refused, with the key in the reason, and changes nothing.
        ok, reason = set_param("pd_fl.kp", [-1.0, 100.0])
        assert not ok and "pd_fl.kp" in reason
        ok, reason = set_param("controller", "magic")
        assert not ok and "controller" in reason
        n_before = len(commands)
        run(5)
        assert all(c.controller == "adrc" for c in commands[n_before:])
        # Switch to PD-FL: the first PD-FL command continues from the last ADRC one (the states keep
        # coming while the change is answered, so the switch may come before set_param returns).
        n_switch = len(commands)
        ok, reason = set_param("controller", "pd_fl")
        assert ok, reason
        run(20)
        after = commands[n_switch:]
        first = next(i for i, c in enumerate(after) if c.controller == "pd_fl")
        last_adrc = (commands[n_switch - 1] if first == 0 else after[first - 1]).effort
        assert (commands[n_switch - 1] if first == 0 else after[first - 1]).controller == "adrc"
        jump = [abs(a - b) for a, b in zip(after[first].effort, last_adrc, strict=True)]
        assert max(jump) < 0.02 * 28.0, f"torque jump at the switch {jump} N m"
        assert all(c.controller == "pd_fl" for c in after[first:])
        # Gains whose sampled PID loop is unstable are refused by key; then PID-FL and PID take over,
        # each matching its integral to the last command.
        ok, reason = set_param("pid.ki", [100.0, 5000.0])
        assert not ok and "'pid.kp', 'pid.ki', 'pid.kd' (joint 1)" in reason and "need ki <" in reason
        previous = "pd_fl"
        for name in ("pid_fl", "pid"):
            n_switch = len(commands)
            ok, reason = set_param("controller", name)
            assert ok, reason
            run(20)
            after = commands[n_switch:]
            first = next(i for i, c in enumerate(after) if c.controller == name)
            last = commands[n_switch - 1] if first == 0 else after[first - 1]
            assert last.controller == previous
            jump = [abs(a - b) for a, b in zip(after[first].effort, last.effort, strict=True)]
            assert max(jump) < 0.02 * 28.0, f"torque jump at the switch to {name}: {jump} N m"
            assert all(c.controller == name for c in after[first:])
            previous = name
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert "refused" in out and "accepted" in out


@pytest.mark.timeout(90)
def test_follows_the_plant_no_torque_no_windup_while_disarmed(ros_workspace, domain, rclpy_context):
    """Disarmed plant: no command, nothing integrates (a still arm 0.05 rad off its reference for 1 s
    would wind ADRC up to its torque limits). Armed: the first command is a fresh controller's for that
    state, within the slew limit from zero, and it commands every state. Disarmed again: silence."""
    import numpy as np
    from sensor_msgs.msg import JointState
    from uwarm_control.controllers import make_controller
    from uwarm_core.config import load_params

    from uwarm_msgs.msg import JointReference, JointTorqueCommand

    node = rclpy_context.create_node("adrc_engage_peer")
    plant = fake_plant_engagement(node, "DISARMED", 0)
    pub_state = node.create_publisher(JointState, "/joint_states", 10)
    pub_ref = node.create_publisher(JointReference, "/reference", 10)
    commands: list[JointTorqueCommand] = []
    node.create_subscription(JointTorqueCommand, "/joint_command", commands.append, 100)
    proc = _start_adrc()
    q, qd = [1.15, 0.28], [1.2, 0.33]  # 0.05 rad off, still

    def send() -> object:
        now = node.get_clock().now().to_msg()
        ref = JointReference(name=["joint1", "joint2"], position=qd, velocity=[0.0, 0.0], acceleration=[0.0, 0.0])
        ref.header.stamp = now
        pub_ref.publish(ref)
        js = JointState(name=["joint1", "joint2"], position=q, velocity=[0.0, 0.0], effort=[0.0, 0.0])
        js.header.stamp = now
        pub_state.publish(js)
        t_next = time.monotonic() + 0.05
        while time.monotonic() < t_next:
            rclpy_context.spin_once(node, timeout_sec=0.01)
        return now

    try:
        t_end = time.monotonic() + 30
        while pub_state.get_subscription_count() < 1 or plant.get_subscription_count() < 1:
            assert time.monotonic() < t_end, "adrc_node did not come up"
            rclpy_context.spin_once(node, timeout_sec=0.05)
        for _ in range(20):  # 1 s disarmed
            send()
        assert commands == [], "a disarmed plant got commands"
        plant.publish(engagement_msg("ARMED", 1))
        t_end = time.monotonic() + 10
        while len(commands) < 10:  # it answers the newest state at once, then every state
            assert time.monotonic() < t_end, f"only {len(commands)} commands after arming"
            send()
        # The first command is what a controller reset at this state computes: nothing was integrated.
        p = load_params([ROOT / "config" / f"{f}.yaml" for f in ("arm", "adrc", "pd_fl", "csmc", "pid_fl", "pid")],
                        "adrc_node")
        fresh = make_controller("adrc", p, 0.05)
        fresh.reset(q)
        expected = fresh.update(q, [0.0, 0.0], qd, [0.0, 0.0], [0.0, 0.0])
        np.testing.assert_allclose(commands[0].effort, expected, atol=1e-9)
        step = np.asarray(p["arm.torque_rate_limit"]) * 0.05
        efforts = np.array([[0.0, 0.0]] + [list(c.effort) for c in commands])
        assert np.all(np.abs(np.diff(efforts, axis=0)) <= step + 1e-9)  # from zero, within the slew limit
        plant.publish(engagement_msg("DISARMED", 1, "requested"))
        t_end = time.monotonic() + 10
        n = len(commands)
        quiet = 0
        while quiet < 20:  # it stops at the disarm and stays silent (a straggler in flight is allowed)
            assert time.monotonic() < t_end, "it kept commanding a disarmed plant"
            send()
            quiet = quiet + 1 if len(commands) == n else 0
            n = len(commands)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert "plant armed (epoch 1)" in out and "not commanding" in out, out[-3000:]
