"""What ``uwarm bag info`` says about a bag, laid out as ``ros2 bag info`` (rosbag2 Jazzy) lays it out.

A complete file is described from its summary section (mcap's reader: statistics, channels,
chunk heads), as rosbag2_storage_mcap does, so an hour-long bag answers at once. A file without
one (a killed recorder leaves no summary) is read by the scanner in recover mode, up to its
damage, and the output says so. On top of rosbag2's fields: the chunk compression, each file's
state, each topic's rate and the QoS profiles its publishers offered (channel metadata).

Rate is the topic's mean over the bag: (count - 1) / bag duration, the intervals between its
messages over the bag's span, so a topic published at a fixed rate for the whole run gets that
rate exactly (20 Hz for the 20 Hz loop). The summary holds no per-topic time span; a topic that
starts late (the commands, after the arming) shows a lower mean than its rate while it ran.
Times are the log times as recorded (the node clock: sim time under use_sim_time, so a lockstep
run starts near the epoch), shown in UTC.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml

from .common import BagDamageError
from .reader import bag_files, chunk_compressions
from .summary import TopicInfo, bag_summary, read_summary, scanned_topics, summary_topics

INDENT = 19  # rosbag2's value column: the longest label ("Topic information: ") plus nothing
# A duration at or beyond 2**31 - 1 s is "infinite": rmw's RMW_DURATION_INFINITE is INT64_MAX ns
# (9223372036 s 854775807 ns, what Jazzy's graph reports), older rosbag2 wrote {2147483647, 4294967295}.
INFINITE_S = 2**31 - 1


@dataclass
class FileInfo:
    """One .mcap file of a bag."""

    path: Path
    size: int
    summarised: bool  # read from a summary section (else by a scan)
    damage: list[BagDamageError] = field(default_factory=list)
    compression: dict[str, int] = field(default_factory=dict)  # chunks per compression ("" = none)
    message_count: int = 0

    @property
    def state(self) -> str:
        if self.damage:
            first = self.damage[0]
            return (f"damaged, no summary: read by a scan up to the damage ({first.detail}); "
                    "`uwarm bag recover` rewrites it whole")
        if not self.summarised:
            return "unsummarised (no summary section): read by a scan, no damage found"
        return "complete (summary and index)"


@dataclass
class BagInfo:
    """A bag: its files, time span and topics."""

    path: Path
    files: list[FileInfo]
    topics: dict[str, TopicInfo]
    start_ns: int | None
    end_ns: int | None
    ros_distro: str
    metadata_yaml: bool | None  # a directory's metadata.yaml is there (None: BAG is a file)

    @property
    def damaged(self) -> bool:
        return any(f.damage for f in self.files)

    @property
    def size(self) -> int:
        return sum(f.size for f in self.files)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns if self.start_ns is not None and self.end_ns is not None else 0

    def rate_hz(self, topic: str) -> float | None:
        """Mean rate over the bag ((count - 1) / duration); None without a time span or a message."""
        count = self.topics[topic].count
        return (count - 1) / (self.duration_ns * 1e-9) if self.duration_ns > 0 and count else None

    def as_dict(self) -> dict[str, Any]:
        """The same facts as plain data (``--json``)."""
        return {
            "path": str(self.path),
            "files": [{"path": str(f.path), "size": f.size, "summarised": f.summarised, "state": f.state,
                       "compression": f.compression, "message_count": f.message_count,
                       "damage": [{"byte_offset": d.offset, "kind": d.kind, "detail": d.detail} for d in f.damage]}
                      for f in self.files],
            "size": self.size,
            "damaged": self.damaged,
            "ros_distro": self.ros_distro,
            "metadata_yaml": self.metadata_yaml,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_ns": self.duration_ns,
            "message_count": self.message_count,
            "topics": {t: {"type": i.type_name, "count": i.count, "rate_hz": self.rate_hz(t),
                           "serialization_format": i.message_encoding, "offered_qos_profiles": i.qos_profiles}
                       for t, i in sorted(self.topics.items())},
        }


def _file_info(file: Path) -> tuple[FileInfo, dict[str, TopicInfo], int | None, int | None, str | None]:
    """(file info, topics, start, end, ros_distro) of one file: from its summary, else by a scan."""
    info = FileInfo(file, file.stat().st_size, summarised=False, compression=chunk_compressions(file))
    summary = read_summary(file)
    if summary is not None:
        info.summarised = True
        stats = summary.statistics
        topics = summary_topics(summary)
        info.message_count = int(stats.message_count)
        span = (int(stats.message_start_time), int(stats.message_end_time)) if stats.message_count else (None, None)
        return info, topics, span[0], span[1], _summary_distro(file, summary)
    scan = bag_summary(file, recover=True, damage=info.damage)
    topics = scanned_topics(scan)
    info.message_count = sum(t.count for t in topics.values())
    distro = (scan["rosbag2"] or {}).get("ros_distro")
    return info, topics, scan["start_ns"], scan["end_ns"], distro


def _summary_distro(file: Path, summary: Any) -> str | None:
    """``ros_distro`` of the file's rosbag2 metadata record, found through the summary's index."""
    if not any(m.name == "rosbag2" for m in summary.metadata_indexes):
        return None
    from mcap.reader import make_reader

    try:
        with open(file, "rb") as fh:
            for rec in make_reader(fh).iter_metadata():
                if rec.name == "rosbag2":
                    return (yaml.safe_load(rec.metadata.get("serialized_metadata", "")) or {}).get("ros_distro")
    except Exception:  # an unreadable record: the distro is then unknown, as rosbag2 says
        return None
    return None


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Describe a bag (a .mcap file or a bag directory); :class:`BagError` if it is not one."""
    path = Path(path)
    files: list[FileInfo] = []
    topics: dict[str, TopicInfo] = {}
    start = end = None
    distro = None
    for file in bag_files(path):
        info, file_topics, s, e, d = _file_info(file)
        files.append(info)
        for t, ti in file_topics.items():
            if t in topics:
                topics[t].count += ti.count
            else:
                topics[t] = ti
        if s is not None:
            start = s if start is None else min(start, s)
            end = e if end is None else max(end, e)
        distro = distro or d
    return BagInfo(path, files, topics, start, end, distro or "unknown",
                   (path / "metadata.yaml").is_file() if path.is_dir() else None)


