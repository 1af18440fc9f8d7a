"""Recorder throughput: messages/s sustained to MCAP without a drop, and CPU at the rig's rates.

    python bench/recorder_throughput.py [--step-s 3]

- Ramp: one recorder_node per rate (topics: /flood), a publisher here sends sensor_msgs/JointState
  (2 joints, as on the rig) at 500, 1000, ... messages/s for --step-s seconds. A rate is sustained
  when the bag holds every message sent and its rosbag2 metadata custom_data ``dropped_messages``
  is 0 (a message the DDS history overwrote before the recorder took it shows as a missing count).
- CPU: the rig's mix (6 topics at 20 Hz, ~120 messages/s, like the sim graph) for 20 s;
  recorder CPU = delta of /proc/<pid>/stat utime + stime over wall time.
Prints Markdown; also writes bench/results/recorder_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
RATES = (500, 1000, 2000, 4000, 8000, 16000)
RIG_TOPICS = ("/joint_states", "/joint_command", "/reference", "/adrc/state", "/sim/ground_truth", "/clock")
TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def start_recorder(out: Path, topics: list[str], env: dict[str, str]) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "uwarm_tools.recorder_node", "--ros-args", "-p", f"output_dir:={out}",
           "-p", "run_name:=tp", "-p", f"topics:=[{','.join(topics)}]"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def bag_counts(out: Path) -> tuple[dict[str, int], int]:
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info["topics_with_message_count"]}
    return counts, int(info.get("custom_data", {}).get("dropped_messages", "0"))


def publish(node: Any, pubs: list[Any], executor: Any, rate: float, seconds: float) -> int:
    """Send ``rate`` messages/s (spread over the publishers) for ``seconds``; returns how many were sent."""
    from sensor_msgs.msg import JointState

    msg = JointState(name=["joint1", "joint2"], position=[1.0, 0.3], velocity=[0.0, 0.1], effort=[2.0, 1.0])
    sent, t0 = 0, time.monotonic()
    while (now := time.monotonic()) - t0 < seconds:
        due = int((now - t0) * rate)
        while sent < due:
            msg.header.stamp = node.get_clock().now().to_msg()
            pubs[sent % len(pubs)].publish(msg)
            sent += 1
        executor.spin_once(timeout_sec=0.001)
    return sent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--step-s", type=float, default=3.0)
    ns = ap.parse_args(argv)
    domain = random.SystemRandom().randint(1, 101)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
    from sensor_msgs.msg import JointState
    from uwarm_ros.rosutil import init_rclpy

    init_rclpy(domain_id=domain)
    node = rclpy.create_node("throughput_pub")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    qos = QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.VOLATILE)  # the graph's publishers, without the history
    work = Path(tempfile.mkdtemp(prefix="uwarm-throughput-"))

    def session(topics: list[str], rate: float, seconds: float, tag: str) -> dict[str, Any]:
        pubs = [node.create_publisher(JointState, t, qos) for t in topics]
        out = work / tag
        rec = start_recorder(out, topics, env)
        t_end = time.monotonic() + 30
        while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        c0, w0 = cpu_s(rec.pid), time.monotonic()
        sent = publish(node, pubs, ex, rate, seconds)
        achieved = sent / (time.monotonic() - w0)
        time.sleep(0.5)
        c1, w1 = cpu_s(rec.pid), time.monotonic()
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
        for p in pubs:
            node.destroy_publisher(p)
        counts, dropped = bag_counts(out)
        return {"rate": rate, "achieved": achieved, "sent": sent, "recorded": sum(counts.values()),
                "dropped": dropped, "cpu_pct": 100 * (c1 - c0) / (w1 - w0)}

    ramp = []
    for rate in RATES:
        r = session(["/flood"], rate, ns.step_s, f"ramp-{rate}")
        ramp.append(r)
        if r["recorded"] < r["sent"] or r["dropped"]:
            break
    rig = session(list(RIG_TOPICS), 20.0 * len(RIG_TOPICS), 20.0, "rig")
    node.destroy_node()
    rclpy.shutdown()

    ok = [r for r in ramp if r["recorded"] == r["sent"] and not r["dropped"]]
    print(f"Recorder throughput: sensor_msgs/JointState to MCAP (zstd), {ns.step_s:g} s per rate, one "
          "recorder per rate, publisher in another process.\n")
    print("| asked [msg/s] | achieved by the publisher [msg/s] | sent | in the bag | dropped (custom_data) | "
          "recorder CPU [%] |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in ramp:
        print(f"| {r['rate']} | {r['achieved']:.0f} | {r['sent']} | {r['recorded']} | {r['dropped']} | "
              f"{r['cpu_pct']:.0f} |")
    best = max((r["achieved"] for r in ok), default=0.0)
    limit = "the first rate with a loss ends the ramp" if len(ok) < len(ramp) else \
        "no loss up to the ramp's top rate: the limit is above it"
    print(f"\nSustained without a drop: **{best:.0f} messages/s** ({limit}).\n")
    print(f"At the rig's rates ({len(RIG_TOPICS)} topics x 20 Hz = {rig['achieved']:.0f} msg/s, 20 s): recorder "
          f"CPU **{rig['cpu_pct']:.1f} %** of one core; {rig['recorded']} of {rig['sent']} recorded, "
          f"{rig['dropped']} dropped.")
    (ROOT / "bench" / "results" / "recorder_throughput.json").write_text(
        json.dumps({"ramp": ramp, "rig": rig, "sustained_msgs_per_s": best}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
