"""Issue 6, 12 and 13 "Must show": the `hil` profile (driver + virtual hardware + ADRC + reference +
recorder, wall clock, 20 Hz), engaged as an operator would, tracks Eq. 17 as well as the pure
simulation of the same scenario, over both transports, counted from the start of the trajectory
(the approach from the arm's pose to its first point apart). Over RS232 the launcher engages
(`--engage`); over CANopen a person does: `uwarm arm` once the graph is up, 3 s of hold, then
`uwarm start`. At the arming no command steps by more than the slew limit, and the arm holds its
pose within 0.02 rad until the start. Killing the driver makes the controller stop commanding."""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from support import RT_ENV, LaunchOutput
from uwarm_tools.report.engagement import LONE_SIM_SETTLE_S

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "hil_test"
JUDGED_MIN_S = 8.0  # s of Eq. 17 after its start that must be in the bag
# The tracking cases' run: Eq. 17 for this long from its own t = 0, then reference_node ends the graph. The
# judged window is then the same however long the start-up took, and the graph no longer runs a fixed time.
EQ17_S = 10.0
# One count of the FHA-C's 14-bit output encoder. The virtual hardware reports whole counts (as the
# drives do); the pure-sim run reports the true state (sensors off). Quantization alone puts
# ~count/sqrt(12) of noise on the HIL error, and the loop acting on quantized feedback adds as much
# again, so at RMSEs of ~3e-3 rad a bare 1.2x would judge the encoder, not the rig.
ENCODER_COUNT_RAD = 2 * math.pi / 16384
START = (1.19, 0.24)  # rad: hil_test's start, 0.05 / 0.03 rad from paper_nominal's (and driver.yaml's)
# The line the HIL tests' virtual box times its wire at (driver.yaml rs232.baudrate: the driver's and the
# box's). At the paper's 9600 bps the 12 B command and 24 B feedback need 37.5 ms of wire: 38 ms from sample
# to torque, past the 0-30 ms the default gains are designed for (the nominal arm's loop holds 0-44 ms), so the
# tracking test runs it with the ADRC commissioned for it. At 38400 bps it is 9 ms, inside that design: the
# tests judge tracking under the modelled delay, against the lockstep sim given the same.
HIL_BAUD = 38400
# The paper's own line: the tracking test runs it with the ADRC commissioned for that loop's delay.
PAPER_BAUD = 9600
PAPER_LINE_OVERLAY = "config/commissioned/adrc_38ms.yaml"


