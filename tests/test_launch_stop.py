"""Issue 22, items 7 and 9, on one RS232 HIL graph run by the launcher (engaged, as a test run is):

- the recorder killed with SIGKILL mid-run: the loop goes on (the plant stays armed in the same
  arming, with no deadline trip), the launcher starts the recorder again into the same run, which
  then holds two files, the second's metadata stating the gap, and ``uwarm report`` states it;
- the launcher stopped with SIGINT while armed: it disarms the plant through /plant/disarm first and
  says so, then stops the nodes, the plant after its commanders and the recorder last, so the bag
  holds the disarm and the plant's states after it; the disarm is a stop that holds (docs/pool.md,
  "Stops"): the virtual box's drives hold the arm, and the box never holds a commanded torque until
  its watchdog (a watchdog trip after the driver has gone takes no torque away: it was holding).
"""

from __future__ import annotations

import io
import json
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from support import RT_ENV, LaunchOutput
from test_hil import SCENARIO, _launch_cmd, _stamp, _workspace

PART_COMMANDS = 20  # /joint_command messages the restarted recorder's file must hold before the stop (1 s)


def _part_count(part: Path, topic: str) -> int:
    """Messages of ``topic`` flushed to ``part`` so far."""
    from uwarm_tools.bag import BagError, iter_raw

    if not part.is_file():
        return 0
    try:
        return sum(1 for _ in iter_raw(part, topics=[topic], recover=True, damage=[]))
    except BagError:  # not even the magic flushed yet
        return 0


def _part_ready(part: Path) -> bool:
    """The restarted recorder's file holds commands, and the plant's engagement (latched, or its once-a-second
    state when the recorder matched the publisher late) from before the stop."""
    return _part_count(part, "/joint_command") >= PART_COMMANDS and _part_count(part, "/plant/engagement") >= 1


