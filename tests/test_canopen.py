"""CANopen transport against the virtual CiA 402 drives on python-can's `virtual` bus (no ROS)."""

from __future__ import annotations

import sys
import time
import uuid
from pathlib import Path

import can
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "uwarm_driver"))

from support import make_test_plant, wait_until
from uwarm_driver.adoption import FREE, HOLDING, UNCONFIRMED
from uwarm_driver.canopen_config import CanopenConfig, CanopenError
from uwarm_driver.canopen_drive import CanopenTransport
from uwarm_driver.canopen_startup import next_controlword
from uwarm_driver.cia402 import STATUSWORD_STATES, state_of
from uwarm_virtual.can_drives import VirtualCanArm, next_state

from uwarm_driver import cia402, units

# Heartbeats and wire times on the wall clock: run with the graphs, one at a time (conftest).
pytestmark = pytest.mark.wallclock

PERIOD = 0.05
RATED = (6.8, 4.2)
# The drives' consumer time for the master's heartbeat (which comes from the test thread's cycles):
# long enough that a loaded 2-core CI machine's stall of the test thread never trips it.
HB_TIMEOUT_S = 0.6
HB_TIMEOUT_MS = round(HB_TIMEOUT_S * 1000)
HB_MS = 50  # the master's heartbeat period
HB_ALIVE = round(HB_TIMEOUT_MS / HB_MS) + 2  # master heartbeats that outlast the consumer time


def _wait(cond, timeout: float = 2.0) -> bool:
    return wait_until(cond, timeout)


@pytest.fixture()
def rig():
    channel = "uwarm-" + uuid.uuid4().hex
    arm = VirtualCanArm(make_test_plant(), PERIOD, (1, 2), RATED,
                        bus=can.Bus(interface="virtual", channel=channel)).start()
    cfg = CanopenConfig(node_ids=(1, 2), rated_torque_nm=RATED, max_torque_nm=(28.0, 11.0), channel=channel,
                        period=PERIOD, heartbeat_ms=HB_MS, heartbeat_timeout=HB_TIMEOUT_S, bus_check_s=0.1)
    bus = can.Bus(interface="virtual", channel=channel)
    t = CanopenTransport(cfg, bus=bus)
    yield arm, t, channel
    t.close()
    arm.stop()


def _cycle(t: CanopenTransport, arm: VirtualCanArm, tau, n=1) -> None:
    for _ in range(n):
        k = arm.syncs
        t.cycle(list(tau), enable=True)
        assert _wait(lambda k=k: arm.syncs > k), "virtual drive did not see the SYNC"
        t.await_feedback(0.5)  # the TPDOs of this SYNC


def test_state_machine_tables():
    # the driver's path to OPERATION ENABLED, as the virtual device executes it
    state, cw_prev = "SWITCH ON DISABLED", 0
    path = []
    while (cw := next_controlword(state)) is not None:
        state = next_state(state, cw, cw_prev)
        cw_prev = cw
        path.append(state)
    assert path == ["READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED"]
    assert next_state("FAULT", 0x80, 0x00) == "SWITCH ON DISABLED"
    assert next_state("FAULT", 0x80, 0x80) == "FAULT"  # reset needs the rising edge
    assert next_state("OPERATION ENABLED", 0x02, 0x0F) == "QUICK STOP ACTIVE"
    assert state_of(0x0237) == "OPERATION ENABLED" and state_of(0x0208) == "FAULT"
    # the named device control commands are the ones canopen's p402 writes
    from canopen.profiles.p402 import State402

    assert [cia402.command_of(cw) for cw in (State402.CW_DISABLE_VOLTAGE, State402.CW_QUICK_STOP,
                                             State402.CW_SHUTDOWN, State402.CW_SWITCH_ON,
                                             State402.CW_OPERATION_ENABLED)] == list(cia402.CONTROLWORD_COMMANDS)
    assert State402.CW_SWITCH_ON_DISABLED == cia402.CW_FAULT_RESET  # p402's fault reset word is bit 7 alone


