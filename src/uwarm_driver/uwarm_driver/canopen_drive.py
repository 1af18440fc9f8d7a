"""CiA 402 drives over CANopen (python-can + the ``canopen`` library): the rig's CAN transport.

Start-up (``CanopenTransport.start``) first looks at the bus for ``bus_check_s``: a SYNC, an NMT
command, an RPDO to one of our drives or a heartbeat of our master node id means another master
runs these drives, and the start is refused, naming what was heard (one master per bus). Drives
that report OPERATIONAL with no master heard are a master that died (they quick-stopped on losing
its heartbeat): they are taken over by the reset below.

Before anything is sent that could end a hold, each drive heard in that time (its heartbeat) is
asked over SDO for its statusword (0x6041) and quick stop option (0x605A): drives that all hold the
arm (QUICK STOP ACTIVE, 0x605A 5-8) are adopted (``found``, uwarm_driver.adoption): the start-up
below runs but for step 4's enabling, the quick stop command (controlword 0x0002, target torque 0)
goes instead, over SDO and in the cyclic RPDO, and the drives hold on until an arming enables them
(CiA 402 transition 16) or ``release`` brings them up as usual. An NMT reset of communication does
not end a hold: it resets the communication objects (CiA 301), not the drive's power state machine
(CiA 402's, the application's); a drive whose 0x6007 reacts to it quick-stops (3), which keeps QUICK
STOP ACTIVE. Then, per drive:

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

Every period (``cycle``): RPDO1 per drive (controlword + per-mille torque), then SYNC, and
the master's heartbeat when due. Armed or disarmed, the controlword is enable operation (the
target torque zero unless armed); a hold is the quick stop command, target zero, and the drives
hold on their own loop until enable operation takes them back (CiA 402 transition 16). The
heartbeat goes every ``master_heartbeat_ms``, state OPERATIONAL. A drive that quick-stopped by
itself (it lost our heartbeat: its EMCY 0x8130, or QUICK STOP ACTIVE we did not ask for) is sent the
quick stop command, whatever the cycle asks, until a fault reset brings it up again: CiA 402 lets
enable operation end its hold (transition 16), and only an arming may. The heartbeat is sent
from the cycle, not from a timer thread of its own, so it stops when the control loop stops,
not only when the process dies: a driver that is killed, crashes, hangs or loses its cable
goes silent, and each drive quick-stops on its own after its consumer time. The drives
answer with their TPDOs, collected by callbacks on the notifier thread.

Monitoring (``poll``) turns into faults: EMCY (code + text), statusword fault bit, heartbeat
older than ``heartbeat_timeout`` or not OPERATIONAL, missing TPDOs, bus-off (bus state,
error frame, or a send that fails) and error-passive (warning). A drive in QUICK STOP ACTIVE
that the driver did not stop (it lost the master's heartbeat) is a fault as well.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import canopen
from canopen.emcy import EmcyError
from canopen.profiles.p402 import State402
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError
from uwarm_core.engagement import deadline_periods
from uwarm_core.paths import package_file

from . import cia402 as cia
from . import units
from .adoption import UNCONFIRMED, DriveLook, Found, canopen_found
from .canbus import UDP_MULTICAST, open_bus
from .cia402 import OPERATION_ENABLED, state_of
from .driver_params import CANOPEN
from .transport import DriveLimits, Event, JointReading, Transport

EDS = "config/fha_c.eds"  # in this package's share (uwarm_core.paths.package_file)
COMMAND_OBJECTS = (cia.CONTROLWORD, cia.TARGET_TORQUE)  # what the driver writes, in one RPDO
# what it reads, in any TPDO, into which field of a drive's record
FEEDBACK_FIELDS = {cia.STATUSWORD: "statusword", cia.TORQUE_ACTUAL: "torque_permille",
                   cia.POSITION_ACTUAL: "position", cia.VELOCITY_ACTUAL: "velocity"}
SYNC_COB = 0x080
RPDO_COBS = (0x200, 0x300, 0x400, 0x500)  # + node id: RPDO1-4, CiA 301's predefined connection set
VIRTUAL_BOOT_TIMEOUT_S = 30.0  # s: a virtual_hw_node coming up on a loaded 2-core machine (imports, plant compile)
# python-can / SocketCAN error frame bits (linux/can/error.h): id CAN_ERR_BUSOFF, data[1] controller
CAN_ERR_BUSOFF = 0x40
CAN_ERR_CRTL = 0x04
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # rx | tx error passive

# EMCY codes the FHA drive (or any CiA 402 drive) may send; CiA 301/402 classes as fallback
EMCY_TEXT = {0x2310: "continuous over-current", 0x3210: "DC link over-voltage", 0x3220: "DC link under-voltage",
             0x4210: "excess temperature device", 0x7305: "encoder (incremental sensor 1) fault",
             cia.EMCY_HEARTBEAT: "heartbeat/life guard error", 0x8140: "recovered from bus off",
             0x8611: "following error", 0x8612: "reference limit", 0xFF00: "device specific"}


def emcy_text(code: int) -> str:
    if code in EMCY_TEXT:
        return EMCY_TEXT[code]
    return EmcyError(code, 0, b"", 0.0).get_desc() or "unknown"


def next_controlword(state: str) -> int | None:
    """Controlword for the next step from ``state`` toward OPERATION ENABLED (None: there)."""
    if state == OPERATION_ENABLED:
        return None
    if state == "FAULT":
        return State402.CW_SWITCH_ON_DISABLED  # fault reset (bit 7 rising edge)
    nxt = State402.next_state_indirect(state)
    return State402.TRANSITIONTABLE.get((state, nxt))


@dataclass
class CanopenConfig:
    node_ids: tuple[int, ...]
    rated_torque_nm: tuple[float, ...]
    max_torque_nm: tuple[float, ...]
    interface: str = "virtual"
    channel: str = "uwarm"
    bitrate: int = 1_000_000
    eds: str = field(default_factory=lambda: str(package_file("uwarm_driver", EDS)))
    mode: str = "cst"
    period: float = 0.05
    heartbeat_ms: int = 100
    heartbeat_timeout: float = 0.35      # s: 3 heartbeats and a half; both ways (our consumer time, the drives')
    master_node_id: int = 127            # our heartbeat's node id (0x700 + id)
    master_heartbeat_ms: int = 100       # our heartbeat producer time
    abort_connection: int = cia.ABORT_QUICK_STOP  # 0x6007: the drives' own reaction to losing us
    quick_stop_option: int = cia.QUICK_STOP_HOLD  # 0x605A: a quick stop holds (QUICK STOP ACTIVE)
    fault_reaction: int = cia.FAULT_REACTION_QUICK_STOP  # 0x605E
    feedback_timeout_periods: float = 3.0
    bus_check_s: float = 0.25            # s: how long start-up listens for another master before taking the bus
    boot_timeout: float = 2.0
    state_timeout: float = 1.0

    @property
    def consumer_heartbeat_ms(self) -> int:
        """What each drive's 0x1016 gets: the same timeout the driver applies to the drives' heartbeats."""
        return round(self.heartbeat_timeout * 1000.0)


@dataclass
class _Drive:
    node: canopen.RemoteNode
    rated: float
    statusword: int = 0
    torque_permille: int = 0
    position: int = 0
    velocity: int = 0
    command: Any = None                  # the RPDO that carries controlword and target torque
    tpdos: tuple[int, ...] = ()          # the enabled TPDOs' numbers
    tpdo_time: dict[int, float] = field(default_factory=dict)
    heartbeat_time: float | None = None
    heartbeat_state: int | None = None
    emcy: list[tuple[int, str]] = field(default_factory=list)
    error_code: int = 0
    error_text: str = ""
    stopped_itself: bool = False         # quick-stopped on losing us: held until a fault reset (see cycle)
    booted: threading.Event = field(default_factory=threading.Event)


class CanopenError(RuntimeError):
    pass


class CanopenTransport(Transport):
    """The CAN side of the driver. ``bus`` may be given (tests); otherwise it comes from config."""

    name = "canopen"

    @staticmethod
    def config_from_params(p: Any, limits: DriveLimits) -> CanopenConfig:
        """driver_node's ``canopen.*`` keys (config/driver.yaml), checked."""
        c = {q.name.removeprefix("canopen."): q.read(p) for q in CANOPEN}
        cfg = CanopenConfig(
            node_ids=tuple(int(v) for v in c["node_ids"]), rated_torque_nm=limits.rated_torque_nm,
            max_torque_nm=limits.max_torque_nm, interface=c["interface"], channel=c["channel"], bitrate=c["bitrate"],
            mode=c["mode"], period=limits.period, heartbeat_ms=c["heartbeat_ms"],
            heartbeat_timeout=c["heartbeat_timeout_s"], master_node_id=c["master_node_id"],
            master_heartbeat_ms=c["master_heartbeat_ms"], abort_connection=c["abort_connection_option"],
            quick_stop_option=c["quick_stop_option"], fault_reaction=c["fault_reaction_option"],
            feedback_timeout_periods=deadline_periods(p), bus_check_s=c["bus_check_s"])
        if cfg.interface == UDP_MULTICAST:
            # The virtual drives are another process (virtual_hw_node), which may come up after us: wait
            # for their boot-up as long as a loaded machine may take to start a node, not a drive's 2 s.
            cfg.boot_timeout = max(cfg.boot_timeout, VIRTUAL_BOOT_TIMEOUT_S)
        return cfg

    @classmethod
    def from_params(cls, params: Any, limits: DriveLimits) -> CanopenTransport:
        return cls(cls.config_from_params(params, limits))

    def __init__(self, config: CanopenConfig, bus: can.BusABC | None = None, clock: Any = time.monotonic) -> None:
        if config.mode not in cia.TORQUE_MODES:
            raise ValueError(f"mode {config.mode!r}; allowed {sorted(cia.TORQUE_MODES)}")
        if config.master_node_id in config.node_ids:
            raise ValueError(f"master node id {config.master_node_id} is a drive's (node ids {list(config.node_ids)})")
        if config.consumer_heartbeat_ms <= config.master_heartbeat_ms:
            raise ValueError(f"the drives' consumer time {config.consumer_heartbeat_ms} ms must exceed the master's "
                             f"heartbeat time {config.master_heartbeat_ms} ms (CiA 301)")
        if config.abort_connection not in cia.ABORT_ACTIONS or config.abort_connection == cia.ABORT_NO_ACTION:
            raise ValueError(f"abort connection option {config.abort_connection}: the drives must stop without us "
                             f"(1 fault, 2 disable voltage, 3 quick stop)")
        if config.quick_stop_option not in cia.HOLDING_QUICK_STOPS:
            raise ValueError(f"quick stop option {config.quick_stop_option}: a stop must hold the arm (0x605A "
                             f"{cia.HOLDING_QUICK_STOPS[0]}-{cia.HOLDING_QUICK_STOPS[-1]}: stay in QUICK STOP ACTIVE)")
        if config.fault_reaction not in cia.FAULT_REACTIONS:
            raise ValueError(f"fault reaction option {config.fault_reaction}: 0x605E is one of {cia.FAULT_REACTIONS}")
        self.cfg = config
        self.clock = clock
        self._bus = bus
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # how long a stop waits for the notifier thread
        self.drives: list[_Drive] = []
        self._lock = threading.Lock()
        self._events: list[Event] = []
        self._bus_error: str | None = None
        self._error_passive = False
        self.started = False
        self.cycles = 0
        self.sync_times: collections.deque[float] = collections.deque(maxlen=64)  # recent SYNCs sent
        self.heartbeat_sent = -1e9  # when our last heartbeat went out
        self._quick_stop = False     # whether the last cycle asked the drives for a quick stop (a hold)
        self._hold_cycle = -1000     # the last cycle that did: a TPDO may show its QUICK STOP ACTIVE a cycle later
        self._cycle_start = 0.0      # when the last cycle began
        self._found: Found | None = None  # what start-up found the drives doing (uwarm_driver.adoption)

    @property
    def mode(self) -> str:
        return self.cfg.mode

    # ---- bring-up ------------------------------------------------------------------------------
    def start(self) -> None:
        cfg = self.cfg
        watch = _MasterWatch(cfg.master_node_id, cfg.node_ids)
        self.network.listeners += [_ErrorFrameListener(self), watch]
        if self._bus is None:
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
            self.drives.append(_Drive(node, rated))
        found = canopen_found([self._look(d, d.node.id in watch.drives) for d in self.drives])
        for i, d in enumerate(self.drives):
            self._bring_up(i, d, hold=found.adopt)
        if found.adopt:
            left = [f"node {d.node.id} {state_of(d.statusword)}" for d in self.drives
                    if state_of(d.statusword) != "QUICK STOP ACTIVE"]
            if left:  # it let go while being configured: not a hold to adopt any more
                found = Found(UNCONFIRMED, f"{found.text}; then, configured: " + "; ".join(left))
                self.release()
        self._found = found
        self.started = True

    def _look(self, d: _Drive, heard: bool) -> DriveLook:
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

    @property
    def found(self) -> Found | None:
        return self._found

    def release(self) -> None:
        """Let go of the drives' hold found at start-up: each through SWITCH ON DISABLED to OPERATION ENABLED,
        target torque 0 (torque off), as the usual start-up leaves them."""
        self._quick_stop = False
        for i in range(len(self.drives)):
            self.enable(i)

    def _bring_up(self, i: int, d: _Drive, hold: bool = False) -> None:
        cfg, node = self.cfg, d.node
        # callbacks first: the boot-up may come back before a wait would start (a race in
        # NmtMaster.wait_for_bootup on a fast bus)
        node.nmt.add_heartbeat_callback(lambda s, d=d: self._on_heartbeat(d, s))
        node.emcy.add_callback(lambda e, d=d: self._on_emcy(d, e))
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
        self._write_checked(d, cia.MODES_OF_OPERATION, cia.TORQUE_MODES[cfg.mode], "mode of operation",
                            readback=cia.MODES_DISPLAY)
        # How it stops, read back: a drive that keeps its own value would drop the arm at a stop.
        self._write_checked(d, cia.QUICK_STOP_OPTION, cfg.quick_stop_option, "quick stop option code")
        self._write_checked(d, cia.FAULT_REACTION, cfg.fault_reaction, "fault reaction option code")
        node.sdo[cia.PRODUCER_HEARTBEAT].raw = cfg.heartbeat_ms
        # Without us the drive stops by itself: the action first, then the watch that triggers it
        # (it starts with our first heartbeat, sent by the first cycle).
        node.sdo[cia.ABORT_CONNECTION].raw = cfg.abort_connection
        node.sdo[cia.CONSUMER_HEARTBEAT][1].raw = cia.consumer_heartbeat_entry(cfg.master_node_id,
                                                                               cfg.consumer_heartbeat_ms)
        self._map_pdos(d)
        node.nmt.state = "OPERATIONAL"
        with self._lock:  # grace: the first heartbeat in OPERATIONAL is one heartbeat time away
            d.heartbeat_time, d.heartbeat_state = self.clock(), None
        if hold:
            self._keep_hold(d)
        else:
            self.enable(i)

    def _keep_hold(self, d: _Drive) -> None:
        """Adopting a hold: drive ``d`` told to go on holding (the quick stop command, over SDO and in the cyclic
        RPDO, target torque 0: an arming's enable operation must not find a dead master's last target)."""
        d.command[cia.TARGET_TORQUE].raw = 0
        d.node.sdo[cia.TARGET_TORQUE].raw = 0
        self._write_controlword(d, State402.CW_QUICK_STOP)
        d.statusword = d.node.sdo[cia.STATUSWORD].raw
        self._quick_stop, self._hold_cycle = True, self.cycles  # our hold now: not a drive stopped by itself

    def _map_pdos(self, d: _Drive) -> None:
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
            m.add_callback(lambda m, d=d, n=n: self._on_tpdo(d, n, m))

    def _write_checked(self, d: _Drive, index: int, value: int, name: str, readback: int | None = None) -> None:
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
        # master's last command the moment it is enabled again (a restarted driver, found by test).
        d.command[cia.TARGET_TORQUE].raw = 0
        node.sdo[cia.TARGET_TORQUE].raw = 0
        state = state_of(node.sdo[cia.STATUSWORD].raw)
        while state != OPERATION_ENABLED:
            cw = next_controlword(state)
            if cw is None or self.clock() > t_end:
                raise CanopenError(f"node {node.id}: stuck in {state} on the way to {OPERATION_ENABLED}")
            if state == "FAULT":
                self._write_controlword(d, 0x0000)  # bit 7 low first: the reset is an edge
            self._write_controlword(d, cw)
            state = state_of(node.sdo[cia.STATUSWORD].raw)
        d.statusword = node.sdo[cia.STATUSWORD].raw
        d.error_code, d.error_text = 0, ""
        d.stopped_itself = False
        return state

    def _write_controlword(self, d: _Drive, cw: int) -> None:
        d.command[cia.CONTROLWORD].raw = cw  # the cyclic RPDO must carry the same word, or SYNC undoes it
        d.node.sdo[cia.CONTROLWORD].raw = cw

    # ---- callbacks (notifier thread) ------------------------------------------------------------
    def _on_tpdo(self, d: _Drive, number: int, m: Any) -> None:
        with self._lock:
            for v in m:
                if (name := FEEDBACK_FIELDS.get(v.index)) is not None:
                    setattr(d, name, v.raw)
            d.tpdo_time[number] = self.clock()

    def _on_emcy(self, d: _Drive, e: EmcyError) -> None:
        with self._lock:
            if e.code & 0xFF00 == 0:
                return  # error reset
            text = emcy_text(e.code)
            d.error_code, d.error_text = e.code, text
            d.stopped_itself = d.stopped_itself or e.code == cia.EMCY_HEARTBEAT  # its 0x6007 reaction to losing us
            self._events.append(Event("fault", f"joint{self.drives.index(d) + 1}", e.code, f"EMCY: {text}"))

    def _on_heartbeat(self, d: _Drive, state: int) -> None:
        with self._lock:
            d.heartbeat_time = self.clock()
            d.heartbeat_state = state
        if state == 0:
            d.booted.set()

    def _on_error_frame(self, msg: can.Message) -> None:
        with self._lock:
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self._bus_error = "bus-off (error frame)"
            elif msg.arbitration_id & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & CAN_ERR_CRTL_PASSIVE:
                self._error_passive = True

    # ---- cyclic -------------------------------------------------------------------------------
    def cycle(self, torque_nm: Sequence[float], enable: bool, hold: bool = False) -> None:
        """The command RPDO to every drive (controlword + torque), SYNC, our heartbeat when due. The
        drives stay OPERATION ENABLED: without ``enable`` their target is zero; ``hold``: the quick
        stop command, target zero, the drives holding. Send failures become bus faults."""
        self._quick_stop = hold
        if hold:
            self._hold_cycle = self.cycles
        self._cycle_start = self.clock()  # the answers to this SYNC come after it (await_feedback)
        try:
            for d, tau in zip(self.drives, torque_nm, strict=True):
                r = d.command
                stop = hold or d.stopped_itself
                r[cia.CONTROLWORD].raw = State402.CW_QUICK_STOP if stop else State402.CW_OPERATION_ENABLED
                r[cia.TARGET_TORQUE].raw = units.nm_to_permille(tau if enable and not stop else 0.0, d.rated)
                r.transmit()
            self.network.sync.transmit()
            now = self.clock()
            self.cycles += 1
            self.sync_times.append(now)
            # half a period early is on time: at 100 ms and 20 Hz, every second cycle
            if now - self.heartbeat_sent >= self.cfg.master_heartbeat_ms / 1000.0 - 0.5 * self.cfg.period:
                self.network.send_message(cia.HEARTBEAT_COB + self.cfg.master_node_id, [cia.NMT_OPERATIONAL])
                self.heartbeat_sent = now
        except (can.CanError, RuntimeError, OSError) as exc:
            with self._lock:
                self._bus_error = f"bus-off / send failed: {exc}"

    def await_feedback(self, timeout_s: float) -> None:
        """Until every drive's TPDOs answered the last SYNC (their callbacks run on the notifier thread,
        and may have come already)."""
        start = self._cycle_start
        t_end = self.clock() + timeout_s
        while self.clock() < t_end:
            with self._lock:
                if all(min(d.tpdo_time.values(), default=0.0) >= start for d in self.drives):
                    return
            time.sleep(0.001)

    @property
    def has_feedback(self) -> bool:
        with self._lock:
            return bool(self.drives) and all(len(d.tpdo_time) == len(d.tpdos) for d in self.drives)

    def health(self) -> dict[str, Any]:
        return {"syncs_sent": self.cycles}

    def readings(self) -> list[JointReading]:
        with self._lock:
            return [JointReading(units.counts_to_rad(d.position), units.velocity_to_rad_s(d.velocity),
                                 units.permille_to_nm(d.torque_permille, d.rated), d.statusword,
                                 state_of(d.statusword), d.error_code, d.error_text) for d in self.drives]

    def poll(self) -> list[Event]:
        """Faults and warnings since the last call, from callbacks and from timeouts."""
        now = self.clock()
        with self._lock:
            events, self._events = self._events, []
            if self._bus_error:
                events.append(Event("fault", "can", 0x8140, self._bus_error))
            bus_state = getattr(self.network.bus, "state", can.BusState.ACTIVE) if self.network.bus else None
            if bus_state == can.BusState.ERROR:
                events.append(Event("fault", "can", 0x8140, "bus-off (controller state)"))
            if self._error_passive or bus_state == can.BusState.PASSIVE:
                events.append(Event("warning", "can", 0x8120, "error passive"))
            if not self.started:
                return events
            for i, d in enumerate(self.drives):
                src = f"joint{i + 1}"
                if d.heartbeat_time is None or now - d.heartbeat_time > self.cfg.heartbeat_timeout:
                    events.append(Event("fault", src, cia.EMCY_HEARTBEAT, f"heartbeat lost (node {d.node.id})"))
                elif d.heartbeat_state is not None and d.heartbeat_state != 5:
                    events.append(Event("fault", src, cia.EMCY_HEARTBEAT, f"node {d.node.id} left OPERATIONAL "
                                        f"(NMT state {d.heartbeat_state})"))
                state = state_of(d.statusword)
                if state in ("FAULT", "FAULT REACTION ACTIVE"):
                    events.append(Event("fault", src, d.error_code, f"drive in FAULT: {d.error_text or 'no EMCY'}"))
                elif state == "QUICK STOP ACTIVE" and self.cycles - self._hold_cycle > 2:  # by itself: it lost us
                    d.stopped_itself = True
                    events.append(Event("fault", src, d.error_code or cia.EMCY_HEARTBEAT,
                                        f"drive quick-stopped by itself: {d.error_text or 'no EMCY'}"))
                if self.cycles > self.cfg.feedback_timeout_periods:
                    # A TPDO answers a SYNC: missing means a SYNC unanswered for too long, so a host
                    # that stalled and sent no SYNC has not lost its drives.
                    limit = self.cfg.feedback_timeout_periods * self.cfg.period
                    stale = [n for n in d.tpdos if any(t > d.tpdo_time.get(n, -1e9) and now - t > limit
                                                      for t in self.sync_times)]
                    if stale:
                        events.append(Event("fault", src, 0x8250, f"no TPDO{stale} from node {d.node.id}"))
        return events

    def faults_gone(self, source: str) -> bool:
        """Can the fault of ``source`` be cleared? (The drive no longer faulted, bus usable.)"""
        with self._lock:
            if source == "can":
                return self._bus_error is None
            i = int(source.removeprefix("joint")) - 1
            return state_of(self.drives[i].statusword) == OPERATION_ENABLED

    def reset_faults(self) -> None:
        """Fault reset + re-enable every faulted drive (the arm stays disarmed); a drive holding the arm for us
        (our quick stop) holds on."""
        for i, d in enumerate(self.drives):
            state = state_of(d.statusword)
            if state != OPERATION_ENABLED and not (self._quick_stop and state == "QUICK STOP ACTIVE"
                                                   and not d.stopped_itself):
                self.enable(i)

    def close(self) -> None:
        """Leave the drives in a defined state. Holding: as they are, in QUICK STOP ACTIVE holding the arm,
        still watching our heartbeat (they see us gone, and stay stopped). Else: a zero-torque frame,
        then disable voltage, our heartbeat no longer watched, and NMT PRE-OPERATIONAL (no PDO can
        enable them): disabled until a master starts them again."""
        try:
            if self.started and not self._quick_stop:
                with contextlib.suppress(Exception):  # best effort on the way out: the bus may be gone
                    self.cycle([0.0] * len(self.drives), enable=False)
                for d in self.drives:
                    with contextlib.suppress(Exception):
                        self._write_controlword(d, State402.CW_DISABLE_VOLTAGE)
                        d.node.sdo[cia.CONSUMER_HEARTBEAT][1].raw = 0
                        d.node.nmt.state = "PRE-OPERATIONAL"
        finally:
            self.network.disconnect()

    @property
    def holding(self) -> bool:
        """The last cycle asked the drives to hold."""
        return self._quick_stop


class _MasterWatch(can.Listener):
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


class _ErrorFrameListener(can.Listener):
    def __init__(self, transport: CanopenTransport) -> None:
        self.transport = transport

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.transport._on_error_frame(msg)
