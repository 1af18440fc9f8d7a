"""RS232 transport over a pty pair against the virtual electronics box (no ROS)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "uwarm_driver"))

import itertools

from support import make_test_plant, wait_until
from uwarm_driver.serial_link import SerialConfig, SerialLink
from uwarm_virtual.link_timing import rs232_timing
from uwarm_virtual.serial_box import VirtualSerialBox

from uwarm_driver import cia402

ROOT = Path(__file__).resolve().parents[1]
RATED = (6.8, 4.2)




def _exchange(link: SerialLink, tau, enable=True, n=1, timeout=2.0) -> None:
    for _ in range(n):
        before = link.decoder.stats.frames_ok
        link.cycle(list(tau), enable=enable)
        t_end = time.monotonic() + timeout
        while link.decoder.stats.frames_ok == before:
            assert time.monotonic() < t_end, "no feedback from the box"
            link.read()
            time.sleep(0.002)


@pytest.fixture(params=[None, 9600], ids=["instant", "wire-9600"])
def box(tmp_path, request):
    """The box with frames at once, and with the wire time of the paper's 9600 bps (link_timing)."""
    timing = rs232_timing(request.param, 0.05, 1e-3) if request.param else None
    b = VirtualSerialBox(make_test_plant(), 0.05, RATED, tmp_path / "ttyUWARM", timing=timing).start()
    yield b
    b.stop()


def test_torque_and_feedback_over_the_pty(box):
    link = SerialLink(SerialConfig(str(box.link), RATED))
    link.start()
    assert link.connected
    _exchange(link, (3.4, -2.1), n=3)
    assert box.last_command.torque_permille == (500, -500) and box.last_command.enable
    r = link.readings()
    q = box.reported[0]  # what the box sent last (its plant's clock may have stepped since)
    assert all(abs(r[i].position - q[i]) <= 2 * 3.1416 / 16384 for i in range(2))
    assert r[0].torque == pytest.approx(3.4, abs=0.01)
    assert link.decoder.stats.bad_frames == 0
    link.close()


def test_garbage_on_the_line_is_counted_and_survived(box):
    link = SerialLink(SerialConfig(str(box.link), RATED))
    link.start()
    _exchange(link, (0.0, 0.0))
    box.garbage_out = b"\x00\xa5\x5a\x19\x81\x07" + bytes(range(200, 256))
    _exchange(link, (0.0, 0.0), n=2)
    s = link.decoder.stats
    assert s.garbage_runs >= 1 and s.discarded_bytes > 0
    assert any(e.kind == "warning" and "resyncs" in e.text for e in link.poll())
    link.close()


def test_cable_pulled_and_restored_reconnects_with_backoff(box):
    now = [0.0]
    link = SerialLink(SerialConfig(str(box.link), RATED, backoff_min=0.1, backoff_max=0.4), clock=lambda: now[0])
    link.start()
    _exchange(link, (1.0, 1.0))
    box.unplug()
    # a read or write soon notices (EIO on the orphaned slave); then each attempt waits longer
    for _ in range(200):
        link.read()
        link.cycle([0.0, 0.0], enable=False)
        if not link.connected:
            break
        time.sleep(0.005)
    assert not link.connected
    ev = link.poll()
    assert any(e.kind == "fault" and e.source == "serial" for e in ev)
    attempts = []
    for _step in range(40):
        now[0] += 0.05
        a = link.attempts
        link.read()
        if link.attempts != a:
            attempts.append(round(now[0], 2))
    gaps = [round(b - a, 2) for a, b in itertools.pairwise(attempts)]
    assert gaps[:3] == sorted(gaps[:3]) and max(gaps) <= 0.4 + 1e-9 and gaps[0] < gaps[-1]
    assert not link.connected
    box.plug()
    for _ in range(20):
        now[0] += 0.05
        link.read()
        if link.connected:
            break
    assert link.connected and link.reconnects == 1
    assert any(e.kind == "clear" for e in link.poll())
    _exchange(link, (1.0, 1.0))
    assert link.decoder.stats.reordered == 0  # the box's new counter is not taken as reordering
    link.close()


def test_box_fault_reported_and_reset(box):
    link = SerialLink(SerialConfig(str(box.link), RATED))
    link.start()
    _exchange(link, (1.0, 1.0))
    box.inject_fault(0, 0x2310)
    _exchange(link, (1.0, 1.0))
    assert any(e.source == "joint1" and e.code == 0x2310 for e in link.poll())
    assert box.held_torque()[0] == 0.0 and link.readings()[0].torque == 0.0  # a faulted joint applies nothing
    link.reset_faults()
    _exchange(link, (0.0, 0.0), enable=False)
    assert link.faults_gone("joint1")
    link.close()


def _wait(cond, timeout: float = 5.0) -> bool:
    return wait_until(cond, timeout)


def test_box_watchdog_zeroes_torque_and_needs_a_fresh_enable(tmp_path):
    """No valid command frame for the box's watchdog time: it zeroes the torque by itself, flags the trip
    in every feedback frame (a fault for the driver), ignores enable until a frame without it, and the
    next enable drives again."""
    b = VirtualSerialBox(make_test_plant(), 0.05, RATED, tmp_path / "ttyUWARM", watchdog_s=0.2).start()
    link = SerialLink(SerialConfig(str(b.link), RATED, watchdog_s=0.2))
    try:
        link.start()
        _exchange(link, (1.0, 1.0), n=2)
        assert b.held_torque() == pytest.approx([1.0, 1.0], abs=0.01) and not b.tripped
        # the host goes silent: the box's own clock trips it
        assert _wait(lambda: b.tripped)
        assert b.held_torque() == [0.0, 0.0] and b.watchdog_trips == 1 and b.last_trip_age >= 0.2 - 1e-9
        # the host was killed (its port closed, no last frame); a new one counts its frames from 0 again, and
        # it enables at once: refused, and the flag says why
        link.port.close()
        link = SerialLink(SerialConfig(str(b.link), RATED, watchdog_s=0.2))
        link.start()
        _exchange(link, (1.0, 1.0))
        assert b.held_torque() == [0.0, 0.0] and link.feedback.watchdog and not link.feedback.enabled
        ev = link.poll()
        assert any(e.kind == "fault" and e.source == "box" and e.code == cia402.EMCY_HEARTBEAT for e in ev), ev
        assert not link.faults_gone("box")
        # a frame without enable (the disarmed driver's) clears it; the next enable drives
        _exchange(link, (0.0, 0.0), enable=False)
        assert not b.tripped and not link.feedback.watchdog and link.faults_gone("box")
        _exchange(link, (1.0, 1.0))
        assert b.held_torque() == pytest.approx([1.0, 1.0], abs=0.01) and link.feedback.enabled
    finally:
        link.close()
        b.stop()


def test_box_plant_keeps_its_own_time_without_frames(tmp_path):
    """The box's plant runs on its clock: with no frame at all (the driver dead) time goes on with zero
    torque and the arm falls under gravity and buoyancy."""
    b = VirtualSerialBox(make_test_plant((1.2, 0.3)), 0.05, RATED, tmp_path / "ttyUWARM").start()
    try:
        assert _wait(lambda: b.plant_clock.free_steps >= 20, 10.0)
        with b.lock:
            assert b.plant.t == pytest.approx(b.plant_clock.steps * 0.05) and b.plant.q[0] < 1.2 - 0.05
            assert b.commands == 0
    finally:
        b.stop()
