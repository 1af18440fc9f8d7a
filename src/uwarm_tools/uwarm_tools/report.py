"""Tracking reports of recorded runs, from the bags alone (no ROS, no re-simulation).

    uwarm report BAG... [--out DIR] [--transient S] [--settle-band RAD] [--ee-path | --no-ee-path]
                        [--no-figures] [--no-progress]
    (also: python -m uwarm_tools.report ...)

BAG is a run's .mcap file or its bag directory (split bags are read in order). One bag or
several (e.g. ADRC, PD-FL and CSMC on one scenario: one table, one figure set comparing them).
DIR defaults to the bag's directory for one bag, ``./report`` for several. It receives:

* ``report.json``: ``{"runs": [run, ...], "complete", "run_complete", "warnings", "figures", "notes"}``; with
  one bag the run's keys (``rmse_rad``, ``max_abs_error_rad``, ``duration_s``...) are also at the
  top level, as ``uwarm demo`` reads them.
* ``table4.md`` / ``table4.csv``: the paper's Table 4 layout, RMSE per controller and joint.
* ``metrics.md`` / ``metrics.csv``: every metric per run and joint (definitions below).
* ``figures/*.png`` and ``report.md``, which links them and shows each run's scenario,
  controller gains and software version as the nodes published them on /uwarm/run_config.

Matching: each ``/joint_states`` sample is matched to the ``/reference`` sample with the same
header stamp (lockstep runs share stamps exactly); otherwise the reference is interpolated
linearly at the joint-state stamp, never extrapolated: joint states outside the reference's
stamp span are left out. Joints are matched by name. Stamps, not log times, decide: log times
carry the recorder's receive jitter. A repeated stamp (the lockstep sim resends a state when a
command is late) counts once, first message wins, on every topic.

Metrics, per joint, with error e = reference position - joint position and t = stamp minus
the first matched stamp:

* ``rmse_rad``: RMSE over all matched samples; ``rmse_after_transient_rad``: over t >= 3 s
  (``--transient``), the paper's "after the first 3 s".
* ``max_abs_error_rad``: max |e|.
* ``settling_time_s``: the first t after which |e| stays within the band (0.02 rad,
  ``--settle-band``) up to the end of the settling window; None if it is outside the band at
  the window's end. The window ends where the scenario's disturbance starts (sim_node's
  ``disturbance.start_s`` from the bag's run_config, when ``disturbance.kind`` is not none), else
  with the run: settling is about the initial transient, and a disturbance is not a transient.
* ``torque_total_variation_nm``: sum |tau[k+1] - tau[k]| of the commanded torque
  (/joint_command, by stamp), the usual measure of control chattering.

Bad input: a truncated or corrupt bag is reported up to the damage, with a warning naming the
file and byte offset in report.md, report.json (``complete: false``) and on stderr, and exit 1.
A run recorded for less than its scenario's ``duration_s`` (sim_node's, from run_config; stopped
by ``--duration`` or Ctrl-C) is cut short: ``run_complete: false`` with ``duration_s`` against
``scenario_duration_s``, a warning in report.md and on stderr, and exit 1 (``uwarm demo`` refuses
it). A reader that closes the output early (``| head``) ends the command quietly, exit 141.
A bag without joint states or reference, an unreadable bag, or an output directory that cannot
be written is an error: exit 2, and nothing is written. Everything is built in a temporary
directory next to the output and moved in at the end, ``report.json`` last (and removed first),
so a report.json always belongs to complete files next to it.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from uwarm_core.config import RATE_KEY

from . import cdr
from .bag import BagDamageError, BagError, MessageDecoder, RawMessage, bag_files, bag_size, iter_raw

JOINT_STATES = "/joint_states"
REFERENCE = "/reference"
COMMAND = "/joint_command"
ADRC_STATE = "/adrc/state"
GROUND_TRUTH = "/sim/ground_truth"
RUN_CONFIG = "/uwarm/run_config"
EXPECTED_TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    REFERENCE: "uwarm_msgs/msg/JointReference",
    COMMAND: "uwarm_msgs/msg/JointTorqueCommand",
    ADRC_STATE: "uwarm_msgs/msg/AdrcState",
    GROUND_TRUTH: "uwarm_msgs/msg/SimGroundTruth",
    RUN_CONFIG: "std_msgs/msg/String",
}
EXIT_OK, EXIT_PARTIAL, EXIT_ERROR = 0, 1, 2
EXIT_BROKEN_PIPE = 128 + 13  # what a shell reports for a tool killed by SIGPIPE
TRANSIENT_S = 3.0  # paper Sect. 5: "the first 3 s" are the initial transient
SETTLE_BAND_RAD = 0.02
RUN_END_TOL_S = 1e-6  # a whole run's samples span the scenario's duration_s to rounding
# References that are joint-space curves; any other reference.kind is a planned path (Fig. 8).
JOINT_SPACE_REFERENCES = frozenset({"eq17"})
# Parameters that are not gains: the nominal arm model, water, and rclpy's own.
NOT_GAINS = ("arm.", "water.", "use_sim_time", "start_type_description_service", "qos_overrides.")


class ReportError(Exception):
    """The bags cannot give a report (missing file, topic or overlap, unwritable output)."""


# --------------------------------------------------------------------------- loading


@dataclass
class Columns:
    """One topic's messages as columns, deduplicated by header stamp (first wins), by stamp."""

    stamp_ns: np.ndarray  # int64
    values: dict[str, Any]  # key -> per-row values (see uwarm_tools.cdr.FlatCodec.decode_many)
    duplicates: int = 0

    def __len__(self) -> int:
        return len(self.stamp_ns)


