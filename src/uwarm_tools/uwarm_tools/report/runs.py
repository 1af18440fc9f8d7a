"""Runs from bags: the loop's topics matched by stamp into arrays (``load_run`` -> ``Run``), the
recording's metadata, and the arm model a run was recorded with. A topic's messages as columns:
``uwarm_tools.report.columns``. No ROS, no re-simulation;
``uwarm_tools.report`` computes the metrics and writes the report, ``uwarm_tools.report.figures`` draws.
Matching and bad-input rules: see ``uwarm_tools.report``'s module doc.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from uwarm_core.config import RATE_KEY
from uwarm_core.engagement import ENGAGEMENT_TOPIC, REFERENCE_STATE_TOPIC
from uwarm_core.names import ADRC_STATE, GROUND_TRUTH, JOINT_COMMAND, JOINT_STATES, REFERENCE, RUN_CONFIG

from ..bag import BagDamageError, BagError, MessageDecoder, RawMessage, bag_files, iter_raw
from ..bag.parts import GAP_RECORD, Gap, parse_gap
from . import timeline as tl
from .columns import ReportError, decode_topic, joint_matrix, joint_names, topic_columns
from .timeline import Timeline

DIAGNOSTICS = "/diagnostics"
EXPECTED_TYPES = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    REFERENCE: "uwarm_msgs/msg/JointReference",
    JOINT_COMMAND: "uwarm_msgs/msg/JointTorqueCommand",
    ADRC_STATE: "uwarm_msgs/msg/AdrcState",
    GROUND_TRUTH: "uwarm_msgs/msg/SimGroundTruth",
    RUN_CONFIG: "std_msgs/msg/String",
    ENGAGEMENT_TOPIC: "uwarm_msgs/msg/Engagement",
    REFERENCE_STATE_TOPIC: "uwarm_msgs/msg/ReferenceState",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}
RUN_END_TOL_S = 1e-6  # a whole run's samples span the scenario's duration_s to rounding
# References that are joint-space curves; any other reference.kind is a planned path (Fig. 8).
JOINT_SPACE_REFERENCES = frozenset({"eq17"})


# --------------------------------------------------------------------------- loading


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
    timeline: Timeline = field(default_factory=Timeline)
    scenario_zero_ns: int = 0  # the scenario's t = 0 on the stamps' clock (lockstep: sim time 0)
    gaps: list[Gap] = field(default_factory=list)  # the recording's gaps (a recorder restarted: bag.parts)

    @property
    def unexplained_damage(self) -> list[BagDamageError]:
        """Damage no gap explains: the truncated end of a file a restarted recorder's part names is how a
        killed recorder leaves it (read up to its last flush), and that part states the gap."""
        ended = {name for g in self.gaps for name in g.previous_files}
        return [d for d in self.damage if not (d.kind == "truncated" and Path(d.path).name in ended)]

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
        return float(p["disturbance.start_s"]) + (self.scenario_zero_ns - self.t0_ns) / 1e9

    def planned_s(self) -> float | None:
        """How long a wall-clock run is to run from its t = 0: reference_node's ``end_after_s``, which the
        sim and hil profiles set to the scenario's duration_s (None: until stopped)."""
        value = self.node_config("reference_node").get("end_after_s")
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0
        return float(value) if ok else None

    def period_s(self) -> float:
        """The control period, from the joint states' stamps (median step)."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0

    def part(self, start_ns: int, end_ns: int, keep: np.ndarray | None = None) -> Run:
        """The samples with stamps in [start_ns, end_ns] (and ``keep``), t from ``start_ns``, which becomes
        the scenario's t = 0; commands, ESO and ground truth over the same span."""
        stamps = self.t0_ns + np.round(self.t * 1e9).astype(np.int64)
        inside = (stamps >= start_ns) & (stamps <= end_ns)
        if keep is not None:
            inside &= keep
        shift = (self.t0_ns - start_ns) / 1e9

        def span(t: np.ndarray | None, values: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
            if t is None or values is None:
                return t, values
            tt = t + shift
            ok = (tt >= -1e-9) & (tt <= (end_ns - start_ns) / 1e9 + 1e-9)
            return tt[ok], values[ok]

        command_t, command = span(self.command_t, self.command)
        adrc_t, z3 = span(self.adrc_t, self.z3)
        truth_t, total = span(self.truth_t, self.total_disturbance)
        return dataclasses.replace(self, t0_ns=start_ns, t=self.t[inside] + shift, q=self.q[inside],
                                   qd=self.qd[inside], command_t=command_t, command=command, adrc_t=adrc_t, z3=z3,
                                   truth_t=truth_t, total_disturbance=total, scenario_zero_ns=start_ns)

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
    records: list[tuple[Path, Any]] = []
    try:
        for raw in iter_raw(path, recover=True, damage=damage, progress=progress, metadata=records):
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
            doc = yaml.safe_load(decode_topic([raw], path)["data"][0])
        except (yaml.YAMLError, ReportError, KeyError, IndexError):
            continue
        if isinstance(doc, dict):
            configs[str(doc.get("node", f"unknown{len(configs)}"))] = doc

    states = topic_columns(raws[JOINT_STATES], path)
    reference = topic_columns(raws[REFERENCE], path)
    assert states is not None and reference is not None
    commands = topic_columns(raws[JOINT_COMMAND], path)
    adrc = topic_columns(raws[ADRC_STATE], path)
    truth = topic_columns(raws[GROUND_TRUTH], path)
    joints = joint_names(states)
    ref_joints = set(joint_names(reference))

    run = Run(path, path.stem if path.is_file() else path.name, dict(topics), damage, configs,
              _recording_info(path))
    q_all = joint_matrix(states, "position", joints)
    ref_pos = joint_matrix(reference, "position", joints)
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
        run.command = joint_matrix(commands, "effort", joints)
    if adrc is not None:
        run.adrc_t = (adrc.stamp_ns - run.t0_ns) / 1e9
        run.z3 = joint_matrix(adrc, "eso_z3", joints)
    if truth is not None:
        run.truth_t = (truth.stamp_ns - run.t0_ns) / 1e9
        if "total_disturbance" in truth.values:
            run.total_disturbance = joint_matrix(truth, "total_disturbance", joints)
            run.total_disturbance_doc = _schema_comment(raws[GROUND_TRUTH][0], "total_disturbance")
    run.timeline = _timeline(raws, path)
    run.gaps = [g for file, rec in records if rec.name == GAP_RECORD
                if (g := parse_gap(file.name, rec.metadata)) is not None]
    if run.gaps:
        run.timeline.events = sorted([*run.timeline.events, *(
            tl.Event(g.from_ns if g.from_ns is not None else g.to_ns, "recording gap",
                     f"{g.seconds:.2f} s unrecorded until {g.file} ({g.reason})" if g.seconds is not None
                     else f"nothing recorded before {g.file} ({g.reason})") for g in run.gaps)],
            key=lambda e: e.stamp_ns)
    return run


def _timeline(raws: dict[str, list[RawMessage]], bag: Path) -> Timeline:
    """The run's events from /plant/engagement, /reference/state and the guard's /diagnostics."""
    plant: list[tl.PlantState] = []
    if raws[ENGAGEMENT_TOPIC]:
        v = decode_topic(raws[ENGAGEMENT_TOPIC], bag)
        n = len(v["state"])
        writer, refused = v.get("writer", [""] * n), v.get("refused_writers", [()] * n)  # older bags: none
        instance = v.get("instance", [""] * n)
        plant = [tl.PlantState(int(v["header.stamp"][i]), str(v["state"][i]), str(v["reason"][i]), int(v["epoch"][i]),
                               tuple(v["active_faults"][i] or ()), int(v["deadline_trips"][i]), str(v["clock"][i]),
                               str(writer[i]), tuple(refused[i] or ()), str(instance[i]), str(v["plant"][i]))
                 for i in range(n)]
    phases: list[tl.ReferencePhase] = []
    if raws[REFERENCE_STATE_TOPIC]:
        v = decode_topic(raws[REFERENCE_STATE_TOPIC], bag)
        phases = [tl.ReferencePhase(int(v["header.stamp"][i]), str(v["phase"][i]), str(v["source"][i]),
                                    int(v["epoch"][i]),
                                    int(v["scenario_zero"][i]) if v["scenario_started"][i] else None)
                  for i in range(len(v["phase"]))]
    guard: list[tl.GuardStatus] = []
    decode = MessageDecoder()
    for raw in raws[DIAGNOSTICS]:
        if b"guard.detections" not in raw.data:  # most statuses are not a loop's: skip their decoding
            continue
        msg = decode(raw, bag)
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        for st in msg.status:
            kv = {x.key: x.value for x in st.values}
            if "guard.detections" not in kv:
                continue
            last = kv.get("guard.last_stamp_s", "")
            guard.append(tl.GuardStatus(stamp, str(st.name), int(kv["guard.detections"] or 0), kv.get("guard", ""),
                                        kv.get("guard.last", ""), round(float(last) * 1e9) if last else None))
    return tl.build(plant, phases, guard)


# --------------------------------------------------------------------------- metrics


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


def node_diagnostics(bag: str | os.PathLike[str], node: str) -> list[dict[str, str]]:
    """Every /diagnostics status ``node`` published in the bag, oldest first, as its key/values
    (``uwarm_core.loop_stats.stats_values``: rate, misses, jitter and latency percentiles, ...)."""
    from ..bag import read_messages

    return [{kv.key: kv.value for kv in st.values}
            for m in read_messages(bag, topics=["/diagnostics"]) for st in m.message.status if st.name == node]