def _workspace(tmp_path: Path, baud: int = HIL_BAUD) -> tuple[Path, dict[str, str]]:
    """A copied config/ with a short paper_nominal, the box's line at ``baud``. (Each graph's pty link and CAN bus
    are its own: the hil profiles derive them from the test's ROS domain.)"""
    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((ROOT / "config" / "scenarios" / "paper_nominal.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["scenario"] = SCENARIO
    # A start pose of its own (not driver.yaml's): the virtual arm must take the scenario's plant.
    scen["sim_node"]["ros__parameters"]["initial_position"] = list(START)
    (root / "config" / "scenarios" / f"{SCENARIO}.yaml").write_text(yaml.safe_dump(scen))
    set_baud(root, baud)
    return root, {**os.environ, "UWARM_ROOT": str(root)}


def set_baud(root: Path, baud: int) -> None:
    """The workspace's RS232 line (driver.yaml rs232.baudrate: the driver's and the virtual box's) at ``baud``."""
    driver = yaml.safe_load((root / "config" / "driver.yaml").read_text())
    driver["/**"]["ros__parameters"]["rs232"]["baudrate"] = baud
    (root / "config" / "driver.yaml").write_text(yaml.safe_dump(driver))


def armed_spans(bag: Path) -> list[tuple[float, float]]:
    """[from, to) s (the plant's stamps) of each stretch the plant was ARMED, from /plant/engagement; the last
    runs to inf if the bag ends armed. Outside them the drives hold or apply nothing: no controller's torque."""
    spans: list[tuple[float, float]] = []
    start = None
    for m in _messages(bag, "/plant/engagement"):
        t = _stamp(m)
        if m.state == "ARMED" and start is None:
            start = t
        elif m.state != "ARMED" and start is not None:
            spans.append((start, t))
            start = None
    return spans + ([(start, math.inf)] if start is not None else [])


def set_scenario(root: Path, **params: Any) -> None:
    """The workspace's scenario with ``params`` in its sim_node section (the virtual plant takes it too)."""
    scen = root / "config" / "scenarios" / f"{SCENARIO}.yaml"
    doc = yaml.safe_load(scen.read_text())
    doc["sim_node"]["ros__parameters"].update(params)
    scen.write_text(yaml.safe_dump(doc))


def link_timing_of(root: Path, transport: str) -> Any:
    """What the workspace's virtual_hw_node models (uwarm_virtual.link_timing.LinkTiming), as the hil
    profile gives it its files."""
    from uwarm_virtual.plant_clock import timing_from_files

    cfg = root / "config"
    scen = cfg / "scenarios" / f"{SCENARIO}.yaml"
    timing = timing_from_files([cfg / "arm.yaml", cfg / "driver.yaml", scen], [cfg / "sim.yaml", scen], transport)
    assert timing is not None, "the HIL tests run with the virtual wire time on (driver.yaml virtual_wire_time)"
    return timing


def _launch_cmd(transport: str, run_dir: Path, profile: str = "hil", duration: float | None = None,
                model: str | None = None) -> list[str]:
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "launch", profile, "--engage", "--arg", f"transport={transport}",
           "--arg", f"scenario={SCENARIO}", "--arg", f"run={run_dir.name}", "--arg", f"run_dir={run_dir}"]
    return cmd + (["--arg", f"model={model}"] if model else []) + (["--duration", str(duration)] if duration is not None
                                                                     else [])


@pytest.mark.timeout(150)
@pytest.mark.parametrize(("profile", "transport", "baud"), [("hil", "rs232", PAPER_BAUD), ("hil", "canopen", HIL_BAUD),
                                                            ("hil_composed", "canopen", HIL_BAUD)])
def test_hil_tracks_eq17_like_the_pure_sim(ros_workspace, domain, tmp_path, profile, transport, baud):
    """At the paper's 9600 bps over RS232, with the ADRC commissioned for the loop that line gives; over CANopen with
    the default gains."""
    root, env = _workspace(tmp_path, baud)
    set_scenario(root, duration_s=EQ17_S)
    overlay = str(root / PAPER_LINE_OVERLAY) if baud == PAPER_BAUD else None
    # The rig's real-time options (bench/loop_timing.py "tuned": gc idle, SCHED_FIFO where
    # permitted, else ignored): a wall-clock loop judged against the lockstep sim must not be
    # judged on what else the shared CI machine happens to run.
    env = {**env, **RT_ENV}
    run_dir = tmp_path / f"{profile}-{transport}"
    if transport == "rs232":
        out = subprocess.run(_launch_cmd(transport, run_dir, profile, model=overlay),
                             capture_output=True, text=True, timeout=130, env=env)
        assert "engaged: plant armed, reference started" in out.stdout, out.stdout[-4000:]
    else:
        out = _by_hand(transport, run_dir, env, profile)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert f"run complete: 'eq17' ran {EQ17_S:g} s from its start" in out.stdout, out.stdout[-4000:]
    composed = profile == "hil_composed"  # the loop in driver_node: no adrc_node, the same topics
    assert f"{transport} driver at 20 Hz" + (", composed with controller 'adrc'" if composed else "") in out.stdout
    assert ("started adrc_node" in out.stdout) is not composed
    # Armed, and it stayed armed: not one deadline trip.
    assert "disarmed: command deadline" not in out.stdout, out.stdout[-4000:]
    # A clean run logs no ERROR: not the RS232 port a moment before the box makes it, not the
    # controller at the clean stop (the driver disarms first, and says so).
    assert "[ERROR]" not in out.stdout, [ln for ln in out.stdout.splitlines() if "[ERROR]" in ln]

    bag = run_dir / f"{run_dir.name}.mcap"
    run, got = eq17_analysis(root, bag)  # judged as the lone sim below is: from a second after t = 0
    assert run.command_t is not None and len(run.command_t) > 50
    np.testing.assert_allclose(run.q[0], START, atol=ENCODER_COUNT_RAD)  # the scenario's pose, held until torque
    from uwarm_core.config import load_params

    cfg = root / "config"
    # The recorded reference is Eq. 17 from t0 (matched to the driver's stamps on another wall clock,
    # so the reference timer's jitter shows: 1.1 mrad RMS once on a loaded machine; Eq. 17 spans 0.5 rad).
    assert got.hold_max_rad < 0.02 and got.reference_fit < 5e-3, got.summary()
    slew = np.array(load_params(cfg / "arm.yaml", "adrc_node")["arm.torque_rate_limit"]) * 0.05
    assert np.all(got.step_max <= slew + 1e-9), (got.step_max, slew)
    t0, window, rmse_hil = got.reference_t0_s, got.window_s, got.rmse
    assert window >= JUDGED_MIN_S, f"only {window:.2f} s of Eq. 17 recorded: {got.summary()}"
    judged = (run.t >= t0 + LONE_SIM_SETTLE_S - 1e-9)
    err = run.qd[judged] - run.q[judged]

    # The scenario's clock is the trajectory's (its t = 0 on /reference/state), in the virtual plant too:
    # virtual_hw_node places that t = 0 in plant time, which runs from the arm's first torque.
    if not composed:
        said = re.search(r"scenario clock: the trajectory's t = 0 is plant time ([0-9.]+) s", out.stdout)
        assert said, out.stdout[-4000:]
        zero = next(m.scenario_zero for m in _messages(bag, "/reference/state") if m.scenario_started)
        first = next(m.header.stamp for m in _messages(bag, "/joint_states") if any(abs(e) > 0 for e in m.effort))
        expected = (zero.sec - first.sec) + (zero.nanosec - first.nanosec) * 1e-9
        # within a few periods: plant time advances in whole periods, by commands or by the clock's catch-up
        # (a late driver), and the recorded first torque is the driver's stamp of its feedback
        assert abs(float(said.group(1)) - expected) <= 0.25, (said.group(0), expected)

    # The delay is there. Plant time: virtual_hw_node says what it models (the lockstep sim below gets
    # the same). Wall time (RS232): the box's answer is on the wire after the command's, so the driver's
    # cycle (command written -> its feedback published: its latency on /diagnostics) is never shorter
    # than the two frames' wire time; the median is judged (its first cycles come before the pty is up).
    timing = link_timing_of(root, transport)
    assert f"{transport} link timing: sample to torque {timing.sample_to_torque_s * 1e3:.0f} ms" in out.stdout
    from uwarm_tools.report.runs import node_diagnostics

    from uwarm_driver import rs232

    # Even at 9600 bps the answer comes inside the cycle's wait (uwarm_driver.cycle_timing): each state goes out in
    # its own cycle, the loop's delay is the link's, and the driver does not warn of a late one.
    assert "every state goes out a cycle late" not in out.stdout, out.stdout[-4000:]
    said_link = [v for v in node_diagnostics(bag, "driver_node") if "link" in v]
    assert said_link and said_link[-1]["link.late"] == "False", said_link[-1:]  # /diagnostics, `uwarm status`
    p50 = [float(v["latency_p50_ms"]) for v in node_diagnostics(bag, "driver_node") if "latency_p50_ms" in v]
    wire_ms = timing.wire_s(rs232.COMMAND_FRAME_BYTES + rs232.FEEDBACK_FRAME_BYTES) * 1e3
    from uwarm_core.config import control_rate_hz, period_s
    from uwarm_driver.cycle_timing import feedback_wait_s

    # canopen: no wire, 0 ms; the median answer inside the wait (one ran out: the wait itself)
    wait_ms = 1e3 * feedback_wait_s(period_s(control_rate_hz(load_params(cfg / "arm.yaml", "driver_node"))))
    assert p50 and wire_ms <= p50[-1] < wait_ms, (p50[-3:], wire_ms, wait_ms)
    delay = timing.sample_to_torque_s
    rmse_sim = lone_sim_rmse(root, window, timing, overlay=overlay)
    for j, joint in enumerate(("joint1", "joint2")):
        if rmse_hil[j] > band_of(rmse_sim)[j]:  # say where and what the graph logged
            e = np.abs(err[:, j])
            tj = run.t[judged]
            worst = [(round(float(tj[k]), 2), round(float(e[k]), 4)) for k in np.argsort(e)[-5:]]
            events = [ln for ln in out.stdout.splitlines() if "WARN" in ln or "ERROR" in ln][-15:]
            pytest.fail(f"{transport} {joint}: RMSE {rmse_hil[j]:.5f} > 1.2 x {rmse_sim[j]:.5f} + 1 count (trajectory "
                        f"from {t0:.3f} s, first command {run.command_t[0]:.2f} s); largest errors {worst}\n"
                        + "\n".join(events))
        # and it is tracking: zero torque lets the arm fall by radians (the default gains' joint 2 over CANopen
        # tracks at ~0.019 rad from a second in, as the lone sim does; the band above is the judgement)
        assert rmse_hil[j] < 0.03
    print(f"\n{profile} {transport}: Eq. 17 from {t0:.3f} s, controller from {run.command_t[0]:.2f} s, "
          f"window {window:.2f} s; "
          f"RMSE hil {rmse_hil.tolist()}, sim {rmse_sim.tolist()} ({timing.describe()}; loop {delay * 1e3:.0f} ms)")


def eq17_of(root: Path) -> Any:
    """The workspace's Eq. 17 reference, as reference_node builds it from the scenario's files."""
    from uwarm_control.reference_sources import make_analytic
    from uwarm_core.config import load_params

    cfg = root / "config"
    return make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", cfg / "scenarios" / f"{SCENARIO}.yaml"],
                                     "reference_node"))