def _flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """An mcap_ros2 message as the flat dict uwarm_tools.cdr gives (the fallback path)."""
    out: dict[str, Any] = {}
    for name in obj.__slots__:
        value = getattr(obj, name)
        key = prefix + name
        slots = set(getattr(value, "__slots__", ()))
        if slots == {"sec", "nanosec"}:
            out[key] = int(value.sec) * 1_000_000_000 + int(value.nanosec)
        elif slots == {"stamp", "frame_id"}:
            out[key + ".stamp"] = int(value.stamp.sec) * 1_000_000_000 + int(value.stamp.nanosec)
            out[key + ".frame_id"] = value.frame_id
        elif slots:
            out.update(_flatten(value, key + "."))
        elif isinstance(value, str | bytes | int | float | bool):
            out[key] = value
        elif value and isinstance(value[0], str):
            out[key] = list(value)
        else:
            out[key] = tuple(value)
    return out


def _decode_topic(raws: list[RawMessage], bag: Path) -> dict[str, Any]:
    """Columns of one topic's messages: the fast CDR path, else mcap_ros2 message by message."""
    first = raws[0]
    datas = [r.data for r in raws]
    schema = first.schema
    codec = cdr.compile_codec(schema.data) if schema is not None and schema.encoding == "ros2msg" else None
    if codec is not None:
        try:
            return codec.decode_many(datas)
        except ValueError:
            pass  # let mcap_ros2 decide (and name the message it cannot read)
    decode = MessageDecoder()
    try:
        rows = [_flatten(decode(r, bag)) for r in raws]
    except BagError as exc:
        raise ReportError(str(exc)) from exc
    keys = list(rows[0])
    return {k: [row.get(k) for row in rows] for k in keys}


def _columns(raws: list[RawMessage], bag: Path) -> Columns | None:
    if not raws:
        return None
    values = _decode_topic(raws, bag)
    stamps = np.asarray(values.get("header.stamp", [r.log_time_ns for r in raws]), dtype=np.int64)
    unique, first_index = np.unique(stamps, return_index=True)  # sorted; first occurrence of each
    dup = len(stamps) - len(unique)
    if dup == 0 and np.all(np.diff(stamps) > 0):
        return Columns(stamps, values, 0)
    picked = {}
    for key, col in values.items():
        picked[key] = col[first_index] if isinstance(col, np.ndarray) else [col[i] for i in first_index]
    return Columns(unique, picked, dup)


def _joint_matrix(col: Columns, key: str, joints: list[str]) -> np.ndarray:
    """``key`` (a per-joint array) as (rows, joints) floats in ``joints`` order, NaN if absent."""
    n = len(col)
    out = np.full((n, len(joints)), np.nan)
    values = col.values.get(key)
    names = col.values.get("name")
    if values is None or names is None or n == 0:
        return out
    first = names[0]
    if isinstance(values, np.ndarray) and values.ndim == 2 and all(nm == first for nm in names):
        for j, joint in enumerate(joints):
            if joint in first and first.index(joint) < values.shape[1]:
                out[:, j] = values[:, first.index(joint)]
        return out
    index = {joint: j for j, joint in enumerate(joints)}
    for i in range(n):
        row = values[i]
        for k, name in enumerate(names[i]):
            if name in index and k < len(row):  # arrays shorter than name: no value
                out[i, index[name]] = row[k]
    return out


def _joint_names(*cols: Columns | None) -> list[str]:
    joints: list[str] = []
    for col in cols:
        if col is None or "name" not in col.values:
            continue
        seen_first = None
        for names in col.values["name"]:
            if names is seen_first:
                continue  # the fast path repeats one list object
            seen_first = names
            joints.extend(n for n in names if n not in joints)
    return joints


