"""The live bridge's tables, without ROS: what live_node (uwarm_tools.live_node) offers a Foxglove client.

- **Channels:** a topic of the graph becomes a channel with ``cdr`` message encoding and a
  ``ros2msg`` schema, the type's complete definition with its dependencies exactly as the recorder
  writes it into a bag (``bag.msgdefs.full_text``), so a client decodes live data and a recorded
  bag with the same schema and no uwarm code. The bytes are relayed as DDS delivered them.
- **Relay QoS** (``relay_qos``): a state topic published on change (``STATE_TOPICS``: the
  engagement, the run's config, the URDF, the fixed transforms) is read reliable and
  transient-local, depth 1, where every publisher offers that, so a client that connects sees its
  last sample; every other topic (the loop's data too, transient-local as it is) best-effort with
  a small keep-last depth, so a DDS writer never waits on the bridge's reader nor resends to it (a
  best-effort reader sends no acknowledgements).
- **Transforms:** the links' poses, measured and the reference's ghost, as Foxglove FrameTransforms
  channels (uwarm_tools.live_frames, live_tf).
- **Parameters:** the control loop's run-time keys (``LOOP_GROUPS``' parameters that are not
  read-only: the gains and the controller choice) of the node hosting the loop (adrc_node, or a
  composed driver_node), named ``/<node>.<key>`` as foxglove_bridge names ROS parameters. A value
  from the client goes to the node's own ``set_parameters`` service, so the node validates it as
  it does a ``ros2 param set``; the bridge only restores the float type JSON loses (``2000``).
- **Services:** the operator's commands (uwarm_tools.operate) under the services' own ROS names,
  JSON request and response described by JSON schemas. Offered only when the bridge is operating
  (live_node's ``operate``); then every command but disarm carries the host's token (uwarm_tools.live_token)
  in its request's ``token`` field (``token_refusal``). Disarm is a stop: it never waits for a secret.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from uwarm_control.adrc_params import LOOP_GROUPS
from uwarm_core.engagement import (
    ARM_SERVICE,
    DISARM_SERVICE,
    ENGAGEMENT_TOPIC,
    HOLD_SERVICE,
    RESET_FAULTS_SERVICE,
    START_SERVICE,
)
from uwarm_core.names import ROBOT_DESCRIPTION, RUN_CONFIG, TF_STATIC
from uwarm_core.params import Param

from . import live_token
from .bag import msgdefs

MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
RELAY_DEPTH = 10  # keep-last depth of a relayed (best-effort) topic: a burst, not a history
DEFAULT_PORT = 8765  # Foxglove's default WebSocket port (its app connects there unless told otherwise)
EVERY_INTERFACE = ("0.0.0.0", "::", "")  # a host that binds every interface


# --------------------------------------------------------------------------- channels


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema_name: str  # pkg/msg/Type, as the recorder names the bag's schema
    schema: str  # the ros2msg full text
    message_encoding: str = MESSAGE_ENCODING
    schema_encoding: str = SCHEMA_ENCODING


def channel_spec(topic: str, type_name: str) -> ChannelSpec:
    """A topic's channel: its type's full definition (``msgdefs.MsgDefError`` if there is none)."""
    return ChannelSpec(topic, msgdefs.normalize_type_name(type_name), msgdefs.full_text(type_name))


@dataclass(frozen=True)
class RelayQos:
    reliable: bool
    latched: bool
    depth: int


STATE_TOPICS = (ENGAGEMENT_TOPIC, RUN_CONFIG, ROBOT_DESCRIPTION, TF_STATIC)


def relay_qos(topic: str, offered: Sequence[tuple[bool, bool]]) -> RelayQos:
    """The bridge's reader of ``topic`` whose publishers offer ``(reliable, transient_local)`` each."""
    latched = topic in STATE_TOPICS and bool(offered) and all(r and t for r, t in offered)
    return RelayQos(reliable=latched, latched=latched, depth=1 if latched else RELAY_DEPTH)


# --------------------------------------------------------------------------- parameters


def loop_parameters() -> dict[str, Param]:
    """The control loop's keys a client may read and set: every one that is not read-only."""
    return {p.name: p for g in LOOP_GROUPS for p in g.params if not p.read_only and not p.pattern}


def client_name(node: str, key: str) -> str:
    return f"/{node}.{key}"


def split_client_name(name: str, node: str) -> str | None:
    """The loop's key behind a client's parameter name (None: not one of this node's)."""
    prefix = f"/{node}."
    return name[len(prefix):] if name.startswith(prefix) else None


