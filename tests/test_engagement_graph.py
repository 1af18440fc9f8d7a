"""Issue 12 "Done when", on the realtime sim, as a person at the pool does it: launch the graph (no
--engage), wait for it, `uwarm arm`, wait, `uwarm start`, then freeze the controller (SIGSTOP) and
let it go (SIGCONT). Judged from the bag and the live topics:

- disarmed until `uwarm arm`: the arm rests at the start pose, no command;
- at the arming no torque step above the slew limit, and the arm holds its pose within 0.02 rad
  until the start;
- from the start of the trajectory (its approach apart) the RMSE is within 1.2x of lockstep's;
- a frozen controller leads to zero torque within 3 periods (the plant's deadline), the plant
  disarmed with the reason, and it stays at zero after SIGCONT until armed again.
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import RT_ENV, LaunchOutput

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "engage_rt"
PERIOD = 0.05


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.timeout(200)
def test_realtime_sim_arm_hold_start_track_freeze(ros_workspace, domain, tmp_path):
    from uwarm_core.engagement import ARMED

    from uwarm_tools import operate

    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((root / "config" / "scenarios" / "paper_nominal.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["scenario"] = SCENARIO
    scen["sim_node"]["ros__parameters"]["duration_s"] = 600.0  # the person stops the run, not the scenario
    (root / "config" / "scenarios" / f"{SCENARIO}.yaml").write_text(yaml.safe_dump(scen))
    run_dir = tmp_path / "run"
    env = {**os.environ, "UWARM_ROOT": str(root), **RT_ENV}
    launch = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--arg", "clock=realtime",
                               "--arg", "reference_sync=latest", "--arg", f"scenario={SCENARIO}",
                               "--arg", "run=run", "--arg", f"run_dir={run_dir}"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    out = LaunchOutput(launch)
    op = operate.Operator("engage_test_person")
    states: list = []
    from sensor_msgs.msg import JointState
    from uwarm_ros.rosutil import STATE_QOS

    op.node.create_subscription(JointState, "/joint_states", states.append, STATE_QOS)

    def wait(cond, what: str, timeout: float = 60.0) -> None:
        assert op.spin_until(cond, timeout), f"timed out waiting for {what}\n" + "".join(out.lines[-30:])

    def more_states(n: int) -> None:
        k = len(states)
        wait(lambda: len(states) >= k + n, f"{n} more states")

    try:
        op.listen("/joint_states", "/reference")
        nodes = ["recorder_node", "reference_node", "adrc_node", "sim_node"]
        wait(lambda: not op.graph_ready(nodes), "the graph")  # what a person waits 10 s for
        more_states(20)  # 1 s disarmed: the arm on its stand
        assert op.engagement.state == "DISARMED"
        # The person's commands through the test's own operator (what `uwarm arm` / `uwarm start` run).
        said = io.StringIO()
        assert operate.arm(op, 30.0, said) == 0, said.getvalue()
        wait(lambda: op.engagement is not None and op.engagement.state == ARMED, "ARMED")
        more_states(60)  # 3 s armed, holding
        assert op.engagement.state == ARMED, op.engagement.reason + "\n" + "".join(out.lines[-40:])
        assert operate.start(op, 30.0, out=said) == 0 and "approach" in said.getvalue(), \
            said.getvalue() + op.engagement.reason + "\n" + "".join(out.lines[-40:])
        more_states(20 * 14)  # the approach (~1 s) and 13 s of Eq. 17
        assert op.engagement.state == ARMED, op.engagement.reason + "\n" + "".join(out.lines[-40:])  # stayed armed

        # Freeze the controller: the plant's deadline stops it, the drives holding the arm.
        pid = int(out.find(r"started adrc_node \(pid (\d+)\)").group(1))
        frozen_at, t_freeze = len(states), _stamp(states[-1])
        os.kill(pid, signal.SIGSTOP)
        try:
            wait(lambda: op.engagement.state != ARMED, "the deadline to stop the plant", 10)
            assert op.engagement.state == "HOLDING" and "command deadline" in op.engagement.reason
            held_at = len(states)
            more_states(5)
        finally:
            os.kill(pid, signal.SIGCONT)
        more_states(20)  # 1 s after SIGCONT: the controller is back, the plant stays stopped, holding
        assert op.engagement.state == "HOLDING"
        assert held_at - frozen_at <= 6, f"the stop came {held_at - frozen_at} periods after the freeze"
        moved = np.ptp([m.position for m in states[held_at:]], axis=0)
        assert moved.max() < 0.05, f"the held arm moved {moved} rad"
        said = io.StringIO()
        assert operate.arm(op, 30.0, said) == 0 and "epoch 2" in said.getvalue(), said.getvalue()
        more_states(20)
        assert any(np.any(np.abs(m.effort) > 0.01) for m in states[-10:]), "not driving after the re-arm"
    finally:
        op.close()
        if launch.poll() is None:
            launch.send_signal(signal.SIGINT)
        launch.wait(timeout=60)
    log = out.text()
    assert launch.returncode == 0, log[-4000:]
    assert "ERROR" not in log, [ln for ln in log.splitlines() if "ERROR" in ln]  # a clean run logs no ERROR

    from uwarm_control.reference_sources import make_analytic
    from uwarm_core.config import load_params
    from uwarm_lab.offline import run_scenario
    from uwarm_tools.report.engagement import LONE_SIM_SETTLE_S, analyse
    from uwarm_tools.report.runs import load_run

    cfg = root / "config"
    run = load_run(run_dir / "run.mcap")
    t_freeze_run = t_freeze - run.t0_ns / 1e9  # the run's time axis starts at its first sample
    eq17 = make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", cfg / "scenarios" / f"{SCENARIO}.yaml"],
                                     "reference_node"))
    got = analyse(run.t, run.q, run.qd, run.command_t, run.command, eq17.sample, until_s=t_freeze_run - 0.2,
                  from_s=LONE_SIM_SETTLE_S)  # as the lockstep run below is judged
    print(f"\n{got.summary()}")
    # Disarmed: on the stand, exactly; the first commands step from zero within the slew limit.
    assert np.abs(run.q[run.t < got.armed_s] - run.q[0]).max() == 0.0
    slew = np.array(yaml.safe_load((cfg / "arm.yaml").read_text())
                    ["/**"]["ros__parameters"]["arm"]["torque_rate_limit"]) * PERIOD
    assert np.all(got.step_max <= slew + 1e-9), (got.step_max, slew)
    # Held within 0.02 rad from the arming until the start; the reference is Eq. 17 from its t = 0.
    assert got.moving_s - got.armed_s > 2.0 and got.hold_max_rad < 0.02, got.summary()
    assert got.reference_fit < 1e-3, got.summary()  # Eq. 17 from t0 (t0 found to the ms)
    assert got.window_s > 10.0, got.summary()
    # Lockstep over the same stretch, started where the engaged run meets Eq. 17 (its first point, at rest; the
    # scenario's own start is 0.1 rad off it), its controller from zero torque there: both judged from a second on.
    lock = run_scenario(cfg, SCENARIO, sim_overrides={"duration_s": got.window_s},
                        on_reference=True).rmse(LONE_SIM_SETTLE_S)
    print(f"lockstep over the same {got.window_s:.1f} s of Eq. 17: {lock.tolist()}")
    assert np.all(got.rmse <= 1.2 * lock), (got.rmse, lock)


@pytest.mark.parametrize("after, code, said", [
    ({"state": "DISARMED", "reason": "command deadline: no command for 3 periods", "deadline_trips": 1}, 1,
     "did not stay armed"),
    ({"state": "FAULT", "reason": "joint1: overcurrent", "deadline_trips": 0}, 1, "did not stay armed"),
    ({"state": "DISARMED", "reason": "sim_node stopping", "deadline_trips": 0}, 0, "then disarmed: sim_node stopping"),
])
def test_arm_blames_the_loop_only_for_a_deadline_trip_or_a_fault(after, code, said):
    """`uwarm arm` (and engage) fails when the plant leaves ARMED by its command deadline or a fault
    right after the arming; a plant disarmed on purpose (a short lockstep scenario that has already
    ended, a `uwarm disarm`) is said, not reported as the controller's failure."""
    from types import SimpleNamespace

    from uwarm_tools import operate

    def state(**kw):
        return SimpleNamespace(**{"state": "DISARMED", "epoch": 0, "reason": "", "deadline_trips": 0,
                                  "deadline_s": 0.15, **kw})

    class Op:
        engagement = state()

        def call(self, service, timeout):
            self.engagement = state(state="ARMED", epoch=1, reason="armed")
            return True, "armed (epoch 1)"

        def spin_until(self, condition, timeout):
            return condition()

        def watch_armed(self, epoch, seconds):
            assert epoch == 1
            self.engagement = state(epoch=1, **after)
            return after["reason"]

    out = io.StringIO()
    assert operate.arm(Op(), 5.0, out, now=True) == code
    assert said in out.getvalue()


