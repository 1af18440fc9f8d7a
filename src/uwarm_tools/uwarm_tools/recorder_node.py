"""recorder_node: every topic of the graph (or a chosen set) into one MCAP bag, rosbag2 layout.

    python -m uwarm_tools.recorder_node --ros-args -p output_dir:=bags/run1 [-p run_name:=run1]
        [-p compression:=zstd|lz4|none] [-p topics:="[/a,/b]"] [-p exclude:="[/c]"]
        [-p discovery_period_s:=0.1] [-p use_sim_time:=true]
        [-p split_size_mb:=0.0] [-p split_duration_s:=0.0] [-p flush_period_s:=0.5]
        [-p queue_size:=10000] [-p chunk_size_kb:=1024]

The bag is ``<output_dir>/<run_name>.mcap`` plus ``metadata.yaml`` (so the directory is a
rosbag2 bag); split (``split_size_mb`` / ``split_duration_s`` > 0) it is ``<run_name>_0.mcap``,
``<run_name>_1.mcap``, ..., as rosbag2 names split files. Files of an earlier run with the same
name are removed first (with a warning), so the directory holds one run. With ``resume_after``
(the launcher's restart of a recorder that died) the run's files are kept and this recorder writes
its next ones, ``<run_name>_<n>.mcap``, the gap stated in their metadata (uwarm_tools.bag.parts). Topics are found by
polling the graph and recorded with raw (CDR) subscriptions, so no message is deserialized. A
topic is subscribed once it has a publisher, with a QoS that matches all of them (rosbag2's
rule); the offered profiles go into the channel metadata.
Messages a publisher sends before that match (a discovery period or so) are not seen, as with
``ros2 bag record``. log_time is the node clock (sim time under use_sim_time);
publish_time is the header stamp when the type starts with a std_msgs/Header, else log_time.

/rosout and /parameter_events are recorded like any topic: both are low rate, and the logs
and parameter changes of a run are what one wants next to its data; ``exclude`` drops them.
Hidden topics (a name token starting with "_") are skipped unless listed in ``topics``.

Never blocking the graph: the subscription callbacks only put the raw bytes into a bounded
queue (``queue_size`` messages); a writer thread compresses, writes and fsyncs. When the queue is
full a message is dropped and counted, never waited for. Drops (and the messages DDS itself
reports lost, where the middleware supports that event) are logged and written into the bag's
rosbag2 metadata, ``custom_data``: ``dropped_messages`` (total), ``dropped_messages_by_topic`` and
``lost_messages_by_topic`` (JSON maps).

Crash safety: the writer thread closes the open chunk and fsyncs every ``flush_period_s``
(0.5 s), so after a ``kill -9`` the bag is readable up to at most that long before the kill
(``uwarm report`` reads it up to the damage and says where; there is no metadata.yaml then).

SIGINT/SIGTERM: stop discovery, drain what DDS already delivered, write what is queued, close
the file (summary, footer, fsync), log the count per topic and the drops, exit 0.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from uwarm_core.loop_stats import WARN
from uwarm_ros.diagnostics import DiagnosticsPublisher
from uwarm_ros.params import declare_params
from uwarm_ros.rosutil import init_rclpy, make_node_options

from .bag import COMPRESSIONS, BagError, BagWriter, cdr, msgdefs
from .bag.parts import run_files
from .bag.summary import earlier_parts
from .recorder_params import RECORDER_NODE
from .recording import QueuedBagWriter

# Deep enough that a burst (or a slow disk) never overflows the reader queue at rig rates.
SUB_DEPTH = 1000
DRAIN_IDLE_S = 0.3  # after a stop signal: keep taking messages until none came for this long
DRAIN_MAX_S = 3.0
QOS_RECHECK_TICKS = 10  # look for incompatible late publishers every this many discovery ticks
DRAIN_BATCH = 200  # extra messages a callback takes from its own reader (then others get a turn)


class RecorderConfigError(Exception):
    """Bad parameters: the recorder cannot start."""


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """A publisher's offered QoS in the form :func:`uwarm_tools.bag.normalize_qos` takes."""
    return {
        "history": int(qos.history),
        "depth": int(qos.depth),
        "reliability": int(qos.reliability),
        "durability": int(qos.durability),
        "deadline": qos.deadline.nanoseconds,
        "lifespan": qos.lifespan.nanoseconds,
        "liveliness": int(qos.liveliness),
        "liveliness_lease_duration": qos.liveliness_lease_duration.nanoseconds,
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def request_qos(offered: list[QoSProfile]) -> QoSProfile:
    """A subscription QoS that matches every publisher (rosbag2's adapt_request_to_offers)."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUB_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class _Recorded:
    __slots__ = ("has_header", "reliable", "subscription", "type_name", "warned")

    def __init__(self, type_name: str, has_header: bool, reliable: bool) -> None:
        self.type_name = type_name
        self.has_header = has_header
        self.reliable = reliable
        self.subscription: Any = None
        self.warned = False


def _stale_files(base: Path) -> list[Path]:
    """Files of an earlier run with this name: ``<run>.mcap``, ``<run>_<i>.mcap``, metadata.yaml."""
    meta = base.parent / "metadata.yaml"
    return [*run_files(base), *([meta] if meta.exists() else [])]


class RecorderNode(Node):
    """Records the graph's topics into one run's bag. Over 200 lines because the subscriptions, the writer,
    a restarted recorder's parts and the stop's flush are one recording's state, on one executor; the
    files are uwarm_tools.bag's."""

    def __init__(self, **kwargs: Any) -> None:
        # The files' parameters, described; numbers of either type (recorder_params), read by _number.
        super().__init__("recorder_node", **{**make_node_options(), **kwargs})
        self.params = declare_params(self, RECORDER_NODE)

        output_dir = str(self.params["output_dir"] or "")
        if not output_dir:
            raise RecorderConfigError("parameter output_dir is required (the run's directory, bags/<run>)")
        out = Path(output_dir).expanduser()
        run_name = str(self.params["run_name"] or "") or out.resolve().name
        compression = str(self.params["compression"])
        if compression not in COMPRESSIONS:
            raise RecorderConfigError(f"compression must be one of {sorted(COMPRESSIONS)}: {compression!r}")
        self._only = set(self._string_array("topics"))
        self._exclude = set(self._string_array("exclude"))
        period = self._number("discovery_period_s")
        split_mb = self._number("split_size_mb")
        split_s = self._number("split_duration_s")
        flush_s = self._number("flush_period_s")
        queue_size = int(self._number("queue_size"))
        chunk_kb = int(self._number("chunk_size_kb"))

        self.bag_path = out / f"{run_name}.mcap"
        resume_after = str(self.params["resume_after"] or "")
        earlier = None
        if resume_after:
            # Read before anything is subscribed: a scan of the killed file (zstd chunks, ~1 s per 100 MB).
            earlier = earlier_parts(self.bag_path)
            end = "no message" if earlier.end_ns is None else f"its last message at {earlier.end_ns / 1e9:.3f} s"
            self.get_logger().warn(f"resuming run {run_name} after {resume_after}: its files so far "
                                   f"{earlier.names or 'none'}, {end}; the gap is stated in the next file")
        else:
            for stale in _stale_files(self.bag_path):
                self.get_logger().warn(f"overwriting {stale} (an earlier run named {run_name})")
                stale.unlink()
        try:
            bag = BagWriter(self.bag_path, compression=compression, chunk_size=chunk_kb * 1024,
                            metadata_yaml=True, split_size_bytes=int(split_mb * 1024 * 1024),
                            split_duration_ns=int(split_s * 1e9), continues=earlier, gap_reason=resume_after)
        except (OSError, BagError) as exc:
            raise RecorderConfigError(f"cannot create {self.bag_path}: {exc}") from exc
        self.writer = QueuedBagWriter(bag, max_queue=queue_size, flush_period_s=flush_s,
                                      on_error=self._on_writer_error)
        self._topics: dict[str, _Recorded] = {}
        self._ignored: set[str] = set()  # topics that can never be recorded (bad type, filtered)
        self._warned_types: set[str] = set()
        self.lost: dict[str, int] = {}  # messages DDS reported lost, per topic
        self._ticks = 0
        self.received = 0
        self._closed = False
        # Steady clock: under use_sim_time a ROS-time timer would not fire before /clock moves,
        # and a lockstep sim only starts /clock once every peer (this one too) has subscribed.
        self._timer = self.create_timer(period, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        first = bag.current_path
        split = (f"; split at {split_mb:g} MiB" if split_mb else "") \
            + (f"; split every {split_s:g} s" if split_s else "")
        self.get_logger().info(
            f"recording to {first} ({compression}{split}; flush every {flush_s:g} s, queue {queue_size}); "
            f"topics: {sorted(self._only) or 'all'}, exclude: {sorted(self._exclude) or 'none'}"
        )
        self._discover()
        self._rate_mark = (time.monotonic(), 0)
        self._drops_seen = 0
        self.diag = DiagnosticsPublisher(self, None, hardware_id="recorder", extra=self._health, level=self._level)

    def _health(self) -> dict[str, Any]:
        now = time.monotonic()
        (t, n), self._rate_mark = self._rate_mark, (now, self.received)
        return {"messages_per_s": (self.received - n) / max(now - t, 1e-9), "received": self.received,
                "topics": len(self._topics), "dropped": sum(self.writer.dropped.values()),
                "lost": sum(self.lost.values()), "queue_peak": self.writer.max_pending,
                "queue_size": self.writer.max_queue, "bag": str(self.bag_path)}

    def _level(self) -> tuple[int, str]:
        dropped = sum(self.writer.dropped.values()) + sum(self.lost.values())
        new, self._drops_seen = dropped - self._drops_seen, dropped
        return (WARN, f"{new} message(s) dropped in the last second") if new else (0, f"recording {self.bag_path.name}")

    def _number(self, name: str) -> float:
        """A number of either type, at least its declared lower bound (above it, if open)."""
        value, lo = self.params[name], RECORDER_NODE[name].lo
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RecorderConfigError(f"{name} must be a number, got {value!r}")
        if name.startswith("split_") and value == 0:
            return 0.0  # 0 = no split
        if value < lo:
            raise RecorderConfigError(f"{name} = {value} is out of range; allowed: >= {lo:g}"
                                      + (" (or 0: no split)" if name.startswith("split_") else ""))
        if RECORDER_NODE[name].lo_open and value == lo:
            raise RecorderConfigError(f"{name} must be > {lo:g}, got {float(value)}")
        return float(value)

    def _string_array(self, name: str) -> list[str]:
        value = self.params.get(name)
        # Relative names resolve against the root namespace, as the graph reports them.
        return [v if v.startswith("/") else f"/{v}" for v in (str(v).strip() for v in value or []) if v]

    # -- discovery

    def _wanted(self, topic: str) -> bool:
        if topic in self._exclude:
            return False
        if self._only:
            return topic in self._only
        return not topic_or_service_is_hidden(topic)

    def _discover(self) -> None:
        if self._closed:
            return
        self._ticks += 1
        for topic, types in self.get_topic_names_and_types():
            if topic in self._topics or topic in self._ignored:
                continue
            if not self._wanted(topic):
                self._ignored.add(topic)
                continue
            if len(types) != 1:
                if topic not in self._warned_types:
                    self._warned_types.add(topic)
                    self.get_logger().warn(f"{topic} has several types {types}: not recorded for now")
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue  # only subscribers so far: the publishers' QoS decides ours
            self._subscribe(topic, types[0], pubs)
        if self._ticks % QOS_RECHECK_TICKS == 0:
            self._check_late_publishers()

    def _subscribe(self, topic: str, type_name: str, pubs: list[Any]) -> None:
        try:
            msg_class = msgdefs.import_message_class(type_name)
        except (ImportError, AttributeError, msgdefs.MsgDefError) as exc:
            self._ignored.add(topic)
            self.get_logger().error(f"{topic}: cannot import {type_name} ({exc}); not recorded")
            return
        offered = [p.qos_profile for p in pubs]
        qos = request_qos(offered)
        type_hash = str(pubs[0].topic_type_hash) if getattr(pubs[0], "topic_type_hash", None) else ""
        self.writer.add_topic(topic, type_name, [qos_to_dict(q) for q in offered], type_hash=type_hash)
        reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        entry = _Recorded(type_name, msgdefs.starts_with_header(type_name), reliable)
        events = SubscriptionEventCallbacks(message_lost=partial(self._on_lost, topic))
        try:
            entry.subscription = self.create_subscription(
                msg_class, topic, partial(self._on_message, topic), qos, raw=True, event_callbacks=events)
        except Exception:  # an rmw without the message-lost event: record without it
            entry.subscription = self.create_subscription(
                msg_class, topic, partial(self._on_message, topic), qos, raw=True)
        self._topics[topic] = entry
        self.get_logger().info(
            f"recording {topic} [{type_name}] from {len(pubs)} publisher(s), "
            f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}"
        )

    def _check_late_publishers(self) -> None:
        for topic, entry in self._topics.items():
            if entry.warned or not entry.reliable:
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs):
                entry.warned = True
                self.get_logger().warn(
                    f"{topic}: a best-effort publisher joined after the subscription was made reliable; "
                    "its messages are not recorded"
                )

    # -- recording (the callback only queues: see uwarm_tools.recording)

    def _on_message(self, topic: str, data: bytes) -> None:
        if self._closed:
            return
        entry = self._topics[topic]
        self._queue(topic, entry, data)
        # Take what else this reader holds before going back to the executor: one executor round
        # per message is what limits a Python subscriber's rate, and a reader that falls behind
        # loses the oldest samples of its keep-last history without anyone noticing.
        sub = entry.subscription
        for _ in range(DRAIN_BATCH):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
            except Exception:  # destroyed under us (shutdown): the executor's own rule
                return
            if taken is None:
                return
            self._queue(topic, entry, taken[0])

    def _queue(self, topic: str, entry: _Recorded, data: bytes) -> None:
        log_time = self.get_clock().now().nanoseconds
        publish = cdr.header_stamp_ns(data) if entry.has_header else None
        self.received += 1
        if not self.writer.put(topic, data, log_time, publish if publish is not None else log_time):
            self.get_logger().warn(
                f"writer queue full ({self.writer.max_queue} messages): dropping; "
                f"{sum(self.writer.dropped.values())} dropped so far", throttle_duration_sec=1.0)

    def _on_lost(self, topic: str, info: Any) -> None:
        change = int(getattr(info, "total_count_change", 0))
        if change > 0:
            self.lost[topic] = self.lost.get(topic, 0) + change
            self.get_logger().warn(f"{topic}: DDS reports {change} message(s) lost", throttle_duration_sec=1.0)

    def _on_writer_error(self, exc: BaseException) -> None:
        self.get_logger().error(f"writing {self.writer.bag.current_path} failed: {exc!r}; "
                                "recording stopped, what was flushed is readable")

    def close(self) -> dict[str, int]:
        """Write what is queued, close the bag (idempotent) and log what was recorded and lost."""
        if self._closed:
            return self.writer.bag.counts
        self._closed = True
        self._timer.cancel()
        dropped = dict(self.writer.dropped)
        custom = {
            "dropped_messages": str(sum(dropped.values())),
            "dropped_messages_by_topic": json.dumps(dropped, sort_keys=True),
            "lost_messages_by_topic": json.dumps(self.lost, sort_keys=True),
        }
        log = self.get_logger()
        try:
            self.writer.close(custom_data=custom)
        except (OSError, BagError, TimeoutError) as exc:
            log.error(f"closing the bag failed: {exc}")
        counts = self.writer.bag.counts
        total = sum(counts.values())
        lines = "".join(f"\n  {t}: {n}" for t, n in sorted(counts.items()))
        files = ", ".join(p.name for p in self.writer.bag.files)
        log.info(f"closed {self.bag_path.parent} ({files}): {total} messages on {len(counts)} topics{lines}")
        if dropped:
            log.warn(f"dropped {sum(dropped.values())} message(s) (writer queue full): "
                     + ", ".join(f"{t}: {n}" for t, n in sorted(dropped.items())))
        else:
            log.info(f"dropped 0 messages (queue peak {self.writer.max_pending} of {self.writer.max_queue})")
        if self.lost:
            log.warn("DDS reported lost: " + ", ".join(f"{t}: {n}" for t, n in sorted(self.lost.items())))
        never = sorted(self._only - set(self._topics))
        if never:
            log.warn(f"requested topics never seen (no publisher appeared): {never}")
        return counts


def _drain(executor: SingleThreadedExecutor, node: RecorderNode) -> None:
    """Take what DDS already delivered (publishers usually stop just before we do)."""
    start = last_change = time.monotonic()
    seen = node.received
    while True:
        now = time.monotonic()
        if now - last_change >= DRAIN_IDLE_S or now - start >= DRAIN_MAX_S:
            return
        executor.spin_once(timeout_sec=0.05)
        if node.received != seen:
            seen, last_change = node.received, time.monotonic()


def main(args: list[str] | None = None) -> int:
    # Own signal handling: rclpy's would shut the context down at once and we could no longer
    # take the messages still queued; we stop, drain, close, then shut down.
    init_rclpy(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node: RecorderNode | None = None
    code = 0
    try:
        node = RecorderNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok():
            _drain(executor, node)
    except RecorderConfigError as exc:
        print(f"recorder_node: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in old.items():
            signal.signal(s, handler)
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv))
