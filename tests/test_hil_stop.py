"""A stop that holds (issue 22 item 4), through the launcher and DDS: a split `hil` graph on one host (the
rig side: driver_node and virtual_hw_node; the topside: reference, controller, recorder), the RS232 box at
HIL_BAUD. Mid-run, the controller is killed with SIGKILL: the driver's command deadline stops the plant,
the box's drives hold the arm where it is, and over the next 10 s no joint moves more than 0.05 rad; then,
``plant.hold_timeout_s`` after the stop with nobody arming, torque off. Judged on the driver's own stamps
(/plant/engagement and /joint_states share its clock) and the virtual hardware's log."""

from __future__ import annotations

import os
import re
import signal
import subprocess

import numpy as np
import pytest
from support import RT_ENV, LaunchOutput
from test_hil import _launch_cmd, _workspace
from uwarm_core.engagement import ENGAGEMENT_TOPIC
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
from uwarm_ros.rosutil import STATE_QOS, spin_until

WATCH_S = 10.0   # the window: no joint moves more than MOVE_RAD in it
MOVE_RAD = 0.05
HOLD_S = 11.0    # plant.hold_timeout_s for this run: the window, then the timeout


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.timeout(150)
def test_controller_killed_the_drives_hold_then_torque_goes_off(ros_workspace, domain, rclpy_context, tmp_path):
    from sensor_msgs.msg import JointState

    from uwarm_msgs.msg import Engagement

    _, env = _workspace(tmp_path)
    env = {**env, **RT_ENV}
    run_dir = tmp_path / "stop"
    base = [c for c in _launch_cmd("rs232", run_dir, duration=None) if c != "--engage"]
    base += ["--arg", f"hold_timeout_s={HOLD_S}"]
    rig_proc = subprocess.Popen([*base, "--only", "driver_node,virtual_hw_node", "--duration", "120"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    rig = LaunchOutput(rig_proc)
    top_proc = subprocess.Popen([*base, "--without", "driver_node,virtual_hw_node,live_node", "--engage",
                                 "--duration", "100"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    top = LaunchOutput(top_proc)
    node = rclpy_context.create_node("stop_test_peer")
    states: list[JointState] = []
    plant: list[Engagement] = []
    node.create_subscription(JointState, "/joint_states", states.append, STATE_QOS)
    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, plant.append, ENGAGEMENT_QOS)

    def logs() -> str:
        return "--- rig\n" + "".join(rig.lines[-40:]) + "--- topside\n" + "".join(top.lines[-40:])

    def first(state: str, after: float = 0.0):
        return next((m for m in plant if m.state == state and _stamp(m) > after), None)

    try:
        assert spin_until(node, lambda: any("engaged: plant armed, reference started" in ln for ln in top.lines), 90), \
            logs()
        n = len(states)
        assert spin_until(node, lambda: len(states) >= n + 60, 20), logs()  # 3 s of the run: tracking
        pid = int(re.search(r"started adrc_node \(pid (\d+)\)", "".join(top.lines)).group(1))
        killed = _stamp(states[-1])
        os.kill(pid, signal.SIGKILL)

        assert spin_until(node, lambda: first("HOLDING") is not None, 10), logs()
        hold = first("HOLDING")
        # The stop: the plant's deadline, or the topside launcher's disarm when its required controller died,
        # whichever comes first (both are the stop that holds).
        assert ("command deadline" in hold.reason or hold.reason.startswith("holding: requested")) \
            and hold.hold_timeout_s == HOLD_S, hold.reason
        t_hold = _stamp(hold)
        assert spin_until(node, lambda: bool(states) and _stamp(states[-1]) >= t_hold + WATCH_S, WATCH_S + 10), logs()
        q_hold = next(np.array(s.position) for s in states if _stamp(s) >= t_hold)
        window = np.array([s.position for s in states if t_hold <= _stamp(s) <= t_hold + WATCH_S])
        moved = np.abs(window - q_hold).max(axis=0)
        assert moved.max() <= MOVE_RAD, f"the held arm moved {moved} rad in {WATCH_S:g} s"
        q_kill = next(np.array(s.position) for s in states if _stamp(s) >= killed)
        print(f"\nkill -> stop {t_hold - killed:.3f} s, moved {np.abs(q_hold - q_kill).round(4)} rad; in the "
              f"{WATCH_S:g} s hold at most {moved.round(4)} rad")

        # Nobody arms: the hold times out, torque off, the arm no longer held.
        assert spin_until(node, lambda: first("DISARMED", t_hold) is not None, HOLD_S + 10), logs()
        off = first("DISARMED", t_hold)
        assert "hold timeout" in off.reason and HOLD_S - 0.2 <= _stamp(off) - t_hold <= HOLD_S + 1.0, \
            (off.reason, _stamp(off) - t_hold)
        n = len(states)
        assert spin_until(node, lambda: len(states) >= n + 10, 10), logs()
        assert all(list(s.effort) == [0.0, 0.0] for s in states[n + 2:]), [list(s.effort) for s in states[n:]]
        assert rig.wait(r"torque off: zero on every joint", 10), logs()
    finally:
        node.destroy_node()
        for proc in (top_proc, rig_proc):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in (top_proc, rig_proc):
            proc.wait(timeout=60)
    log = rig.text()
    assert "drives holding: the arm held at q" in log, log[-3000:]
    assert "box watchdog tripped" not in log, log[-3000:]  # the driver held the arm, not the box's watchdog
