"""Arming inside the position limits, through the launcher and DDS: the `hil` graph with the virtual
arm resting outside the driver's ``limits.position_min`` of joint 1. A person's `uwarm arm` is
refused naming the joint, its position and the limit; `uwarm arm --recover` arms, and the
reference brings the arm back inside at the approach speed (never further out) and holds it there.
(The limit warnings' throttle, at most one a second: tests/test_driver_cores.py.)

The limits are the launcher's ``--set`` (issue 24 item 2), stricter than config/driver.yaml's: the
driver refuses by them, `uwarm param get` reads them on the running graph, and the bag's run config
and URDF (/robot_description) record them. `uwarm param set` changes the running ADRC's gains, and
refuses a value out of range."""

from __future__ import annotations

import signal
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import yaml
from support import RT_ENV, LaunchOutput
from test_hil import _launch_cmd, _messages, _workspace, set_scenario
from uwarm_ros.rosutil import STATE_QOS, spin_until

OUTSIDE = (-0.8, 0.24)  # rad: joint 1 0.15 rad below the position_min set (driver.yaml's: -0.6)
POSITION_MIN = -0.65
TORQUE = [20.0, 9.0]  # N m: stricter than the arm's 28 / 11, and no less than the hold here needs
MARGIN = 0.05  # driver_params limits.recover_margin's default


@pytest.mark.timeout(150)
def test_arming_outside_the_limits_is_refused_and_recover_brings_the_arm_back(ros_workspace, domain, rclpy_context,
                                                                             tmp_path):
    from sensor_msgs.msg import JointState

    root, env = _workspace(tmp_path)
    set_scenario(root, initial_position=list(OUTSIDE))
    run_dir = tmp_path / "limits"
    cmd = [c for c in _launch_cmd("canopen", run_dir, duration=90.0) if c != "--engage"]
    cmd += ["--set", f"driver_node.limits.position_min=[{POSITION_MIN}, -3.1]",
            "--set", "driver_node.limits.torque=[20, 9]"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**env, **RT_ENV})
    out = LaunchOutput(proc)
    node = rclpy_context.create_node("limits_test_peer")
    states: list[list[float]] = []
    node.create_subscription(JointState, "/joint_states", lambda m: states.append(list(m.position)), STATE_QOS)

    def uwarm(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "uwarm_tools.cli", *args, "--wait", "40"], capture_output=True,
                              text=True, timeout=90, env=env)

    try:
        got = uwarm("param", "get", "/driver_node", "limits.torque")
        assert got.returncode == 0 and got.stdout.strip() == "[20.0, 9.0]", got.stdout + got.stderr
        gains = uwarm("param", "get", "/adrc_node", "law.omega_c")
        assert gains.returncode == 0, gains.stderr
        lower = [round(0.9 * w, 3) for w in yaml.safe_load(gains.stdout)]  # within every margin the tuned ones have
        changed = uwarm("param", "set", "/adrc_node", "law.omega_c", str(lower))
        assert changed.returncode == 0 and changed.stdout.strip() == f"/adrc_node law.omega_c = {lower}", \
            changed.stdout + changed.stderr
        bad = uwarm("param", "set", "/adrc_node", "law.omega_c", "[-1, 5]")
        assert bad.returncode == 1 and "(0, 100000]" in bad.stderr, bad.stdout + bad.stderr
        assert yaml.safe_load(uwarm("param", "get", "/adrc_node", "law.omega_c").stdout) == lower
        refused = uwarm("arm")
        assert refused.returncode == 1, refused.stdout + refused.stderr + "".join(out.lines[-30:])
        assert f"joint1 at -0.800 rad is below limits.position_min {POSITION_MIN:g} rad" in refused.stdout, \
            refused.stdout
        assert "--recover" in refused.stdout
        armed = uwarm("arm", "--recover")
        assert armed.returncode == 0 and "returning inside the limits" in armed.stdout, \
            armed.stdout + armed.stderr + "".join(ln for ln in out.lines if "driver_node" in ln or "reference" in ln)
        # Back inside, and held there: the reference's return is ~0.25 rad at 0.5 rad/s.
        assert spin_until(node, lambda: bool(states) and states[-1][0] > POSITION_MIN + 0.5 * MARGIN, 30), \
            (states[-3:], "".join(out.lines[-30:]))
        n = len(states)
        assert spin_until(node, lambda: len(states) > n + 40, 10)  # two more seconds of states, held inside
        assert all(s[0] > POSITION_MIN for s in states[n:]), states[n:][:5]
        # Never pushed further out (beyond the take-over's sag while the first torque ramps up at the slew limit).
        assert min(s[0] for s in states) > OUTSIDE[0] - 0.05, min(states)
        assert uwarm("disarm").returncode == 0
    finally:
        node.destroy_node()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    log = out.text()
    # The bag's run config: the driver ran with the limits set, adrc_node with the gains as the bag began.
    configs = {c["node"]: c["parameters"] for c in map(yaml.safe_load, (m.data for m in _messages(
        run_dir / f"{run_dir.name}.mcap", "/uwarm/run_config")))}
    assert configs["/driver_node"]["limits.torque"] == TORQUE
    assert configs["/driver_node"]["limits.position_min"] == [POSITION_MIN, -3.1]
    # The bag's URDF (the driver's /robot_description): the same limits, as the joints' own.
    [description] = _messages(run_dir / f"{run_dir.name}.mcap", "/robot_description")
    joints = [j.find("limit").attrib for j in ET.fromstring(description.data).findall("joint")
              if j.get("type") == "revolute"]
    assert [(float(a["lower"]), float(a["effort"])) for a in joints] == [(POSITION_MIN, TORQUE[0]), (-3.1, TORQUE[1])]
    # The return asks for inward torque only; any outward torque the filter removed is said at most once a second.
    warned = [ln for ln in log.splitlines() if "at position limit" in ln]
    assert len(warned) <= 10, warned
