"""QoS profiles as rosbag2 writes them into a channel's metadata (the offered_qos_profiles YAML).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from .common import DURATIONS, POLICIES, QOS_DEFAULTS, BagError


def _duration(value: Any, key: str) -> dict[str, int]:
    if isinstance(value, Mapping):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise BagError(f"QoS {key}: want nanoseconds or {{sec, nsec}}, got {value!r}")
    ns = int(value) if isinstance(value, int) else round(value * 1e9)  # float = seconds
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def normalize_qos(qos: Mapping[str, Any]) -> dict[str, Any]:
    """A full rosbag2 v9 QoS map from a partial description.

    Policies may be given as v9 names (``"best_effort"``), upper-case enum names, or rmw enum
    integers; durations as ``{sec, nsec}``, integer nanoseconds or float seconds.
    """
    unknown = set(qos) - set(QOS_DEFAULTS)
    if unknown:
        raise BagError(f"unknown QoS keys: {sorted(unknown)}")
    merged = {**QOS_DEFAULTS, **qos}
    out: dict[str, Any] = {}
    for key in QOS_DEFAULTS:  # rosbag2's key order
        value = merged[key]
        if key in POLICIES:
            names = POLICIES[key]
            if isinstance(value, int) and not isinstance(value, bool):
                if value not in names:
                    raise BagError(f"QoS {key}: unknown enum value {value}")
                value = names[value]
            elif isinstance(value, str) and value.lower() in names.values():
                value = value.lower()
            else:
                raise BagError(f"QoS {key}: {value!r} is not one of {sorted(names.values())}")
        elif key in DURATIONS:
            value = _duration(value, key)
        elif key == "depth":
            value = int(value)
        else:
            value = bool(value)
        out[key] = value
    return out


class _Dumper(yaml.SafeDumper):
    """Indent sequences inside mappings, as yaml-cpp's emitter (rosbag2) does."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


def dump_yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


def qos_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (``serialize_rclcpp_qos_vector``)."""
    if not profiles:
        return "[]"  # what YAML::Dump gives for an empty sequence
    return dump_yaml([normalize_qos(p) for p in profiles]).rstrip("\n")


def parse_qos_yaml(text: str) -> list[dict[str, Any]]:
    """The profiles of an ``offered_qos_profiles`` string ([] if empty or unreadable)."""
    try:
        profiles = yaml.safe_load(text or "[]") or []
    except yaml.YAMLError:
        return []
    return [p for p in profiles if isinstance(p, dict)] if isinstance(profiles, list) else []
