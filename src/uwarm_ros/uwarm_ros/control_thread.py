"""The control path on a thread and wait set of its own, outside the node's executor.

rclpy's executors rebuild their wait set from every entity of the node on each wake-up and run
each callback through a Task, and a parameter request or /diagnostics report in the queue delays
the sample behind it: about 0.5 ms per hop on the rig's machine (docs/decisions.md, "Control thread").

:class:`ControlThread` serves a few subscriptions (and optionally a periodic deadline) of a node
from one dedicated thread, using the same rclpy wait-set calls as ``rclpy.wait_for_message``.
The subscriptions belong to the node (graph introspection shows them under it) but sit in a
callback group the executor never runs, so exactly one thread takes their messages. The rest of
the node (parameters, timers, diagnostics) stays on the executor; what both sides touch is
guarded by :attr:`ControlThread.lock`, held for every callback of this thread.

Real-time details: under SCHED_FIFO the thread runs one priority above the node's other
threads; the interpreter's GIL switch interval is cut to 0.5 ms (CPython's default, 5 ms, is
how long a waking control thread may wait for the GIL while another thread runs Python). An
exception in a callback stops the thread and is re-raised on the executor (via a guard
condition), so the node fails as it would in an executor callback.

Stall dumps: with ``UWARM_STALL_DUMP_S`` set (seconds), every thread's Python stack is written to
the node's stderr (its log) whenever the loop has not come round that long after its wait was
due to end: a blocked publish, a long callback, or a wake-up the thread never got
(:mod:`.stall_watch`: it works when Python itself is stuck too). A node has one ControlThread.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from uwarm_core.names import CLOCK

from .publisher_gid import GidTaker
from .stall_watch import StallWatch

SWITCH_INTERVAL_S = 0.0005
IDLE_WAKE_NS = 100_000_000  # without a deadline, wake this often to notice a shutdown
STALL_DUMP_ENV = "UWARM_STALL_DUMP_S"


def stall_dump_s() -> float:
    """``UWARM_STALL_DUMP_S`` in seconds (0 or unset: off); anything else is a clear error."""
    raw = os.environ.get(STALL_DUMP_ENV, "").strip()
    try:
        value = float(raw) if raw else 0.0
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{STALL_DUMP_ENV}={raw!r}: expected seconds >= 0 (0 or unset: no stall dumps)")
    return value


class _NotInExecutor(CallbackGroup):
    """A callback group whose entities no executor runs: the control thread takes them."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


