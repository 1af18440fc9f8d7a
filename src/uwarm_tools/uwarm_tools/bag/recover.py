"""``uwarm bag recover``: a bag left by a crash rewritten into complete MCAP files.

A recorder killed by ``kill -9`` or a power cut leaves its file without a summary, index or
footer (and its directory without metadata.yaml): our reader's recover mode reads it up to the
damage, but mcap's own reader, rosbags and ``ros2 bag`` refuse it. Recovery reads each file with
that same scanner (:func:`uwarm_tools.bag.reader.scan_records`, recover mode: a truncated tail ends the
file, a chunk that is corrupt but framed is skipped) and writes what it read through the mcap
package's Writer in the recorder's configuration (:func:`uwarm_tools.bag.writer.open_mcap_writer`):

* every whole message, with its log and publish times and sequence number, in file order;
* every Schema, Channel, Metadata and Attachment record read before the damage (Schema and
  Channel once each: the summary section repeats them);
* the chunk compression of the source (or ``compression``), the recorder's chunk size;
* a ``rosbag2`` Metadata record describing the recovered bag when the file had none (a killed
  file never wrote it), with ``custom_data`` naming the recovery and the damage;
* for a bag directory, a new directory with the same file names and a ``metadata.yaml``.

The input is never written: the output is ``<stem>-recovered.mcap`` beside a file, or
``<dir>-recovered/`` beside a directory, and an existing output is refused unless ``force``.
Each output file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Attachment, Channel, Header, Metadata, Schema

from .common import COMPRESSIONS, LIBRARY, MCAP_MAGIC, ROS_DISTRO, BagDamageError, BagError
from .qos import dump_yaml, parse_qos_yaml
from .reader import MSG_OP, bag_files, chunk_compressions, scan_records
from .writer import CHUNK_SIZE, file_stats, open_mcap_writer, rosbag2_metadata, write_metadata_yaml

RECOVERED_BY = "uwarm bag recover"


@dataclass
class FileRecovery:
    """What one file gave back."""

    source: Path
    output: Path
    source_size: int
    compression: str
    counts: dict[str, int] = field(default_factory=dict)  # messages per topic
    damage: list[BagDamageError] = field(default_factory=list)
    tail_lost: int = 0  # bytes after the last whole record (truncation)
    skipped: int = 0  # bytes of corrupt records read past (their framing held)
    records: dict[str, int] = field(default_factory=dict)  # schemas, channels, metadata, attachments kept
    wrote_rosbag2: bool = False  # the file had no rosbag2 metadata record: one was written
    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def bytes_lost(self) -> int:
        return self.tail_lost + self.skipped


@dataclass
class Recovery:
    """A recovered bag: its files in order, and the metadata.yaml written for a directory."""

    source: Path
    output: Path
    files: list[FileRecovery]
    metadata_yaml: Path | None

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for f in self.files:
            for t, n in f.counts.items():
                out[t] = out.get(t, 0) + n
        return out

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def bytes_lost(self) -> int:
        return sum(f.bytes_lost for f in self.files)

    @property
    def damaged(self) -> bool:
        return any(f.damage for f in self.files)


@dataclass
class _BagState:
    """The recovered bag so far, for its rosbag2 metadata (record and metadata.yaml)."""

    topics: dict[str, list[Any]] = field(default_factory=dict)  # name -> [type, qos, hash, count]
    files: list[dict[str, Any]] = field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str | None = None

    def metadata(self, current: dict[str, Any] | None = None) -> dict[str, Any]:
        files = [*self.files, *([current] if current else [])]
        return rosbag2_metadata([(t, *v) for t, v in self.topics.items()], files, self.start_ns, self.end_ns,
                                self.custom_data, self.ros_distro or ROS_DISTRO)


def default_output(path: str | os.PathLike[str]) -> Path:
    """``<stem>-recovered.mcap`` beside a file, ``<dir>-recovered`` beside a directory."""
    path = Path(path)
    if path.is_dir():
        return path.with_name(f"{path.name.rstrip('/')}-recovered")
    return path.with_name(f"{path.stem}-recovered.mcap")


def _source_compression(file: Path) -> str:
    """The compression most of the file's chunks use, as a COMPRESSIONS key (zstd when unknown)."""
    counts = chunk_compressions(file)
    if not counts:
        return "zstd"  # the recorder's default
    name = max(counts, key=lambda k: counts[k]) or "none"
    return name if name in COMPRESSIONS else "zstd"