@dataclass
class Run:
    """Everything a report needs from one bag."""

    bag: Path
    name: str
    topics: dict[str, int]
    damage: list[BagDamageError]
    configs: dict[str, dict[str, Any]]  # node name -> its run_config document
    recording: dict[str, Any]  # what the recorder wrote in the rosbag2 metadata (drops)
    joints: list[str] = field(default_factory=list)
    t0_ns: int = 0
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # matched samples, s from t0
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    qd: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    matching: dict[str, int] = field(default_factory=dict)
    controller: str | None = None
    command_t: np.ndarray | None = None
    command: np.ndarray | None = None
    adrc_t: np.ndarray | None = None
    z3: np.ndarray | None = None
    truth_t: np.ndarray | None = None
    total_disturbance: np.ndarray | None = None
    total_disturbance_doc: str | None = None  # the field's comment in the bag's schema
    label: str = ""

    @property
    def error(self) -> np.ndarray:
        return self.qd - self.q

    def node_config(self, node: str) -> dict[str, Any]:
        doc = self.configs.get(node) or self.configs.get(f"/{node}") or {}
        return doc.get("parameters", {}) if isinstance(doc, dict) else {}

    @property
    def scenario(self) -> dict[str, Any]:
        p = self.node_config("sim_node")
        keys = ("scenario", "duration_s", "disturbance.kind", "disturbance.start_s", "initial_position",
                "initial_velocity", "clock_mode", RATE_KEY, "control_rate_hz")
        out = {k: p[k] for k in keys if k in p}
        ref = self.node_config("reference_node")
        if "reference.kind" in ref:
            out["reference.kind"] = ref["reference.kind"]
        return out

    def controller_nodes(self) -> dict[str, dict[str, Any]]:
        """run_config documents of the nodes that are neither the sim, the reference nor the recorder."""
        others = {"/sim_node", "/reference_node", "/recorder_node"}
        return {n: d for n, d in self.configs.items() if n not in others and isinstance(d, dict)}

    def disturbance_start_t(self) -> float | None:
        """When the scenario's disturbance starts, in this run's t (None: no disturbance)."""
        p = self.node_config("sim_node")
        kind = str(p.get("disturbance.kind", "none")).lower()
        if kind in ("none", "") or "disturbance.start_s" not in p:
            return None
        return float(p["disturbance.start_s"]) - self.t0_ns / 1e9

    def scenario_duration_s(self) -> float | None:
        """sim_node's ``duration_s`` (the scenario's length), None without a sim in the bag."""
        value = self.node_config("sim_node").get("duration_s")
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        return float(value) if ok else None


def _schema_comment(raw: RawMessage | None, field_name: str) -> str | None:
    """The comment of a field in the bag's own message definition (continuation lines joined)."""
    if raw is None or raw.schema is None:
        return None
    top = raw.schema.data.decode(errors="replace").split("\n" + "=" * 80 + "\n", 1)[0]
    parts: list[str] | None = None
    for line in top.splitlines():
        code, _, comment = line.partition("#")
        words = code.split()
        if parts is None:
            if len(words) >= 2 and words[1] == field_name:
                parts = [comment.strip()]
        elif not words and comment.strip():
            parts.append(comment.strip())  # a comment-only line continues the field's comment
        else:
            break
    text = " ".join(p for p in parts or [] if p)
    return text or None


def _recording_info(bag: Path) -> dict[str, Any]:
    """The recorder's custom_data (dropped counts) from each file's rosbag2 metadata record."""
    from mcap.reader import make_reader

    info: dict[str, Any] = {}
    for file in bag_files(bag):
        try:
            with open(file, "rb") as fh:
                for meta in make_reader(fh).iter_metadata():
                    if meta.name == "rosbag2":
                        doc = yaml.safe_load(meta.metadata.get("serialized_metadata", "")) or {}
                        info.update(doc.get("custom_data") or {})
        except Exception:  # a damaged file has no index: the damage is reported elsewhere
            continue
    return info


