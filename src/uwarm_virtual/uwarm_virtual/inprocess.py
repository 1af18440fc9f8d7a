"""``transport: virtual_canopen``: the CiA 402 master and its virtual drives in driver_node's process.

python-can's ``virtual`` bus does not cross processes, so drives on it must live where the master
does: this transport is the CANopen one on a private virtual bus, with ``can_drives.VirtualCanArm``
started before it and stopped after it. driver_node finds it by name through the
``uwarm_driver.transports`` entry point this package declares, and never imports it: the rig's
path stays free of the simulator. Tests use it; the hil profile runs the drives in a process of
their own (virtual_hw_node on ``udp_multicast``) so the driver can be killed alone.

Its one extra service, ``/virtual_hw/inject_fault``: the last drive goes to FAULT with
``canopen.virtual_fault_code`` and sends the EMCY, as a real drive would.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from uwarm_driver.canopen_config import VIRTUAL_IFACE, CanopenConfig
from uwarm_driver.canopen_drive import CanopenTransport
from uwarm_driver.transport import DriveLimits, Service
from uwarm_sim.plant import warm_up

from .can_drives import VirtualCanArm
from .plant_clock import EventSink, log_event, virtual_plant
from .virtual_params import VIRTUAL

INJECT_FAULT = "/virtual_hw/inject_fault"


class VirtualCanopenTransport(CanopenTransport):
    name = "virtual_canopen"
    extra_params = (VIRTUAL,)

    def __init__(self, params: Mapping[str, Any], limits: DriveLimits, on_event: EventSink | None = None) -> None:
        cfg = CanopenConfig.from_params({**params, "canopen.interface": VIRTUAL_IFACE}, limits)
        cfg.channel = f"{cfg.channel}-{id(cfg)}"  # python-can's virtual bus is per process: make it private
        super().__init__(cfg)
        self.fault_code = VIRTUAL["canopen.virtual_fault_code"].read(params)
        plant, self.timing = virtual_plant(params, "canopen")
        warm_up(plant).start()
        self.arm = VirtualCanArm(plant, limits.period, cfg.node_ids, cfg.rated_torque_nm,
                                 interface=VIRTUAL_IFACE, channel=cfg.channel,
                                 hold_until_torque=VIRTUAL["virtual_hold_until_torque"].read(params),
                                 on_event=on_event or log_event,
                                 sample_lead_s=self.timing.sample_lead_s if self.timing else 0.0)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], limits: DriveLimits) -> VirtualCanopenTransport:
        from rclpy import logging as rclpy_logging
        from uwarm_ros.rosutil import event_sink

        # this transport runs inside driver_node: the drives' events go to its log
        return cls(params, limits, event_sink(rclpy_logging.get_logger("driver_node.virtual_hw")))

    def start(self) -> None:
        self.arm.start()
        super().start()

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.arm.stop()

    def services(self) -> dict[str, Service]:
        return {INJECT_FAULT: self.inject_fault}

    def inject_fault(self) -> tuple[bool, str]:
        drive = self.arm.drives[-1]
        drive.inject_fault(self.fault_code)
        return True, f"virtual drive {drive.node.id}: EMCY 0x{self.fault_code:04X} injected"

