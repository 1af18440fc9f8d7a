"""driver_node over DDS with virtual CiA 402 drives in its process: disarmed start, arming,
commands reach the drives, controller gone -> zero torque, arm refused while a fault is active."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from uwarm_core.engagement import ARM_SERVICE
from uwarm_ros.rosutil import spin_until

ROOT = Path(__file__).resolve().parents[1]


def _start(tmp_path: Path, params: dict) -> subprocess.Popen[str]:
    # a node-named section, as the launcher does: it overrides driver.yaml's (a -p would not)
    override = tmp_path / "driver_override.yaml"
    override.write_text(yaml.safe_dump({"driver_node": {"ros__parameters": params}}))
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_driver", "driver_node", "--ros-args",
           "--params-file", str(ROOT / "config" / "arm.yaml"), "--params-file", str(ROOT / "config" / "driver.yaml"),
           "--params-file", str(override)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _spin(rclpy, node, cond, timeout: float) -> bool:
    """Spin the test's node on the global executor (rclpy_context) until ``cond()``."""
    return spin_until(node, cond, timeout, step_s=0.01)


def _call(rclpy, node, client, timeout=10.0):
    from std_srvs.srv import Trigger

    assert client.wait_for_service(timeout_sec=timeout)
    fut = client.call_async(Trigger.Request())
    assert _spin(rclpy, node, fut.done, timeout)
    return fut.result()