def test_bring_up_to_operation_enabled_with_pdo_mapping(rig):
    arm, t, _ = rig
    t.start()
    assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2
    # freshly powered drives send no heartbeat (0x1017 = 0): no master configured them, none holds
    assert t.found.verdict == FREE and "node 1 not heard" in t.found.text
    for d in arm.drives:
        assert d.node.nmt.state == "OPERATIONAL"
        # the mapping was written over SDO into the device's own OD
        assert d.node.data_store[0x1600][1] == (0x60400010).to_bytes(4, "little")
        assert d.node.data_store[0x1600][2] == (0x60710010).to_bytes(4, "little")
        assert d.node.data_store[0x1a01][1] == (0x60640020).to_bytes(4, "little")
        assert d.node.data_store[0x6060][0] == bytes([10])  # cyclic synchronous torque
        assert int.from_bytes(d.node.data_store[0x1017][0], "little") == 50
        # and what to do without the master: consume its heartbeat (node 127, the consumer time), quick stop
        assert int.from_bytes(d.node.data_store[0x1016][1], "little") == (127 << 16) | HB_TIMEOUT_MS
        assert int.from_bytes(d.node.data_store[0x6007][0], "little", signed=True) == cia402.ABORT_QUICK_STOP
    assert int.from_bytes(arm.drives[0].node.data_store[0x6072][0], "little") == 4118


def test_torque_reaches_drive_in_permille_and_feedback_in_rad(rig):
    arm, t, _ = rig
    t.start()
    _cycle(t, arm, (3.4, -2.1), n=3)
    assert [d.target_permille for d in arm.drives] == [500, -500]
    r = t.readings()
    q = arm.last_sample[0]  # what the last SYNC sampled (the plant's clock may have stepped since)
    for i in range(2):
        assert abs(r[i].position - q[i]) <= 2 * 3.1416 / 16384  # one count
        assert r[i].state == "OPERATION ENABLED"
    assert r[0].torque == pytest.approx(3.4, abs=0.01) and r[1].torque == pytest.approx(-2.1, abs=0.01)
    assert t.poll() == []


def test_wrong_rated_torque_refused(rig):
    _arm, t, _ = rig
    t.cfg.rated_torque_nm = (6.8, 6.8)
    t.drives.clear()
    with pytest.raises(CanopenError, match="0x6076"):
        t.start()


def test_emcy_mid_run_is_a_fault_with_code_and_text(rig):
    arm, t, _ = rig
    t.start()
    _cycle(t, arm, (1.0, 1.0), n=2)
    arm.drives[1].inject_fault(0x2310)
    assert _wait(lambda: t.drives[1].error_code == 0x2310)
    _cycle(t, arm, (1.0, 1.0))
    ev = t.poll()
    assert any(e.kind == "fault" and e.source == "joint2" and e.code == 0x2310 and "over-current" in e.text for e in ev)
    assert arm.drives[1].torque_nm == 0.0  # a faulted drive applies nothing
    assert not t.faults_gone("joint2")
    t.reset_faults()
    _cycle(t, arm, (0.0, 0.0))
    assert arm.drives[1].state == "OPERATION ENABLED" and t.faults_gone("joint2")


def test_heartbeat_lost(rig):
    arm, t, _ = rig
    t.start()
    _cycle(t, arm, (0.0, 0.0))
    assert _wait(lambda: t.drives[0].heartbeat_state == 5)
    assert not [e for e in t.poll() if e.kind == "fault"]
    arm.drives[0].stop_heartbeat()
    assert _wait(lambda: any("heartbeat lost" in e.text and e.source == "joint1" for e in t.poll()), 2.0)


def test_bus_off_by_error_frame_and_by_dead_bus(rig):
    arm, t, channel = rig
    t.start()
    _cycle(t, arm, (0.0, 0.0))
    # an error frame as SocketCAN reports bus-off (CAN_ERR_BUSOFF in the id)
    other = can.Bus(interface="virtual", channel=channel)
    other.send(can.Message(arbitration_id=0x40, is_error_frame=True, is_extended_id=False, data=bytes(8)))
    assert _wait(lambda: t.monitor.bus_error is not None)
    assert any(e.source == "can" and "bus-off" in e.text for e in t.poll())
    other.shutdown()
    # and the bus itself going away: sending fails, reported as bus-off, no exception escapes
    t.monitor.bus_error = None
    t.network.bus.shutdown()
    t.cycle([0.0, 0.0], enable=True)
    assert any(e.source == "can" and e.kind == "fault" for e in t.poll())


