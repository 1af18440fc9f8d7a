"""driver_node's parameters, declared once (uwarm_core.params), without ROS and without python-can:
its own keys, each transport's (read by the transport's ``from_params``), the limits, and, composed,
the hosted control loop's (uwarm_driver.hosted: the host names them). Sources of the values:
config/driver.yaml.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from uwarm_core.catalog import CONTINUOUS_TORQUE_NM
from uwarm_core.engagement import ENGAGEMENT
from uwarm_core.model import ARM
from uwarm_core.params import LOOP, NodeParams, Param, ParamGroup
from uwarm_ros.diagnostics import HEALTH, REALTIME

from .cia402 import FAULT_REACTION_QUICK_STOP, QUICK_STOP_HOLD, TORQUE_MODES
from .transport import DEFAULT as DEFAULT_TRANSPORT

DRIVER_OWN = ParamGroup("the driver node (uwarm_driver.driver_node)", (
    Param("transport", "str", DEFAULT_TRANSPORT, "the transport by its registered name (uwarm_driver.transport): "
          "canopen, rs232, or one a package declares (uwarm_virtual's virtual_canopen)"),
    Param("rated_torque", "floats", CONTINUOUS_TORQUE_NM, "each drive's rated torque, CiA 402 0x6076, the "
          "per-mille base [N m]", lo=0.01, hi=1000.0, n=2),
    Param("startup_grace_s", "float", 10.0, "transport faults this soon after start are logged at WARN [s]",
          lo=0.0, hi=600.0),
    Param("composed", "bool", False, "run the control loop in this node, without adrc_node (the driver_node "
          "executable of package uwarm_host hosts it)"),
))

LIMITS = ParamGroup("the command filter (uwarm_driver.limits)", (
    Param("limits.torque", "floats", None, "torque limit per joint; stricter than the arm's is warned [N m]",
          lo=0.01, hi=1000.0, n=2, default_doc="arm.torque_limit"),
    Param("limits.torque_rate", "floats", None, "torque slew limit per joint [N m/s]", lo=0.01, hi=1e5, n=2,
          default_doc="arm.torque_rate_limit"),
    Param("limits.position_min", "floats", (-math.pi, -math.pi), "below it, torque pushing further is cut [rad]",
          lo=-100.0, hi=100.0, n=2),
    Param("limits.position_max", "floats", (math.pi, math.pi), "above it, torque pushing further is cut [rad]",
          lo=-100.0, hi=100.0, n=2),
    Param("limits.recover_margin", "float", 0.05, "how far inside its limit uwarm arm --recover brings a joint "
          "back [rad]", lo=0.0, hi=1.0),
    Param("limits.predictive_stop", "bool", True, "stop the plant (the drives hold) when a joint moving out could "
          "no longer stop inside its position limits"),
    Param("limits.stop_deceleration", "floats", (25.0, 40.0), "how fast the drives' hold is taken to stop each "
          "joint, for the predictive stop [rad/s^2]", lo=0.0, hi=1e4, lo_open=True, n=2),
    Param("limits.stop_lag_s", "float", None, "longest time from a state's sampling to the drives holding, for the "
          "predictive stop [s]", lo=0.0, hi=2.0, default_doc="2 periods + the link's wire time"),
))

RS232 = ParamGroup("the RS232 transport (uwarm_driver.serial_link)", (
    Param("rs232.port", "str", "/dev/ttyUSB0", "the serial device (a udev symlink on the rig)"),
    Param("rs232.baudrate", "int", 9600, "the line's rate (paper Sect. 6.2) [bit/s]", lo=1200, hi=115200),
    Param("rs232.backoff_min_s", "float", 0.1, "first reconnect delay, doubling [s]", lo=0.01, hi=10.0),
    Param("rs232.backoff_max_s", "float", 2.0, "longest reconnect delay [s]", lo=0.01, hi=60.0),
    Param("rs232.watchdog_s", "float", 0.35, "the box's own watchdog: no valid command frame for this long and "
          "it zeroes the torque [s]", lo=0.05, hi=10.0),
))

CANOPEN = ParamGroup("the CANopen transport (uwarm_driver.canopen_drive)", (
    Param("canopen.node_ids", "floats", (1.0, 2.0), "each drive's node id", lo=1, hi=127, n=2),
    Param("canopen.interface", "str", "socketcan", "python-can interface (socketcan, virtual, udp_multicast, ...)"),
    Param("canopen.channel", "str", "can0", "the interface's channel; udp_multicast: a key naming a private bus"),
    Param("canopen.bitrate", "int", 1_000_000, "bus bit rate [bit/s]", lo=10_000, hi=1_000_000),
    Param("canopen.mode", "str", "cst", "cst (cyclic synchronous torque, 10) or tq (profile torque, 4)",
          choices=tuple(TORQUE_MODES)),
    Param("canopen.heartbeat_ms", "int", 100, "each drive's heartbeat producer time, 0x1017 [ms]", lo=10, hi=10_000),
    Param("canopen.heartbeat_timeout_s", "float", 0.35, "both ways: a drive's heartbeat older than this is a "
          "fault, and each drive's consumer time for ours (0x1016) [s]", lo=0.01, hi=60.0),
    Param("canopen.master_node_id", "int", 127, "our heartbeat's node id", lo=1, hi=127),
    Param("canopen.master_heartbeat_ms", "int", 100, "our heartbeat producer time, sent from the cycle [ms]",
          lo=10, hi=10_000),
    Param("canopen.bus_check_s", "float", 0.25, "start-up listens this long for another master (SYNC, NMT, RPDOs "
          "to our drives, our master id's heartbeat) and refuses a bus in use [s]", lo=0.05, hi=5.0),
    Param("canopen.abort_connection_option", "int", 3, "each drive's 0x6007 on losing us: 1 fault, 2 disable "
          "voltage, 3 quick stop", lo=1, hi=3),
    Param("canopen.quick_stop_option", "int", QUICK_STOP_HOLD, "each drive's 0x605A: how a quick stop (a hold) "
          "stops; 5-8 stay in QUICK STOP ACTIVE, holding (6: on the quick stop ramp)", lo=5, hi=8),
    Param("canopen.fault_reaction_option", "int", FAULT_REACTION_QUICK_STOP, "each drive's 0x605E: how a fault "
          "stops before torque off: 0 free, 1 slow down ramp, 2 quick stop ramp, 3 current limit, 4 voltage limit",
          lo=0, hi=4),
))

DRIVER_NODE = NodeParams("driver_node", "the rig's drives behind the plant's topics (config/arm.yaml, "
                         "config/driver.yaml); composed, also the control loop's keys (adrc_node's)",
                         (LOOP, ENGAGEMENT, DRIVER_OWN, LIMITS, RS232, CANOPEN, ARM, REALTIME, HEALTH))


def driver_node_params(transport: str, loop_groups: Sequence[ParamGroup] = ()) -> NodeParams:
    """What driver_node declares: the transport's own extra keys, and ``loop_groups``, the hosted
    loop's (composed: adrc_node's loop and controllers, as its host names them)."""
    from .transport import transport_class

    groups = (*DRIVER_NODE.groups, *transport_class(transport).extra_params, *loop_groups)
    return NodeParams(DRIVER_NODE.node, DRIVER_NODE.summary, groups)


def documented_driver_node() -> NodeParams:
    """driver_node's table in docs/parameters.md: every registered transport's extra keys with it."""
    from .transport import available, transport_class

    extra = [g for name in available() for g in transport_class(name).extra_params]
    return NodeParams(DRIVER_NODE.node, DRIVER_NODE.summary, (*DRIVER_NODE.groups, *extra),
                      note="Composed (composed: true; package uwarm_host's driver_node), driver_node also takes "
                      "adrc_node's loop and controller keys.")
