"""Fast CDR decoding of flat ROS 2 messages into plain Python values (no ROS, no object tree).

Why hand-written: ``mcap_ros2``'s dynamic decoder builds a namespace tree per message, tens of
microseconds for an AdrcState. An hour at the rig's rates is ~430 000 messages, and the report
must take <= 10 s, so the report reads the types it knows straight from the CDR bytes. The
decoder is compiled from the ``ros2msg`` schema text stored in the bag (so a field added to a
message, e.g. ``total_disturbance``, is picked up without code changes) and covers "flat"
messages: primitive scalars, strings, primitive arrays and sequences, string arrays, and the
nested ``std_msgs/Header``, ``builtin_interfaces/Time`` and ``builtin_interfaces/Duration``.
For anything else :func:`compile_decoder` returns None and the caller uses ``mcap_ros2``.
tests/test_cdr.py checks it against ``mcap_ros2`` field for field.

Wire format (OMG CDR / XCDR1, what rmw_fastrtps writes for Jazzy): a 4-byte encapsulation header
(``00 01`` little endian, ``00 00`` big endian), then fields in order, each primitive aligned to
its own size relative to the end of that header; strings are a uint32 length (with the NUL) and
bytes; sequences a uint32 count, then the elements.

Values: scalars as int/float/bool, strings as str, numeric arrays as tuples, ``uint8``/``byte``
arrays as bytes, string arrays as lists; a Header gives ``<name>.stamp`` (int ns) and
``<name>.frame_id``, a Time or Duration field an int of nanoseconds.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from typing import Any

_PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "int8": ("b", 1), "uint8": ("B", 1),
    "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4),
    "int64": ("q", 8), "uint64": ("Q", 8), "float32": ("f", 4), "float64": ("d", 8),
}
_TIME_TYPES = {"builtin_interfaces/Time", "builtin_interfaces/msg/Time",
               "builtin_interfaces/Duration", "builtin_interfaces/msg/Duration"}
_HEADER_TYPES = {"std_msgs/Header", "std_msgs/msg/Header", "Header"}
_SEPARATOR_RE = re.compile(r"\n={80}\nMSG: ")
_FIELD_RE = re.compile(r"^(?P<base>[A-Za-z0-9_/]+)(?P<bound><=\d+)?(?P<array>\[(?P<size><=)?(?P<n>\d*)\])?\s+"
                       r"(?P<name>[A-Za-z][A-Za-z0-9_]*)(?P<rest>.*)$")

# op kinds
_SCALAR, _STRING, _SEQ, _FIXED, _STRSEQ, _STRFIXED, _TIME = range(7)


class UnsupportedTypeError(Exception):
    """The message is not flat enough for the fast path."""


def _fields(text: str) -> list[tuple[str, str, bool, int | None]]:
    """(base type, name, is array, fixed length or None) of a .msg text, constants skipped."""
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD_RE.match(line)
        if not m:
            raise UnsupportedTypeError(f"cannot parse field line {raw!r}")
        if m.group("rest").lstrip().startswith("="):
            continue  # a constant: not on the wire
        if "=" in m.group("name"):
            continue
        array = m.group("array") is not None
        fixed = int(m.group("n")) if array and m.group("n") and not m.group("size") else None
        out.append((m.group("base"), m.group("name"), array, fixed))
    return out


def _compile(text: str) -> list[tuple[int, str, str, int, int | None]]:
    """Ops (kind, key, struct char, size, fixed count) for the top-level message text."""
    ops: list[tuple[int, str, str, int, int | None]] = []
    for base, name, array, fixed in _fields(text):
        if base in _PRIMITIVES:
            char, size = _PRIMITIVES[base]
            if not array:
                ops.append((_SCALAR, name, char, size, None))
            else:
                ops.append((_FIXED if fixed is not None else _SEQ, name, char, size, fixed))
        elif base == "string":
            if not array:
                ops.append((_STRING, name, "", 0, None))
            else:
                ops.append((_STRFIXED if fixed is not None else _STRSEQ, name, "", 0, fixed))
        elif base in _HEADER_TYPES and not array:
            ops.append((_TIME, f"{name}.stamp", "", 0, None))
            ops.append((_STRING, f"{name}.frame_id", "", 0, None))
        elif base in _TIME_TYPES and not array:
            ops.append((_TIME, name, "", 0, None))
        else:
            raise UnsupportedTypeError(f"field {name} of type {base}{'[]' if array else ''}")
    return ops


class FlatCodec:
    """Decoder for one flat message type (see the module docstring); build with :func:`compile_codec`."""

    def __init__(self, ops: list[tuple[int, str, str, int, int | None]]) -> None:
        self.ops = ops
        self.keys = [op[1] for op in ops]
        self._formats: dict[tuple[str, str, int], struct.Struct] = {}

    def decode(self, data: bytes) -> dict[str, Any]:
        """One message's fields (``ValueError`` if the bytes do not fit the schema)."""
        return self._walk(data, None)

    __call__ = decode

    def _walk(self, data: bytes, spans: list[tuple[str, str, int, int]] | None) -> dict[str, Any]:
        """Decode; with ``spans``, also note where each numeric value lies: (key, char, start, count).

        Offsets in ``spans`` are absolute (from byte 0 of ``data``); a Time is noted as char "T"."""
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError(f"not plain CDR (encapsulation {bytes(data[:2]).hex()})")
        e = "<" if data[1] == 1 else ">"
        u32 = struct.Struct(e + "I")
        formats = self._formats
        out: dict[str, Any] = {}
        o = 0  # offset from the end of the encapsulation header: what alignment counts from
        n_bytes = len(data) - 4
        try:
            for kind, key, char, size, fixed in self.ops:
                if kind == _SCALAR:
                    o = (o + size - 1) & -size
                    (out[key],) = struct.unpack_from(e + char, data, o + 4)
                    if spans is not None:
                        spans.append((key, char, o + 4, 1))
                    o += size
                elif kind == _STRING:
                    o = (o + 3) & -4
                    (n,) = u32.unpack_from(data, o + 4)
                    if o + 4 + n > n_bytes:
                        raise ValueError(f"string {key} overruns the message")
                    out[key] = bytes(data[o + 8:o + 7 + n]).decode() if n else ""
                    o += 4 + n
                elif kind == _TIME:
                    o = (o + 3) & -4
                    sec, nsec = struct.unpack_from(e + "iI", data, o + 4)
                    out[key] = sec * 1_000_000_000 + nsec
                    if spans is not None:
                        spans.append((key, "T", o + 4, 1))
                    o += 8
                elif kind in (_SEQ, _FIXED):
                    if kind == _SEQ:
                        o = (o + 3) & -4
                        (n,) = u32.unpack_from(data, o + 4)
                        o += 4
                    else:
                        n = fixed or 0
                    if n:
                        o = (o + size - 1) & -size
                        if o + n * size > n_bytes:
                            raise ValueError(f"array {key} of {n} overruns the message")
                        if char == "B":
                            out[key] = bytes(data[o + 4:o + 4 + n])
                        else:
                            fmt = formats.get((e, char, n))
                            if fmt is None:
                                fmt = formats[(e, char, n)] = struct.Struct(f"{e}{n}{char}")
                            out[key] = fmt.unpack_from(data, o + 4)
                            if spans is not None:
                                spans.append((key, char, o + 4, n))
                        o += n * size
                    else:
                        out[key] = b"" if char == "B" else ()
                else:  # string arrays
                    if kind == _STRSEQ:
                        o = (o + 3) & -4
                        (count,) = u32.unpack_from(data, o + 4)
                        o += 4
                    else:
                        count = fixed or 0
                    items = []
                    for _ in range(count):
                        o = (o + 3) & -4
                        (n,) = u32.unpack_from(data, o + 4)
                        if o + 4 + n > n_bytes:
                            raise ValueError(f"string in {key} overruns the message")
                        items.append(bytes(data[o + 8:o + 7 + n]).decode() if n else "")
                        o += 4 + n
                    out[key] = items
        except struct.error as exc:
            raise ValueError(f"message too short: {exc}") from exc
        except UnicodeDecodeError as exc:
            raise ValueError(f"bad string: {exc}") from exc
        return out

    def decode_many(self, datas: list[bytes]) -> dict[str, Any]:
        """All messages at once, as columns: ``{key: values}`` with one entry per message.

        Numeric scalars and Times become 1-D numpy arrays, numeric arrays of one length a 2-D
        array (messages x elements); strings, string arrays, bytes and ragged arrays stay lists.
        Why: a topic's messages almost always share one layout (same joint names, same array
        lengths), and then every value sits at the same byte offset in every message, so whole
        columns are cut from one uint8 matrix instead of parsing message by message. A message
        whose non-numeric bytes (lengths, strings, padding) differ from the first one's is
        decoded on its own; the result is the same either way.
        """
        import numpy as np

        n_rows = len(datas)
        if n_rows == 0:
            return {k: [] for k in self.keys}
        spans: list[tuple[str, str, int, int]] = []
        first = self._walk(datas[0], spans)
        length = len(datas[0])
        numeric = np.zeros(length, dtype=bool)
        for _key, char, start, count in spans:
            width = 8 if char == "T" else struct.calcsize(char) * count
            numeric[start:start + width] = True
        structure = np.flatnonzero(~numeric)
        same_len = [i for i, d in enumerate(datas) if len(d) == length]
        fast = np.zeros(n_rows, dtype=bool)
        mat = None
        if len(same_len) == n_rows:
            mat = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(n_rows, length)
            fast[:] = (mat[:, structure] == mat[0, structure]).all(axis=1)
        elif same_len:
            sub = np.frombuffer(b"".join(datas[i] for i in same_len), dtype=np.uint8).reshape(-1, length)
            ok = (sub[:, structure] == sub[0, structure]).all(axis=1)
            fast[np.asarray(same_len)[ok]] = True
            mat = np.zeros((n_rows, length), dtype=np.uint8)
            mat[np.asarray(same_len)] = sub
        slow = {int(i): self._walk(datas[int(i)], None) for i in np.flatnonzero(~fast)}

        e = "<" if datas[0][1] == 1 else ">"
        out: dict[str, Any] = {}
        numeric_keys = {s[0] for s in spans}
        for key, char, start, count in spans:
            assert mat is not None
            if char == "T":
                sec = np.ascontiguousarray(mat[:, start:start + 4]).view(e + "i4")[:, 0].astype(np.int64)
                nsec = np.ascontiguousarray(mat[:, start + 4:start + 8]).view(e + "u4")[:, 0].astype(np.int64)
                col: Any = sec * 1_000_000_000 + nsec
            else:
                width = struct.calcsize(char) * count
                dtype = np.dtype(char).newbyteorder(e)
                col = np.ascontiguousarray(mat[:, start:start + width]).view(dtype).astype(np.dtype(char))
                if count == 1 and not isinstance(first[key], tuple):
                    col = col[:, 0]
            out[key] = self._merge(col, key, slow, first[key])
        for key in self.keys:
            if key in numeric_keys:
                continue
            # Non-numeric values are part of the structure: equal to the first message's in fast rows.
            out[key] = [slow[i][key] if i in slow else first[key] for i in range(n_rows)]
        return out

    @staticmethod
    def _merge(col: Any, key: str, slow: dict[int, dict[str, Any]], proto: Any) -> Any:
        """Put the one-by-one decoded rows into a column (a list if their shapes differ)."""
        import numpy as np

        if not slow:
            return col
        rows = list(col)
        for i, values in slow.items():
            rows[i] = values[key]
        if isinstance(proto, tuple):
            widths = {len(r) for r in rows}
            if len(widths) == 1:
                return np.array(rows, dtype=col.dtype).reshape(len(rows), widths.pop())
            return [tuple(r) for r in rows]
        return np.array(rows, dtype=col.dtype)


def compile_codec(schema_text: str | bytes) -> FlatCodec | None:
    """The codec for messages of this ``ros2msg`` schema text, or None if the type is not flat."""
    text = schema_text.decode() if isinstance(schema_text, bytes) else schema_text
    top = _SEPARATOR_RE.split(text, maxsplit=1)[0]
    try:
        return FlatCodec(_compile(top))
    except UnsupportedTypeError:
        return None


def compile_decoder(schema_text: str | bytes) -> Callable[[bytes], dict[str, Any]] | None:
    """A one-message decoder for this schema, or None if it is not flat."""
    codec = compile_codec(schema_text)
    return codec.decode if codec is not None else None


__all__ = ["FlatCodec", "UnsupportedTypeError", "compile_codec", "compile_decoder"]


def header_stamp_ns(data: bytes) -> int | None:
    """Header stamp of a CDR message whose first field is a Header (None if unset/unknown)."""
    # Encapsulation: 0x0000 CDR big endian, 0x0001 CDR little endian; then int32 sec, uint32 nsec.
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    if sec < 0 or (sec == 0 and nsec == 0) or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec
