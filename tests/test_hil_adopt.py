"""A restarted driver adopts the drives' hold (issue 22 item 4), through the launcher and DDS, over each
transport: a split `hil` graph on one host, the virtual hardware, reference and controller in one launcher,
driver_node alone in another (so it can die and come back while the rest runs on). Armed, with the
controller holding the arm, driver_node is killed with SIGKILL: the virtual hardware holds the arm by
itself (CANopen: each drive's heartbeat consumer and 0x6007 quick stop, QUICK STOP ACTIVE with 0x605A =
6; RS232: the box's watchdog hold). A new driver_node finds the hold and adopts it: HOLDING from its
start ("holding: adopted from the drives at start-up"), `uwarm status` says so with the torque-off
countdown, the arm does not move (under 0.05 rad from the kill to the re-arming), and `uwarm arm` takes
over from the hold. Killed again and restarted, the next driver adopts the hold again and, nobody arming,
turns the torque off at its own `plant.hold_timeout_s` (a short one, a launch argument).

Every wait is for a line of a node or a state on DDS; the times are the drivers' own stamps."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import RT_ENV, LaunchOutput
from test_hil import _launch_cmd, _workspace
from test_hil_driver_kill import SLACK_S, _timeout_s
from uwarm_core.engagement import ADOPTED_CAUSE, ENGAGEMENT_TOPIC
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
from uwarm_ros.rosutil import STATE_QOS, spin_until

MOVE_RAD = 0.05   # the most any joint may move from the kill to the re-arming
HELD_S = 30.0     # the first adopted hold's timeout: longer than `uwarm status` and `uwarm arm` take under load
TIMEOUT_S = 3.0   # the second's: it is the one left to time out
ARMED_STATES = 20  # joint states of an armed driver before it is killed: the controller commanding, 1 s


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class _Graph:
    """The two launchers' processes, the test's DDS peer, what it heard."""

    def __init__(self, rclpy_context, tmp_path: Path, transport: str) -> None:
        from sensor_msgs.msg import JointState

        from uwarm_msgs.msg import Engagement

        self.transport = transport
        root, env = _workspace(tmp_path)
        self.env = {**env, **RT_ENV}
        self.timeout_s = _timeout_s(root, transport)  # the drives' consumer time, or the box's watchdog
        self.base = [c for c in _launch_cmd(transport, tmp_path / "adopt", duration=None) if c != "--engage"]
        self.tmp = tmp_path
        self.procs: list[tuple[str, subprocess.Popen[str], LaunchOutput]] = []
        self.node = rclpy_context.create_node("adopt_test_peer")
        self.states: list[JointState] = []
        self.plant: list[Engagement] = []
        self.node.create_subscription(JointState, "/joint_states", self.states.append, STATE_QOS)
        self.node.create_subscription(Engagement, ENGAGEMENT_TOPIC, self.plant.append, ENGAGEMENT_QOS)
        self.hw = self._launch("hardware", "--without", "driver_node,live_node,recorder_node")

    def _launch(self, name: str, *args: str) -> LaunchOutput:
        proc = subprocess.Popen([*self.base, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=self.env)
        out = LaunchOutput(proc)
        self.procs.append((name, proc, out))
        return out

    def driver(self, k: int, hold_timeout_s: float) -> tuple[LaunchOutput, int]:
        """The k-th driver_node (its launcher, its own log directory, its hold timeout), and its pid."""
        out = self._launch(f"driver {k}", "--only", "driver_node", "--arg", f"run_dir={self.tmp / f'driver{k}'}",
                           "--arg", f"hold_timeout_s={hold_timeout_s}")
        m = self.wait(out, r"started driver_node \(pid (\d+)\)", 60)
        self.wait(out, rf"{self.transport} driver at 20 Hz", 60)
        return out, int(m.group(1))

    def wait(self, out: LaunchOutput, pattern: str, timeout: float, after: int = 0) -> re.Match[str]:
        """The first line from index ``after`` on that matches, spinning the peer meanwhile."""
        found: list[re.Match[str]] = []

        def seen() -> bool:
            found.extend(m for line in out.lines[after:] if (m := re.search(pattern, line)))
            return bool(found)

        assert spin_until(self.node, seen, timeout), f"no line /{pattern}/ in {timeout:g} s\n{self.logs()}"
        return found[0]

    def until(self, cond, timeout: float, what: str) -> None:
        assert spin_until(self.node, cond, timeout), f"{what}: not within {timeout:g} s\n{self.logs()}"

    def engagement(self, state: str, after: float, reason: str = "") -> object | None:
        return next((m for m in self.plant if m.state == state and _stamp(m) > after and reason in m.reason), None)

    def uwarm(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "uwarm_tools.cli", *args], capture_output=True, text=True,
                              timeout=90, env=self.env)

    def kill(self, pid: int) -> float:
        """kill -9 of a driver: its last joint state's stamp (where the arm was when it died)."""
        last = _stamp(self.states[-1])
        os.kill(pid, signal.SIGKILL)
        return last

    def logs(self) -> str:
        return "".join(f"--- {name}\n" + "".join(out.lines[-40:]) for name, _, out in self.procs)

    def close(self) -> None:
        self.node.destroy_node()
        for _, proc, _ in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for _, proc, _ in self.procs:
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()