def _peer(rclpy_context, name: str):
    """The test's side of the driver: state/status/diagnostics listeners, a command publisher, /plant/arm."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from uwarm_msgs.msg import ActuatorStatus, JointTorqueCommand

    node = rclpy_context.create_node(name)
    states: list[JointState] = []
    status: list[ActuatorStatus] = []
    diags: list[DiagnosticArray] = []
    node.create_subscription(JointState, "/joint_states", states.append, 100)
    node.create_subscription(ActuatorStatus, "/driver/status", status.append, 100)
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    pub = node.create_publisher(JointTorqueCommand, "/joint_command", 10)
    return node, states, status, diags, pub, node.create_client(Trigger, ARM_SERVICE)

@pytest.mark.timeout(90)
def test_canopen_virtual_arm_command_and_stale_zero(ros_workspace, domain, rclpy_context, tmp_path):

    from uwarm_msgs.msg import JointTorqueCommand

    node, states, status, diags, pub, arm = _peer(rclpy_context, "driver_test_peer")
    # An open-loop torque on the free arm runs it towards a limit: the stop before the limits would rightly
    # end the run early (its own tests: test_driver_cores, test_hil_limit_stop).
    proc = _start(tmp_path, {"transport": "virtual_canopen", "plant": {"hold_timeout_s": 1.0},
                             "limits": {"predictive_stop": False}})
    try:
        assert _spin(rclpy_context, node, lambda: len(status) >= 5, 30), "driver did not come up"
        assert not status[-1].armed and status[-1].arming_state == "DISARMED"
        assert list(status[-1].state) == ["OPERATION ENABLED"] * 2

        def send(effort):
            cmd = JointTorqueCommand(name=["joint1", "joint2"], effort=effort, controller="test")
            pub.publish(cmd)

        # disarmed: commands are ignored, zero torque
        for _ in range(5):
            send([3.4, -2.1])
            _spin(rclpy_context, node, lambda: False, 0.05)
        assert all(e == 0.0 for e in states[-1].effort)
        res = _call(rclpy_context, node, arm)
        assert res.success, res.message
        n0 = len(states)
        for _ in range(15):
            send([3.4, -2.1])
            _spin(rclpy_context, node, lambda: False, 0.05)
        assert status[-1].armed
        assert any(abs(s.effort[0] - 3.4) < 0.01 and abs(s.effort[1] + 2.1) < 0.01 for s in states[n0:])
        send([float("nan"), 0.0])  # refused, output held
        # The controller goes silent: after the deadline the drives hold (CiA 402 quick stop, staying in
        # QUICK STOP ACTIVE), reported; plant.hold_timeout_s (1 s here) later, torque off.
        n1 = len(states)
        assert _spin(rclpy_context, node, lambda: status[-1].arming_state == "HOLDING", 10), "no hold"
        assert _spin(rclpy_context, node, lambda: list(status[-1].state) == ["QUICK STOP ACTIVE"] * 2, 5)
        assert next(s.effort[0] for s in states[n1:]) != 0.0  # the last command held until the deadline
        assert _spin(rclpy_context, node, lambda: any(
            d.status[0].level == d.status[0].WARN and "command deadline" in d.status[0].message for d in diags), 10)
        # A returning controller does not drive the arm: held, then off, until armed again.
        for _ in range(5):
            send([3.4, -2.1])
            _spin(rclpy_context, node, lambda: False, 0.05)
        assert not any(abs(s.effort[0] - 3.4) < 0.01 for s in states[-3:])
        assert _spin(rclpy_context, node, lambda: status[-1].arming_state == "DISARMED", 10), "hold never timed out"
        assert _spin(rclpy_context, node, lambda: list(status[-1].state) == ["OPERATION ENABLED"] * 2, 5)
        n2 = len(states)
        for _ in range(10):
            send([3.4, -2.1])
            _spin(rclpy_context, node, lambda: False, 0.05)
        assert all(s.effort == [0.0, 0.0] or list(s.effort) == [0.0, 0.0] for s in states[n2:])
        assert not status[-1].armed
        # The cycle's own health, as every node reports it: rate, cycles, misses, jitter, latency.
        values = {kv.key: kv.value for kv in diags[-1].status[0].values}
        assert {"rate_hz", "cycles", "misses", "jitter_p99_ms", "latency_p99_ms", "last_error"} <= set(values)
        assert int(values["cycles"]) >= 20 and float(values["rate_hz"]) > 0.0
        assert "option.sched" in values and "option.gc" in values
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert "command refused" in out and "command deadline" in out and "hold timeout" in out and "torque off" in out
    assert "command ignored" in out


@pytest.mark.timeout(90)
def test_arm_refused_while_fault_active_until_the_box_comes_up(ros_workspace, domain, rclpy_context, tmp_path):
    """The driver's port not there yet (the HIL box's pty a moment after the driver): FAULT, arming
    refused naming it, and the engagement says the plant is still coming up; the box appears: the
    fault clears by itself, /diagnostics keeps the error as cleared, and the arming is accepted."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger
    from support import make_test_plant
    from uwarm_core.engagement import ENGAGEMENT_TOPIC
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_virtual.serial_box import VirtualSerialBox

    from uwarm_msgs.msg import Engagement

    node = rclpy_context.create_node("driver_test_peer2")
    diags: list[DiagnosticArray] = []
    engagement: list[Engagement] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, engagement.append, ENGAGEMENT_QOS)
    arm = node.create_client(Trigger, ARM_SERVICE)
    port = tmp_path / "tty-later"
    # Wide limits: the box's arm falls freely while disarmed, and this arming is not about where it is.
    proc = _start(tmp_path, {"transport": "rs232", "rs232": {"port": str(port)}, "startup_grace_s": 60.0,
                             "limits": {"position_min": [-50.0, -50.0], "position_max": [50.0, 50.0]}})
    box = None
    try:
        assert _spin(rclpy_context, node, lambda: any(d.status[0].level == d.status[0].ERROR for d in diags), 30)
        res = _call(rclpy_context, node, arm)
        assert not res.success and "fault active" in res.message and "serial" in res.message
        err = [d for d in diags if d.status[0].level == d.status[0].ERROR][-1]
        # the port by name, and what to check
        assert f"cannot open serial port {port}: no such device: is the USB-serial adapter plugged in" in \
            err.status[0].message
        assert _spin(rclpy_context, node, lambda: bool(engagement), 10)
        assert engagement[-1].state == "FAULT" and engagement[-1].starting, engagement[-1]
        box = VirtualSerialBox(make_test_plant(), 0.05, (6.8, 4.2), port).start()
        assert _spin(rclpy_context, node, lambda: engagement[-1].state == "DISARMED", 30), engagement[-1]

        def cleared() -> bool:
            values = {kv.key: kv.value for kv in diags[-1].status[0].values}
            return diags[-1].status[0].level == diags[-1].status[0].OK and values.get("last_error_cleared") == "True"
        assert _spin(rclpy_context, node, cleared, 10), diags[-1].status[0]
        assert "cannot open" in {kv.key: kv.value for kv in diags[-1].status[0].values}["last_error"]
        res = _call(rclpy_context, node, arm)
        assert res.success, res.message
    finally:
        proc.terminate()
        proc.communicate(timeout=20)
        if box is not None:
            box.stop()
        node.destroy_node()