@pytest.mark.timeout(150)
def test_a_killed_recorder_restarts_into_the_run_and_a_stop_disarms_first(ros_workspace, domain, tmp_path):
    root, env = _workspace(tmp_path)
    scen = root / "config" / "scenarios" / f"{SCENARIO}.yaml"
    doc = yaml.safe_load(scen.read_text())
    doc["sim_node"]["ros__parameters"]["duration_s"] = 120.0  # the test's SIGINT ends the run, not the scenario
    scen.write_text(yaml.safe_dump(doc))
    run_dir = tmp_path / "hil"
    cmd = [*_launch_cmd("rs232", run_dir, duration=None), "--arg", "live=false"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**env, **RT_ENV})
    out = LaunchOutput(proc)
    try:
        first = out.wait(r"started recorder_node \(pid (\d+)\)", 30)
        assert first, "".join(out.lines)
        assert out.wait(r"engaged: plant armed, reference started", 60), "".join(out.lines)
        assert out.wait(r"\[recorder_node\].*recording /joint_command", 30), "".join(out.lines)
        proc_pid = int(first.group(1))
        subprocess.run(["kill", "-9", str(proc_pid)], check=True)
        assert out.wait(r"recorder_node died \(killed by SIGKILL\): restarting it in 1 s \(restart 1 of 3\); "
                        r"the loop goes on", 30), "".join(out.lines)
        assert out.wait(r"started recorder_node \(pid \d+\): .* \(restart 1 of 3\)", 30), "".join(out.lines)
        part = run_dir / "hil_1.mcap"
        t_end = time.monotonic() + 40
        while not _part_ready(part) and time.monotonic() < t_end and proc.poll() is None:
            time.sleep(0.1)
        assert _part_ready(part), "".join(out.lines)
        assert proc.poll() is None, "".join(out.lines)  # the graph went on
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    log = out.text()
    assert proc.returncode == 0, log[-4000:]

    # The stop: the disarm first, then the nodes, the plant after its commanders, the recorder last.
    disarmed = re.search(r"stopping: disarmed the plant \((\w+)\) in ([0-9.]+) s, then the nodes", log)
    assert disarmed and disarmed.group(1) == "holding", log[-4000:]
    order = re.findall(r"\[uwarm launch\] stopping (\w+)$", log, re.MULTILINE)
    assert order == ["adrc_node", "reference_node", "driver_node", "virtual_hw_node", "recorder_node"], order
    assert log.index(disarmed.group(0)) < log.index("[uwarm launch] stopping adrc_node")
    vhw = (run_dir / "logs" / "virtual_hw_node.log").read_text()
    assert "drives holding: the arm held at q" in vhw, vhw[-3000:]
    trips = [ln for ln in vhw.splitlines() if "watchdog tripped" in ln]
    assert all("torque [0.00, 0.00] N m -> its drives hold" in ln for ln in trips), trips

    # Two files in the run; the second's gap record: the first's end, its own start, why.
    assert sorted(p.name for p in run_dir.glob("*.mcap")) == ["hil.mcap", "hil_1.mcap"]
    assert yaml.safe_load((run_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
        "relative_file_paths"] == ["hil.mcap", "hil_1.mcap"]
    from mcap.reader import make_reader
    from uwarm_tools.bag.parts import GAP_RECORD

    with open(part, "rb") as fh:
        gap = next(m.metadata for m in make_reader(fh).iter_metadata() if m.name == GAP_RECORD)
    first_end = max(m.log_time_ns for m in _raw(run_dir / "hil.mcap"))
    assert gap["previous_files"] == "hil.mcap" and int(gap["previous_end_ns"]) == first_end
    assert int(gap["resumed_ns"]) == min(m.log_time_ns for m in _raw(part))
    assert "recorder_node died (killed by SIGKILL)" in gap["reason"], gap
    assert 0.0 < float(gap["gap_s"]) < 30.0, gap

    # The loop went on through the gap: the second part has the same arming, no deadline trip, commands.
    engagement = _messages(run_dir, "/plant/engagement")
    armed = [e for e in engagement if e.state == "ARMED"]
    assert len({e.epoch for e in armed}) == 1 and all(e.deadline_trips == 0 for e in engagement), \
        [(e.state, e.epoch, e.reason) for e in engagement]
    in_part = _messages(part, "/plant/engagement")
    assert in_part[0].state == "ARMED" and in_part[0].epoch == armed[0].epoch
    # The stop's disarm is in the bag, and the plant's states go on after it: the plant stopped later.
    disarm = next(e for e in in_part if e.state != "ARMED")
    assert disarm.state == "HOLDING" and disarm.reason.startswith("holding: requested") \
        and disarm.epoch == armed[0].epoch, disarm.reason
    states = _messages(part, "/joint_states")
    assert _stamp(states[-1]) > _stamp(disarm), (_stamp(states[-1]), _stamp(disarm))

    # uwarm report on the run's directory: every part in order, the gap stated; the metrics over the recorded parts.
    code, report, err = _report(run_dir)
    assert code == 1, err
    assert report["complete"] is True and report["recorded_whole"] is False, report["warnings"]
    (g,) = report["recording_gaps"]
    assert g["file"] == "hil_1.mcap" and g["previous_files"] == ["hil.mcap"] and g["gap_s"] == pytest.approx(
        float(gap["gap_s"]), abs=1e-3), g
    assert "recording gap" in err and "killed by SIGKILL" in err, err
    assert any(e["event"] == "recording gap" for e in report["events"]), report["events"]
    assert any(e["event"] == "disarm" for e in report["events"]), report["events"]


def _messages(path: Path, topic: str) -> list:
    """``topic``'s messages in a file or the run's directory, each file read up to a kill's truncation."""
    from uwarm_tools.bag import read_messages

    return [m.message for m in read_messages(path, topics=[topic], recover=True, damage=[])]


def _raw(path: Path) -> list:
    from uwarm_tools.bag import iter_raw

    return list(iter_raw(path, recover=True, damage=[]))


def _report(bag: Path) -> tuple[int, dict, str]:
    """`uwarm report BAG` in this process: exit code, report.json, stderr."""
    import contextlib

    from uwarm_tools.report import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(bag), "--no-figures", "--no-progress"])
    return code, json.loads((bag / "report.json").read_text()), err.getvalue()