def load_run(bag: str | os.PathLike[str], progress: Callable[[int], None] | None = None) -> Run:
    """Read one bag (up to any damage) into a :class:`Run`; :class:`ReportError` if it cannot report."""
    path = Path(bag)
    if not path.exists():
        raise ReportError(f"no such file or bag directory: {path}")
    damage: list[BagDamageError] = []
    wanted = set(EXPECTED_TYPES)
    raws: dict[str, list[RawMessage]] = {t: [] for t in wanted}
    topics: Counter[str] = Counter()
    try:
        for raw in iter_raw(path, recover=True, damage=damage, progress=progress):
            topics[raw.topic] += 1
            if raw.topic in wanted:
                raws[raw.topic].append(raw)
    except BagError as exc:  # not an MCAP file at all, missing file
        raise ReportError(str(exc)) from exc
    where = f"{path}" + (f" (read up to the damage: {damage[0].detail})" if damage else "")
    for topic, expected in EXPECTED_TYPES.items():
        if raws[topic] and raws[topic][0].type_name != expected:
            raise ReportError(f"{path}: {topic} has type {raws[topic][0].type_name}, expected {expected}")
    if not raws[JOINT_STATES]:
        raise ReportError(f"{where}: no joint states ({JOINT_STATES}, sensor_msgs/msg/JointState) in the bag")
    if not raws[REFERENCE]:
        raise ReportError(f"{where}: no reference ({REFERENCE}, uwarm_msgs/msg/JointReference) in the bag")

    configs: dict[str, dict[str, Any]] = {}
    for raw in raws[RUN_CONFIG]:
        try:
            doc = yaml.safe_load(_decode_topic([raw], path)["data"][0])
        except (yaml.YAMLError, ReportError, KeyError, IndexError):
            continue
        if isinstance(doc, dict):
            configs[str(doc.get("node", f"unknown{len(configs)}"))] = doc

    states = _columns(raws[JOINT_STATES], path)
    reference = _columns(raws[REFERENCE], path)
    assert states is not None and reference is not None
    commands = _columns(raws[COMMAND], path)
    adrc = _columns(raws[ADRC_STATE], path)
    truth = _columns(raws[GROUND_TRUTH], path)
    joints = _joint_names(states)
    ref_joints = set(_joint_names(reference))

    run = Run(path, path.stem if path.is_file() else path.name, dict(topics), damage, configs,
              _recording_info(path))
    q_all = _joint_matrix(states, "position", joints)
    ref_pos = _joint_matrix(reference, "position", joints)
    s_ns, r_ns = states.stamp_ns, reference.stamp_ns
    exact = np.isin(s_ns, r_ns)
    inside = (s_ns >= r_ns[0]) & (s_ns <= r_ns[-1])
    names_col = states.values["name"]
    if all(n is names_col[0] for n in names_col):  # one layout (the fast path shares the list)
        has_common = np.full(len(states), any(n in ref_joints for n in names_col[0]))
    else:
        has_common = np.array([any(n in ref_joints for n in names) for names in names_col])
    keep = inside & has_common
    if not keep.any():
        raise ReportError(
            f"{where}: no joint state lies within the reference's stamps "
            f"[{r_ns[0] / 1e9:.3f}, {r_ns[-1] / 1e9:.3f}] s with a common joint name"
        )
    # Relative times in float: epoch stamps in ns lose precision as float64.
    base = int(r_ns[0])
    rs = (r_ns - base).astype(np.float64)
    ss = (s_ns[keep] - base).astype(np.float64)
    qd = np.column_stack([np.interp(ss, rs, ref_pos[:, j]) for j in range(len(joints))]) \
        if joints else np.zeros((int(keep.sum()), 0))
    # np.interp on a NaN neighbour gives NaN: a joint missing in a reference sample is no value.
    run.joints = joints
    run.t0_ns = int(s_ns[keep][0])
    run.t = (s_ns[keep] - run.t0_ns) / 1e9
    run.q = q_all[keep]
    run.qd = qd
    run.matching = {
        "exact": int((exact & keep).sum()),
        "interpolated": int((~exact & keep).sum()),
        "unmatched": int((~keep).sum()),
        "duplicate_joint_states": states.duplicates,
    }
    if commands is not None:
        controllers = Counter(str(c) for c in commands.values.get("controller", []) if c)
        run.controller = controllers.most_common(1)[0][0] if controllers else None
        run.command_t = (commands.stamp_ns - run.t0_ns) / 1e9
        run.command = _joint_matrix(commands, "effort", joints)
    if adrc is not None:
        run.adrc_t = (adrc.stamp_ns - run.t0_ns) / 1e9
        run.z3 = _joint_matrix(adrc, "eso_z3", joints)
    if truth is not None:
        run.truth_t = (truth.stamp_ns - run.t0_ns) / 1e9
        if "total_disturbance" in truth.values:
            run.total_disturbance = _joint_matrix(truth, "total_disturbance", joints)
            run.total_disturbance_doc = _schema_comment(raws[GROUND_TRUTH][0], "total_disturbance")
    return run


# --------------------------------------------------------------------------- metrics


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def settling_time(t: np.ndarray, e: np.ndarray, band: float, window_end: float | None = None) -> float | None:
    """First t after which |e| stays within ``band`` until ``window_end`` (None: never settles)."""
    ok = np.isfinite(e)
    t, e = t[ok], e[ok]
    if window_end is not None:
        inside = t < window_end
        t, e = t[inside], e[inside]
    if len(t) == 0:
        return None
    outside = np.flatnonzero(np.abs(e) > band)
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    return float(t[last + 1]) if last + 1 < len(t) else None


def arm_model(run: Run) -> tuple[Any, str]:
    """The arm's kinematics from the bag's run_config (the sim's arm, else a controller's), and where from."""
    from uwarm_core.model import ArmModel, ArmParams

    for source, params in (("sim_node", run.node_config("sim_node")),
                           *((n, (d.get("parameters") or {})) for n, d in run.controller_nodes().items()),
                           ("reference_node", run.node_config("reference_node"))):
        arm = {k: v for k, v in params.items() if k.startswith("arm.")}
        if arm:
            return ArmModel(ArmParams.from_params(arm)), f"arm parameters of {source} from the bag"
    return ArmModel(ArmParams.from_params({})), "the paper's arm (no arm parameters in the bag)"


def is_planned(run: Run) -> bool:
    """A task-space plan (Fig. 8) rather than a joint-space curve such as Eq. 17."""
    kind = str(run.scenario.get("reference.kind", ""))
    return bool(kind) and kind not in JOINT_SPACE_REFERENCES


