"""The realtime sim's scenario clock is the trajectory's, as in HIL, and its report tells the run as it
was: launched without --engage, armed, a wait, started; Eq. 19's onset is the scenario's onset after the
trajectory's t = 0, the run ends the scenario's duration after it, and `uwarm report` judges that part
(events listed at their stamps). A second graph, stopped early (Ctrl-C), is reported cut short.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import RT_ENV

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.05
DURATION = 4.0  # s of the scenario from the trajectory's t = 0
ONSET = 1.5     # s: Eq. 19 from here, on the scenario's clock
WAIT = 40       # states between `uwarm arm` and `uwarm start` (2 s): the onset must not count them


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _workspace(tmp_path: Path) -> Path:
    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((ROOT / "config" / "scenarios" / "paper_disturbance.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["duration_s"] = DURATION
    scen["sim_node"]["ros__parameters"]["disturbance"]["start_s"] = ONSET
    (root / "config" / "scenarios" / "rt.yaml").write_text(yaml.safe_dump(scen))
    return root


def _launch(root: Path, run_dir: Path, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, "UWARM_ROOT": str(root), **RT_ENV}
    return subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--arg", "clock=realtime",
                             "--arg", "reference_sync=latest", "--arg", "scenario=rt", "--arg", "run=rt",
                             "--arg", f"run_dir={run_dir}", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)


def _report(bag: Path) -> tuple[int, dict]:
    """`uwarm report BAG` (in this process: the imports are loaded): its exit code, report.json, stderr."""
    import contextlib
    import json

    from uwarm_tools.report import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(bag), "--no-figures", "--no-progress"])
    return code, json.loads((bag.parent / "report.json").read_text()) | {"stderr": err.getvalue()}


@pytest.mark.timeout(240)
def test_scenario_clock_starts_at_the_trajectory_and_the_report_judges_from_there(ros_workspace, domain, tmp_path):
    from sensor_msgs.msg import JointState
    from uwarm_core.engagement import ARMED
    from uwarm_ros.rosutil import STATE_QOS

    from uwarm_tools import operate

    root = _workspace(tmp_path)
    run_dir = tmp_path / "rt"
    launch = _launch(root, run_dir)
    op = operate.Operator("realtime_run_person")
    states: list = []
    op.node.create_subscription(JointState, "/joint_states", states.append, STATE_QOS)
    said = io.StringIO()

    def wait(cond, what: str, timeout: float = 60.0) -> None:
        assert op.spin_until(cond, timeout), f"timed out waiting for {what}: {said.getvalue()}"

    try:
        op.listen("/joint_states", "/reference")
        wait(lambda: not op.graph_ready(["recorder_node", "reference_node", "adrc_node", "sim_node"]), "the graph")
        assert operate.arm(op, 30.0, said) == 0, said.getvalue()
        wait(lambda: op.engagement is not None and op.engagement.state == ARMED, "ARMED")
        k = len(states)
        wait(lambda: len(states) >= k + WAIT, "the wait between arm and start")
        assert operate.start(op, 30.0, out=said) == 0, said.getvalue()
        t_started = time.monotonic()
    finally:
        op.close()
    log = launch.communicate(timeout=120)[0]
    wall = time.monotonic() - t_started
    assert launch.returncode == 0, log[-4000:]
    assert "run complete" in log and "ERROR" not in log, log[-4000:]
    assert wall >= DURATION, wall  # paced by the wall clock: the scenario's seconds after the start

    from uwarm_tools.bag import read_messages

    bag = run_dir / "rt.mcap"
    msgs = {t: [m.message for m in read_messages(bag, topics=[t])]
            for t in ("/joint_states", "/joint_command", "/sim/ground_truth", "/reference", "/reference/state",
                      "/plant/engagement")}
    zero = next(_ns(m.scenario_zero) for m in msgs["/reference/state"] if m.scenario_started)
    start = next(_ns(m.header.stamp) for m in msgs["/reference/state"] if m.phase == "approach")
    armed = next(_ns(m.header.stamp) for m in msgs["/plant/engagement"] if m.state == ARMED)
    assert start - armed >= WAIT * PERIOD * 1e9 - 1  # stamps on the sim's clock
    # Eq. 19 acts from the trajectory's t = 0 plus the scenario's onset, not from the arming.
    onset = next(_ns(m.header.stamp) for m in msgs["/sim/ground_truth"] if np.any(np.asarray(m.external_torque)))
    assert 0 <= onset - (zero + ONSET * 1e9) <= PERIOD * 1e9 + 1, (onset, zero)
    # The run ends the scenario's duration after that t = 0: the last reference is its end's instant.
    last_ref = _ns(msgs["/reference"][-1].header.stamp)
    assert 0 <= last_ref - (zero + DURATION * 1e9) < PERIOD * 1e9, (last_ref, zero)
    # Wall-paced from the sim's start: every tick's state, and the controller answers them once armed.
    stamps = np.array([_ns(m.header.stamp) for m in msgs["/joint_states"]]) / 1e9
    assert np.allclose(np.diff(stamps), PERIOD)
    answered = stamps[stamps >= _ns(msgs["/joint_command"][0].header.stamp) / 1e9 - 1e-9]
    assert len(msgs["/joint_command"]) >= 0.8 * len(answered)
    assert all(np.all(np.abs(np.asarray(c.effort)) <= [28.0, 11.0]) for c in msgs["/joint_command"])

    code, r = _report(bag)
    assert code == 0 and r["run_complete"] is True and r["wall_clock"] is True, r["stderr"] + str(r["events"])
    assert r["scenario_duration_s"] == DURATION and r["duration_s"] == pytest.approx(DURATION, abs=PERIOD)
    assert r["samples"] == pytest.approx(DURATION / PERIOD + 1, abs=1)  # from t = 0 only: no hold, no approach
    assert r["settling_window_end_s"] == pytest.approx(ONSET)
    assert all(0.0 < v < 0.2 for v in r["rmse_rad"].values()), r["rmse_rad"]
    events = {e["event"]: e for e in reversed(r["events"])}  # the first of each kind
    assert events["arm"]["stamp_s"] == pytest.approx(armed / 1e9, abs=1e-9)
    assert events["start"]["stamp_s"] == pytest.approx(start / 1e9, abs=1e-9)
    assert events["t = 0"]["t_s"] == 0.0 and events["arm"]["t_s"] < events["start"]["t_s"] < 0.0
    assert r["engagement"]["hold_max_rad"] < 0.02


@pytest.mark.timeout(180)
def test_a_realtime_run_stopped_early_is_reported_cut_short(ros_workspace, domain, tmp_path):
    import signal

    from sensor_msgs.msg import JointState
    from uwarm_core.engagement import REFERENCE_STATE_TOPIC
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_ros.rosutil import STATE_QOS

    from uwarm_msgs.msg import ReferenceState
    from uwarm_tools import operate

    root = _workspace(tmp_path)
    run_dir = tmp_path / "cut"
    launch = _launch(root, run_dir, "--engage")
    op = operate.Operator("realtime_cut_person")
    states: list = []
    phases: list = []
    op.node.create_subscription(JointState, "/joint_states", states.append, STATE_QOS)
    op.node.create_subscription(ReferenceState, REFERENCE_STATE_TOPIC, phases.append, ENGAGEMENT_QOS)
    try:
        assert op.spin_until(lambda: any(p.phase == "running" for p in phases), 90), "never ran the trajectory"
        k = len(states)
        assert op.spin_until(lambda: len(states) >= k + 20, 30)  # 1 s of the scenario's 4, then Ctrl-C
    finally:
        op.close()
        launch.send_signal(signal.SIGINT)
    log = launch.communicate(timeout=120)[0]
    assert "run complete" not in log, log[-4000:]
    code, r = _report(run_dir / "rt.mcap")
    assert code == 1 and r["run_complete"] is False and r["incomplete"] == "cut short", r
    assert 0.5 < r["duration_s"] < DURATION - 1.0 and "run cut short" in r["stderr"], r["stderr"]
    # (the writer's binding, tests/test_hil_writer.py, comes in between: not this test's)
    assert [e["event"] for e in r["events"] if e["event"] != "writer"][:3] == ["arm", "start", "t = 0"], r["events"]