# -- text, as rosbag2's format_bag_metadata

def format_size(n: int) -> str:
    """Bytes as rosbag2 prints them: B, KiB, MiB, ... with one decimal above bytes."""
    size, units = float(n), ("B", "KiB", "MiB", "GiB", "TiB")
    index = 0
    while size >= 1024 and index < len(units) - 1:
        size /= 1024
        index += 1
    return f"{size:.0f} {units[0]}" if index == 0 else f"{size:.1f} {units[index]}"


def format_time(ns: int | None) -> str:
    """A log time in UTC, ISO 8601 to the nanosecond, and the nanoseconds since the epoch."""
    if ns is None:
        return "-"
    sec, frac = divmod(ns, 1_000_000_000)
    iso = datetime.fromtimestamp(sec, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{iso}.{frac:09d}Z ({ns} ns)"


def format_rate(hz: float) -> str:
    """Two decimals, or three significant digits below 1 Hz (a topic written a few times a run)."""
    return f"{hz:.2f}" if hz >= 1.0 or hz == 0.0 else f"{hz:.3g}"


def format_duration(ns: int) -> str:
    sec, frac = divmod(ns, 1_000_000_000)
    return f"{sec}.{frac:09d}s"


def _seconds(d: Any) -> float | None:
    """A QoS duration in seconds; None when unset (0) or infinite (what DDS reports for "none")."""
    if not isinstance(d, dict):
        return None
    sec, nsec = int(d.get("sec", 0)), int(d.get("nsec", 0))
    if (sec == 0 and nsec == 0) or sec >= INFINITE_S:
        return None
    return sec + nsec * 1e-9


def format_qos(profile: dict[str, Any]) -> str:
    """One offered profile on a line: the policies, and the durations that are set.

    Discovery does not carry a publisher's history, so a profile taken from the live graph says
    ``history unknown`` (rosbag2 records the same); depth is shown for keep_last only.
    """
    parts = [str(profile.get("reliability", "?")), str(profile.get("durability", "?"))]
    history = str(profile.get("history", "?"))
    parts.append(f"keep_last {profile.get('depth')}" if history == "keep_last" else f"history {history}")
    parts.append(f"liveliness {profile.get('liveliness', '?')}")
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        seconds = _seconds(profile.get(key))
        if seconds is not None:
            parts.append(f"{key} {seconds:g} s")
    return ", ".join(parts)


def _compression(files: list[FileInfo]) -> str:
    counts: dict[str, int] = {}
    for f in files:
        for name, n in f.compression.items():
            counts[name] = counts.get(name, 0) + n
    if not counts:
        return "none (no chunks)"
    return ", ".join(f"{name or 'none'} ({n} chunk{'s' if n != 1 else ''})" for name, n in sorted(counts.items())) \
        + ", per chunk"


def format_info(info: BagInfo) -> str:
    """The ``uwarm bag info`` text: rosbag2's labels and 19-column layout, plus our lines."""
    pad = " " * INDENT
    lines = [""]
    for i, f in enumerate(info.files):
        name = f.path.name if info.path.is_dir() else str(f.path)
        lines.append(("Files:             " if i == 0 else pad) + name)
    lines.append(f"Bag size:          {format_size(info.size)}")
    lines.append("Storage id:        mcap")
    lines.append(f"ROS Distro:        {info.ros_distro}")
    lines.append(f"Compression:       {_compression(info.files)}")
    for i, f in enumerate(info.files):
        prefix = f"{f.path.name}: " if len(info.files) > 1 else ""
        lines.append(("State:             " if i == 0 else pad) + prefix + f.state)
    if info.metadata_yaml is False:
        lines.append(pad + "no metadata.yaml (the recorder did not close the bag)")
    lines.append(f"Duration:          {format_duration(info.duration_ns)}")
    lines.append(f"Start:             {format_time(info.start_ns)}")
    lines.append(f"End:               {format_time(info.end_ns)}")
    lines.append(f"Messages:          {info.message_count}")
    if not info.topics:
        lines.append("Topic information: ")
    for i, (topic, t) in enumerate(sorted(info.topics.items())):
        rate = info.rate_hz(topic)
        hz = "-" if rate is None else f"{format_rate(rate)} Hz"
        lines.append(("Topic information: " if i == 0 else pad)
                     + f"Topic: {topic} | Type: {t.type_name or 'unknown'} | Count: {t.count} | "
                     + f"Rate: {hz} | Serialization Format: {t.message_encoding}")
        profiles = t.qos_profiles
        if not profiles:
            lines.append(pad + "  QoS: not recorded")
        for k, p in enumerate(profiles):
            label = "QoS:" if len(profiles) == 1 else f"QoS [{k + 1}/{len(profiles)}]:"
            lines.append(f"{pad}  {label} {format_qos(p)}")
    return "\n".join(lines) + "\n"