def ee_path_error(run: Run) -> dict[str, Any] | None:
    """Tip position error |FK(q_ref) - FK(q)| over the matched samples [m]: RMSE and max.

    None unless the run has two joints; the error is in the task plane, where a plan is given."""
    if len(run.joints) < 2:
        return None
    cols = [run.joints.index(j) for j in ("joint1", "joint2")] if {"joint1", "joint2"} <= set(run.joints) else [0, 1]
    q, qd = run.q[:, cols], run.qd[:, cols]
    ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1)
    if not ok.any():
        return None
    model, source = arm_model(run)
    d = np.array([model.forward_kinematics(a)[1] - model.forward_kinematics(b)[1] for a, b in zip(qd[ok], q[ok],
                                                                                              strict=True)])
    dist = np.hypot(d[:, 0], d[:, 1])
    return {"rmse_m": float(np.sqrt(np.mean(dist ** 2))), "max_m": float(np.max(dist)), "samples": int(ok.sum()),
            "arm": source}


def run_metrics(run: Run, transient_s: float = TRANSIENT_S, band: float = SETTLE_BAND_RAD) -> dict[str, Any]:
    """The report dict of one run (JSON-ready: NaN/inf become None)."""
    err = run.error
    per: dict[str, dict[str, float | None]] = {k: {} for k in (
        "rmse_rad", "rmse_after_transient_rad", "max_abs_error_rad", "settling_time_s",
        "torque_total_variation_nm")}
    window = run.disturbance_start_t()
    joints = []
    for j, joint in enumerate(run.joints):
        e = err[:, j]
        ok = np.isfinite(e)
        if not ok.any():
            continue
        joints.append(joint)
        per["rmse_rad"][joint] = _finite(math.sqrt(float(np.mean(e[ok] ** 2))))
        late = ok & (run.t >= transient_s)
        per["rmse_after_transient_rad"][joint] = _finite(math.sqrt(float(np.mean(e[late] ** 2)))) \
            if late.any() else None
        per["max_abs_error_rad"][joint] = _finite(float(np.max(np.abs(e[ok]))))
        per["settling_time_s"][joint] = settling_time(run.t, e, band, window)
        if run.command is not None:
            tau = run.command[:, j]
            tau = tau[np.isfinite(tau)]
            per["torque_total_variation_nm"][joint] = float(np.sum(np.abs(np.diff(tau)))) if len(tau) > 1 else None
        else:
            per["torque_total_variation_nm"][joint] = None
    warnings = [f"{d.path}: {d.detail}" for d in run.damage]
    duration = float(run.t[-1] - run.t[0]) if len(run.t) else 0.0
    scenario_s = run.scenario_duration_s()
    return {
        "bag": str(run.bag),
        "run": run.name,
        "label": run.label or run.controller or run.name,
        "controller": run.controller,
        "joints": joints,
        **per,
        "transient_s": transient_s,
        "settling_band_rad": band,
        "settling_window_end_s": window,
        "samples": len(run.t),
        "duration_s": duration,
        # False: the recording covers less than the scenario (stopped early, e.g. by --duration).
        "run_complete": scenario_s is None or duration + RUN_END_TOL_S >= scenario_s,
        "scenario_duration_s": scenario_s,
        "first_stamp_s": run.t0_ns / 1e9,
        "last_stamp_s": run.t0_ns / 1e9 + (float(run.t[-1]) if len(run.t) else 0.0),
        "matching": run.matching,
        "topics": run.topics,
        "complete": not run.damage,
        "damage": [{"file": str(d.path), "byte_offset": d.offset, "kind": d.kind, "detail": d.detail}
                   for d in run.damage],
        "warnings": warnings,
        "scenario": run.scenario,
        # planned references only: a joint-space curve is judged per joint
        "ee_path_error": ee_path_error(run) if is_planned(run) else None,
        "recording": run.recording,
        "software": {n: {k: d.get(k) for k in ("package", "version", "source")} for n, d in run.configs.items()},
    }


def compute_report(bag_path: str | os.PathLike[str], transient_s: float = TRANSIENT_S,
                   band: float = SETTLE_BAND_RAD) -> dict[str, Any]:
    """The report dict of one bag (no files written); :class:`ReportError` if it cannot be made."""
    return run_metrics(load_run(bag_path), transient_s, band)


# --------------------------------------------------------------------------- tables


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _labels(runs: Sequence[Run]) -> None:
    """Legend labels: the controller name, with the run name where two runs share one."""
    base = [r.controller or r.name for r in runs]
    counts = Counter(base)
    for r, b in zip(runs, base, strict=True):
        r.label = b if counts[b] == 1 else f"{b} ({r.name})"


def table4_rows(reports: Sequence[dict[str, Any]], joints: Sequence[str]) -> list[list[str]]:
    return [[r["label"], *(_fmt(r["rmse_rad"].get(j)) for j in joints)] for r in reports]


def table4_markdown(reports: Sequence[dict[str, Any]], joints: Sequence[str]) -> str:
    head = "| controller | " + " | ".join(f"{j} RMSE [rad]" for j in joints) + " |"
    sep = "|---|" + "---:|" * len(joints)
    rows = ["| " + " | ".join(row) + " |" for row in table4_rows(reports, joints)]
    return "\n".join([head, sep, *rows])


