"""A node's declared parameters on ROS: one ``ParameterDescriptor`` per ``uwarm_core.params.Param``.

``declare_params(node, NODE_PARAMS)`` runs right after ``Node.__init__`` (with
``make_node_options()``, which declares whatever the params files hold):

- a key the files set keeps their value and gets its descriptor (``Node.set_descriptor``): type,
  description, range (``FloatingPointRange`` / ``IntegerRange``), the allowed values in words
  (``additional_constraints``: choices, open ends, list lengths) and ``read_only``. The value takes
  the declared type: an integer for a float, a scalar for a per-joint list (broadcast), as the
  pure readers take them. A value its declaration refuses keeps no descriptor and is left as given,
  for the node's own reading to refuse with the usual message (``ConfigError``, the key, the range);
- a key the files do not set is declared with its default, so ``ros2 param list/describe/get``
  show every parameter; one without a fixed default (computed, or required) is declared without a
  value (described, dynamically typed) and stays out of ``node_params``, so its core computes it as
  before.

A ``read_only`` parameter then refuses ``set_parameters`` (rclpy says so); the others are checked
by ROS against the range, and by the node's own callback, where it has one.
"""

from __future__ import annotations

import math
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, ParameterValue
from rclpy.node import Node
from uwarm_core.config import ConfigError
from uwarm_core.params import NodeParams, Param

from .rosutil import node_params

_ROS_TYPES = {"float": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
              "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
              "floats": ParameterType.PARAMETER_DOUBLE_ARRAY, "strs": ParameterType.PARAMETER_STRING_ARRAY}
_FIELDS = {ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_INTEGER: "integer_value",
           ParameterType.PARAMETER_BOOL: "bool_value", ParameterType.PARAMETER_STRING: "string_value",
           ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
           ParameterType.PARAMETER_STRING_ARRAY: "string_array_value"}
_INT64 = (-(2**63), 2**63 - 1)


def descriptor(p: Param) -> ParameterDescriptor:
    """``p`` as ROS describes a parameter; ranges are closed there, so an open end is in the words."""
    computed = f" (default: {p.default_doc})" if p.default is None and p.default_doc else ""
    d = ParameterDescriptor(name=p.name, type=_ROS_TYPES[p.type], description=p.description + computed,
                            additional_constraints=p.allowed, read_only=p.read_only)
    bounded = not (math.isinf(p.lo) and math.isinf(p.hi))
    if p.type == "float" and bounded:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi), step=0.0)]
    elif p.type == "int" and bounded:
        lo, hi = p.int_bounds
        d.integer_range = [IntegerRange(from_value=_INT64[0] if lo is None else lo,
                                        to_value=_INT64[1] if hi is None else hi, step=0)]
    return d


def parameter_value(p: Param, value: Any) -> ParameterValue:
    """A value (as ``p.read`` returns it) in ``p``'s ROS type."""
    kind = _ROS_TYPES[p.type]
    return ParameterValue(type=kind, **{_FIELDS[kind]: value})


def declare_params(node: Node, declared: NodeParams) -> dict[str, Any]:
    """Attach ``declared``'s descriptors, declare what the files left out; the node's parameters
    (``node_params``), for its pure cores to read."""
    given = {name: p.value for name, p in node.get_parameters_by_prefix("").items()}
    for p in declared.params:
        if p.pattern:
            continue  # its keys are the file's to name; they stay as declared from the file
        desc = descriptor(p)
        if p.name in given:
            if given[p.name] is None:
                continue  # declared without a value by the node itself: nothing to describe yet
            try:
                value = p.read({p.name: given[p.name]})
            except ConfigError:
                continue  # the node's own reading refuses it, in its own words
            node.set_descriptor(p.name, desc, parameter_value(p, value))
            continue
        value = None if p.default is None else p.read({})
        if value is None:
            # No value, but described; dynamically typed, since a statically typed parameter without a
            # value fails every get_parameters call that names it (ros2 param dump, get).
            desc.dynamic_typing, desc.type = True, ParameterType.PARAMETER_NOT_SET
            node.declare_parameter(p.name, None, desc)
        elif isinstance(value, list) and not value:
            # rclpy infers a byte array from an empty list: declare, then set the typed value.
            node.declare_parameter(p.name, None, ParameterDescriptor(dynamic_typing=True))
            node.set_descriptor(p.name, desc, parameter_value(p, value))
        else:
            node.declare_parameter(p.name, value, desc)
    return node_params(node)