@pytest.mark.timeout(60)
def test_a_line_too_slow_for_the_cycle_is_said_at_start_up_on_diagnostics_and_in_status(ros_workspace, domain,
                                                                                        rclpy_context, tmp_path):
    """At 7200 bps the command and feedback frames take 50 ms of wire, past the cycle's wait (0.85 of the
    20 Hz period): every state goes out a cycle late. driver_node says so when it starts (before any box
    answers), /diagnostics carries it (``link``, ``link.late``), and `uwarm status` prints its LINK line."""
    from diagnostic_msgs.msg import DiagnosticArray
    from uwarm_driver.cycle_timing import late_warning

    from uwarm_driver import rs232

    node = rclpy_context.create_node("driver_test_peer_late")
    link: list[dict[str, str]] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: link.extend(
        {kv.key: kv.value for kv in st.values} for st in m.status if st.name == "driver_node"), 100)
    baud = 7200
    proc = _start(tmp_path, {"transport": "rs232", "rs232": {"port": str(tmp_path / "tty-none"), "baudrate": baud},
                             "startup_grace_s": 60.0})
    try:
        assert _spin(rclpy_context, node, lambda: any(v.get("link.late") == "True" for v in link), 30), link[-1:]
        said = next(v["link"] for v in link if v.get("link.late") == "True")
        answer_s = (rs232.COMMAND_FRAME_BYTES + rs232.FEEDBACK_FRAME_BYTES) * 10 / baud  # 8N1: 10 bits a byte
        assert said == late_warning("rs232", 0.05, answer_s), said
        assert "50.0 ms after each command" in said and "every state goes out a cycle late" in said, said
        status = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "status", "--wait", "3"],
                                capture_output=True, text=True, timeout=60)
        assert f"LINK (driver_node): {said}" in status.stdout, status.stdout
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert said in out, out[-3000:]


@pytest.mark.timeout(60)
def test_a_second_driver_on_a_held_port_is_refused_naming_the_port_and_holder(ros_workspace, domain, rclpy_context,
                                                                              tmp_path):
    """The box's port held by a first driver (this test's process): driver_node's start is refused, on its
    log and /diagnostics, with the port and the holder named, and it stays disarmed (no retry)."""
    import os

    from diagnostic_msgs.msg import DiagnosticArray
    from uwarm_driver.serial_link import SerialConfig, SerialLink

    master, slave = os.openpty()
    link = tmp_path / "ttyBOX"
    link.symlink_to(os.ttyname(slave))
    first = SerialLink(SerialConfig(str(link), (6.8, 4.2)))
    first.start()
    node = rclpy_context.create_node("driver_test_peer_busy")
    diags: list[DiagnosticArray] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    proc = _start(tmp_path, {"transport": "rs232", "rs232": {"port": str(link)}})
    try:
        assert first.connected

        def refusals() -> list[str]:  # this driver's (its port is the test's own), whatever else is on the domain
            return [st.message for d in diags for st in d.status if st.level == st.ERROR and str(link) in st.message]

        assert _spin(rclpy_context, node, refusals, 30), [st.message for d in diags for st in d.status][-5:]
        err = refusals()[-1]
        assert f"start-up failed: serial port {link} is in use (held by pid {os.getpid()}" in err, err
        assert "one driver per port" in err
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
        first.close()
        os.close(master)
        os.close(slave)
    assert f"transport start-up failed: serial port {link} is in use" in out, out[-3000:]