def _copy_records(src: Path, writer: Any, records: Iterable[tuple[int, int, Any]], rec: FileRecovery,
                  bag: _BagState) -> bool:
    """Write the scanned records into ``writer`` (ids renumbered, Schema/Channel once each);
    True if the file had a rosbag2 metadata record."""
    schema_ids: dict[int, int] = {}  # source schema id -> output id
    schema_names: dict[int, str] = {}
    channels: dict[int, tuple[int, str]] = {}  # source channel id -> (output id, topic)
    had_rosbag2 = False
    for offset, opcode, r in records:
        if opcode == MSG_OP:
            entry = channels.get(r[0])
            if entry is None:  # as iter_raw: the file's readable part ends here
                rec.damage.append(BagDamageError(src, offset, "corrupt",
                                                 f"message at byte offset {offset}: unknown channel {r[0]}"))
                break
            channel_id, topic = entry
            writer.add_message(channel_id, r[1], r[3], r[2], r[4])
            rec.counts[topic] += 1
            bag.topics[topic][3] += 1
            rec.start_ns = r[1] if rec.start_ns is None else min(rec.start_ns, r[1])
            rec.end_ns = r[1] if rec.end_ns is None else max(rec.end_ns, r[1])
        elif isinstance(r, Schema):
            if r.id not in schema_ids:
                schema_ids[r.id] = writer.register_schema(r.name, r.encoding, r.data)
                schema_names[r.id] = r.name
                rec.records["schemas"] += 1
        elif isinstance(r, Channel):
            if r.id not in channels:
                cid = writer.register_channel(r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0),
                                              dict(r.metadata))
                channels[r.id] = (cid, r.topic)
                rec.records["channels"] += 1
                rec.counts.setdefault(r.topic, 0)
                if r.topic not in bag.topics:
                    qos = parse_qos_yaml(r.metadata.get("offered_qos_profiles", ""))
                    bag.topics[r.topic] = [schema_names.get(r.schema_id, ""), qos,
                                           r.metadata.get("topic_type_hash", ""), 0]
        elif isinstance(r, Metadata):
            if r.name == "rosbag2":
                had_rosbag2 = True
                _note_rosbag2(bag, r.metadata.get("serialized_metadata", ""))
            writer.add_metadata(r.name, dict(r.metadata))
            rec.records["metadata"] += 1
        elif isinstance(r, Attachment):
            writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
            rec.records["attachments"] += 1
    return had_rosbag2


def _recover_file(src: Path, dst: Path, compression: str | None, chunk_size: int, bag: _BagState) -> FileRecovery:
    """One file into ``dst`` (through ``dst.tmp``); ``bag`` gathers the bag's metadata across files."""
    comp = compression or _source_compression(src)
    rec = FileRecovery(src, dst, src.stat().st_size, comp,
                       records={"schemas": 0, "channels": 0, "metadata": 0, "attachments": 0})
    records = scan_records(src, True, rec.damage, None)
    first = next(records, None)
    profile = "ros2"
    if first is not None and isinstance(first[2], Header):  # the Header goes first: it is the writer's start
        profile, first = first[2].profile, None
    tmp = dst.with_name(dst.name + ".tmp")
    try:
        with open(tmp, "wb") as fh:
            writer = open_mcap_writer(fh, comp, chunk_size, profile=profile, library=f"{LIBRARY}, {RECOVERED_BY}")
            had_rosbag2 = _copy_records(src, writer, itertools.chain([first] if first else [], records), rec, bag)
            for d in rec.damage:
                if d.resume_at is not None:
                    rec.skipped += d.resume_at - d.offset
                else:
                    rec.tail_lost = max(rec.tail_lost, rec.source_size - d.offset)
            if rec.start_ns is not None:
                bag.start_ns = rec.start_ns if bag.start_ns is None else min(bag.start_ns, rec.start_ns)
                bag.end_ns = rec.end_ns if bag.end_ns is None else max(bag.end_ns, rec.end_ns)
            if not had_rosbag2:  # a killed file never wrote its own: describe the bag recovered so far
                bag.custom_data.update(recovered_by=RECOVERED_BY,
                                       recovered_damage=rec.damage[0].detail if rec.damage else "none")
                current = file_stats(dst.name, rec.start_ns, rec.end_ns, rec.message_count)
                writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(bag.metadata(current))})
                rec.wrote_rosbag2 = True
            writer.finish()
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(dst)
    except BaseException:  # no half-written file left under the output's name or beside it
        tmp.unlink(missing_ok=True)
        raise
    bag.files.append(file_stats(dst.name, rec.start_ns, rec.end_ns, rec.message_count))
    return rec