def test_units_of_the_drive_match_the_driver():
    assert units.nm_to_permille(3.4, 6.8) == 500


def _alive_until(t: CanopenTransport, arm: VirtualCanArm, heartbeats: int) -> None:
    """The master cycling (its heartbeat from the cycle) until every drive has heard it ``heartbeats`` times."""
    t_end = time.monotonic() + 10.0
    while not all(d.heartbeats_seen >= heartbeats for d in arm.drives):
        assert time.monotonic() < t_end, [d.heartbeats_seen for d in arm.drives]
        _cycle(t, arm, (2.0, -1.0))


@pytest.mark.parametrize(("option", "state"), [(cia402.ABORT_QUICK_STOP, "QUICK STOP ACTIVE"),
                                               (cia402.ABORT_FAULT, "FAULT"),
                                               (cia402.ABORT_DISABLE_VOLTAGE, "SWITCH ON DISABLED")])
def test_master_heartbeat_lost_the_drives_stop_on_their_own(rig, option, state):
    """The master stops (killed, hung, cable cut: its heartbeat comes from its cycle): each drive's consumer
    trips after the time the master wrote to 0x1016 and does what 0x6007 says, zero torque, EMCY 0x8130."""
    arm, t, _ = rig
    t.cfg.abort_connection = option
    t.start()
    _alive_until(t, arm, HB_ALIVE)  # heartbeats for longer than the consumer time: alive means no trip
    assert [d.heartbeat_trips for d in arm.drives] == [0, 0]
    assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2
    assert arm.held_torque()[0] == pytest.approx(2.0, abs=0.01)
    # the master goes silent
    assert _wait(lambda: all(d.heartbeat_trips == 1 for d in arm.drives), 5.0)
    for d in arm.drives:
        assert d.state == state and d.torque_nm == 0.0 and d.error_code == cia402.EMCY_HEARTBEAT
        assert d.last_trip_age >= HB_TIMEOUT_S - 1e-9  # never early, on the drive's clock
    assert arm.held_torque() == [0.0, 0.0]
    # the master, still listening, got the EMCY: a fault of each joint with its code and text
    assert _wait(lambda: all(d.error_code == cia402.EMCY_HEARTBEAT for d in t.drives))
    ev = [e for e in t.poll() if e.kind == "fault"]
    assert {e.source for e in ev if e.code == cia402.EMCY_HEARTBEAT} == {"joint1", "joint2"}, ev


def test_after_a_lost_master_the_drive_holds_until_a_fault_reset(rig):
    """Quick-stopped for a lost master, a drive would take enable operation back to torque (CiA 402
    transition 16): the master, back with its heartbeat and cyclic commands, sends such a drive the
    quick stop command instead (it knows from the EMCY), armed or not, so it holds; the fault reset
    (through SWITCH ON DISABLED) enables it again, with target 0."""
    arm, t, _ = rig
    t.start()
    _alive_until(t, arm, 2)
    assert _wait(lambda: all(d.heartbeat_trips == 1 for d in arm.drives), 5.0)
    assert _wait(lambda: all(d.stopped_itself for d in t.drives))  # their EMCY 0x8130, heard
    _alive_until(t, arm, arm.drives[0].heartbeats_seen + 2)  # the master is back, cycling armed
    assert all(d.controlword == 0x0002 for d in arm.drives)  # its RPDO: quick stop
    assert [d.state for d in arm.drives] == ["QUICK STOP ACTIVE"] * 2 and arm.held_torque() == [0.0, 0.0]
    assert any(e.source == "joint1" and e.kind == "fault" for e in t.poll())
    assert not t.faults_gone("joint1")
    t.reset_faults()
    # enabled again with target 0: never the last command from before the stop
    assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2 and arm.held_torque() == [0.0, 0.0]
    _cycle(t, arm, (2.0, -1.0))
    assert arm.held_torque()[0] == pytest.approx(2.0, abs=0.01) and t.faults_gone("joint1") and t.faults_gone("joint2")


