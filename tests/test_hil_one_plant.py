"""One plant per controller (docs/pool.md, "One plant per controller"): a second plant started by hand on
the domain of an RS232 HIL graph, as `ros2 run uwarm_sim sim_node` typed into the rig's terminal would be.

While it is up the rig's plant refuses an arming, naming it; once it is stopped the arming goes through.
Started again for the whole run (its states, at a pose of its own, on the same /joint_states), it is
refused by the controller (one WARN, counted on its /diagnostics, named by `uwarm status`): no command
answers one of its states, the run ends as planned, and the tracking of the rig's own states is within
the band a lone run is judged in. The bag holds both plants' states on one topic; the second sim,
never armed (both plants refuse), carries zero effort, which is how the test tells its states apart
(the report, which cannot, says the bag holds two plants)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import stop
from test_hil import (
    LONE_SIM_SETTLE_S,
    _messages,
    _stamp,
    _workspace,
    armed_until_s,
    band_of,
    eq17_of,
    link_timing_of,
    lone_sim_rmse,
    set_scenario,
    start_unengaged,
    uwarm_cli,
)

from uwarm_ros import rosutil

SCENARIO_S = 6.0  # s of Eq. 17 from its t = 0: the run ends by itself (reference_node's end_after_s)
JUDGED_S = 5.0
ROGUE_POSE = (0.2, 1.2)  # rad: the second sim's arm, ~1 rad from hil_test's trajectory (its states, used: a step)


def _rogue(root: Path, env: dict[str, str], log: Path) -> subprocess.Popen[str]:
    """A second sim_node, realtime, as a person would start it by hand on the rig's domain."""
    cfg = root / "config"
    # A file, not ``-p``: rclpy lets the files' ``sim_node:`` keys win over ``-p``'s wildcard ones.
    own = root / "rogue_sim.yaml"
    own.write_text("sim_node:\n  ros__parameters:\n    clock_mode: realtime\n"
                   f"    initial_position: [{ROGUE_POSE[0]}, {ROGUE_POSE[1]}]\n")
    with log.open("w") as out:  # the child keeps its own descriptor
        return subprocess.Popen(
            [sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_sim", "sim_node", "--ros-args",
             *[a for f in (cfg / "arm.yaml", cfg / "sim.yaml", cfg / "scenarios" / "paper_nominal.yaml", own)
               for a in ("--params-file", str(f))]],
            stdout=out, stderr=subprocess.STDOUT, text=True, env=env)


def _rig_only(run, rogue_stamps: set[int]):
    """The run's samples without the second sim's (their stamps): the rig's own states."""
    stamps = run.t0_ns + np.round(run.t * 1e9).astype(np.int64)
    keep = ~np.isin(stamps, np.array(sorted(rogue_stamps), dtype=np.int64))
    return dataclasses.replace(run, t=run.t[keep], q=run.q[keep], qd=run.qd[keep])


