"""BagWriter: the rosbag2 (Jazzy) MCAP layout, chunked and compressed, split on request, flushed
for crash safety.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.writer import Writer

from . import msgdefs
from .common import COMPRESSIONS, LIBRARY, METADATA_VERSION, ROS_DISTRO, BagError
from .parts import GAP_CUSTOM_DATA, GAP_RECORD, Earlier, gap_json, gap_record
from .qos import dump_yaml, normalize_qos, qos_yaml


@dataclass
class _Topic:
    type_name: str
    qos: list[dict[str, Any]]
    type_hash: str
    schema_encoding: str
    schema_text: bytes
    count: int = 0


@dataclass
class _File:
    """One open .mcap of the bag."""

    path: Path
    fh: Any
    writer: Writer
    channels: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, int] = field(default_factory=dict)  # type name -> schema id in this file
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def stats(self) -> dict[str, Any]:
        return file_stats(self.path.name, self.start_ns, self.end_ns, self.count)


def file_stats(name: str, start_ns: int | None, end_ns: int | None, count: int) -> dict[str, Any]:
    """One entry of the rosbag2 metadata's ``files`` list."""
    start = start_ns or 0
    return {
        "path": name,
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": (end_ns - start) if end_ns is not None else 0},
        "message_count": count,
    }


# Bytes: a chunk is closed at this size (or at a flush). The recorder's chunk_size_kb default and
# what uwarm bag recover writes.
CHUNK_SIZE = 1024 * 1024


def open_mcap_writer(fh: Any, compression: str = "zstd", chunk_size: int = CHUNK_SIZE,
                     profile: str = "ros2", library: str = LIBRARY) -> Writer:
    """The one configuration of the mcap Writer for uwarm's bags (recorder and recovery alike):
    chunked, compressed per chunk, every index and the statistics; started (magic and Header)."""
    if compression not in COMPRESSIONS:
        raise BagError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
    writer = Writer(fh, chunk_size=int(chunk_size), compression=COMPRESSIONS[compression])
    writer.start(profile=profile, library=library)
    return writer


def rosbag2_metadata(
    topics: Sequence[tuple[str, str, Sequence[Mapping[str, Any]], str, int]],
    files: Sequence[Mapping[str, Any]],
    start_ns: int | None,
    end_ns: int | None,
    custom_data: Mapping[str, str] | None = None,
    ros_distro: str = ROS_DISTRO,
) -> dict[str, Any]:
    """``rosbag2_storage::BagMetadata`` (v9) as rosbag2's YAML encoder lays it out.

    ``topics``: (name, type, offered QoS profiles, type hash, message count); ``files``: one
    ``{path, starting_time, duration, message_count}`` per file, in order.
    """
    start = start_ns or 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": (end_ns - start) if end_ns is not None else 0},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(t[4] for t in topics),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": type_name,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": list(qos),
                    "type_description_hash": type_hash,
                },
                "message_count": count,
            }
            for name, type_name, qos, type_hash, count in topics
        ],
        # rosbag2's own (file/message) compression: none; MCAP chunk compression is separate.
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": [dict(f) for f in files],
        "custom_data": dict(custom_data or {}) or None,
        "ros_distro": ros_distro,
    }


def write_metadata_yaml(directory: str | os.PathLike[str], meta: Mapping[str, Any]) -> Path:
    """``<directory>/metadata.yaml`` for ``meta`` (:func:`rosbag2_metadata`), replaced atomically."""
    directory = Path(directory)
    tmp = directory / "metadata.yaml.tmp"
    tmp.write_text(dump_yaml({"rosbag2_bagfile_information": dict(meta)}), encoding="utf-8")
    return tmp.replace(directory / "metadata.yaml")


def split_file_name(base: str | os.PathLike[str], index: int) -> Path:
    """``<dir>/<run>.mcap`` -> ``<dir>/<run>_<index>.mcap`` (rosbag2's split file names)."""
    base = Path(base)
    return base.with_name(f"{base.stem}_{index}{base.suffix or '.mcap'}")


