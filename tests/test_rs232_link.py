"""RS232 transport over a pty pair against the virtual electronics box (no ROS)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "uwarm_driver"))

import itertools

from support import make_test_plant, wait_until
from uwarm_driver.adoption import FREE, HOLDING, UNCONFIRMED
from uwarm_driver.serial_link import SerialConfig, SerialLink
from uwarm_virtual.link_timing import rs232_timing
from uwarm_virtual.serial_box import VirtualSerialBox

from uwarm_driver import cia402, rs232

# Heartbeats and wire times on the wall clock: run with the graphs, one at a time (conftest).
pytestmark = pytest.mark.wallclock

ROOT = Path(__file__).resolve().parents[1]
RATED = (6.8, 4.2)




def _exchange(link: SerialLink, tau, enable=True, n=1, timeout=2.0) -> None:
    for _ in range(n):
        before = link.feedback_count
        link.cycle(list(tau), enable=enable)
        t_end = time.monotonic() + timeout
        while link.feedback_count == before:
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


def _look(link: SerialLink, box: VirtualSerialBox) -> None:
    """A new link's first exchange: its frame changes nothing (no enable, quick stop or release) and asks for the
    box's status; the box's answer, its feedback and status frames, is what it found. Then the next period (the
    box steps its plant once a period)."""
    _exchange(link, (3.4, -2.1))
    cmd = box.last_command
    assert cmd.status_request and not (cmd.enable or cmd.quick_stop or cmd.release), cmd
    assert _wait(lambda: (link.read(), link.found is not None)[1]), "no status from the box"
    time.sleep(box.period)


def test_torque_and_feedback_over_the_pty(box):
    link = SerialLink(SerialConfig(str(box.link), RATED))
    link.start()
    assert link.connected and link.found is None  # not looked yet
    _look(link, box)
    assert link.found.verdict == FREE and link.found.text == "box not holding; joint1 SWITCHED ON; joint2 SWITCHED ON"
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
    assert link.feedback.fault  # the feedback frame's flag at once; which drive, its status frame after it
    assert _wait(lambda: (link.read(), link.status.joints[0].error_code == 0x2310)[1]), "no status after the fault"
    ev = link.poll()
    assert any(e.source == "joint1" and e.code == 0x2310 for e in ev) and not any(e.source == "drives" for e in ev)
    assert box.held_torque()[0] == 0.0 and link.readings()[0].torque == 0.0  # a faulted joint applies nothing
    link.reset_faults()
    _exchange(link, (0.0, 0.0), enable=False)
    assert not link.feedback.fault  # the flag down at once; the status that says so after it
    assert _wait(lambda: (link.read(), link.faults_gone("joint1"))[1])
    link.close()


def test_a_fault_flag_before_its_status_is_a_fault_until_the_flag_is_down():
    """The feedback frame says a drive is faulted, the status frame that says which is not in (lost, or still on
    the wire): a fault of source ``drives``, gone when the flag is."""
    link = SerialLink(SerialConfig("/nonexistent/ttyUWARM", RATED))
    ok = rs232.Status((rs232.JointStatus(cia402.statusword_of("OPERATION ENABLED")),) * 2)
    link.feedback, link.status = rs232.Feedback((rs232.JointFeedback(0, 0, 0),) * 2, fault=True), ok
    (ev,) = [e for e in link.poll() if e.kind == "fault"]
    assert ev.source == "drives" and "status frame" in ev.text and not link.faults_gone("drives")
    link.feedback = rs232.Feedback(link.feedback.joints)
    assert link.faults_gone("drives") and [e for e in link.poll() if e.kind == "fault"] == []


def test_a_drive_in_its_fault_reaction_is_not_cleared():
    """A fault reset clears a joint's fault by the rule that raised it: FAULT REACTION ACTIVE (the drive still
    braking, on its way to FAULT) is in fault, as FAULT is; any other state is not."""
    link = SerialLink(SerialConfig("/nonexistent/ttyUWARM", RATED))
    link.feedback = rs232.Feedback((rs232.JointFeedback(0, 0, 0),) * 2, fault=True)
    for state, gone in (("FAULT REACTION ACTIVE", False), ("FAULT", False), ("SWITCH ON DISABLED", True)):
        link.status = rs232.Status((rs232.JointStatus(cia402.statusword_of(state), 0x2310),
                                    rs232.JointStatus(cia402.statusword_of("OPERATION ENABLED"))))
        assert any(e.source == "joint1" for e in link.poll() if e.kind == "fault") is not gone, state
        assert link.faults_gone("joint1") is gone, state
        assert link.faults_gone("joint2")


def test_a_box_of_another_protocol_version_is_said_in_the_line_errors():
    """Every frame refused for the same wrong length (a box still sending the 32 B feedback frame): the link's
    line-error warning names it, so the person at the pool looks at the firmware, not the cable."""
    link = SerialLink(SerialConfig("/nonexistent/ttyUWARM", RATED))
    link.decoder.feed(b"".join(rs232.encode_frame(rs232.TYPE_FEEDBACK, k, bytes(25)) for k in range(4)))
    (warn,) = [e for e in link.poll() if e.kind == "warning"]
    assert "4 bad frames" in warn.text and "different versions of uwarm_driver/rs232.py" in warn.text, warn.text


def _wait(cond, timeout: float = 5.0) -> bool:
    return wait_until(cond, timeout)


def _send(link: SerialLink, cmd: rs232.Command) -> rs232.Feedback:
    """One command frame as a host writes it (whatever the link itself would send), and the box's answer."""
    before = link.feedback_count
    link.port.write(rs232.encode_command(cmd, link.seq))
    link.seq = (link.seq + 1) & 0xFF
    assert _wait(lambda: (link.read(), link.feedback_count > before)[1]), "no feedback from the box"
    return link.feedback


