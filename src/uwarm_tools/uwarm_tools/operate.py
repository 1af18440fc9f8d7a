"""Operator commands: arm, disarm, hold, start, reset faults, and engage (arm + start) for demos.

    uwarm arm [--now] [--recover | --take-over] | disarm | hold | reset-faults [--wait S]
    uwarm start [--source analytic|trajectory|planned] [--wait S]
    uwarm engage [--nodes a,b,...] [--wait S]        # launch --engage: graph ready, arm, start

Each waits (up to ``--wait``) for the service it calls, prints the answer and exits 0 only if
it was accepted. ``arm`` first waits for the loop to be able to answer the arming: a controller
that reads the plant's state, engagement and reference and says on /diagnostics it is ready,
and live states (``--now`` skips that); a FAULT of a plant still coming up is waited out, any other
FAULT is asked at once, for its reason. A joint outside the driver's position limits refuses the
arming, naming it; ``--recover`` arms anyway and the reference first brings the arm back inside
(``/plant/arm_recover``), at the approach speed, then holds there. The plant applies the commands
of one publisher per arming, the first to command after it (uwarm_core.writer); with two
controllers up ``arm`` says so, and names the writer. ``--take-over`` hands an armed plant over
(``/plant/arm_take_over``): the next command from another publisher binds, which ``arm`` waits for
and names (a disarmed plant is armed, as ``arm`` does). A refusal exits 1 with the
reason (``arm refused: fault active: ...``), a service that never appeared exits 2. ``arm`` also
watches the plant a few periods after an accepted arming: a plant that the command deadline
disarms at once (no controller is commanding) is reported as a failure, with the plant's reason.
Everything goes through the plant's and the reference's own services (uwarm_core.engagement's
names), never a shortcut.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import Any

from uwarm_core.engagement import (
    ARM_RECOVER_SERVICE,
    ARM_SERVICE,
    ARM_TAKE_OVER_SERVICE,
    ARMED,
    DISARM_SERVICE,
    ENGAGEMENT_TOPIC,
    FAULT,
    HOLD_SERVICE,
    NO_POSE,
    RESET_FAULTS_SERVICE,
    START_SERVICE,
    TORQUE_OFF_SERVICE,
)
from uwarm_core.names import DIAGNOSTICS, JOINT_COMMAND, JOINT_STATES, REFERENCE
from uwarm_core.plant_source import FOLLOW, PlantFollower

from .cli_exit import run_bounded

RESEND_S = 2.0  # s without an answer before a request is sent again (see Operator.call)
WATCH_DEADLINES = 2.0  # after an arming: command deadlines the plant must stay armed through


class Operator:
    """A short-lived rclpy node that calls the graph's engagement services."""

    def __init__(self, name: str = "uwarm_operator", domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
        from uwarm_ros.rosutil import init_rclpy

        from uwarm_msgs.msg import Engagement

        self.rclpy = rclpy
        self.context = Context()
        # No command-line arguments: in a node's process (live_node) rclpy would take the node's own.
        init_rclpy(context=self.context, args=[], **({} if domain_id is None else {"domain_id": domain_id}))
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.engagement: Any = None  # the followed plant's latest (one plant: uwarm_core.plant_source)
        self.plant = PlantFollower()
        self.clients: dict[str, Any] = {}
        self.node.create_subscription(Engagement, ENGAGEMENT_TOPIC, self._on_engagement, ENGAGEMENT_QOS)
        self.heard: set[str] = set()  # data topics a message came on (volatile: live data, not history)
        self._listening: set[str] = set()

    def listen(self, *topics: str) -> None:
        """Note which of the loop's topics carry live data (graph_ready asks for them)."""
        from sensor_msgs.msg import JointState
        from uwarm_ros.rosutil import STATE_QOS

        from uwarm_msgs.msg import JointReference

        types = {JOINT_STATES: JointState, REFERENCE: JointReference}
        for topic in set(topics) - self._listening:
            self.node.create_subscription(types[topic], topic, lambda _m, t=topic: self.heard.add(t), STATE_QOS)
            self._listening.add(topic)
        if DIAGNOSTICS not in self._listening:
            self._listening.add(DIAGNOSTICS)
            self._listen_diagnostics()

    def _listen_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        def on_diag(msg: Any) -> None:
            for st in msg.status:
                self.diag[st.name] = {kv.key: kv.value for kv in st.values}

        self.diag: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS, on_diag, 50)

    def _on_engagement(self, msg: Any) -> None:
        if self.plant.admit(str(msg.instance), msg.state == ARMED, time.monotonic(), bytes(msg.states_gid)) == FOLLOW:
            self.engagement = msg

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)

    def spin_until(self, cond: Any, timeout_s: float) -> bool:
        t_end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > t_end:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def trigger_client(self, service: str) -> Any:
        """The one std_srvs/Trigger client of ``service`` for the operator's life (made now: it matches
        the server while the caller waits for something else)."""
        from std_srvs.srv import Trigger

        client = self.clients.get(service)
        if client is None:
            client = self.clients[service] = self.node.create_client(Trigger, service)
        return client

    def call(self, service: str, timeout_s: float) -> tuple[bool | None, str]:
        """(accepted, message) of a std_srvs/Trigger call; (None, why) if there was no answer.

        One client per service for the operator's life. A request that gets no answer within
        ``RESEND_S`` is sent again: a server that has just (re)started may not have matched this
        client's response reader yet, and DDS then drops the answer (the requests here are safe
        to repeat: arming an armed plant, starting from where the reference is)."""
        client = self.trigger_client(service)
        t_end = time.monotonic() + timeout_s
        if not self.spin_until(client.service_is_ready, timeout_s):
            return None, f"{service}: no such service within {timeout_s:g} s (is the graph running on this " \
                         "ROS_DOMAIN_ID?)"
        while True:
            future = client.call_async(client.srv_type.Request())
            left = t_end - time.monotonic()
            if self.spin_until(future.done, max(0.1, min(RESEND_S, left))):
                res = future.result()
                return bool(res.success), str(res.message)
            client.remove_pending_request(future)
            if time.monotonic() >= t_end:
                return None, f"{service}: no answer within {timeout_s:g} s"

    def set_parameter(self, node_name: str, name: str, value: Any, timeout_s: float,
                      kind: int | None = None) -> tuple[bool | None, str]:
        """(accepted, reason) of one ``/<node>/set_parameters`` change: the node checks it as it checks a
        ``ros2 param set`` (its descriptors, its callback). The type is ``kind`` (an rcl_interfaces
        ParameterType), else the value's (rclpy's inference: a str is a string, a list of floats a
        double array)."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        type_ = None if kind is None else Parameter.Type(kind)
        req = SetParameters.Request(parameters=[Parameter(name, type_, value).to_parameter_msg()])
        res = self._parameter_call(SetParameters, f"/{node_name}/set_parameters", req, timeout_s)
        if isinstance(res, str):
            return None, res
        result = res.results[0]
        return bool(result.successful), str(result.reason)

    def get_parameters(self, node_name: str, names: Sequence[str], timeout_s: float) -> dict[str, Any] | str:
        """``names``' values from ``/<node>/get_parameters`` (arrays as lists), or why not (a str)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        res = self._parameter_call(GetParameters, f"/{node_name}/get_parameters",
                                   GetParameters.Request(names=list(names)), timeout_s)
        if isinstance(res, str):
            return res
        return {n: _plain(parameter_value_to_python(v)) for n, v in zip(names, res.values, strict=True)}

    def list_parameters(self, node_name: str, timeout_s: float) -> list[str] | str:
        """Every parameter name of ``/<node>`` (``/<node>/list_parameters``), or why not (a str)."""
        from rcl_interfaces.srv import ListParameters

        res = self._parameter_call(ListParameters, f"/{node_name}/list_parameters", ListParameters.Request(),
                                   timeout_s)
        return res if isinstance(res, str) else sorted(res.result.names)

    def describe_parameters(self, node_name: str, names: Sequence[str], timeout_s: float) -> list[Any] | str:
        """``names``' rcl_interfaces ParameterDescriptors (``/<node>/describe_parameters``), or why not."""
        from rcl_interfaces.srv import DescribeParameters

        res = self._parameter_call(DescribeParameters, f"/{node_name}/describe_parameters",
                                   DescribeParameters.Request(names=list(names)), timeout_s)
        return res if isinstance(res, str) else list(res.descriptors)

    def _parameter_call(self, srv: Any, service: str, req: Any, timeout_s: float) -> Any:
        client = self.clients.get(service)
        if client is None:
            client = self.clients[service] = self.node.create_client(srv, service)
        if not self.spin_until(client.service_is_ready, timeout_s):
            return f"{service}: not there within {timeout_s:g} s"
        future = client.call_async(req)
        if not self.spin_until(future.done, timeout_s):
            client.remove_pending_request(future)
            return f"{service}: no answer within {timeout_s:g} s"
        return future.result()

    def graph_ready(self, nodes: Sequence[str]) -> list[str]:
        """What is still missing before an arming is safe (after ``listen``): the nodes; a controller
        and a reference that follow the plant, its states and each other; and live states and
        references (the reference publishes only once it has seen the arm), so the controller can
        answer the first state after the arming within the plant's deadline."""
        names = set(self.node.get_node_names())
        missing = [n for n in nodes if n not in names]
        needs = {JOINT_COMMAND: (JOINT_STATES, ENGAGEMENT_TOPIC, REFERENCE),
                 REFERENCE: (JOINT_STATES, ENGAGEMENT_TOPIC)}
        for out, inputs in needs.items():
            writers = {i.node_name for i in self.node.get_publishers_info_by_topic(out)}
            if not writers:
                missing.append(f"a {out} publisher")
            for topic in inputs:
                # a node that publishes an input itself has it in-process (a composed driver_node)
                has = {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)} | \
                    {i.node_name for i in self.node.get_publishers_info_by_topic(topic)}
                missing += [f"{w} reading {topic}" for w in sorted(writers - has)]
        if self.engagement is None:
            return [*missing, "the plant's /plant/engagement"]
        if self.engagement.clock == "lockstep":
            return missing  # nothing runs before the arming, and sim time cannot pass the deadline
        missing += [f"live {t}" for t in (JOINT_STATES, REFERENCE) if t not in self.heard]
        # The controller's own word that it has a state and a reference to answer an arming with.
        missing += [f"{c} ready (its /diagnostics)" for c in self.commanders()
                    if self.diag.get(c, {}).get("ready") != "True"]
        return missing

    def commanders(self) -> list[str]:
        """The nodes publishing /joint_command."""
        return sorted({i.node_name for i in self.node.get_publishers_info_by_topic(JOINT_COMMAND)})

    def wait_ready(self, nodes: Sequence[str], wait_s: float, fault_ok: bool = False) -> list[str]:
        """Spin (up to ``wait_s``) until ``graph_ready(nodes)`` has nothing missing, or, with
        ``fault_ok``, until the plant says FAULT; what is still missing (empty: ready)."""
        self.listen(JOINT_STATES, REFERENCE)
        missing: list[str] = list(nodes)

        def ready() -> bool:
            missing[:] = self.graph_ready(nodes)
            return not missing or (fault_ok and self.engagement is not None and self.engagement.state == FAULT)
        return [] if self.spin_until(ready, wait_s) else missing

    def watch_armed(self, epoch: int, seconds: float) -> str | None:
        """After an arming: the plant's reason if it left ARMED (same epoch) within ``seconds``."""
        def left() -> bool:
            e = self.engagement
            return e is not None and e.epoch == epoch and e.state != ARMED
        if self.spin_until(left, seconds):
            return str(self.engagement.reason)
        return None


