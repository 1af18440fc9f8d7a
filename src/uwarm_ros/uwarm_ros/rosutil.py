"""The little every uwarm node needs from rclpy: parameters as a flat dict, stamps, a main().

Nodes are thin adapters; this keeps their boilerplate in one place. Only nodes (and the
tools that talk to a graph) import uwarm_ros; the pure cores import uwarm_core.
"""

from __future__ import annotations

import array
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from uwarm_core.config import ConfigError
from uwarm_core.events import EventSink
from uwarm_core.names import ROBOT_DESCRIPTION, RUN_CONFIG

if TYPE_CHECKING:
    from uwarm_core.model import ArmParams
    from uwarm_core.urdf import JointLimits

# The control loop's topics. Subscribers: reliable (a lockstep sim must not lose a step) and
# volatile (a controller must never act on replayed history).
STATE_QOS = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                       durability=QoSDurabilityPolicy.VOLATILE)
# Publishers: the same, but transient-local with a deep history, so a recorder whose DDS match
# completes a moment after discovery (or after a restart) still gets the first messages. Volatile
# subscribers (the nodes above) are compatible and see no history; the recorder asks for it.
PUBLISH_QOS = QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


# Fast DDS participant defaults: discovery that does not wait 3 s for a periodic announcement.
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_discovery.xml")
# Asynchronous publishing and UDPv4 only: a control loop's publish() must never wait on a reader
# being matched or on the shared-memory transport (measurements: docs/decisions.md, "Middleware").
# Defaults only: a variable set in the environment wins.
MIDDLEWARE_ENV = {"RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
                  "FASTRTPS_DEFAULT_PROFILES_FILE": str(FASTDDS_PROFILE)}


def middleware_env() -> None:
    """Apply ``MIDDLEWARE_ENV`` (before rclpy.init: the middleware reads it at context creation)."""
    for key, value in MIDDLEWARE_ENV.items():
        os.environ.setdefault(key, value)


def init_rclpy(**kwargs: Any) -> None:
    """``rclpy.init`` with the project's middleware defaults; every uwarm process starts here."""
    middleware_env()
    rclpy.init(**kwargs)


def node_params(node: Node) -> dict[str, Any]:
    """Every parameter of the node that has a value (params files, -p overrides, declared defaults) as
    ``{dotted.name: value}``; arrays as lists, as a params file gives them."""
    return {name: p.value.tolist() if isinstance(p.value, array.array) else p.value
            for name, p in node.get_parameters_by_prefix("").items() if p.value is not None}


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def spin_until(node: Node, condition: Callable[[], bool], timeout_s: float, step_s: float = 0.02,
               executor: Executor | None = None) -> bool:
    """Spin ``node`` (or ``executor``, the node's own) until ``condition()`` holds (True) or ``timeout_s`` of
    wall time passes (False)."""
    t_end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > t_end:
            return False
        if executor is not None:
            executor.spin_once(timeout_sec=step_s)
        else:
            rclpy.spin_once(node, timeout_sec=step_s)
    return True


def log_at(logger: Any, level: str, text: str) -> None:
    """Log ``text`` at ``level`` (error | warning | info): one call site per severity, as rclpy requires."""
    if level == "error":
        logger.error(text)
    elif level == "warning":
        logger.warning(text)
    else:
        logger.info(text)


def event_sink(logger: Any) -> EventSink:
    """A pure core's event sink (uwarm_core.events) that writes to a ROS logger."""
    return lambda level, text: log_at(logger, level, text)


