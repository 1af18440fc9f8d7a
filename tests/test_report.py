"""report: metrics, tables, figures and bad input, from synthetic bags (BagWriter + mcap_ros2's CDR
encoder, so no ROS needed)."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap_ros2._dynamic import serialize_dynamic
from support import PYTHON_PACKAGES
from uwarm_tools.bag import BagWriter, cdr, msgdefs
from uwarm_tools.report import compute_report, main, write_report
from uwarm_tools.report.columns import ReportError

ROOT = Path(__file__).resolve().parents[1]
JS = "sensor_msgs/msg/JointState"
REF = "uwarm_msgs/msg/JointReference"
CMD = "uwarm_msgs/msg/JointTorqueCommand"
ADRC = "uwarm_msgs/msg/AdrcState"
GT = "uwarm_msgs/msg/SimGroundTruth"
STR = "std_msgs/msg/String"
ENG = "uwarm_msgs/msg/Engagement"
RST = "uwarm_msgs/msg/ReferenceState"
DIAG = "diagnostic_msgs/msg/DiagnosticArray"
BASE_NS = 10_000_000_000  # stamps start at 10 s
PNG = b"\x89PNG\r\n\x1a\n"


pytestmark = pytest.mark.usefixtures("src_msg_prefix")


def msg_prefix(tmp: Path, total_disturbance: bool) -> list[Path]:
    """An ament prefix with uwarm_msgs from src/, SimGroundTruth with or without total_disturbance
    (so both cases are tested whatever state src/ is in), plus the wheels' share/."""
    share = tmp / ("with_td" if total_disturbance else "without_td") / "share" / "uwarm_msgs" / "msg"
    share.mkdir(parents=True, exist_ok=True)
    for f in (ROOT / "src" / "uwarm_msgs" / "msg").glob("*.msg"):
        shutil.copy(f, share / f.name)
    lines = (share / "SimGroundTruth.msg").read_text().splitlines()
    kept, skipping = [], False
    for line in lines:  # drop the field and its comment-only continuation lines
        if line.split("#")[0].split()[1:2] == ["total_disturbance"]:
            skipping = True
            continue
        if skipping and not line.split("#")[0].strip() and line.strip().startswith("#"):
            continue
        skipping = False
        kept.append(line)
    if total_disturbance:
        kept.insert(3, "float64[] total_disturbance  # true total disturbance f, rad/s^2")
    (share / "SimGroundTruth.msg").write_text("\n".join(kept) + "\n")
    return [share.parents[2], ROOT / ".venv"]


class Bag:
    """Writes the rig's topics by stamp."""

    def __init__(self, path: Path, prefixes: list[Path] | None = None, chunk_size: int = 1 << 20) -> None:
        self.prefixes = prefixes
        self.writer = BagWriter(path, prefixes=prefixes, chunk_size=chunk_size)
        self.encoders = {t: serialize_dynamic(t, msgdefs.full_text(t, prefixes))[t]
                         for t in (JS, REF, CMD, ADRC, GT, STR, ENG, RST, DIAG)}
        self.log_ns = 1

    def _put(self, topic: str, type_name: str, msg: dict[str, Any]) -> None:
        self.writer.add_topic(topic, type_name)
        self.writer.write(topic, self.encoders[type_name](msg), self.log_ns)
        self.log_ns += 1_000

    @staticmethod
    def _header(stamp_ns: int) -> dict[str, Any]:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": ""}

    def state(self, stamp_ns: int, positions: dict[str, float]) -> None:
        self._put("/joint_states", JS, {"header": self._header(stamp_ns), "name": list(positions),
                                        "position": list(positions.values())})

    def reference(self, stamp_ns: int, positions: dict[str, float]) -> None:
        n = len(positions)
        self._put("/reference", REF, {"header": self._header(stamp_ns), "name": list(positions),
                                      "position": list(positions.values()), "velocity": [0.0] * n,
                                      "acceleration": [0.0] * n})

    def command(self, stamp_ns: int, controller: str, effort: list[float] | None = None) -> None:
        self._put("/joint_command", CMD, {"header": self._header(stamp_ns), "name": ["joint1", "joint2"],
                                          "effort": effort or [0.0, 0.0], "controller": controller, "seq": 0})

    def adrc(self, stamp_ns: int, z3: list[float]) -> None:
        self._put("/adrc/state", ADRC, {"header": self._header(stamp_ns), "name": ["joint1", "joint2"],
                                        "eso_z3": z3})

    def truth(self, stamp_ns: int, position: list[float], total: list[float] | None) -> None:
        msg: dict[str, Any] = {"header": self._header(stamp_ns), "name": ["joint1", "joint2"],
                               "position": position}
        if total is not None:
            msg["total_disturbance"] = total
        self._put("/sim/ground_truth", GT, msg)

    def run_config(self, node: str, package: str, parameters: dict[str, Any]) -> None:
        doc = {"node": node, "package": package, "version": "0.1.0", "source": "abc1234-test",
               "parameters": parameters}
        self._put("/uwarm/run_config", STR, {"data": yaml.safe_dump(doc, sort_keys=False)})

    def engagement(self, stamp_ns: int, state: str, epoch: int, reason: str, trips: int = 0,
                   faults: tuple[str, ...] = ()) -> None:
        self._put("/plant/engagement", ENG, {"header": self._header(stamp_ns), "state": state, "reason": reason,
                                             "epoch": epoch, "active_faults": list(faults), "deadline_trips": trips,
                                             "deadline_s": 0.15, "plant": "sim", "clock": "steady"})

    def reference_state(self, stamp_ns: int, phase: str, epoch: int, zero_ns: int | None = None) -> None:
        self._put("/reference/state", RST, {"header": self._header(stamp_ns), "phase": phase, "source": "analytic",
                                            "epoch": epoch, "scenario_started": zero_ns is not None,
                                            "scenario_zero": self._header(zero_ns or 0)["stamp"]})

    def guard(self, stamp_ns: int, detections: int, last: str, last_ns: int) -> None:
        values = {"guard": "hold" if detections else "watching", "guard.detections": str(detections),
                  "guard.last": last, "guard.last_stamp_s": f"{last_ns / 1e9:.3f}" if detections else ""}
        self._put("/diagnostics", DIAG, {"header": self._header(stamp_ns), "status": [
            {"level": 0, "name": "adrc_node", "message": "", "hardware_id": "controller",
             "values": [{"key": k, "value": v} for k, v in values.items()]}]})

    def close(self) -> None:
        self.writer.close()


