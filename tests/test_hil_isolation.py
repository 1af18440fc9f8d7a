"""Two HIL graphs side by side on one host: two `uwarm launch hil --engage` over RS232 at once, each
on a ROS domain of its own and nothing else set apart (the same config tree, the profile's defaults
for the box's pty link and the CAN bus). Each graph gets a link of its own (derived from its domain),
each tracks Eq. 17 within the band a lone run is judged in (test_hil: 1.2x the pure sim's RMSE at the
same link delay, plus an encoder count), and every torque its plant applied is one its own controller
commanded: neither sees the other's commands."""

from __future__ import annotations

import os
import re
import subprocess

import numpy as np
import pytest
from support import RT_ENV, LaunchOutput, pick_domain, release_domain
from test_hil import (
    JUDGED_MIN_S,
    _launch_cmd,
    _messages,
    _stamp,
    _workspace,
    armed_spans,
    band_of,
    eq17_analysis,
    link_timing_of,
    lone_sim_rmse,
    set_scenario,
)

SCENARIO_S = 10.0  # s of Eq. 17 per graph, from its own t = 0 (>= JUDGED_MIN_S): the run ends with it
RATED = (6.8, 4.2)  # N m, driver.yaml rated_torque: one per-mille of it is the box's torque resolution


def _own_torques(bag) -> tuple[int, list[tuple[float, list[float]]]]:
    """(torques the plant applied while armed and driving, those that are none of this graph's commands of the
    last 0.3 s, to within the box's per-mille resolution)."""
    cmd = [(_stamp(m), np.array(m.effort)) for m in _messages(bag, "/joint_command")]
    ct, cv = np.array([t for t, _ in cmd]), np.array([e for _, e in cmd])
    resolution = np.array(RATED) / 1000.0 + 1e-9
    driven, foreign = 0, []
    armed = armed_spans(bag)
    for m in _messages(bag, "/joint_states"):
        t, e = _stamp(m), np.array(m.effort)
        if not np.any(e) or not any(a <= t < b for a, b in armed):
            continue  # before the first command (zero torque), or the stop's hold: the drives' own torque
        driven += 1
        recent = cv[(ct <= t + 1e-9) & (ct >= t - 0.3)]
        if not np.any(np.all(np.abs(recent - e) <= resolution, axis=1)):
            foreign.append((round(t, 3), e.tolist()))
    return driven, foreign


@pytest.mark.timeout(200)
def test_two_rs232_hil_graphs_on_two_domains_run_side_by_side(ros_workspace, domain, tmp_path):
    root, env = _workspace(tmp_path)
    set_scenario(root, duration_s=SCENARIO_S)
    other = pick_domain()  # held host-wide, as the fixture's: no other test's graph on it
    try:
        _run_side_by_side(root, env, tmp_path, domain, other)
    finally:
        release_domain(other)


def _run_side_by_side(root, env: dict[str, str], tmp_path, domain: int, other: int) -> None:
    graphs = {}
    for name, d in (("a", domain), ("b", other)):
        run_dir = tmp_path / f"hil-{name}"
        cmd = [*_launch_cmd("rs232", run_dir, duration=None), "--arg", "live=false"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**env, **RT_ENV, "ROS_DOMAIN_ID": str(d)})
        graphs[name] = (d, run_dir, proc, LaunchOutput(proc))
    try:
        for _, _, proc, _ in graphs.values():
            proc.wait(timeout=170)
    finally:
        for _, _, proc, _ in graphs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    from uwarm_tools.profile import graph_names

    timing = link_timing_of(root, "rs232")
    links, summary = set(), []
    for name, (d, run_dir, proc, out) in graphs.items():
        log = out.text()
        assert proc.returncode == 0, f"graph {name} (domain {d}):\n" + log[-4000:]
        assert "engaged: plant armed, reference started" in log and "reference_node finished" in log, log[-4000:]
        assert "disarmed: command deadline" not in log, log[-4000:]
        assert "[ERROR]" not in log, [ln for ln in log.splitlines() if "[ERROR]" in ln]
        link = re.search(r"virtual RS232 box on (\S+) ->", log)
        assert link and link.group(1) == os.path.join(graph_names({"ROS_DOMAIN_ID": str(d)})["graph_dir"], "ttyRIG")
        links.add(link.group(1))

        bag = run_dir / f"{run_dir.name}.mcap"
        _, got = eq17_analysis(root, bag)
        assert got.window_s >= JUDGED_MIN_S, f"graph {name}: only {got.window_s:.2f} s of Eq. 17: {got.summary()}"
        band = band_of(lone_sim_rmse(root, got.window_s, timing))
        # < 0.03: tracking (the default gains' joint 2 is ~0.019 from a second in, as lone); the band judges
        assert np.all(got.rmse <= band) and np.all(got.rmse < 0.03), (name, got.rmse.tolist(), band.tolist())
        driven, foreign = _own_torques(bag)
        assert driven > 100 and not foreign, (name, driven, foreign[:5])
        summary.append(f"{name} (domain {d}): RMSE {np.round(got.rmse, 5).tolist()} <= {np.round(band, 5).tolist()}, "
                       f"{driven} torques all its own")
    assert len(links) == 2, links
    print("\n" + "\n".join(summary))
