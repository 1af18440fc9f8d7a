"""Issue 21 item 6: the virtual hardware models its link's delay (uwarm_virtual.link_timing), without ROS.

The wire times and the plant-time schedule are computed values, checked as such; over a real pty the
box's schedule is checked for order and causality on one clock (the host never has a byte before the
wire would have carried it), never for how long anything took. The graph under the delay:
tests/test_hil.py (tracking against the lockstep sim given the same delay, the delay seen in the bag).
"""

from __future__ import annotations

import copy
import os
import select
import time
import tty
from pathlib import Path

import numpy as np
import pytest
from support import make_test_plant
from uwarm_core.config import ConfigError, load_params
from uwarm_sim.plant import make_plant
from uwarm_virtual.link_timing import (
    DELAY_KEY,
    Line,
    canopen_timing,
    link_timing,
    rs232_timing,
    whole_steps,
    with_link_delay,
)
from uwarm_virtual.plant_clock import PlantClock
from uwarm_virtual.serial_box import VirtualSerialBox
from uwarm_virtual.virtual_params import VIRTUAL

from uwarm_driver import rs232

# Heartbeats and wire times on the wall clock: run with the graphs, one at a time (conftest).
pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[1]
RATED = (6.8, 4.2)
PERIOD, DT = 0.05, 1e-3


def test_frames_wire_times_at_9600_bps():
    assert rs232.bits_per_byte() == 10  # 8N1: start, 8 data, stop
    assert len(rs232.encode_command(rs232.Command((1, 2), enable=True), 0)) == rs232.COMMAND_FRAME_BYTES == 12
    fb = rs232.Feedback(tuple(rs232.JointFeedback(0, 0, 0) for _ in range(2)))
    assert len(rs232.encode_feedback(fb, 0)) == rs232.FEEDBACK_FRAME_BYTES == 24
    assert rs232.wire_time(12, 9600) == pytest.approx(0.0125)
    assert rs232.wire_time(24, 9600) == pytest.approx(0.025)
    assert rs232.wire_time(1, 9600) == pytest.approx(1 / rs232.line_bytes_per_second(9600))


def test_rs232_timing_in_whole_physics_steps():
    t = rs232_timing(9600, PERIOD, DT)
    # 12.5 ms -> 13 ms (halves up), 25.0 ms -> 25 ms: the torque lands 38 ms after the state it answers
    assert (t.command_s, t.sample_lead_s, t.sample_to_torque_s) == pytest.approx((0.013, 0.025, 0.038))
    assert t.wire_s(rs232.COMMAND_FRAME_BYTES) == pytest.approx(0.0125) and t.baud == 9600
    fast = rs232_timing(38400, PERIOD, DT)
    assert (fast.command_s, fast.sample_lead_s) == pytest.approx((0.003, 0.006))
    assert whole_steps(0.0125, DT) == pytest.approx(0.013) and whole_steps(0.0124, DT) == pytest.approx(0.012)
    assert "sample to torque 38 ms" in t.describe() and "24 B = 25.0 ms" in t.describe()


def test_a_line_too_slow_for_a_feedback_frame_per_period_is_refused():
    with pytest.raises(ConfigError, match=r"'rs232.baudrate' = 4800 cannot carry a 24-byte feedback frame per "
                                          r"control period of 0.05 s .*allowed range \(4800, 115200\]"):
        rs232_timing(4800, PERIOD, DT)
    rs232_timing(4900, PERIOD, DT)  # just above: 49.0 ms of wire, 49 ms of lead


def test_canopen_timing_and_its_checks():
    t = canopen_timing(0.001, PERIOD, DT)
    assert (t.command_s, t.sample_lead_s, t.byte_s) == (0.001, 0.001, 0.0)
    with pytest.raises(ConfigError, match=r"'canopen.virtual_latency_s' = 0.06 s is not shorter than the control "
                                          r"period 0.05 s"):
        canopen_timing(0.06, PERIOD, DT)
    key = VIRTUAL["canopen.virtual_latency_s"]
    with pytest.raises(ConfigError, match=r"'canopen.virtual_latency_s' = 0.5 is out of range; allowed range "
                                          r"\[0, 0.02\]"):
        key.read({key.name: 0.5})
    with pytest.raises(ConfigError, match=r"'virtual_wire_time' = 'yes' is invalid; allowed: true or false"):
        VIRTUAL["virtual_wire_time"].read({"virtual_wire_time": "yes"})