@pytest.mark.parametrize("starting, clears, code, asked_first", [
    (True, True, 0, False),    # the HIL box's pty comes late: waited out, then armed
    (True, False, 1, False),   # still faulted when the plant is up: asked, refused with the reason
    (False, True, 1, True),    # a fault of a plant that is up: asked at once, no wait would change it
])
def test_arm_waits_out_only_a_fault_of_a_plant_still_coming_up(starting, clears, code, asked_first):
    """`uwarm arm` typed right after the launch: a FAULT while the plant says it is still coming up is
    waited out (engage arms through the same function); any other fault is asked about at once."""
    from types import SimpleNamespace

    from uwarm_tools import operate

    def state(**kw):
        return SimpleNamespace(**{"state": "FAULT", "epoch": 0, "reason": "fault: serial: cannot open",
                                  "deadline_trips": 0, "deadline_s": 0.15, "starting": starting, **kw})

    class Op:
        def __init__(self) -> None:
            self.engagement = state()
            self.calls: list[str] = []
            self.waited = False

        def wait_ready(self, nodes, wait_s, fault_ok=False):
            assert fault_ok
            return []

        def commanders(self):
            return ["adrc_node"]

        def spin_until(self, condition, timeout):
            if not self.waited and not condition():  # the wait for the fault: the plant comes up, or not
                self.waited = True
                self.calls.append("came up")
                self.engagement = state(state="DISARMED", reason="fault cleared") if clears else state(starting=False)
            return condition()

        def call(self, service, timeout):
            self.calls.append(service)
            if self.engagement.state == "FAULT":
                return False, f"arm refused: fault active: {self.engagement.reason}"
            self.engagement = state(state="ARMED", epoch=1, reason="armed (epoch 1)", starting=False)
            return True, "armed (epoch 1)"

        def watch_armed(self, epoch, seconds):
            return None

    op = Op()
    out = io.StringIO()
    assert operate.arm(op, 5.0, out) == code, out.getvalue()
    assert (op.calls[0] == "/plant/arm") == asked_first, op.calls
    assert ("waiting up to" in out.getvalue()) == starting, out.getvalue()
    if code:
        assert "arm refused: fault active: fault: serial: cannot open" in out.getvalue()