@pytest.mark.timeout(180)
def test_a_second_plant_on_the_domain_is_refused_by_the_plant_and_the_controller(ros_workspace, domain, ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from uwarm_core.engagement import ENGAGEMENT_TOPIC
    from uwarm_core.names import DIAGNOSTICS
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_tools.report.engagement import analyse
    from uwarm_tools.report.runs import load_run

    from uwarm_msgs.msg import Engagement

    root, env = _workspace(tmp_path)
    set_scenario(root, duration_s=SCENARIO_S)
    node, executor = ros
    plants: dict[str, str] = {}  # instance -> plant kind
    last: dict[str, Engagement] = {}  # instance -> its latest engagement
    diag: dict[str, dict[str, str]] = {}

    def on_engagement(msg: Engagement) -> None:
        plants[msg.instance], last[msg.instance] = msg.plant, msg

    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, on_engagement, ENGAGEMENT_QOS)

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(DiagnosticArray, DIAGNOSTICS, on_diag, 50)

    def spin_until(cond, timeout: float) -> bool:
        return rosutil.spin_until(node, cond, timeout, executor=executor)

    def value(key: str) -> str:
        return next((v[key] for v in diag.values() if key in v), "")

    def following() -> list[str]:
        """The plant each of the controller and the reference follows (their ``plant.instance``)."""
        return [v["plant.instance"] for v in diag.values() if "plant.instance" in v]

    def uwarm(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
        return uwarm_cli(env, *args, timeout=timeout)

    run_dir = tmp_path / "hil-one-plant"
    graph, out = start_unengaged("rs232", run_dir, env)
    rogue = second = None
    try:
        assert spin_until(lambda: "rs232" in plants.values(), 60), "".join(out.lines[-30:])
        rig = next(i for i, kind in plants.items() if kind == "rs232")
        # The controller and the reference follow the rig's plant, up (its box's line open), before the second comes.
        assert spin_until(lambda: following() == [rig, rig] and last[rig].state == "DISARMED", 60), (diag, last[rig])
        rogue = _rogue(root, env, tmp_path / "rogue-1.log")
        assert spin_until(lambda: "sim" in plants.values(), 60), "the second sim_node never published"
        first = next(i for i, kind in plants.items() if kind == "sim")
        # The rig's plant hears it (its /diagnostics say so): an arming is refused, naming it.
        assert spin_until(lambda: first in value("other_plants"), 30), diag
        refused = uwarm("arm", "--wait", "40")
        assert refused.returncode != 0, refused.stdout
        # Both plants serve /plant/arm, and both refuse: the answer that came first names the other one.
        assert "another plant publishes on this ROS domain" in refused.stdout, refused.stdout
        assert first in refused.stdout or rig in refused.stdout, refused.stdout
        stop(rogue)
        assert spin_until(lambda: value("other_plants") == "none", 30), diag  # 3 s of silence: it is gone
        armed = uwarm("arm", "--wait", "40")
        assert armed.returncode == 0, armed.stdout + armed.stderr + "".join(out.lines[-30:])
        # Started again, armed run on: heard by the plant, its states refused by the controller.
        second = _rogue(root, env, tmp_path / "rogue-2.log")
        assert spin_until(lambda: len([k for k in plants.values() if k == "sim"]) == 2, 60)
        again = next(i for i, kind in plants.items() if kind == "sim" and i != first)
        assert spin_until(lambda: again in value("other_plants") and int(value("plant.refused_states") or 0) > 0, 30), \
            str({n: {k: v for k, v in d.items() if "plant" in k} for n, d in diag.items()})
        assert following() == [rig, rig], diag
        started = uwarm("start", "--wait", "20")
        assert started.returncode == 0, started.stdout + started.stderr
        status = uwarm("status", "--wait", "1.5")
        line = next((ln for ln in status.stdout.splitlines() if ln.startswith("PLANTS:")), "")
        assert status.stdout.startswith("plant: ARMED (rs232"), status.stdout
        assert f"sim plant {again} (DISARMED)" in line and f"the controller follows {rig}" in line, status.stdout
        graph.wait(timeout=90)
    finally:
        if graph.poll() is None:
            graph.kill()
            graph.wait()
        for proc in (rogue, second):
            if proc is not None and proc.poll() is None:
                stop(proc)
    log = out.text()
    assert graph.returncode == 0, log[-4000:]
    assert "disarmed: command deadline" not in log, log[-4000:]
    assert "[ERROR]" not in log, [ln for ln in log.splitlines() if "[ERROR]" in ln]
    assert "now following plant" not in log, log[-4000:]  # the controller and reference kept to the rig
    assert log.count(f"the engagement of plant {again} (sim) is refused: this controller follows plant {rig}") == 1
    # One WARN per refused publisher: the first sim's and the second's (a new process: another GID).
    assert sum("refused (not used): this controller uses those of plant" in ln for ln in log.splitlines()) == 2, \
        log[-4000:]

    bag = run_dir / f"{run_dir.name}.mcap"
    states = _messages(bag, "/joint_states")
    rogue_states = [m for m in states if not np.any(np.array(m.effort))
                    and np.allclose(m.position, ROGUE_POSE, atol=0.05)]
    assert len(rogue_states) > 5 * 20, len(rogue_states)  # the second sim published through the run
    rogue_stamps = {round(_stamp(m) * 1e9) for m in rogue_states}
    answered = {round(_stamp(m) * 1e9) for m in _messages(bag, "/joint_command")}
    assert not rogue_stamps & answered  # no command answered one of its states

    run = load_run(bag)
    assert run.timeline.other_plants and run.timeline.events  # the report says the bag holds two plants
    rig_run = _rig_only(run, rogue_stamps)
    got = analyse(rig_run.t, rig_run.q, rig_run.qd, rig_run.command_t, rig_run.command, eq17_of(root).sample,
                  until_s=armed_until_s(run))
    t0 = got.reference_t0_s
    stretch = (rig_run.t >= t0 - 1e-9) & (rig_run.t <= t0 + JUDGED_S)
    window = float(rig_run.t[stretch][-1] - t0)
    assert window >= JUDGED_S - 0.1, window
    judged = stretch & (rig_run.t >= t0 + LONE_SIM_SETTLE_S - 1e-9)  # as the lone run is judged
    rmse = np.sqrt(np.mean((rig_run.qd[judged] - rig_run.q[judged]) ** 2, axis=0))
    band = band_of(lone_sim_rmse(root, window, link_timing_of(root, "rs232")))
    assert np.all(rmse <= band) and np.all(rmse < 0.03), (rmse.tolist(), band.tolist())
    print(f"\none plant: RMSE {np.round(rmse, 5).tolist()} <= {np.round(band, 5).tolist()} over {window:.2f} s; "
          f"{len(rogue_states)} states of the second sim in the bag, none answered; status: {line}")
