"""End to end: the `sim` profile in lockstep, through DDS, recorded, reported, re-read independently."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DURATION = 6.0  # s: past the initial transient, short enough for every `make test`


def _independent_rmse(bag: Path) -> dict[str, float]:
    """RMSE of reference - position, read with rosbags (not the project's reader)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    states: dict[int, np.ndarray] = {}
    refs: dict[int, np.ndarray] = {}
    with AnyReader([bag], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic in ("/joint_states", "/reference")]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            target = states if conn.topic == "/joint_states" else refs
            target.setdefault(stamp, np.asarray(msg.position, dtype=float))
    common = sorted(set(states) & set(refs))
    err = np.array([refs[s] - states[s] for s in common])
    return {"joint1": float(np.sqrt(np.mean(err[:, 0] ** 2))), "joint2": float(np.sqrt(np.mean(err[:, 1] ** 2))),
            "n": len(common)}


@pytest.mark.timeout(300)
def test_lockstep_run_tracks_and_records(ros_workspace, domain, tmp_path):
    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((ROOT / "config" / "scenarios" / "paper_disturbance.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["duration_s"] = DURATION
    scen["sim_node"]["ros__parameters"]["disturbance"]["start_s"] = 3.0  # the disturbance inside the short run
    (root / "config" / "scenarios" / "e2e.yaml").write_text(yaml.safe_dump(scen))
    run_dir = tmp_path / "bags" / "e2e"
    env = {**os.environ, "UWARM_ROOT": str(root)}
    out = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--engage",
                          "--arg", "scenario=e2e", "--arg", "run=e2e", "--arg", f"run_dir={run_dir}"],
                         capture_output=True, text=True, timeout=280, env=env)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "scenario complete" in out.stdout
    bag = run_dir / "e2e.mcap"
    assert bag.is_file()

    from uwarm_tools.report import write_report

    report = write_report(bag, run_dir)
    saved = json.loads((run_dir / "report.json").read_text())
    assert saved["rmse_rad"] == report["rmse_rad"]
    n_expected = round(DURATION / 0.05) + 1  # t = 0, 0.05, ..., DURATION
    assert report["samples"] == n_expected
    assert report["duration_s"] == pytest.approx(DURATION)

    # The report's numbers are the bag's: an independent reader gets the same RMSE.
    ind = _independent_rmse(bag)
    assert ind["n"] == n_expected
    # The graph runs exactly the offline run's loop (uwarm_control.loop_runner.ControlLoop, fed by
    # messages in adrc_node): same plant, reference and loop from the same files, stepped in the
    # same order, so the RMSE agrees to rounding.
    from uwarm_lab.offline import run_scenario

    offline = run_scenario(root / "config", "e2e")
    for i, j in enumerate(("joint1", "joint2")):
        assert report["rmse_rad"][j] == pytest.approx(ind[j], rel=1e-12)
        assert report["rmse_rad"][j] == pytest.approx(offline.rmse()[i], rel=1e-9, abs=1e-12)
        # Tracking actually happens: starting 0.1 rad off, the error after the transient stays
        # well under that even with Eq. 19 acting from 3 s (measured ~0.07-0.1 rad over the
        # run), where zero torque lets the arm fall by radians.
        assert report["rmse_rad"][j] < 0.15, report
        assert offline.rmse(t_from=1.5)[i] < 0.15
        assert np.max(np.abs(offline.error[offline.t >= 1.5, i])) < 0.3
    # Every commanded step came from the ADRC, one command per state but the last.
    assert report["topics"]["/joint_command"] >= n_expected - 1
    assert report["controller"] == "adrc"


def test_ros2_launch_file_compiles():
    """The launch file for ROS 2 installs (launch/launch_ros are not on PyPI) at least compiles."""
    import py_compile

    py_compile.compile(str(ROOT / "src" / "uwarm_tools" / "launch" / "uwarm.launch.py"), doraise=True)
