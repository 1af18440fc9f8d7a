"""The CANopen transport's start-up: the bus check, the look at the drives, their commissioning.

Start-up first looks at the bus for ``bus_check_s``: a SYNC, an NMT command, an RPDO to one of our
drives or a heartbeat of our master node id means another master runs these drives, and the start
is refused, naming what was heard (one master per bus). Drives that report OPERATIONAL with no
master heard are a master that died (they quick-stopped on losing its heartbeat): they are taken
over by the reset below.

Before anything is sent that could end a hold, each drive heard in that time (its heartbeat) is
asked over SDO for its statusword (0x6041) and quick stop option (0x605A): drives that all hold the
arm (QUICK STOP ACTIVE, 0x605A 5-8) are adopted (uwarm_driver.adoption): the start-up below runs but
for step 4's enabling, the quick stop command (controlword 0x0002, target torque 0) goes instead,
over SDO and in the cyclic RPDO, and the drives hold on until an arming enables them (CiA 402
transition 16) or ``release`` brings them up as usual. An NMT reset of communication does not end a
hold: it resets the communication objects (CiA 301), not the drive's power state machine (CiA 402's,
the application's); a drive whose 0x6007 reacts to it quick-stops (3), which keeps QUICK STOP
ACTIVE. Then, per drive:

1. NMT reset communication, wait for the boot-up message (the drive is PRE-OPERATIONAL).
2. SDO: check 0x1000 is a CiA 402 device, 0x6076 (rated torque) equals the config and 0x608F
   (encoder resolution) gives the counts per turn the driver converts with; write 0x6072 (max
   torque, per-mille), 0x6060 (mode: 10 cyclic synchronous torque or 4 profile torque, confirmed
   through 0x6061), 0x1017 (heartbeat producer time), how the drive stops: 0x605A (quick stop
   option, 6: stop, then hold in QUICK STOP ACTIVE) and 0x605E (fault reaction, 2: quick stop
   ramp), each read back, and what it does without us: 0x6007 (abort connection option, 3 =
   quick stop, so a hold) and 0x1016 sub 1 (consume the master's heartbeat: our node id,
   ``heartbeat_timeout`` in ms).
3. PDO mapping over SDO (``canopen`` PdoMap.save) as the EDS (or a DCF) lays it out: the
   package's config/fha_c.eds maps RPDO1 = controlword + target torque, TPDO1 = statusword +
   torque actual, TPDO2 = position + velocity actual, all synchronous (transmission type 1:
   applied / sampled at every SYNC). The code names the objects, never their place or type: a
   mapping without one of them is refused at start-up, and every value is encoded by its
   object's data type in the EDS.
4. NMT start (OPERATIONAL), then the CiA 402 state machine over SDO to OPERATION ENABLED
   (shutdown, switch on, enable operation; fault reset first if the drive is in FAULT),
   using the library's transition table (canopen.profiles.p402.State402); adopting a hold, the
   quick stop command instead.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection, Sequence

import can
import canopen
from canopen.profiles.p402 import State402
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from . import cia402 as cia
from . import units
from .adoption import DRIVING, UNCONFIRMED, DriveLook, Found, canopen_found
from .canbus import open_bus
from .canopen_config import COMMAND_OBJECTS, FEEDBACK_FIELDS, CanopenConfig, CanopenError, DriveRecord
from .canopen_cycle import CyclicExchange
from .canopen_monitor import ErrorFrameListener, Monitor
from .cia402 import OPERATION_ENABLED, state_of

SYNC_COB = 0x080
RPDO_COBS = (0x200, 0x300, 0x400, 0x500)  # + node id: RPDO1-4, CiA 301's predefined connection set
# s: how long drives told to quick stop at start-up may take to show QUICK STOP ACTIVE (CiA 402's
# transition 11 is immediate; the ramp runs inside the state): SDO round trips on a loaded machine
QUICK_STOP_WAIT_S = 1.0


def next_controlword(state: str) -> int | None:
    """Controlword for the next step from ``state`` toward OPERATION ENABLED (None: there)."""
    if state == OPERATION_ENABLED:
        return None
    if state == "FAULT":
        return State402.CW_SWITCH_ON_DISABLED  # fault reset (bit 7 rising edge)
    nxt = State402.next_state_indirect(state)
    return State402.TRANSITIONTABLE.get((state, nxt))


class Commissioning:
    """Brings the drives up (or adopts their hold), and enables them again after a fault or a hold."""

    def __init__(self, cfg: CanopenConfig, network: canopen.Network, drives: list[DriveRecord],
                 lock: threading.Lock, clock: Callable[[], float], exchange: CyclicExchange,
                 monitor: Monitor) -> None:
        self.cfg = cfg
        self.network = network
        self.drives = drives
        self.lock = lock
        self.clock = clock
        self.exchange = exchange
        self.monitor = monitor

    def start(self, open_the_bus: bool) -> Found:
        """The bus checked, the drives looked at, configured and enabled (or told to hold on): what was
        found. ``open_the_bus``: open it from the config (else it was given)."""
        cfg = self.cfg
        watch = MasterWatch(cfg.master_node_id, cfg.node_ids)
        self.network.listeners += [ErrorFrameListener(self.monitor), watch]
        if open_the_bus:
            self.network.bus = open_bus(cfg.interface, cfg.channel, cfg.bitrate)
        self.network.connect()
        time.sleep(cfg.bus_check_s)  # listening: the notifier thread fills ``watch``
        watch.active = False
        if watch.heard:
            raise CanopenError(f"CAN bus {cfg.interface} {cfg.channel!r} is in use by another master: heard "
                               + ", ".join(watch.heard) + f" within {cfg.bus_check_s:g} s; refusing to start (one "
                               "master per bus: stop the other driver first)")
        for node_id, rated in zip(cfg.node_ids, cfg.rated_torque_nm, strict=True):
            node = canopen.RemoteNode(node_id, cfg.eds)
            self.network.add_node(node)
            self.drives.append(DriveRecord(node, rated))
        looks = [self.look(d, d.node.id in watch.drives) for d in self.drives]
        found = canopen_found(looks)
        if found.verdict == DRIVING:
            found = self.stop_driving(found, looks, watch.drives)
        for i, d in enumerate(self.drives):
            self.bring_up(i, d, hold=found.adopt)
        if found.adopt:
            left = [f"node {d.node.id} {state_of(d.statusword)}" for d in self.drives
                    if state_of(d.statusword) != "QUICK STOP ACTIVE"]
            if left:  # it let go while being configured: not a hold to adopt any more
                found = Found(UNCONFIRMED, f"{found.text}; then, configured: " + "; ".join(left))
                self.release()
        return found

    def stop_driving(self, found: Found, looks: Sequence[DriveLook], heard: Collection[int]) -> Found:
        """Drives found applying a gone master's torque (``adoption.DRIVING``): each ``looks`` shows in
        OPERATION ENABLED told to quick stop (CiA 402 transition 11: its own ramp, then, with 0x605A 5-8 as the
        gone master wrote it, its hold), then all looked at again within ``QUICK_STOP_WAIT_S``: the verdict on
        what they do then."""
        for d, seen in zip(self.drives, looks, strict=True):
            if seen.statusword is not None and state_of(seen.statusword) == OPERATION_ENABLED:
                d.node.sdo[cia.CONTROLWORD].raw = State402.CW_QUICK_STOP
        deadline = self.clock() + QUICK_STOP_WAIT_S
        while True:
            again = canopen_found([self.look(d, d.node.id in heard) for d in self.drives])
            if again.verdict != DRIVING or self.clock() >= deadline:
                break
            time.sleep(0.02)
        return Found(again.verdict, f"found {found.text}; told to quick stop: {again.text}")

    def look(self, d: DriveRecord, heard: bool) -> DriveLook:
        """Drive ``d`` as it is, before we send it anything: its statusword and quick stop option (SDO), if
        its heartbeat was heard (a drive that sends none is not under a master's configuration)."""
        if not heard:
            return DriveLook(d.node.id, None, heard=False)
        try:
            sw = int(d.node.sdo[cia.STATUSWORD].raw)
        except (SdoCommunicationError, SdoAbortedError):
            return DriveLook(d.node.id, None)
        try:
            option = int(d.node.sdo[cia.QUICK_STOP_OPTION].raw)
        except (SdoCommunicationError, SdoAbortedError):
            option = None
        return DriveLook(d.node.id, sw, option)

    def release(self) -> None:
        """Let go of the drives' hold found at start-up: each through SWITCH ON DISABLED to OPERATION ENABLED,
        target torque 0 (torque off), as the usual start-up leaves them."""
        self.exchange.holding = False
        for i in range(len(self.drives)):
            self.enable(i)

    def bring_up(self, i: int, d: DriveRecord, hold: bool = False) -> None:
        cfg, node = self.cfg, d.node
        # callbacks first: the boot-up may come back before a wait would start (a race in
        # NmtMaster.wait_for_bootup on a fast bus)
        node.nmt.add_heartbeat_callback(lambda s, d=d: self.monitor.on_heartbeat(d, s))
        node.emcy.add_callback(lambda e, d=d: self.monitor.on_emcy(d, e))
        d.booted.clear()
        node.nmt.state = "RESET COMMUNICATION"
        if not d.booted.wait(cfg.boot_timeout):
            raise CanopenError(f"node {node.id}: no boot-up within {cfg.boot_timeout:g} s")
        device_type = node.sdo[cia.DEVICE_TYPE].raw
        if device_type & 0xFFFF != cia.DEVICE_PROFILE:
            raise CanopenError(f"node {node.id}: device type 0x{device_type:08X} is not CiA 402")
        rated = node.sdo[cia.RATED_TORQUE].raw
        if rated != units.rated_mnm(d.rated):
            raise CanopenError(f"node {node.id}: rated torque 0x6076 = {rated} mN m, config says "
                               f"{units.rated_mnm(d.rated)} mN m: commission the drive (docs/pool.md)")
        increments, turns = (int(node.sdo[cia.ENCODER_RESOLUTION][k].raw) for k in (1, 2))
        if turns <= 0 or increments != units.COUNTS_PER_REV * turns:
            raise CanopenError(f"node {node.id}: position encoder resolution 0x608F = {increments} increments per "
                               f"{turns} revolution(s), the driver converts with {units.COUNTS_PER_REV} counts per "
                               "output turn (uwarm_driver.units): commission the drive (docs/pool.md)")
        node.sdo[cia.MAX_TORQUE].raw = units.nm_to_permille(cfg.max_torque_nm[i], d.rated)
        self.write_checked(d, cia.MODES_OF_OPERATION, cia.TORQUE_MODES[cfg.mode], "mode of operation",
                           readback=cia.MODES_DISPLAY)
        # How it stops, read back: a drive that keeps its own value would drop the arm at a stop.
        self.write_checked(d, cia.QUICK_STOP_OPTION, cfg.quick_stop_option, "quick stop option code")
        self.write_checked(d, cia.FAULT_REACTION, cfg.fault_reaction, "fault reaction option code")
        node.sdo[cia.PRODUCER_HEARTBEAT].raw = cfg.heartbeat_ms
        # Without us the drive stops by itself: the action first, then the watch that triggers it
        # (it starts with our first heartbeat, sent by the first cycle).
        node.sdo[cia.ABORT_CONNECTION].raw = cfg.abort_connection
        node.sdo[cia.CONSUMER_HEARTBEAT][1].raw = cia.consumer_heartbeat_entry(cfg.master_node_id,
                                                                               cfg.consumer_heartbeat_ms)
        self.map_pdos(d)
        node.nmt.state = "OPERATIONAL"
        with self.lock:  # grace: the first heartbeat in OPERATIONAL is one heartbeat time away
            d.heartbeat_time, d.heartbeat_state = self.clock(), None
        if hold:
            self.keep_hold(d)
        else:
            self.enable(i)

    def keep_hold(self, d: DriveRecord) -> None:
        """Adopting a hold: drive ``d`` told to go on holding (the quick stop command, over SDO and in the cyclic
        RPDO, target torque 0: an arming's enable operation must not find a dead master's last target)."""
        d.command[cia.TARGET_TORQUE].raw = 0
        d.node.sdo[cia.TARGET_TORQUE].raw = 0
        d.write_controlword(State402.CW_QUICK_STOP)
        d.statusword = d.node.sdo[cia.STATUSWORD].raw
        self.exchange.hold_now()

    def map_pdos(self, d: DriveRecord) -> None:
        """The EDS's PDO layout, written to the drive over SDO (the library's PdoMap.save); the
        objects the driver needs must be in it: refused with what is missing, else."""
        node = d.node
        node.rpdo.read(from_od=True)
        node.tpdo.read(from_od=True)
        rpdos = [m for m in node.rpdo.map.values() if m.enabled]
        commands = [m for m in rpdos if all(any(v.index == i for v in m) for i in COMMAND_OBJECTS)]
        tpdos = {n: m for n, m in node.tpdo.map.items() if m.enabled}
        mapped = {v.index for m in tpdos.values() for v in m}
        missing = [f"0x{i:04X}" for i in FEEDBACK_FIELDS if i not in mapped]
        if not commands or missing:
            raise CanopenError(f"node {node.id}: the EDS's PDO mapping ({self.cfg.eds}) lacks "
                               + (f"TPDO object(s) {missing}" if missing else "an RPDO with controlword and "
                                  "target torque"))
        node.rpdo.save()
        node.tpdo.save()
        d.command, d.tpdos = commands[0], tuple(tpdos)
        for n, m in tpdos.items():
            m.add_callback(lambda m, d=d, n=n: self.exchange.on_tpdo(d, n, m))

    def write_checked(self, d: DriveRecord, index: int, value: int, name: str, readback: int | None = None) -> None:
        """Write ``index`` over SDO and read it back (or ``readback``, its display object): refused unless equal."""
        d.node.sdo[index].raw = value
        got = int(d.node.sdo[readback if readback is not None else index].raw)
        if got != value:
            where = f"0x{readback:04X}" if readback is not None else "read back"
            raise CanopenError(f"node {d.node.id}: {name} 0x{index:04X} written {value}, {where} says {got}: the "
                               "drive does not take it; refusing to run it")

    def enable(self, i: int) -> str:
        """Step drive i to OPERATION ENABLED over SDO (fault reset first if faulted)."""
        d = self.drives[i]
        node = d.node
        t_end = self.clock() + self.cfg.state_timeout
        # Target torque 0 first: a drive keeps its last target through a stop, and would apply a dead
        # master's last command the moment it is enabled again (a restarted driver).
        d.command[cia.TARGET_TORQUE].raw = 0
        node.sdo[cia.TARGET_TORQUE].raw = 0
        state = state_of(node.sdo[cia.STATUSWORD].raw)
        while state != OPERATION_ENABLED:
            cw = next_controlword(state)
            if cw is None or self.clock() > t_end:
                raise CanopenError(f"node {node.id}: stuck in {state} on the way to {OPERATION_ENABLED}")
            if state == "FAULT":
                d.write_controlword(0x0000)  # bit 7 low first: the reset is an edge
            d.write_controlword(cw)
            state = state_of(node.sdo[cia.STATUSWORD].raw)
        d.statusword = node.sdo[cia.STATUSWORD].raw
        d.error_code, d.error_text = 0, ""
        d.stopped_itself = False
        return state


class MasterWatch(can.Listener):
    """What start-up hears on the bus that only a master sends (to our drives, or as our node id), and which
    of our drives it hears (their heartbeats: node id -> NMT state)."""

    def __init__(self, master_node_id: int, node_ids: Sequence[int]) -> None:
        self.active = True
        self.heard: list[str] = []
        self.drives: dict[int, int] = {}
        self._drive_cobs = {cia.HEARTBEAT_COB + n: n for n in node_ids}
        self._names = {SYNC_COB: "SYNC (0x080)", cia.HEARTBEAT_COB + master_node_id:
                       f"the heartbeat of master node {master_node_id} (0x{cia.HEARTBEAT_COB + master_node_id:03X})"}
        self._names.update({base + n: f"an RPDO to node {n} (0x{base + n:03X})" for base in RPDO_COBS
                            for n in node_ids})

    def on_message_received(self, msg: can.Message) -> None:
        if not self.active or msg.is_error_frame:
            return
        cid = msg.arbitration_id
        if cid in self._drive_cobs and msg.data:
            self.drives[self._drive_cobs[cid]] = msg.data[0]
        name = "an NMT command (0x000)" if cid == 0 else self._names.get(cid)
        if name is not None and name not in self.heard:
            self.heard.append(name)
