"""``uwarm param``: a running node's parameters through its own parameter services.

    uwarm param list NODE                 every parameter with its value
    uwarm param get NODE KEY              one value
    uwarm param set NODE KEY VALUE        VALUE in YAML ("[12.0, 14.0]", 0.8, true, text)
    uwarm param describe NODE KEY         type, description, allowed values, range, read-only
    (each: [--wait S], how long to wait for the node's services)

The same calls ``ros2 param`` makes (rcl_interfaces' list/get/set/describe services of the node),
through the operator node the live bridge uses (``uwarm_tools.operate.Operator``): the node itself
validates a change, by its declarations and its callback, and a refusal prints the node's reason
and the declared range. VALUE is read as YAML and then given the declared type, so a whole number
for a float key (``2000``, ``[12, 14]``) is sent as a float, as ``ros2 param set`` would need.
Exit codes: 0 done, 1 refused or no such key, 2 the node's services not there.
"""

from __future__ import annotations

import argparse
import difflib
import json
import sys
from collections.abc import Sequence
from typing import Any

import yaml

from .cli_exit import run_bounded
from .operate import Operator

ACTIONS = ("list", "get", "set", "describe")
# rcl_interfaces/ParameterType
NOT_SET, BOOL, INTEGER, DOUBLE, STRING, BYTE_ARRAY, BOOL_ARRAY, INTEGER_ARRAY, DOUBLE_ARRAY, STRING_ARRAY = range(10)
TYPE_NAMES = {NOT_SET: "not set", BOOL: "bool", INTEGER: "integer", DOUBLE: "double", STRING: "string",
              BYTE_ARRAY: "byte array", BOOL_ARRAY: "bool array", INTEGER_ARRAY: "integer array",
              DOUBLE_ARRAY: "double array", STRING_ARRAY: "string array"}


def node_name(text: str) -> str:
    """``/adrc_node`` or ``adrc_node`` as the services' prefix wants it (no leading slash)."""
    return text.strip().lstrip("/")


