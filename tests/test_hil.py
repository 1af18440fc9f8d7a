"""Issue 6 "Must show": the `hil` profile (driver + virtual hardware + ADRC + reference + recorder,
wall clock, 20 Hz) tracks Eq. 17 as well as the pure simulation of the same scenario, over both
transports; and killing the driver makes the controller stop commanding (zero torque, said once)."""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "hil_test"
LAUNCH_S = 20.0  # s of graph: start-up (1-6 s to the first state on a loaded CI machine), transient, >= 3 s judged
# Longer than the report's 3 s: the HIL arm waits at its start pose while reference_node's Eq. 17
# runs on (up to 2.5 s on CI), so it starts 0.3 rad off, not the sim's 0.1 rad; 3 s after such a
# start the HIL was still 1.4x the sim (CI, three times), the transient not the rig.
TRANSIENT_S = 5.0
# One count of the FHA-C's 14-bit output encoder. The virtual hardware reports whole counts (as the
# drives do); the pure-sim run reports the true state (sensors off). Quantization alone puts
# ~count/sqrt(12) of noise on the HIL error, and the loop acting on quantized feedback adds as much
# again, so at RMSEs of ~3e-3 rad a bare 1.2x would judge the encoder, not the rig.
ENCODER_COUNT_RAD = 2 * math.pi / 16384
START = (1.19, 0.24)  # rad: hil_test's start, 0.05 / 0.03 rad from paper_nominal's (and driver.yaml's)


