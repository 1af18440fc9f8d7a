"""live_node: the live view. A Foxglove WebSocket server (the Foxglove SDK) on the running graph.

    python -m uwarm_tools.live_node --ros-args -p port:=8765 [-p host:=10.0.0.2] [-p loop_node:=driver_node]
                                          [-p operate:=true] [-p tls_cert:=cert.pem -p tls_key:=key.pem]
    uwarm launch hil                      # on by default in rig and hil, read-only: ws://127.0.0.1:8765
    uwarm launch sim --arg live=true [--arg live_port=8766] [--arg live_operate=true]

What a client gets (the tables are uwarm_tools.live's, without ROS):

- every topic of the graph as a channel (cdr, its ros2msg schema as the recorder writes it), found
  by polling the graph as the recorder does. A topic is read from DDS only while a client is
  subscribed to it, with a reader that cannot hold a publisher back (``live.relay_qos``:
  best-effort, keep-last 10; the engagement, run config and URDF reliable and latched, depth 1), and its
  serialized bytes go to the
  SDK as they came: nothing is decoded on the way;
- the links' transforms (uwarm_tools.live_tf, live_frames): the measured tree from /joint_states and
  the reference's ghost from /reference, each at its messages' stamps, on the SDK's FrameTransforms
  channels, from the plant's /robot_description (relayed like every topic, latched); with tf2_msgs
  importable, also /tf and /tf_static as robot_state_publisher publishes them;
- the control loop's gains and controller (``/<loop_node>.<key>``), read and set through the loop
  node's own parameter services (uwarm_tools.operate), so a value is checked exactly as a
  ``ros2 param set`` is; a refused value keeps its old value and the reason comes as a status
  message (warning) to the clients;
- the operator's commands as services with JSON requests (/plant/arm, /plant/disarm, /reference/hold,
  /reference/start, /plant/reset_faults), each answered as ``uwarm arm`` etc. answer;
- who may operate: read-only unless ``operate`` (no services; parameter writes refused, said to the
  client as a status and logged). Operating, every command but disarm carries the host's token
  (uwarm_tools.live_token) in its request, and a client writes parameters after it set
  ``/live_node.token`` to it; anything else is refused and logged at WARN. TLS (wss://) when
  ``tls_cert`` and ``tls_key`` are given;
- the server's time: sim time while /clock has a publisher (a sim graph, ``uwarm replay --clock``),
  else wall time; messages carry it as their log time.

Isolation: the bridge is its own process; the SDK keeps a bounded queue per client
(``client_queue`` messages, the oldest dropped) and writes to sockets on its own threads, so a slow or
vanished client costs the graph nothing beyond the readers above (bench/loop_timing.py, the
``live client`` row).
"""

from __future__ import annotations

import io
import json
import threading
import time
from functools import partial
from pathlib import Path
from typing import Any

import foxglove
from foxglove import Channel, Schema
from foxglove.websocket import (
    Capability,
    ChannelView,
    Client,
    MessageSchema,
    Parameter,
    Service,
    ServiceRequest,
    ServiceSchema,
    StatusLevel,
)
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from uwarm_core.config import ConfigError
from uwarm_core.names import CLOCK, TF, TF_STATIC
from uwarm_ros.params import declare_params
from uwarm_ros.rosutil import make_node_options, run_node

from . import live, live_tf, live_token, operate
from .bag import msgdefs
from .live_params import LIVE_NODE


class _Topic:
    __slots__ = ("channel", "clients", "subscription", "type_name")

    def __init__(self, type_name: str, channel: Channel) -> None:
        self.type_name = type_name
        self.channel = channel
        self.clients: set[int] = set()
        self.subscription: Any = None


