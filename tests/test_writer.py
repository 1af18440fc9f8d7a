"""The one-writer rule: the pure gate (uwarm_core.writer), and the publisher's GID taken from rcl
(uwarm_ros.publisher_gid) against the graph's endpoint GID of the node that sent it."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from uwarm_core.writer import BOUND, FIRST_REFUSED, REFUSED, WRITER, WriterGate

ROOT = Path(__file__).resolve().parents[1]

A, B, C = b"\x01" * 16, b"\x02" * 16, b"\x03" * 16


def test_the_first_command_of_an_arming_binds_and_every_other_publisher_is_refused_and_counted():
    g = WriterGate()
    assert g.admit(A, 1) == BOUND and g.writer == A and g.bindings == 1
    assert g.admit(A, 1) == WRITER
    assert g.admit(B, 1) == FIRST_REFUSED  # said once
    assert [g.admit(B, 1) for _ in range(3)] == [REFUSED] * 3
    assert g.admit(C, 1) == FIRST_REFUSED
    assert g.admit(A, 1) == WRITER  # the writer is unaffected by the others
    assert g.refused == {B: 4, C: 1} and g.total_refused == 5 and g.last_refused == C
    g.name(A, "/adrc_node")
    g.name(B, "/adrc_b")
    assert g.writer_label == "/adrc_node"
    assert g.others() == ["/adrc_b: 4 refused", f"gid {C.hex()}: 1 refused"]  # C not named by the graph yet
    assert g.unnamed() == [C]


def test_a_new_arming_binds_afresh_and_the_counts_stay():
    g = WriterGate()
    g.admit(A, 1)
    g.admit(B, 1)
    assert g.admit(B, 2) == BOUND and g.writer == B and g.epoch == 2  # disarmed, armed again: B came first
    assert g.admit(A, 2) == FIRST_REFUSED
    assert g.refused == {B: 1, A: 1}  # the plant's life: B was refused in epoch 1


def test_a_hand_over_unbinds_and_the_released_writer_cannot_take_the_arm_straight_back():
    g = WriterGate()
    g.admit(A, 3)
    g.admit(B, 3)
    said = g.release(3)
    assert "released" in said and g.writer is None and g.released == A
    assert g.admit(A, 3) == FIRST_REFUSED  # the old writer keeps commanding: refused, not refreshing the deadline
    assert g.admit(B, 3) == BOUND and g.bindings == 2
    assert g.admit(A, 3) == REFUSED
    # The next arming: anyone may bind again, the old writer too.
    assert g.admit(A, 4) == BOUND and g.released is None


def test_a_hand_over_before_any_command_binds_the_first_one():
    g = WriterGate()
    assert "no writer bound yet" in g.release(5)
    assert g.admit(C, 5) == BOUND


def test_a_copy_under_the_same_name_is_told_apart_by_its_gid():
    g = WriterGate()
    g.admit(A, 1)
    g.admit(B, 1)
    g.name(A, "/adrc_node")
    g.name(B, "/adrc_node")
    assert g.writer_label == f"/adrc_node (gid {A.hex()[-8:]})"
    assert g.refused_names() == [f"/adrc_node (gid {B.hex()[-8:]})"]


@pytest.mark.timeout(60)
def test_the_taken_gid_is_the_publishers_endpoint_gid_in_the_graph(ros):
    """rcl's message info through ctypes: a change of rmw's structs (GID size, layout) fails here. A
    publisher's own GID (what a plant announces of its /joint_states: own_gid) is the one its subscribers take."""
    from rclpy.node import Node
    from uwarm_core.names import JOINT_COMMAND
    from uwarm_ros.publisher_gid import GidTaker, own_gid, publisher_nodes
    from uwarm_ros.rosutil import STATE_QOS

    from uwarm_msgs.msg import JointTorqueCommand

    node, executor = ros
    others = [Node(name, context=node.context) for name in ("writer_a", "writer_b")]
    try:
        pubs = [n.create_publisher(JointTorqueCommand, JOINT_COMMAND, STATE_QOS) for n in others]
        sub = node.create_subscription(JointTorqueCommand, JOINT_COMMAND, lambda _m: None, STATE_QOS)
        taker = GidTaker(sub)
        got: dict[str, bytes] = {}
        t_end = time.monotonic() + 30
        while len(got) < 2 and time.monotonic() < t_end:
            for k, p in enumerate(pubs):
                p.publish(JointTorqueCommand(name=["joint1", "joint2"], effort=[0.5 * k, 1.0], controller=f"c{k}",
                                             seq=7))
            time.sleep(0.02)
            while (taken := taker.take()) is not None:
                msg, gid = taken
                assert list(msg.effort)[1] == 1.0 and msg.seq == 7  # deserialized whole
                got[msg.controller] = gid
        assert set(got) == {"c0", "c1"} and got["c0"] != got["c1"]
        assert [own_gid(p) for p in pubs] == [got["c0"], got["c1"]]
        names: dict[bytes, str] = {}
        while time.monotonic() < t_end and set(got.values()) - set(names):
            names = publisher_nodes(node, JOINT_COMMAND)
            executor.spin_once(timeout_sec=0.05)
        assert names[got["c0"]] == "/writer_a" and names[got["c1"]] == "/writer_b", names
        taker.close()
    finally:
        for n in others:
            n.destroy_node()


