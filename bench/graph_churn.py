"""Node churn on an armed realtime sim graph: control-loop stalls and command-deadline trips per DDS setup.

    python bench/graph_churn.py [--rounds 12] [--modes localhost,suite] [--no-load]

Each round kills one node with SIGKILL (reference_node and recorder_node in turn), restarts it,
and runs `uwarm status` (a CLI participant joining and leaving), on the armed and running
`realtime_endurance` graph of tests/test_faults_graph.py (sim and controller with the rig's
real-time options). The nodes run with `UWARM_STALL_DUMP_S=0.1`: a stall is a control loop that
came round 0.1 s late; it counts as "in publish()" when a thread's top frame was rclpy's publish.
Dumps written once the graph is stopping are not counted. Trips are the plant's
`deadline_trips` at the end (a trip re-arms and restarts the reference, as an operator would).

Modes (each in a process of its own: Fast DDS reads its XML profile once per process):
- `localhost`: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (rmw_fastrtps adds shared memory);
- `suite`: what the tests run, tests/support.py LOCALHOST_DDS (config/dds/localhost_udp.xml).
With load (the default), a busy loop pinned to the last core runs throughout, as in hil_repeat.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOG = "import os\nos.sched_setaffinity(0, {max(os.sched_getaffinity(0))})\nwhile True:\n    pass\n"
MODES = ("localhost", "suite")
DUMP_S = "0.1"


def _mode_env(mode: str) -> dict[str, str]:
    from support import LOCALHOST_DDS

    if mode == "suite":
        return dict(LOCALHOST_DDS)
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _count(log: str) -> tuple[int, int]:
    """(stalls, of which in publish()) in one node's log."""
    blocks = log.split("Timeout (")[1:]
    in_publish = sum(1 for b in blocks if re.search(r"rclpy/publisher\.py\", line \d+ in publish\n", b))
    return len(blocks), in_publish


def run_mode(mode: str, rounds: int) -> dict[str, object]:
    """One mode's churn, in this process (``--child``)."""
    sys.path.insert(0, str(ROOT / "tests"))
    import support

    for pkg in support.PYTHON_PACKAGES:
        sys.path.insert(0, str(ROOT / "src" / pkg))

    env_of = support.dds_env
    extra = {**_mode_env(mode), "UWARM_STALL_DUMP_S": DUMP_S}

    def dds_env(domain: int) -> dict[str, str]:
        env = {k: v for k, v in env_of(domain).items() if k not in support.LOCALHOST_DDS}
        return {**env, **extra}

    for key in support.LOCALHOST_DDS:
        os.environ.pop(key, None)
    os.environ.update(_mode_env(mode))
    import test_faults_graph as tfg

    tfg.dds_env = dds_env
    tmp = Path(tempfile.mkdtemp(prefix=f"churn-{mode}-"))
    graph = tfg.Graph(support.pick_domain(), tmp)
    for node in ("recorder_node", "reference_node", "adrc_node", "sim_node"):
        graph.start(node)
    peer = tfg.Peer(graph.domain)
    rearmed = 0
    try:
        peer.spin_until(lambda: peer.diag.get("adrc_node", (0, {}))[1].get("plant") == "DISARMED"
                        and len(peer.states) >= 10 and peer.references > 0, 60, "adrc_node following the sim")
        peer.call(tfg.ARM_SERVICE)
        peer.start()
        for r in range(rounds):
            victim = ("reference_node", "recorder_node")[r % 2]
            graph.kill(victim, signal.SIGKILL)
            peer.spin(1.0)
            graph.start(victim)
            peer.spin(3.0)
            subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "status"], env=dds_env(graph.domain),
                           capture_output=True, timeout=60, cwd=ROOT)
            peer.spin(1.0)
            if peer.op.engagement is not None and peer.op.engagement.state != "ARMED":
                rearmed += 1
                peer.call(tfg.ARM_SERVICE)
                peer.start()
        trips = int(peer.op.engagement.deadline_trips) if peer.op.engagement is not None else -1
        logs = {n: graph.log_files[n].read_text(errors="replace") for n in ("sim_node", "adrc_node")}
    finally:
        peer.close()
        graph.close()
    stalls = {n: _count(text) for n, text in logs.items()}
    return {"mode": mode, "rounds": rounds, "trips": trips, "rearmed": rearmed,
            "stalls": {n: s[0] for n, s in stalls.items()}, "in_publish": {n: s[1] for n, s in stalls.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--no-load", action="store_true")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    ns = parser.parse_args(argv)
    if ns.child:
        print(json.dumps(run_mode(ns.child, ns.rounds)))
        return 0
    modes = [m for m in ns.modes.split(",") if m]
    if unknown := [m for m in modes if m not in MODES]:
        parser.error(f"unknown mode(s) {unknown}: choose from {', '.join(MODES)}")
    hog = None if ns.no_load else subprocess.Popen([sys.executable, "-c", HOG])
    rows = []
    try:
        for mode in modes:
            t0 = time.monotonic()
            out = subprocess.run([sys.executable, __file__, "--child", mode, "--rounds", str(ns.rounds)],
                                 capture_output=True, text=True, cwd=ROOT)
            if out.returncode != 0:
                print(out.stdout[-2000:] + out.stderr[-4000:], file=sys.stderr)
                return 1
            rows.append((json.loads(out.stdout.strip().splitlines()[-1]), time.monotonic() - t0))
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    print(f"Load: {'none' if hog is None else 'a busy loop on the last core'}. {ns.rounds} rounds per mode "
          f"(kill -9 and restart of reference_node / recorder_node in turn, then `uwarm status`).\n")
    print("| DDS | stalls sim_node (in publish) | stalls adrc_node (in publish) | deadline trips | wall [s] |")
    print("|---|---:|---:|---:|---:|")
    for r, wall in rows:
        s, p = r["stalls"], r["in_publish"]
        print(f"| {r['mode']} | {s['sim_node']} ({p['sim_node']}) | {s['adrc_node']} ({p['adrc_node']}) "
              f"| {r['trips']} | {wall:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