METRIC_COLUMNS = (
    ("rmse_rad", "RMSE [rad]"),
    ("rmse_after_transient_rad", "RMSE t ≥ {transient:g} s [rad]"),
    ("max_abs_error_rad", "max abs error [rad]"),
    ("settling_time_s", "settling time [s]"),
    ("torque_total_variation_nm", "torque TV [N m]"),
)


def metrics_markdown(reports: Sequence[dict[str, Any]]) -> str:
    transient = reports[0]["transient_s"] if reports else TRANSIENT_S
    head = "| controller | joint | " + " | ".join(h.format(transient=transient) for _, h in METRIC_COLUMNS) + " |"
    sep = "|---|---|" + "---:|" * len(METRIC_COLUMNS)
    rows = []
    for r in reports:
        for j in r["joints"]:
            digits = {"settling_time_s": 2, "torque_total_variation_nm": 2}
            cells = [_fmt(r[k].get(j), digits.get(k, 4)) for k, _ in METRIC_COLUMNS]
            rows.append(f"| {r['label']} | {j} | " + " | ".join(cells) + " |")
    lines = [head, sep, *rows]
    ee = [(r["label"], r["ee_path_error"]) for r in reports if r.get("ee_path_error")]
    if ee:
        lines += ["", "| controller | end-effector path error RMSE [m] | end-effector path error max [m] |",
                  "|---|---:|---:|"]
        lines += [f"| {label} | {e['rmse_m']:.4f} | {e['max_m']:.4f} |" for label, e in ee]
    return "\n".join(lines)