def _workspace(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A copied config/ with a short paper_nominal and a private pty link (runs never share /tmp/uwarm-ttyRIG)."""
    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((ROOT / "config" / "scenarios" / "paper_nominal.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["scenario"] = SCENARIO
    # A start pose of its own (not driver.yaml's): the virtual arm must take the scenario's plant.
    scen["sim_node"]["ros__parameters"]["initial_position"] = list(START)
    (root / "config" / "scenarios" / f"{SCENARIO}.yaml").write_text(yaml.safe_dump(scen))
    driver = yaml.safe_load((root / "config" / "driver.yaml").read_text())
    driver["/**"]["ros__parameters"]["rs232"]["port"] = str(tmp_path / "ttyRIG")
    (root / "config" / "driver.yaml").write_text(yaml.safe_dump(driver))
    return root, {**os.environ, "UWARM_ROOT": str(root)}


def _launch_cmd(transport: str, run_dir: Path, profile: str = "hil", duration: float | None = LAUNCH_S) -> list[str]:
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "launch", profile, "--arg", f"transport={transport}",
           "--arg", f"scenario={SCENARIO}", "--arg", f"run={run_dir.name}", "--arg", f"run_dir={run_dir}"]
    return cmd + (["--duration", str(duration)] if duration is not None else [])


@pytest.mark.timeout(120)
@pytest.mark.parametrize("transport", ["rs232", "canopen"])
def test_hil_tracks_eq17_like_the_pure_sim(ros_workspace, tmp_path, transport):
    root, env = _workspace(tmp_path)
    # The rig's real-time options (bench/loop_timing.py "tuned": gc idle, SCHED_FIFO where
    # permitted, else ignored): a wall-clock loop judged against the lockstep sim must not be
    # judged on what else the shared CI machine happens to run.
    env = {**env, "UWARM_RT_GC": "idle", "UWARM_RT_FIFO": "50"}
    run_dir = tmp_path / f"hil-{transport}"
    out = subprocess.run(_launch_cmd(transport, run_dir), capture_output=True, text=True, timeout=100, env=env)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "arm_on_start (HIL): armed" in out.stdout
    assert f"{transport} driver at 20 Hz" in out.stdout

    from uwarm_tools.report import compute_report, load_run

    bag = run_dir / f"{run_dir.name}.mcap"
    run = load_run(bag)
    assert run.command_t is not None and len(run.command_t) > 50
    np.testing.assert_allclose(run.q[0], START, atol=ENCODER_COUNT_RAD)  # the scenario's pose, held until torque
    # The transient counts from the controller's first command (DDS discovery can take it seconds
    # after the driver's first state; the virtual arm rests at the start pose until then).
    transient = float(run.command_t[0]) + TRANSIENT_S
    hil = compute_report(bag, transient_s=transient)
    assert hil["controller"] == "adrc"
    assert hil["duration_s"] - transient > 3.0, hil["duration_s"]  # seconds of tracking to judge
    assert hil["software"]["/adrc_node"]["package"] == "uwarm_control"

    # The pure-sim run of the same scenario (offline: the lockstep graph's loop), compared on the
    # same stretch of Eq. 17: the HIL's reference clock starts with reference_node, before the
    # driver's first state, so that state sits `offset` s into Eq. 17.
    from uwarm_control.offline import run_scenario

    offset = _reference_offset(root / "config", run.t, run.qd)
    sim = run_scenario(root / "config", SCENARIO, sim_overrides={"duration_s": offset + hil["duration_s"]})
    late = sim.t >= offset + transient - 1e-9
    rmse_sim = np.sqrt(np.mean(sim.error[late] ** 2, axis=0))
    for j, joint in enumerate(("joint1", "joint2")):
        rmse_hil = hil["rmse_after_transient_rad"][joint]
        if rmse_hil > 1.2 * rmse_sim[j] + ENCODER_COUNT_RAD:  # say where and what the graph logged
            err = np.abs(run.qd[:, j] - run.q[:, j])
            worst = [(round(float(run.t[k]), 2), round(float(err[k]), 4)) for k in np.argsort(err)[-5:]]
            events = [ln for ln in out.stdout.splitlines() if "WARN" in ln or "ERROR" in ln][-15:]
            pytest.fail(f"{transport} {joint}: RMSE {rmse_hil:.5f} > 1.2 x {rmse_sim[j]:.5f} + 1 count (offset "
                        f"{offset:.3f} s, first command {run.command_t[0]:.2f} s); largest errors {worst}\n"
                        + "\n".join(events))
        assert rmse_hil < 0.02  # and it is tracking (zero torque lets the arm fall by radians)
    print(f"\n{transport}: Eq. 17 offset {offset:.3f} s, controller from t = {transient - TRANSIENT_S:.2f} s, "
          f"window {hil['duration_s'] - transient:.2f} s; RMSE hil {hil['rmse_after_transient_rad']}, "
          f"sim {rmse_sim.tolist()}")


def _reference_offset(cfg: Path, t: np.ndarray, qd: np.ndarray, step: float = 1e-3) -> float:
    """Eq. 17's time at the run's first sample: the shift that best lays Eq. 17 over the recorded qd."""
    from uwarm_control.reference_sources import make_analytic
    from uwarm_sim.config import load_params

    ref = make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", cfg / "scenarios" / f"{SCENARIO}.yaml"],
                                    "reference_node"))
    grid = np.array([ref.sample(k * step)[0] for k in range(round((10.0 + t[-1]) / step))])
    idx = np.round(t / step).astype(int)
    cost = [np.sqrt(np.mean((grid[k + idx] - qd) ** 2)) for k in range(round(10.0 / step))]
    k = int(np.argmin(cost))
    assert cost[k] < 1e-3, cost[k]  # it is Eq. 17, shifted (up to the reference timer's jitter)
    return k * step


def _messages(bag: Path, topic: str) -> list:
    from uwarm_tools.bag import read_messages

    return [m.message for m in read_messages(bag, topics=[topic])]


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class _Output:
    """The launcher's output, read by a thread (a blocking readline must not outlive a timeout)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=lambda: self.lines.extend(iter(proc.stdout.readline, "")), daemon=True)
        self._thread.start()

    def wait(self, pattern: str, timeout: float) -> re.Match[str] | None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for line in list(self.lines):
                if m := re.search(pattern, line):
                    return m
            time.sleep(0.02)
        return None

    def text(self) -> str:
        self._thread.join(timeout=10)
        return "".join(self.lines)


@pytest.mark.timeout(120)
def test_driver_killed_controller_stops_commanding(ros_workspace, rclpy_context, tmp_path):
    """kill -9 of driver_node in the running hil graph: adrc_node answers no more states, sends zero
    torque once the last state is older than 3 periods, and says so."""
    root, env = _workspace(tmp_path)
    prof = yaml.safe_load((root / "config" / "profiles" / "hil.yaml").read_text())
    for node in prof["nodes"]:
        if node["name"] == "driver_node":
            node["required"] = False  # the graph (recorder, controller) must outlive the driver here
    (root / "config" / "profiles" / "hil_kill.yaml").write_text(yaml.safe_dump(prof))
    run_dir = tmp_path / "hil-kill"
    proc = subprocess.Popen(_launch_cmd("rs232", run_dir, "hil_kill", duration=None), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    out = _Output(proc)
    try:
        started = out.wait(r"started driver_node \(pid (\d+)\)", 30)
        assert started, "".join(out.lines)
        # Tracking: commands flowing (seen over DDS) is the state the kill must interrupt.
        from uwarm_msgs.msg import JointTorqueCommand

        node = rclpy_context.create_node("hil_kill_peer")
        seen: list[JointTorqueCommand] = []
        node.create_subscription(JointTorqueCommand, "/joint_command", seen.append, 100)
        t_end = time.monotonic() + 40
        while len(seen) < 20 and time.monotonic() < t_end and proc.poll() is None:
            rclpy_context.spin_once(node, timeout_sec=0.05)
        node.destroy_node()
        assert len(seen) >= 20, "".join(out.lines)
        # And the recorder has them: its DDS discovery of adrc_node can lag by a few seconds on a
        # loaded machine (transient-local history covers the lag only while adrc_node lives).
        assert out.wait(r"recorder_node.*recording /joint_command", 30), "".join(out.lines)
        os.kill(int(started.group(1)), signal.SIGKILL)
        stale = out.wait(r"adrc_node.*no joint state for ([0-9.]+) s \(> 3 periods\): commanded zero torque", 30)
        assert stale, "".join(out.lines)
        time.sleep(1.0)  # the controller stays silent: nothing more may be recorded from it
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    log = out.text()
    assert proc.returncode == 0, log[-4000:]  # driver_node not required in this copy of the profile
    assert "driver_node died" in log
    assert float(stale.group(1)) >= 3 * 0.05  # fired on the 3-period rule (> 0.15 s, logged to the ms), not earlier

    bag = run_dir / f"{run_dir.name}.mcap"
    states, commands = _messages(bag, "/joint_states"), _messages(bag, "/joint_command")
    assert len(commands) > 20 and any(np.any(np.abs(c.effort) > 0.1) for c in commands[:-1])
    last_state = _stamp(states[-1])
    after = [c for c in commands if _stamp(c) > last_state + 1e-9]
    # After the driver's last state: one command only, the zero-torque stop.
    assert len(after) == 1 and list(after[0].effort) == [0.0, 0.0], [(_stamp(c), list(c.effort)) for c in after]
    assert commands[-1] is after[0]
    adrc_log = (run_dir / "logs" / "adrc_node.log").read_text()
    assert "commanded zero torque and stopped commanding" in adrc_log


@pytest.mark.timeout(120)
def test_rig_profile_without_hardware_stays_disarmed_and_says_why(ros_workspace, tmp_path):
    """`uwarm launch rig` on a machine with no CAN interface: the driver reports the start-up
    failure (log and /diagnostics at ERROR), publishes no joint state, so nothing commands."""
    root, env = _workspace(tmp_path)
    driver = yaml.safe_load((root / "config" / "driver.yaml").read_text())
    driver["driver_node"]["ros__parameters"]["canopen"]["channel"] = "uwarm-no-such-can"  # never present
    (root / "config" / "driver.yaml").write_text(yaml.safe_dump(driver))
    run_dir = tmp_path / "rig"
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "launch", "rig", "--arg", "run=rig", "--arg", f"run_dir={run_dir}",
           "--duration", "8"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=100, env=env)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "transport start-up failed" in out.stdout, out.stdout[-3000:]
    assert "armed" not in out.stdout.replace("disarmed", ""), out.stdout[-3000:]  # never armed
    assert (run_dir / "rig_0.mcap").is_file(), "the rig records split files (a pool session runs for hours)"
    bag = run_dir  # the split bag, read as one
    assert _messages(bag, "/joint_states") == [] and _messages(bag, "/joint_command") == []
    levels = [st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
              for m in _messages(bag, "/diagnostics") for st in m.status if st.name == "uwarm_driver"]
    assert levels and set(levels) == {2}, levels  # ERROR, every report