def test_a_second_master_is_refused_and_a_dead_masters_drives_are_taken_over(rig):
    """One master per bus: while the first cycles (SYNC, RPDOs, its heartbeat), a second one's start is
    refused naming the bus and what it heard, and leaves the drives alone; once the first is gone (its
    drives quick-stopped by themselves, still NMT OPERATIONAL), a new master takes them over."""
    import dataclasses
    import threading

    arm, first, channel = rig
    first.start()
    stop = threading.Event()

    def master() -> None:
        while not stop.is_set():
            first.cycle([2.0, -1.0], enable=True)
            stop.wait(PERIOD)

    cycling = threading.Thread(target=master, daemon=True)
    cycling.start()
    try:
        assert _wait(lambda: arm.held_torque()[0] == pytest.approx(2.0, abs=0.01))
        # listening for a whole second: a loaded machine may stall the first master's cycles for 0.1 s
        second = CanopenTransport(dataclasses.replace(first.cfg, bus_check_s=1.0),
                                  bus=can.Bus(interface="virtual", channel=channel))
        with pytest.raises(CanopenError, match=rf"CAN bus virtual '{channel}' is in use by another master: heard "
                                               r".*SYNC \(0x080\).*refusing to start") as refused:
            second.start()
        assert "RPDO to node 1" in str(refused.value) and "master node 127" in str(refused.value)
        second.network.disconnect()
        assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2  # untouched: no reset, no SDO
        assert arm.held_torque()[0] == pytest.approx(2.0, abs=0.01)
    finally:
        stop.set()
        cycling.join(timeout=2.0)
    # The first master dies without a word: the drives stop on their own, holding, and stay OPERATIONAL.
    assert _wait(lambda: all(d.heartbeat_trips == 1 for d in arm.drives), 5.0)
    assert all(d.node.nmt.state == "OPERATIONAL" for d in arm.drives)
    third = CanopenTransport(dataclasses.replace(first.cfg), bus=can.Bus(interface="virtual", channel=channel))
    try:
        third.start()  # takes them over: configured afresh (it watches the drives, they watch it), still holding
        assert third.found.verdict == HOLDING, third.found
        assert third.found.text == "node 1 QUICK STOP ACTIVE with 0x605A = 6; node 2 QUICK STOP ACTIVE with 0x605A = 6"
        assert all(d.holding for d in arm.drives) and all(d.consumer == (127, HB_TIMEOUT_MS) for d in arm.drives)
        for _ in range(4):  # its cycles hold (the quick stop command): no fault, nothing applied but the hold
            _cycle_as(third, arm, (2.0, -1.0), enable=False, hold=True)
        assert all(d.holding for d in arm.drives) and arm.held_torque() == [0.0, 0.0]
        with arm.lock:
            assert arm.plant.drive_hold.any  # the plant's joints held on the drives' loop
        assert [e for e in third.poll() if e.kind == "fault"] == []
        # an arming takes over: enable operation, CiA 402 transition 16, with the new master's torque only
        _cycle_as(third, arm, (1.0, -0.5), enable=True)
        assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2
        assert arm.held_torque() == pytest.approx([1.0, -0.5], abs=0.01)
    finally:
        third.close()