def _hardware_holds(g: _Graph, after: int) -> re.Match[str]:
    """The virtual hardware's own stop after the driver's death, waited for on its log, on time (its configured
    timeout, on its own clock; the consumer time the driver wrote to 0x1016): the hold's position."""
    if g.transport == "canopen":
        trips = [g.wait(g.hw, rf"node {node_id}: master heartbeat lost: none for ([0-9.]+) s \(consumer time (\d+) "
                              r"ms, 0x1016\): quick stop \(0x6007 = 3\), OPERATION ENABLED -> QUICK STOP ACTIVE, "
                              r"torque -?[0-9.]+ N m -> the drive's own position hold", 30, after)
                 for node_id in (1, 2)]
        assert all(int(m.group(2)) == round(g.timeout_s * 1000) for m in trips), [m.group(0) for m in trips]
    else:  # the box's own hold time (virtual_hw_node's plant.hold_timeout_s, config/arm.yaml) outlasts a restart
        trips = [g.wait(g.hw, r"box watchdog tripped: no valid command frame for ([0-9.]+) s \(watchdog [0-9.]+ s\): "
                              r"torque \[[^\]]*\] N m -> its drives hold the arm for [0-9.]+ s, then torque off", 30,
                        after)]
    ages = [float(m.group(1)) for m in trips]
    assert all(g.timeout_s <= a <= g.timeout_s + SLACK_S for a in ages), (ages, g.timeout_s)
    return g.wait(g.hw, r"drives holding: the arm held at q = \[([-0-9., ]+)\] rad", 10, after)


