"""LoopStats (pure) and the `uwarm status` rendering: jitter, latency, misses, rate, last error."""

from __future__ import annotations

import math

from uwarm_core.loop_stats import LoopStats
from uwarm_tools.status import render


def test_jitter_latency_and_misses_are_counted() -> None:
    s = LoopStats(0.05)
    for t in (0.0, 0.05, 0.101, 0.150):
        s.tick(t)
    s.tick(0.300)  # two beats skipped
    p50, _p99, mx = s.jitter()
    assert math.isclose(mx, 0.1, abs_tol=1e-9) and p50 < 0.002
    assert s.misses == 2 and s.cycles == 5
    s.latency(0.001)
    s.latency(0.06)  # after the next sample was due: a miss
    assert s.misses == 3 and math.isclose(s.latency_pct()[2], 0.06)
    s.restart()
    s.tick(10.0)  # a reported gap is not jitter
    assert s.misses == 3 and math.isclose(s.jitter()[2], 0.1, abs_tol=1e-9)


def test_ring_keeps_the_newest_samples_without_growing() -> None:
    s = LoopStats(0.05, capacity=8)
    for k in range(100):
        s.latency(float(k))
    values = s.latencies.values()
    assert values.tolist() == [float(k) for k in range(92, 100)]
    assert s.max_latency == 99.0


def test_rate_and_last_error() -> None:
    s = LoopStats(0.05)
    assert s.rate(0.0) == 0.0
    for k in range(20):
        s.tick(k * 0.05)
    assert math.isclose(s.rate(1.0), 20.0)
    s.error("joint state refused (#1)")
    assert s.summary()["last_error"] == "joint state refused (#1)" and s.errors == 1
    assert not s.last_error_cleared and s.last_error_time is not None
    s.clear_error()  # its cause gone: kept and counted, but no longer the node's state
    assert s.last_error_cleared and s.last_error_time is None and s.summary()["last_error"]
    s.error("again")
    assert not s.last_error_cleared


def test_status_render_one_line_per_node() -> None:
    seen = {"adrc_node": {"level": "WARN", "message": "2 deadline miss(es)", "hardware_id": "controller",
                          "values": {"rate_hz": "19.9", "misses": "2", "latency_p99_ms": "1.5",
                                     "jitter_p99_ms": "0.8", "last_error": "no joint state"}},
            "recorder_node": {"level": "OK", "message": "recording a.mcap", "hardware_id": "recorder",
                              "values": {"messages_per_s": "120", "dropped": "0"}}}
    lines = render(seen).splitlines()
    assert len(lines) == 3
    assert "adrc_node" in lines[1] and "WARN" in lines[1] and "19.9" in lines[1] and "no joint state" in lines[1]
    assert "recorder_node" in lines[2] and "120/s" in lines[2]
    assert "(last error: no joint state)" in lines[1]
    seen["adrc_node"]["values"]["last_error_cleared"] = "True"
    assert "(last error, cleared: no joint state)" in render(seen).splitlines()[1]
