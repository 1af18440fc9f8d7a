"""Loop timing of the full `sim` graph in real-time mode: idle, other core loaded, parameter flood;
and of the composed loop (the controller inside driver_node, `hil_composed` over CANopen).

    python bench/loop_timing.py [--seconds 60] [--full] [--only tuned-flood,composed-idle,...]   # --full: 600 s each

Each configuration launches `uwarm launch sim --arg clock=realtime --engage` (scenario realtime_endurance)
for the given time on a domain of its own. The figures are measured inside the nodes (uwarm_sim
.diagnostics.LoopStats, the same numbers /diagnostics carries) and dumped as JSON at exit
(UWARM_STATS_DIR):

- jitter: |interval between two commands adrc_node published - 50 ms|;
- latency: the round trip measured at the sim (the rig's drives' view): state published ->
  the command answering it received, so both DDS hops, adrc_node's control thread and
  the control law; adrc_node's own receipt -> publish figure is given beside it. With
  `reference_sync: latest`, the rig's setting (the newest reference, extrapolated; `exact`,
  the lockstep setting, would add reference_node's scheduling to the controller's);
- deadline misses: intervals > 1.5 periods or latencies > 1 period (adrc_node), plus the sim's
  steps taken without the answer to the previous state (held command), each timestamped by
  LoopStats so the warm-up's are left out.

The first 5 s (start-up, numba JIT warm-up, DDS matching) are left out. Options compared:
default CPython GC and SCHED_OTHER, vs `gc.freeze()` + GC only in the slack after each command
(`realtime.gc: idle`) + SCHED_FIFO 50 (if permitted). In both, the control path of sim_node and
adrc_node runs on a thread and wait set of its own (uwarm_ros.control_thread: one FIFO priority
above the node's other threads, GIL switch interval 0.5 ms); the rest of each node spins in
rclpy's SingleThreadedExecutor.

Live rows (issue 15): the same tuned sim graph with the live bridge (`--arg live=true`, uwarm_tools.live_node)
and the tests' npm Foxglove client (bench/_live_client.py) subscribed to every channel; then with that client
frozen (SIGSTOP) 10 s after it subscribed, a client that stops reading: what the bridge costs the loop.

Composed rows (issue 13): `uwarm launch hil_composed --engage --arg transport=canopen`, the same
scenario, the loop in driver_node (uwarm_driver.composed): jitter is that of the driver's cycle,
whose start writes each command to the drives (RPDO, then SYNC), and state→command is the loop's
own figure, from the cycle's feedback read to the command handed to
the driver's command path: no DDS hop is left between them. Prints Markdown; also writes
bench/results/loop_timing.json.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import _probe  # bench/_probe.py (this script's directory is on sys.path)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WARMUP_S = 5.0
TARGETS = {"jitter_p99_ms": 1.0, "jitter_max_ms": 5.0, "latency_p99_ms": 2.0, "misses": 0}
COMPOSED_TARGETS = {**TARGETS, "latency_p99_ms": 1.0}  # issue 13: state->command p99 <= 1 ms, jitter p99 <= 1 ms


def fifo_permitted() -> str:
    """Try SCHED_FIFO on a throwaway child: whether the nodes may get it here."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50)); print('yes')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return "permitted" if r.returncode == 0 else f"not permitted ({r.stderr.strip().splitlines()[-1]})"


FLOOD = [sys.executable, "bench/_param_flood.py", "--rate", "100", "--start-after", f"{WARMUP_S:g}"]
LIVE = [sys.executable, "bench/_live_client.py"]  # + --port: the tests' npm Foxglove client, every channel
FREEZE_AFTER_S = 10.0  # live_frozen: the client stops reading this long after subscribing


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
STRESS = [sys.executable, "-c", "while True: pass"]