def _interrupt(signum: int, _frame: Any) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):  # once: the cleanup must not be interrupted
        signal.signal(sig, signal.SIG_IGN)
    raise KeyboardInterrupt(f"signal {signum}")


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             body: Callable[[Node], int | None] | None = None) -> int:
    """Init rclpy, build the node, spin (or run ``body``), shut down cleanly.

    A configuration error is printed with its key and range and exits 2, so a launcher sees
    a node that died at start. SIGINT or SIGTERM ends the node with 0, through our own handler
    rather than rclpy's: rclpy's shuts the context down at once, so a node could not say its last
    word (a plant's "disarmed: stopping", ``on_stop``) on the way out. Ours raises
    KeyboardInterrupt in the main thread (every spin loop here wakes at least every 0.5 s) and
    ignores a second signal, so the cleanup runs whole; the launcher's SIGKILL stays the backstop.
    """
    from rclpy.signals import SignalHandlerOptions

    argv = list(args) if args is not None else sys.argv
    try:
        init_rclpy(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _interrupt)
    except Exception as exc:
        print(f"error: cannot start: {exc}", file=sys.stderr, flush=True)
        return 2
    node: Node | None = None
    code = 0
    try:
        node = factory()
        if body is None:
            spin_until_shutdown(node)
        else:
            code = int(body(node) or 0)
    except ConfigError as exc:
        print(f"[{getattr(node, 'get_name', lambda: 'node')()}] configuration error: {exc}",
              file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except Exception as exc:
        if rclpy.ok():
            raise
        # SIGINT shuts the context down from rclpy's signal thread while a callback may still be
        # inside rclpy, which then raises from it (docs/decisions.md, "Stopping"). After a shutdown
        # request that is the shutdown, not a failure.
        print(f"[{getattr(node, 'get_name', lambda: 'node')()}] stopped during a callback: "
              f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        code = 0
    finally:
        if node is not None:
            on_stop = getattr(node, "on_stop", None)
            if callable(on_stop):  # a last word before the flush, e.g. a plant's "disarmed: stopping"
                try:
                    on_stop()
                except Exception as exc:  # a context already shut down: nothing more can be said
                    print(f"[{node.get_name()}] on_stop: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            flush_publishers(node)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


SHUTDOWN_POLL_S = 0.5


def spin_until_shutdown(node: Node, executor: Executor | None = None) -> None:
    """``rclpy.spin``, but the wait is bounded so a shutdown is noticed within ``SHUTDOWN_POLL_S``.

    rclpy's signal handler triggers the executors' guard condition and only then shuts the
    context down, in C (the executor's Python on_shutdown wake never runs). An executor that
    wakes in between finds the context still ok and waits again; if nothing else ever wakes it
    (a node with no timer of its own on the executor), SIGINT/SIGTERM never ends the process.
    """
    executor = executor or rclpy.get_global_executor()
    executor.add_node(node)
    try:
        while executor.context.ok():
            executor.spin_once(timeout_sec=SHUTDOWN_POLL_S)
    finally:
        executor.remove_node(node)


def flush_publishers(node: Node, timeout_s: float = 1.0) -> bool:
    """Wait (at most ``timeout_s`` in all) until reliable readers acknowledged everything published.

    Asynchronous publishing (``MIDDLEWARE_ENV``) leaves the last samples in the writer's queue
    for a moment; a node that exits at once would take them along (seen: a bag one state short).
    """
    from rclpy.duration import Duration

    t_end = time.monotonic() + timeout_s
    ok = True
    for pub in list(node.publishers):
        left = t_end - time.monotonic()
        try:
            ok = pub.wait_for_all_acked(Duration(nanoseconds=max(0, int(left * 1e9)))) and ok
        except Exception:  # a publisher already torn down by the shutdown has nothing left to send
            continue
    return ok


RUN_CONFIG_TOPIC = RUN_CONFIG
# A state published once: reliable, transient-local, depth 1 (robot_state_publisher's
# /robot_description), so every reader, a late one or a recorder, gets the last sample.
LATCHED_QOS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


def publish_latched(node: Node, topic: str, text: str) -> None:
    """One std_msgs/String on ``topic``, latched (``LATCHED_QOS``), its publisher kept with the node."""
    from std_msgs.msg import String

    pub = node.create_publisher(String, topic, LATCHED_QOS)
    pub.publish(String(data=text))
    # keep it alive: latched data lives with the publisher
    node.__dict__.setdefault("_uwarm_latched", []).append(pub)


def publish_run_config(node: Node, package: str, extra: dict[str, Any] | None = None) -> None:
    """Publish the node's whole configuration once, latched, so every bag carries it.

    One std_msgs/String per node on ``/uwarm/run_config``: YAML with the node name, its
    package and version, and every parameter, so a report can show a run's gains and scenario
    from the bag alone (on the rig too, where there is no launcher to ask).
    """
    from importlib.metadata import PackageNotFoundError, version

    import yaml

    try:
        pkg_version = version(package.replace("_", "-"))
    except PackageNotFoundError:
        pkg_version = "unknown"
    doc = {"node": node.get_fully_qualified_name(), "package": package, "version": pkg_version,
           "source": os.environ.get("UWARM_SOURCE_VERSION", "unknown"),
           "parameters": {k: (list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v)
                          for k, v in sorted(node_params(node).items())}}
    doc.update(extra or {})
    publish_latched(node, RUN_CONFIG_TOPIC, yaml.safe_dump(doc, sort_keys=False))


def publish_robot_description(node: Node, arm: ArmParams, limits: JointLimits) -> None:
    """The plant's URDF (uwarm_core.urdf) on ``/robot_description``, once, latched."""
    from uwarm_core import urdf

    publish_latched(node, ROBOT_DESCRIPTION, urdf.to_xml(urdf.describe(arm, limits)))


def make_node_options() -> dict[str, Any]:
    """Parameters come from params files; declare whatever they hold (``uwarm_ros.params.declare_params``
    then describes the node's declared ones and declares the rest)."""
    return {"automatically_declare_parameters_from_overrides": True, "allow_undeclared_parameters": True}