def paper_like_run(path: Path, controller: str = "adrc", *, scale: float = 1.0, total_disturbance: bool = True,
                   prefixes: list[Path] | None = None, disturbance_at: float | None = 6.0,
                   reference_kind: str = "eq17", seconds: float = 12.0, chunk_size: int = 1 << 20,
                   scenario_s: float | None = None) -> dict[str, np.ndarray]:
    """20 Hz for ``seconds``: e1 = 0.1 exp(-t) (+0.3 after the disturbance), e2 = 0.05 sin(t);
    commands, ADRC state, ground truth and run_config like the graph publishes them. The
    scenario lasts ``scenario_s`` (default ``seconds``: the run is whole)."""
    bag = Bag(path, prefixes, chunk_size)
    sim = {"scenario": "paper_disturbance", "duration_s": seconds if scenario_s is None else scenario_s,
           "clock_mode": "lockstep",
           "disturbance.kind": "eq19" if disturbance_at is not None else "none",
           "disturbance.start_s": disturbance_at if disturbance_at is not None else 10.0,
           "arm.link_length": [0.32, 0.32], "arm.link_mass": [2.38, 1.96]}
    bag.run_config("/sim_node", "uwarm_sim", sim)
    ref_params: dict[str, Any] = {"reference.kind": reference_kind}
    if reference_kind == "planned":
        ref_params |= {"reference.planned.goal": [0.3, 0.4], "reference.planned.obstacles": ["rock", "wall"],
                       "reference.planned.obstacle.rock.circle": [0.4, 0.1, 0.05],
                       "reference.planned.obstacle.wall.polygon": [0.1, 0.5, 0.2, 0.5, 0.2, 0.6]}
    bag.run_config("/reference_node", "uwarm_control", ref_params)
    bag.run_config(f"/{controller}_node", "uwarm_control",
                   {"eso.b1": [2000.0, 2000.0], "nlsef.c": [2.7, 1.3], "arm.torque_limit": [28.0, 11.0],
                    "use_sim_time": True})
    t = np.arange(0, round(seconds * 20) + 1) * 0.05
    e1 = scale * 0.1 * np.exp(-t) + (0.3 * scale * (t >= disturbance_at) if disturbance_at is not None else 0.0)
    e2 = scale * 0.05 * np.sin(t)
    tau1 = np.sin(t) * scale
    tau2 = 0.5 * np.arange(len(t))
    for k, tk in enumerate(t):
        stamp = k * 50_000_000  # sim time from 0, as the simulator stamps: disturbance.start_s is on it
        qd = [0.7 + 0.3 * math.sin(0.5 * tk), 0.4 * math.sin(0.8 * tk)]
        q = [qd[0] - e1[k], qd[1] - e2[k]]
        bag.reference(stamp, {"joint1": qd[0], "joint2": qd[1]})
        bag.state(stamp, {"joint1": q[0], "joint2": q[1]})
        bag.command(stamp, controller, [float(tau1[k]), float(tau2[k])])
        bag.adrc(stamp, [float(np.cos(tk)), 0.5])
        bag.truth(stamp, q, [float(np.cos(tk) + 0.01), 0.5] if total_disturbance else None)
    bag.close()
    return {"t": t, "e1": e1, "e2": e2, "tau1": tau1, "tau2": tau2}


def test_exact_stamps(tmp_path: Path) -> None:
    bag = Bag(tmp_path / "run.mcap")
    e1 = [0.1 if k % 2 == 0 else -0.1 for k in range(21)]
    e2 = [0.01 * k for k in range(21)]
    for k in range(21):
        t = BASE_NS + k * 50_000_000
        q1, q2 = math.sin(0.3 * k), 0.025 * k
        bag.reference(t, {"joint1": q1 + e1[k], "joint2": q2 + e2[k]})
        # joint order may differ per message: matching is by name
        bag.state(t, {"joint2": q2, "joint1": q1} if k == 5 else {"joint1": q1, "joint2": q2})
        if k == 7:
            bag.state(t, {"joint1": q1, "joint2": q2})  # a lockstep resend: same stamp, counted once
        bag.command(t, "adrc")
    bag.close()

    r = compute_report(tmp_path / "run.mcap")
    assert r["joints"] == ["joint1", "joint2"]
    assert r["rmse_rad"]["joint1"] == pytest.approx(0.1, rel=1e-12)
    # by hand: sqrt(sum (0.01 k)^2 / 21), sum_{k=0}^{20} k^2 = 20*21*41/6 = 2870
    assert r["rmse_rad"]["joint2"] == pytest.approx(0.01 * math.sqrt(2870 / 21), rel=1e-12)
    assert r["max_abs_error_rad"] == pytest.approx({"joint1": 0.1, "joint2": 0.2}, rel=1e-12)
    assert r["samples"] == 21
    assert r["duration_s"] == pytest.approx(1.0)
    assert (r["first_stamp_s"], r["last_stamp_s"]) == pytest.approx((10.0, 11.0))
    assert r["matching"] == {"exact": 21, "interpolated": 0, "unmatched": 0, "duplicate_joint_states": 1}
    assert r["controller"] == "adrc"
    assert r["topics"] == {"/reference": 21, "/joint_states": 22, "/joint_command": 21}
    assert r["bag"] == str(tmp_path / "run.mcap")


