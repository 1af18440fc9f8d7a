"""The CANopen transport's cyclic exchange: each period's command, SYNC and heartbeat, and the answers.

Every period (``cycle``): RPDO1 per drive (controlword + per-mille torque), then SYNC, and the
master's heartbeat when due (uwarm_driver.canopen_monitor.MasterHeartbeat). Armed or disarmed,
the controlword is enable operation (the target torque zero unless armed); a hold is the quick
stop command, target zero, and the drives hold on their own loop until enable operation takes them
back (CiA 402 transition 16). A drive that quick-stopped by itself (it lost our heartbeat: its EMCY
0x8130, or QUICK STOP ACTIVE we did not ask for) is sent the quick stop command, whatever the cycle
asks, until a fault reset brings it up again: CiA 402 lets enable operation end its hold
(transition 16), and only an arming may. The drives answer with their TPDOs, collected by
``on_tpdo`` on the notifier thread.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import can
import canopen
from canopen.profiles.p402 import State402

from . import cia402 as cia
from . import units
from .canopen_config import FEEDBACK_FIELDS, DriveRecord
from .canopen_monitor import MasterHeartbeat
from .cia402 import state_of
from .transport import JointReading


class CyclicExchange:
    """One command and its answers per period, and whether the drives were last asked to hold."""

    def __init__(self, drives: list[DriveRecord], lock: threading.Lock, clock: Callable[[], float],
                 network: canopen.Network, heartbeat: MasterHeartbeat,
                 on_send_failed: Callable[[Exception], None]) -> None:
        self.drives = drives
        self.lock = lock
        self.clock = clock
        self.network = network
        self.heartbeat = heartbeat
        self.on_send_failed = on_send_failed
        self.cycles = 0
        self.sync_times: collections.deque[float] = collections.deque(maxlen=64)  # recent SYNCs sent
        self.holding = False      # whether the last cycle asked the drives for a quick stop (a hold)
        self.hold_cycle = -1000   # the last cycle that did: a TPDO may show its QUICK STOP ACTIVE a cycle later
        self.cycle_start = 0.0    # when the last cycle began

    def hold_now(self) -> None:
        """Start-up has told the drives to hold (an adopted hold): ours now, not a drive stopped by itself."""
        self.holding, self.hold_cycle = True, self.cycles

    def cycle(self, torque_nm: Sequence[float], enable: bool, hold: bool = False) -> None:
        """The command RPDO to every drive (controlword + torque), SYNC, our heartbeat when due. The
        drives stay OPERATION ENABLED: without ``enable`` their target is zero; ``hold``: the quick
        stop command, target zero, the drives holding. Send failures become bus faults."""
        self.holding = hold
        if hold:
            self.hold_cycle = self.cycles
        self.cycle_start = self.clock()  # the answers to this SYNC come after it (await_feedback)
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
            self.heartbeat.send_if_due(now)
        except (can.CanError, RuntimeError, OSError) as exc:
            self.on_send_failed(exc)

    def await_feedback(self, timeout_s: float) -> None:
        """Until every drive's TPDOs answered the last SYNC (their callbacks run on the notifier thread,
        and may have come already)."""
        start = self.cycle_start
        t_end = self.clock() + timeout_s
        while self.clock() < t_end:
            with self.lock:
                if all(min(d.tpdo_time.values(), default=0.0) >= start for d in self.drives):
                    return
            time.sleep(0.001)

    def on_tpdo(self, d: DriveRecord, number: int, m: Any) -> None:
        """A TPDO of drive ``d`` (notifier thread): its mapped objects into the record."""
        with self.lock:
            for v in m:
                if (name := FEEDBACK_FIELDS.get(v.index)) is not None:
                    setattr(d, name, v.raw)
            d.tpdo_time[number] = self.clock()

    @property
    def has_feedback(self) -> bool:
        with self.lock:
            return bool(self.drives) and all(len(d.tpdo_time) == len(d.tpdos) for d in self.drives)

    def readings(self) -> list[JointReading]:
        with self.lock:
            return [JointReading(units.counts_to_rad(d.position), units.velocity_to_rad_s(d.velocity),
                                 units.permille_to_nm(d.torque_permille, d.rated), d.statusword,
                                 state_of(d.statusword), d.error_code, d.error_text) for d in self.drives]
