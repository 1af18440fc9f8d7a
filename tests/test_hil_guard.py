"""Issue 21 item 5 "Tested in HIL": the `hil` graph (and `hil_composed`, the loop in driver_node)
on a plant nobody tuned for (the virtual hardware's command delay 30 ms, 6x config/arm.yaml's 5 ms,
and a controller whose model is 30 % heavy, rho 1.3) limit-cycles; the loop's guard detects it
within 2 s of the cycle's onset and reacts (the default, hold: the fallback gains, the reference
held), and the arm settles: at rest near the held pose. Measured on the bag's stamps (the driver's
clock), not on wall sleeps.

The gains are given to the test (config/adrc.yaml's tuned set of 2026-12-12 and rho 1.3, written
into the copy), so that a retuned ADRC in config/ cannot take the limit cycle away: offline
(``uwarm_lab.offline`` with ``actuators.command_delay_s: 0.03``) this set limit-cycles on
paper_nominal from the first seconds; in HIL the guard held 1.2-1.5 s after the first reversal
(10 of 10 runs, the other core busy), 1.5-1.85 s at rho 1 (a thinner margin, hence 1.3). A
delay-aware ADRC that reads the delay it assumes from its own key must be told less than the
plant's 30 ms for this to hold."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import RT_ENV
from test_hil import _launch_cmd, _messages, _stamp, _workspace
from uwarm_control.limit_cycle import LC_STEP, ReversalCounter, window_samples

DELAY_S = 0.03  # the virtual plant's command delay: the ADRC below limit-cycles on it
GAINS = {"eso": {"omega_o": [171.5, 431.8]}, "law": {"omega_c": [13.66, 15.34]}}  # tuned 2026-12-12
RHO = 1.3  # Eq. 18's model error, the paper's upper case (Sect. 5.1): 30 % more loop gain, a crisper cycle
LIMIT = (28.0, 11.0)  # config/arm.yaml arm.torque_limit
REACT_S = 2.0  # issue 21: the guard reacts within 2 s of the cycle's onset
SETTLED_S = 4.0  # the last seconds judged: no reversal, the arm at rest
# s of graph: the detection comes ~2-4 s after start-up, and the fallback creeps the last centimetres in to the
# held pose for seconds after it (at 20 s: within 0.068 of the 0.08 rad allowed once, against 0.016 at 24 s)
GUARD_LAUNCH_S = 24.0
REST_RAD_S = 0.05  # rad/s: at rest (a cycle of the kind caught swings at rad/s)
NEAR_RAD = 0.08  # rad: near the held pose (measured: within 0.021 / 0.071 of it)
CYCLE_GAP_S = 0.5  # reversals of one limit cycle follow within a few periods (they come every 1-2 at 20 Hz)


def _setup(root: Path) -> None:
    scen = root / "config" / "scenarios" / "hil_test.yaml"
    doc = yaml.safe_load(scen.read_text())
    # The virtual hardware's plant takes the scenario's sim_node section (virtual_plant_files).
    doc["sim_node"]["ros__parameters"].setdefault("actuators", {})["command_delay_s"] = DELAY_S
    scen.write_text(yaml.safe_dump(doc))
    # The plant's own delay, not the link's model (which replaces it: uwarm_virtual.link_timing).
    drv = root / "config" / "driver.yaml"
    doc = yaml.safe_load(drv.read_text())
    sections = [v["ros__parameters"] for v in doc.values() if "virtual_wire_time" in v.get("ros__parameters", {})]
    assert sections, "driver.yaml no longer sets virtual_wire_time"
    for p in sections:
        p["virtual_wire_time"] = False
    drv.write_text(yaml.safe_dump(doc))
    adrc = root / "config" / "adrc.yaml"
    doc = yaml.safe_load(adrc.read_text())
    p = doc["adrc_node"]["ros__parameters"]
    p["rho"] = RHO
    for group, keys in GAINS.items():
        p[group].update(keys)
    adrc.write_text(yaml.safe_dump(doc))


@pytest.mark.timeout(150)
@pytest.mark.parametrize(("profile", "loop_node"), [("hil", "adrc_node"), ("hil_composed", "driver_node")])
def test_hil_guard_catches_a_delay_limit_cycle_and_the_arm_settles(ros_workspace, domain, tmp_path, profile,
                                                                     loop_node):
    root, env = _workspace(tmp_path)
    _setup(root)
    run_dir = tmp_path / "guard"
    out = subprocess.run(_launch_cmd("rs232", run_dir, profile, duration=GUARD_LAUNCH_S), capture_output=True,
                         text=True, timeout=130,
                         env={**env, **RT_ENV})
    assert out.returncode == 0 and "engaged: plant armed, reference started" in out.stdout, out.stdout[-4000:]
    m = re.search(r"guard: torque limit cycle on (joint\d)[^\n]* \(at ([0-9.]+) s\): hold: the fallback gains take "
                  r"over \(bumpless\), the reference held at \[([-0-9.]+), ([-0-9.]+)\] rad", out.stdout)
    assert m, out.stdout[-4000:]
    joint, detected_s = m.group(1), float(m.group(2))
    held = np.array([float(m.group(3)), float(m.group(4))])
    assert "again under" not in out.stdout, "the fallback did not hold: the guard escalated"

    bag = run_dir / f"{run_dir.name}.mcap"
    cmds = _messages(bag, "/joint_command")
    t = np.array([_stamp(c) for c in cmds])
    tau = np.array([list(c.effort) for c in cmds])
    j = int(joint[-1]) - 1
    # The cycle's onset: of the rule's reversals (>= LC_STEP of the limit) on that joint, the first of
    # the unbroken run (each within CYCLE_GAP_S of the next) that leads up to the detection; a stray
    # reversal or two of the start's transient, a second before, is not the cycle.
    d = np.diff(tau[:, j])
    big = np.abs(d) >= LC_STEP * LIMIT[j]
    flips = np.flatnonzero(big[:-1] & big[1:] & (np.sign(d[:-1]) != np.sign(d[1:]))) + 1
    before = t[flips][t[flips] <= detected_s + 1e-6]
    assert before.size, "no reversal in the recorded commands before the detection"
    k = before.size - 1
    while k > 0 and before[k] - before[k - 1] <= CYCLE_GAP_S:
        k -= 1
    onset = before[k]
    assert t[0] <= onset <= detected_s <= onset + REACT_S, (onset, detected_s, t[flips[:12]].round(2).tolist())
    # The guard's state on /diagnostics: hold, one detection, at that stamp.
    diag = [{kv.key: kv.value for kv in st.values} for msg in _messages(bag, "/diagnostics") for st in msg.status
            if st.name == loop_node and "guard" in {kv.key for kv in st.values}]
    assert diag and diag[-1]["guard"] == "hold" and diag[-1]["guard.detections"] == "1", diag[-1:]
    assert float(diag[-1]["guard.last_stamp_s"]) == pytest.approx(detected_s, abs=1e-3)
    # Settled: in the last seconds no reversal on either joint, and the arm at rest at the held pose.
    late = t >= t[-1] - SETTLED_S
    counter = ReversalCounter(LIMIT, LC_STEP, window_samples(SETTLED_S, 0.05))
    for x in tau[late]:
        counter.push(x)
    assert counter.counts.tolist() == [0, 0], counter.counts
    states = _messages(bag, "/joint_states")
    ts = np.array([_stamp(s) for s in states])
    # Up to the loop's last command: the launcher's stop disarms first, and the bag holds the plant after it.
    judged = (ts >= t[-1] - SETTLED_S) & (ts <= t[-1])
    q = np.array([list(s.position) for s in states])[judged]
    dq = np.array([list(s.velocity) for s in states])[judged]
    # At rest: the fallback holds long delays by being slow (docs/pool.md "The guard"), so against the
    # friction it creeps the last centimetres in to the held pose (0.01-0.02 rad/s), it does not swing.
    assert np.abs(dq).max() < REST_RAD_S, np.abs(dq).max(axis=0)
    assert np.all(np.abs(q - held).max(axis=0) < NEAR_RAD), (np.abs(q - held).max(axis=0), held)
    print(f"\n{profile} guard: onset {onset:.2f} s, detected {detected_s:.2f} s ({detected_s - onset:.2f} s later) "
          f"on {joint}; last {SETTLED_S:g} s: max |q - held| {np.abs(q - held).max(axis=0).round(4).tolist()} rad, "
          f"max |dq| {np.abs(dq).max(axis=0).round(4).tolist()} rad/s")
