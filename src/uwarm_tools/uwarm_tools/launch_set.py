"""``uwarm launch PROFILE --set NODE.KEY=VALUE``: any declared parameter of any node of the graph.

A setting is checked against the node's declarations before anything starts: an unknown node or
key is refused with the close names, a value out of its range or choices with what is allowed
(the same ``Param.read`` the node runs at start). An accepted one becomes an inline parameter of
that node, the last of its params, so it wins over every file; the node publishes it on
/uwarm/run_config with the rest, which the bag records. A composed driver_node (``composed:
true``) hosts adrc_node's loop and takes its keys too.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import yaml
from uwarm_core.config import ConfigError

from .live import ros_value
from .profile import NodeSpec, Profile, ProfileError, declared_params, parameter_choices

FLAG = "--set"


def parse_setting(item: str) -> tuple[str, str, Any]:
    """``NODE.KEY=VALUE`` as (node, key, value); VALUE read as YAML (``[8, 3]``, ``0.5``, ``true``, text)."""
    target, sep, text = item.partition("=")
    node, dot, key = target.partition(".")
    if not sep or not dot or not node or not key:
        raise ProfileError(f"{FLAG} expects NODE.KEY=VALUE (e.g. driver_node.limits.torque=[8,3]), got {item!r}")
    try:
        value = yaml.safe_load(text) if text.strip() else text
    except yaml.YAMLError:
        value = text
    return node, key, value


def _declared_for(spec: NodeSpec, table: Mapping[tuple[str, str], Any]) -> dict[str, Any]:
    keys = {k: p for (exe, k), p in table.items() if exe == spec.executable}
    if spec.executable == "driver_node" and spec.parameters.get("composed") is True:
        keys.update({k: p for (exe, k), p in table.items() if exe == "adrc_node" and k not in keys})
    return keys


def check_setting(profile: Profile, node: str, key: str, value: Any,
                  table: Mapping[tuple[str, str], Any], choices: Mapping[tuple[str, str], tuple[str, ...]]) -> Any:
    """``value`` as the node will be given it, or a ProfileError naming what is wrong and what is allowed."""
    where = f"{FLAG} {node}.{key}"
    specs = {n.name: n for n in profile.nodes}
    if node not in specs:
        close = difflib.get_close_matches(node, specs, n=3, cutoff=0.5)
        raise ProfileError(f"{where}: profile '{profile.name}' has no node {node!r}"
                           + (f"; close: {', '.join(close)}" if close else "") + f"; its nodes: {', '.join(specs)}")
    declared = _declared_for(specs[node], table)
    if not declared:
        raise ProfileError(f"{where}: {specs[node].executable}'s parameters are not declared, so they cannot be "
                           "checked before the start; give the node a params file of its own")
    if key not in declared:
        close = difflib.get_close_matches(key, declared, n=5, cutoff=0.5)
        raise ProfileError(f"{where}: {specs[node].executable} has no parameter {key!r}"
                           + (f"; close: {', '.join(close)}" if close else "")
                           + f" (every key: docs/parameters.md, or `uwarm param list /{node}` on a running graph)")
    p = declared[key]
    value = ros_value(p, value)  # a whole number for a float key as a float, as the live bridge sends it
    allowed = choices.get((specs[node].executable, key))
    if allowed is not None and value not in allowed:
        raise ProfileError(f"{where}: {value!r} is not a valid {specs[node].executable} {key}; "
                           f"allowed: {', '.join(allowed)}")
    try:
        p.read({key: value})
    except ConfigError as exc:
        raise ProfileError(f"{where}: {exc}") from exc
    return value


def apply_settings(profile: Profile, items: Sequence[str]) -> Profile:
    """``profile`` with each ``NODE.KEY=VALUE`` of ``items`` checked and set (later items win)."""
    if not items:
        return profile
    table, choices = declared_params(), parameter_choices()
    extra: dict[str, dict[str, Any]] = {}
    for item in items:
        node, key, value = parse_setting(item)
        extra.setdefault(node, {})[key] = check_setting(profile, node, key, value, table, choices)
    nodes = tuple(replace(n, parameters={**n.parameters, **extra[n.name]}) if n.name in extra else n
                  for n in profile.nodes)
    return replace(profile, nodes=nodes)


def describe(items: Sequence[str]) -> str:
    """The settings as the launcher prints them before the start."""
    return ", ".join(f"{n}.{k} = {v!r}" for n, k, v in map(parse_setting, items))
