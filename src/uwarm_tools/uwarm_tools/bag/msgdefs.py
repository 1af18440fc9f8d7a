"""Complete ``ros2msg`` message definitions, as rosbag2 stores them in MCAP schemas.

Pure Python (no rclpy): the .msg files are looked up through AMENT_PREFIX_PATH as
``<prefix>/share/<pkg>/msg/<Type>.msg``, the same place ament_index/rosbag2 look.

Format (rosbag2 ``LocalMessageDefinitionSource::get_full_text`` and
rosbag2/docs/message_definition_encoding.md): the top-level .msg text verbatim, then each
dependency once, depth first, dependencies of one message in sorted order, each preceded by
``"\\n" + "=" * 80 + "\\n" + "MSG: <pkg>/<Type>\\n"``.
"""

from __future__ import annotations

import importlib
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

SEPARATOR = "=" * 80

# wstring is builtin too (rosbag2's regex misses it and falls back to IDL; we don't need to).
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)

_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:(msg)/)?({_NAME})$")
# A field/constant line starts with its type: "pkg/Type[3] name", "string<=10 name", "int8 C=1".
_FIELD_TYPE_RE = re.compile(r"^([A-Za-z0-9_/]+)(?:<=\d+)?(?:\[[^\]]*\])?(?=\s)")


class MsgDefError(Exception):
    """A message definition could not be produced."""


class InvalidTypeNameError(MsgDefError, ValueError):
    """The type name is not of the form ``pkg/msg/Type`` or ``pkg/Type``."""


class MessageNotFoundError(MsgDefError, LookupError):
    """No .msg file for a type under any AMENT_PREFIX_PATH prefix."""

    def __init__(self, type_name: str, searched: Sequence[Path], needed_by: str | None = None) -> None:
        self.type_name = type_name
        self.searched = list(searched)
        self.needed_by = needed_by
        where = ", ".join(str(p) for p in self.searched) or "(AMENT_PREFIX_PATH is empty)"
        via = f" (needed by {needed_by})" if needed_by else ""
        super().__init__(f"no .msg definition for {type_name}{via}; looked in: {where}")


def split_type_name(type_name: str) -> tuple[str, str]:
    """``"pkg/msg/Type"`` or ``"pkg/Type"`` -> ``("pkg", "Type")``."""
    m = _TYPE_RE.match(type_name.strip())
    if not m:
        raise InvalidTypeNameError(f"not a message type name (want pkg/msg/Type or pkg/Type): {type_name!r}")
    return m.group(1), m.group(3)


def normalize_type_name(type_name: str) -> str:
    """The rosbag2/MCAP topic type form, ``pkg/msg/Type``."""
    pkg, name = split_type_name(type_name)
    return f"{pkg}/msg/{name}"


def ament_prefixes(prefixes: Iterable[str | os.PathLike[str]] | None = None) -> list[Path]:
    """The prefixes to search, in overlay order (first wins, like ament_index)."""
    if prefixes is None:
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return [Path(p) for p in prefixes]


def find_msg_file(
    type_name: str, prefixes: Iterable[str | os.PathLike[str]] | None = None, needed_by: str | None = None
) -> Path:
    """Path of the .msg file for ``type_name``; :class:`MessageNotFoundError` if none."""
    pkg, name = split_type_name(type_name)
    searched = ament_prefixes(prefixes)
    for prefix in searched:
        candidate = prefix / "share" / pkg / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    raise MessageNotFoundError(f"{pkg}/msg/{name}", searched, needed_by)


def dependencies(text: str, package: str) -> list[str]:
    """Non-builtin types a .msg text uses, sorted, named as rosbag2 names them.

    Relative names resolve in ``package``; a bare ``Header`` means std_msgs/Header (the ROS
    convention the brief asks for; rosidl itself would look in ``package``).
    """
    deps: set[str] = set()
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        m = _FIELD_TYPE_RE.match(line)
        if not m:
            continue
        base = m.group(1)
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            deps.add(base)
        elif base == "Header":
            deps.add("std_msgs/Header")
        else:
            deps.add(f"{package}/{base}")
    return sorted(deps)


def full_text(type_name: str, prefixes: Iterable[str | os.PathLike[str]] | None = None) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` (schema data of its MCAP schema)."""
    prefix_list = ament_prefixes(prefixes)
    root_pkg, root_name = split_type_name(type_name)
    seen: set[tuple[str, str]] = {(root_pkg, root_name)}

    def load(name: str, needed_by: str | None) -> tuple[str, str]:
        path = find_msg_file(name, prefix_list, needed_by)
        return path.read_text(encoding="utf-8"), split_type_name(name)[0]

    def append(name: str, needed_by: str | None, depth: int) -> str:
        if depth > 64:  # same guard as rosbag2's max recursion depth
            raise MsgDefError(f"definition of {type_name} nests deeper than 64 levels")
        text, pkg = load(name, needed_by)
        out = text
        for dep in dependencies(text, pkg):
            key = split_type_name(dep)
            if key in seen:
                continue
            seen.add(key)
            out += f"\n{SEPARATOR}\nMSG: {dep}\n" + append(dep, name, depth + 1)
        return out

    return append(type_name, None, 0)


__all__ = [
    "SEPARATOR",
    "InvalidTypeNameError",
    "MessageNotFoundError",
    "MsgDefError",
    "ament_prefixes",
    "dependencies",
    "find_msg_file",
    "full_text",
    "normalize_type_name",
    "split_type_name",
]


def import_message_class(type_name: str) -> type:
    """``"pkg/msg/Type"`` -> the Python class ``pkg.msg.Type``."""
    pkg, name = split_type_name(type_name)
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def starts_with_header(type_name: str) -> bool:
    """Whether the type's first field is a std_msgs/Header (so its stamp sits at CDR offset 4)."""
    try:
        text = find_msg_file(type_name).read_text(encoding="utf-8")
    except MsgDefError:
        return False
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) >= 2 and "=" in line:
            continue  # a constant, not a field
        return parts[0] in ("std_msgs/Header", "std_msgs/msg/Header", "Header")
    return False
