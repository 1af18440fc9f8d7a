"""Virtual CiA 402 drives on a python-can bus, driven by the simulator's dynamics. No ROS.

One ``canopen.LocalNode`` per joint, built from the driver's own EDS (every value stored and read
by its object's data type there, never a format of ours), on one python-can bus
(``virtual`` interface in tests, ``udp_multicast`` in the hil profile, where the drives run in
virtual_hw_node's process). What each node does, as an FHA-C integrated drive would:

- NMT: boot-up message after reset, heartbeat at 0x1017 (canopen's NmtSlave). A reset of
  communication also clears the communication objects the master set (0x1016).
- SDO server over the object dictionary (canopen's SdoServer); the PDO mapping the master
  writes is read back at NMT start.
- CiA 402 state machine from the controlword (SDO or RPDO), statusword out.
- Its own time: the plant runs on the steady clock (``plant_clock.PlantClock``). A SYNC
  steps the period it opens with the torque the drives hold (per-mille of 0x6076 received
  before it, only in OPERATION ENABLED), then position, velocity and torque are sampled into
  the TPDOs: the command computed from SYNC k's state acts over the next period, the sim's
  timing. Without SYNCs the clock steps the plant on with the torque held. The link's latency
  (``sample_lead_s``, link_timing.canopen_timing): the torque acts that long into the period (the
  plant's command delay) and the TPDOs carry the state that long before the period's end.
- Quick stop: how it stops is 0x605A (the quick stop option code). 5-8: QUICK STOP ACTIVE
  holds the joint on the drive's own position loop (the plant's ``drive_hold``) until enable
  operation (CiA 402 transition 16, QUICK STOP ACTIVE -> OPERATION ENABLED, which the profile
  allows exactly for these codes) or disable voltage (transition 12, SWITCH ON DISABLED); 0-4:
  the drive stops and goes to SWITCH ON DISABLED, torque off (the ramp itself is not modelled:
  the torque goes at once). An NMT reset of communication leaves the hold as it is (the state
  machine is the application's).
- Losing the master: each drive consumes the master's heartbeat as the master configured it
  (0x1016: producer id and consumer time). A heartbeat older than that time, the drive does
  on its own what 0x6007 says (CiA 402 abort connection option: 1 fault, 2 disable voltage,
  3 quick stop; the driver writes 3): QUICK STOP ACTIVE as above (or FAULT / SWITCH ON
  DISABLED, torque off), EMCY 0x8130. Held so, it has no timeout of its own (CiA 402 has none):
  it holds until a master commands it, and, as CiA 402 has it, enable operation from any master
  ends the hold (transition 16). So the driver never sends enable operation to a drive that
  stopped by itself unless an arming asks for it (uwarm_driver.canopen_cycle), and a restarted
  driver that finds the drives so adopts their hold (uwarm_driver.adoption).
- Faults on request (``inject_fault``): FAULT state, 0x603F, EMCY; ``stop_heartbeat``.
"""

from __future__ import annotations

import contextlib
import select
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import can
import canopen
from canopen.nmt import NMT_COMMANDS as NMT
from uwarm_core.paths import package_file
from uwarm_driver.canbus import open_bus
from uwarm_driver.canopen_config import EDS
from uwarm_driver.cia402 import OPERATION_ENABLED, statusword_of
from uwarm_sim.plant import Plant

from uwarm_driver import cia402 as cia
from uwarm_driver import units

from .plant_clock import EventSink, PlantClock, log_event

BACKLOG_RECHECK_S = 0.005  # s: a watchdog that found frames not yet handled looks again this soon


def default_eds() -> str:
    """The driver's EDS, the one its master reads."""
    return str(package_file("uwarm_driver", EDS))


# The state each device control command leads to, and the states it is allowed from (CiA 402);
# from any other state the command changes nothing.
_TRANSITIONS = {
    "shutdown": ("READY TO SWITCH ON", ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED",
                                        "READY TO SWITCH ON")),
    "switch on": ("SWITCHED ON", ("READY TO SWITCH ON", "OPERATION ENABLED", "SWITCHED ON")),
    "enable operation": (OPERATION_ENABLED, ("SWITCHED ON", "QUICK STOP ACTIVE", OPERATION_ENABLED)),
}


def next_state(state: str, cw: int, prev_cw: int) -> str:
    """CiA 402 device state machine: the state after controlword ``cw``."""
    if state == "FAULT":
        rising = cw & cia.CW_FAULT_RESET and not prev_cw & cia.CW_FAULT_RESET
        return "SWITCH ON DISABLED" if rising else state
    command = cia.command_of(cw)
    if command == "disable voltage":
        return "SWITCH ON DISABLED"
    if command == "quick stop":
        return "QUICK STOP ACTIVE" if state in (OPERATION_ENABLED, "QUICK STOP ACTIVE") else "SWITCH ON DISABLED"
    if command in _TRANSITIONS:
        target, sources = _TRANSITIONS[command]
        return target if state in sources else state
    return state