@pytest.mark.timeout(60)
def test_emcy_mid_run_disarms_zero_torque_cause_on_diagnostics(ros_workspace, domain, rclpy_context, tmp_path):
    """Armed and commanded, a drive sends an EMCY (the in-process virtual drive, via the HIL hook):
    disarmed, zero torque, the code and its text in /driver/status and /diagnostics (ERROR)."""
    from std_srvs.srv import Trigger

    from uwarm_msgs.msg import JointTorqueCommand

    node, states, status, diags, pub, arm = _peer(rclpy_context, "driver_test_peer3")
    inject = node.create_client(Trigger, "/virtual_hw/inject_fault")
    proc = _start(tmp_path, {"transport": "virtual_canopen"})

    def command(n: int) -> None:
        for _ in range(n):
            pub.publish(JointTorqueCommand(name=["joint1", "joint2"], effort=[1.5, -1.0], controller="test"))
            _spin(rclpy_context, node, lambda: False, 0.05)

    try:
        assert _spin(rclpy_context, node, lambda: len(status) >= 5, 30), "driver did not come up"
        res = _call(rclpy_context, node, arm)
        assert res.success, res.message
        command(10)
        assert status[-1].armed and abs(states[-1].effort[1] + 1.0) < 0.01  # torque applied: mid-run
        res = _call(rclpy_context, node, inject)
        assert res.success and "0x2310" in res.message
        n0 = len(status)
        command(10)  # the controller keeps commanding: the driver must not pass it on
        after = status[n0:]
        assert after and not after[-1].armed and after[-1].arming_state != "ARMED"
        assert any("0x2310" in f or "over-current" in f for f in after[-1].active_faults), after[-1].active_faults
        assert after[-1].state[1] == "FAULT" and after[-1].fault_code[1] == 0x2310
        assert all(e == 0.0 for e in states[-1].effort)
        def error_said() -> bool:
            return any(d.status[0].level == d.status[0].ERROR and "over-current" in d.status[0].message for d in diags)
        assert _spin(rclpy_context, node, error_said, 10), [d.status[0].message for d in diags[-3:]]
        res = _call(rclpy_context, node, arm)  # refused after an accepted arm: once crashed the node
        assert not res.success and "fault active" in res.message
        assert proc.poll() is None
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        node.destroy_node()
    assert "EMCY 0x2310 injected" in out and "disarmed, zero torque" in out