def _csv(rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for row in rows:
        writer.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def metrics_csv(reports: Sequence[dict[str, Any]]) -> str:
    rows: list[list[Any]] = [["run", "controller", "joint", *(k for k, _ in METRIC_COLUMNS), "samples",
                              "duration_s", "complete", "bag"]]
    for r in reports:
        for j in r["joints"]:
            rows.append([r["run"], r["label"], j, *(r[k].get(j) for k, _ in METRIC_COLUMNS), r["samples"],
                         r["duration_s"], r["complete"], r["bag"]])
    return _csv(rows)


def table4_csv(reports: Sequence[dict[str, Any]], joints: Sequence[str]) -> str:
    rows: list[list[Any]] = [["controller", *(f"{j}_rmse_rad" for j in joints)]]
    rows += [[r["label"], *(r["rmse_rad"].get(j) for j in joints)] for r in reports]
    return _csv(rows)


def markdown_table(report: dict[str, Any]) -> str:
    """The printed summary of one run's report dict (kept for callers of the first version)."""
    return "\n".join([f"Run report: {report['bag']}", "", metrics_markdown([report])])


# --------------------------------------------------------------------------- report.md


def _gains(params: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in params.items() if not k.startswith(NOT_GAINS)}


def _value(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def _config_section(run: Run) -> list[str]:
    lines = [f"### {run.label}", "", f"Bag: `{run.bag}`", ""]
    if not run.configs:
        lines += ["No /uwarm/run_config in this bag (recorded before nodes published it, or by a "
                  "recorder that missed it): scenario, gains and versions are unknown.", ""]
        return lines
    scenario = run.scenario
    if scenario:
        lines += ["Scenario (sim_node, reference_node):", ""]
        lines += [f"- `{k}`: {_value(v)}" for k, v in scenario.items()]
        lines.append("")
    for node, doc in run.controller_nodes().items():
        gains = _gains(doc.get("parameters", {}) or {})
        lines += [f"Controller `{node}` ({doc.get('package', '?')}) parameters:", "",
                  "| parameter | value |", "|---|---|"]
        lines += [f"| `{k}` | {_value(v)} |" for k, v in gains.items()]
        lines.append("")
    lines += ["Software (as each node reported it):", "", "| node | package | version | source |",
              "|---|---|---|---|"]
    for node, doc in run.configs.items():
        lines.append(f"| `{node}` | {doc.get('package', '?')} | {doc.get('version', '?')} | "
                     f"`{doc.get('source', '?')}` |")
    lines.append("")
    lines += ["<details><summary>every parameter of every node</summary>", "", "```yaml",
              yaml.safe_dump({n: d.get("parameters", {}) for n, d in run.configs.items()}, sort_keys=True).rstrip(),
              "```", "", "</details>", ""]
    return lines


def cut_short(report: dict[str, Any]) -> str | None:
    """Why a run's recording is shorter than its scenario, or None if it is not."""
    if report.get("run_complete", True):
        return None
    return (f"{report['label']}: {report['duration_s']:.2f} s of the scenario's {report['scenario_duration_s']:g} s "
            f"recorded (t = {report['first_stamp_s']:.2f} .. {report['last_stamp_s']:.2f} s): the run was "
            "stopped before the scenario's end (e.g. by --duration)")


def report_markdown(runs: Sequence[Run], reports: Sequence[dict[str, Any]], joints: Sequence[str],
                    figures: dict[str, str], notes: list[str], warnings: list[str]) -> str:
    names = ", ".join(r["label"] for r in reports)
    lines = [f"# Run report: {names}", ""]
    for w in warnings:
        lines += [f"> **Warning: incomplete bag.** {w}. The report covers only the data before the damage.", ""]
    for text in filter(None, map(cut_short, reports)):
        lines += [f"> **Warning: run cut short.** {text}. The metrics cover only the recorded part.", ""]
    lines += [f"Computed from the bag{'s' if len(runs) > 1 else ''} alone by `uwarm report` on "
              f"{time.strftime('%Y-%m-%d %H:%M:%S')}.", "", "## Runs", "",
              "| controller | scenario | samples | duration [s] | source | bag |", "|---|---|---:|---:|---|---|"]
    for run, r in zip(runs, reports, strict=True):
        sources = sorted({str(d.get("source", "?")) for d in run.configs.values()}) or ["unknown"]
        lines.append(f"| {r['label']} | {r['scenario'].get('scenario', 'unknown')} | {r['samples']} | "
                     f"{r['duration_s']:.2f} | {', '.join(f'`{s}`' for s in sources)} | `{run.bag.name}` |")
    scenarios = {str(r["scenario"].get("scenario")) for r in reports}
    if len(scenarios) > 1:
        lines += ["", f"Note: the runs come from different scenarios ({', '.join(sorted(scenarios))}); "
                  "the figures draw the first run's reference."]
    transient = reports[0]["transient_s"]
    band = reports[0]["settling_band_rad"]
    lines += ["", "## Tracking RMSE (Table 4 layout)", "", table4_markdown(reports, joints), "",
              "## All metrics", "", metrics_markdown(reports), "",
              "- e = reference position - measured joint position; t from the first matched sample.",
              f"- RMSE t ≥ {transient:g} s: after the initial transient.",
              f"- Settling time: first t after which |e| stays within ±{band:g} rad up to the end of the "
              "settling window (the disturbance start when the scenario has one, else the run's end); "
              "— = not settled.",
              "- Torque TV: total variation Σ|τ[k+1] - τ[k]| of the commanded torque (/joint_command).",
              *(["- End-effector path error (planned references): |FK(q_ref) - FK(q)|, the tip's distance "
                 "from where the reference puts it, over every matched sample; FK from the arm parameters "
                 "in the bag's run_config."] if any(r.get("ee_path_error") for r in reports) else []),
              "", "## Figures", ""]
    titles = {
        "joint_angle": "Joint angle vs reference (paper Fig. 5/12)",
        "tracking_error": "Tracking error (paper Fig. 4/7)",
        "joint_torque": "Joint torque (paper Fig. 6)",
        "disturbance": "ESO z3 vs the simulator's true total disturbance",
        "ee_path": "End-effector path in the task plane (paper Fig. 8)",
    }
    for key, title in titles.items():
        if key in figures:
            lines += [f"### {title}", "", f"![{title}]({figures[key]})", ""]
    if notes:
        lines += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["## Configuration (from /uwarm/run_config in the bag)", ""]
    for run in runs:
        lines += _config_section(run)
    lines += ["## Recording", "", "| controller | topic | messages |", "|---|---|---:|"]
    for run in runs:
        for topic, count in sorted(run.topics.items()):
            lines.append(f"| {run.label} | `{topic}` | {count} |")
    lines.append("")
    for run in runs:
        dropped = run.recording.get("dropped_messages")
        if dropped is not None:
            lines.append(f"- {run.label}: the recorder dropped {dropped} message(s) "
                         f"({run.recording.get('dropped_messages_by_topic', '{}')}).")
        elif not run.damage:
            lines.append(f"- {run.label}: the bag does not say whether the recorder dropped messages.")
        for d in run.damage:
            lines.append(f"- {run.label}: **damaged**: {d.detail}.")
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------- writing


def _prepare_out(out: Path) -> Path:
    """Create ``out`` and a temporary build directory in it; a clear ReportError if impossible."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=".report-tmp-", dir=out))
    except OSError as exc:
        raise ReportError(f"cannot write the report to {out}: {exc.strerror or exc}") from exc


def _install(tmp: Path, out: Path, names: Sequence[str]) -> None:
    """Move the built files into ``out``: report.json removed first and put back last."""
    (out / "report.json").unlink(missing_ok=True)
    for name in names:
        src, dst = tmp / name, out / name
        if src.is_dir():
            if dst.exists():
                old = tmp / f"old-{name}"
                dst.rename(old)
            src.rename(dst)
        else:
            os.replace(src, dst)
    os.replace(tmp / "report.json", out / "report.json")


class _Progress:
    """A byte-count progress bar on stderr (tqdm), or nothing."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="B", unit_scale=True, desc="reading", file=sys.stderr,
                            mininterval=0.2, leave=False)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def stage(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_description(text)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def write_report(
    bags: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    transient_s: float = TRANSIENT_S,
    settle_band: float = SETTLE_BAND_RAD,
    ee_path: bool | None = None,
    figures: bool = True,
    progress: bool = False,
    quiet: bool = False,
) -> dict[str, Any]:
    """Compute and write the report of one or several bags; returns report.json's content.

    Prints the tables (unless ``quiet``). Raises :class:`ReportError` (nothing written) when a
    bag cannot give a report or ``out_dir`` cannot be written; a damaged bag gives a report with
    ``complete: false`` and warnings.
    """
    paths = [Path(bags)] if isinstance(bags, str | os.PathLike) else [Path(b) for b in bags]
    if not paths:
        raise ReportError("no bag given")
    for p in paths:
        if not p.exists():
            raise ReportError(f"no such file or bag directory: {p}")
    if out_dir is not None:
        out = Path(out_dir)
    elif len(paths) == 1:
        out = paths[0] if paths[0].is_dir() else paths[0].parent
    else:
        out = Path("report")
    try:
        total = sum(bag_size(p) for p in paths)
    except BagError as exc:
        raise ReportError(str(exc)) from exc
    tmp = _prepare_out(out)
    bar = _Progress(total, progress)
    try:
        runs = []
        for p in paths:
            bar.stage(f"reading {p.name}")
            runs.append(load_run(p, bar.update))
        _labels(runs)
        reports = [run_metrics(r, transient_s, settle_band) for r in runs]
        joints = []
        for r in reports:
            joints.extend(j for j in r["joints"] if j not in joints)
        warnings = [w for r in reports for w in r["warnings"]]
        notes: list[str] = []
        made: dict[str, str] = {}
        if figures:
            bar.stage("figures")
            from .figures import draw_all

            made, fig_notes = draw_all(runs, tmp / "figures", settle_band=settle_band, ee_path=ee_path)
            made = {k: f"figures/{v}" for k, v in made.items()}
            notes += fig_notes
        bar.stage("writing")
        doc: dict[str, Any] = {"runs": reports, "complete": not warnings, "warnings": warnings,
                               "run_complete": all(r["run_complete"] for r in reports),
                               "figures": made, "notes": notes}
        if len(reports) == 1:
            doc = {**reports[0], **doc}
        files = {
            "table4.md": table4_markdown(reports, joints) + "\n",
            "table4.csv": table4_csv(reports, joints),
            "metrics.md": metrics_markdown(reports) + "\n",
            "metrics.csv": metrics_csv(reports),
            "report.md": report_markdown(runs, reports, joints, made, notes, warnings),
        }
        try:
            for name, text in files.items():
                (tmp / name).write_text(text, encoding="utf-8")
            (tmp / "report.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")
            _install(tmp, out, [*files, *(["figures"] if figures else [])])
        except OSError as exc:
            raise ReportError(f"cannot write the report to {out}: {exc}") from exc
    finally:
        bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    if not quiet:
        print(f"Run report: {', '.join(str(p) for p in paths)}\n")
        print(table4_markdown(reports, joints) + "\n")
        print(metrics_markdown(reports) + "\n")
        for r in reports:
            print(f"{r['label']}: controller {r['controller'] or 'unknown'}, samples: {r['samples']}, "
                  f"duration: {r['duration_s']:.3f} s ({r['first_stamp_s']:.3f} .. {r['last_stamp_s']:.3f} s)")
        print(f"\nreport: {out / 'report.md'}")
    for w in warnings:
        print(f"uwarm report: warning: incomplete bag: {w}; reported up to the damage", file=sys.stderr)
    for text in filter(None, map(cut_short, reports)):
        print(f"uwarm report: warning: run cut short: {text}", file=sys.stderr)
    return doc


def main(argv: list[str] | None = None) -> int:
    try:
        code = _main(argv)
        sys.stdout.flush()  # a closed pipe fails here, not in the interpreter's final flush
        return code
    except BrokenPipeError:
        # `uwarm report ... | head`: the reader left. Nothing more to say, and no traceback; stdout
        # goes to devnull so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="uwarm report", description="Tracking report of recorded runs "
                                     "(tables, figures, report.md) from the bags alone")
    parser.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="a run's .mcap file or bag directory")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default: the bag's directory; ./report for several bags)")
    parser.add_argument("--transient", type=float, default=TRANSIENT_S, metavar="S",
                        help=f"RMSE after the transient counts t >= S (default {TRANSIENT_S:g})")
    parser.add_argument("--settle-band", type=float, default=SETTLE_BAND_RAD, metavar="RAD",
                        help=f"settling band on |e| (default {SETTLE_BAND_RAD:g} rad)")
    ee = parser.add_mutually_exclusive_group()
    ee.add_argument("--ee-path", dest="ee_path", action="store_const", const=True, default=None,
                    help="draw the end-effector path even for a joint-space reference")
    ee.add_argument("--no-ee-path", dest="ee_path", action="store_const", const=False)
    parser.add_argument("--no-figures", action="store_true", help="tables and report.md only")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ns = parser.parse_args(argv)
    if ns.settle_band <= 0 or ns.transient < 0:
        parser.error("--settle-band must be > 0 and --transient >= 0")
    try:
        doc = write_report(ns.bags, ns.out, transient_s=ns.transient, settle_band=ns.settle_band,
                           ee_path=ns.ee_path, figures=not ns.no_figures, progress=not ns.no_progress)
    except ReportError as exc:
        print(f"uwarm report: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK if doc["complete"] and doc["run_complete"] else EXIT_PARTIAL


if __name__ == "__main__":
    sys.exit(main())
