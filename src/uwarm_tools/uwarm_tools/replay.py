"""``uwarm replay``: republish a bag with its recorded timing, as ``ros2 bag play`` does.

    uwarm replay BAG [--rate X] [--loop] [--topics T [T ...]] [--start S] [--clock]
                     [--wait-for-subscribers S] [--no-progress]

BAG is a .mcap file or a bag directory (split files in order). Messages go out as the raw CDR
bytes that were recorded (rclpy's ``Publisher.publish`` takes ``bytes`` and publishes them
serialized), so nothing is decoded and every field is exactly as recorded.

* Timing: message k goes out at ``(log_time[k] - log_time[first]) / rate`` after the start, in
  file order (the recorder's arrival order). ``--start S`` skips the first S seconds of the bag.
* QoS per topic from the channel metadata (``offered_qos_profiles``): reliable only if every
  recorded publisher was, transient-local only if every one was (rosbag2's rule), keep-last 1000
  (the recorded depth is not on the wire; this is the depth the uwarm publishers use).
* ``--clock``: publishes ``/clock`` (rosgraph_msgs/Clock) with the log time of each message as it
  goes out, so nodes with use_sim_time follow the bag's time; the recorded /clock is then not
  replayed (two clocks would fight).
* Progress on stderr; SIGINT/SIGTERM stop cleanly (exit 0) after the last message out is acked.
* Exit codes: 0 done or interrupted, 1 the bag is damaged (played up to the damage), 2 bad
  arguments, an unknown topic in ``--topics`` (the error lists the bag's topics), an unreadable
  bag, or a type that cannot be imported.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from uwarm_core.names import CLOCK

from .bag import BagDamageError, BagError, TopicInfo, bag_topics, iter_raw

CLOCK = CLOCK
DEPTH = 1000
EXIT_OK, EXIT_DAMAGED, EXIT_ERROR = 0, 1, 2


class ReplayError(Exception):
    """The replay cannot start (bad arguments, unknown topic, unreadable bag)."""


def replay_qos(info: TopicInfo) -> Any:
    """The publisher QoS for a recorded topic (see the module docstring)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profiles = info.qos_profiles
    reliable = not profiles or all(p.get("reliability") == "reliable" for p in profiles)
    latched = bool(profiles) and all(p.get("durability") == "transient_local" for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _describe(topics: dict[str, TopicInfo]) -> str:
    return "\n".join(f"  {t} [{i.type_name or 'unknown type'}] {i.count} msgs" for t, i in sorted(topics.items()))


def select_topics(topics: dict[str, TopicInfo], wanted: list[str] | None, clock: bool) -> list[str]:
    """The topics to play; :class:`ReplayError` naming the unknown ones (and listing the bag's)."""
    if wanted:
        names = [w if w.startswith("/") else f"/{w}" for w in wanted]
        unknown = [n for n in names if n not in topics]
        if unknown:
            raise ReplayError(f"topic(s) not in the bag: {', '.join(unknown)}; the bag has:\n{_describe(topics)}")
    else:
        names = sorted(topics)
    if clock:
        names = [n for n in names if n != CLOCK]  # --clock publishes its own
    return names


class Player:
    """Publishes a bag's messages; :meth:`play` returns the damage met (empty if none)."""

    def __init__(self, node: Any, bag: Path, topics: dict[str, TopicInfo], play: list[str], *,
                 rate: float = 1.0, start_s: float = 0.0, clock: bool = False,
                 stop: threading.Event | None = None, progress: bool = True) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from .bag.msgdefs import import_message_class

        self.node, self.bag, self.rate, self.start_s = node, bag, rate, start_s
        self.stop = stop or threading.Event()
        self.progress = progress
        self.publishers: dict[str, Any] = {}
        for topic in play:
            try:
                msg_class = import_message_class(topics[topic].type_name)
            except (ImportError, AttributeError, ValueError) as exc:
                raise ReplayError(f"{topic}: cannot import its type {topics[topic].type_name!r} ({exc}); "
                                  "leave it out with --topics") from exc
            self.publishers[topic] = node.create_publisher(msg_class, topic, replay_qos(topics[topic]))
        self.count = sum(topics[t].count for t in play)
        self._clock_msg = Clock if clock else None
        # Reliable and latched: matches best-effort (rclpy's time source) and reliable readers alike.
        self.clock_pub = node.create_publisher(Clock, CLOCK, QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL)) if clock else None
        self.published = 0

    def wait_for_subscribers(self, timeout_s: float) -> list[str]:
        """Wait until every publisher has a reader (or the timeout); returns the topics without one."""
        deadline = time.monotonic() + timeout_s
        while not self.stop.is_set():
            missing = [t for t, p in self.publishers.items() if p.get_subscription_count() == 0]
            if not missing or time.monotonic() >= deadline:
                return missing
            self.stop.wait(0.05)
        return []

    def play_once(self) -> list[BagDamageError]:
        damage: list[BagDamageError] = []
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=self.count, unit="msg", desc=f"replay {self.bag.name}", file=sys.stderr,
                       mininterval=0.25, leave=True)
        first: int | None = None
        start_ns = 0
        wall0 = 0.0
        last_clock: int | None = None
        try:
            for raw in iter_raw(self.bag, recover=True, damage=damage):
                if first is None:
                    first = raw.log_time_ns  # the bag's start: --start counts from here
                    start_ns = first + round(self.start_s * 1e9)
                    wall0 = time.monotonic()
                pub = self.publishers.get(raw.topic)
                if pub is None or raw.log_time_ns < start_ns:
                    continue
                due = wall0 + (raw.log_time_ns - start_ns) / 1e9 / self.rate
                delay = due - time.monotonic()
                if delay > 0 and self.stop.wait(delay):
                    break
                if self.stop.is_set():
                    break
                if self.clock_pub is not None and raw.log_time_ns != last_clock:
                    msg = self._clock_msg()
                    msg.clock.sec, msg.clock.nanosec = divmod(raw.log_time_ns, 1_000_000_000)
                    self.clock_pub.publish(msg)
                    last_clock = raw.log_time_ns
                pub.publish(raw.data)
                self.published += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix_str(f"bag t = {(raw.log_time_ns - first) / 1e9:.2f} s", refresh=False)
        finally:
            if bar is not None:
                bar.close()
        return damage

    def flush(self, timeout_s: float = 3.0) -> None:
        """Wait until reliable readers acknowledged what was published (a recorder gets all of it)."""
        from rclpy.duration import Duration

        for pub in [*self.publishers.values(), *([self.clock_pub] if self.clock_pub else [])]:
            pub.wait_for_all_acked(Duration(seconds=timeout_s))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwarm replay", description="Republish a bag with its recorded timing")
    parser.add_argument("bag", type=Path, help="a .mcap file or a bag directory")
    parser.add_argument("--rate", type=float, default=1.0, metavar="X", help="speed factor (default 1.0)")
    parser.add_argument("--loop", action="store_true", help="play again and again until interrupted")
    parser.add_argument("--topics", nargs="+", default=None, metavar="T", help="play only these topics")
    parser.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the bag's first S seconds")
    parser.add_argument("--clock", action="store_true", help="publish /clock from the messages' log times")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="before playing, wait up to S s until every topic has a reader (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ns = parser.parse_args(argv)
    if not ns.rate > 0:
        print(f"uwarm replay: error: --rate must be > 0, got {ns.rate}", file=sys.stderr)
        return EXIT_ERROR
    if ns.start < 0:
        print(f"uwarm replay: error: --start must be >= 0, got {ns.start}", file=sys.stderr)
        return EXIT_ERROR
    try:
        topics = bag_topics(ns.bag)
        if not topics:
            raise ReplayError(f"{ns.bag}: no topics in the bag")
        play = select_topics(topics, ns.topics, ns.clock)
    except (BagError, ReplayError) as exc:
        print(f"uwarm replay: error: {exc}", file=sys.stderr)
        return EXIT_ERROR

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from uwarm_ros.rosutil import init_rclpy

    stop = threading.Event()
    # Own handlers: rclpy's would shut the context down under a publish; we stop between messages.
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    init_rclpy(args=None, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = EXIT_OK
    try:
        node = rclpy.create_node("uwarm_replay")
        player = Player(node, ns.bag, topics, play, rate=ns.rate, start_s=ns.start, clock=ns.clock, stop=stop,
                        progress=not ns.no_progress)
        if ns.wait_for_subscribers > 0:
            missing = player.wait_for_subscribers(ns.wait_for_subscribers)
            if missing:
                print(f"uwarm replay: no reader for {', '.join(missing)} after {ns.wait_for_subscribers:g} s; "
                      "playing anyway", file=sys.stderr)
        while not stop.is_set():
            damage = player.play_once()
            if damage:
                print(f"uwarm replay: warning: {damage[0]}; played up to the damage", file=sys.stderr)
                code = EXIT_DAMAGED
            if not ns.loop or damage:
                break
        player.flush()
        print(f"uwarm replay: {player.published} messages published"
              + (" (interrupted)" if stop.is_set() else ""), file=sys.stderr)
    except ReplayError as exc:
        print(f"uwarm replay: error: {exc}", file=sys.stderr)
        code = EXIT_ERROR
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in old.items():
            signal.signal(s, handler)
    return code


if __name__ == "__main__":
    sys.exit(main())