def _note_rosbag2(bag: _BagState, text: str) -> None:
    """Keep the distro and custom_data a source file's rosbag2 record carries."""
    try:
        meta = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return
    if isinstance(meta, dict):
        bag.ros_distro = meta.get("ros_distro") or bag.ros_distro
        custom = meta.get("custom_data") or {}
        if isinstance(custom, dict):
            bag.custom_data.update({str(k): str(v) for k, v in custom.items()})


def _check_output(source: Path, out: Path, force: bool) -> None:
    """Refuse an output that is the input (or, for a directory, holds it or lies in it), or that exists."""
    src, dst = source.resolve(), out.resolve()
    if dst == src or (source.is_dir() and (dst in src.parents or src in dst.parents)):
        raise BagError(f"{out}: the output would overwrite, hold or sit inside the input {source}; "
                       "choose another --out")
    if out.exists() or out.is_symlink():
        if not force:
            raise BagError(f"{out} already exists; choose another --out, or --force to replace it")
        if source.is_dir() != out.is_dir():
            kind = "a directory" if out.is_dir() else "a file"
            raise BagError(f"{out} is {kind}; --force replaces a {'directory' if source.is_dir() else 'file'} only")


def recover_bag(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    force: bool = False,
    compression: str | None = None,
    chunk_size: int = CHUNK_SIZE,
) -> Recovery:
    """Rewrite the bag at ``path`` (file or directory) into ``out``; see the module docstring.

    ``compression`` None keeps each file's own; :class:`BagError` for a path that is not a bag,
    an output that exists (without ``force``) or that would touch the input.
    """
    source = Path(path)
    files = bag_files(source)  # BagError: no such path, no .mcap files
    if compression is not None and compression not in COMPRESSIONS:
        raise BagError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
    for f in files:  # not an MCAP file at all: refuse before writing anything
        with open(f, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
        if not MCAP_MAGIC.startswith(head):  # a shorter head is a file cut inside the magic: recovered empty
            raise BagError(f"{f}: not an MCAP file (bad magic at byte offset 0)")
    target = Path(out) if out is not None else default_output(source)
    _check_output(source, target, force)
    bag = _BagState()
    done: list[FileRecovery] = []
    if source.is_dir():
        if target.is_dir() and force:
            (target / "metadata.yaml").unlink(missing_ok=True)
        target.mkdir(parents=True, exist_ok=True)
        for f in files:
            done.append(_recover_file(f, target / f.name, compression, chunk_size, bag))
        meta = write_metadata_yaml(target, bag.metadata())
        return Recovery(source, target, done, meta)
    target.parent.mkdir(parents=True, exist_ok=True)
    done.append(_recover_file(files[0], target, compression, chunk_size, bag))
    return Recovery(source, target, done, None)


def format_recovery(r: Recovery) -> str:
    """What ``uwarm bag recover`` prints: per file the damage and bytes lost, per topic the messages."""
    lines = [f"Recovered {r.source} -> {r.output}"]
    for f in r.files:
        lines.append(f"  {f.source.name} -> {f.output.name}: {f.message_count} messages, "
                     f"{f.compression} chunks, summary and index written")
        if not f.damage:
            lines.append("    no damage: the file was complete")
        for d in f.damage:
            lines.append(f"    damage: {d.detail}")
        lines.append(f"    lost: {f.tail_lost} bytes at the tail"
                     + (f", {f.skipped} bytes of corrupt records skipped" if f.skipped else "")
                     + (" (the file ended between records: only what was never flushed to it is gone)"
                        if f.damage and not f.bytes_lost else ""))
        kept = ", ".join(f"{n} {k}" for k, n in f.records.items())
        lines.append(f"    records kept: {kept}"
                     + ("; rosbag2 metadata record written (the file had none)" if f.wrote_rosbag2 else ""))
    lines.append(f"Messages recovered: {r.message_count}")
    for topic, n in sorted(r.counts.items()):
        lines.append(f"  {topic}: {n}")
    lines.append(f"Bytes lost: {r.bytes_lost}")
    if r.metadata_yaml is not None:
        lines.append(f"metadata.yaml: written ({r.metadata_yaml})")
    elif r.output.parent.resolve() == r.source.parent.resolve() and not (r.source.parent / "metadata.yaml").is_file():
        # Without a metadata.yaml, a directory's bag is every .mcap in it (reader.bag_files).
        lines.append(f"note: {r.output.parent} now holds both files and no metadata.yaml, so `uwarm report "
                     f"{r.output.parent}` would read both; recover the directory instead "
                     f"(uwarm bag recover {r.output.parent}), or move one file out")
    return "\n".join(lines) + "\n"