def test_interpolated_never_extrapolated(tmp_path: Path) -> None:
    bag = Bag(tmp_path / "run.mcap")
    ref = {i: (0.01 * i * i, -0.05 * i) for i in range(1, 11)}  # at 0.1 .. 1.0 s, curved in joint1
    for i, (a, b) in ref.items():
        bag.reference(BASE_NS + i * 100_000_000, {"joint1": a, "joint2": b})
    expected1, expected2 = [], []
    for j in range(11):  # states at 0.05 .. 1.05 s: the first and the last lie outside the reference
        t = BASE_NS + 50_000_000 + j * 100_000_000
        if 1 <= j <= 9:
            mid1 = (ref[j][0] + ref[j + 1][0]) / 2  # midway between two reference samples
            mid2 = (ref[j][1] + ref[j + 1][1]) / 2
            d2 = 0.03 if j % 2 else -0.01
            bag.state(t, {"joint1": mid1 - 0.02, "joint2": mid2 - d2})
            expected1.append(0.02)
            expected2.append(d2)
        else:
            bag.state(t, {"joint1": 5.0, "joint2": 5.0})  # would wreck the RMSE if extrapolated
    bag.close()

    r = compute_report(tmp_path / "run.mcap")
    assert r["samples"] == 9
    assert r["matching"] == {"exact": 0, "interpolated": 9, "unmatched": 2, "duplicate_joint_states": 0}
    assert r["rmse_rad"]["joint1"] == pytest.approx(0.02, rel=1e-9)
    assert r["rmse_rad"]["joint2"] == pytest.approx(math.sqrt(sum(x * x for x in expected2) / 9), rel=1e-9)
    assert r["max_abs_error_rad"]["joint2"] == pytest.approx(0.03, rel=1e-9)
    assert r["first_stamp_s"] == pytest.approx(10.15) and r["last_stamp_s"] == pytest.approx(10.95)
    assert r["duration_s"] == pytest.approx(0.8)
    assert r["controller"] is None  # no /joint_command in this bag


