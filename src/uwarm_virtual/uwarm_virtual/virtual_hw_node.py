"""virtual_hw_node: the rig's hardware, minus the metal, as a process of its own (no topics of its own;
it reads ``/reference/state``: the scenario's disturbance runs from the trajectory's t = 0).

- ``transport: rs232``: the electronics box on a pty (``serial_box.VirtualSerialBox``),
  its link at ``rs232.port``, its watchdog ``rs232.watchdog_s``, the wire time of its frames at
  ``rs232.baudrate`` (the driver's; ``virtual_wire_time``, link_timing).
- ``transport: canopen`` with ``canopen.interface: udp_multicast``: the CiA 402 drives
  (``can_drives.VirtualCanArm``, ``canopen.node_ids``) on the bus ``canopen.channel`` names
  (``canbus``: a private, host-only bus per key), which driver_node joins from its process.
  So the driver can be killed alone and the drives, keeping their own time, react as the
  real ones would. With ``canopen.interface: virtual`` (python-can's in-process bus) the
  drives can only live in driver_node (``transport: virtual_canopen``, inprocess.py): this node idles.

One graph's hardware: before it starts, the node claims its endpoint on this host (the pty link, or
the bus key) with a lock of its own (``uwarm_core.host_locks``): a second virtual_hw_node given the
same one (another graph on this ROS domain, where the hil profiles derive both) is refused with
the holder named, and never re-points a link or joins a bus another graph's driver is using.

Both model their link's delay (``link_timing``: the log's first line says how much), run the
scenario's plant (``plant_clock.virtual_plant``) on its own clock and say in the log what a
test or an operator watches the hardware for: torque on / off, a watchdog's trip (with the
time since the master was last heard and the torque it took away), the arm at rest.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from rclpy.node import Node
from uwarm_core.config import ConfigError, control_rate_hz, period_s
from uwarm_core.engagement import REFERENCE_STATE_TOPIC, hold_timeout_s
from uwarm_core.host_locks import Claim, ResourceBusyError
from uwarm_core.paths import runtime_dir
from uwarm_driver.driver_params import CANOPEN, DRIVER_OWN, RS232
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
from uwarm_ros.params import declare_params
from uwarm_ros.rosutil import event_sink, make_node_options, run_node, stamp_to_ns
from uwarm_sim.disturbance import ScenarioClockDisturbance
from uwarm_sim.plant import warm_up

from uwarm_msgs.msg import ReferenceState

from .plant_clock import virtual_plant
from .virtual_params import VIRTUAL, VIRTUAL_HW_NODE, VIRTUAL_HW_OWN


def claim_endpoint(transport: str, link: str, channel: str) -> Claim:
    """This process's exclusive claim on the box's pty link or the virtual bus's key."""
    if transport == "rs232":
        return Claim(Path(link + ".lock"), f"the virtual RS232 box's link {link}")
    key = hashlib.sha256(channel.encode()).hexdigest()[:16]
    return Claim(runtime_dir() / f"can-{key}.lock", f"the virtual CAN bus {channel!r}")