@pytest.mark.timeout(90)
def test_a_box_hold_the_driver_cannot_confirm_is_not_adopted_and_it_says_why(ros_workspace, domain, rclpy_context,
                                                                             tmp_path, monkeypatch):
    """The box holds (its watchdog's hold: its host died while holding), but its drives' statuswords do not say
    QUICK STOP ACTIVE, a box the driver does not understand: driver_node does not adopt the hold; its
    engagement's reason and /diagnostics (WARN, ``adoption``) say why, and its frames release the box."""
    from diagnostic_msgs.msg import DiagnosticArray
    from support import make_test_plant, wait_until
    from uwarm_core.engagement import ENGAGEMENT_TOPIC, NOT_ADOPTED_CAUSE
    from uwarm_driver.serial_link import SerialConfig, SerialLink
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS

    from uwarm_msgs.msg import Engagement
    from uwarm_virtual import serial_box

    port, rated = tmp_path / "tty-held", (6.8, 4.2)
    box = serial_box.VirtualSerialBox(make_test_plant(), 0.05, rated, port, watchdog_s=0.2).start()
    host = SerialLink(SerialConfig(str(port), rated))
    host.start()
    for hold in (False, True):  # its look, then a hold
        host.cycle([0.0, 0.0], enable=False, hold=hold)
        host.await_feedback(2.0)
    assert box.drives_hold and host.found.verdict == "not holding"
    host.port.close()  # the host dies holding: the box's watchdog hold
    assert wait_until(lambda: box.tripped and box.drives_hold, 5.0)
    monkeypatch.setattr(serial_box, "SW_QUICK_STOP", serial_box.SW_SWITCHED_ON)  # from now, a box misreporting
    node = rclpy_context.create_node("driver_test_peer_unconfirmed")
    diags: list[DiagnosticArray] = []
    engagement: list[Engagement] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, engagement.append, ENGAGEMENT_QOS)
    proc = _start(tmp_path, {"transport": "rs232", "rs232": {"port": str(port)}})
    said = "box holding; joint1 SWITCHED ON; joint2 SWITCHED ON: not every drive is in QUICK STOP ACTIVE"
    try:
        assert _spin(rclpy_context, node, lambda: any(NOT_ADOPTED_CAUSE in m.reason for m in engagement), 30), \
            [m.reason for m in engagement]
        last = engagement[-1]
        assert last.state == "DISARMED", last
        assert last.reason == f"start-up: disarmed: {NOT_ADOPTED_CAUSE}: {said}: torque off"

        def warned() -> bool:
            st = diags[-1].status[0] if diags else None
            return st is not None and st.level == st.WARN and {kv.key: kv.value for kv in st.values}.get(
                "adoption") == f"unconfirmed: {said}" and NOT_ADOPTED_CAUSE in st.message
        assert _spin(rclpy_context, node, warned, 10), diags[-1].status[0] if diags else "no /diagnostics"
        assert wait_until(lambda: not box.drives_hold and box.last_command.release, 5.0)  # let go: torque off
    finally:
        proc.terminate()
        proc.communicate(timeout=20)
        box.stop()
        node.destroy_node()


def test_the_old_in_process_switch_is_refused_naming_its_replacement(ros_workspace, domain, tmp_path):
    """``canopen.virtual_hardware`` became a transport of its own (uwarm_virtual): said, not ignored."""
    proc = _start(tmp_path, {"transport": "canopen", "canopen": {"interface": "virtual", "virtual_hardware": True}})
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert "'canopen.virtual_hardware' was replaced by transport: virtual_canopen" in out, out


def test_the_drivers_own_executable_refuses_composed_naming_the_host(ros_workspace, domain, tmp_path):
    """uwarm_driver hosts no controller: ``composed: true`` on its driver_node stops at start-up and
    names the executable that hosts the loop (uwarm_host's), before any transport comes up."""
    proc = _start(tmp_path, {"transport": "virtual_canopen", "composed": True})
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert "the composed driver is package uwarm_host's (uwarm run uwarm_host driver_node)" in out, out