def eq17_analysis(root: Path, bag: Path, from_s: float = LONE_SIM_SETTLE_S) -> tuple[Any, Any]:
    """(the run, its engagement analysis): until the start the reference is the arm's pose at rest, and the
    arm holds it; the reference is then Eq. 17 from its own t = 0 (its approach apart), its RMSE from ``from_s``
    after it (by default as ``lone_sim_rmse`` judges the lone sim)."""
    from uwarm_tools.report.engagement import analyse
    from uwarm_tools.report.runs import load_run

    run = load_run(bag)
    eq17 = eq17_of(root)
    return run, analyse(run.t, run.q, run.qd, run.command_t, run.command, eq17.sample, until_s=armed_until_s(run),
                        from_s=from_s)


def armed_until_s(run: Any) -> float | None:
    """When the run's last arming ended (the launcher's stop disarms before the nodes stop, and the bag holds
    the plant after it), in the run's t; None if it was still armed at the end."""
    armed = run.timeline.armed
    return None if not armed or armed[-1][1] is None else (armed[-1][1] - run.t0_ns) / 1e9


def lone_sim_rmse(root: Path, window_s: float, timing: Any, overlay: str | None = None,
                  from_s: float = LONE_SIM_SETTLE_S) -> np.ndarray:
    """The pure-sim run of the same scenario (offline: the lockstep graph's loop) over the same stretch of
    Eq. 17 from its t = 0 (less its first ``from_s``), started on the trajectory's first point at rest, its
    controller from zero torque there, given the link's delay from sample to torque and the controller's
    ``overlay`` (the launch's ``model``): the RMSE per joint a HIL run is judged against. (The HIL run's
    controller has held the arm through the approach: report.engagement.LONE_SIM_SETTLE_S.)"""
    from uwarm_lab.offline import run_scenario
    from uwarm_lab.overrides import model_overrides

    sim = run_scenario(root / "config", SCENARIO, model_overrides(Path(overlay)) if overlay else None, sim_overrides={
        "duration_s": window_s, "actuators.command_delay_s": round(timing.sample_to_torque_s, 6)}, on_reference=True)
    return sim.rmse(from_s)


