"""Start-up: from `uwarm launch` to each node ready and to the whole graph ready (issue 12 item 7).

    python bench/startup.py [--runs N] [--only sim,hil-rs232,hil-canopen]

A node is ready at its first log line (the end of its constructor: parameters read, plant or
controller built, topics and services up). The graph is ready when `uwarm engage` would arm it:
every node discovered, the controller and the reference reading the plant's state and engagement,
and live states and references on the wire (uwarm_tools.operate.Operator.graph_ready). Each run
is a fresh launch on a domain of its own; the table gives the median and the worst of N runs.
Target: graph ready in 3 s or less.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {
    "sim": ["sim", "--arg", "clock=realtime"],
    "hil-rs232": ["hil", "--arg", "transport=rs232"],
    "hil-canopen": ["hil", "--arg", "transport=canopen"],
}
TOTALS = {"graph": "graph ready", "late": "a new node discovers the ready graph"}
LATE_JOINER = """
import sys, time
from uwarm_ros.rosutil import init_rclpy
import rclpy
init_rclpy()
node = rclpy.create_node("late_joiner")
t0 = time.monotonic()
while not set(sys.argv[1:]) <= set(node.get_node_names()):
    rclpy.spin_once(node, timeout_sec=0.01)
    if time.monotonic() - t0 > 30:
        raise SystemExit(f"not discovered in 30 s: {sorted(node.get_node_names())}")
print(time.monotonic() - t0)
"""
NODE_LINE = re.compile(r"^\[(\w+)\] \[(INFO|WARN|ERROR)\]")


def one_run(name: str, tmp: Path) -> dict[str, float]:
    from uwarm_tools.operate import Operator
    from uwarm_tools.profile import load_profile

    domain = random.randint(1, 101)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "PYTHONUNBUFFERED": "1"}
    run_dir = tmp / f"{name}-{domain}"
    args = [*CONFIGS[name], "--arg", f"run={run_dir.name}", "--arg", f"run_dir={run_dir}"]
    if name.startswith("hil"):
        args += ["--arg", "scenario=paper_nominal"]
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "launch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, cwd=ROOT)
    ready: dict[str, float] = {}
    nodes: list[str] = []

    def pump() -> None:
        for line in iter(proc.stdout.readline, ""):
            if m := re.search(r"started (\w+) \(pid", line):
                nodes.append(m.group(1))
            if (m := NODE_LINE.match(line)) and m.group(1) not in ready:
                ready[m.group(1)] = time.monotonic() - t0

    thread = threading.Thread(target=pump, daemon=True)
    thread.start()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    required = load_profile(CONFIGS[name][0], dict(a.split("=", 1) for a in args[2::2])).engage_nodes
    op = Operator("startup_bench", domain_id=domain)
    try:
        op.listen("/joint_states", "/reference")
        if not op.spin_until(lambda: set(required) <= set(nodes) and not op.graph_ready(required), 60.0):
            raise RuntimeError(f"{name}: graph not ready in 60 s: {op.graph_ready(required)}")
        graph = time.monotonic() - t0
        # A person's first command into the running graph (`uwarm arm`): how long a new process's
        # node takes to discover the graph's nodes.
        probe = subprocess.run([sys.executable, "-c", LATE_JOINER, *required], capture_output=True, text=True,
                               env=env, cwd=ROOT, timeout=60)
        if probe.returncode != 0:
            raise RuntimeError(f"{name}: late joiner failed: {probe.stdout[-500:]}{probe.stderr[-500:]}")
        late = float(probe.stdout.split()[-1])
    finally:
        op.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        thread.join(timeout=5)
    return {**{f"node:{n}": ready.get(n, float("nan")) for n in nodes}, "graph": graph, "late": late}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--only", default=",".join(CONFIGS))
    ns = parser.parse_args(argv)
    import statistics
    import tempfile

    print("| graph | what | median [s] | worst [s] | target |\n|---|---|---:|---:|---|")
    with tempfile.TemporaryDirectory(prefix="uwarm-startup-") as tmp:
        for name in ns.only.split(","):
            runs = [one_run(name, Path(tmp)) for _ in range(ns.runs)]
            keys = sorted({k for r in runs for k in r}, key=lambda k: (k in TOTALS, k))
            for key in keys:
                values = [r[key] for r in runs if key in r]
                target = "<= 3 s: " + ("met" if max(values) <= 3.0 else "not met") if key == "graph" else ""
                what = TOTALS.get(key, f"{key[5:]} ready")
                print(f"| {name} | {what} | {statistics.median(values):.2f} | {max(values):.2f} | {target} |",
                      flush=True)
    print(f"\n{ns.runs} launches each; times from `uwarm launch` to the node's first log line, and to "
          "`uwarm engage`'s readiness (uwarm_tools.operate.Operator.graph_ready, over the nodes it waits for: "
          "the required ones); then a new process's node (as `uwarm arm` starts one), from its creation to "
          "seeing every required node.")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src" / "uwarm_tools"))
    raise SystemExit(main())
