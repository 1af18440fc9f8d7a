"""CiA 402 drives over CANopen (python-can + the ``canopen`` library): the rig's CAN transport.

``CanopenTransport`` is the driver's ``Transport`` on a CAN bus, composed of its three jobs, each
in a module of its own:

- start-up and commissioning (uwarm_driver.canopen_startup): one master per bus, the look at the
  drives before anything could end a hold (an adopted hold: uwarm_driver.adoption), each drive's
  configuration over SDO, the EDS's PDO mapping, the CiA 402 state machine to OPERATION ENABLED;
- the cyclic exchange (uwarm_driver.canopen_cycle): each period's RPDOs, SYNC and heartbeat, and
  the TPDOs that answer them;
- monitoring and the heartbeat (uwarm_driver.canopen_monitor): EMCY, heartbeats both ways,
  missing TPDOs, bus-off, a drive that stopped by itself.

What they share (the configuration, each drive's record, one lock between the notifier thread and
the control thread) is uwarm_driver.canopen_config.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Sequence
from typing import Any

import can
import canopen
from canopen.profiles.p402 import State402

from . import cia402 as cia
from .adoption import Found
from .canopen_config import CanopenConfig, DriveRecord
from .canopen_cycle import CyclicExchange
from .canopen_monitor import MasterHeartbeat, Monitor
from .canopen_startup import Commissioning
from .cia402 import OPERATION_ENABLED, state_of
from .transport import DriveLimits, Event, JointReading, Transport


class CanopenTransport(Transport):
    """The CAN side of the driver. ``bus`` may be given (tests); otherwise it comes from config."""

    name = "canopen"

    @classmethod
    def from_params(cls, params: Any, limits: DriveLimits) -> CanopenTransport:
        return cls(CanopenConfig.from_params(params, limits))

    def __init__(self, config: CanopenConfig, bus: can.BusABC | None = None, clock: Any = time.monotonic) -> None:
        config.check()
        self.cfg = config
        self.clock = clock
        self.bus_given = bus is not None
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # how long a stop waits for the notifier thread
        self.drives: list[DriveRecord] = []
        lock = threading.Lock()
        self.monitor = Monitor(config, self.drives, lock, clock, self.network)
        self.exchange = CyclicExchange(self.drives, lock, clock, self.network, MasterHeartbeat(config, self.network),
                                       on_send_failed=self.monitor.send_failed)
        self.startup = Commissioning(config, self.network, self.drives, lock, clock, self.exchange, self.monitor)
        self.started = False
        self._found: Found | None = None  # what start-up found the drives doing (uwarm_driver.adoption)

    @property
    def mode(self) -> str:
        return self.cfg.mode

    # ---- start-up (uwarm_driver.canopen_startup) --------------------------------------------------------
    def start(self) -> None:
        self._found = self.startup.start(open_the_bus=not self.bus_given)
        self.started = True

    @property
    def found(self) -> Found | None:
        return self._found

    def release(self) -> None:
        self.startup.release()

    def reset_faults(self) -> None:
        """Fault reset + re-enable every faulted drive (the arm stays disarmed); a drive holding the arm for us
        (our quick stop) holds on."""
        for i, d in enumerate(self.drives):
            state = state_of(d.statusword)
            if state != OPERATION_ENABLED and not (self.holding and state == "QUICK STOP ACTIVE"
                                                   and not d.stopped_itself):
                self.startup.enable(i)

    # ---- the cyclic exchange (uwarm_driver.canopen_cycle) ----------------------------------------------
    def cycle(self, torque_nm: Sequence[float], enable: bool, hold: bool = False) -> None:
        self.exchange.cycle(torque_nm, enable, hold)

    def await_feedback(self, timeout_s: float) -> None:
        self.exchange.await_feedback(timeout_s)

    @property
    def has_feedback(self) -> bool:
        return self.exchange.has_feedback

    def readings(self) -> list[JointReading]:
        return self.exchange.readings()

    @property
    def holding(self) -> bool:
        """The last cycle asked the drives to hold."""
        return self.exchange.holding

    def health(self) -> dict[str, Any]:
        return {"syncs_sent": self.exchange.cycles}

    # ---- monitoring (uwarm_driver.canopen_monitor) -----------------------------------------------------
    def poll(self) -> list[Event]:
        return self.monitor.poll(self.started, self.exchange)

    def faults_gone(self, source: str) -> bool:
        return self.monitor.faults_gone(source)

    # ---- the end -----------------------------------------------------------------------------------------
    def close(self) -> None:
        """Leave the drives in a defined state. Holding: as they are, in QUICK STOP ACTIVE holding the arm,
        still watching our heartbeat (they see us gone, and stay stopped). Else: a zero-torque frame,
        then disable voltage, our heartbeat no longer watched, and NMT PRE-OPERATIONAL (no PDO can
        enable them): disabled until a master starts them again."""
        try:
            if self.started and not self.holding:
                with contextlib.suppress(Exception):  # best effort on the way out: the bus may be gone
                    self.cycle([0.0] * len(self.drives), enable=False)
                for d in self.drives:
                    with contextlib.suppress(Exception):
                        d.write_controlword(State402.CW_DISABLE_VOLTAGE)
                        d.node.sdo[cia.CONSUMER_HEARTBEAT][1].raw = 0
                        d.node.nmt.state = "PRE-OPERATIONAL"
        finally:
            self.network.disconnect()
