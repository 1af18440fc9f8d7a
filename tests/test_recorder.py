"""recorder_node end to end over real DDS: a recorder subprocess, publishers in this process.

Run with the ROS environment: bash -c 'source scripts/env.sh && python -m pytest tests/test_recorder.py -q'.
Each test gets its own ROS_DOMAIN_ID and localhost-only discovery.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from support import assert_same, fill, start_recorder, stop, wait_for_subscribers
from uwarm_tools.bag import BagDamageError, bag_summary, iter_raw, read_messages
from uwarm_tools.report import main as report_main

ROOT = Path(__file__).resolve().parents[1]
N = 60  # messages per topic, published faster than the rig's 20 Hz


pytestmark = pytest.mark.usefixtures("ros_workspace")  # starting nodes needs the build: fail, never skip


def test_records_every_message(tmp_path: Path, domain: int, ros: tuple[Node, SingleThreadedExecutor]) -> None:
    """Every message of every uwarm_msgs type (and of PoseStamped, never used by the project) over
    real DDS, decoded field for field by our reader and by an independent one (rosbags)."""
    from uwarm_msgs.msg import AdrcState, JointReference, JointTorqueCommand, SimGroundTruth

    node, executor = ros
    run_dir = tmp_path / "bags" / "run1"
    uwarm_types = {"/reference": JointReference, "/adrc/state": AdrcState, "/sim/ground_truth": SimGroundTruth}
    pub_js = node.create_publisher(JointState, "/joint_states", 10)
    pub_cmd = node.create_publisher(JointTorqueCommand, "/joint_command",
                                    QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub_pose = node.create_publisher(PoseStamped, "/pose",  # a type the project never uses
                                     QoSProfile(depth=N, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pubs_uwarm = {t: node.create_publisher(c, t, 10) for t, c in uwarm_types.items()}
    pub_skip = node.create_publisher(String, "/excluded", 10)
    proc = start_recorder(domain, f"output_dir:={run_dir}", "exclude:=[/excluded]", "compression:=lz4")
    try:
        wait_for_subscribers(executor, [pub_js, pub_cmd, pub_pose, *pubs_uwarm.values()], proc)
        sent: dict[str, list[Any]] = {t: [] for t in ("/joint_states", "/joint_command", "/pose", *uwarm_types)}
        for k in range(N):
            js = JointState(name=["joint1", "joint2"], position=[0.01 * k, -0.02 * k],
                            velocity=[1.0, 2.0 * k], effort=[0.5, -0.5])
            js.header.stamp.sec, js.header.stamp.nanosec = 7, k * 1000
            cmd = JointTorqueCommand(name=["joint1", "joint2"], effort=[0.1 * k, 0.2], controller="adrc",
                                     seq=k)
            cmd.header.stamp = js.header.stamp
            pose = PoseStamped()
            pose.header.frame_id = f"f{k}"
            pose.pose.position.x = float(k)
            out = [("/joint_states", pub_js, js), ("/joint_command", pub_cmd, cmd), ("/pose", pub_pose, pose)]
            out += [(t, pubs_uwarm[t], fill(c(), k)) for t, c in uwarm_types.items()]
            for topic, pub, msg in out:
                pub.publish(msg)
                sent[topic].append(msg)
            pub_skip.publish(String(data="not recorded"))
            time.sleep(0.003)
        time.sleep(0.3)
    finally:
        code, out_text = stop(proc)
    assert code == 0, out_text
    assert "closed" in out_text and f"/joint_states: {N}" in out_text, out_text
    assert "dropped 0 messages" in out_text, out_text

    bag = run_dir / "run1.mcap"  # run_name defaults to the output_dir's basename
    got: dict[str, list[Any]] = {}
    for m in read_messages(bag):
        got.setdefault(m.topic, []).append(m)
    assert "/excluded" not in got
    assert "/rosout" in got  # recorded on purpose (see recorder_node's docstring)
    for topic, msgs in sent.items():
        assert len(got[topic]) == N, topic
        for i, (ros_msg, m) in enumerate(zip(msgs, got[topic], strict=True)):
            assert_same(ros_msg, m.message, f"{topic}[{i}]")
    for topic, msgs in got.items():  # log times never go back on a channel
        times = [m.log_time_ns for m in msgs]
        assert times == sorted(times), topic
    # publish_time is the header stamp for stamped types
    js_raw = list(iter_raw(bag, ["/joint_states"]))
    assert [r.publish_time_ns for r in js_raw] == [7_000_000_000 + k * 1000 for k in range(N)]

    summary = bag_summary(bag)
    assert summary["profile"] == "ros2"
    topics = summary["topics"]
    assert topics["/pose"]["type"] == "geometry_msgs/msg/PoseStamped"
    assert {t["schema_encoding"] for t in topics.values()} == {"ros2msg"}
    assert {t["message_encoding"] for t in topics.values()} == {"cdr"}
    qos = {t: yaml.safe_load(topics[t]["metadata"]["offered_qos_profiles"]) for t in sent}
    assert qos["/joint_command"][0]["reliability"] == "best_effort"
    assert qos["/pose"][0]["durability"] == "transient_local"
    assert qos["/joint_states"][0]["reliability"] == "reliable"
    assert all(topics[t]["metadata"]["topic_type_hash"].startswith("RIHS01_") for t in sent)
    assert summary["rosbag2"]["ros_distro"] == "jazzy"
    custom = summary["rosbag2"]["custom_data"]
    assert custom["dropped_messages"] == "0" and json.loads(custom["dropped_messages_by_topic"]) == {}

    # rosbags: the directory is a rosbag2 bag (metadata.yaml), and it re-derives every type hash
    # from our stored definitions and compares it with the one the live graph reported.
    with AnyReader([run_dir]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        decoded: dict[str, list[tuple[int, Any]]] = {}
        for c, t, raw in reader.messages([c for c in reader.connections if c.topic in sent]):
            decoded.setdefault(c.topic, []).append((t, reader.deserialize(raw, c.msgtype)))
    assert all(counts[t] == N for t in sent), counts
    for topic, msgs in sent.items():
        assert [t for t, _ in decoded[topic]] == sorted(t for t, _ in decoded[topic]), topic
        for i, (ros_msg, (_, d)) in enumerate(zip(msgs, decoded[topic], strict=True)):
            assert_same(ros_msg, d, f"rosbags {topic}[{i}]")


def test_kill_minus_9_loses_at_most_the_last_second(
        tmp_path: Path, domain: int, ros: tuple[Node, SingleThreadedExecutor],
        capsys: pytest.CaptureFixture[str]) -> None:
    """20 Hz for 4 s, then SIGKILL: every message older than 1 s before the kill is in the file,
    the reader says where the damage is, and the report covers the run up to it (exit 1)."""
    from uwarm_msgs.msg import JointReference

    node, executor = ros
    run_dir = tmp_path / "killed"
    from uwarm_ros.rosutil import PUBLISH_QOS

    # The nodes' publishing QoS (transient local, deep history): a reader matched a moment after the
    # writer saw it still gets the first messages (with a volatile writer the first 5 were lost once).
    pub_js = node.create_publisher(JointState, "/joint_states", PUBLISH_QOS)
    pub_ref = node.create_publisher(JointReference, "/reference", PUBLISH_QOS)
    proc = start_recorder(domain, f"output_dir:={run_dir}", "topics:=[/joint_states,/reference]")
    sent: list[tuple[float, int, JointState, JointReference]] = []
    try:
        wait_for_subscribers(executor, [pub_js, pub_ref], proc)
        next_t = time.monotonic()
        for k in range(80):  # 4 s at 20 Hz
            stamp = divmod(k * 50_000_000, 1_000_000_000)
            js = JointState(name=["joint1", "joint2"], position=[0.01 * k, -0.02 * k], velocity=[0.0, 0.0],
                            effort=[0.0, 0.0])
            ref = JointReference(name=["joint1", "joint2"], position=[0.01 * k + 0.05, -0.02 * k],
                                 velocity=[0.0, 0.0], acceleration=[0.0, 0.0])
            js.header.stamp.sec, js.header.stamp.nanosec = stamp
            ref.header.stamp = js.header.stamp
            pub_js.publish(js)
            pub_ref.publish(ref)
            sent.append((time.monotonic(), k, js, ref))
            next_t += 0.05
            time.sleep(max(0.0, next_t - time.monotonic()))
        killed_at = time.monotonic()
        proc.send_signal(signal.SIGKILL)
    finally:
        code, out = stop(proc)
    assert code == -signal.SIGKILL, out
    assert not (run_dir / "metadata.yaml").exists()  # written on close only: the kill leaves none
    bag = run_dir / "killed.mcap"

    with pytest.raises(BagDamageError, match=r"truncated.*byte offset \d+"):
        list(read_messages(bag))
    damage: list[BagDamageError] = []
    got: dict[str, list[Any]] = {"/joint_states": [], "/reference": []}
    for m in read_messages(bag, recover=True, damage=damage):
        got[m.topic].append(m.message)
    assert len(damage) == 1 and damage[0].kind == "truncated" and damage[0].offset > 0
    old = [s for s in sent if s[0] <= killed_at - 1.0]
    assert len(old) >= 55, "the publisher itself was too slow to test anything"
    assert len(got["/joint_states"]) >= len(old), (len(got["/joint_states"]), len(old))
    for _, k, js, ref in old:  # in order, field for field
        assert_same(js, got["/joint_states"][k], f"/joint_states[{k}]")
        assert_same(ref, got["/reference"][k], f"/reference[{k}]")

    code = report_main([str(run_dir), "--out", str(tmp_path / "report"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "incomplete bag" in err and f"byte offset {damage[0].offset}" in err, err
    doc = json.loads((tmp_path / "report" / "report.json").read_text())
    assert doc["complete"] is False and doc["damage"][0]["byte_offset"] == damage[0].offset
    # The cut may fall between a state and its reference: a state without one is not matched.
    assert doc["samples"] == min(len(got["/joint_states"]), len(got["/reference"]))
    assert doc["rmse_rad"]["joint1"] == pytest.approx(0.05, rel=1e-9)
    assert "Warning: incomplete bag" in (tmp_path / "report" / "report.md").read_text()


def test_split_by_duration(tmp_path: Path, domain: int, ros: tuple[Node, SingleThreadedExecutor]) -> None:
    node, executor = ros
    run_dir = tmp_path / "split"
    pub = node.create_publisher(JointState, "/joint_states", 10)
    proc = start_recorder(domain, f"output_dir:={run_dir}", "run_name:=sp", "topics:=[/joint_states]",
                          "split_duration_s:=1.0")
    try:
        wait_for_subscribers(executor, [pub], proc)
        for k in range(70):  # 3.5 s at 20 Hz
            pub.publish(JointState(name=["joint1"], position=[float(k)]))
            time.sleep(0.05)
        time.sleep(0.3)
    finally:
        code, out = stop(proc)
    assert code == 0, out
    files = sorted(run_dir.glob("*.mcap"))
    names = [f.name for f in files]
    assert len(files) >= 3 and all(n.startswith("sp_") for n in names), names
    info = yaml.safe_load((run_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    listed = info["relative_file_paths"]
    assert sorted(listed) == names and listed == sorted(listed, key=lambda n: int(n[3:-5]))
    assert [f["message_count"] for f in info["files"]] and sum(f["message_count"] for f in info["files"]) == 70
    for f in files:  # every split file is complete and self-describing
        summary = bag_summary(f)
        assert summary["topics"]["/joint_states"]["type"] == "sensor_msgs/msg/JointState"
    assert [m.message.position[0] for m in read_messages(run_dir)] == [float(k) for k in range(70)]
    with AnyReader([run_dir]) as reader:
        values = [reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in reader.messages()
                  if c.topic == "/joint_states"]
    assert values == [float(k) for k in range(70)]


def test_sim_time_and_sigterm(tmp_path: Path, domain: int, ros: tuple[Node, SingleThreadedExecutor]) -> None:
    node, executor = ros
    pub_clock = node.create_publisher(Clock, "/clock", 10)
    pub_js = node.create_publisher(JointState, "/joint_states", 10)
    proc = start_recorder(domain, f"output_dir:={tmp_path}", "run_name:=simrun", "use_sim_time:=true",
                          "topics:=[/joint_states]", "compression:=none")
    try:
        wait_for_subscribers(executor, [pub_js, pub_clock], proc)  # the time source listens to /clock
        for k in range(20):
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = 1000, k * 50_000_000
            pub_clock.publish(clock)
            time.sleep(0.02)
            pub_js.publish(JointState(name=["joint1"], position=[float(k)]))
            time.sleep(0.02)
        time.sleep(0.3)
    finally:
        code, out = stop(proc, signal.SIGTERM)
    assert code == 0, out
    msgs = list(read_messages(tmp_path / "simrun.mcap"))
    assert {m.topic for m in msgs} == {"/joint_states"}  # the topics filter
    assert len(msgs) == 20
    # log time = the node clock = sim time, not wall time
    assert all(1000e9 <= m.log_time_ns < 1001e9 for m in msgs), [m.log_time_ns for m in msgs]


def test_missing_output_dir_fails(domain: int) -> None:
    proc = start_recorder(domain)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "output_dir is required" in out


def test_bad_split_parameter_fails(tmp_path: Path, domain: int) -> None:
    proc = start_recorder(domain, f"output_dir:={tmp_path}", "split_size_mb:=-1.0")
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "split_size_mb = -1.0 is out of range" in out, out
