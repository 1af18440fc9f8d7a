"""Benchmark: `uwarm report` on a 1-hour bag at the rig's rates (target: <= 10 s).

    source scripts/env.sh && python bench/report.py [--bag PATH] [--hours H] [--repeat N] [--regenerate]

The bag is synthetic but has the graph's layout: 20 Hz /joint_states, /reference, /joint_command,
/adrc/state, /sim/ground_truth and /clock (6 x 72 000 messages for an hour), the three
/uwarm/run_config documents, zstd chunks of 1 MiB, as recorder_node writes them. Messages are
encoded with mcap_ros2's CDR encoder from the installed .msg definitions (not with the report's
own decoder: that would test nothing). The bag is generated once and reused.

Timed: the command a user types, `uwarm report BAG --out DIR` (a fresh process: Python start,
imports, reading, metrics, figures, files), with its progress bar on; then one in-process run
split into phases. Benchmarks are not tests: nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "uwarm_tools"))

from mcap_ros2._dynamic import serialize_dynamic  # noqa: E402
from uwarm_tools.bag import BagWriter, msgdefs  # noqa: E402

RATE_HZ = 20.0
TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/reference": "uwarm_msgs/msg/JointReference",
    "/joint_command": "uwarm_msgs/msg/JointTorqueCommand",
    "/adrc/state": "uwarm_msgs/msg/AdrcState",
    "/sim/ground_truth": "uwarm_msgs/msg/SimGroundTruth",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/uwarm/run_config": "std_msgs/msg/String",
}
NAMES = ["joint1", "joint2"]


def generate(path: Path, hours: float) -> int:
    """Write the synthetic bag; returns the number of messages."""
    encoders = {t: serialize_dynamic(ty, msgdefs.full_text(ty))[ty] for t, ty in TYPES.items()}
    gt_fields = {line.split()[1] for line in msgdefs.full_text(TYPES["/sim/ground_truth"]).split("\n===")[0]
                 .splitlines() if line.strip() and not line.strip().startswith("#") and len(line.split()) > 1}
    qos = {"reliability": "reliable", "durability": "transient_local", "depth": 1000}
    count = 0
    path.parent.mkdir(parents=True, exist_ok=True)
    with BagWriter(path, compression="zstd", metadata_yaml=True) as w:
        for topic, ty in TYPES.items():
            w.add_topic(topic, ty, qos)
        for node, package, params in (
            ("/sim_node", "uwarm_sim", {"scenario": "bench_hour", "duration_s": hours * 3600.0,
                                        "disturbance.kind": "eq19", "disturbance.start_s": 10.0,
                                        "arm.link_length": [0.32, 0.32], "clock_mode": "lockstep"}),
            ("/reference_node", "uwarm_control", {"reference.kind": "eq17"}),
            ("/adrc_node", "uwarm_control", {"eso.b1": [2000.0, 2000.0], "nlsef.c": [2.7, 1.3],
                                             "arm.torque_limit": [28.0, 11.0]}),
        ):
            doc = {"node": node, "package": package, "version": "0.1.0", "source": "bench", "parameters": params}
            w.write("/uwarm/run_config", encoders["/uwarm/run_config"]({"data": yaml.safe_dump(doc)}), 0)
            count += 1
        n = round(hours * 3600.0 * RATE_HZ) + 1
        for k in range(n):
            t = k / RATE_HZ
            stamp_ns = k * 50_000_000
            header = {"stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
                      "frame_id": ""}
            qd = [math.pi / 4 + math.pi / 4 * math.sin(0.5 * t + math.pi / 4),  # Eq. 17
                  math.pi / 6 * math.sin(0.8 * t + math.pi / 4)]
            w_dist = [5 + 15 * math.sin(0.5 * t - math.pi / 4), 5 + 2 * math.sin(0.5 * t + math.pi / 6)] \
                if t >= 10 else [0.0, 0.0]
            e = [0.1 * math.exp(-t) + 0.01 * w_dist[0] / 20 * math.sin(0.7 * t),
                 0.1 * math.exp(-2 * t) + 0.005 * math.cos(0.9 * t)]
            q = [qd[0] - e[0], qd[1] - e[1]]
            tau = [6.0 + w_dist[0] * 0.5 + math.sin(t), 1.5 + 0.2 * math.cos(t)]
            z3 = [-w_dist[0] * 0.4, -w_dist[1] * 0.9]
            msgs = {
                "/clock": {"clock": header["stamp"]},
                "/reference": {"header": header, "name": NAMES, "position": qd, "velocity": [0.1, 0.2],
                               "acceleration": [0.0, 0.0]},
                "/joint_states": {"header": header, "name": NAMES, "position": q, "velocity": [0.0, 0.0],
                                  "effort": tau},
                "/adrc/state": {"header": header, "name": NAMES, "td_v1": qd, "td_v2": [0.1, 0.2], "eso_z1": q,
                                "eso_z2": [0.0, 0.0], "eso_z3": z3, "u": [1.0, 2.0], "u_comp": [1.0, 2.0],
                                "tau": tau, "error": e},
                "/joint_command": {"header": header, "name": NAMES, "effort": tau, "controller": "adrc", "seq": k},
                "/sim/ground_truth": {"header": header, "name": NAMES, "position": q, "velocity": [0.0, 0.0],
                                      "external_torque": w_dist, "applied_torque": tau,
                                      **({"acceleration": [0.0, 0.0]} if "acceleration" in gt_fields else {}),
                                      **({"total_disturbance": [z * 1.02 for z in z3]}
                                         if "total_disturbance" in gt_fields else {})},
            }
            for topic, msg in msgs.items():
                w.write(topic, encoders[topic](msg), stamp_ns)
                count += 1
    return count


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", type=Path, default=Path("/tmp/uwarm-bench/hour/hour.mcap"))
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--regenerate", action="store_true")
    ns = parser.parse_args()

    if ns.regenerate or not ns.bag.is_file():
        t0 = time.perf_counter()
        n = generate(ns.bag, ns.hours)
        print(f"generated {ns.bag}: {n} messages, {ns.bag.stat().st_size / 1e6:.1f} MB in "
              f"{time.perf_counter() - t0:.1f} s")
    print(f"bag: {ns.bag} ({ns.bag.stat().st_size / 1e6:.1f} MB)")

    out = ns.bag.parent / "report"
    cmd = ["uwarm", "report", str(ns.bag), "--out", str(out)]
    times = []
    for i in range(ns.repeat):
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
        times.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            print(proc.stdout, proc.stderr, file=sys.stderr)
            return 1
        if i == 0:
            print("$ " + " ".join(cmd))
            print(proc.stdout.strip())
            bar = [s for s in proc.stderr.replace("\r", "\n").splitlines() if "%|" in s]
            if bar:
                print(f"(progress bar, last state: {bar[-1].strip()})")
    print(f"\nwall time of `uwarm report` over {ns.repeat} runs: min {min(times):.2f} s, "
          f"median {statistics.median(times):.2f} s, max {max(times):.2f} s")

    # One in-process run, by phase.
    from uwarm_tools.report.figures import draw_all
    from uwarm_tools.report.metrics import run_metrics
    from uwarm_tools.report.runs import load_run

    t0 = time.perf_counter()
    run = load_run(ns.bag)
    t1 = time.perf_counter()
    run.label = run.controller or run.name
    metrics = run_metrics(run)
    t2 = time.perf_counter()
    fig_dir = ns.bag.parent / "figures-phase"
    shutil.rmtree(fig_dir, ignore_errors=True)
    made, _ = draw_all([run], fig_dir, settle_band=0.02)
    t3 = time.perf_counter()
    print(f"in-process phases: read + decode {t1 - t0:.2f} s ({sum(run.topics.values())} messages), "
          f"metrics {t2 - t1:.3f} s, figures {t3 - t2:.2f} s ({len(made)} PNGs); "
          f"samples {metrics['samples']}, RMSE {np.round(list(metrics['rmse_rad'].values()), 4).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
