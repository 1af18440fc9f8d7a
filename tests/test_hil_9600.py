"""The paper's line: an RS232 HIL graph at 9600 bps (config/driver.yaml's rate) with ADRC commissioned for it
(config/commissioned/adrc_46ms.yaml: the link's 46 ms from sample to torque known to +-5 ms, the simulated
arm's identified model; docs/commissioning.md), started without --duration: the run is the scenario's,
``duration_s`` of Eq. 17 from its own t = 0 (after the engagement and the approach), and reference_node then
ends the graph, cleanly.

The box's answer comes both frames' wire time after a command (45.8 ms of the 50 ms period), so driver_node's
cycle waits for it that long (uwarm_driver.cycle_timing) instead of half a period: each state goes out in
its own cycle, sample to torque is the link's 46 ms, not 96 ms (with the half-period wait every ADRC here
limit-cycled or lagged: bench/results/hil_delay.md). The driver says so at start-up and counts on
/diagnostics the states that were not their cycle's answer and each cycle whose command did not answer the
last state (the controller's ~3 ms to answer missed); the run holds: no deadline trip, no guard reaction,
tracking in the band of the lockstep sim given the same delay and overlay."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import yaml
from support import RT_ENV
from test_hil import (
    _launch_cmd,
    _workspace,
    band_of,
    eq17_analysis,
    link_timing_of,
    lone_sim_rmse,
    set_scenario,
)

SCENARIO_S = 5.0  # s of Eq. 17 from its t = 0: the run ends by itself (reference_node's end_after_s)
JUDGED_S = SCENARIO_S
PAPER_BAUD = 9600  # paper Sect. 6.2; config/driver.yaml's rs232.baudrate
OVERLAY = "adrc_46ms.yaml"  # config/commissioned/: ADRC for this link's delay


def _the_papers_line(root) -> None:
    """The workspace's line back at the paper's 9600 bps (test_hil's workspace runs at its HIL_BAUD)."""
    drv = root / "config" / "driver.yaml"
    doc = yaml.safe_load(drv.read_text())
    doc["/**"]["ros__parameters"]["rs232"]["baudrate"] = PAPER_BAUD
    drv.write_text(yaml.safe_dump(doc))


@pytest.mark.timeout(150)
def test_at_9600_bps_each_state_goes_out_in_its_own_cycle_the_loop_holds_and_the_run_ends_with_its_scenario(
        ros_workspace, domain, tmp_path):
    from uwarm_driver.cycle_timing import feedback_wait_s
    from uwarm_lab.overrides import model_overrides
    from uwarm_tools.report.runs import node_diagnostics

    from uwarm_driver import rs232

    root, env = _workspace(tmp_path)
    _the_papers_line(root)
    set_scenario(root, duration_s=SCENARIO_S)
    run_dir = tmp_path / "hil-9600"
    overlay = root / "config" / "commissioned" / OVERLAY
    out = subprocess.run([*_launch_cmd("rs232", run_dir, duration=None), "--arg", f"model={overlay}"],
                         capture_output=True, text=True, timeout=130, env={**env, **RT_ENV})
    log = out.stdout
    assert out.returncode == 0 and "engaged: plant armed, reference started" in log, log[-4000:] + out.stderr[-2000:]
    assert f"run complete: 'eq17' ran {SCENARIO_S:g} s from its start" in log, log[-4000:]
    assert "reference_node finished: stopping the graph" in log, log[-4000:]
    timing = link_timing_of(root, "rs232")
    assert timing.baud == PAPER_BAUD and timing.sample_to_torque_s == pytest.approx(0.046)
    answer, wait = rs232.answer_time(PAPER_BAUD), feedback_wait_s(0.05, rs232.answer_time(PAPER_BAUD))
    assert f"each cycle waits up to {wait * 1e3:.1f} ms for it" in log, log[-4000:]
    assert "disarmed: command deadline" not in log and "guard: torque limit cycle" not in log, log[-4000:]
    assert "[ERROR]" not in log, [ln for ln in log.splitlines() if "[ERROR]" in ln]

    bag = run_dir / f"{run_dir.name}.mcap"
    said = [v for v in node_diagnostics(bag, "driver_node") if "latency_p50_ms" in v]
    assert said, "no /diagnostics of driver_node in the bag"
    # The cycle waited for the answer and published it: its median from the command to the state out is past
    # the wire's round trip (the half-period wait's was 25 ms), and the states out were their cycles' answers
    # (with the half-period wait none was: each was the cycle before's). A stall of the loaded host may make
    # one miss; a tenth would be a wait that does not fit the wire.
    last = said[-1]
    p50 = float(last["latency_p50_ms"])
    assert p50 >= answer * 1e3, (p50, answer)
    stale, out_n = int(last["states_stale"]), int(last["states_out"])
    assert out_n >= 20 * JUDGED_S and stale <= 0.1 * out_n, last
    late, of = int(last["commands_late"]), int(last["commands_judged"])
    assert of >= 20 * JUDGED_S, last  # every armed cycle was judged

    run, got = eq17_analysis(root, bag)
    # The scenario's seconds, to a period: the reference's end instant is published, and the fit of t0 is to the ms.
    assert SCENARIO_S - 0.1 <= got.window_s <= SCENARIO_S + 0.05, got.summary()
    judged = (run.t >= got.reference_t0_s - 1e-9) & (run.t <= got.reference_t0_s + JUDGED_S)
    window = float(run.t[judged][-1] - got.reference_t0_s)
    rmse = np.sqrt(np.mean((run.qd[judged] - run.q[judged]) ** 2, axis=0))
    band = band_of(lone_sim_rmse(root, window, timing, model_overrides(overlay)))
    assert np.all(rmse <= band), (rmse.tolist(), band.tolist(), f"{late} of {of} commands after their cycle")
    print(f"\n9600 bps: latency p50 {p50:.1f} ms (wire {answer * 1e3:.1f}, wait {wait * 1e3:.1f}); "
          f"{stale} of {out_n} states stale; {late} of {of} commands after their cycle; "
          f"RMSE {np.round(rmse, 5).tolist()} <= {np.round(band, 5).tolist()} over {window:.2f} s")
