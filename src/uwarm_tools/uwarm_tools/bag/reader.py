"""Reading bags record by record: the scanner that reads up to damage and recovers past it, the
raw and decoded message iterators, and the bag's files in order.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from io import BytesIO
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema

from .common import MCAP_MAGIC, OPCODE_NAMES, SPLIT_NAME, BagDamageError, BagError, BagMessage, RawMessage

_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, uncompressed crc, len(compression)
MSG_OP = int(Opcode.MESSAGE)
_SCHEMA_OP = int(Opcode.SCHEMA)
_CHANNEL_OP = int(Opcode.CHANNEL)
_CHUNK_OP = int(Opcode.CHUNK)
_FOOTER_OP = int(Opcode.FOOTER)

Progress = Callable[[int], None]  # called with the number of bytes just consumed


def _op_name(opcode: int) -> str:
    return OPCODE_NAMES.get(opcode, f"unknown(0x{opcode:02x})")


def _parse(opcode: int, body: bytes | memoryview) -> Any:
    stream = ReadDataStream(BytesIO(body))
    if opcode == Opcode.HEADER:
        return Header.read(stream)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    if opcode == Opcode.FOOTER:
        return Footer.read(stream)
    if opcode == Opcode.ATTACHMENT:
        return Attachment.read(stream)  # kept by recovery; the message iterators pass over it
    return None  # indexes, statistics, DataEnd: not needed to read messages


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression == "":
        return data
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_records(body: bytes) -> list[tuple[int, Any]]:
    """The (opcode, record) pairs inside a Chunk body, CRC checked; messages as tuples.

    Raises on any inconsistency, so the caller can name the chunk as corrupt: nothing of a
    damaged chunk is yielded (its CRC covers all of it).
    """
    _start, _end, size, crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
    pos = _CHUNK_HEAD.size
    compression = bytes(body[pos:pos + clen]).decode()
    pos += clen
    (rlen,) = struct.unpack_from("<Q", body, pos)
    pos += 8
    if pos + rlen != len(body):
        raise ValueError(f"chunk records declare {rlen} bytes, the record holds {len(body) - pos}")
    data = _decompress(compression, bytes(body[pos:]), size)
    if len(data) != size:
        raise ValueError(f"chunk decompresses to {len(data)} bytes, not the declared {size}")
    if crc and zlib.crc32(data) != crc:
        raise ValueError(f"chunk CRC mismatch (stored {crc:#010x}, computed {zlib.crc32(data):#010x})")
    out: list[tuple[int, Any]] = []
    pos, end = 0, len(data)
    head, msg = _RECORD_HEAD, _MESSAGE_HEAD
    while pos < end:
        opcode, length = head.unpack_from(data, pos)
        start = pos + 9
        pos = start + length
        if pos > end:
            raise ValueError(f"{_op_name(opcode)} record inside the chunk overruns it")
        if opcode == MSG_OP:
            channel_id, seq, log_time, publish_time = msg.unpack_from(data, start)
            out.append((MSG_OP, (channel_id, log_time, publish_time, data[start + 22:pos], seq)))
        elif opcode in (_SCHEMA_OP, _CHANNEL_OP):
            out.append((opcode, _parse(opcode, data[start:pos])))
    return out


def scan_records(
    path: Path, recover: bool, damage: list[BagDamageError] | None, progress: Progress | None
) -> Iterator[tuple[int, int, Any]]:
    """(byte offset, opcode, record) in file order; messages as (channel, log, publish, data, sequence).

    Records inside a chunk carry the chunk's offset. Damage raises :class:`BagDamageError`
    naming the offset, or with ``recover`` is appended to ``damage``: a chunk whose framing
    holds is skipped, anything else (truncation, a bad record header) ends the file there.
    """
    if not path.is_file():
        raise BagError(f"{path}: no such file")
    size = path.stat().st_size

    def hurt(offset: int, kind: str, detail: str, resume_at: int | None = None) -> bool:
        """Raise, or note and tell the caller to go on (recover)."""
        err = BagDamageError(path, offset, kind, detail, resume_at)
        if not recover:
            raise err
        if damage is not None:
            damage.append(err)
        return True

    with open(path, "rb") as f:
        magic = f.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            if MCAP_MAGIC.startswith(magic):  # empty or cut inside the magic: killed at once
                hurt(len(magic), "truncated", f"truncated: the file ends at byte offset {len(magic)}, "
                     "inside the MCAP magic (no data was written)")
                return
            raise BagError(f"{path}: not an MCAP file (bad magic at byte offset 0)")
        if progress:
            progress(len(MCAP_MAGIC))
        last_ok = len(MCAP_MAGIC)
        while True:
            offset = f.tell()
            if offset >= size:
                hurt(offset, "truncated",
                     f"truncated: file ends at byte offset {offset} without a Footer record "
                     f"(last complete record ends at {last_ok}; was the recorder killed before closing?)")
                return
            head = f.read(9)
            if len(head) < 9:
                hurt(offset, "truncated", f"truncated: partial record header at byte offset {offset}")
                return
            opcode, length = _RECORD_HEAD.unpack(head)
            name = _op_name(opcode)
            remaining = size - offset - 9
            if length > remaining:
                hurt(offset, "truncated",
                     f"truncated {name} record at byte offset {offset}: it declares {length} bytes, "
                     f"only {remaining} remain (data before byte offset {offset} is intact)")
                return
            body = f.read(length)
            if progress:
                progress(9 + length)
            try:
                if opcode == _CHUNK_OP:
                    inner: list[tuple[int, Any]] | None = _chunk_records(body)
                    record = None
                elif opcode == MSG_OP:
                    channel_id, seq, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
                    inner, record = None, (channel_id, log_time, publish_time, body[22:], seq)
                else:
                    inner, record = None, _parse(opcode, body)
            except Exception as exc:  # zstd/lz4/CRC/struct/EOF errors all mean a damaged record
                hurt(offset, "corrupt", f"corrupt {name} record at byte offset {offset}: {exc!r}",
                     f.tell() if opcode == _CHUNK_OP else None)
                if opcode == _CHUNK_OP:
                    last_ok = f.tell()
                    continue  # its length was consistent: what follows may be fine
                return
            last_ok = f.tell()
            if inner is not None:
                for op, rec in inner:
                    yield offset, op, rec
            elif record is not None:
                yield offset, opcode, record
            if opcode == _FOOTER_OP:
                end = f.tell()
                if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    hurt(end, "truncated", f"truncated: no closing magic at byte offset {end}, "
                         f"after the Footer record at byte offset {offset}")
                elif progress:
                    progress(len(MCAP_MAGIC))
                return


def chunk_compressions(path: str | os.PathLike[str]) -> dict[str, int]:
    """Chunks per compression (``""`` is none) in one file's data section, from the record heads.

    Seeks past each record instead of reading it, so it costs one small read per record; it stops
    quietly at the first record that does not fit the file (the scanner names that damage).
    """
    counts: dict[str, int] = {}
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return counts
        offset = len(MCAP_MAGIC)
        while offset + 9 <= size:
            opcode, length = _RECORD_HEAD.unpack(f.read(9))
            if opcode == _FOOTER_OP or offset + 9 + length > size:
                break
            if opcode == _CHUNK_OP and length >= _CHUNK_HEAD.size:
                head = f.read(_CHUNK_HEAD.size)
                clen = _CHUNK_HEAD.unpack(head)[4]
                name = f.read(min(clen, 64)).decode(errors="replace")
                counts[name] = counts.get(name, 0) + 1
            offset += 9 + length
            f.seek(offset)
    return counts


def bag_files(path: str | os.PathLike[str]) -> list[Path]:
    """The .mcap files of a bag: the file itself, or a bag directory's files in order.

    A directory lists them in its metadata.yaml (rosbag2's relative_file_paths); without one
    (a killed recorder never wrote it) it holds ``<run>.mcap`` or ``<run>_<i>.mcap`` files,
    taken in index order.
    """
    path = Path(path)
    if path.is_file() or not path.exists():
        if not path.exists():
            raise BagError(f"{path}: no such file or bag directory")
        return [path]
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = (yaml.safe_load(meta.read_text(encoding="utf-8")) or {}).get("rosbag2_bagfile_information", {})
            files = [path / p for p in info.get("relative_file_paths", [])]
        except (yaml.YAMLError, AttributeError):
            files = []
        if files and all(f.is_file() for f in files):
            return files
    found = [p for p in path.glob("*.mcap") if p.is_file()]
    if not found:
        raise BagError(f"{path}: no .mcap files in this directory")

    def key(p: Path) -> tuple[str, int, str]:
        m = SPLIT_NAME.match(p.name)
        return (m.group("stem"), int(m.group("index")), p.name) if m else (p.stem, -1, p.name)

    return sorted(found, key=key)


def bag_size(path: str | os.PathLike[str]) -> int:
    """Bytes in all files of the bag (for progress bars)."""
    return sum(p.stat().st_size for p in bag_files(path))


def iter_records(
    path: str | os.PathLike[str], recover: bool = False, damage: list[BagDamageError] | None = None
) -> Iterator[tuple[int, Any]]:
    """(byte offset, record) for each Header/Schema/Channel/Message/Metadata/Attachment/Footer of one file.

    Records inside a chunk are given the chunk's offset. Raises :class:`BagDamageError` naming
    the offset and record kind when the file is truncated or a record does not parse (after
    yielding everything before), or with ``recover`` notes it in ``damage``.
    """
    for offset, opcode, rec in scan_records(Path(path), recover, damage, None):
        if opcode == MSG_OP:
            channel_id, log_time, publish_time, data, seq = rec
            yield offset, Message(channel_id=channel_id, log_time=log_time, data=data,
                                  publish_time=publish_time, sequence=seq)
        else:
            yield offset, rec


def iter_raw(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    recover: bool = False,
    damage: list[BagDamageError] | None = None,
    progress: Progress | None = None,
    metadata: list[tuple[Path, Metadata]] | None = None,
) -> Iterator[RawMessage]:
    """Undecoded messages in file order (the recorder writes them in arrival order).

    ``path`` is a .mcap file or a bag directory (split files are read in order). Damage raises
    :class:`BagDamageError` after every message before it was yielded; ``recover=True`` goes on
    (see :func:`scan_records`) and appends the errors to ``damage`` instead. ``metadata`` receives each
    file's Metadata records as they come (a recording gap's, the rosbag2 one), read in the same pass.
    """
    wanted = set(topics) if topics is not None else None
    for file in bag_files(path):
        schemas: dict[int, Schema] = {}
        channels: dict[int, tuple[Channel, Schema | None, str, bool]] = {}
        for offset, opcode, rec in scan_records(file, recover, damage, progress):
            if opcode == MSG_OP:
                entry = channels.get(rec[0])
                if entry is None:
                    err = BagDamageError(file, offset, "corrupt",
                                         f"message at byte offset {offset}: unknown channel {rec[0]}")
                    if not recover:
                        raise err
                    if damage is not None:
                        damage.append(err)
                    break
                channel, schema, type_name, keep = entry
                if keep:
                    yield RawMessage(channel.topic, type_name, rec[1], rec[2], rec[3], channel, schema)
            elif opcode == _SCHEMA_OP:
                schemas[rec.id] = rec
            elif opcode == _CHANNEL_OP:
                schema = schemas.get(rec.schema_id)
                keep = wanted is None or rec.topic in wanted
                channels[rec.id] = (rec, schema, schema.name if schema is not None else "", keep)
            elif metadata is not None and isinstance(rec, Metadata):
                metadata.append((file, rec))


class MessageDecoder:
    """Decodes :class:`RawMessage` s with ``mcap_ros2``'s dynamic decoder (schema text only, no ROS)."""

    def __init__(self) -> None:
        from mcap_ros2.decoder import DecoderFactory  # only readers need it

        self._factory = DecoderFactory()
        # Keyed by the Channel object: ids restart in every file of a split bag.
        self._decoders: dict[int, tuple[Channel, Any]] = {}

    def __call__(self, raw: RawMessage, path: str | os.PathLike[str] = "") -> Any:
        cached = self._decoders.get(id(raw.channel))
        if cached is None or cached[0] is not raw.channel:
            try:
                decode = self._factory.decoder_for(raw.channel.message_encoding, raw.schema)
            except Exception as exc:
                raise BagError(
                    f"{path}: cannot build a decoder for {raw.topic} ({raw.type_name}): {exc}"
                ) from exc
            if decode is None:
                enc = raw.schema.encoding if raw.schema is not None else "(no schema)"
                raise BagError(
                    f"{path}: cannot decode {raw.topic} ({raw.type_name or 'unknown type'}): "
                    f"message encoding {raw.channel.message_encoding!r}, schema encoding {enc!r}; "
                    "need cdr + ros2msg"
                )
            cached = (raw.channel, decode)
            self._decoders[id(raw.channel)] = cached
        try:
            return cached[1](raw.data)
        except Exception as exc:
            raise BagError(
                f"{path}: cannot decode a {raw.type_name} message on {raw.topic} "
                f"at log time {raw.log_time_ns}: {exc!r}"
            ) from exc


def read_messages(
    path: str | os.PathLike[str],
    topics: Iterable[str] | None = None,
    *,
    recover: bool = False,
    damage: list[BagDamageError] | None = None,
) -> Iterator[BagMessage]:
    """Decoded messages ``(topic, type_name, log_time_ns, message)`` in file order.

    A topic whose schema is not ``ros2msg`` raises :class:`BagError` when it is read; filter it
    out with ``topics``. Truncation/corruption raises :class:`BagDamageError` naming offset and
    record after the messages before the damage were yielded (``recover``: see :func:`iter_raw`).
    """
    decode = MessageDecoder()
    for raw in iter_raw(path, topics, recover=recover, damage=damage):
        yield BagMessage(raw.topic, raw.type_name, raw.log_time_ns, decode(raw, path))
