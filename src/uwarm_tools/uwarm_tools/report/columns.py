"""One topic's messages from a bag as columns: decoded (the fast CDR codec, else mcap_ros2 message by
message), deduplicated by header stamp (first wins) and sorted by it; per-joint arrays as matrices
in a given joint order. What ``uwarm_tools.report.runs`` builds a run from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..bag import BagError, MessageDecoder, RawMessage, cdr


class ReportError(Exception):
    """The bags cannot give a report (missing file, topic or overlap, unwritable output)."""


@dataclass
class Columns:
    """One topic's messages as columns, deduplicated by header stamp (first wins), by stamp."""

    stamp_ns: np.ndarray  # int64
    values: dict[str, Any]  # key -> per-row values (see uwarm_tools.bag.cdr.FlatCodec.decode_many)
    duplicates: int = 0

    def __len__(self) -> int:
        return len(self.stamp_ns)


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """An mcap_ros2 message as the flat dict uwarm_tools.bag.cdr gives (the fallback path)."""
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
            out.update(flatten(value, key + "."))
        elif isinstance(value, str | bytes | int | float | bool):
            out[key] = value
        elif value and isinstance(value[0], str):
            out[key] = list(value)
        else:
            out[key] = tuple(value)
    return out


def decode_topic(raws: list[RawMessage], bag: Path) -> dict[str, Any]:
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
        rows = [flatten(decode(r, bag)) for r in raws]
    except BagError as exc:
        raise ReportError(str(exc)) from exc
    keys = list(rows[0])
    return {k: [row.get(k) for row in rows] for k in keys}


def topic_columns(raws: list[RawMessage], bag: Path) -> Columns | None:
    if not raws:
        return None
    values = decode_topic(raws, bag)
    stamps = np.asarray(values.get("header.stamp", [r.log_time_ns for r in raws]), dtype=np.int64)
    unique, first_index = np.unique(stamps, return_index=True)  # sorted; first occurrence of each
    dup = len(stamps) - len(unique)
    if dup == 0 and np.all(np.diff(stamps) > 0):
        return Columns(stamps, values, 0)
    picked = {}
    for key, col in values.items():
        picked[key] = col[first_index] if isinstance(col, np.ndarray) else [col[i] for i in first_index]
    return Columns(unique, picked, dup)


def joint_matrix(col: Columns, key: str, joints: list[str]) -> np.ndarray:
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


def joint_names(*cols: Columns | None) -> list[str]:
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