def test_the_link_replaces_the_plants_command_delay_and_off_keeps_it():
    p = load_params([ROOT / "config" / "arm.yaml", ROOT / "config" / "driver.yaml"], "virtual_hw_node")
    assert p[DELAY_KEY] == 0.005  # config/arm.yaml: the sim's estimate of the same RS232 command frame
    t = link_timing(p, "rs232")
    assert t is not None and t.baud == 9600  # driver.yaml's one rs232.baudrate, the driver's too
    assert with_link_delay(p, t)[DELAY_KEY] == t.command_s
    assert link_timing(p, "canopen").sample_to_torque_s == pytest.approx(0.002)  # driver.yaml: 1 ms each way
    off = {**p, "virtual_wire_time": False}
    assert link_timing(off, "rs232") is None and with_link_delay(off, None)[DELAY_KEY] == 0.005
    with pytest.raises(ConfigError, match=r"'canopen.virtual_latency_s' = -1"):  # read whatever the transport
        link_timing({**p, "canopen.virtual_latency_s": -1.0}, "rs232")


def test_a_line_serializes_back_to_back_frames():
    bs = rs232.wire_time(1, 9600)
    line = Line(bs)
    assert line.send(12, 1.0) == pytest.approx(1.0 + 12 * bs)  # an idle line: from the hand-over
    assert line.send(12, 1.001) == pytest.approx(1.0 + 24 * bs)  # the line still busy: it waits its turn
    assert line.send(24, 2.0) == pytest.approx(2.0 + 24 * bs)  # idle again
    line.clear()
    assert line.send(1, 0.0) == pytest.approx(bs)
    with pytest.raises(ValueError, match="byte_s"):
        Line(0.0)


def _plant(delay_s: float):
    p = load_params(ROOT / "config" / "arm.yaml", "sim_node")
    return make_plant({**p, "initial_position": [0.5, 0.2], DELAY_KEY: delay_s})


def test_a_period_is_sampled_the_feedbacks_time_before_its_end_with_the_torque_mid_period():
    """PlantClock with the link's timing against the same plant stepped by hand: the previous torque for
    the command's time, the new one after it; the sample the feedback's time before the period's end."""
    t = rs232_timing(9600, PERIOD, DT)
    plant = _plant(t.command_s)
    now = [0.0]  # the box's clock, set by the test: commands at chosen instants
    clock = PlantClock(plant, PERIOD, lambda: [0.0, 0.0], clock=lambda: now[0], sample_lead_s=t.sample_lead_s)
    by_hand = _plant(0.0)  # no delay of its own: the switch is stepped explicitly
    prev, tau = [0.0, 0.0], [3.0, -1.5]
    assert clock.command(prev)
    by_hand.step(prev, PERIOD)
    now[0] = 0.001
    assert clock.command(tau) is False  # within the period: not a second step
    now[0] = PERIOD  # the next period's command
    assert clock.command(tau)
    by_hand.step(prev, t.command_s)
    by_hand.step(tau, PERIOD - t.command_s - t.sample_lead_s)
    q, dq, applied = clock.sampled
    np.testing.assert_allclose(q, by_hand.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dq, by_hand.dq, rtol=0, atol=1e-12)
    np.testing.assert_allclose(applied, by_hand.applied_torque, rtol=0, atol=1e-12)
    assert applied == pytest.approx(tau)  # the new torque acts at the sample (13 ms < 50 - 33 ms)
    by_hand.step(tau, t.sample_lead_s)
    np.testing.assert_allclose(plant.q, by_hand.q, rtol=0, atol=1e-12)  # and the period is stepped whole
    assert plant.t == pytest.approx(2 * PERIOD)
    with pytest.raises(ValueError, match="sample_lead_s"):
        PlantClock(_plant(0.0), PERIOD, lambda: [0.0, 0.0], sample_lead_s=PERIOD)


def test_without_a_lead_the_sample_is_the_periods_end():
    plant = _plant(0.0)
    ref = copy.deepcopy(plant)
    clock = PlantClock(plant, PERIOD, lambda: [0.0, 0.0])
    clock.command([1.0, 1.0])
    ref.step([1.0, 1.0], PERIOD)
    assert clock.sampled.q == ref.q.tolist() and clock.sampled.dq == ref.dq.tolist()


# ---- the box over a pty: its schedule, in order, on one clock ------------------------------------