@pytest.mark.timeout(120)
def test_composed_driver_hosts_the_loop_with_adrc_nodes_parameters(ros_workspace, domain, rclpy_context, tmp_path):
    """``composed: true`` (the hil_composed / rig_composed profiles' driver): the driver answers its own
    states with the control loop in its process. It publishes /joint_command stamped as the state it
    answers, takes the gains as its own parameters (a bad one refused with the key, a controller
    switch accepted), says ``ready`` on /diagnostics once it has a reference, and a /joint_command
    from outside moves nothing."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from uwarm_tools.profile import load_profile

    from uwarm_msgs.msg import JointReference, JointTorqueCommand

    spec = next(n for n in load_profile("hil_composed").nodes if n.name == "driver_node")
    params = {k: v for k, v in spec.parameters.items() if not k.startswith("canopen.")}
    params["transport"] = "virtual_canopen"
    override = tmp_path / "composed.yaml"
    override.write_text(yaml.safe_dump({"driver_node": {"ros__parameters": params}}))
    assert (spec.package, spec.executable) == ("uwarm_host", "driver_node")  # the host above driver and control
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "run", spec.package, spec.executable, "--ros-args"]
    for f in [p for p in spec.params_files if "scenarios" not in str(p)] + [override]:
        cmd += ["--params-file", str(f)]
    node, states, status, diags, pub, arm = _peer(rclpy_context, "composed_test_peer")
    commands: list[JointTorqueCommand] = []
    node.create_subscription(JointTorqueCommand, "/joint_command", commands.append, 100)
    pub_ref = node.create_publisher(JointReference, "/reference", 10)
    client = node.create_client(SetParameters, "/driver_node/set_parameters")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def reference() -> None:  # hold where the arm is, as reference_node does before the start
        if states:
            ref = JointReference(name=["joint1", "joint2"], position=list(states[-1].position),
                                 velocity=[0.0, 0.0], acceleration=[0.0, 0.0])
            ref.header.stamp = states[-1].header.stamp
            pub_ref.publish(ref)

    def until(cond, timeout: float) -> bool:
        return _spin(rclpy_context, node, lambda: (reference(), cond())[1], timeout)

    def set_param(name: str, value) -> tuple[bool, str]:
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value) if isinstance(value, str) \
            else ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        fut = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
        assert until(fut.done, 10), "no answer to set_parameters"
        res = fut.result().results[0]
        return res.successful, res.reason

    try:
        assert until(lambda: len(states) >= 3 and client.service_is_ready(), 40), "driver did not come up"

        def ready() -> bool:
            return any(kv.key == "ready" and kv.value == "True" for d in diags for s in d.status
                       if s.name == "driver_node" for kv in s.values)
        assert until(ready, 20), "the composed loop never said ready"
        assert not commands  # disarmed: the loop follows the arm, commands nothing
        res = _call(rclpy_context, node, arm)
        assert res.success, res.message
        assert until(lambda: len(commands) >= 20, 10), "no commands from the composed loop"
        assert status[-1].armed  # its own commands keep the deadline fed
        # Each command answers a state and carries its stamp; the loop answers before the driver publishes
        # the state, so the state of the newest command may still be on its way: wait for it, not a time.
        answered = [(c.header.stamp.sec, c.header.stamp.nanosec) for c in commands[1:20]]
        assert until(lambda: set(answered) <= {(s.header.stamp.sec, s.header.stamp.nanosec) for s in states}, 5), \
            "a command stamped as no state"
        assert {c.controller for c in commands} == {"adrc"}
        ok, reason = set_param("rho", -1.0)  # outside the declared range: ROS refuses it by the descriptor
        assert not ok and "rho" in reason, reason
        ok, reason = set_param("rho", 0.0)  # within ROS's closed range, refused by the loop's own check (open end)
        assert not ok and "'rho'" in reason, reason
        # Its parameters are described as declared (uwarm_driver.driver_params + the loop's): what `ros2 param
        # describe /driver_node ...` shows
        from rcl_interfaces.srv import DescribeParameters

        describe = node.create_client(DescribeParameters, "/driver_node/describe_parameters")
        fut = describe.call_async(DescribeParameters.Request(names=["canopen.mode", "rho", "transport"]))
        assert until(fut.done, 10), "no answer to describe_parameters"
        mode, rho, kind = fut.result().descriptors
        assert "cst" in mode.additional_constraints and mode.read_only
        assert rho.floating_point_range[0].to_value == 10.0 and not rho.read_only
        assert "registered name" in kind.description
        ok, reason = set_param("controller", "pd_fl")
        assert ok, reason
        n = len(commands)
        assert until(lambda: len(commands) > n + 5 and commands[-1].controller == "pd_fl", 10)
        for _ in range(10):  # another commander is not listened to
            pub.publish(JointTorqueCommand(name=["joint1", "joint2"], effort=[5.0, 5.0], controller="outside"))
            until(lambda: False, 0.05)
        assert all(abs(s.effort[0] - 5.0) > 0.5 for s in states[-5:])
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    assert "composed with controller 'adrc'" in out, out[-3000:]
