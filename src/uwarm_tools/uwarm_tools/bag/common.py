"""The bag layout's constants, errors and message tuples, shared by the writer and the reader.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, NamedTuple

from mcap.opcode import Opcode
from mcap.records import Channel, Schema
from mcap.writer import CompressionType

ROS_DISTRO = "jazzy"
METADATA_VERSION = 9  # rosbag2 Jazzy
MCAP_MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "uwarm_tools.bag (python mcap)"

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}

# rmw enum values (rmw/types.h, Jazzy) -> the names rmw_qos_*_policy_to_str gives (metadata v9).
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {
    0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic", 4: "unknown",
    5: "best_available",
}
POLICIES = {
    "history": _HISTORY,
    "reliability": _RELIABILITY,
    "durability": _DURABILITY,
    "liveliness": _LIVELINESS,
}
DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
# rmw_qos_profile_default, the profile rosbag2 assumes for missing fields.
QOS_DEFAULTS: dict[str, Any] = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": 0,
    "lifespan": 0,
    "liveliness": "system_default",
    "liveliness_lease_duration": 0,
    "avoid_ros_namespace_conventions": False,
}

OPCODE_NAMES = {int(op): op.name.title().replace("_", "") for op in Opcode}
SPLIT_NAME = re.compile(r"^(?P<stem>.+)_(?P<index>\d+)\.mcap$")


class BagError(Exception):
    """A bag could not be written or read (unknown topic, truncated or corrupt file, ...)."""


class BagDamageError(BagError):
    """A file is truncated or corrupt at ``offset``; what came before it was readable.

    ``resume_at`` is where a recovering read went on (after a corrupt chunk whose framing held);
    None when the file's readable part ends at ``offset``.
    """

    def __init__(self, path: Path, offset: int, kind: str, detail: str, resume_at: int | None = None) -> None:
        self.path = path
        self.offset = offset
        self.kind = kind  # "truncated" or "corrupt"
        self.detail = detail
        self.resume_at = resume_at
        super().__init__(f"{path}: {detail}")


class BagMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    message: Any  # mcap_ros2 decoded message (SimpleNamespace tree)


class RawMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    channel: Channel
    schema: Schema | None
