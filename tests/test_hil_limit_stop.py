"""The driver's predictive stop, through the launcher and DDS: the `hil` graph on both transports
with joint 1's ``limits.position_max`` set (the launcher's ``--set``) below the top of Eq. 17's
trajectory, so the controller tracks the arm towards it. Before the joint can no longer stop inside
the limit, driver_node stops the plant (HOLDING: the drives hold the arm on their own loop), says
why naming the joint and the key, and /diagnostics warns; the arm stays inside the limit, held.
(The rule and a runaway controller on the simulated arm: tests/test_driver_cores.py.)"""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from support import RT_ENV
from test_hil import _launch_cmd, _messages, _stamp, _workspace, armed_spans

LIMIT = 1.4  # rad: joint 1's position_max for the run; Eq. 17 takes q1 to pi/2 from hil_test's 1.19
OVERSHOOT = 0.02  # rad: the held arm's sag past where the drives took it (their loop's stiffness)
LAUNCH_S = 14.0  # s of graph: start-up and engagement (up to ~8 s on a loaded CI machine), the stop ~1.5 s after
# the arming, then more than 2 s held


@pytest.mark.timeout(150)
@pytest.mark.parametrize("transport", ["canopen", "rs232"])
def test_hil_the_driver_stops_the_arm_before_a_position_limit_and_holds_it(ros_workspace, domain, tmp_path,
                                                                           transport):
    _, env = _workspace(tmp_path)
    run_dir = tmp_path / f"limit-stop-{transport}"
    cmd = [*_launch_cmd(transport, run_dir, duration=LAUNCH_S),
           "--set", f"driver_node.limits.position_max=[{LIMIT}, 2.4]"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=130, env={**env, **RT_ENV})
    assert out.returncode == 0 and "engaged: plant armed, reference started" in out.stdout, out.stdout[-4000:]
    said = [ln for ln in out.stdout.splitlines() if "holding: position limit: joint1 at" in ln]
    assert said and f"past limits.position_max {LIMIT:g} rad" in said[0], out.stdout[-4000:]

    bag = run_dir / f"{run_dir.name}.mcap"
    spans = armed_spans(bag)
    assert len(spans) == 1 and np.isfinite(spans[0][1]), spans  # armed once, stopped by the driver
    states = _messages(bag, "/joint_states")
    ts = np.array([_stamp(s) for s in states])
    q1 = np.array([s.position[0] for s in states])
    assert q1[ts < spans[0][0]].max() < LIMIT - 0.1  # it started well inside
    assert q1.max() < LIMIT + OVERSHOOT, q1.max()  # stopped inside, never through it
    held = q1[ts >= spans[0][1] + 1.0]  # from a second after the stop: held where the drives took it
    assert held.size > 20 and np.ptp(held) < 0.01, (held.size, np.ptp(held) if held.size else None)
    warned = [st.message for m in _messages(bag, "/diagnostics") for st in m.status
              if st.name == "driver_node" and "position limit" in st.message]
    assert warned, "no /diagnostics warning of the stop"
    print(f"\n{transport}: stopped at {spans[0][1]:.2f} s, q1 at most {q1.max():.3f} rad (limit {LIMIT:g}); {said[0]}")
