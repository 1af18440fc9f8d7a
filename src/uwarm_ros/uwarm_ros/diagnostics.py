"""Loop health on ROS: /diagnostics at 1 Hz, and the real-time options of a loop process.

- :class:`DiagnosticsPublisher`: one ``diagnostic_msgs/DiagnosticStatus`` per node on
  ``/diagnostics`` every second, on the steady clock (a frozen sim clock must not silence the
  health report of a node that is waiting for it), from a :class:`uwarm_core.loop_stats.LoopStats`.
  With ``UWARM_STATS_DIR`` set (or the node's ``diagnostics.stats_file`` parameter) it writes the
  full statistics as JSON at exit, for benches.
- :func:`apply_realtime_options`: GC control and SCHED_FIFO, from parameters ``realtime.gc``
  (default | freeze | idle) and ``realtime.fifo_priority`` (0 = off), or ``UWARM_RT_GC`` /
  ``UWARM_RT_FIFO``; it reports what was applied, and whether SCHED_FIFO was permitted.
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uwarm_core.loop_stats import ERROR, OK, WARN, LoopStats, render_values, stats_values
from uwarm_core.names import DIAGNOSTICS
from uwarm_core.params import Param, ParamGroup

GC_MODES = ("default", "freeze", "idle")
# A loop process's options (apply_realtime_options; never refused: a bad value is the default's).
REALTIME = ParamGroup("real-time options (uwarm_ros.diagnostics.apply_realtime_options)", (
    Param("realtime.gc", "str", None, "garbage collection: default, freeze (after start-up) or idle (between "
          "cycles only)", default_doc="$UWARM_RT_GC, else default"),
    Param("realtime.fifo_priority", "int", None, "SCHED_FIFO priority of every thread (0: off)", lo=0, hi=99,
          default_doc="$UWARM_RT_FIFO, else 0"),
))
HEALTH = ParamGroup("health (uwarm_ros.diagnostics.DiagnosticsPublisher)", (
    Param("diagnostics.stats_file", "str", "", "write the loop statistics here as JSON at exit (empty: "
          "$UWARM_STATS_DIR/<node>.json if that is set)"),
))


class DiagnosticsPublisher:
    """Publish ``stats`` (and ``extra()`` key/values) for ``node`` on /diagnostics every ``period_s``.

    ``level()`` may override the level and message; by default: ERROR for an error in the last
    two reports, WARN for new misses since the last report or a rate below 90 % of nominal, else OK.
    """

    def __init__(self, node: Any, stats: LoopStats | None, hardware_id: str = "",
                 extra: Callable[[], dict[str, Any]] | None = None,
                 level: Callable[[], tuple[int, str] | None] | None = None, period_s: float = 1.0,
                 options: dict[str, str] | None = None, controller_stats: LoopStats | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType
        from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

        self.node, self.stats, self.extra, self.level_fn = node, stats, extra, level
        self.controller_stats = controller_stats  # a composed node's control loop: in the JSON dump
        self.name = node.get_name()
        self.hardware_id = hardware_id
        self.options = dict(options or {})
        self.period = period_s
        self._misses_seen = 0
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, QoSProfile(
            depth=10, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE))
        self.timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))
        path = ""
        if node.has_parameter("diagnostics.stats_file"):
            path = str(node.get_parameter("diagnostics.stats_file").value or "")
        if not path and os.environ.get("UWARM_STATS_DIR"):
            path = str(Path(os.environ["UWARM_STATS_DIR"]) / f"{self.name}.json")
        self.stats_file = path
        if path:
            atexit.register(self.dump)  # SIGINT from the launcher ends the process normally

    def status(self) -> tuple[int, str, dict[str, Any]]:
        now = time.monotonic()
        values: dict[str, Any] = {}
        level, message = OK, "ok"
        s = self.stats
        if s is not None:
            values.update(stats_values(s))
            rate = values["rate_hz"]
            new_misses = s.misses - self._misses_seen
            self._misses_seen = s.misses
            if s.last_error_time is not None and now - s.last_error_time < 2.5 * self.period:
                level, message = ERROR, s.last_error
            elif new_misses > 0:
                level, message = WARN, f"{new_misses} deadline miss(es) in the last {self.period:g} s"
            elif s.cycles and rate < 0.9 / s.period:
                level, message = WARN, f"rate {rate:.1f} Hz below {1.0 / s.period:g} Hz"
        if self.extra is not None:
            values.update(self.extra())
        values.update({f"option.{k}": v for k, v in self.options.items()})
        if self.level_fn is not None:
            override = self.level_fn()
            if override is not None:
                level, message = override
        return level, message, values

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        level, message, values = self.status()
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        st = DiagnosticStatus(name=self.name, hardware_id=self.hardware_id, message=message)
        st.level = bytes([level])
        st.values = [KeyValue(key=k, value=v) for k, v in render_values(values)]
        arr.status = [st]
        self.pub.publish(arr)

    def dump(self) -> None:
        if not self.stats_file:
            return
        doc: dict[str, Any] = {"node": self.name, "options": self.options}
        if self.stats is not None:
            doc.update(self.stats.to_json())
        if self.controller_stats is not None:
            doc["controller"] = self.controller_stats.to_json()
        if self.extra is not None:
            doc["extra"] = {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in self.extra().items()}
        try:
            Path(self.stats_file).parent.mkdir(parents=True, exist_ok=True)
            Path(self.stats_file).write_text(json.dumps(doc))
        except OSError:
            pass  # best effort at exit: the /diagnostics stream has the same figures


class RealtimeOptions:
    """What :func:`apply_realtime_options` set up; ``idle()`` is called right after a command went out."""

    def __init__(self, gc_mode: str) -> None:
        self.gc_mode = gc_mode
        self.applied: dict[str, str] = {}
        self._n = 0

    def idle(self) -> None:
        # 'idle' GC: the collector runs only here, in the slack after the answer, never mid-cycle.
        if self.gc_mode != "idle":
            return
        self._n += 1
        gc.collect(2 if self._n % 200 == 0 else 0)


def apply_realtime_options(params: dict[str, Any]) -> RealtimeOptions:
    """GC control and SCHED_FIFO for this process; see the module doc. Never raises."""
    mode = str(params.get("realtime.gc", os.environ.get("UWARM_RT_GC", "default")))
    if mode not in GC_MODES:
        mode = "default"
    prio = int(params.get("realtime.fifo_priority", os.environ.get("UWARM_RT_FIFO", "0")) or 0)
    opts = RealtimeOptions(mode)
    if mode in ("freeze", "idle"):
        gc.collect()
        gc.freeze()  # everything built at start-up leaves the collector's view: cheap collections
        if mode == "idle":
            gc.disable()
    opts.applied["gc"] = mode
    if prio > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            # Every thread, not only this one: the middleware's threads (Fast DDS's receive and
            # asynchronous-send threads, started by rclpy.init) carry each sample in and out.
            threads = 1
            for task in os.listdir("/proc/self/task"):
                if int(task) != threading.get_native_id():
                    with contextlib.suppress(OSError):
                        os.sched_setscheduler(int(task), os.SCHED_FIFO, os.sched_param(prio))
                        threads += 1
            opts.applied["sched"] = f"SCHED_FIFO {prio}"
            opts.applied["fifo_threads"] = str(threads)
        except (PermissionError, OSError) as exc:
            opts.applied["sched"] = f"SCHED_OTHER (SCHED_FIFO {prio} not permitted: {exc.strerror or exc})"
    else:
        opts.applied["sched"] = "SCHED_OTHER"
    return opts