def run_graph(seconds: float, env_extra: dict[str, str], load: str, tag: str, composed: bool = False
              ) -> tuple[dict[str, Any], str, str]:
    """One real-time run of the sim profile (or hil_composed); the nodes' stats JSON by node name (plus
    the machine probe's, as "machine"), the command, the load's note."""
    work = Path(tempfile.mkdtemp(prefix=f"uwarm-timing-{tag}-"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)),
               UWARM_STATS_DIR=str(work / "stats"), **env_extra)
    graph = ["hil_composed", "--arg", "transport=canopen"] if composed else \
        ["sim", "--arg", "clock=realtime", "--arg", "reference_sync=latest"]
    # a plant starts disarmed: --engage arms it once the graph is ready (2-4 s), given beside the warm-up
    cmd = ["uwarm", "launch", *graph, "--engage", "--duration", f"{seconds + WARMUP_S + 8:g}",
           "--arg", "scenario=realtime_endurance", "--arg", f"run=timing-{tag}", "--arg", f"run_dir={work / 'run'}"]
    side = {"stress": STRESS, "flood": FLOOD}.get(load)
    if load.startswith("live"):  # the live bridge in the graph, a Foxglove client subscribed to all of it
        port = free_port()
        cmd += ["--arg", "live=true", "--arg", f"live_port={port}"]
        freeze = ["--freeze-after", f"{FREEZE_AFTER_S:g}"] if load == "live_frozen" else []
        side = [*LIVE, "--port", str(port), *freeze]
    helper = subprocess.Popen(side, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True) if side else None
    probe_out = str(work / "probe.json")
    probe = _probe.start(seconds + WARMUP_S + 60, probe_out, ROOT)
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    finally:
        machine = _probe.finish(probe, probe_out)
        note = ""
        if helper is not None:
            helper.terminate()
            note = (helper.communicate(timeout=30)[0] or "").strip()
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-3000:] + proc.stderr[-3000:])
        raise SystemExit(f"launch failed ({proc.returncode}): {' '.join(cmd)}")
    stats = {p.stem: json.loads(p.read_text()) for p in (work / "stats").glob("*.json")}
    return {**stats, "machine": machine}, " ".join(cmd), note


def miss_times_after_warmup(node: dict[str, Any]) -> list[float]:
    """When the node missed a deadline (LoopStats: long intervals, late answers, held steps), after the warm-up."""
    start = node.get("first_tick_s")
    return [t for t in node.get("miss_times_s", []) if start is None or t >= start + WARMUP_S]


def analyse(stats: dict[str, Any]) -> dict[str, Any]:
    adrc, sim = stats["adrc_node"], stats["sim_node"]
    period = adrc["period_s"]
    skip = int(WARMUP_S / period)
    periods = np.asarray(adrc["periods_s"][skip:])
    lat = np.asarray(adrc["latencies_s"][skip:])
    jit = np.abs(periods - period)
    adrc_missed, sim_missed = miss_times_after_warmup(adrc), miss_times_after_warmup(sim)
    adrc_misses, sim_misses = len(adrc_missed), len(sim_missed)
    machine = stats.get("machine", {})
    start = (sim.get("first_tick_s") or 0.0) + WARMUP_S
    stalls = [st for st in machine.get("stalls", []) if st[0] >= start]
    trip = np.asarray(sim["latencies_s"][skip:])  # state published -> its command received, at the sim
    return {"cycles": len(periods), "jitter_p50_ms": float(np.percentile(jit, 50) * 1e3),
            "jitter_p99_ms": float(np.percentile(jit, 99) * 1e3), "jitter_max_ms": float(jit.max() * 1e3),
            "latency_p50_ms": float(np.percentile(trip, 50) * 1e3),
            "latency_p99_ms": float(np.percentile(trip, 99) * 1e3), "latency_max_ms": float(trip.max() * 1e3),
            "adrc_latency_p99_ms": float(np.percentile(lat, 99) * 1e3),
            "adrc_misses": adrc_misses, "sim_held_steps": sim_misses,
            "misses": adrc_misses + sim_misses,
            "machine_stalls": len(stalls), "machine_late_max_ms": machine.get("late_max_ms", float("nan")),
            "misses_at_machine_stalls": _probe.coincident(adrc_missed + sim_missed, stalls),
            "sim_step_p99_ms": float(sim.get("extra", {}).get("step_compute_p99_ms", float("nan"))),
            "options": adrc.get("options", {})}