class BagWriter:
    """Writes one bag in the rosbag2 layout. Not thread-safe: call from one thread. Over 200 lines because
    a bag's files, channels, schemas, splits and metadata are one state, each write touching several.

    ``metadata_yaml=True`` also writes ``metadata.yaml`` beside the files on close (removing a
    stale one at open), which makes the directory a rosbag2 bag directory (``ros2 bag info DIR``,
    ``rosbags`` Reader on the directory).

    Splitting (rosbag2's ``max_bagfile_size``/``max_bagfile_duration``): with
    ``split_size_bytes`` or ``split_duration_ns`` > 0 the files are ``<stem>_0.mcap``,
    ``<stem>_1.mcap``, ... next to ``path``; a new file starts before a message that would go
    into a file already that large (bytes on disk, so up to one chunk over) or that long (log
    time since its first message).

    ``continues`` (a restarted recorder, :mod:`uwarm_tools.bag.parts`): the run's earlier files, left
    as they are; this writer's files take the run's next indices (``<stem>_<n>.mcap``, split or not),
    its first message is preceded by the gap's record (why: ``gap_reason``), and its metadata lists
    the earlier files first.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        compression: str = "zstd",
        chunk_size: int = CHUNK_SIZE,
        ros_distro: str = ROS_DISTRO,
        prefixes: Iterable[str | os.PathLike[str]] | None = None,
        metadata_yaml: bool = False,
        custom_data: Mapping[str, str] | None = None,
        split_size_bytes: int = 0,
        split_duration_ns: int = 0,
        continues: Earlier | None = None,
        gap_reason: str = "",
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        if split_size_bytes < 0 or split_duration_ns < 0:
            raise BagError("split_size_bytes and split_duration_ns must be >= 0 (0 = no split)")
        self.path = Path(path)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.ros_distro = ros_distro
        self.split_size_bytes = int(split_size_bytes)
        self.split_duration_ns = int(split_duration_ns)
        self._prefixes = list(prefixes) if prefixes is not None else None
        self._metadata_yaml = metadata_yaml
        self._custom_data = dict(custom_data or {})
        self._topics: dict[str, _Topic] = {}
        self._earlier = continues
        self._gap_reason = gap_reason
        self._first_index = continues.next_index if continues is not None else 0
        self._done: list[dict[str, Any]] = list(continues.files) if continues else []  # files already closed
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if metadata_yaml:
            # A stale metadata.yaml would describe another run if this one is killed.
            (self.path.parent / "metadata.yaml").unlink(missing_ok=True)
        self._file = self._open(self._first_index)

    @property
    def splitting(self) -> bool:
        return bool(self.split_size_bytes or self.split_duration_ns)

    @property
    def files(self) -> list[Path]:
        """Every file of the bag so far, the open one last."""
        return [self.path.parent / s["path"] for s in self._done] + [self._file.path]

    @property
    def current_path(self) -> Path:
        return self._file.path

    def _open(self, index: int) -> _File:
        path = split_file_name(self.path, index) if self.splitting or self._earlier is not None else self.path
        fh = open(path, "wb")  # noqa: SIM115 - lives until the file is rolled or closed
        writer = open_mcap_writer(fh, self.compression, self.chunk_size)
        fh.flush()  # a file killed before its first chunk still starts like an MCAP file
        f = _File(path, fh, writer)
        for topic in self._topics:  # every file is self-contained, as rosbag2's splits are
            self._register(f, topic)
        return f

    def _register(self, f: _File, topic: str) -> int:
        entry = self._topics[topic]
        schema_id = f.schemas.get(entry.type_name)
        if schema_id is None:
            schema_id = f.writer.register_schema(entry.type_name, entry.schema_encoding, entry.schema_text)
            f.schemas[entry.type_name] = schema_id
        channel_id = f.writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata={"offered_qos_profiles": qos_yaml(entry.qos), "topic_type_hash": entry.type_hash},
        )
        f.channels[topic] = channel_id
        return channel_id

    # -- topics and messages

    def add_topic(
        self,
        topic: str,
        type_name: str,
        qos: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
        type_hash: str = "",
    ) -> int:
        """Register ``topic`` (once); returns its channel id in the current file.

        ``qos`` describes what the publishers offered: one dict, a list (one per publisher), or
        None when unknown. A type without a .msg file gets an empty schema with encoding ""
        (rosbag2 writes "unknown", which rosbags refuses) and still records raw CDR.
        """
        self._check_open()
        type_name = msgdefs.normalize_type_name(type_name)
        if topic in self._topics:
            known = self._topics[topic]
            if known.type_name != type_name:
                raise BagError(f"topic {topic} already added with type {known.type_name}, not {type_name}")
            return self._file.channels[topic]
        profiles = [] if qos is None else [qos] if isinstance(qos, Mapping) else list(qos)
        profiles = [normalize_qos(p) for p in profiles]
        same_type = next((t for t in self._topics.values() if t.type_name == type_name), None)
        if same_type is not None:
            encoding, text = same_type.schema_encoding, same_type.schema_text
        else:
            try:
                encoding, text = "ros2msg", msgdefs.full_text(type_name, self._prefixes).encode()
            except msgdefs.MessageNotFoundError:
                encoding, text = "", b""
        self._topics[topic] = _Topic(type_name, profiles, type_hash, encoding, text)
        return self._register(self._file, topic)

    def write(
        self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one CDR-serialized message; ``publish_time_ns`` defaults to the log time."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"write to {topic}: add_topic() it first")
        if log_time_ns < 0:
            raise BagError(f"write to {topic}: negative log time {log_time_ns}")
        log_time_ns = int(log_time_ns)
        f = self._file
        if f.count and self.splitting and self._should_split(f, log_time_ns):
            f = self._roll()
        publish = log_time_ns if publish_time_ns is None else max(0, int(publish_time_ns))
        if self._earlier is not None and self._start_ns is None:
            self._note_gap(f, log_time_ns)
        f.writer.add_message(f.channels[topic], log_time_ns, bytes(cdr_bytes), publish)
        entry.count += 1
        f.count += 1
        f.start_ns = log_time_ns if f.start_ns is None else min(f.start_ns, log_time_ns)
        f.end_ns = log_time_ns if f.end_ns is None else max(f.end_ns, log_time_ns)
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)

    def _note_gap(self, f: _File, resumed_ns: int) -> None:
        """Before this part's first message: the gap since the earlier files' last (bag.parts)."""
        assert self._earlier is not None
        record = gap_record(self._earlier, self._gap_reason, resumed_ns)
        f.writer.add_metadata(GAP_RECORD, record)
        self._custom_data[GAP_CUSTOM_DATA] = gap_json(record)

    def _should_split(self, f: _File, log_time_ns: int) -> bool:
        if self.split_duration_ns and f.start_ns is not None and log_time_ns - f.start_ns >= self.split_duration_ns:
            return True
        return bool(self.split_size_bytes) and f.fh.tell() >= self.split_size_bytes

    def _roll(self) -> _File:
        """Close the current file (complete, with its own rosbag2 record) and open the next."""
        index = self._file_index + 1
        self._finish_file(self._file)
        self._done.append(self._file.stats())
        self._file = self._open(index)
        return self._file

    @property
    def _file_index(self) -> int:
        return self._first_index + len(self._done) - (len(self._earlier.files) if self._earlier else 0)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far (all files)."""
        return {t: e.count for t, e in self._topics.items()}

    @property
    def closed(self) -> bool:
        return self._closed

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of the rosbag2 metadata (strings only, as rosbag2's map)."""
        self._custom_data[str(key)] = str(value)

    def flush(self, fsync: bool = True) -> None:
        """Close the open chunk, push the bytes to the OS and (by default) to the disk.

        After this returns, a crash of the process (or of the machine, with fsync) loses
        nothing written before: the reader reads every complete chunk of a truncated file.
        """
        self._check_open()
        self._file.writer.flush()  # finalizes the chunk in progress (mcap >= 1.2)
        if fsync:
            os.fsync(self._file.fh.fileno())

    # -- metadata and close

    def bag_metadata(self) -> dict[str, Any]:
        """``rosbag2_storage::BagMetadata`` (v9) of the bag so far (:func:`rosbag2_metadata`)."""
        topics = {topic: (e.type_name, e.qos, e.type_hash, e.count) for topic, e in self._topics.items()}
        start, end = self._start_ns, self._end_ns
        if self._earlier is not None:  # the whole run: the earlier files' topics and span too
            for topic, (type_name, qos, type_hash, count) in self._earlier.topics.items():
                mine = topics.get(topic)
                topics[topic] = (type_name, qos, type_hash, count) if mine is None else (*mine[:3], mine[3] + count)
            if self._earlier.start_ns is not None:
                start = self._earlier.start_ns if start is None else min(start, self._earlier.start_ns)
                end = self._earlier.end_ns if end is None else end
        return rosbag2_metadata([(t, *v) for t, v in topics.items()], [*self._done, self._file.stats()], start, end,
                                self._custom_data, self.ros_distro)

    def _finish_file(self, f: _File) -> None:
        try:
            # Like rosbag2's update_metadata at each split: the bag as far as it goes.
            f.writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(self.bag_metadata())})
            f.writer.finish()
            f.fh.flush()
            os.fsync(f.fh.fileno())  # the recorder's whole point is a complete file on disk
        finally:
            f.fh.close()

    def close(self) -> None:
        """Write the rosbag2 metadata record, the summary and the footer; idempotent."""
        if self._closed:
            return
        self._closed = True
        meta = self.bag_metadata()
        self._finish_file(self._file)
        if self._metadata_yaml:
            write_metadata_yaml(self.path.parent, meta)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: bag already closed")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
