"""Soak: the real-time `sim` graph at 20 Hz for a long run; missed cycles, memory growth, bag.

    python bench/soak.py [--seconds 120] [--hours 1]

- missed cycles: adrc_node's and sim_node's own counts (uwarm_ros.diagnostics, dumped at exit);
- resident memory of each node: /proc/<pid>/status VmRSS, sampled every 5 s; growth = last
  sample - the sample at the end of the warm-up (20 s: numba JIT, DDS discovery, first chunks);
- CPU of each node: /proc/<pid>/stat utime + stime over the run;
- the bag: `uwarm report` on it must say complete, with the recorded duration; runs longer than
  --split-s (900 s) are split as the rig's (config/profiles/rig.yaml), which keeps the recorder's
  memory flat (an unsplit MCAP file's index grows ~6.8 MB/h: config/recorder.yaml);
- loop timing over the run (adrc_node's period jitter, the sim's state->command round trip).
Runs with the loop-timing bench's tuned options (OPTIONS) and `reference_sync: latest`.
Prints Markdown; also writes bench/results/soak.json.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _probe  # bench/_probe.py (this script's directory is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
NODES = ("recorder_node", "reference_node", "adrc_node", "sim_node")
WARMUP_S = 20.0
SAMPLE_S = 5.0
TICK = os.sysconf("SC_CLK_TCK")
# The loop-timing bench's "tuned" options (gc idle, SCHED_FIFO for every thread), as for the rig.
OPTIONS = {"UWARM_RT_GC": "idle", "UWARM_RT_FIFO": "50"}
SPLIT_S = 900.0  # the rig profile's recorder split: an unsplit file's MCAP index grows ~6.8 MB/h


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def node_pids(launcher: int) -> dict[str, int]:
    """Node name -> pid, from the launcher's descendants' command lines."""
    found: dict[str, int] = {}
    for pid in descendants(launcher):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        for name in NODES:
            if name in cmd and "python" in cmd.split()[0] + cmd:
                found.setdefault(name, pid)
    return found


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICK  # utime, stime (fields 14, 15 of proc(5))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--hours", type=float, default=None, help="soak this many hours instead (the issue: 1)")
    ap.add_argument("--split-s", type=float, default=SPLIT_S, help="recorder split for runs longer than this")
    ns = ap.parse_args(argv)
    split_s = ns.split_s
    seconds = ns.hours * 3600.0 if ns.hours else ns.seconds
    work = Path(tempfile.mkdtemp(prefix="uwarm-soak-"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)),
               UWARM_STATS_DIR=str(work / "stats"), **OPTIONS)
    cmd = ["uwarm", "launch", "sim", "--duration", f"{seconds:g}", "--arg", "clock=realtime",
           "--arg", "reference_sync=latest", "--arg", "scenario=realtime_endurance", "--arg", "run=soak",
           "--arg", f"run_dir={work / 'run'}"]
    if seconds > split_s:  # as the rig records a long session (config/profiles/rig.yaml)
        cmd += ["--arg", f"split_s={split_s:.1f}"]
    probe_out = str(work / "probe.json")
    probe = _probe.start(seconds + 120, probe_out, ROOT)  # the machine's own stalls, beside the graph
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    samples: dict[str, list[tuple[float, int]]] = {n: [] for n in NODES}
    cpu0: dict[str, tuple[float, float]] = {}
    cpu1: dict[str, tuple[float, float]] = {}
    pids: dict[str, int] = {}
    while proc.poll() is None:
        time.sleep(SAMPLE_S)
        now = time.monotonic() - t0
        pids = pids if len(pids) == len(NODES) else node_pids(proc.pid)
        for name, pid in pids.items():
            kb, c = rss_kb(pid), cpu_s(pid)
            if kb is None or c is None:
                continue
            samples[name].append((now, kb))
            if now >= WARMUP_S:
                cpu0.setdefault(name, (now, c))
                cpu1[name] = (now, c)
    code = proc.wait()
    machine = _probe.finish(probe, probe_out)
    stats = {p.stem: json.loads(p.read_text()) for p in (work / "stats").glob("*.json")}
    miss_times = [t for n in ("adrc_node", "sim_node") for t in stats.get(n, {}).get("miss_times_s", [])]
    stalled = _probe.coincident(miss_times, machine.get("stalls", []))
    # Start-up (the nodes discovering one another, the first cycles) is told apart from the soak
    # itself: LoopStats stamps misses on CLOCK_MONOTONIC, as time.monotonic() here.
    startup_misses = sum(1 for t in miss_times if t - t0 < WARMUP_S)

    from uwarm_tools.report import write_report

    bag = work / "run" if seconds > split_s else work / "run" / "soak.mcap"
    rep = write_report(bag, work / "report", figures=False, quiet=True) if bag.exists() else {"complete": False}
    run = (rep.get("runs") or [{}])[0]
    rows = []
    for name in NODES:
        s = [(t, kb) for t, kb in samples[name] if t >= WARMUP_S]
        growth = (s[-1][1] - s[0][1]) / 1024 if len(s) >= 2 else float("nan")
        (ta, ca), (tb, cb) = cpu0.get(name, (0, 0)), cpu1.get(name, (0, 0))
        rows.append({"node": name, "rss_start_mb": s[0][1] / 1024 if s else float("nan"),
                     "rss_end_mb": s[-1][1] / 1024 if s else float("nan"), "growth_mb": growth,
                     "cpu_pct": 100 * (cb - ca) / (tb - ta) if tb > ta else float("nan"),
                     "misses": stats.get(name, {}).get("misses"), "cycles": stats.get(name, {}).get("cycles")})
    print(f"Soak: real-time `sim` graph at 20 Hz for {seconds:g} s (launch exit code {code}); memory from "
          f"VmRSS every {SAMPLE_S:g} s after a {WARMUP_S:g} s warm-up, CPU from utime+stime.\n")
    print("| node | VmRSS after warm-up [MB] | VmRSS at end [MB] | growth [MB] (target <= 5) | CPU [%] | cycles | "
          "misses |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['node']} | {r['rss_start_mb']:.1f} | {r['rss_end_mb']:.1f} | {r['growth_mb']:.2f} "
              f"{'met' if r['growth_mb'] <= 5 else '**not met**'} | {r['cpu_pct']:.1f} | {r['cycles'] or '-'} | "
              f"{r['misses'] if r['misses'] is not None else '-'} |")
    adrc, sim = stats.get("adrc_node", {}), stats.get("sim_node", {})
    timing = {"jitter_p99_ms": 1e3 * adrc.get("jitter_p99_s", float("nan")),
              "jitter_max_ms": 1e3 * adrc.get("jitter_max_s", float("nan")),
              "round_trip_p99_ms": 1e3 * sim.get("latency_p99_s", float("nan")),
              "round_trip_max_ms": 1e3 * sim.get("latency_max_s", float("nan"))}
    print(f"\nLoop timing (options {' '.join(f'{k}={v}' for k, v in OPTIONS.items())}): adrc_node command "
          f"period jitter p99 {timing['jitter_p99_ms']:.2f} ms (the last {min(seconds, 16384 * 0.05) / 60:.1f} "
          f"min: the stats ring), max {timing['jitter_max_ms']:.2f} ms (whole run); state->command round trip at "
          f"the sim p99 {timing['round_trip_p99_ms']:.2f} ms, max {timing['round_trip_max_ms']:.2f} ms.")
    print(f"\nBag: complete = {rep.get('complete')}, recorded duration {run.get('duration_s', float('nan')):.1f} s "
          f"(sim time), warnings {rep.get('warnings', [])}. Missed cycles (adrc + sim, whole run incl. start-up): "
          f"{sum((r['misses'] or 0) for r in rows if r['node'] in ('adrc_node', 'sim_node'))}: "
          f"{startup_misses} in the first {WARMUP_S:g} s (start-up), {len(miss_times) - startup_misses} after.\n")
    if machine:
        print(f"Machine probe (`bench/_probe.py`, {machine['sched']}, {machine['hz']:g} Hz sleeps doing no work): "
              f"wake-up late p99 {machine['late_p99_ms']:.2f} ms, max {machine['late_max_ms']:.1f} ms, "
              f"{len(machine['stalls'])} stalls > {machine['stall_ms']:g} ms. Of the {len(miss_times)} misses, "
              f"{stalled} fell within 0.25 s of a probe stall, which only the machine can cause.\n")
    print(f"Command: `{' '.join(cmd)}`")
    (ROOT / "bench" / "results" / "soak.json").write_text(json.dumps(
        {"seconds": seconds, "rows": rows, "timing": timing, "options": OPTIONS, "bag_complete": rep.get("complete"),
         "bag_duration_s": run.get("duration_s"), "command": " ".join(cmd),
         "machine_probe": {k: v for k, v in machine.items() if k != "stalls"},
         "machine_stalls": len(machine.get("stalls", [])), "misses_at_machine_stalls": stalled,
         "misses_startup": startup_misses, "misses_after_warmup": len(miss_times) - startup_misses}, indent=1))
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
