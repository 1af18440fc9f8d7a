"""The one-writer rule: the pure gate (uwarm_core.writer), and the publisher's GID taken from rcl
(uwarm_ros.publisher_gid) against the graph's endpoint GID of the node that sent it."""

from __future__ import annotations

import time

import pytest
from uwarm_core.writer import BOUND, FIRST_REFUSED, REFUSED, WRITER, WriterGate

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
    """rcl's message info through ctypes: a change of rmw's structs (GID size, layout) fails here."""
    from rclpy.node import Node
    from uwarm_core.names import JOINT_COMMAND
    from uwarm_ros.publisher_gid import GidTaker, publisher_nodes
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
        names: dict[bytes, str] = {}
        while time.monotonic() < t_end and set(got.values()) - set(names):
            names = publisher_nodes(node, JOINT_COMMAND)
            executor.spin_once(timeout_sec=0.05)
        assert names[got["c0"]] == "/writer_a" and names[got["c1"]] == "/writer_b", names
        taker.close()
    finally:
        for n in others:
            n.destroy_node()