@pytest.mark.timeout(240)
def test_a_second_writer_in_a_lockstep_run_is_refused_and_the_run_stays_the_offline_one(ros_workspace, domain, ros,
                                                                                         tmp_path):
    """The lockstep sim gates its writers as the realtime plants do. Once adrc_node is bound, this test's own
    node answers every state with 10 N m (stamped as a controller would): refused, named, counted, and the
    recorded run is the pure-core loop's to rounding (one such command applied would show at once)."""
    import os
    import subprocess
    import sys

    from sensor_msgs.msg import JointState
    from support import short_scenario_workspace
    from uwarm_core.engagement import ENGAGEMENT_TOPIC
    from uwarm_core.names import JOINT_COMMAND, JOINT_STATES
    from uwarm_lab.offline import run_scenario
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_ros.rosutil import STATE_QOS, spin_until
    from uwarm_tools.report import write_report

    from uwarm_msgs.msg import Engagement, JointTorqueCommand

    root = short_scenario_workspace(tmp_path, "writer", 8.0)
    run_dir = tmp_path / "bags" / "writer"
    node, executor = ros
    plant: list[Engagement] = []
    sent: list[int] = []
    intruder: list[Any] = []  # made once adrc_node is bound: before, `--engage` would wait for it as a controller

    def answer(state: JointState) -> None:
        intruder[0].publish(JointTorqueCommand(header=state.header, name=list(state.name), effort=[10.0, 10.0],
                                               controller="intruder"))
        sent.append(1)

    def on_engagement(msg: Engagement) -> None:
        plant.append(msg)
        if msg.writer == "/adrc_node" and not intruder:
            intruder.append(node.create_publisher(JointTorqueCommand, JOINT_COMMAND, STATE_QOS))
            node.create_subscription(JointState, JOINT_STATES, answer, STATE_QOS)

    node.create_subscription(Engagement, ENGAGEMENT_TOPIC, on_engagement, ENGAGEMENT_QOS)
    graph = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--engage",
                              "--arg", "scenario=writer", "--arg", "run=writer", "--arg", f"run_dir={run_dir}"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env={**os.environ, "UWARM_ROOT": str(root)})
    try:
        assert spin_until(node, lambda: graph.poll() is not None, 200, executor=executor)
    finally:
        if graph.poll() is None:
            graph.kill()
    log = graph.stdout.read() if graph.stdout else ""
    assert graph.returncode == 0, log[-4000:]
    assert len(sent) > 20, (len(sent), log[-2000:])  # it answered most of the run
    last = plant[-1]
    assert last.writer == "/adrc_node" and last.writer_refused >= 10, (last, len(sent))
    assert node.get_fully_qualified_name() in last.refused_writers, last.refused_writers
    report = write_report(run_dir / "writer.mcap", run_dir)
    offline = run_scenario(root / "config", "writer")
    for i, j in enumerate(("joint1", "joint2")):
        assert report["rmse_rad"][j] == pytest.approx(offline.rmse()[i], rel=1e-9, abs=1e-12), report["rmse_rad"]
