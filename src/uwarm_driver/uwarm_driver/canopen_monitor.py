"""The CANopen transport's monitoring, and the heartbeat both ways.

Monitoring (``Monitor.poll``) turns into faults: EMCY (code + text), the statusword's fault bit,
a drive heartbeat older than ``heartbeat_timeout`` or not OPERATIONAL, missing TPDOs, bus-off (bus
state, error frame, or a send that fails) and error-passive (a warning). A drive in QUICK STOP
ACTIVE that the driver did not stop (it lost the master's heartbeat) is a fault as well. The EMCY,
heartbeat and error-frame callbacks run on the notifier thread, under the transport's lock.

The master's heartbeat (``MasterHeartbeat``) goes every ``master_heartbeat_ms``, state OPERATIONAL,
and is sent from the cycle (uwarm_driver.canopen_cycle), not from a timer thread of its own, so it
stops when the control loop stops, not only when the process dies: a driver that is killed,
crashes, hangs or loses its cable goes silent, and each drive quick-stops on its own after its
consumer time (0x1016, the same ``heartbeat_timeout``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Protocol

import can
import canopen
from canopen.emcy import EmcyError

from . import cia402 as cia
from .canopen_config import CanopenConfig, DriveRecord
from .cia402 import OPERATION_ENABLED, state_of
from .transport import Event

# python-can / SocketCAN error frame bits (linux/can/error.h): id CAN_ERR_BUSOFF, data[1] controller
CAN_ERR_BUSOFF = 0x40
CAN_ERR_CRTL = 0x04
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # rx | tx error passive
SELF_STOP_CYCLES = 2  # a TPDO may show the QUICK STOP ACTIVE we asked for this many cycles after we asked

# EMCY codes the FHA drive (or any CiA 402 drive) may send; CiA 301/402 classes as fallback
EMCY_TEXT = {0x2310: "continuous over-current", 0x3210: "DC link over-voltage", 0x3220: "DC link under-voltage",
             0x4210: "excess temperature device", 0x7305: "encoder (incremental sensor 1) fault",
             cia.EMCY_HEARTBEAT: "heartbeat/life guard error", 0x8140: "recovered from bus off",
             0x8611: "following error", 0x8612: "reference limit", 0xFF00: "device specific"}


def emcy_text(code: int) -> str:
    if code in EMCY_TEXT:
        return EMCY_TEXT[code]
    return EmcyError(code, 0, b"", 0.0).get_desc() or "unknown"


class MasterHeartbeat:
    """Our heartbeat, sent by the cycle when due."""

    def __init__(self, cfg: CanopenConfig, network: canopen.Network) -> None:
        self.cfg = cfg
        self.network = network
        self.sent = -1e9  # when our last heartbeat went out

    def send_if_due(self, now: float) -> None:
        # half a period early is on time: at 100 ms and 20 Hz, every second cycle
        if now - self.sent >= self.cfg.master_heartbeat_ms / 1000.0 - 0.5 * self.cfg.period:
            self.network.send_message(cia.HEARTBEAT_COB + self.cfg.master_node_id, [cia.NMT_OPERATIONAL])
            self.sent = now


class CycleView(Protocol):
    """What monitoring needs of the cyclic exchange (uwarm_driver.canopen_cycle.CyclicExchange)."""

    cycles: int       # SYNCs sent
    hold_cycle: int   # the last cycle that asked the drives to hold
    sync_times: Sequence[float]


class Monitor:
    """The drives' and the bus's health: events from the callbacks and from timeouts."""

    def __init__(self, cfg: CanopenConfig, drives: list[DriveRecord], lock: threading.Lock,
                 clock: Callable[[], float], network: canopen.Network) -> None:
        self.cfg = cfg
        self.drives = drives
        self.lock = lock
        self.clock = clock
        self.network = network
        self.events: list[Event] = []
        self.bus_error: str | None = None
        self.error_passive = False

    # ---- callbacks (notifier thread) ------------------------------------------------------------
    def on_emcy(self, d: DriveRecord, e: EmcyError) -> None:
        with self.lock:
            if e.code & 0xFF00 == 0:
                return  # error reset
            text = emcy_text(e.code)
            d.error_code, d.error_text = e.code, text
            d.stopped_itself = d.stopped_itself or e.code == cia.EMCY_HEARTBEAT  # its 0x6007 reaction to losing us
            self.events.append(Event("fault", f"joint{self.drives.index(d) + 1}", e.code, f"EMCY: {text}"))

    def on_heartbeat(self, d: DriveRecord, state: int) -> None:
        with self.lock:
            d.heartbeat_time = self.clock()
            d.heartbeat_state = state
        if state == 0:
            d.booted.set()

    def on_error_frame(self, msg: can.Message) -> None:
        with self.lock:
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self.bus_error = "bus-off (error frame)"
            elif msg.arbitration_id & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & CAN_ERR_CRTL_PASSIVE:
                self.error_passive = True

    def send_failed(self, exc: Exception) -> None:
        """A frame the cycle could not send: the bus is off, or gone."""
        with self.lock:
            self.bus_error = f"bus-off / send failed: {exc}"

    # ---- the control thread -----------------------------------------------------------------------
    def poll(self, started: bool, exchange: CycleView) -> list[Event]:
        """Faults and warnings since the last call, from callbacks and from timeouts; the drives' only once
        ``started`` (their start-up is still under way before)."""
        now = self.clock()
        with self.lock:
            events, self.events = self.events, []
            if self.bus_error:
                events.append(Event("fault", "can", 0x8140, self.bus_error))
            bus_state = getattr(self.network.bus, "state", can.BusState.ACTIVE) if self.network.bus else None
            if bus_state == can.BusState.ERROR:
                events.append(Event("fault", "can", 0x8140, "bus-off (controller state)"))
            if self.error_passive or bus_state == can.BusState.PASSIVE:
                events.append(Event("warning", "can", 0x8120, "error passive"))
            if not started:
                return events
            for i, d in enumerate(self.drives):
                events += self._drive_events(f"joint{i + 1}", d, now, exchange)
        return events

    def _drive_events(self, src: str, d: DriveRecord, now: float, exchange: CycleView) -> list[Event]:
        events = []
        if d.heartbeat_time is None or now - d.heartbeat_time > self.cfg.heartbeat_timeout:
            events.append(Event("fault", src, cia.EMCY_HEARTBEAT, f"heartbeat lost (node {d.node.id})"))
        elif d.heartbeat_state is not None and d.heartbeat_state != 5:
            events.append(Event("fault", src, cia.EMCY_HEARTBEAT, f"node {d.node.id} left OPERATIONAL "
                                f"(NMT state {d.heartbeat_state})"))
        state = state_of(d.statusword)
        if state in cia.FAULT_STATES:
            events.append(Event("fault", src, d.error_code, f"drive in FAULT: {d.error_text or 'no EMCY'}"))
        elif state == "QUICK STOP ACTIVE" and exchange.cycles - exchange.hold_cycle > SELF_STOP_CYCLES:
            d.stopped_itself = True  # not our hold: it lost us
            events.append(Event("fault", src, d.error_code or cia.EMCY_HEARTBEAT,
                                f"drive quick-stopped by itself: {d.error_text or 'no EMCY'}"))
        if exchange.cycles > self.cfg.feedback_timeout_periods:
            # A TPDO answers a SYNC: missing means a SYNC unanswered for too long, so a host
            # that stalled and sent no SYNC has not lost its drives.
            limit = self.cfg.feedback_timeout_periods * self.cfg.period
            stale = [n for n in d.tpdos if any(t > d.tpdo_time.get(n, -1e9) and now - t > limit
                                               for t in exchange.sync_times)]
            if stale:
                events.append(Event("fault", src, 0x8250, f"no TPDO{stale} from node {d.node.id}"))
        return events

    def faults_gone(self, source: str) -> bool:
        """Can the fault of ``source`` be cleared? (The drive no longer faulted, bus usable.)"""
        with self.lock:
            if source == "can":
                return self.bus_error is None
            i = int(source.removeprefix("joint")) - 1
            return state_of(self.drives[i].statusword) == OPERATION_ENABLED


class ErrorFrameListener(can.Listener):
    """The bus's error frames, to the monitor."""

    def __init__(self, monitor: Monitor) -> None:
        self.monitor = monitor

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.monitor.on_error_frame(msg)