def test_write_report_and_main(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "bags" / "run1"
    bag = Bag(run / "run1.mcap")
    for k in range(3):
        bag.reference(BASE_NS + k, {"joint1": 1.0, "joint2": 2.0})
        bag.state(BASE_NS + k, {"joint1": 0.5, "joint2": 2.0})
        bag.command(BASE_NS + k, "pd_fl")
    bag.close()
    report = write_report(run / "run1.mcap", run)  # what `uwarm demo` calls
    assert json.loads((run / "report.json").read_text()) == report
    assert report["rmse_rad"]["joint1"] == 0.5 and report["duration_s"] == pytest.approx(2e-9)
    assert report["runs"][0]["rmse_rad"] == report["rmse_rad"]
    out = capsys.readouterr().out
    assert "| pd_fl | 0.5000 | 0.0000 |" in out and "controller pd_fl" in out, out
    (run / "report.json").unlink()
    assert main([str(run / "run1.mcap"), "--no-progress", "--no-figures"]) == 0  # --out: the bag's directory
    assert (run / "report.json").is_file()
    assert main([str(run), "--out", str(tmp_path / "elsewhere"), "--no-progress", "--no-figures"]) == 0
    assert json.loads((tmp_path / "elsewhere" / "report.json").read_text())["rmse_rad"]["joint1"] == 0.5
    assert not list(run.glob(".report-tmp-*"))  # the build directory is gone


def test_metrics_tables_and_figures(tmp_path: Path) -> None:
    bag = tmp_path / "run" / "adrc-run.mcap"
    truth = paper_like_run(bag, prefixes=msg_prefix(tmp_path, True))
    out = tmp_path / "out"
    assert main([str(bag), "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "report.json").read_text())
    t, e1, e2 = truth["t"], truth["e1"], truth["e2"]
    assert doc["complete"] is True and doc["controller"] == "adrc" and doc["samples"] == len(t)
    assert doc["rmse_rad"]["joint1"] == pytest.approx(math.sqrt(np.mean(e1 ** 2)), rel=1e-9)
    late = t >= 3.0 - 1e-9
    assert doc["rmse_after_transient_rad"]["joint2"] == pytest.approx(math.sqrt(np.mean(e2[late] ** 2)), rel=1e-9)
    assert doc["max_abs_error_rad"]["joint1"] == pytest.approx(np.max(np.abs(e1)), rel=1e-9)
    # Settling: 0.1 exp(-t) <= 0.02 from t = ln 5 = 1.609 s: the first 20 Hz sample after is 1.65 s;
    # the window ends at the disturbance (6 s), so the jump to 0.3 rad there does not count.
    assert doc["settling_time_s"]["joint1"] == pytest.approx(1.65)
    assert doc["settling_window_end_s"] == pytest.approx(6.0)
    # joint 2: 0.05 sin t last leaves the band before 6 s after its trough at 3 pi / 2
    in_window = t < 6.0
    above = np.flatnonzero(np.abs(e2[in_window]) > 0.02)
    assert doc["settling_time_s"]["joint2"] == pytest.approx(t[above[-1] + 1])
    assert doc["torque_total_variation_nm"]["joint1"] == pytest.approx(np.sum(np.abs(np.diff(truth["tau1"]))))
    assert doc["torque_total_variation_nm"]["joint2"] == pytest.approx(0.5 * (len(t) - 1))
    assert doc["scenario"]["scenario"] == "paper_disturbance" and doc["scenario"]["reference.kind"] == "eq17"
    assert doc["software"]["/adrc_node"]["source"] == "abc1234-test"

    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [(r["controller"], r["joint"]) for r in rows] == [("adrc", "joint1"), ("adrc", "joint2")]
    assert float(rows[0]["rmse_rad"]) == pytest.approx(doc["rmse_rad"]["joint1"])
    table4 = list(csv.reader((out / "table4.csv").open()))
    assert table4[0] == ["controller", "joint1_rmse_rad", "joint2_rmse_rad"] and table4[1][0] == "adrc"
    assert "| adrc | " in (out / "table4.md").read_text()

    figures = {"joint_angle", "tracking_error", "joint_torque", "disturbance"}
    assert set(doc["figures"]) == figures  # Eq. 17 is no planned path: no Fig. 8
    for name in figures:
        assert (out / "figures" / f"{name}.png").read_bytes()[:8] == PNG
    md = (out / "report.md").read_text()
    for name in figures:
        assert f"](figures/{name}.png)" in md
    assert "paper_disturbance" in md and "`eso.b1` | [2000, 2000]" in md and "abc1234-test" in md
    assert "`use_sim_time`" not in md.split("<details>")[0]  # not a gain
    assert "true total disturbance f, rad/s^2" in md  # the field's own doc, from the bag's schema
    assert "End-effector path figure not drawn" in md


def test_disturbance_figure_skipped_without_the_field(tmp_path: Path) -> None:
    bag = tmp_path / "old.mcap"
    paper_like_run(bag, total_disturbance=False, prefixes=msg_prefix(tmp_path, False))
    doc = write_report(bag, tmp_path / "out", quiet=True)
    assert "disturbance" not in doc["figures"] and doc["complete"]
    assert any("no total_disturbance field" in n for n in doc["notes"])
    assert "ESO z3 figure skipped" in (tmp_path / "out" / "report.md").read_text()


def test_planned_path_draws_the_task_plane(tmp_path: Path) -> None:
    bag = tmp_path / "planned.mcap"
    paper_like_run(bag, reference_kind="planned", seconds=4.0, prefixes=msg_prefix(tmp_path, True))
    doc = write_report(bag, tmp_path / "out", quiet=True)
    assert doc["figures"]["ee_path"] == "figures/ee_path.png"
    assert (tmp_path / "out" / "figures" / "ee_path.png").read_bytes()[:8] == PNG
    assert any("arm parameters of sim_node from the bag" in n for n in doc["notes"])
    doc = write_report(bag, tmp_path / "out", quiet=True, ee_path=False)
    assert "ee_path" not in doc["figures"]
    assert not (tmp_path / "out" / "figures" / "ee_path.png").exists()  # the old figure set is replaced


def test_several_bags_compared(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prefixes = msg_prefix(tmp_path, True)
    bags = []
    for controller, scale in (("adrc", 1.0), ("pd_fl", 2.0), ("csmc", 3.0)):
        bags.append(tmp_path / controller / f"{controller}.mcap")
        paper_like_run(bags[-1], controller, scale=scale, prefixes=prefixes, seconds=5.0)
    out = tmp_path / "comparison"
    assert main([*map(str, bags), "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "report.json").read_text())
    assert [r["controller"] for r in doc["runs"]] == ["adrc", "pd_fl", "csmc"]
    assert "rmse_rad" not in doc  # several runs: per run only
    rmse = [r["rmse_rad"]["joint2"] for r in doc["runs"]]
    assert rmse[1] == pytest.approx(2 * rmse[0]) and rmse[2] == pytest.approx(3 * rmse[0])
    table = (out / "table4.md").read_text().splitlines()
    assert [row.split("|")[1].strip() for row in table[2:]] == ["adrc", "pd_fl", "csmc"]
    assert len(list(csv.DictReader((out / "metrics.csv").open()))) == 6
    assert "| pd_fl |" in capsys.readouterr().out
    # The same controller twice: labels tell the runs apart.
    doc = write_report([bags[0], bags[0]], tmp_path / "twice", quiet=True)
    assert [r["label"] for r in doc["runs"]] == ["adrc (adrc)", "adrc (adrc)"]


def test_fast_path_equals_mcap_ros2_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The report's numbers do not depend on which CDR decoder read the bag."""
    bag = tmp_path / "run.mcap"
    paper_like_run(bag, prefixes=msg_prefix(tmp_path, True))
    fast = compute_report(bag)
    monkeypatch.setattr(cdr, "compile_codec", lambda text: None)  # force mcap_ros2 for every topic
    slow = compute_report(bag)
    assert fast == slow


def test_split_bag_directory(tmp_path: Path) -> None:
    run = tmp_path / "split"
    run.mkdir()
    w = BagWriter(run / "split.mcap", split_duration_ns=1_000_000_000, metadata_yaml=True)
    encode = {t: serialize_dynamic(t, msgdefs.full_text(t))[t] for t in (JS, REF)}
    w.add_topic("/joint_states", JS)
    w.add_topic("/reference", REF)
    for k in range(60):
        header = {"stamp": {"sec": k, "nanosec": 0}, "frame_id": ""}
        w.write("/reference", encode[REF]({"header": header, "name": ["joint1"], "position": [1.0]}),
                k * 50_000_000)
        w.write("/joint_states", encode[JS]({"header": header, "name": ["joint1"], "position": [0.9]}),
                k * 50_000_000)
    w.close()
    assert len(w.files) == 3
    doc = compute_report(run)
    assert doc["samples"] == 60 and doc["rmse_rad"]["joint1"] == pytest.approx(0.1)


def _assert_fails(bags: list[Path] | Path, out_dir: Path, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    paths = bags if isinstance(bags, list) else [bags]
    assert main([*map(str, paths), "--out", str(out_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert not (out_dir / "report.json").exists()
    assert not list(out_dir.glob(".report-tmp-*")) if out_dir.is_dir() else True


def test_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    _assert_fails(tmp_path / "nope.mcap", out, "no such file", capsys)

    only_ref = Bag(tmp_path / "ref.mcap")
    only_ref.reference(BASE_NS, {"joint1": 0.0})
    only_ref.close()
    _assert_fails(tmp_path / "ref.mcap", out, "no joint states (/joint_states", capsys)
    with pytest.raises(ReportError, match="no joint states"):
        compute_report(tmp_path / "ref.mcap")

    only_js = Bag(tmp_path / "js.mcap")
    only_js.state(BASE_NS, {"joint1": 0.0})
    only_js.close()
    _assert_fails(tmp_path / "js.mcap", out, "no reference (/reference", capsys)

    apart = Bag(tmp_path / "apart.mcap")  # the states all lie before the reference
    apart.state(BASE_NS, {"joint1": 0.0})
    apart.reference(BASE_NS + 10**9, {"joint1": 0.0})
    apart.reference(BASE_NS + 2 * 10**9, {"joint1": 0.0})
    apart.close()
    _assert_fails(tmp_path / "apart.mcap", out, "no joint state lies within the reference", capsys)

    good = tmp_path / "good.mcap"
    paper_like_run(good, seconds=2.0, prefixes=msg_prefix(tmp_path, True))
    # One bad bag among several: nothing is written for any of them.
    _assert_fails([good, tmp_path / "js.mcap"], out, "js.mcap: no reference", capsys)
    (tmp_path / "text.mcap").write_text("not a bag\n")
    _assert_fails(tmp_path / "text.mcap", out, "not an MCAP file", capsys)

    # An output directory that cannot exist (its parent is a file): clear error, nothing written.
    (tmp_path / "a_file").write_text("x")
    _assert_fails(good, tmp_path / "a_file" / "out", "cannot write the report to", capsys)


def test_truncated_bag_reports_up_to_the_damage(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.mcap"
    paper_like_run(good, seconds=30.0, prefixes=msg_prefix(tmp_path, True), chunk_size=16 * 1024)
    full = compute_report(good)
    blob = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: len(blob) * 2 // 3])
    out = tmp_path / "out"
    assert main([str(cut), "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "incomplete bag" in err and "truncated" in err and "byte offset" in err, err
    doc = json.loads((out / "report.json").read_text())
    assert doc["complete"] is False and doc["damage"][0]["kind"] == "truncated"
    assert 0 < doc["samples"] < full["samples"]
    assert f"byte offset {doc['damage'][0]['byte_offset']}" in doc["warnings"][0]
    md = (out / "report.md").read_text()
    assert md.splitlines()[2].startswith("> **Warning: incomplete bag.**")
    # Nothing of it readable: an error, not an empty report.
    cut.write_bytes(blob[:200])
    _assert_fails(cut, tmp_path / "out2", "no joint states", capsys)


def test_failure_while_writing_leaves_no_report(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = tmp_path / "run.mcap"
    paper_like_run(bag, seconds=2.0, prefixes=msg_prefix(tmp_path, True))
    out = tmp_path / "out"
    write_report(bag, out, quiet=True)
    old = (out / "report.json").read_text()
    from uwarm_tools.report import figures

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(figures, "draw_all", broken)
    with pytest.raises(OSError, match="No space"):
        write_report(bag, out, quiet=True)
    assert (out / "report.json").read_text() == old  # the earlier, complete report is untouched
    assert not list(out.glob(".report-tmp-*"))


def test_end_effector_path_error_of_a_planned_run(tmp_path: Path) -> None:
    """Planned reference: the tip error |FK(q_ref) - FK(q)| with the bag's own arm, in report.json,
    metrics.md and report.md. An elbow error d moves the tip by exactly 2 l2 sin(d / 2)."""
    bag = Bag(tmp_path / "rrt.mcap", msg_prefix(tmp_path, True))
    l1, l2 = 0.5, 0.25  # not the paper's arm: the metric must take the bag's
    bag.run_config("/sim_node", "uwarm_sim", {"scenario": "paper_rrt", "arm.link_length": [l1, l2]})
    bag.run_config("/reference_node", "uwarm_control", {"reference.kind": "planned"})
    n, spike = 81, 40
    elbow_error = np.full(n, 0.1)
    elbow_error[spike] = 0.3
    for k in range(n):
        stamp = k * 50_000_000
        qd = [0.2 + 0.01 * k, 0.5 - 0.005 * k]
        bag.reference(stamp, {"joint1": qd[0], "joint2": qd[1]})
        bag.state(stamp, {"joint1": qd[0], "joint2": qd[1] - elbow_error[k]})
    bag.close()
    tip = 2 * l2 * np.sin(elbow_error / 2)
    doc = write_report(tmp_path / "rrt.mcap", tmp_path / "out", quiet=True, figures=False)
    ee = doc["ee_path_error"]
    assert ee["rmse_m"] == pytest.approx(math.sqrt(np.mean(tip ** 2)), rel=1e-12)
    assert ee["max_m"] == pytest.approx(2 * l2 * math.sin(0.15), rel=1e-12)
    assert ee["samples"] == n and "sim_node" in ee["arm"]
    assert json.loads((tmp_path / "out" / "report.json").read_text())["runs"][0]["ee_path_error"] == ee
    metrics = (tmp_path / "out" / "metrics.md").read_text()
    assert "end-effector path error RMSE [m]" in metrics and f"{ee['rmse_m']:.4f}" in metrics
    assert f"{ee['max_m']:.4f}" in metrics
    report_md = (tmp_path / "out" / "report.md").read_text()
    assert f"{ee['max_m']:.4f}" in report_md and "FK(q_ref) - FK(q)" in report_md

    # A joint-space reference (Eq. 17) has no task-space path to judge.
    paper_like_run(tmp_path / "eq17.mcap", seconds=2.0, prefixes=msg_prefix(tmp_path, True))
    assert compute_report(tmp_path / "eq17.mcap")["ee_path_error"] is None


def test_run_cut_short_is_marked_incomplete(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A run stopped (--duration) before its scenario's duration_s says so: run_complete false,
    the seconds recorded against the scenario's, a warning, exit 1; a whole run does not."""
    prefixes = msg_prefix(tmp_path, True)
    whole, cut = tmp_path / "whole" / "whole.mcap", tmp_path / "cut" / "cut.mcap"
    paper_like_run(whole, seconds=4.0, prefixes=prefixes)
    paper_like_run(cut, seconds=4.0, prefixes=prefixes, scenario_s=20.0)
    r = compute_report(whole)
    assert r["run_complete"] is True and r["scenario_duration_s"] == 4.0 and r["duration_s"] == pytest.approx(4.0)
    r = compute_report(cut)
    assert r["run_complete"] is False and r["complete"] is True  # the bag is whole, the run is not
    assert r["scenario_duration_s"] == 20.0 and r["duration_s"] == pytest.approx(4.0)
    assert main([str(whole), "--no-progress", "--no-figures"]) == 0
    assert "cut short" not in capsys.readouterr().err
    assert main([str(cut), "--no-progress", "--no-figures"]) == 1
    err = capsys.readouterr().err
    assert "run cut short" in err and "4.00 s of the scenario's 20 s recorded" in err, err
    doc = json.loads((cut.parent / "report.json").read_text())
    assert doc["run_complete"] is False and doc["runs"][0]["run_complete"] is False and doc["complete"] is True
    assert "> **Warning: run cut short.**" in (cut.parent / "report.md").read_text()
    # No sim in the bag (hil, rig): no scenario to compare with, nothing to flag.
    bag = Bag(tmp_path / "nosim.mcap")
    for k in range(3):
        bag.reference(BASE_NS + k, {"joint1": 1.0})
        bag.state(BASE_NS + k, {"joint1": 0.5})
    bag.close()
    r = compute_report(tmp_path / "nosim.mcap")
    assert r["run_complete"] is True and r["scenario_duration_s"] is None


def test_demo_refuses_a_run_cut_short_by_the_reports_flag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    from uwarm_tools import cli, launcher

    prefixes = msg_prefix(tmp_path, True)
    recorded = {"seconds": 2.0}

    class FakeLauncher:  # "runs" the graph: writes the bag the recorder would, for recorded seconds
        def __init__(self, prof: Any, log_dir: Path | None = None) -> None:
            self.run_dir = Path(prof.variables["run_dir"])
            self.run_name = prof.variables["run"]

        def run(self, duration_s: float | None = None) -> int:
            paper_like_run(self.run_dir / f"{self.run_name}.mcap", seconds=recorded["seconds"], prefixes=prefixes,
                           scenario_s=4.0)
            return 0

    monkeypatch.setattr(launcher, "Launcher", FakeLauncher)
    bag = cli._demo_run("paper_disturbance", "adrc", tmp_path / "bags", "t1", 600.0)
    assert bag is None
    assert "run incomplete" in capsys.readouterr().err
    recorded["seconds"] = 4.0
    bag = cli._demo_run("paper_disturbance", "adrc", tmp_path / "bags", "t2", 600.0)
    assert bag is not None and bag.is_file()


def test_report_into_a_closed_pipe_exits_quietly(tmp_path: Path) -> None:
    """`uwarm report BAG | head`: a reader that closes early gets no BrokenPipe traceback. The
    read end is closed before the report prints anything, so the write fails every time."""
    bag = tmp_path / "run" / "run.mcap"
    paper_like_run(bag, seconds=2.0, prefixes=msg_prefix(tmp_path, True))
    src = os.pathsep.join(str(ROOT / "src" / p) for p in PYTHON_PACKAGES)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")]))}
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "report", str(bag), "--no-progress",
                               "--no-figures"], stdout=write_end, stderr=subprocess.PIPE, text=True, env=env,
                              timeout=120)
    finally:
        os.close(write_end)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 141, (proc.returncode, proc.stderr)
    assert json.loads((bag.parent / "report.json").read_text())["complete"] is True  # written before printing


S = 1_000_000_000


def wall_clock_run(path: Path, *, armed: bool = True, seconds: float = 10.0, planned_s: float = 5.0,
                   recovered: bool = False) -> None:
    """A HIL-like bag at 20 Hz on wall-clock stamps from BASE_NS: armed at +1 s, started at +2 s with the
    scenario's t = 0 at +3 s; the deadline disarms the plant at +6 s, the reference follows at +6.2 s;
    the error is 0.1 / 0.05 rad while armed, 1 rad while not (what a report must not average in)."""
    bag = Bag(path)
    bag.run_config("/reference_node", "uwarm_control", {"reference.kind": "eq17", "end_after_s": planned_s})
    bag.engagement(BASE_NS, "DISARMED", 0, "start-up: disarmed until armed")
    bag.reference_state(BASE_NS, "disengaged", 0)
    if armed:
        bag.engagement(BASE_NS + 1 * S, "ARMED", 1, "armed (epoch 1)")
        bag.engagement(BASE_NS + 2 * S, "ARMED", 1, "armed (epoch 1)")  # the heartbeat
        bag.reference_state(BASE_NS + 1 * S, "holding", 1)
        bag.reference_state(BASE_NS + 2 * S, "approach", 1, BASE_NS + 3 * S)
        bag.reference_state(BASE_NS + 3 * S, "running", 1, BASE_NS + 3 * S)
        bag.guard(BASE_NS + 5 * S, 1, "joint2 limit-cycles: hold", BASE_NS + 4_500_000_000)
        bag.engagement(BASE_NS + 6 * S, "DISARMED", 1, "disarmed: command deadline: no fresh command", trips=1)
        bag.reference_state(BASE_NS + 6_200_000_000, "disengaged", 1)
    for k in range(round(seconds * 20) + 1):
        stamp = BASE_NS + k * 50_000_000
        on = armed and BASE_NS + 1 * S <= stamp < BASE_NS + 6 * S
        bag.reference(stamp, {"joint1": 1.0, "joint2": 0.5})
        bag.state(stamp, {"joint1": 0.9 if on else 0.0, "joint2": 0.45 if on else -0.5})
        if on:
            bag.command(stamp + 1_000_000, "adrc", [0.1 * (stamp >= BASE_NS + 1_100_000_000), 0.0])
    if recovered:
        bag.writer.set_custom_data("recovered_by", "uwarm bag recover")
        bag.writer.set_custom_data("recovered_damage", "truncated at byte 1234")
    bag.close()


def test_wall_clock_run_is_judged_from_its_t0_while_armed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A wall-clock bag: metrics over [t = 0, the disarm) only, t from t = 0; the events at their stamps;
    complete when that part reached the planned end_after_s, else cut short (exit 1)."""
    bag = tmp_path / "whole" / "run.mcap"
    wall_clock_run(bag, planned_s=2.5)
    r = compute_report(bag)
    assert r["wall_clock"] is True and r["run_complete"] is True and r["scenario_duration_s"] == 2.5, r
    # [t = 0, t = 2.5 s]: 51 samples, all armed, error 0.1 / 0.05 rad exactly; t counts from t = 0.
    assert r["samples"] == 51 and r["duration_s"] == pytest.approx(2.5)
    assert r["rmse_rad"]["joint1"] == pytest.approx(0.1) and r["rmse_rad"]["joint2"] == pytest.approx(0.05)
    assert r["first_stamp_s"] == pytest.approx((BASE_NS + 3 * S) / 1e9)
    ev = [(e["event"], e["t_s"]) for e in r["events"]]
    assert ev == [("arm", -2.0), ("start", -1.0), ("t = 0", 0.0), ("guard", 1.5), ("deadline trip", 3.0)], ev
    assert "limit-cycles" in r["events"][3]["detail"]
    assert main([str(bag), "--no-progress", "--no-figures"]) == 0
    md = (bag.parent / "report.md").read_text()
    assert "## Events" in md and "| -2.000 |" in md and "| deadline trip |" in md

    # Planned 5 s, but the deadline disarmed it at 3 s: cut short; the disarmed 1 rad never averaged in.
    cut = tmp_path / "cut" / "run.mcap"
    wall_clock_run(cut, planned_s=5.0)
    r = compute_report(cut)
    assert r["run_complete"] is False and r["incomplete"] == "cut short", r
    assert r["duration_s"] == pytest.approx(2.95) and r["rmse_rad"]["joint1"] == pytest.approx(0.1)
    capsys.readouterr()
    assert main([str(cut), "--no-progress", "--no-figures"]) == 1
    assert "run cut short" in capsys.readouterr().err

    # Recovered after a crash: not complete, whatever it covers.
    rec = tmp_path / "rec" / "run.mcap"
    wall_clock_run(rec, planned_s=2.5, recovered=True)
    r = compute_report(rec)
    assert r["run_complete"] is False and r["incomplete"] == "recovered" and "truncated" in r["incomplete_reason"]


def test_a_restarted_driver_s_adopted_hold_is_an_event_and_its_end_torque_off():
    """The plant's engagement across a driver restart: armed, the driver gone, a new one that starts up,
    adopts the drives' hold, and (here) is armed from it; then, another time, the adopted hold times out."""
    from uwarm_tools.report.timeline import PlantState, build

    def st(t: float, state: str, epoch: int, reason: str) -> PlantState:
        return PlantState(int(t * S), state, reason, epoch, (), 0, "steady")

    adopted = "holding: adopted from the drives at start-up (...): the drives hold the arm where it is"
    tl = build([st(1, "ARMED", 1, "armed (epoch 1)"), st(5, "DISARMED", 0, "start-up: disarmed until armed"),
                st(6, "HOLDING", 0, adopted), st(8, "ARMED", 1, "armed (epoch 1): taking over from the hold"),
                st(20, "DISARMED", 0, "start-up: disarmed until armed"), st(21, "HOLDING", 0, adopted),
                st(24, "DISARMED", 0, "disarmed: hold timeout: nobody armed within 3 s of the stop: torque off")],
               [], [])
    assert [(e.kind, e.stamp_ns // S) for e in tl.events] == [
        ("arm", 1), ("disarm", 5), ("hold adopted", 6), ("arm", 8), ("disarm", 20), ("hold adopted", 21),
        ("torque off", 24)]
    assert tl.armed == [(1 * S, 5 * S), (8 * S, 20 * S)]


def test_a_second_plant_on_the_domain_is_an_event_and_leaves_the_judged_plant_s_arming_alone():
    """Two plants' /plant/engagement in one bag (a second sim_node on the rig's domain): the events are
    the armed plant's; the other, never armed, flips nothing; the run is not complete (its states are mixed in)."""
    from uwarm_tools.report.timeline import PlantState, build, verdict

    def st(t: float, state: str, epoch: int, instance: str) -> PlantState:
        return PlantState(int(t * S), state, state.lower(), epoch, (), 0, "steady", instance=instance, plant="sim")

    rig, rogue = "rig:1:aa", "laptop:2:bb"
    tl = build([st(0.5, "DISARMED", 0, rogue), st(1, "DISARMED", 0, rig), st(2, "ARMED", 1, rig),
                st(3, "DISARMED", 0, rogue), st(4, "ARMED", 1, rig), st(9, "DISARMED", 1, rig)], [], [])
    assert [(e.kind, e.stamp_ns // S) for e in tl.events] == [("other plant", 0), ("arm", 2), ("disarm", 9)]
    assert rogue in tl.events[0].detail and rig in tl.events[0].detail
    assert tl.armed == [(2 * S, 9 * S)] and tl.other_plants == [f"sim plant {rogue}"]
    tl.zero_ns = 2 * S
    why = verdict(tl, 5.0, 5.0, 0.05, None)
    assert why is not None and why[0] == "two plants" and rogue in why[1]
    alone = build([st(1, "DISARMED", 0, rig), st(2, "ARMED", 1, rig)], [], [])
    assert alone.other_plants == [] and [e.kind for e in alone.events] == ["arm"]


def test_a_bag_never_armed_says_so_with_no_tracking_metrics(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "never" / "run.mcap"
    wall_clock_run(bag, armed=False)
    assert main([str(bag), "--no-progress", "--no-figures"]) == 1
    assert "never armed" in capsys.readouterr().err
    doc = json.loads((bag.parent / "report.json").read_text())
    assert doc["run_complete"] is False and doc["incomplete"] == "never armed"
    assert doc["rmse_rad"] == {} and doc["samples"] == 0 and doc["events"] == []
    assert "never armed" in (bag.parent / "report.md").read_text()


def test_runs_of_one_controller_are_labelled_by_what_their_names_add() -> None:
    from types import SimpleNamespace

    from uwarm_tools.report.tables import label_runs

    runs = [SimpleNamespace(controller=c, name=n, label="") for c, n in (
        ("adrc", "paper_disturbance-adrc-20261224T1"), ("adrc", "paper_disturbance-adrc-commissioned-20261224T1"),
        ("pid", "paper_disturbance-pid-20261224T1"))]
    label_runs(runs)
    assert [r.label for r in runs] == ["adrc", "adrc (commissioned)", "pid"]
    twins = [SimpleNamespace(controller="adrc", name=n, label="") for n in ("a-run", "b-run")]
    label_runs(twins)
    assert [r.label for r in twins] == ["adrc (a)", "adrc (b)"]
    same = [SimpleNamespace(controller="adrc", name="x", label=""), SimpleNamespace(controller="adrc", name="x",
                                                                                   label="")]
    label_runs(same)
    assert [r.label for r in same] == ["adrc (x)", "adrc (x)"]


def test_demo_runs_the_commissioned_adrc_beside_the_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """`make demo` runs ADRC twice: the default gains (a delay nobody knows) and, with the committed
    overlay for the simulated arm's own delay (config/commissioned/), as commissioning leaves it; the
    comparison labels them apart."""
    from uwarm_tools import cli, launcher

    prefixes = msg_prefix(tmp_path, True)
    started: list[dict[str, Any]] = []

    class FakeLauncher:
        def __init__(self, prof: Any, log_dir: Path | None = None) -> None:
            self.variables = dict(prof.variables)
            started.append(self.variables)

        def run(self, duration_s: float | None = None) -> int:
            v = self.variables
            paper_like_run(Path(v["run_dir"]) / f"{v['run']}.mcap", v["controller"], seconds=4.0, prefixes=prefixes)
            return 0

    monkeypatch.setattr(launcher, "Launcher", FakeLauncher)
    overlay = cli._commissioned_overlay("paper_disturbance")
    assert overlay == ROOT / "config" / "commissioned" / "adrc_5ms.yaml"  # the sim's 5 ms (config/arm.yaml)
    assert cli.main(["demo", "--controllers", "adrc,pid", "--bags", str(tmp_path / "bags")]) == 0
    assert [(v["controller"], v.get("model", "config/arm.yaml")) for v in started] == [
        ("adrc", "config/arm.yaml"), ("adrc", str(overlay)), ("pid", "config/arm.yaml")]
    report = next((tmp_path / "bags").glob("paper_disturbance-compare-*")) / "report.md"
    table = report.read_text()
    assert "| adrc |" in table and "| adrc (commissioned) |" in table and "| pid |" in table