def test_a_driver_restarted_within_the_drives_timeout_stops_them_into_a_hold_and_adopts_it(rig):
    """A master dies while its drives apply torque, and a new one starts before the drives' own heartbeat
    timeout (here 5 s) has stopped them: it finds them still driving the dead master's last torque, unwatched.
    It neither leaves them so nor lets them go (torque off would drop the arm): each is told to quick stop,
    their own hold (0x605A = 6, as the dead master wrote it), and the hold is adopted."""
    import dataclasses

    arm, first, channel = rig
    first.cfg = dataclasses.replace(first.cfg, heartbeat_timeout=5.0)  # the drives' consumer time: 5 s
    first.start()
    _cycle(first, arm, (2.0, -1.0), n=3)
    assert arm.held_torque() == pytest.approx([2.0, -1.0], abs=0.01)
    # The first master dies without a word (no more cycles, so no heartbeat); the next starts at once.
    second = CanopenTransport(dataclasses.replace(first.cfg, heartbeat_timeout=HB_TIMEOUT_S),
                              bus=can.Bus(interface="virtual", channel=channel))
    try:
        second.start()
        assert second.found.verdict == HOLDING, second.found
        assert "node 1 OPERATION ENABLED; node 2 OPERATION ENABLED" in second.found.text, second.found.text
        assert "told to quick stop: node 1 QUICK STOP ACTIVE with 0x605A = 6" in second.found.text
        assert all(d.holding for d in arm.drives) and arm.held_torque() == [0.0, 0.0]
        assert all(d.heartbeat_trips == 0 for d in arm.drives)  # the new driver stopped them, not their timeout
        for _ in range(4):  # its cycles go on holding, nothing applied but the hold
            _cycle_as(second, arm, (2.0, -1.0), enable=False, hold=True)
        assert all(d.holding for d in arm.drives) and arm.held_torque() == [0.0, 0.0]
        with arm.lock:
            assert arm.plant.drive_hold.any  # the arm held on the drives' loop
        assert [e for e in second.poll() if e.kind == "fault"] == []
    finally:
        second.close()


def _cycle_as(t: CanopenTransport, arm: VirtualCanArm, tau, enable: bool, hold: bool = False) -> None:
    k = arm.syncs
    t.cycle(list(tau), enable=enable, hold=hold)
    assert _wait(lambda: arm.syncs > k), "virtual drive did not see the SYNC"
    t.await_feedback(0.5)


def _killed_while_holding(arm: VirtualCanArm, t: CanopenTransport) -> None:
    """``t`` drives the arm, then dies without a word: the drives quick-stop by themselves and hold."""
    trips = [d.heartbeat_trips for d in arm.drives]
    t.start()
    _alive_until(t, arm, max(d.heartbeats_seen for d in arm.drives) + 2)
    t.network.disconnect()
    assert _wait(lambda: all(d.heartbeat_trips > n for d, n in zip(arm.drives, trips, strict=True)), 5.0)
    assert [d.state for d in arm.drives] == ["QUICK STOP ACTIVE"] * 2


def _restart(t: CanopenTransport, channel: str) -> CanopenTransport:
    import dataclasses

    return CanopenTransport(dataclasses.replace(t.cfg), bus=can.Bus(interface="virtual", channel=channel))


def test_a_hold_the_master_cannot_confirm_is_not_adopted_and_the_drives_are_let_go(rig):
    """A drive in QUICK STOP ACTIVE whose 0x605A is not 5-8 would not be holding (CiA 402: the stop ends in
    SWITCH ON DISABLED), and one drive holding beside one that does not is no hold of the arm: the new
    master says so and brings the drives up as usual (torque off, target 0)."""
    arm, first, channel = rig
    _killed_while_holding(arm, first)
    arm.drives[1].node.sdo[cia402.QUICK_STOP_OPTION].raw = 2  # bad input: QUICK STOP ACTIVE, not a holding code
    second = _restart(first, channel)
    try:
        second.start()
        assert second.found.verdict == UNCONFIRMED and "node 2 QUICK STOP ACTIVE with 0x605A = 2" in second.found.text
        assert "node 2 would not be holding (0x605A must be 5-8" in second.found.text, second.found.text
        assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2 and arm.held_torque() == [0.0, 0.0]
    finally:
        second.close()
    # one drive holding, the other disabled (its power stage off): not a hold of the arm either
    arm.drives[1].node.sdo[cia402.QUICK_STOP_OPTION].raw = 6
    third = _restart(first, channel)
    _killed_while_holding(arm, third)
    arm.drives[1].apply_controlword(0x0000)  # disable voltage: SWITCH ON DISABLED
    fourth = _restart(first, channel)
    try:
        fourth.start()
        assert fourth.found.verdict == UNCONFIRMED and "not every drive holds" in fourth.found.text, fourth.found
        assert "node 2 SWITCH ON DISABLED" in fourth.found.text
        assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2 and arm.held_torque() == [0.0, 0.0]
    finally:
        fourth.close()