@pytest.mark.timeout(150)
@pytest.mark.parametrize("transport", ["canopen", "rs232"])
def test_a_restarted_driver_adopts_the_drives_hold(ros_workspace, domain, rclpy_context, tmp_path, transport):
    g = _Graph(rclpy_context, tmp_path, transport)
    try:
        g.wait(g.hw, r"virtual (RS232 box on|CiA 402 drives)", 90)
        _, pid = g.driver(1, HELD_S)
        arm = g.uwarm("arm", "--wait", "40")
        assert arm.returncode == 0 and "armed (epoch 1)" in arm.stdout, arm.stdout + arm.stderr + g.logs()
        n = len(g.states)
        g.until(lambda: len(g.states) >= n + ARMED_STATES, 20, "the armed driver's joint states")

        # kill -9 while armed: the hardware holds by itself; a new driver adopts its hold
        mark = len(g.hw.lines)
        killed = g.kill(pid)
        held_at = np.array([float(v) for v in _hardware_holds(g, mark).group(1).split(",")])
        t0 = time.monotonic()
        drv2, pid = g.driver(2, HELD_S)
        g.until(lambda: g.engagement("HOLDING", killed, ADOPTED_CAUSE) is not None, 30, "the adopted hold")
        restarted_s = time.monotonic() - t0
        adopted = g.engagement("HOLDING", killed, ADOPTED_CAUSE)
        assert adopted.epoch == 0 and adopted.hold_timeout_s == HELD_S, adopted
        assert adopted.reason.startswith(f"holding: {ADOPTED_CAUSE} (") and "unless armed" in adopted.reason
        said = ("node 1 QUICK STOP ACTIVE with 0x605A = 6; node 2 QUICK STOP ACTIVE with 0x605A = 6"
                if transport == "canopen" else "box holding; joint1 QUICK STOP ACTIVE; joint2 QUICK STOP ACTIVE")
        assert said in adopted.reason, adopted.reason
        assert not [ln for ln in drv2.lines if "[ERROR]" in ln], g.logs()  # no fault: the hold is its own
        status = g.uwarm("status", "--wait", "2")
        first = status.stdout.splitlines()[0] if status.stdout else ""
        assert re.match(rf"plant: HOLDING \({transport}, arming epoch 0, deadline trips 0, torque off in \d+ s "
                        rf"unless armed\): holding: {ADOPTED_CAUSE}", first), status.stdout + status.stderr
        # ... until `uwarm arm` takes over from it
        arm = g.uwarm("arm", "--wait", "40")
        assert arm.returncode == 0 and "taking over from the hold" in arm.stdout, arm.stdout + arm.stderr + g.logs()
        # (the dead driver's last heartbeat of its engagement may be stamped after its last joint state)
        took = "taking over from the hold"
        g.until(lambda: g.engagement("ARMED", _stamp(adopted), took) is not None, 10, "the re-arming's engagement")
        rearmed = g.engagement("ARMED", _stamp(adopted), took)
        assert rearmed.epoch == 1 and rearmed.reason == f"armed (epoch 1): {took}", rearmed.reason
        q_kill = next(np.array(s.position) for s in g.states if _stamp(s) >= killed)
        held = np.array([s.position for s in g.states if killed <= _stamp(s) <= _stamp(rearmed)] + [held_at])
        moved = np.abs(held - q_kill).max(axis=0)
        assert moved.max() < MOVE_RAD, f"the arm moved {moved} rad from the kill to the re-arming"
        n = len(g.states)
        g.until(lambda: len(g.states) >= n + ARMED_STATES and g.plant[-1].state == "ARMED", 20,
                "the re-armed driver's joint states")
        assert g.engagement("HOLDING", _stamp(rearmed)) is None, "the re-armed plant stopped: its controller?"

        # killed again, restarted with a short hold: adopted again, and nobody arms: torque off at its timeout
        mark = len(g.hw.lines)
        killed2 = g.kill(pid)
        _hardware_holds(g, mark)
        g.driver(3, TIMEOUT_S)
        g.until(lambda: g.engagement("HOLDING", killed2, ADOPTED_CAUSE) is not None, 30, "the second adopted hold")
        adopted2 = g.engagement("HOLDING", killed2, ADOPTED_CAUSE)
        assert adopted2.hold_timeout_s == TIMEOUT_S and adopted2.epoch == 0
        mark = len(g.hw.lines)
        g.until(lambda: g.engagement("DISARMED", _stamp(adopted2)) is not None, TIMEOUT_S + 10, "the hold's end")
        off = g.engagement("DISARMED", _stamp(adopted2))
        hold_s = _stamp(off) - _stamp(adopted2)
        assert "hold timeout" in off.reason and TIMEOUT_S - 0.2 <= hold_s <= TIMEOUT_S + 1.0, (off.reason, hold_s)
        g.wait(g.hw, r"torque off: zero on every joint", 10, mark)  # the hardware let go: nothing holds the arm
        n = len(g.states)
        g.until(lambda: len(g.states) >= n + 10, 10, "the disarmed driver's joint states")
        assert all(list(s.effort) == [0.0, 0.0] for s in g.states[n + 2:]), [list(s.effort) for s in g.states[n:]]
        print(f"\n{transport}: driver restarted and adopted the hold {restarted_s:.1f} s after the hardware held; "
              f"the arm moved at most {moved.round(4).tolist()} rad from the kill to the re-arming "
              f"({_stamp(rearmed) - killed:.1f} s); the second adopted hold timed out after {hold_s:.2f} s")
    finally:
        g.close()
