"""The machine's own wake-up latency, beside a benchmark: a cyclictest-like probe in Python.

    python bench/_probe.py --seconds 60 [--hz 200] [--priority 98] [--out probe.json]

Sleeps to absolute deadlines ``1/hz`` apart under SCHED_FIFO (when permitted) and records how
late each wake-up is. It does no work, so a late wake-up is the machine's (the hypervisor, the
kernel, another FIFO thread), not Python's work. Run beside the loop-timing bench and the soak,
it tells a deadline miss the graph caused from one the machine imposed on every thread at that
moment. Its priority (98) is above the nodes' (50, control threads 51), so nothing of the graph
can delay it; a wake-up costs a node at most the few tens of microseconds the probe runs.
Writes JSON: the probe's settings, the lateness percentiles and each stall (> --stall-ms) as
``[time.monotonic(), lateness_s]`` (CLOCK_MONOTONIC, the clock of the nodes' LoopStats).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--hz", type=float, default=200.0)
    ap.add_argument("--priority", type=int, default=98)
    ap.add_argument("--stall-ms", type=float, default=5.0, help="a wake-up this late is recorded as a stall")
    ap.add_argument("--out", default="", help="write the JSON here (default: stdout)")
    ns = ap.parse_args(argv)
    sched = "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(ns.priority))
        sched = f"SCHED_FIFO {ns.priority}"
    except OSError as exc:
        sched = f"SCHED_OTHER (SCHED_FIFO not permitted: {exc.strerror})"
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    period = 1.0 / ns.hz
    late = np.empty(int(ns.seconds * ns.hz) + 16)
    stalls: list[list[float]] = []
    n = 0
    t0 = time.monotonic()
    deadline = t0 + period
    while not stop and n < len(late):
        time.sleep(max(0.0, deadline - time.monotonic()))
        now = time.monotonic()
        lateness = now - deadline
        late[n] = lateness
        n += 1
        if lateness > ns.stall_ms * 1e-3:
            stalls.append([now, lateness])
        deadline += period
        if deadline < now:  # a long stall: do not catch up with a burst
            deadline = now + period
    v = late[:n] * 1e3
    doc = {"sched": sched, "hz": ns.hz, "seconds": time.monotonic() - t0, "wakeups": n,
           "stall_ms": ns.stall_ms, "late_p50_ms": float(np.percentile(v, 50)) if n else None,
           "late_p99_ms": float(np.percentile(v, 99)) if n else None, "late_max_ms": float(v.max()) if n else None,
           "stalls": stalls}
    text = json.dumps(doc)
    if ns.out:
        with open(ns.out, "w") as fh:
            fh.write(text)
    else:
        print(text)
    return 0


def coincident(miss_times: list[float], stalls: list[list[float]], window_s: float = 0.25) -> int:
    """How many of ``miss_times`` fall within ``window_s`` of a probe stall (both CLOCK_MONOTONIC)."""
    at = np.sort(np.asarray([s[0] for s in stalls], dtype=float))
    if not len(at):
        return 0
    count = 0
    for t in miss_times:
        i = int(np.searchsorted(at, t))
        near = [abs(at[j] - t) for j in (i - 1, i) if 0 <= j < len(at)]
        count += int(bool(near) and float(min(near)) <= window_s)
    return count


def start(seconds: float, out: str, cwd: str | os.PathLike[str]) -> subprocess.Popen[bytes]:
    """Start the probe beside a benchmark (stopped with terminate(); it writes ``out`` on the way out)."""
    return subprocess.Popen([sys.executable, "bench/_probe.py", "--seconds", f"{seconds:g}", "--out", out], cwd=cwd)


def finish(proc: subprocess.Popen[bytes], out: str | os.PathLike[str]) -> dict:
    proc.terminate()
    proc.wait(timeout=30)
    try:
        with open(out) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return {}


if __name__ == "__main__":
    sys.exit(main())
