"""The driver's predictive stop, through the launcher and DDS: the `hil` graph on both transports
with joint 1's ``limits.position_max`` set (the launcher's ``--set``) below the top of Eq. 17's
trajectory, so the controller tracks the arm towards it. Before the joint can no longer stop inside
the limit, driver_node stops the plant (HOLDING: the drives hold the arm on their own loop), says
why naming the joint and the key, and /diagnostics warns; the arm stays inside the limit, held.
(The rule and a runaway controller on the simulated arm: tests/test_driver_cores.py.)"""

from __future__ import annotations

import signal
import subprocess

import numpy as np
import pytest
from support import RT_ENV, LaunchOutput
from test_hil import _launch_cmd, _messages, _stamp, _workspace, armed_spans

from uwarm_ros import rosutil

LIMIT = 1.4  # rad: joint 1's position_max for the run; Eq. 17 takes q1 to pi/2 from hil_test's 1.19
OVERSHOOT = 0.02  # rad: the held arm's sag past where the drives took it (their loop's stiffness)
HELD_AFTER_S = 1.0  # s after the stop from which the arm is judged held (where the drives took it)
HELD_STATES = 30  # states after that, seen over DDS, before the test stops the graph (20 are judged)


@pytest.mark.timeout(150)
@pytest.mark.parametrize("transport", ["canopen", "rs232"])
def test_hil_the_driver_stops_the_arm_before_a_position_limit_and_holds_it(ros_workspace, domain, ros, tmp_path,
                                                                           transport):
    from sensor_msgs.msg import JointState
    from uwarm_core.engagement import ENGAGEMENT_TOPIC
    from uwarm_core.names import JOINT_STATES
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_ros.rosutil import STATE_QOS

    from uwarm_msgs.msg import Engagement

    _, env = _workspace(tmp_path)
    node, executor = ros
    stopped: list[float] = []  # the plant's stamp of its first stop after an arming
    held: list[float] = []  # stamps of the states from HELD_AFTER_S after it

    def on_engagement(msg: Engagement) -> None:
        if msg.state == "ARMED":
            stopped.clear()
        elif msg.state == "HOLDING" and not stopped:
            stopped.append(_stamp(msg))

    def on_state(msg: JointState) -> None:
        if stopped and _stamp(msg) >= stopped[0] + HELD_AFTER_S:
            held.append(_stamp(msg))

    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, on_engagement, ENGAGEMENT_QOS)
    node.create_subscription(JointState, JOINT_STATES, on_state, STATE_QOS)
    run_dir = tmp_path / f"limit-stop-{transport}"
    # No --duration: the graph runs until the stop and the hold after it are seen, then the test stops it.
    cmd = [*_launch_cmd(transport, run_dir), "--set", f"driver_node.limits.position_max=[{LIMIT}, 2.4]"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**env, **RT_ENV})
    out = LaunchOutput(proc)
    try:
        seen = rosutil.spin_until(node, lambda: len(held) >= HELD_STATES, 90, executor=executor)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # a person's Ctrl-C: the launcher disarms, then stops the nodes
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    log = out.text()
    assert seen, f"stop {stopped}, {len(held)} held states\n" + log[-4000:]
    assert proc.returncode == 0 and "engaged: plant armed, reference started" in log, log[-4000:]
    said = [ln for ln in log.splitlines() if "holding: position limit: joint1 at" in ln]
    assert said and f"past limits.position_max {LIMIT:g} rad" in said[0], log[-4000:]

    bag = run_dir / f"{run_dir.name}.mcap"
    spans = armed_spans(bag)
    assert len(spans) == 1 and np.isfinite(spans[0][1]), spans  # armed once, stopped by the driver
    states = _messages(bag, "/joint_states")
    ts = np.array([_stamp(s) for s in states])
    q1 = np.array([s.position[0] for s in states])
    assert q1[ts < spans[0][0]].max() < LIMIT - 0.1  # it started well inside
    assert q1.max() < LIMIT + OVERSHOOT, q1.max()  # stopped inside, never through it
    held_q1 = q1[ts >= spans[0][1] + HELD_AFTER_S]  # from a second after the stop: held where the drives took it
    assert held_q1.size > 20 and np.ptp(held_q1) < 0.01, (held_q1.size, np.ptp(held_q1) if held_q1.size else None)
    warned = [st.message for m in _messages(bag, "/diagnostics") for st in m.status
              if st.name == "driver_node" and "position limit" in st.message]
    assert warned, "no /diagnostics warning of the stop"
    print(f"\n{transport}: stopped at {spans[0][1]:.2f} s, q1 at most {q1.max():.3f} rad (limit {LIMIT:g}); {said[0]}")
