"""Issue 22 item 3, one writer: a second adrc_node (PD-FL, its own node name) started on an armed RS232
HIL graph with `uwarm run` commands at once; the plant applies none of it. Over one graph:
tracking until the hand-over is within the band a lone run is judged in (test_hil), every torque the
virtual plant applied is one the bound controller commanded, `uwarm status` and /plant/engagement name
the second node and count its refused commands, and `uwarm arm --take-over` hands the arm to it, from
which every applied torque is the new writer's. The bag's events list the writer and the refused one."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from support import stop
from test_hil import (
    LONE_SIM_SETTLE_S,
    SCENARIO,
    _messages,
    _stamp,
    _workspace,
    armed_spans,
    band_of,
    eq17_analysis,
    link_timing_of,
    lone_sim_rmse,
    set_scenario,
    start_unengaged,
    uwarm_cli,
)
from test_hil_isolation import RATED

from uwarm_ros import rosutil

SCENARIO_S = 9.5  # s of Eq. 17: JUDGED_S under the first writer, then the hand-over
JUDGED_S = 6.0  # judged against the lone sim over the same stretch (test_hil judges 8 s of a run of its own)
# Scenario time `uwarm arm --take-over` is started at: its process start, its wait for the loop (the
# controllers' 1 Hz /diagnostics) and the new writer's first command took 1.2-1.7 s here, within the run.
TAKE_OVER_AT_S = JUDGED_S
SECOND = "adrc_b"


def _second_params(root, tmp_path) -> list[str]:
    """adrc_node's params files, its section renamed to the second node's name (as its operator would)."""
    cfg = root / "config"
    args = ["--params-file", str(cfg / "arm.yaml")]
    for src in (cfg / "adrc.yaml", cfg / "pd_fl.yaml", cfg / "scenarios" / f"{SCENARIO}.yaml"):
        doc = yaml.safe_load(src.read_text())
        if "adrc_node" in doc:
            out = tmp_path / f"{SECOND}-{src.name}"
            out.write_text(yaml.safe_dump({SECOND: doc["adrc_node"]}))
            args += ["--params-file", str(out)]
    return args


def _applied_by(bag, controllers: dict[str, tuple[float, float]]) -> dict[str, list]:
    """Per controller and stretch [from, to) s, while armed: the applied torques (nonzero effort) that are none
    of that controller's commands of the last 0.3 s, to within the box's per-mille resolution; and how many
    were judged ('n:<name>')."""
    cmds: dict[str, list] = {}
    for m in _messages(bag, "/joint_command"):
        cmds.setdefault(m.controller, []).append((_stamp(m), np.array(m.effort)))
    resolution = np.array(RATED) / 1000.0 + 1e-9
    out: dict[str, list] = {}
    armed = armed_spans(bag)  # the stop's hold after the run applies the drives' own torque, nobody's command
    for name, (t0, t1) in controllers.items():
        ct = np.array([t for t, _ in cmds[name]])
        cv = np.array([e for _, e in cmds[name]])
        bad, n = [], 0
        for m in _messages(bag, "/joint_states"):
            t, e = _stamp(m), np.array(m.effort)
            if not (t0 <= t < t1) or not np.any(e) or not any(a <= t < b for a, b in armed):
                continue
            n += 1
            recent = cv[(ct <= t + 1e-9) & (ct >= t - 0.3)]
            if not np.any(np.all(np.abs(recent - e) <= resolution, axis=1)):
                bad.append((round(t, 3), e.tolist()))
        out[name], out[f"n:{name}"] = bad, [n]
    return out


def _apart(bag) -> int:
    """States answered by both controllers with torques more than 0.05 N m apart: what both-applied would mix."""
    by_stamp: dict[tuple[float, str], np.ndarray] = {}
    for m in _messages(bag, "/joint_command"):
        by_stamp[(round(_stamp(m), 4), m.controller)] = np.array(m.effort)
    return sum(1 for (t, c), e in by_stamp.items() if c == "adrc" and (t, "pd_fl") in by_stamp
               and np.max(np.abs(e - by_stamp[(t, "pd_fl")])) > 0.05)


@pytest.mark.timeout(150)
def test_a_second_controller_on_an_armed_hil_graph_is_refused_named_and_can_take_over(ros_workspace, domain, ros,
                                                                                      tmp_path):
    from uwarm_core.engagement import ENGAGEMENT_TOPIC, REFERENCE_STATE_TOPIC
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS

    from uwarm_msgs.msg import Engagement, ReferenceState

    root, env = _workspace(tmp_path)
    set_scenario(root, duration_s=SCENARIO_S)
    node, executor = ros
    plant: list[Engagement] = []
    zero: list[int] = []
    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, plant.append, ENGAGEMENT_QOS)
    node.create_subscription(ReferenceState, REFERENCE_STATE_TOPIC, lambda m: zero.append(
        m.scenario_zero.sec * 1_000_000_000 + m.scenario_zero.nanosec) if m.scenario_started else None, ENGAGEMENT_QOS)

    def spin_until(cond, timeout: float) -> bool:
        return rosutil.spin_until(node, cond, timeout, executor=executor)

    def uwarm(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        return uwarm_cli(env, *args, timeout=timeout)

    run_dir = tmp_path / "hil-writer"
    graph, out = start_unengaged("rs232", run_dir, env)
    second = None
    try:
        # Armed by hand with one controller up: it binds. The scenario's clock waits for `uwarm start`, so
        # however long the second node takes to come up, the judged stretch is the same.
        armed = uwarm("arm", "--wait", "40")
        assert armed.returncode == 0 and "arm: writer: /adrc_node" in armed.stdout, armed.stdout + "".join(out.lines)
        assert spin_until(lambda: bool(plant) and plant[-1].writer == "/adrc_node", 10), plant[-1:]
        second = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_control", "adrc_node",
                                   "--ros-args", "-r", f"__node:={SECOND}", *_second_params(root, tmp_path),
                                   "-p", "controller:=pd_fl", "-p", "reference_sync:=latest"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        # Its commands come at once (it takes over from zero torque where the arm is): refused, and named.
        assert spin_until(lambda: f"/{SECOND}" in plant[-1].refused_writers and plant[-1].writer_refused > 0, 30), \
            (plant[-1], "".join(out.lines[-30:]))
        assert plant[-1].writer == "/adrc_node" and plant[-1].state == "ARMED"
        started = uwarm("start", "--wait", "20")
        assert started.returncode == 0, started.stdout + started.stderr
        status = uwarm("status", "--wait", "1.5")
        line = next((ln for ln in status.stdout.splitlines() if ln.startswith("writer:")), "")
        assert line.startswith("writer: /adrc_node; REFUSED") and f"/{SECOND}: " in line, status.stdout
        # The hand-over, TAKE_OVER_AT_S into the scenario (its clock: the reference's t = 0).
        assert spin_until(lambda: bool(zero), 30), "the reference never started"
        assert spin_until(lambda: time.time_ns() >= zero[-1] + TAKE_OVER_AT_S * 1e9, 30)
        took = uwarm("arm", "--take-over", "--wait", "30")
        assert took.returncode == 0 and f"arm: writer: /{SECOND} (was /adrc_node)" in took.stdout, \
            took.stdout + took.stderr
        graph.wait(timeout=60)
    finally:
        if graph.poll() is None:
            graph.kill()
            graph.wait()
        if second is not None:
            stop(second)
    log = out.text()
    assert graph.returncode == 0, log[-4000:]
    assert "disarmed: command deadline" not in log, log[-4000:]
    assert log.count(f"commands from /{SECOND} on /joint_command refused") == 1, log[-4000:]  # one WARN
    assert "[ERROR]" not in log, [ln for ln in log.splitlines() if "[ERROR]" in ln]

    bag = run_dir / f"{run_dir.name}.mcap"
    run, got = eq17_analysis(root, bag)
    writers = [e for e in run.timeline.events if e.kind in ("writer", "refused writer")]
    assert [(e.kind, e.detail.split(":")[0]) for e in writers] == [
        ("writer", "/adrc_node"), ("refused writer", f"/{SECOND}"), ("writer", f"/{SECOND}"),
        ("refused writer", "/adrc_node")], writers  # handed over: the old writer is refused in this arming
    handed = writers[2].stamp_ns / 1e9
    # Tracking under the first writer, from Eq. 17's t = 0 to the hand-over, against a lone run's band (both from
    # LONE_SIM_SETTLE_S after t = 0: the lone run starts its controller there).
    t0 = got.reference_t0_s
    t_hand = handed - run.t0_ns / 1e9
    stretch = (run.t >= t0 - 1e-9) & (run.t < t_hand)
    window = float(run.t[stretch][-1] - t0)
    assert window >= JUDGED_S, (window, t0, t_hand)
    judged = stretch & (run.t >= t0 + LONE_SIM_SETTLE_S - 1e-9)
    rmse = np.sqrt(np.mean((run.qd[judged] - run.q[judged]) ** 2, axis=0))
    band = band_of(lone_sim_rmse(root, window, link_timing_of(root, "rs232")))
    assert np.all(rmse <= band) and np.all(rmse < 0.03), (rmse.tolist(), band.tolist())
    # Every torque applied is the writer's: ADRC's until the hand-over (one period's slack at it), PD-FL's after.
    applied = _applied_by(bag, {"adrc": (0.0, handed - 0.06), "pd_fl": (handed + 0.06, float("inf"))})
    assert not applied["adrc"] and not applied["pd_fl"], (applied["adrc"][:5], applied["pd_fl"][:5])
    # judged: ADRC's stretch (>= 5 s; the hand-over comes when the take-over process is up) and PD-FL's
    assert applied["n:adrc"][0] > 100 and applied["n:pd_fl"][0] > 5, applied
    assert _apart(bag) > 20  # the two differed: applying both would have shown (the issue: 218 of 253 periods)
    print(f"\nwriter: RMSE {np.round(rmse, 5).tolist()} <= {np.round(band, 5).tolist()} over {window:.2f} s; "
          f"applied {applied['n:adrc'][0]} ADRC then {applied['n:pd_fl'][0]} PD-FL torques, all the writer's; "
          f"refused {plant[-1].writer_refused}; status: {line}")