def analyse_composed(stats: dict[str, Any]) -> dict[str, Any]:
    """The composed loop's figures, in analyse()'s keys: jitter of the driver's cycle (whose start writes
    the command to the drives: RPDO, then SYNC), the loop's latencies (driver_node's dump, "controller"),
    the loop's misses and the driver cycle's."""
    driver = stats["driver_node"]
    loop = driver["controller"]
    period = loop["period_s"]
    skip = int(WARMUP_S / period)
    cycles = np.asarray(driver["periods_s"])
    armed_at = len(cycles) - len(loop["periods_s"])  # the loop commands from the arming on
    jit = np.abs(cycles[max(armed_at, 0) + skip:] - period)
    lat = np.asarray(loop["latencies_s"][skip:])
    loop_missed, driver_missed = miss_times_after_warmup(loop), miss_times_after_warmup(driver)
    machine = stats.get("machine", {})
    start = (loop.get("first_tick_s") or 0.0) + WARMUP_S
    stalls = [st for st in machine.get("stalls", []) if st[0] >= start]
    pct = {f"latency_{k}_ms": float(v * 1e3) for k, v in
           zip(("p50", "p99", "max"), (np.percentile(lat, 50), np.percentile(lat, 99), lat.max()), strict=True)}
    return {"cycles": len(jit), "jitter_p50_ms": float(np.percentile(jit, 50) * 1e3),
            "jitter_p99_ms": float(np.percentile(jit, 99) * 1e3), "jitter_max_ms": float(jit.max() * 1e3), **pct,
            "adrc_latency_p99_ms": pct["latency_p99_ms"], "adrc_misses": len(loop_missed),
            "sim_held_steps": len(driver_missed), "misses": len(loop_missed) + len(driver_missed),
            "machine_stalls": len(stalls), "machine_late_max_ms": machine.get("late_max_ms", float("nan")),
            "misses_at_machine_stalls": _probe.coincident(loop_missed + driver_missed, stalls),
            "sim_step_p99_ms": float("nan"), "options": driver.get("options", {})}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="measured time per configuration (after warm-up)")
    ap.add_argument("--full", action="store_true", help="600 s per configuration (the issue's 10 minutes)")
    ap.add_argument("--only", default="", help="comma-separated runs to do, e.g. tuned-flood,tuned-idle (default: all)")
    ns = ap.parse_args(argv)
    seconds = 600.0 if ns.full else ns.seconds
    configs = [("default", {"UWARM_RT_GC": "default", "UWARM_RT_FIFO": "0"}),
               ("tuned", {"UWARM_RT_GC": "idle", "UWARM_RT_FIFO": "50"})]
    loads = {"idle": "idle", "stress": "other core loaded", "flood": "parameter flood 100/s",
             "live": "live bridge, a client on every channel",
             "live_frozen": f"live bridge, the client frozen after {FREEZE_AFTER_S:g} s"}
    runs = [(name, env, load) for name, env in configs for load in ("idle", "stress")]
    runs.append(("tuned", configs[1][1], "flood"))  # the flood: with the options that meet the most
    # issue 15: what the live bridge costs the loop, with a client reading everything and one that stopped
    runs += [("tuned", configs[1][1], load) for load in ("live", "live_frozen")]
    runs += [("composed", configs[1][1], load) for load in ("idle", "stress")]  # the loop inside driver_node
    if ns.only:
        runs = [r for r in runs if f"{r[0]}-{r[2]}" in ns.only.split(",")]
    rows, commands = [], []
    for name, env, load in runs:
        tag = f"{name}-{load}"
        composed = name == "composed"
        stats, cmd, note = run_graph(seconds, env, load, tag, composed)
        extra = {"stress": "  (+ `python -c 'while True: pass'`)",
                 "flood": f"  (+ `python {' '.join(FLOOD[1:])}`: {note})",
                 "live": f"  (+ `python {' '.join(LIVE[1:])} --port PORT`: {note})",
                 "live_frozen": f"  (+ `python {' '.join(LIVE[1:])} --port PORT --freeze-after "
                                f"{FREEZE_AFTER_S:g}`: {note})"}.get(load, "")
        commands.append(f"{' '.join(f'{k}={v}' for k, v in env.items())} {cmd}{extra}")
        rows.append({"config": name, "load": loads[load], **(analyse_composed(stats) if composed else analyse(stats))})

    print(f"Real-time `sim` graph (two nodes: sim_node, adrc_node) and `hil_composed` (composed: the loop in "
          f"driver_node, virtual CANopen drives) at 20 Hz, {seconds:g} s measured per configuration "
          f"(after {WARMUP_S:g} s warm-up), {os.cpu_count()} cores. SCHED_FIFO for the nodes: {fifo_permitted()}.\n")
    print("| options | load | cycles | jitter p50 / p99 / max [ms] | state→command p50 / p99 / max [ms] | "
          "adrc_node alone p99 [ms] | misses (adrc + sim; composed: loop + driver) | sim step p99 [ms] | "
          "machine stalls > 5 ms (probe max [ms]) | misses at a machine stall |")
    print("|---|---|---:|---|---|---:|---|---:|---:|---:|")
    for r in rows:
        o = r["options"]
        print(f"| {r['config']} (gc {o.get('gc')}, {o.get('sched')}) | {r['load']} | {r['cycles']} | "
              f"{r['jitter_p50_ms']:.3f} / {r['jitter_p99_ms']:.3f} / {r['jitter_max_ms']:.3f} | "
              f"{r['latency_p50_ms']:.3f} / {r['latency_p99_ms']:.3f} / {r['latency_max_ms']:.3f} | "
              f"{r['adrc_latency_p99_ms']:.3f} | {r['misses']} ({r['adrc_misses']} + {r['sim_held_steps']}) | "
              f"{r['sim_step_p99_ms']:.2f} | {r['machine_stalls']} ({r['machine_late_max_ms']:.1f}) | "
              f"{r['misses_at_machine_stalls']} |")
    print("\nMachine stalls: `bench/_probe.py` ran beside each graph (SCHED_FIFO 98, above the nodes; 200 Hz "
          "sleeps doing no work); a stall is a wake-up > 5 ms late, which only the machine (hypervisor, "
          "kernel) can cause. A miss within 0.25 s of one is counted in the last column.\n")
    print("\nComposed rows: state→command is the loop's own (feedback read -> command handed to the driver), "
          "jitter that of the driver's cycle, whose start writes the command to the drives.\n")
    print("\nTargets (issue 8): jitter p99 <= 1 ms, max <= 5 ms; latency p99 <= 2 ms; zero deadline misses. "
          "Composed (issue 13): state→command p99 <= 1 ms, jitter p99 <= 1 ms.\n")
    print("| options | load | jitter p99 | jitter max | latency p99 | misses |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        def ok(key: str, fmt: str = "{:.3f} ms", r: dict[str, Any] = r) -> str:
            v = r[key]
            target = (COMPOSED_TARGETS if r["config"] == "composed" else TARGETS)[key]
            return f"{fmt.format(v)} {'met' if v <= target else '**not met**'}"
        print(f"| {r['config']} | {r['load']} | {ok('jitter_p99_ms')} | {ok('jitter_max_ms')} | "
              f"{ok('latency_p99_ms')} | {ok('misses', '{}')} |")
    print("\nCommands:\n")
    for c in commands:
        print(f"- `{c}`")
    out = ROOT / "bench" / "results" / "loop_timing.json"
    out.write_text(json.dumps({"seconds": seconds, "rows": rows, "commands": commands}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