class VirtualDrive:
    def __init__(self, node_id: int, eds: str, rated_nm: float, on_event: EventSink | None = None) -> None:
        self.node = canopen.LocalNode(node_id, eds)
        self.rated_nm = rated_nm
        self.on_event = on_event or log_event
        self.state = "SWITCH ON DISABLED"
        self.controlword = 0
        self.target_permille = 0
        self.error_code = 0
        self.heartbeat_stopped = False
        # consumer heartbeat (0x1016 sub 1): (producer id, ms), and when its last heartbeat came
        self.consumer: tuple[int, int] | None = None
        self.master_heartbeat: float | None = None  # None: not watching (none received since configured)
        self.heartbeats_seen = 0
        self.heartbeat_trips = 0
        self.last_trip_age: float | None = None  # s since the master's last heartbeat, at the last trip
        self.on_consumer: Callable[[int], None] = lambda _producer: None  # the arm subscribes to the producer
        self.backlog: Callable[[], bool] = lambda: False  # frames received but not yet handled (the arm's bus)
        self.lock = threading.RLock()  # the arm's (its plant clock's): SDO / RPDO callbacks vs the watchdog
        self.node.add_write_callback(self._on_write)
        self._store(cia.RATED_TORQUE, units.rated_mnm(rated_nm))
        self._publish_state()

    def _store(self, index: int, value: int) -> None:
        """An object's value in the drive's dictionary, encoded by its EDS data type."""
        od = self.node.object_dictionary[index]
        self.node.data_store.setdefault(index, {})[od.subindex] = od.encode_raw(value)

    def _value(self, index: int) -> Any:
        od = self.node.object_dictionary[index]
        return od.decode_raw(self.node.data_store[index][od.subindex])

    def _publish_state(self) -> None:
        self._store(cia.STATUSWORD, statusword_of(self.state))
        self._store(cia.ERROR_CODE, self.error_code)

    @property
    def statusword(self) -> int:
        return int(self._value(cia.STATUSWORD))

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        with self.lock:
            self._write(index, subindex, od.decode_raw(data))

    def _write(self, index: int, subindex: int, value: Any) -> None:
        if index == cia.CONTROLWORD:
            self.apply_controlword(value)
        elif index == cia.TARGET_TORQUE:
            self.target_permille = value
        elif index == cia.MODES_OF_OPERATION:
            self._store(cia.MODES_DISPLAY, value)
        elif index == cia.CONSUMER_HEARTBEAT and subindex == 1:
            producer, ms = cia.parse_consumer_heartbeat(value)
            self.consumer = (producer, ms) if producer and ms else None
            self.master_heartbeat = None  # CiA 301: watching starts with the first heartbeat after this
            if self.consumer is not None:
                self.on_consumer(producer)
                self.on_event("info", f"node {self.node.id}: consumes node {producer}'s heartbeat, "
                                      f"consumer time {ms} ms (0x1016)")

    def apply_controlword(self, cw: int) -> None:
        new = next_state(self.state, cw, self.controlword)
        if self.state == "QUICK STOP ACTIVE" and new == OPERATION_ENABLED and not self._holding_option:
            new = "SWITCH ON DISABLED"  # CiA 402: transition 16 only with 0x605A 5-8; else the stop ends disabled
        self.state = self._after_quick_stop(new)
        if self.state != "FAULT" and self.error_code:
            self.error_code = 0
            self.node.emcy.reset()
        self.controlword = cw
        self._publish_state()

    @property
    def _holding_option(self) -> bool:
        """0x605A is one of the codes that stay in QUICK STOP ACTIVE (5-8)."""
        return int(self.node.sdo[cia.QUICK_STOP_OPTION].raw) in cia.HOLDING_QUICK_STOPS

    def _after_quick_stop(self, state: str) -> str:
        """QUICK STOP ACTIVE stays (the drive holds) only with a holding 0x605A; else the stop ends disabled."""
        if state == "QUICK STOP ACTIVE" and not self._holding_option:
            return "SWITCH ON DISABLED"
        return state

    @property
    def holding(self) -> bool:
        """The drive holds its joint on its own loop (QUICK STOP ACTIVE)."""
        return self.state == "QUICK STOP ACTIVE"

    def reset_communication(self) -> None:
        """NMT reset (communication): the communication objects the master set are back to power-on."""
        self.node.data_store.pop(cia.CONSUMER_HEARTBEAT, None)
        self.consumer = None
        self.master_heartbeat = None

    def heartbeat_from(self, producer: int, now: float) -> None:
        if self.consumer is None or self.consumer[0] != producer:
            return
        if self.master_heartbeat is None:
            self.on_event("info", f"node {self.node.id}: watching node {producer}'s heartbeat")
        self.master_heartbeat = now
        self.heartbeats_seen += 1

    def check_heartbeat(self, now: float) -> float | None:
        """The consumer's watchdog, on the drive's own clock; returns when it next expires."""
        if self.consumer is None or self.master_heartbeat is None:
            return None
        deadline = self.master_heartbeat + self.consumer[1] / 1000.0
        if now < deadline:
            return deadline
        # A drive's firmware would have read the frames waiting in our process's socket: with some
        # there, a heartbeat may be among them (this process stalled, not the master). Look again soon,
        # for at most another consumer time: a bus busy with frames but no heartbeat still trips.
        if now < deadline + self.consumer[1] / 1000.0 and self.backlog():
            return now + BACKLOG_RECHECK_S
        age = now - self.master_heartbeat
        self.master_heartbeat = None  # the next heartbeat starts watching again (the action stays)
        self.abort_connection(age)
        return None

    def abort_connection(self, age: float) -> None:
        """Heartbeat event: EMCY 0x8130, and, operating, the 0x6007 action (CiA 402)."""
        option = int(self.node.sdo[cia.ABORT_CONNECTION].raw)
        held = self.torque_nm
        was = self.state
        if was == OPERATION_ENABLED:
            if option == cia.ABORT_FAULT:
                self.state = "FAULT"
            elif option == cia.ABORT_DISABLE_VOLTAGE:
                self.state = "SWITCH ON DISABLED"
            elif option == cia.ABORT_QUICK_STOP:
                self.state = self._after_quick_stop("QUICK STOP ACTIVE")
        self.heartbeat_trips += 1
        self.last_trip_age = age
        self.error_code = cia.EMCY_HEARTBEAT
        self._publish_state()
        self.node.emcy.send(cia.EMCY_HEARTBEAT, register=cia.ERR_REG_GENERIC | cia.ERR_REG_COMMUNICATION)
        action = cia.ABORT_ACTIONS.get(option, f"unknown option {option}") if was == OPERATION_ENABLED \
            else f"not operating ({was}): no action"
        after = "the drive's own position hold" if self.holding else f"{self.torque_nm:.2f} N m"
        self.on_event("warning", f"node {self.node.id}: master heartbeat lost: none for {age:.3f} s (consumer time "
                                 f"{self.consumer[1] if self.consumer else 0} ms, 0x1016): {action} (0x6007 = "
                                 f"{option}), {was} -> {self.state}, torque {held:.2f} N m -> {after}, "
                                 f"EMCY 0x{cia.EMCY_HEARTBEAT:04X}")

    def on_nmt_start(self) -> None:
        """The master saved the PDO mapping into our OD over SDO: read it back and listen."""
        self.node.rpdo.read()
        self.node.tpdo.read()
        for m in self.node.rpdo.values():
            m.callbacks = []
            if m.enabled:
                m.add_callback(self._on_rpdo)

    def _on_rpdo(self, m: canopen.pdo.PdoMap) -> None:
        with self.lock:
            for var in m:
                if var.index == cia.CONTROLWORD:
                    if var.raw != self.controlword:
                        self.apply_controlword(var.raw)
                elif var.index == cia.TARGET_TORQUE:
                    self.target_permille = var.raw

    @property
    def torque_nm(self) -> float:
        """What the drive applies: the target in OPERATION ENABLED, else nothing."""
        return self.target_permille * self.rated_nm / 1000.0 if self.state == OPERATION_ENABLED else 0.0

    def sample(self, q: float, dq: float, tau: float) -> None:
        values = {cia.POSITION_ACTUAL: units.rad_to_counts(q), cia.VELOCITY_ACTUAL: units.rad_s_to_velocity(dq),
                  cia.TORQUE_ACTUAL: units.nm_to_permille(tau, self.rated_nm), cia.STATUSWORD: self.statusword}
        for index in (cia.POSITION_ACTUAL, cia.VELOCITY_ACTUAL, cia.TORQUE_ACTUAL):
            self._store(index, values[index])
        for m in self.node.tpdo.values():
            if not m.enabled:
                continue
            for var in m:
                if var.index in values:
                    var.raw = values[var.index]
            m.transmit()

    def inject_fault(self, code: int) -> None:
        self.state = "FAULT"
        self.error_code = code
        self._publish_state()
        self.node.emcy.send(code, register=cia.ERR_REG_GENERIC)

    def stop_heartbeat(self) -> None:
        self.heartbeat_stopped = True
        self.node.nmt.stop_heartbeat()