def _driving_then_killed(b: VirtualSerialBox, watchdog_s: float) -> SerialLink:
    """A host drives the box, then dies without a last frame: the box's watchdog trips and its drives hold.
    Returns the next host's link, started (its port open, nothing sent)."""
    link = SerialLink(SerialConfig(str(b.link), RATED, watchdog_s=watchdog_s))
    link.start()
    _look(link, b)
    _exchange(link, (1.0, 1.0), n=2)
    assert b.held_torque() == pytest.approx([1.0, 1.0], abs=0.01) and not b.tripped
    assert _wait(lambda: b.tripped)  # the host goes silent: the box's own clock trips it
    assert b.held_torque() == [0.0, 0.0] and b.drives_hold and b.last_trip_age >= watchdog_s - 1e-9
    link.port.close()  # killed: no last frame
    nxt = SerialLink(SerialConfig(str(b.link), RATED, watchdog_s=watchdog_s))
    nxt.start()
    return nxt


def test_box_watchdog_holds_and_needs_a_fresh_enable(tmp_path):
    """No valid command frame for the box's watchdog time: it stops by itself (its drives hold), flags the
    trip in every feedback frame (a fault for the driver), ignores enable until a frame without it, and the
    next enable drives again."""
    b = VirtualSerialBox(make_test_plant(), 0.05, RATED, tmp_path / "ttyUWARM", watchdog_s=0.2).start()
    link = _driving_then_killed(b, 0.2)
    try:
        assert b.watchdog_trips == 1
        # a new host counts its frames from 0 again, and (unlike the driver's link, which looks first) it
        # enables at once: refused, and the flag says why; the drives hold on
        fb = _send(link, rs232.Command((147, 238), enable=True))
        assert b.held_torque() == [0.0, 0.0] and fb.watchdog and not fb.enabled and fb.holding
        ev = link.poll()
        assert any(e.kind == "fault" and e.source == "box" and e.code == cia402.EMCY_HEARTBEAT for e in ev), ev
        assert not link.faults_gone("box")
        # a frame without enable clears it (the hold goes on: that frame does not release); the next enable drives
        fb = _send(link, rs232.Command((0, 0)))
        assert not b.tripped and not fb.watchdog and fb.holding and link.faults_gone("box")
        time.sleep(b.period)
        fb = _send(link, rs232.Command((147, 238), enable=True))
        assert b.held_torque() == pytest.approx([1.0, 1.0], abs=0.01) and fb.enabled and not fb.holding
    finally:
        link.close()
        b.stop()