def _host(link: Path) -> int:
    fd = os.open(link, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    return fd


def _read_frames(fd: int, n: int, timeout: float = 10.0) -> list[tuple[float, bytes]]:
    """(when the bytes were first readable, the bytes) until ``n`` feedback frames are decoded."""
    dec, got, chunks = rs232.StreamDecoder(), 0, []
    t_end = time.monotonic() + timeout
    while got < n:
        left = t_end - time.monotonic()
        assert left > 0, f"{got} of {n} feedback frames"
        if select.select([fd], [], [], left)[0]:
            seen = time.monotonic()
            data = os.read(fd, 4096)
            chunks.append((seen, data))
            got += len(dec.feed(data))
    return chunks


def _command(seq: int, tau=(100, -100)) -> bytes:
    return rs232.encode_command(rs232.Command(tau, enable=True), seq)


@pytest.fixture()
def wired_box(tmp_path):
    b = VirtualSerialBox(make_test_plant(), PERIOD, RATED, tmp_path / "tty", timing=rs232_timing(9600, PERIOD, DT))
    b.start()
    yield b
    b.stop()


def test_a_feedback_frame_is_readable_only_after_its_wire_time_from_its_sampling(wired_box):
    box = wired_box
    fd = _host(box.link)
    try:
        written = time.monotonic()
        os.write(fd, _command(0))
        chunks = _read_frames(fd, 1)
    finally:
        os.close(fd)
    (ft,) = box.timings
    wire = box.timing.wire_s
    # the schedule: the command through the wire from when the box read it, the reply from its sample
    assert ft.arrived == pytest.approx(ft.read + wire(rs232.COMMAND_FRAME_BYTES), abs=1e-9)
    assert ft.due == pytest.approx(ft.handled + wire(rs232.FEEDBACK_FRAME_BYTES), abs=1e-9)
    # and every step after the one before it, the host's first byte last
    assert written <= ft.read <= ft.arrived <= ft.handled <= ft.due <= ft.written <= chunks[0][0]
    assert box.last_command.torque_permille == (100, -100)


def test_back_to_back_frames_queue_on_the_wire_both_ways(wired_box):
    box = wired_box
    fd = _host(box.link)
    try:
        os.write(fd, _command(0) + _command(1, (200, -200)))  # two frames in one write: back to back
        _read_frames(fd, 2)
    finally:
        os.close(fd)
    a, b = box.timings
    wire = box.timing.wire_s
    # the second frame's bytes wait for the first's (written together, they are read together: then
    # b.read < a.arrived and it lands one frame time after the first)
    assert b.arrived == pytest.approx(max(a.arrived, b.read) + wire(rs232.COMMAND_FRAME_BYTES), abs=1e-9)
    # the first answer's status frame (the box's first) goes out after it, the second answer after both
    assert box.status_frames == 1
    assert b.due == pytest.approx(max(b.handled, a.due + wire(rs232.STATUS_FRAME_BYTES))
                                  + wire(rs232.FEEDBACK_FRAME_BYTES), abs=1e-9)
    assert a.due <= b.due - wire(rs232.FEEDBACK_FRAME_BYTES) + 1e-9 and a.written <= b.written
    assert box.commands == 2 and box.last_command.torque_permille == (200, -200)


def test_with_the_wire_off_frames_are_handled_and_answered_at_once(tmp_path):
    box = VirtualSerialBox(make_test_plant(), PERIOD, RATED, tmp_path / "tty").start()
    fd = _host(box.link)
    try:
        os.write(fd, _command(0))
        chunks = _read_frames(fd, 1)
    finally:
        os.close(fd)
        box.stop()
    (ft,) = box.timings
    assert ft.arrived == ft.read and ft.due == ft.handled <= ft.written <= chunks[0][0]
    assert box.plant_clock.sample_lead_s == 0.0


def test_the_box_sends_its_status_when_asked_on_a_change_and_every_half_second(tmp_path):
    """After a feedback frame, a status frame (statuswords, error codes) when the command asks for it, when one
    changed, and when the last is rs232.STATUS_PERIOD_S old; else none, so the feedback frame keeps the line."""
    now = [0.0]
    box = VirtualSerialBox(make_test_plant(), PERIOD, RATED, tmp_path / "tty", clock=lambda: now[0])

    def status_after(cmd: rs232.Command, at: float) -> rs232.Status | None:
        now[0] = at
        fb, st = box.handle(cmd)
        assert len(fb) == rs232.FEEDBACK_FRAME_BYTES
        return rs232.decode_status(st[rs232.HEADER_SIZE:-rs232.CRC_SIZE]) if st else None

    looking = rs232.Command((0, 0), status_request=True)
    assert status_after(looking, 0.0) is not None  # the first, and asked for
    assert status_after(rs232.Command((0, 0)), 0.05) is None  # nothing changed
    assert status_after(looking, 0.1) is not None  # asked for
    assert status_after(rs232.Command((0, 0)), 0.1 + rs232.STATUS_PERIOD_S - 0.01) is None
    assert status_after(rs232.Command((0, 0)), 0.1 + rs232.STATUS_PERIOD_S) is not None  # the period's
    box.inject_fault(1, 0x2310)
    st = status_after(rs232.Command((0, 0)), 0.65)  # a change
    assert st is not None and st.joints[1].error_code == 0x2310 and st.fault
    enabled = status_after(rs232.Command((0, 0), enable=True), 0.7)  # enable: OPERATION ENABLED, a change
    assert enabled is not None and box.status_frames == 5
