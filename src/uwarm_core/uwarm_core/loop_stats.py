"""Loop statistics of every uwarm loop (pure, no ROS): timing, misses, latency, errors.

:class:`LoopStats`: period jitter |period - nominal|, a latency (what it means is the node's:
state receipt -> command publish in adrc_node), deadline misses, the rate achieved and the last
error. Samples go into preallocated ring buffers, so a long session allocates nothing per cycle
and its memory does not grow. ``stats_values`` / ``render_values`` turn them into the key/values
of a ``diagnostic_msgs/DiagnosticStatus`` (uwarm_ros.diagnostics publishes them); the levels are
that message's.
"""

from __future__ import annotations

import time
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
        self.last_error_cleared = False  # its cause is gone (a fault cleared): history, not news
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
        self.last_error_cleared = False

    def clear_error(self) -> None:
        """The last error's cause is gone (kept, and counted, but no longer the node's state)."""
        if self.last_error:
            self.last_error_cleared = True
            self.last_error_time = None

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
            "errors": s.errors, "last_error": s.last_error, "last_error_cleared": s.last_error_cleared}


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if x != x else f"{x:.6g}"
    return str(x)


def render_values(values: dict[str, Any]) -> list[tuple[str, str]]:
    """``values`` as the (key, text) pairs of a DiagnosticStatus."""
    return [(k, _fmt(v)) for k, v in values.items()]