def _plain(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else value


def _epoch(text: str) -> int | None:
    marker = "(epoch "
    if marker not in text:
        return None
    digits = text.split(marker, 1)[1].split(")", 1)[0]
    return int(digits) if digits.isdigit() else None


def _starting_fault(op: Operator) -> bool:
    """The plant is in FAULT while it says it is still coming up: the fault may clear by itself."""
    e = op.engagement
    return e is not None and e.state == FAULT and bool(getattr(e, "starting", False))


def _writer(op: Operator) -> str:
    return str(getattr(op.engagement, "writer", "")) if op.engagement is not None else ""


def _taken_over(op: Operator, was: str, seconds: float) -> str | None:
    """After a hand-over: the new writer's name once the plant binds one (None: it did not within ``seconds``)."""
    def bound() -> bool:
        e = op.engagement
        return e is not None and (e.state != ARMED or _writer(op) not in ("", was))
    op.spin_until(bound, seconds)
    return _writer(op) if op.engagement is not None and op.engagement.state == ARMED and _writer(op) != was else None


def arm(op: Operator, wait_s: float, out: Any = sys.stdout, now: bool = False, recover: bool = False,
        take_over: bool = False) -> int:
    """Arm once the loop can answer the arming (``graph_ready``; ``now``: at once). A fault of a
    plant still coming up (the HIL box's pty a moment after the driver: driver.yaml
    startup_grace_s) is waited out, then the loop again; any other fault is asked at once: its
    refusal says why, which no wait would change."""
    t_end = time.monotonic() + wait_s
    if not now:
        missing = op.wait_ready([], wait_s, fault_ok=True)
        if not missing and _starting_fault(op):
            print(f"arm: the plant is in FAULT while it comes up ({op.engagement.reason}): waiting up to "
                  f"{max(0.0, t_end - time.monotonic()):.0f} s for it to clear", file=out, flush=True)
            op.spin_until(lambda: not _starting_fault(op), max(0.0, t_end - time.monotonic()))
            missing = op.wait_ready([], max(0.0, t_end - time.monotonic()), fault_ok=True)
        if missing:
            print(f"arm: not armed: the loop is not ready after {wait_s:g} s: missing {', '.join(missing)} "
                  "(uwarm arm --now arms without waiting)", file=out, flush=True)
            return 1
        if len(commanders := op.commanders()) > 1 and not take_over:
            print(f"arm: {len(commanders)} controllers publish {JOINT_COMMAND} ({', '.join(commanders)}): the first "
                  "to command after the arming is the plant's writer, the others' commands are refused (uwarm arm "
                  "--take-over hands over)", file=out, flush=True)
    trips = int(op.engagement.deadline_trips) if op.engagement is not None else 0
    was = _writer(op)
    service = ARM_RECOVER_SERVICE if recover else ARM_TAKE_OVER_SERVICE if take_over else ARM_SERVICE
    ok, msg = op.call(service, max(0.5, t_end - time.monotonic()))
    print(f"arm: {msg}", file=out, flush=True)
    if not ok:
        return 2 if ok is None else 1
    if msg.startswith("take-over"):
        deadline_s = float(op.engagement.deadline_s) if op.engagement is not None else 0.15
        new = _taken_over(op, was, 1.0 + WATCH_DEADLINES * deadline_s)
        if new is not None:
            print(f"arm: writer: {new} (was {was or 'none'})", file=out, flush=True)
            return 0
        why = op.engagement.reason if op.engagement is not None else "no engagement state"
        print(f"arm: no other controller took over: {why} (is another controller commanding?)", file=out, flush=True)
        return 1
    epoch = _epoch(msg)
    op.spin_until(lambda: op.engagement is not None and op.engagement.epoch == epoch, 2.0)
    deadline_s = float(op.engagement.deadline_s) if op.engagement is not None else 0.15
    why = op.watch_armed(epoch, WATCH_DEADLINES * deadline_s) if epoch is not None else None
    if why is None:
        if _writer(op):
            print(f"arm: writer: {_writer(op)}", file=out, flush=True)
        return 0
    e = op.engagement
    if e is not None and e.state != FAULT and int(e.deadline_trips) == trips:
        # Disarmed on purpose (a lockstep scenario that ended within the watch, a `uwarm disarm`):
        # the arming held; nothing says the loop failed.
        print(f"arm: then disarmed: {why}", file=out, flush=True)
        return 0
    print(f"arm: the plant did not stay armed: {why} (is a controller commanding?)", file=out, flush=True)
    return 1


def _news_in_flight(op: Operator, refusal: str) -> bool:
    """A start refused as 'not armed' while the plant says it is armed: the arming is on its way."""
    return "not armed" in refusal and op.engagement is not None and op.engagement.state == ARMED


def start(op: Operator, wait_s: float, source: str | None = None, out: Any = sys.stdout) -> int:
    if source:
        ok, msg = op.set_parameter("reference_node", "source", source, wait_s)
        if not ok:
            print(f"start: source '{source}' refused: {msg}", file=out, flush=True)
            return 2 if ok is None else 1
    t_end = time.monotonic() + wait_s
    op.spin_until(lambda: op.engagement is not None, min(wait_s, 3.0))  # the plant's word, to judge a refusal
    ok, msg = op.call(START_SERVICE, wait_s)
    while ok is False and time.monotonic() < t_end and (NO_POSE in msg or _news_in_flight(op, msg)):
        op.spin_until(lambda: False, 0.1)  # the reference has not seen the arm, or the arming, yet
        ok, msg = op.call(START_SERVICE, max(0.5, t_end - time.monotonic()))
    print(f"start: {msg}", file=out, flush=True)
    return 0 if ok else (2 if ok is None else 1)


def simple(op: Operator, service: str, label: str, wait_s: float, out: Any = sys.stdout) -> int:
    ok, msg = op.call(service, wait_s)
    print(f"{label}: {msg}", file=out, flush=True)
    return 0 if ok else (2 if ok is None else 1)


def engage(op: Operator, nodes: Sequence[str], wait_s: float, out: Any = sys.stdout) -> int:
    """Wait until the graph is up and the controller follows the plant, then arm and start."""
    t0 = time.monotonic()
    if missing := op.wait_ready(nodes, wait_s):
        print(f"engage: the graph is not ready after {wait_s:g} s: missing {', '.join(missing)}", file=out, flush=True)
        return 2
    print(f"engage: graph ready after {time.monotonic() - t0:.2f} s", file=out, flush=True)
    code = arm(op, wait_s, out)
    if code != 0:
        return code
    return start(op, wait_s, out=out)


def build_parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"uwarm {command}", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--wait", type=float, default=10.0, help="how long to wait for the graph, s (default 10)")
    if command == "start":
        parser.add_argument("--source", choices=("analytic", "trajectory", "planned"),
                            help="the reference source to start (default: reference_node's configured one)")
    if command == "engage":
        parser.add_argument("--nodes", default="", help="comma-separated node names that must be up first")
    if command == "disarm":
        parser.add_argument("--off", action="store_true",
                            help="torque off now (/plant/torque_off), not a hold: the arm sinks under its own "
                                 "weight")
    if command == "arm":
        parser.add_argument("--now", action="store_true",
                            help="arm at once, without waiting for a controller that follows the plant and says "
                                 "it is ready (a controller of your own)")
        how = parser.add_mutually_exclusive_group()
        how.add_argument("--recover", action="store_true",
                         help="arm a plant with a joint outside its position limits: the reference first "
                              "brings it back inside at the approach speed, then holds there")
        how.add_argument("--take-over", action="store_true",
                         help="armed: hand the plant over to another controller (the next command from another "
                              "publisher is the writer); disarmed: arm")
    return parser


COMMANDS = ("arm", "disarm", "hold", "start", "reset-faults", "engage")
SIMPLE = {"disarm": (DISARM_SERVICE, "disarm"), "hold": (HOLD_SERVICE, "hold"),
          "reset-faults": (RESET_FAULTS_SERVICE, "reset-faults")}


def main(command: str, argv: Sequence[str] | None = None) -> int:
    ns = build_parser(command).parse_args(list(argv or []))
    if not (ns.wait > 0):
        print(f"uwarm {command}: --wait must be > 0, got {ns.wait}", file=sys.stderr)
        return 2
    op = Operator(f"uwarm_{command.replace('-', '_')}")
    return run_bounded(op, lambda: run(
        op, command, ns.wait, now=getattr(ns, "now", False), source=getattr(ns, "source", None),
        nodes=[n for n in getattr(ns, "nodes", "").split(",") if n], recover=getattr(ns, "recover", False),
        take_over=getattr(ns, "take_over", False), off=getattr(ns, "off", False)))


def run(op: Operator, command: str, wait_s: float, out: Any = sys.stdout, now: bool = False,
        source: str | None = None, nodes: Sequence[str] = (), recover: bool = False, take_over: bool = False,
        off: bool = False) -> int:
    """One operator command (``COMMANDS``) on ``op``; its exit code, its answer printed to ``out``.
    The CLI and the live bridge's services (uwarm_tools.live_node) both go through here."""
    if command == "arm":
        return arm(op, wait_s, out, now=now, recover=recover, take_over=take_over)
    if command == "start":
        return start(op, wait_s, source, out=out)
    if command == "engage":
        return engage(op, nodes, wait_s, out)
    if command not in SIMPLE:
        raise ValueError(f"unknown operator command {command!r}; known: {', '.join(COMMANDS)}")
    service, label = (TORQUE_OFF_SERVICE, "torque off") if command == "disarm" and off else SIMPLE[command]
    return simple(op, service, label, wait_s, out)
