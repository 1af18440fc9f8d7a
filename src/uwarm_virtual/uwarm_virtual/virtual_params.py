"""The virtual hardware's parameters, declared once (uwarm_core.params), without ROS: virtual_hw_node's,
and the in-process transport's (virtual_canopen). Sources of the values: config/driver.yaml, the hil
profile; the plant's are the simulator's own (uwarm_sim.plant.PLANT_GROUPS).
"""

from __future__ import annotations

from uwarm_core.engagement import HOLD_TIMEOUT
from uwarm_core.params import LOOP, NodeParams, Param, ParamGroup
from uwarm_driver.driver_params import CANOPEN, DRIVER_OWN, RS232
from uwarm_driver.transport import BUILTIN
from uwarm_ros.diagnostics import HEALTH
from uwarm_sim.plant import PLANT_GROUPS

VIRTUAL = ParamGroup("the virtual hardware (uwarm_virtual)", (
    Param("virtual_hold_until_torque", "bool", False, "the arm rests at its start pose until the drives first "
          "apply torque (the hil profile: true)"),
    Param("virtual_plant_files", "strs", (), "params files whose sim_node sections make the virtual arm (the "
          "scenario's water, disturbances, sensors, start pose)"),
    Param("canopen.virtual_fault_code", "int", 0x2310, "the EMCY code /virtual_hw/inject_fault makes the last "
          "drive send (transport virtual_canopen)", lo=0x1000, hi=0xFFFF),
    Param("virtual_wire_time", "bool", True, "the virtual hardware models its link's delay (uwarm_virtual."
          "link_timing): RS232 frames' wire time at rs232.baudrate, CAN canopen.virtual_latency_s each way, in "
          "place of the plant's actuators.command_delay_s; false: the plant's delay alone, as in the sim"),
    Param("canopen.virtual_latency_s", "float", 0.001, "the virtual drives' link, each way: an RPDO's torque "
          "acts this long after the SYNC, a TPDO's sample is this old when sent; whole physics steps [s]",
          lo=0.0, hi=0.02),
))

VIRTUAL_HW_OWN = ParamGroup("the virtual hardware node (uwarm_virtual.virtual_hw_node)", (
    Param("transport", "str", "rs232", "which hardware to play: the RS232 box or the CiA 402 drives",
          choices=tuple(BUILTIN)),
    Param("canopen.interface", "str", "virtual", "the drives' python-can bus (udp_multicast in the hil profile; "
          "virtual: in driver_node's process only, so nothing here)"),
    Param("canopen.channel", "str", "uwarm", "the bus's channel (udp_multicast: the key the driver is given too)"),
    Param("rs232.port", "str", "", "where the box's pty link is made (the driver's rs232.port): the hil profiles "
          "derive one per graph; required for transport rs232"),
))
SHARED_WITH_DRIVER = ParamGroup("what the driver reads too (uwarm_driver.driver_params)", (
    DRIVER_OWN["rated_torque"], RS232["rs232.watchdog_s"], RS232["rs232.baudrate"], CANOPEN["canopen.node_ids"],
    HOLD_TIMEOUT))

VIRTUAL_HW_NODE = NodeParams("virtual_hw_node", "the rig's hardware minus the metal, on the simulator's plant "
                             "(config/arm.yaml, config/driver.yaml, the scenario)",
                             (LOOP, VIRTUAL_HW_OWN, SHARED_WITH_DRIVER, VIRTUAL, *PLANT_GROUPS, HEALTH))