class ControlThread:
    """Subscriptions (and a periodic deadline) of ``node`` served from one dedicated thread."""

    def __init__(self, node: Node, name: str = "control") -> None:
        self.node = node
        self.name = name
        self.lock = threading.RLock()
        self._group = _NotInExecutor()
        self._subs: list[tuple[Any, Callable[..., None]]] = []
        self._takers: dict[int, GidTaker] = {}  # by subscription: those taken with the publisher's GID
        self._period_ns = 0
        self._on_deadline: Callable[[], None] | None = None
        self._next_ns = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._wake = node.create_guard_condition(lambda: None, callback_group=self._group)
        # On the executor: raises this thread's failure, or wakes it to notice a shutdown.
        self._fail_gc = node.create_guard_condition(self.raise_failure)
        self._stall: StallWatch | None = None
        self.stall_dump_file: Any = sys.__stderr__  # where a stall dump goes: the node's log

    def subscribe(self, msg_type: Any, topic: str, qos: Any, callback: Callable[..., None],
                  publisher_gid: bool = False) -> Any:
        """Like ``node.create_subscription``, but ``callback`` runs on this thread, under ``lock``;
        with ``publisher_gid``, as ``callback(msg, gid)``: the GID of the publisher that sent it."""
        if self._thread is not None:
            raise RuntimeError("ControlThread.subscribe after start()")
        sub = self.node.create_subscription(msg_type, topic, lambda _msg: None, qos, callback_group=self._group)
        self._subs.append((sub, callback))
        if publisher_gid:
            self._takers[id(sub)] = GidTaker(sub)
        return sub

    def take_clock(self) -> None:
        """Serve the node's ``/clock`` subscription (``use_sim_time``) from this thread too.

        Otherwise the executor wakes for /clock at every tick, right beside the state, and the two
        threads contend for the GIL exactly when the sample is due. The subscription is rclpy's
        TimeSource's own (same topic, QoS and callback), moved into this thread's group; that
        touches TimeSource's private ``_clock_sub`` (rclpy pinned in requirements/lock.txt; the
        sim-time tests fail if this stops working).
        """
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        source = self.node._time_source
        if getattr(source, "_clock_sub", None) is None:
            return  # wall time: nothing to move
        self.node.destroy_subscription(source._clock_sub)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # TimeSource's
        source._clock_sub = self.subscribe(Clock, CLOCK, qos, source.clock_callback)

    def every(self, period_s: float, callback: Callable[[], None]) -> None:
        """Call ``callback`` (under ``lock``) at absolute deadlines ``period_s`` apart on the steady clock.

        A deadline missed by more than a period is not caught up: the next is one period from now
        (the callback sees the long interval and counts the miss).
        """
        self._period_ns = round(period_s * 1e9)
        self._on_deadline = callback

    def start(self) -> None:
        stall_s = stall_dump_s()
        if stall_s:
            self.node.get_logger().info(f"{STALL_DUMP_ENV}={stall_s:g}: every thread's stack goes to "
                                        f"stderr when the {self.name} loop stalls that long")
            self._stall = StallWatch(stall_s, self.stall_dump_file, self.name).start()
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._next_ns = time.monotonic_ns() + self._period_ns
        self._thread = threading.Thread(target=self._run, name=f"{self.node.get_name()}-{self.name}", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            with contextlib.suppress(Exception):
                self._wake.trigger()
            self._thread.join(timeout_s)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _boost(self) -> None:
        # One FIFO priority above the node's other threads, when the process runs under SCHED_FIFO.
        with contextlib.suppress(OSError, AttributeError):
            if os.sched_getscheduler(0) == os.SCHED_FIFO:
                prio = min(os.sched_getparam(0).sched_priority + 1, os.sched_get_priority_max(os.SCHED_FIFO))
                os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(prio))

    def _run(self) -> None:
        self._boost()
        context = self.node.context
        try:
            wait_set = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, context.handle)
            while not self._stop.is_set() and context.ok():
                deadline = self._on_deadline is not None
                timeout = max(0, self._next_ns - time.monotonic_ns()) if deadline else IDLE_WAKE_NS
                if self._stall is not None:  # re-armed each time round: fires only if this round overruns
                    self._stall.arm(timeout / 1e9)
                ready = self._wait(wait_set, timeout)
                if self._stop.is_set() or not context.ok():
                    break
                for sub, callback in self._subs:
                    if sub.handle.pointer in ready:
                        self._take_all(sub, callback)
                if self._on_deadline is not None and time.monotonic_ns() >= self._next_ns:
                    with self.lock:
                        self._on_deadline()
                    self._next_ns += self._period_ns
                    now = time.monotonic_ns()
                    if self._next_ns <= now - self._period_ns:
                        self._next_ns = now + self._period_ns
        except BaseException as exc:  # handed to the executor's thread (raise_failure), not swallowed
            if not (self._stop.is_set() or not context.ok()):  # else: torn down under us by the shutdown
                self._failure = exc
        finally:
            if self._stall is not None:
                self._stall.stop()
            # Wake the executor on the way out. On SIGINT/SIGTERM rclpy triggers the executors'
            # signal guard condition *before* it shuts the context down (in C, so the Python
            # on_shutdown wake never runs): an executor that woke in between saw the context still
            # ok and went back to wait with nothing left to wake it. A node whose only timer is
            # this thread's deadline (driver_node) would then never exit on SIGTERM
            # (docs/decisions.md, "Stopping").
            if self._failure is not None or not context.ok():
                with contextlib.suppress(Exception):
                    self._fail_gc.trigger()

    def _wait(self, wait_set: Any, timeout_ns: int) -> list[int]:
        with contextlib.ExitStack() as stack:
            for sub, _ in self._subs:
                stack.enter_context(sub.handle)
            stack.enter_context(self._wake.handle)
            wait_set.clear_entities()
            for sub, _ in self._subs:
                wait_set.add_subscription(sub.handle)
            wait_set.add_guard_condition(self._wake.handle)
            wait_set.wait(timeout_ns)
            return list(wait_set.get_ready_entities("subscription"))

    def _take_all(self, sub: Any, callback: Callable[..., None]) -> None:
        taker = self._takers.get(id(sub))
        while True:
            if taker is not None:
                taken = taker.take()
            else:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            with self.lock:
                if taker is not None:
                    callback(*taken)
                else:
                    callback(taken[0])

    def raise_failure(self) -> None:
        """Re-raise, on the caller's thread, what stopped this thread (nothing if it did not fail)."""
        if self._failure is not None:
            raise RuntimeError(f"{self.node.get_name()}: control thread failed: "
                               f"{type(self._failure).__name__}: {self._failure}") from self._failure