class LiveNode(Node):
    """The live view's ROS side. Over 200 lines because it adapts every request a Foxglove client makes
    (channels, parameters, services, the operator's commands) to ROS, each a short handler on the one
    server and node; the rules they apply are uwarm_tools.live's, pure."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("live_node", **{**make_node_options(), **kwargs})
        p = declare_params(self, LIVE_NODE)
        self.port, self.host = int(p["port"]), str(p["host"])
        self.loop_node = str(p["loop_node"])
        self.exclude = {t if t.startswith("/") else f"/{t}" for t in p["exclude"]}
        self.wait_s = float(p["command_wait_s"])
        self.params = live.loop_parameters()
        self._lock = threading.Lock()  # the topic table, between the executor and the SDK's threads
        self._topics: dict[str, _Topic] = {}
        self._skipped: set[str] = set()
        self._pending = False
        self._sim_clock_ns: int | None = None  # the last /clock, while /clock has a publisher
        self._clock_sub: Any = None
        # The operator's clients, one per kind (parameters, commands): a command that waits for
        # the graph (arm: up to command_wait_s) must not hold a parameter read up; each is used by
        # one call at a time (its executor is spun by the calling thread).
        self._param_op, self._param_lock = operate.Operator("live_node_parameters"), threading.Lock()
        self._cmd_op, self._cmd_lock = operate.Operator("live_node_commands"), threading.Lock()

        self.operate = bool(p["operate"])
        self._token_path = live_token.token_path(str(p["token_file"]))
        self._authorized: set[int] = set()  # clients that gave the token for parameter writes (ids are never reused)
        self._token_name = live.client_name(self.get_name(), live.TOKEN_KEY)
        if self.operate:
            self._make_token()
        tls = self._tls(str(p["tls_cert"]), str(p["tls_key"]))

        self.context_fx = foxglove.Context()
        self.frames = live_tf.LiveFrames(self, self.context_fx, self.now_ns)
        if self.frames.ros_tf is not None:
            self.exclude |= {TF, TF_STATIC}  # published here: not relayed back as well
        services = [self._service(s) for s in live.SERVICES] if self.operate else []
        capabilities = [Capability.Parameters, Capability.Time] + ([Capability.Services] if self.operate else [])
        try:
            self.server = foxglove.start_server(
                name="uwarm live_node", host=self.host, port=self.port, context=self.context_fx,
                capabilities=capabilities, server_listener=self, supported_encodings=["json"], services=services,
                message_backlog_size=int(p["client_queue"]), **tls)
        except Exception as exc:  # the port taken, an address not of this host, a certificate the SDK refuses
            keys = "port/host/tls_cert/tls_key" if tls else "port/host"
            raise ConfigError(f"{keys}: cannot serve on {self.host}:{self.port}: {exc} "
                              "(another live_node or Foxglove bridge? --arg live_port=...)") from exc
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wake = self.create_guard_condition(self._apply_subscriptions)
        self.create_timer(float(p["discovery_period_s"]), self._discover, clock=steady)
        self.create_timer(float(p["time_period_s"]), self._broadcast_time, clock=steady)
        self._discover()
        scheme = "wss" if tls else "ws"
        self.get_logger().info(
            f"serving {scheme}://{self.host}:{self.server.port} (Foxglove: open connection, Foxglove WebSocket); "
            f"parameters of /{self.loop_node}; " + (
                f"operating: services {', '.join(s.name for s in live.SERVICES)}, each but disarm with the token "
                f"of {self._token_path}" if self.operate else
                "read-only: no services, parameter writes refused (--arg live_operate=true to operate)"))
        if self.operate and self.host in live.EVERY_INTERFACE:
            self.get_logger().warn(f"operating on every interface ({self.host}): anyone who reaches port "
                                   f"{self.server.port} may try the token; give the tether's address (docs/live.md)")

    def _make_token(self) -> None:
        """The host's operator token, made on first use (uwarm_tools.live_token); a bad file stops the node."""
        _, made = live_token.load_or_create(self._token_path)
        if made:
            self.get_logger().info(f"made the operator token in {self._token_path} (0600): `uwarm live-token` "
                                   "prints it for the client")

    def _tls(self, cert: str, key: str) -> dict[str, bytes]:
        """The SDK's tls_cert/tls_key (PEM bytes), or nothing for a plain ws:// server."""
        if not cert and not key:
            return {}
        if not (cert and key):
            raise ConfigError("tls_cert/tls_key: give both (a PEM certificate and its PKCS#8 key), or neither")
        try:
            return {"tls_cert": Path(cert).read_bytes(),
                    "tls_key": live_token.read_private(Path(key), "the TLS key")}
        except live_token.TokenError:
            raise
        except OSError as exc:  # not there, not readable
            raise ConfigError(f"tls_cert/tls_key: {exc.filename}: {exc.strerror}") from exc

    # -- time

    def now_ns(self) -> int:
        sim = self._sim_clock_ns
        return sim if sim is not None else time.time_ns()

    def _broadcast_time(self) -> None:
        self.server.broadcast_time(self.now_ns())

    def _on_clock(self, msg: Any) -> None:
        self._sim_clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _follow_clock(self) -> None:
        """Sim time while /clock has a publisher (its last value), wall time otherwise."""
        has = self.count_publishers(CLOCK) > 0
        if has and self._clock_sub is None:
            from rosgraph_msgs.msg import Clock as ClockMsg

            self._clock_sub = self.create_subscription(ClockMsg, CLOCK, self._on_clock, QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            self.get_logger().info("/clock has a publisher: the server's time is sim time")
        elif not has and self._clock_sub is not None:
            self.destroy_subscription(self._clock_sub)
            self._clock_sub, self._sim_clock_ns = None, None
            self.get_logger().info("/clock has no publisher: the server's time is wall time")

    # -- topics

    def _discover(self) -> None:
        self._follow_clock()
        self.frames.apply()  # a tree whose positions had no publisher yet
        for topic, types in self.get_topic_names_and_types():
            if topic in self._topics or topic in self._skipped:
                continue
            if topic in self.exclude or topic_or_service_is_hidden(topic) or len(types) != 1:
                if len(types) > 1:
                    self.get_logger().warn(f"{topic} has several types {types}: not offered")
                self._skipped.add(topic)
                continue
            if not self.get_publishers_info_by_topic(topic):
                continue  # only readers so far: nothing to relay
            try:
                spec = live.channel_spec(topic, types[0])
            except msgdefs.MsgDefError as exc:
                self._skipped.add(topic)
                self.get_logger().error(f"{topic}: no definition of {types[0]} ({exc}); not offered")
                continue
            channel = Channel(topic, message_encoding=spec.message_encoding, context=self.context_fx,
                              schema=Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                                            data=spec.schema.encode()))
            with self._lock:
                self._topics[topic] = _Topic(types[0], channel)

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._client_change(channel.topic, client.id, True)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self._client_change(channel.topic, client.id, False)

    def _client_change(self, topic: str, client_id: int, subscribed: bool) -> None:
        # An SDK thread: note it, and let the executor's thread make or drop the reader.
        if self.frames.owns(topic):
            self.frames.client_change(topic, client_id, subscribed)
            with self._lock:
                self._pending = True
            self._wake.trigger()
            return
        with self._lock:
            entry = self._topics.get(topic)
            if entry is None:
                return
            (entry.clients.add if subscribed else entry.clients.discard)(client_id)
            self._pending = True
        self._wake.trigger()

    def _apply_subscriptions(self) -> None:
        with self._lock:
            if not self._pending:
                return
            self._pending = False
            todo = [(t, e) for t, e in self._topics.items() if bool(e.clients) != (e.subscription is not None)]
        self.frames.apply()
        for topic, entry in todo:
            if entry.subscription is not None:
                self.destroy_subscription(entry.subscription)
                entry.subscription = None
                self.get_logger().info(f"{topic}: no client left, reader dropped")
                continue
            offered = [(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
                       for p in self.get_publishers_info_by_topic(topic)]
            rq = live.relay_qos(topic, offered)
            entry.subscription = self.create_subscription(
                msgdefs.import_message_class(entry.type_name), topic, partial(self._relay, entry.channel),
                live_tf.reader_qos(rq), raw=True)
            self.get_logger().info(f"{topic}: relayed ({'reliable, latched' if rq.latched else 'best-effort'}, "
                                   f"depth {rq.depth})")

    def _relay(self, channel: Channel, data: bytes) -> None:
        channel.log(data, log_time=self.now_ns())

    # -- parameters (SDK threads)

    def _values(self, keys: list[str]) -> list[Parameter]:
        with self._param_lock:
            got = self._param_op.get_parameters(self.loop_node, keys, self.wait_s)
        if isinstance(got, str):
            self.server.publish_status(f"parameters of /{self.loop_node}: {got}", StatusLevel.Error)
            return []
        return [Parameter(live.client_name(self.loop_node, k), value=live.client_value(self.params[k], v))
                for k, v in got.items() if v is not None]

    def on_get_parameters(self, client: Client, param_names: list[str], request_id: str | None = None
                          ) -> list[Parameter]:
        keys = [k for k in (live.split_client_name(n, self.loop_node) for n in param_names) if k in self.params]
        token = [Parameter(self._token_name, value="")] if self.operate and (
            not param_names or self._token_name in param_names) else []  # a field to paste into, never the token
        return self._values(keys if param_names else list(self.params)) + token

    def _refuse(self, client: Client, text: str) -> None:
        self.server.publish_status(text, StatusLevel.Warning)
        self.get_logger().warn(f"client {client.id}: {text}")

    def _give_token(self, client: Client, value: Any) -> None:
        """A client's ``/live_node.token``: the right one allows its parameter writes for this connection."""
        try:
            expected = live_token.read_token(self._token_path)
        except (OSError, live_token.TokenError) as exc:
            self._refuse(client, f"{self._token_name}: cannot check it: {exc}")
            return
        if live_token.matches(value, expected):
            self._authorized.add(client.id)
            self.get_logger().info(f"client {client.id}: token accepted: parameter writes allowed")
        else:
            self._refuse(client, f"{self._token_name} refused: wrong token: the right one is {live.TOKEN_HELP}")

    def on_set_parameters(self, client: Client, parameters: list[Parameter], request_id: str | None = None
                          ) -> list[Parameter]:
        keys, token = [], []
        for p in parameters:
            if self.operate and p.name == self._token_name:
                self._give_token(client, p.get_value())
                token = [Parameter(self._token_name, value="")]
                continue
            key = live.split_client_name(p.name, self.loop_node)
            if key not in self.params:
                self.server.publish_status(
                    f"{p.name}: not a run-time parameter of the loop; these are: "
                    f"{', '.join(live.client_name(self.loop_node, k) for k in self.params)}", StatusLevel.Warning)
                continue
            keys.append(key)
            value = live.ros_value(self.params[key], p.get_value())
            if not self.operate:
                self._refuse(client, f"{p.name} = {json.dumps(value)} refused: the bridge is read-only "
                                     "(launch with --arg live_operate=true to operate)")
                continue
            if client.id not in self._authorized:
                self._refuse(client, f"{p.name} = {json.dumps(value)} refused: set {self._token_name} to "
                                     f"{live.TOKEN_HELP} first")
                continue
            with self._param_lock:
                ok, reason = self._param_op.set_parameter(self.loop_node, key, value, self.wait_s)
            if ok:
                self.get_logger().info(f"client {client.id}: {p.name} = {value!r}")
            else:
                self._refuse(client, f"{p.name} = {json.dumps(value)} refused: {reason}")
        return self._values(keys) + token

    # -- services (SDK threads)

    def _service(self, spec: live.LiveService) -> Service:
        def schema(name: str, body: dict[str, Any]) -> MessageSchema:
            return MessageSchema(encoding="json", schema=Schema(name=name, encoding="jsonschema",
                                                                data=json.dumps(body).encode()))
        return Service(spec.name, handler=partial(self._call, spec), schema=ServiceSchema(
            name=live.SCHEMA_TYPE, request=schema(f"{spec.command} request", live.request_schema(spec)),
            response=schema(f"{spec.command} response", live.RESPONSE_SCHEMA)))

    def _call(self, spec: live.LiveService, request: ServiceRequest) -> bytes:
        req = live.parse_request(spec, request.payload)  # a RequestError: the SDK's call failure, its text
        try:
            why = live.token_refusal(spec, req, live_token.read_token(self._token_path)) if spec.needs_token else None
        except (OSError, live_token.TokenError) as exc:
            why = f"{spec.name} refused: cannot check the token: {exc}"
        if why is not None:
            # The SDK gives a client's id, not its address (foxglove-sdk 0.30.3: Client.id only).
            self.get_logger().warn(f"client {request.client_id}: {why}")
            raise live.RefusedError(why)
        out = io.StringIO()
        with self._cmd_lock:
            code = operate.run(self._cmd_op, spec.command, self.wait_s, out=out, source=req.get("source"))
        text = live.operator_text(out.getvalue().splitlines())
        self.get_logger().info(f"client {request.client_id}: {spec.name}: {text}")
        return live.response(code == 0, text)

    def on_stop(self) -> None:
        self.server.stop()
        for op in (self._param_op, self._cmd_op):
            op.close()


def main(args: list[str] | None = None) -> int:
    return run_node(LiveNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
