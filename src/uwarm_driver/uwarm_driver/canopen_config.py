"""What the CANopen transport's three jobs share: its configuration, each drive's record, its error.

The jobs (uwarm_driver.canopen_drive composes them): start-up and commissioning
(uwarm_driver.canopen_startup), the cyclic exchange (uwarm_driver.canopen_cycle), monitoring and the
heartbeat (uwarm_driver.canopen_monitor). A drive's record is written by the notifier thread's
callbacks and read by the control thread, under the transport's one lock.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import canopen
from uwarm_core.engagement import deadline_periods
from uwarm_core.paths import package_file

from . import cia402 as cia
from .canbus import UDP_MULTICAST
from .driver_params import CANOPEN
from .transport import DriveLimits

EDS = "config/fha_c.eds"  # in this package's share (uwarm_core.paths.package_file)
COMMAND_OBJECTS = (cia.CONTROLWORD, cia.TARGET_TORQUE)  # what the driver writes, in one RPDO
# what it reads, in any TPDO, into which field of a drive's record
FEEDBACK_FIELDS = {cia.STATUSWORD: "statusword", cia.TORQUE_ACTUAL: "torque_permille",
                   cia.POSITION_ACTUAL: "position", cia.VELOCITY_ACTUAL: "velocity"}
VIRTUAL_IFACE = "virtual"  # python-can's in-process bus: the in-process virtual drives'
VIRTUAL_BOOT_TIMEOUT_S = 30.0  # s: a virtual_hw_node coming up on a loaded 2-core machine (imports, plant compile)


class CanopenError(RuntimeError):
    pass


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

    @classmethod
    def from_params(cls, p: Any, limits: DriveLimits) -> CanopenConfig:
        """driver_node's ``canopen.*`` keys (config/driver.yaml), checked."""
        c = {q.name.removeprefix("canopen."): q.read(p) for q in CANOPEN}
        cfg = cls(
            node_ids=tuple(int(v) for v in c["node_ids"]), rated_torque_nm=limits.rated_torque_nm,
            max_torque_nm=limits.max_torque_nm, interface=c["interface"], channel=c["channel"], bitrate=c["bitrate"],
            mode=c["mode"], period=limits.period, heartbeat_ms=c["heartbeat_ms"],
            heartbeat_timeout=c["heartbeat_timeout_s"], master_node_id=c["master_node_id"],
            master_heartbeat_ms=c["master_heartbeat_ms"], abort_connection=c["abort_connection_option"],
            quick_stop_option=c["quick_stop_option"], fault_reaction=c["fault_reaction_option"],
            feedback_timeout_periods=deadline_periods(p), bus_check_s=c["bus_check_s"])
        if cfg.interface in (UDP_MULTICAST, VIRTUAL_IFACE):
            # The virtual drives are another process (virtual_hw_node), which may come up after us, or
            # threads of this one beside their plant's first compile: wait for their boot-up as long as a
            # loaded machine may take, not a drive's 2 s.
            cfg.boot_timeout = max(cfg.boot_timeout, VIRTUAL_BOOT_TIMEOUT_S)
        return cfg

    @property
    def consumer_heartbeat_ms(self) -> int:
        """What each drive's 0x1016 gets: the same timeout the driver applies to the drives' heartbeats."""
        return round(self.heartbeat_timeout * 1000.0)

    def check(self) -> None:
        """Refuse (ValueError) a configuration under which the drives would not stop safely without us."""
        if self.mode not in cia.TORQUE_MODES:
            raise ValueError(f"mode {self.mode!r}; allowed {sorted(cia.TORQUE_MODES)}")
        if self.master_node_id in self.node_ids:
            raise ValueError(f"master node id {self.master_node_id} is a drive's (node ids {list(self.node_ids)})")
        if self.consumer_heartbeat_ms <= self.master_heartbeat_ms:
            raise ValueError(f"the drives' consumer time {self.consumer_heartbeat_ms} ms must exceed the master's "
                             f"heartbeat time {self.master_heartbeat_ms} ms (CiA 301)")
        if self.abort_connection not in cia.ABORT_ACTIONS or self.abort_connection == cia.ABORT_NO_ACTION:
            raise ValueError(f"abort connection option {self.abort_connection}: the drives must stop without us "
                             f"(1 fault, 2 disable voltage, 3 quick stop)")
        if self.quick_stop_option not in cia.HOLDING_QUICK_STOPS:
            raise ValueError(f"quick stop option {self.quick_stop_option}: a stop must hold the arm (0x605A "
                             f"{cia.HOLDING_QUICK_STOPS[0]}-{cia.HOLDING_QUICK_STOPS[-1]}: stay in QUICK STOP ACTIVE)")
        if self.fault_reaction not in cia.FAULT_REACTIONS:
            raise ValueError(f"fault reaction option {self.fault_reaction}: 0x605E is one of {cia.FAULT_REACTIONS}")


@dataclass
class DriveRecord:
    """One drive: its node, and what the bus last said of it."""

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
    error_code: int = 0
    error_text: str = ""
    stopped_itself: bool = False         # quick-stopped on losing us: held until a fault reset (canopen_cycle)
    booted: threading.Event = field(default_factory=threading.Event)

    def write_controlword(self, cw: int) -> None:
        """Over SDO, and into the cyclic RPDO: the RPDO must carry the same word, or the next SYNC undoes it."""
        self.command[cia.CONTROLWORD].raw = cw
        self.node.sdo[cia.CONTROLWORD].raw = cw
