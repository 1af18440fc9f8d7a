"""uwarm_ros.control_thread over real DDS: who takes the messages, the deadline, failures, /clock."""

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
    from uwarm_ros.control_thread import ControlThread
    from uwarm_ros.rosutil import STATE_QOS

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
    from uwarm_ros.control_thread import ControlThread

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
    from uwarm_ros.control_thread import ControlThread
    from uwarm_ros.rosutil import STATE_QOS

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
    from uwarm_ros.control_thread import ControlThread
    from uwarm_ros.rosutil import PUBLISH_QOS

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
    from uwarm_ros.control_thread import ControlThread

    _, _, make = host
    node = make("ct_wall")
    control = ControlThread(node)
    control.take_clock()
    assert not [s for s in node.subscriptions if s.topic_name == "/clock"]


def _own_context(domain: int):
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from uwarm_ros.rosutil import init_rclpy

    ctx = Context()
    init_rclpy(context=ctx, domain_id=domain)
    return ctx, SingleThreadedExecutor(context=ctx)


def _spin_in_thread(spin) -> tuple[threading.Thread, list[str]]:
    from rclpy.executors import ExternalShutdownException

    ended: list[str] = []

    def run() -> None:
        try:
            spin()
            ended.append("returned")
        except ExternalShutdownException:
            ended.append("external shutdown")

    t = threading.Thread(target=run, daemon=True)  # daemon: a hang fails the test, not the run
    t.start()
    return t, ended


def test_a_shutdown_in_c_wakes_an_executor_that_has_only_the_control_thread(domain) -> None:
    """rclpy's SIGINT/SIGTERM handler shuts the context down in C, with no Python on_shutdown wake
    of the executors (and its own guard condition may have been consumed just before). driver_node
    has no timer on its executor, only this thread's deadline: the thread must wake it (CI: a
    driver_node hung on SIGTERM)."""
    import rclpy
    from rclpy.node import Node
    from uwarm_ros.control_thread import ControlThread

    ctx, executor = _own_context(domain)
    node = Node("ct_shutdown", context=ctx)
    control = ControlThread(node)
    ticks: list[int] = []
    control.every(0.05, lambda: ticks.append(1))
    control.start()
    t, ended = _spin_in_thread(lambda: rclpy.spin(node, executor))  # an unbounded wait, as in rclpy
    try:
        time.sleep(0.3)
        assert ticks and not ended
        ctx.handle.shutdown()  # what the signal handler does: the C context only
        t.join(5.0)
        assert ended == ["external shutdown"], "the executor was never woken after the shutdown"
        assert not control.running
    finally:
        control.stop()
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        ctx.try_shutdown()


def test_spin_until_shutdown_notices_a_shutdown_in_c_with_nothing_to_wake_it(domain) -> None:
    from rclpy.node import Node
    from uwarm_ros.rosutil import SHUTDOWN_POLL_S, spin_until_shutdown

    ctx, executor = _own_context(domain)
    node = Node("spin_shutdown", context=ctx)  # no timer, no control thread: rclpy.spin would hang
    t, ended = _spin_in_thread(lambda: spin_until_shutdown(node, executor))
    try:
        time.sleep(0.3)
        assert not ended
        ctx.handle.shutdown()
        t.join(5.0)
        assert ended, f"spin_until_shutdown did not return within 5 s (it polls every {SHUTDOWN_POLL_S} s)"
    finally:
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        ctx.try_shutdown()


def test_a_stalled_loop_dumps_every_threads_stack_and_a_smooth_one_does_not(host, monkeypatch, tmp_path) -> None:
    """UWARM_STALL_DUMP_S: a round of the loop that overruns its wait by more than the allowance
    (here a callback blocked for 1.5 s, as a publish blocked in the middleware) writes the stack of
    every thread, naming the blocked call; rounds that do not overrun write nothing."""
    from uwarm_ros.control_thread import ControlThread

    monkeypatch.setenv("UWARM_STALL_DUMP_S", "0.5")
    _, executor, make = host
    control = ControlThread(make())
    dump = tmp_path / "dump.txt"
    control.stall_dump_file = dump.open("w")
    ticks: list[float] = []

    def blocked_publish() -> None:
        time.sleep(1.5)

    def tick() -> None:
        ticks.append(time.monotonic())
        if len(ticks) == 20:
            blocked_publish()

    control.every(0.01, tick)
    control.start()
    assert _spin_until(executor, lambda: len(ticks) >= 15)
    assert dump.read_text() == "", "no dump while the loop keeps its beat"
    assert _spin_until(executor, lambda: len(ticks) >= 30)
    control.stop()
    control.stall_dump_file.close()
    text = dump.read_text()
    assert text.startswith("Stall: the control loop") and text.count("Stall:") == 1, text
    assert "in blocked_publish" in text and "in tick" in text, text
    assert "Timeout (0:" not in text, "faulthandler's walk is only the fallback for a loop that holds the GIL"


def test_a_loop_stuck_in_c_holding_the_gil_is_dumped_by_the_fallback(host, monkeypatch, tmp_path) -> None:
    """A callback stuck in a C call that keeps the GIL (ctypes.PyDLL does not release it): no Python
    thread can dump, so faulthandler's C watchdog does, at twice the allowance."""
    import ctypes

    from uwarm_ros.control_thread import ControlThread

    monkeypatch.setenv("UWARM_STALL_DUMP_S", "0.3")
    _, executor, make = host
    control = ControlThread(make())
    dump = tmp_path / "dump.txt"
    control.stall_dump_file = dump.open("w")
    ticks: list[float] = []
    libc = ctypes.PyDLL(None)

    def tick() -> None:
        ticks.append(time.monotonic())
        if len(ticks) == 5:
            libc.sleep(2)  # 2 s in C with the GIL held

    control.every(0.01, tick)
    control.start()
    assert _spin_until(executor, lambda: len(ticks) >= 10)
    control.stop()
    control.stall_dump_file.close()
    text = dump.read_text()
    assert "Timeout (0:00:00.6" in text and "in tick" in text, text


@pytest.mark.parametrize("value", ["soon", "-1", "nan"])
def test_a_bad_stall_dump_setting_names_the_variable(host, monkeypatch, value) -> None:
    from uwarm_ros.control_thread import ControlThread

    monkeypatch.setenv("UWARM_STALL_DUMP_S", value)
    _, _, make = host
    control = ControlThread(make())
    with pytest.raises(ValueError, match=r"UWARM_STALL_DUMP_S=.*expected seconds >= 0"):
        control.start()
    assert not control.running