def test_an_adopted_hold_the_plant_refuses_is_released(rig):
    """Adopted by the transport but refused by the plant (no hold configured): ``release`` brings the
    drives up through SWITCH ON DISABLED, target 0: torque off, and the next cycles no longer hold."""
    arm, first, channel = rig
    _killed_while_holding(arm, first)
    second = _restart(first, channel)
    try:
        second.start()
        assert second.found.adopt
        second.release()
        assert [d.state for d in arm.drives] == ["OPERATION ENABLED"] * 2 and not second.holding
        _cycle_as(second, arm, (2.0, -1.0), enable=False)
        assert arm.held_torque() == [0.0, 0.0] and not any(d.holding for d in arm.drives)
    finally:
        second.close()


def test_virtual_plant_keeps_its_own_time_without_a_master():
    """No SYNC at all: the plant's clock steps it every period with the torque held (zero), so the arm
    falls under gravity and buoyancy; with hold_until_torque it rests on its stand (time stands)."""
    channel = "uwarm-" + uuid.uuid4().hex
    free = VirtualCanArm(make_test_plant((1.2, 0.3)), PERIOD, (1, 2), RATED,
                         bus=can.Bus(interface="virtual", channel=channel)).start()
    held = VirtualCanArm(make_test_plant((1.2, 0.3)), PERIOD, (1, 2), RATED, hold_until_torque=True,
                         bus=can.Bus(interface="virtual", channel=channel + "-held")).start()
    try:
        assert _wait(lambda: free.plant_clock.free_steps >= 20 and held.plant_clock.free_steps >= 20, 10.0)
        with free.lock:
            assert free.plant.t == pytest.approx(free.plant_clock.steps * PERIOD)
            assert free.plant.q[0] < 1.2 - 0.05  # it fell
            assert free.plant_clock.command_steps == 0
        with held.lock:
            assert held.plant.t == 0.0 and held.plant.q.tolist() == [1.2, 0.3]
    finally:
        free.stop()
        held.stop()


def test_udp_multicast_bus_is_private_to_its_key_and_on_this_host(monkeypatch):
    """The hil profile's bus between processes: a key names an interface-local IPv6 group (ff11::, never on
    a wire) and a port; buses of one key meet, of two keys never, not even on the same port."""
    from uwarm_driver import canbus

    g1, p1 = canbus.udp_multicast_endpoint("run-a")
    assert (g1, p1) == canbus.udp_multicast_endpoint("run-a") and g1 != canbus.udp_multicast_endpoint("run-b")[0]
    assert g1.startswith("ff11::") and 7400 <= p1 < 32768 and (p1 - 7400) % 250 >= 230  # clear of Fast DDS ports
    same_port = {"a": ("ff11::a", p1), "b": ("ff11::b", p1)}  # the worst case: two runs on one port
    monkeypatch.setattr(canbus, "udp_multicast_endpoint", same_port.__getitem__)
    a1, a2, b1 = (canbus.open_bus("udp_multicast", k) for k in ("a", "a", "b"))
    b2 = canbus.open_bus("udp_multicast", "b")
    try:
        a1.send(can.Message(arbitration_id=0x181, data=b"run a", is_extended_id=False))
        got = a2.recv(5.0)
        assert got is not None and bytes(got.data) == b"run a"
        b2.send(can.Message(arbitration_id=0x181, data=b"run b", is_extended_id=False))
        got = b1.recv(5.0)  # had run a's frame crossed, it would come first
        assert got is not None and bytes(got.data) == b"run b"
    finally:
        for bus in (a1, a2, b1, b2):
            bus.shutdown()


def test_the_statusword_table_is_canopens():
    """The RS232 path decodes statuswords without canopen: with the same table, in the same order."""
    from canopen.profiles.p402 import State402

    assert list(STATUSWORD_STATES.items()) == list(State402.SW_MASK.items())