class VirtualCanArm:
    """Two (or n) virtual drives sharing one plant on its own clock, on one python-can bus."""

    def __init__(self, plant: Plant, period: float, node_ids: Sequence[int], rated_nm: Sequence[float],
                 bus: can.BusABC | None = None, interface: str = "virtual", channel: str = "uwarm",
                 eds: str | None = None, on_step: Callable[[VirtualCanArm], None] | None = None,
                 hold_until_torque: bool = False, on_event: EventSink | None = None,
                 clock: Callable[[], float] = time.monotonic, sample_lead_s: float = 0.0) -> None:
        self.plant = plant
        self.period = period
        self.eds = eds or default_eds()
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # how long a stop waits for the notifier thread
        self._own_bus = bus is None
        self._iface = (interface, channel)
        self.on_event = on_event or log_event
        self.drives = [VirtualDrive(n, self.eds, r, self.on_event) for n, r in zip(node_ids, rated_nm, strict=True)]
        self.syncs = 0
        self.on_step = on_step
        self.last_sample: tuple[list[float], list[float], list[float]] | None = None  # q, dq, torque of the last SYNC
        # HIL: the arm rests on its stand at the scenario's start pose until the drives first apply
        # torque, as the lockstep sim waits for its graph; else it falls while the controller comes up.
        self.plant_clock = PlantClock(plant, period, self.held_torque, hold_until_torque, self.on_event, clock,
                                      sample_lead_s=sample_lead_s, held=lambda: [d.holding for d in self.drives])
        self.lock = self.plant_clock.lock
        self._producers: set[int] = set()
        for d in self.drives:
            d.on_consumer = self._watch_producer
            d.backlog = self._backlog
            d.lock = self.lock
            self.plant_clock.watchdogs.append(d.check_heartbeat)

    @property
    def holding(self) -> bool:
        return self.plant_clock.holding

    def held_torque(self) -> list[float]:
        """The torque every drive applies now (zero unless OPERATION ENABLED)."""
        return [d.torque_nm for d in self.drives]

    def start(self) -> VirtualCanArm:
        if self._own_bus:
            self.network.bus = open_bus(*self._iface)
        self.network.connect()
        for d in self.drives:
            self.network.add_node(d.node)
        self.network.subscribe(0x000, self._on_nmt)
        self.network.subscribe(0x080, self._on_sync)
        for d in self.drives:  # power-on: boot-up, PRE-OPERATIONAL
            d.node.nmt.send_command(NMT["RESET"])  # the boot-up message
            d.node.nmt.send_command(NMT["PRE-OPERATIONAL"])
        self.plant_clock.start()
        return self

    def _backlog(self) -> bool:
        """Frames on our bus not read yet (python-can's virtual queue, or a socket with data)."""
        bus = self.network.bus
        queue = getattr(bus, "queue", None)
        if queue is not None:
            return not queue.empty()
        with contextlib.suppress(Exception):  # no fileno on this interface: nothing to look at
            return bool(select.select([bus.fileno()], [], [], 0)[0])
        return False

    def _watch_producer(self, producer: int) -> None:
        if producer not in self._producers:
            self._producers.add(producer)
            self.network.subscribe(cia.HEARTBEAT_COB + producer, self._on_heartbeat)

    def _on_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        now = self.plant_clock.clock()  # the drives' own clock, not the frame's timestamp
        with self.lock:
            for d in self.drives:
                d.heartbeat_from(can_id - cia.HEARTBEAT_COB, now)

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        cmd, node_id = data[0], data[1]
        with self.lock:
            for d in self.drives:
                if node_id not in (0, d.node.id):
                    continue
                if cmd in (NMT["RESET"], NMT["RESET COMMUNICATION"]):  # boot-up again, then PRE-OPERATIONAL
                    d.reset_communication()
                    d.node.nmt.send_command(NMT["RESET"])
                    d.node.nmt.send_command(NMT["PRE-OPERATIONAL"])
                    if d.heartbeat_stopped:
                        d.node.nmt.stop_heartbeat()
                elif cmd == NMT["OPERATIONAL"]:
                    d.on_nmt_start()

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        with self.lock:
            self.plant_clock.command(self.held_torque())
            q, dq, applied = self.plant_clock.sampled
            for i, d in enumerate(self.drives):
                if d.node.nmt.state == "OPERATIONAL":
                    d.sample(q[i], dq[i], applied[i] if d.state == OPERATION_ENABLED or d.holding else 0.0)
            self.last_sample = (q, dq, applied)
            self.syncs += 1
        if self.on_step is not None:
            self.on_step(self)

    def stop(self) -> None:
        self.plant_clock.stop()
        for d in self.drives:
            d.node.nmt.stop_heartbeat()
        self.network.disconnect()
