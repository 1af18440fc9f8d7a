"""Loop health for every uwarm node: timing statistics, /diagnostics at 1 Hz, real-time options.

- :class:`LoopStats` (pure, no ROS): period jitter |period - nominal|, a latency (what it means is
  the node's: state receipt -> command publish in adrc_node), deadline misses, the rate achieved
  and the last error. Samples go into preallocated ring buffers, so a long session allocates
  nothing per cycle and its memory does not grow.
- :class:`DiagnosticsPublisher`: one ``diagnostic_msgs/DiagnosticStatus`` per node on
  ``/diagnostics`` every second, on the steady clock (a frozen sim clock must not silence the
  health report of a node that is waiting for it). With ``UWARM_STATS_DIR`` set (or the node's
  ``diagnostics.stats_file`` parameter) it writes the full statistics as JSON at exit, for benches.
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

import numpy as np

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


class _Ring:
    """Fixed-size float ring: the last ``capacity`` samples, oldest first on read."""

    def __init__(self, capacity: int) -> None:
        self.buf = np.full(capacity, np.nan)
        self.n = 0

    def add(self, x: float) -> None:
        self.buf[self.n % len(self.buf)] = x
        self.n += 1

    def values(self) -> np.ndarray:
        if self.n <= len(self.buf):
            return self.buf[:self.n].copy()
        i = self.n % len(self.buf)
        return np.concatenate([self.buf[i:], self.buf[:i]])


def _pct(values: np.ndarray) -> tuple[float, float, float]:
    if len(values) == 0:
        return (float("nan"),) * 3
    p50, p99 = np.percentile(values, [50, 99])
    return float(p50), float(p99), float(np.max(values))


class LoopStats:
    """Timing of one periodic loop; times in seconds from ``time.perf_counter``.

    A beat is missed when the interval between two ticks exceeds ``miss_factor`` periods (each
    whole period skipped counts), or when a latency exceeds ``latency_deadline_s`` (default: one
    period, i.e. the answer came after the next sample was due). 16384 samples = 13.6 min at 20 Hz.
    """

    def __init__(self, period_s: float, capacity: int = 16384, miss_factor: float = 1.5,
                 latency_deadline_s: float | None = None) -> None:
        self.period = float(period_s)
        self.miss_factor = miss_factor
        self.latency_deadline = self.period if latency_deadline_s is None else latency_deadline_s
        self.periods = _Ring(capacity)
        self.latencies = _Ring(capacity)
        self.miss_times = _Ring(4096)  # perf_counter of each miss: a bench can leave out its warm-up
        self.first_tick: float | None = None
        self.cycles = 0
        self.misses = 0
        self.errors = 0
        self.last_error = ""
        self.last_error_time: float | None = None
        self.max_jitter = 0.0
        self.max_latency = 0.0
        self.last_tick: float | None = None
        self._rate_mark: tuple[float, int] | None = None  # (time, cycles) at the last rate reading

    def tick(self, t: float) -> None:
        """One cycle happened at ``t``."""
        self.cycles += 1
        if self.first_tick is None:
            self.first_tick = t
        if self.last_tick is not None:
            interval = t - self.last_tick
            self.periods.add(interval)
            self.max_jitter = max(self.max_jitter, abs(interval - self.period))
            if interval > self.miss_factor * self.period:
                self.miss(max(1, round(interval / self.period) - 1), t)
        self.last_tick = t

    def restart(self) -> None:
        """Forget the last tick: a gap the node already reported (stale input) is not jitter."""
        self.last_tick = None

    def latency(self, seconds: float) -> None:
        self.latencies.add(seconds)
        self.max_latency = max(self.max_latency, seconds)
        if seconds > self.latency_deadline:
            self.miss()

    def miss(self, n: int = 1, t: float | None = None) -> None:
        """``n`` deadline misses at ``t`` (default: now), e.g. the sim advancing without a fresh command."""
        self.misses += n
        at = time.perf_counter() if t is None else t
        for _ in range(n):
            self.miss_times.add(at)

    def error(self, text: str, t: float | None = None) -> None:
        self.errors += 1
        self.last_error = text
        self.last_error_time = time.monotonic() if t is None else t

    def jitter(self) -> tuple[float, float, float]:
        """p50, p99, max of |period - nominal| over the ring (max: over the whole run)."""
        p50, p99, _ = _pct(np.abs(self.periods.values() - self.period))
        return p50, p99, self.max_jitter if self.periods.n else float("nan")

    def latency_pct(self) -> tuple[float, float, float]:
        p50, p99, _ = _pct(self.latencies.values())
        return p50, p99, self.max_latency if self.latencies.n else float("nan")

    def rate(self, now: float) -> float:
        """Cycles per second since the previous call (the first call: 0)."""
        mark, self._rate_mark = self._rate_mark, (now, self.cycles)
        if mark is None or now <= mark[0]:
            return 0.0
        return (self.cycles - mark[1]) / (now - mark[0])

    def summary(self) -> dict[str, Any]:
        j, lat = self.jitter(), self.latency_pct()
        return {"period_s": self.period, "cycles": self.cycles, "misses": self.misses, "errors": self.errors,
                "last_error": self.last_error,
                "jitter_p50_s": j[0], "jitter_p99_s": j[1], "jitter_max_s": j[2],
                "latency_p50_s": lat[0], "latency_p99_s": lat[1], "latency_max_s": lat[2]}

    def to_json(self) -> dict[str, Any]:
        """The summary plus the raw samples (periods and latencies, oldest first)."""
        return {**self.summary(), "periods_s": self.periods.values().tolist(),
                "latencies_s": self.latencies.values().tolist(), "first_tick_s": self.first_tick,
                "miss_times_s": self.miss_times.values().tolist()}


def stats_values(s: LoopStats) -> dict[str, Any]:
    """The /diagnostics key/values of a loop: rate since the last call, misses, jitter, latency, errors."""
    j, lat = s.jitter(), s.latency_pct()
    return {"rate_hz": s.rate(time.perf_counter()), "expected_hz": 1.0 / s.period, "cycles": s.cycles,
            "misses": s.misses, "jitter_p50_ms": j[0] * 1e3, "jitter_p99_ms": j[1] * 1e3, "jitter_max_ms": j[2] * 1e3,
            "latency_p50_ms": lat[0] * 1e3, "latency_p99_ms": lat[1] * 1e3, "latency_max_ms": lat[2] * 1e3,
            "errors": s.errors, "last_error": s.last_error}


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if x != x else f"{x:.6g}"
    return str(x)


def render_values(values: dict[str, Any]) -> list[tuple[str, str]]:
    """``values`` as the (key, text) pairs of a DiagnosticStatus."""
    return [(k, _fmt(v)) for k, v in values.items()]


class DiagnosticsPublisher:
    """Publish ``stats`` (and ``extra()`` key/values) for ``node`` on /diagnostics every ``period_s``.

    ``level()`` may override the level and message; by default: ERROR for an error in the last
    two reports, WARN for new misses since the last report or a rate below 90 % of nominal, else OK.
    """

    def __init__(self, node: Any, stats: LoopStats | None, hardware_id: str = "",
                 extra: Callable[[], dict[str, Any]] | None = None,
                 level: Callable[[], tuple[int, str] | None] | None = None, period_s: float = 1.0,
                 options: dict[str, str] | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType
        from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

        self.node, self.stats, self.extra, self.level_fn = node, stats, extra, level
        self.name = node.get_name()
        self.hardware_id = hardware_id
        self.options = dict(options or {})
        self.period = period_s
        self._misses_seen = 0
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", QoSProfile(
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
    if mode not in ("default", "freeze", "idle"):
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