def band_of(rmse_sim: np.ndarray) -> np.ndarray:
    """The most a HIL run's RMSE may be per joint: 1.2x the pure sim's, plus an encoder count (see above)."""
    return 1.2 * np.asarray(rmse_sim) + ENCODER_COUNT_RAD


HOLD_S = 3.0  # the person's pause between `uwarm arm` and `uwarm start`: the hold that is judged


def uwarm_cli(env: dict[str, str], *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """A person's ``uwarm`` command on the test graph's domain (``env``), its output captured."""
    return subprocess.run([sys.executable, "-m", "uwarm_tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def start_unengaged(transport: str, run_dir: Path, env: dict[str, str]) -> tuple[subprocess.Popen[str], LaunchOutput]:
    """The HIL graph over ``transport`` without --engage, live view off, ended by its scenario: the
    plant waits for a person's ``uwarm arm``."""
    cmd = [c for c in _launch_cmd(transport, run_dir, duration=None) if c != "--engage"]
    graph = subprocess.Popen([*cmd, "--arg", "live=false"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True, env={**env, **RT_ENV})
    return graph, LaunchOutput(graph)


def _by_hand(transport: str, run_dir: Path, env: dict[str, str], profile: str = "hil"
             ) -> subprocess.CompletedProcess[str]:
    """The launch without --engage, then a person's `uwarm arm` (it waits for the graph), 3 s of
    hold, `uwarm start`; the launcher's output once the scenario has ended the run."""
    def uwarm(*args: str) -> subprocess.CompletedProcess[str]:
        return uwarm_cli(env, *args, "--wait", "40", timeout=90)

    cmd = [c for c in _launch_cmd(transport, run_dir, profile, duration=None) if c != "--engage"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    out = LaunchOutput(proc)
    try:
        arm = uwarm("arm")
        assert arm.returncode == 0 and "armed" in arm.stdout, arm.stdout + arm.stderr + "".join(out.lines[-30:])
        time.sleep(HOLD_S)  # what is measured: the arm held, armed, with the reference at rest
        start = uwarm("start")
        assert start.returncode == 0, start.stdout + start.stderr + "".join(out.lines[-30:])
        proc.wait(timeout=EQ17_S + HOLD_S + 90)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
    return subprocess.CompletedProcess(cmd, proc.returncode, out.text(), "")


def _messages(bag: Path, topic: str) -> list:
    from uwarm_tools.bag import read_messages

    return [m.message for m in read_messages(bag, topics=[topic])]


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.timeout(120)
def test_driver_killed_controller_stops_commanding(ros_workspace, domain, rclpy_context, tmp_path):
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
    out = LaunchOutput(proc)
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
    assert float(stale.group(1)) >= 0.150  # fired on the 3-period rule (> 0.15 s, logged to the ms), not earlier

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


@pytest.mark.timeout(150)
def test_rig_profile_without_hardware_stays_disarmed_and_says_why(ros_workspace, domain, tmp_path):
    """`uwarm launch rig` on a machine with no CAN interface: the driver reports the start-up
    failure (log and /diagnostics at ERROR) naming the interface and what to check, publishes no
    joint state, so nothing commands; a person's `uwarm arm` is refused with that reason (exit 1),
    `uwarm status` leads with the plant's FAULT, and `uwarm start` is refused (the plant is not armed).
    The channel is a launch argument (no file edit)."""
    _, env = _workspace(tmp_path)
    run_dir = tmp_path / "rig"
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "launch", "rig", "--arg", "run=rig", "--arg", f"run_dir={run_dir}",
           "--arg", "can_channel=uwarm-no-such-can"]  # never present
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    out = LaunchOutput(proc)

    def uwarm(*args: str) -> subprocess.CompletedProcess[str]:
        return uwarm_cli(env, *args)

    try:
        assert out.wait(r"transport start-up failed", 60), "".join(out.lines)
        arm = uwarm("arm", "--wait", "30")
        assert arm.returncode == 1, arm.stdout + arm.stderr
        assert "arm refused: fault active" in arm.stdout and "start-up failed" in arm.stdout, arm.stdout
        # What to check, not a bare errno: the interface by name, and where to look.
        assert "cannot open CAN bus socketcan 'uwarm-no-such-can': no CAN interface 'uwarm-no-such-can'" in arm.stdout
        assert "`ip link`" in arm.stdout and "--arg can_channel" in arm.stdout, arm.stdout
        status = uwarm("status", "--wait", "3")
        assert status.stdout.splitlines()[0].startswith("plant: FAULT (canopen"), status.stdout
        start = uwarm("start", "--wait", "30")
        assert start.returncode == 1 and "not armed" in start.stdout, start.stdout + start.stderr
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    log = out.text()
    assert proc.returncode == 0, log[-4000:]
    assert "armed (epoch" not in log and "ARMED" not in log, log[-3000:]  # never armed
    assert (run_dir / "rig_0.mcap").is_file(), "the rig records split files (a pool session runs for hours)"
    bag = run_dir  # the split bag, read as one
    assert _messages(bag, "/joint_states") == [] and _messages(bag, "/joint_command") == []
    levels = [st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
              for m in _messages(bag, "/diagnostics") for st in m.status if st.name == "driver_node"]
    assert levels and set(levels) == {2}, levels  # ERROR, every report


DRIVE_LIMIT = (8.0, 3.0)  # N m: below what Eq. 17's approach and swing ask at times (up to ~10 / 4 N m)


@pytest.mark.timeout(150)
def test_a_stricter_drive_is_what_the_observer_is_fed(ros_workspace, domain, tmp_path):
    """`uwarm launch hil --set driver_node.limits.torque=[8,3]`, stricter than the arm's (as while
    commissioning): the driver clips, reports the clipped torque in /joint_states' effort, and
    adrc_node's observer is fed that (/adrc/state tau_applied), not its own larger command, so
    it does not wind up (the observer's side: tests/test_engagement_cores.py). The bag's run config
    has the limit set."""
    from uwarm_control.adrc import REPORT_TOLERANCE
    from uwarm_core.config import load_params

    root, env = _workspace(tmp_path)
    set_scenario(root, duration_s=EQ17_S)
    run_dir = tmp_path / "strict"
    cmd = [*_launch_cmd("rs232", run_dir), "--set", "driver_node.limits.torque=[8,3]"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=130, env={**env, **RT_ENV})
    assert out.returncode == 0 and "engaged: plant armed, reference started" in out.stdout, out.stdout[-4000:]
    assert "limits.torque [8.0, 3.0] is stricter than the arm's" in out.stdout, out.stdout[-4000:]

    bag = run_dir / f"{run_dir.name}.mcap"
    configs = {c["node"]: c["parameters"]
               for c in (yaml.safe_load(m.data) for m in _messages(bag, "/uwarm/run_config"))}
    assert configs["/driver_node"]["limits.torque"] == list(DRIVE_LIMIT)
    effort = {_stamp(m): np.array(m.effort) for m in _messages(bag, "/joint_states")}
    states = [m for m in _messages(bag, "/adrc/state") if _stamp(m) in effort]
    assert len(states) > 100, len(states)
    limit = np.array(DRIVE_LIMIT)
    asked = np.array([m.tau for m in states])
    fed = np.array([m.tau_applied for m in states])
    reported = np.array([effort[_stamp(m)] for m in states])
    assert np.any(np.abs(asked) > limit + 0.1), np.abs(asked).max(axis=0)  # the drive did clip
    # The observer took the plant's report every period, to within the report's resolution (a report within
    # REPORT_TOLERANCE of a command is that command, quantized): never its own command where the drive clipped
    # it by 0.1 N m or more.
    tol = REPORT_TOLERANCE * np.array(load_params(ROOT / "config" / "arm.yaml", "adrc_node")["arm.torque_limit"])
    assert np.all(np.abs(fed - reported) <= tol + 1e-12), np.abs(fed - reported).max(axis=0)
    assert np.all(np.abs(fed) <= limit + tol), np.abs(fed).max(axis=0)


@pytest.mark.timeout(150)
def test_a_hil_run_without_duration_ends_with_its_scenario(ros_workspace, domain, tmp_path):
    """No --duration: the run is the scenario's, duration_s of Eq. 17 from its own t = 0 (after
    `uwarm start` and the approach); reference_node then ends the graph, cleanly."""
    root, env = _workspace(tmp_path)
    set_scenario(root, duration_s=3.0)
    run_dir = tmp_path / "whole"
    out = subprocess.run(_launch_cmd("rs232", run_dir, duration=None), capture_output=True, text=True, timeout=130,
                         env={**env, **RT_ENV})
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "run complete: 'eq17' ran 3 s from its start" in out.stdout, out.stdout[-4000:]
    assert "reference_node finished: stopping the graph" in out.stdout, out.stdout[-4000:]
    assert "[ERROR]" not in out.stdout, [ln for ln in out.stdout.splitlines() if "[ERROR]" in ln]

    from uwarm_control.reference_sources import make_analytic
    from uwarm_core.config import load_params
    from uwarm_tools.report.engagement import analyse
    from uwarm_tools.report.runs import load_run

    run = load_run(run_dir / f"{run_dir.name}.mcap")
    cfg = root / "config"
    scen = cfg / "scenarios" / f"{SCENARIO}.yaml"
    eq17 = make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", scen], "reference_node"))
    got = analyse(run.t, run.q, run.qd, run.command_t, run.command, eq17.sample, until_s=armed_until_s(run))
    # The scenario's 3 s, to a period: the reference's end instant is published, and the fit of t0 is to the ms.
    assert 3.0 - 0.1 <= got.window_s <= 3.0 + 0.05, got.summary()
