"""What a bag holds, per topic (type, count, encodings, QoS), from its summary or a full scan.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Channel, Header, Metadata, Schema

from .common import BagDamageError
from .parts import Earlier, part_index, run_files
from .qos import parse_qos_yaml
from .reader import MSG_OP, bag_files, scan_records
from .writer import file_stats


@dataclass
class TopicInfo:
    """What a bag says about one topic."""

    topic: str
    type_name: str
    count: int
    qos_profiles: list[dict[str, Any]]
    metadata: dict[str, str]
    schema_encoding: str | None
    message_encoding: str = "cdr"  # rosbag2's serialization_format


def read_summary(file: Path) -> Any:
    """A complete file's summary section (mcap's reader; no scan), or None if it has none or is damaged.

    Only a summary with statistics counts: the counts and the time span come from there.
    """
    from mcap.reader import make_reader

    try:
        with open(file, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception:  # truncated or damaged: the caller scans instead
        return None
    return summary if summary is not None and summary.statistics is not None else None


def summary_topics(summary: Any) -> dict[str, TopicInfo]:
    """Topics of one file from its summary (:func:`read_summary`)."""
    counts = summary.statistics.channel_message_counts
    out: dict[str, TopicInfo] = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        if ch.topic in out:  # two channels of one topic (a rewritten file): one topic, counts summed
            out[ch.topic].count += int(counts.get(cid, 0))
            continue
        out[ch.topic] = TopicInfo(ch.topic, schema.name if schema else "", int(counts.get(cid, 0)),
                                  parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                                  dict(ch.metadata), schema.encoding if schema else None, ch.message_encoding)
    return out


def scanned_topics(scan: dict[str, Any]) -> dict[str, TopicInfo]:
    """Topics from a :func:`bag_summary` scan."""
    return {t: TopicInfo(t, info["type"], info["count"],
                         parse_qos_yaml(info["metadata"].get("offered_qos_profiles", "")),
                         info["metadata"], info["schema_encoding"], info["message_encoding"])
            for t, info in scan["topics"].items()}


def bag_topics(path: str | os.PathLike[str], recover: bool = True) -> dict[str, TopicInfo]:
    """Topics of a bag (all files), from the summaries when complete, else by a scan."""
    merged: dict[str, TopicInfo] = {}
    for file in bag_files(path):
        summary = read_summary(file)
        topics = summary_topics(summary) if summary is not None else scanned_topics(bag_summary(file, recover=recover))
        for t, info in topics.items():
            if t in merged:
                merged[t].count += info.count
            else:
                merged[t] = info
    return merged


def bag_summary(
    path: str | os.PathLike[str], recover: bool = False, damage: list[BagDamageError] | None = None
) -> dict[str, Any]:
    """Profile, per-topic type/count/encodings/channel metadata and the rosbag2 metadata, by a full scan."""
    profile = None
    topics: dict[str, dict[str, Any]] = {}
    rosbag2: dict[str, Any] | None = None
    start = end = None
    for file in bag_files(path):
        schemas: dict[int, Schema] = {}
        by_channel: dict[int, dict[str, Any]] = {}
        for _, opcode, rec in scan_records(file, recover, damage, None):
            if opcode == MSG_OP:
                info = by_channel.get(rec[0])
                if info is not None:
                    info["count"] += 1
                start = rec[1] if start is None else min(start, rec[1])
                end = rec[1] if end is None else max(end, rec[1])
            elif isinstance(rec, Header):
                profile = rec.profile
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                if rec.topic not in topics:
                    schema = schemas.get(rec.schema_id)
                    topics[rec.topic] = {
                        "type": schema.name if schema else "",
                        "schema_encoding": schema.encoding if schema else None,
                        "message_encoding": rec.message_encoding,
                        "metadata": dict(rec.metadata),
                        "count": 0,
                    }
                by_channel[rec.id] = topics[rec.topic]
            elif isinstance(rec, Metadata) and rec.name == "rosbag2":
                rosbag2 = yaml.safe_load(rec.metadata.get("serialized_metadata", "")) or {}
    return {
        "path": str(path),
        "profile": profile,
        "topics": topics,
        "start_ns": start,
        "end_ns": end,
        "rosbag2": rosbag2,
    }


def earlier_parts(base: Path) -> Earlier:
    """The run's files so far (read up to any damage: the last is a killed recorder's) and the next index."""
    files, topics, start, end = [], {}, None, None
    paths = run_files(base)
    for path in paths:
        scan = bag_summary(path, recover=True)
        count = sum(t["count"] for t in scan["topics"].values())
        files.append(file_stats(path.name, scan["start_ns"], scan["end_ns"], count))
        for name, t in scan["topics"].items():
            known = topics.get(name)
            topics[name] = (t["type"], parse_qos_yaml(t["metadata"].get("offered_qos_profiles", "")),
                            t["metadata"].get("topic_type_hash", ""), t["count"] + (known[3] if known else 0))
        if scan["start_ns"] is not None:
            start = scan["start_ns"] if start is None else min(start, scan["start_ns"])
            end = scan["end_ns"] if end is None else max(end, scan["end_ns"])
    next_index = (part_index(base, paths[-1]) or 0) + 1 if paths else 0
    return Earlier(tuple(files), topics, start, end, next_index)
