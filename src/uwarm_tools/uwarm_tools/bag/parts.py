"""A run's parts: the files a recorder restarted into the same run continues, and the gap between.

A recorder that dies leaves ``<run>.mcap`` (or ``<run>_<i>.mcap`` when splitting) readable up to its
last flush; the one started after it (``resume_after``) writes the run's next index, ``<run>_<n>.mcap``,
and never touches the earlier files. The first message of the new part is preceded by an MCAP Metadata
record named ``GAP_RECORD``: the earlier files, the log time of their last message, this part's first,
the gap between them and why (the previous recorder's end, as the launcher saw it). The same goes into
the part's rosbag2 ``custom_data`` (``recording_gap``, JSON), and its metadata.yaml lists every file of
the run, the earlier ones first, so the directory still reads as one bag, in order. What the earlier
files hold is read by ``summary.earlier_parts``; this module is names and records only.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .common import SPLIT_NAME

GAP_RECORD = "uwarm_recording_gap"  # the MCAP Metadata record's name
GAP_CUSTOM_DATA = "recording_gap"  # the rosbag2 custom_data key (the same, as JSON)


def part_index(base: Path, file: Path) -> int | None:
    """The index of ``file`` in the run whose unsplit file is ``base``: 0 for ``<run>.mcap``, i for
    ``<run>_<i>.mcap``; None for any other file."""
    if file.name == base.name:
        return 0
    m = SPLIT_NAME.match(file.name)
    return int(m.group("index")) if m and m.group("stem") == base.stem else None


def run_files(base: Path) -> list[Path]:
    """The run's .mcap files beside ``base`` (``<dir>/<run>.mcap``), in index order."""
    if not base.parent.is_dir():
        return []
    indexed = [(i, p) for p in base.parent.glob(f"{base.stem}*.mcap") if (i := part_index(base, p)) is not None]
    return [p for _, p in sorted(indexed)]


@dataclass(frozen=True)
class Earlier:
    """What a restarted recorder continues: the run's files so far and what they hold."""

    files: tuple[dict[str, Any], ...] = ()  # rosbag2 ``files`` entries (writer.file_stats), in order
    topics: dict[str, tuple[str, list[dict[str, Any]], str, int]] = field(default_factory=dict)  # type, qos, hash, n
    start_ns: int | None = None
    end_ns: int | None = None
    next_index: int = 0

    @property
    def names(self) -> list[str]:
        return [f["path"] for f in self.files]


def gap_record(earlier: Earlier, reason: str, resumed_ns: int) -> dict[str, str]:
    """The gap's Metadata record (strings, as MCAP metadata is): before ``resumed_ns``, this part's first message."""
    gap = "" if earlier.end_ns is None else f"{(resumed_ns - earlier.end_ns) / 1e9:.3f}"
    return {"previous_files": ",".join(earlier.names), "previous_end_ns": "" if earlier.end_ns is None
            else str(earlier.end_ns), "resumed_ns": str(resumed_ns), "gap_s": gap, "reason": reason}


def gap_json(record: Mapping[str, str]) -> str:
    return json.dumps(dict(record), sort_keys=True)


@dataclass(frozen=True)
class Gap:
    """One gap in a run's recording, as a reader (``uwarm report``) tells it."""

    file: str  # the part that starts after it
    previous_files: tuple[str, ...]
    from_ns: int | None  # the earlier files' last message (None: they held none)
    to_ns: int  # this part's first message
    reason: str

    @property
    def seconds(self) -> float | None:
        return None if self.from_ns is None else (self.to_ns - self.from_ns) / 1e9

    def as_dict(self) -> dict[str, Any]:
        return {"file": self.file, "previous_files": list(self.previous_files),
                "from_s": None if self.from_ns is None else self.from_ns / 1e9, "to_s": self.to_ns / 1e9,
                "gap_s": None if self.seconds is None else round(self.seconds, 3), "reason": self.reason}


def parse_gap(file: str, record: Mapping[str, str]) -> Gap | None:
    """A :data:`GAP_RECORD` record's content, or None if it is not one this module wrote."""
    try:
        before = record.get("previous_end_ns", "")
        return Gap(file, tuple(n for n in record.get("previous_files", "").split(",") if n),
                   int(before) if before else None, int(record["resumed_ns"]), str(record.get("reason", "")))
    except (KeyError, ValueError):
        return None