def parse_value(text: str) -> Any:
    """VALUE as YAML (``ros2 param set`` reads it so); text YAML cannot read stays text."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def typed(value: Any, kind: int, text: str) -> Any:
    """``value`` in the declared ``kind`` where it says the same thing (a whole number for a double,
    any scalar as the words typed for a string); anything else unchanged, for the node to refuse."""
    if kind == DOUBLE and _number(value):
        return float(value)
    if kind == DOUBLE_ARRAY and isinstance(value, list) and all(_number(v) for v in value):
        return [float(v) for v in value]
    if kind == STRING and not isinstance(value, str):
        return text
    if kind == STRING_ARRAY and isinstance(value, list):
        return [str(v) for v in value]
    return value


def fits(value: Any, kind: int) -> bool:
    """``value`` is of the declared ``kind`` (so it can be sent with that type)."""
    checks = {BOOL: lambda v: isinstance(v, bool), INTEGER: lambda v: isinstance(v, int) and not isinstance(v, bool),
              DOUBLE: lambda v: isinstance(v, float), STRING: lambda v: isinstance(v, str)}
    arrays = {BOOL_ARRAY: BOOL, INTEGER_ARRAY: INTEGER, DOUBLE_ARRAY: DOUBLE, STRING_ARRAY: STRING}
    if kind in checks:
        return checks[kind](value)
    if kind in arrays:
        return isinstance(value, list) and all(checks[arrays[kind]](v) for v in value)
    return False


def shown(value: Any) -> str:
    """A value as the user would type it back (JSON: lists in brackets, strings quoted)."""
    plain = value.tolist() if hasattr(value, "tolist") else list(value) if isinstance(value, tuple) else value
    return json.dumps(plain)


def allowed(desc: Any) -> str:
    """What the declaration allows, in words: the node's own constraints (they say open ends, list
    lengths, choices), else the closed range ROS descriptors hold."""
    if desc.additional_constraints:
        return str(desc.additional_constraints)
    ranges = [f"[{r.from_value:g}, {r.to_value:g}]" for r in [*desc.floating_point_range, *desc.integer_range]]
    return ", ".join(ranges) or "any value of its type"


def describe_text(node: str, desc: Any) -> str:
    lines = [f"/{node} {desc.name}", f"  type: {TYPE_NAMES.get(desc.type, desc.type)}"
             + (" (dynamically typed)" if desc.dynamic_typing else "")]
    if desc.description:
        lines.append(f"  description: {desc.description}")
    lines.append(f"  allowed: {allowed(desc)}")
    lines.append(f"  read-only: {'yes' if desc.read_only else 'no'}")
    return "\n".join(lines)


class ParamCommand:
    """One ``uwarm param`` action on ``op``; output to ``out``, errors to ``err``."""

    def __init__(self, op: Operator, node: str, wait_s: float, out: Any = sys.stdout, err: Any = sys.stderr) -> None:
        self.op, self.node, self.wait_s, self.out, self.err = op, node_name(node), wait_s, out, err

    def _fail(self, code: int, text: str) -> int:
        print(f"uwarm param: {text}", file=self.err)
        return code

    def _names(self) -> list[str] | int:
        names = self.op.list_parameters(self.node, self.wait_s)
        if isinstance(names, str):
            seen = sorted(set(self.op.node.get_node_names()) - {self.op.node.get_name()})
            return self._fail(2, f"{names} (is the graph running on this ROS_DOMAIN_ID? nodes seen: "
                                 f"{', '.join(seen) or 'none'})")
        return names

    def _known(self, key: str) -> list[str] | int:
        names = self._names()
        if isinstance(names, int) or key in names:
            return names
        close = difflib.get_close_matches(key, names, n=5, cutoff=0.5)
        hint = f"; close: {', '.join(close)}" if close else f"; `uwarm param list /{self.node}` shows all {len(names)}"
        return self._fail(1, f"/{self.node} has no parameter {key!r}{hint}")

    def list(self) -> int:
        names = self._names()
        if isinstance(names, int):
            return names
        values = self.op.get_parameters(self.node, names, self.wait_s) if names else {}
        if isinstance(values, str):
            return self._fail(2, values)
        for n in names:
            print(f"{n}: {shown(values[n])}", file=self.out)
        return 0

    def get(self, key: str) -> int:
        known = self._known(key)
        if isinstance(known, int):
            return known
        values = self.op.get_parameters(self.node, [key], self.wait_s)
        if isinstance(values, str):
            return self._fail(2, values)
        print(shown(values[key]), file=self.out)
        return 0

    def describe(self, key: str) -> int:
        desc = self._descriptor(key)
        if isinstance(desc, int):
            return desc
        print(describe_text(self.node, desc), file=self.out)
        return 0

    def _descriptor(self, key: str) -> Any:
        known = self._known(key)
        if isinstance(known, int):
            return known
        descs = self.op.describe_parameters(self.node, [key], self.wait_s)
        return self._fail(2, descs) if isinstance(descs, str) else descs[0]

    def set(self, key: str, text: str) -> int:
        desc = self._descriptor(key)
        if isinstance(desc, int):
            return desc
        value = typed(parse_value(text), desc.type, text)
        kind = desc.type if fits(value, desc.type) else None  # else as typed: the node says why not
        ok, reason = self.op.set_parameter(self.node, key, value, self.wait_s, kind)
        if ok is None:
            return self._fail(2, reason)
        if not ok:
            return self._fail(1, f"/{self.node} refused {key} = {shown(value)}: {reason or 'no reason given'} "
                                 f"(allowed: {allowed(desc)})")
        now = self.op.get_parameters(self.node, [key], self.wait_s)
        print(f"/{self.node} {key} = {shown(now[key]) if isinstance(now, dict) else shown(value)}", file=self.out)
        return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uwarm param", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True)
    for action, keyed, text in (("list", False, "every parameter of NODE with its value"),
                                ("get", True, "one parameter's value"),
                                ("set", True, "change a parameter (the node validates it)"),
                                ("describe", True, "type, description, allowed values and range")):
        p = sub.add_parser(action, help=text)
        p.add_argument("node", help="the node's name, e.g. /adrc_node")
        if keyed:
            p.add_argument("key", help="the parameter, e.g. law.omega_c")
        if action == "set":
            p.add_argument("value", help='YAML, e.g. "[12.0, 14.0]"')
        p.add_argument("--wait", type=float, default=5.0, help="how long to wait for the node's services, s")
    return parser


def main(argv: Sequence[str] | None = None, out: Any = sys.stdout, err: Any = sys.stderr) -> int:
    ns = build_parser().parse_args(list(argv or []))
    if not ns.wait > 0:
        print(f"uwarm param: --wait must be > 0, got {ns.wait}", file=err)
        return 2
    op = Operator("uwarm_param")
    cmd = ParamCommand(op, ns.node, ns.wait, out, err)
    actions = {"list": cmd.list, "set": lambda: cmd.set(ns.key, ns.value), "get": lambda: cmd.get(ns.key),
               "describe": lambda: cmd.describe(ns.key)}
    return run_bounded(op, actions[ns.action])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