def test_a_restarted_link_finds_the_box_holding_and_adopts_its_hold(tmp_path):
    """The box holds after its watchdog (the driver killed): a new link's first frames change nothing, so the
    hold goes on (the box's own hold time still counting) and its answer says holding: adopted. The link's
    hold frames make it the host's hold (no end of the box's own); an enable takes over (torque again); a
    disarmed link's frame releases it: torque off."""
    b = VirtualSerialBox(make_test_plant(), 0.05, RATED, tmp_path / "ttyUWARM", watchdog_s=0.2, hold_s=30.0).start()
    link = _driving_then_killed(b, 0.2)
    try:
        link.cycle([1.0, 1.0], enable=True)  # whatever the driver asks before the first answer: nothing ends a hold
        link.await_feedback(1.0)
        assert not (b.last_command.enable or b.last_command.release or b.last_command.quick_stop)
        assert link.found.verdict == HOLDING, link.found
        assert link.found.text == ("box holding; joint1 QUICK STOP ACTIVE; joint2 QUICK STOP ACTIVE")
        assert b.drives_hold and b.hold_end is not None and not b.tripped  # the box's hold, its clock running
        assert [e for e in link.poll() if e.kind == "fault"] == []  # the looking frame reset the watchdog's flag
        link.cycle([1.0, 1.0], enable=False, hold=True)
        link.await_feedback(1.0)
        assert b.last_command.quick_stop and b.drives_hold and b.hold_end is None  # the host's hold now
        assert b.held_torque() == [0.0, 0.0] and link.feedback.holding
        time.sleep(b.period)
        _exchange(link, (1.0, 1.0))  # an arming: enable ends the hold, the torque is the host's
        assert b.held_torque() == pytest.approx([1.0, 1.0], abs=0.01) and not b.drives_hold
        _exchange(link, (1.0, 1.0), enable=False)  # disarmed: the release flag
        assert b.last_command.release and not b.drives_hold and b.held_torque() == [0.0, 0.0]
        link.cycle([0.0, 0.0], enable=False, hold=True)  # a hold, then torque off (a hold timeout, disarm --off)
        link.await_feedback(1.0)
        assert b.drives_hold
        _exchange(link, (0.0, 0.0), enable=False)
        assert not b.drives_hold and not link.feedback.holding
    finally:
        link.close()
        b.stop()


def test_a_box_hold_the_link_cannot_confirm_is_not_adopted(tmp_path):
    """The box says its drives hold, but one of them is faulted (its statusword FAULT): no hold of the arm the
    driver can adopt; the link says why, and its next (disarmed) frame releases the box: torque off."""
    b = VirtualSerialBox(make_test_plant(), 0.05, RATED, tmp_path / "ttyUWARM", watchdog_s=0.2).start()
    link = _driving_then_killed(b, 0.2)
    try:
        b.inject_fault(1, 0x2310)
        link.cycle([0.0, 0.0], enable=False)
        link.await_feedback(1.0)
        assert link.found.verdict == UNCONFIRMED and b.drives_hold
        assert link.found.text == ("box holding; joint1 QUICK STOP ACTIVE; joint2 FAULT: not every drive is in "
                                   "QUICK STOP ACTIVE")
        _exchange(link, (0.0, 0.0), enable=False)
        assert b.last_command.release and not b.drives_hold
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