class VirtualHwNode(Node):
    def __init__(self) -> None:
        super().__init__("virtual_hw_node", **make_node_options())
        p = declare_params(self, VIRTUAL_HW_NODE)
        self.hardware: object | None = None
        self.claim: Claim | None = None
        own = {q.name: q.read(p) for q in VIRTUAL_HW_OWN}
        transport, interface = own["transport"], own["canopen.interface"]
        if transport == "canopen" and interface == "virtual":
            # python-can's virtual bus is per process; a box here would only re-point the pty link
            # another run may be using.
            self.get_logger().info("transport canopen on the in-process virtual bus: the virtual drives run in "
                                   "driver_node; nothing here")
            return
        if transport == "rs232" and not own["rs232.port"]:
            raise ConfigError("config key 'rs232.port' is empty: give the box's pty link, one of this graph's own "
                              "(the hil profiles derive it from the ROS domain)")
        self.claim = claim_endpoint(transport, own["rs232.port"], own["canopen.channel"])
        plant, timing = virtual_plant(p, transport)
        # The scenario's disturbance runs on the trajectory's clock (its t = 0 on /reference/state), as
        # the realtime sim's does, not from the arm's first torque.
        self.plant = plant
        self.scenario_w = ScenarioClockDisturbance(plant.disturbance)
        plant.disturbance = self.scenario_w
        self.scenario_zero_ns: int | None = None
        self.create_subscription(ReferenceState, REFERENCE_STATE_TOPIC, self.on_reference_state, ENGAGEMENT_QOS)
        self.get_logger().info(timing.describe() if timing is not None else
                               "virtual_wire_time false: no link timing, the plant's actuators.command_delay_s alone")
        warming = warm_up(plant)  # copied before the hardware's clock may step the plant
        period = period_s(control_rate_hz(p))
        rated = DRIVER_OWN["rated_torque"].read(p)
        hold = VIRTUAL["virtual_hold_until_torque"].read(p)
        if transport == "rs232":
            from .serial_box import VirtualSerialBox

            link = own["rs232.port"]
            box = VirtualSerialBox(plant, period, rated, link, hold_until_torque=hold,
                                   watchdog_s=RS232["rs232.watchdog_s"].read(p), hold_s=hold_timeout_s(p),
                                   on_event=event_sink(self.get_logger()), timing=timing).start()
            self.hardware = box
            warming.start()  # once the pty is up: the driver opens it meanwhile
            self.get_logger().info(f"virtual RS232 box on {link} -> {os.ttyname(box._slave)}, "
                                   f"watchdog {box.watchdog_s:g} s, then its drives hold {box.hold_s:g} s")
            return
        from uwarm_driver.canbus import UDP_MULTICAST, udp_multicast_endpoint

        from .can_drives import VirtualCanArm

        channel = own["canopen.channel"]
        node_ids = tuple(int(v) for v in CANOPEN["canopen.node_ids"].read(p))
        arm = VirtualCanArm(plant, period, node_ids, rated, interface=interface, channel=channel,
                            hold_until_torque=hold, on_event=event_sink(self.get_logger()),
                            sample_lead_s=timing.sample_lead_s if timing is not None else 0.0).start()
        self.hardware = arm
        warming.start()  # once the drives answer: the driver configures them meanwhile
        where = f"{interface} {channel!r}"
        if interface == UDP_MULTICAST:
            where += " = [{}]:{}".format(*udp_multicast_endpoint(channel))
        self.get_logger().info(f"virtual CiA 402 drives, nodes {list(node_ids)}, on {where}")

    def on_reference_state(self, msg: ReferenceState) -> None:
        """The started trajectory's t = 0 (ROS time, this host's clock) placed on the plant's own time, where
        the plant is now less the time since (within a control period: the plant steps whole periods)."""
        if not msg.scenario_started or self.hardware is None:
            return
        zero = stamp_to_ns(msg.scenario_zero)
        if zero == self.scenario_zero_ns:
            return
        with self.hardware.lock:
            self.scenario_zero_ns = zero
            origin = self.plant.t - (self.get_clock().now().nanoseconds - zero) / 1e9
            self.scenario_w.start_at(origin)
        self.get_logger().info(f"scenario clock: the trajectory's t = 0 is plant time {origin:.3f} s; the scenario's "
                               "disturbance runs from there")

    def destroy_node(self) -> None:
        if self.hardware is not None:
            self.hardware.stop()
        if self.claim is not None:
            self.claim.release()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    try:
        return run_node(VirtualHwNode, args)
    except ResourceBusyError as exc:
        print(f"virtual_hw_node refused: {exc}: another graph on this host uses it (the hil profiles derive it "
              "from the ROS domain: give this graph a ROS_DOMAIN_ID of its own)", flush=True)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
