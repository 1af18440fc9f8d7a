"""uwarm_sim.control_thread over real DDS: who takes the messages, the deadline, failures, /clock."""

from __future__ import annotations

import threading
import time

import pytest


def _spin_until(executor, condition, timeout_s: float = 15.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > t_end:
            return False
        executor.spin_once(timeout_sec=0.02)
    return True


@pytest.fixture
def host(ros):
    """A second node in the test's context, spun by the same executor, for the thread to serve."""
    from rclpy.node import Node

    peer, executor = ros
    nodes = []

    def make(name: str = "ct_host", **kwargs):
        node = Node(name, context=peer.context, **kwargs)
        executor.add_node(node)
        nodes.append(node)
        return node

    yield peer, executor, make
    for node in nodes:
        node.destroy_node()


def test_messages_reach_the_control_thread_and_never_the_executor(host) -> None:
    from sensor_msgs.msg import JointState
    from uwarm_sim.control_thread import ControlThread
    from uwarm_sim.rosutil import STATE_QOS

    peer, executor, make = host
    node = make()
    control = ControlThread(node)
    got: list[tuple[int, str, bool]] = []

    def on_state(msg: JointState) -> None:
        # The lock is held for the callback: another thread cannot take it meanwhile.
        free = []
        t = threading.Thread(target=lambda: free.append(control.lock.acquire(blocking=False)))
        t.start()
        t.join()
        got.append((msg.header.stamp.sec, threading.current_thread().name, free[0]))

    control.subscribe(JointState, "/ct_states", STATE_QOS, on_state)
    control.start()
    pub = peer.create_publisher(JointState, "/ct_states", STATE_QOS)
    assert _spin_until(executor, lambda: pub.get_subscription_count() >= 1)
    for k in range(20):
        msg = JointState()
        msg.header.stamp.sec = k
        pub.publish(msg)
        executor.spin_once(timeout_sec=0.01)  # the executor spins the host too, and must not take them
    assert _spin_until(executor, lambda: len(got) >= 20), f"control thread got {len(got)} of 20"
    assert [g[0] for g in got] == list(range(20))
    assert {g[1] for g in got} == {"ct_host-control"}
    assert not any(g[2] for g in got), "the lock must be held while the callback runs"
    control.stop()
    assert not control.running


def test_deadline_fires_on_the_thread_until_stopped(host) -> None:
    from uwarm_sim.control_thread import ControlThread

    _, executor, make = host
    control = ControlThread(make())
    ticks: list[str] = []
    control.every(0.01, lambda: ticks.append(threading.current_thread().name))
    control.start()
    assert _spin_until(executor, lambda: len(ticks) >= 5)
    assert set(ticks) == {"ct_host-control"}
    control.stop()
    n = len(ticks)
    time.sleep(0.05)
    assert len(ticks) == n, "no deadline after stop()"


def test_a_failing_callback_is_raised_on_the_executor(host) -> None:
    from std_msgs.msg import String
    from uwarm_sim.control_thread import ControlThread
    from uwarm_sim.rosutil import STATE_QOS

    peer, executor, make = host
    control = ControlThread(make())

    def boom(msg: String) -> None:
        raise ValueError(f"bad {msg.data}")

    control.subscribe(String, "/ct_boom", STATE_QOS, boom)
    control.start()
    pub = peer.create_publisher(String, "/ct_boom", STATE_QOS)
    assert _spin_until(executor, lambda: pub.get_subscription_count() >= 1)
    pub.publish(String(data="frame"))
    with pytest.raises(RuntimeError, match="control thread failed: ValueError: bad frame"):
        _spin_until(executor, lambda: False, timeout_s=10.0)
    assert not control.running


def test_take_clock_moves_sim_time_onto_the_thread(host) -> None:
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from uwarm_sim.control_thread import ControlThread
    from uwarm_sim.rosutil import PUBLISH_QOS

    peer, executor, make = host
    node = make("ct_sim_time", parameter_overrides=[Parameter("use_sim_time", value=True)])
    executor.remove_node(node)  # nobody spins it: only the control thread can move its clock
    control = ControlThread(node)
    control.take_clock()
    clock_subs = [s for s in node.subscriptions if s.topic_name == "/clock"]
    assert len(clock_subs) == 1 and clock_subs[0].callback_group is control._group
    control.start()
    pub = peer.create_publisher(Clock, "/clock", PUBLISH_QOS)
    target = 42_000_000_000

    def moved() -> bool:
        msg = Clock()
        msg.clock.sec = 42
        pub.publish(msg)
        return node.get_clock().now().nanoseconds == target

    assert _spin_until(executor, moved), f"node clock at {node.get_clock().now().nanoseconds} ns"
    control.stop()


def test_take_clock_on_wall_time_changes_nothing(host) -> None:
    from uwarm_sim.control_thread import ControlThread

    _, _, make = host
    node = make("ct_wall")
    control = ControlThread(node)
    control.take_clock()
    assert not [s for s in node.subscriptions if s.topic_name == "/clock"]