def ros_value(p: Param, value: Any) -> Any:
    """A client's value for ``p`` as the ROS parameter value to request: JSON has one number type,
    so a whole number for a float key (``2000``, ``[2000, 2000]``) becomes a float; anything else
    goes as given, for the node to accept or refuse (a string for a gain: ROS's type error)."""
    if p.type == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if p.type == "floats" and isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def client_value(p: Param, value: Any) -> Any:
    """A ROS parameter value (rclpy gives arrays as array.array) as a plain JSON-able value."""
    if value is None:
        return None
    if p.type == "floats":
        return [float(v) for v in value]
    if p.type == "strs":
        return [str(v) for v in value]
    return float(value) if p.type == "float" else value


# --------------------------------------------------------------------------- services


@dataclass(frozen=True)
class LiveService:
    name: str  # the ROS service's name, also the client's
    command: str  # uwarm_tools.operate's command behind it
    description: str
    needs_token: bool = True  # an operator command: only with the host's token (disarm, a stop: never)


SERVICES: tuple[LiveService, ...] = (
    LiveService(ARM_SERVICE, "arm", "arm the plant once the loop is ready (uwarm arm)"),
    LiveService(DISARM_SERVICE, "disarm", "stop: the plant's disarm (uwarm disarm); needs no token", False),
    LiveService(HOLD_SERVICE, "hold", "the reference holds the arm where it is (uwarm hold)"),
    LiveService(START_SERVICE, "start", "start the reference's trajectory (uwarm start [--source])"),
    LiveService(RESET_FAULTS_SERVICE, "reset-faults", "clear the plant's latched faults (uwarm reset-faults)"),
)
SOURCES = ("analytic", "trajectory", "planned")  # uwarm start --source

SCHEMA_TYPE = "uwarm/Trigger"  # std_srvs/Trigger's answer; start takes an optional source
TOKEN_FIELD = "token"  # the request's field carrying the host's operator token
TOKEN_KEY = "token"  # live_node's own parameter a client sets to the token to write the loop's parameters
TOKEN_HELP = "the host's operator token (uwarm live-token, on the host running live_node)"


def request_schema(service: LiveService) -> dict[str, Any]:
    props: dict[str, Any] = {TOKEN_FIELD: {"type": "string", "description": TOKEN_HELP}}
    if service.command == "start":
        props["source"] = {"type": "string", "enum": list(SOURCES),
                           "description": "the reference source to start (default: reference_node's own)"}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": f"{service.name} request",
            "description": service.description, "type": "object", "properties": props,
            "required": [TOKEN_FIELD] if service.needs_token else [], "additionalProperties": False}


RESPONSE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "the command's answer", "type": "object",
    "properties": {"success": {"type": "boolean", "description": "accepted"},
                   "message": {"type": "string", "description": "the plant's or reference's answer, or why not"}},
    "required": ["success", "message"]}


class RequestError(ValueError):
    """A client's request that its schema refuses."""


class RefusedError(RequestError):
    """A request without the host's token, or with a wrong one."""


def parse_request(service: LiveService, payload: bytes) -> dict[str, Any]:
    """The request's fields, checked against ``request_schema`` (an empty payload: ``{}``)."""
    text = payload.decode("utf-8", errors="replace").strip()
    try:
        req = json.loads(text) if text else {}
    except json.JSONDecodeError as exc:
        raise RequestError(f"{service.name}: the request is not JSON: {exc}") from exc
    if not isinstance(req, dict):
        raise RequestError(f"{service.name}: the request must be a JSON object, got {text!r}")
    allowed = set(request_schema(service)["properties"])
    if extra := sorted(set(req) - allowed):
        raise RequestError(f"{service.name}: unknown field(s) {extra}; allowed: {sorted(allowed) or 'none'}")
    if "source" in req and req["source"] not in SOURCES:
        raise RequestError(f"{service.name}: source = {req['source']!r}; allowed: {', '.join(SOURCES)}")
    return req


def token_refusal(service: LiveService, req: Mapping[str, Any], expected: str) -> str | None:
    """Why ``req`` may not run ``service`` (None: it may): an operator command needs ``expected``."""
    if not service.needs_token:
        return None
    given = req.get(TOKEN_FIELD)
    if given is None or given == "":
        return (f"{service.name} refused: the request has no {TOKEN_FIELD!r}: send "
                f'{{"{TOKEN_FIELD}": "..."}}, {TOKEN_HELP}')
    if not live_token.matches(given, expected):
        return f"{service.name} refused: wrong {TOKEN_FIELD!r}: the right one is {TOKEN_HELP}"
    return None


def response(success: bool, message: str) -> bytes:
    return json.dumps({"success": bool(success), "message": message}).encode()


def operator_text(lines: Iterable[str]) -> str:
    """The operator command's printed answer as one message (``arm: ...`` lines joined)."""
    return " | ".join(line.strip() for line in lines if line.strip())

