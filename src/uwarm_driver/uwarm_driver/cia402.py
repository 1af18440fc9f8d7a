"""The CANopen objects the driver and the virtual drives use, named once. Pure: no I/O.

Communication objects are CiA 301's, drive objects CiA 402's; both are in the package's EDS
(config/fha_c.eds), which is what the master and the virtual drives build their object
dictionaries from. Values and their meaning:

- ``CONSUMER_HEARTBEAT`` (0x1016, ARRAY of UNSIGNED32): sub-index n is one producer the
  node watches: bits 23..16 its node id, bits 15..0 the consumer time in ms (0 = off;
  bits 31..24 reserved, 0). Monitoring starts at the first heartbeat received after it is
  written; a heartbeat older than the time is a heartbeat event (EMCY 0x8130).
- ``ABORT_CONNECTION`` (0x6007, INTEGER16): what a CiA 402 drive does on a communication
  loss (heartbeat or node-guarding event, bus-off) while operating: 0 no action,
  1 fault signal (-> FAULT), 2 disable voltage, 3 quick stop (``ABORT_*`` below).
- ``QUICK_STOP_OPTION`` (0x605A, INTEGER16): how a quick stop stops: 0 disable drive function,
  1-4 stop (slow down ramp, quick stop ramp, current limit, voltage limit) then SWITCH ON
  DISABLED, 5-8 the same stops but staying in QUICK STOP ACTIVE (``HOLDING_QUICK_STOPS``): the
  drive holds at standstill, and enable operation takes it back to OPERATION ENABLED.
- ``FAULT_REACTION`` (0x605E, INTEGER16): how a fault stops before FAULT: 0 disable drive
  function, 1 slow down ramp, 2 quick stop ramp, 3 current limit, 4 voltage limit.
- ``ENCODER_RESOLUTION`` (0x608F, ARRAY of UNSIGNED32): sub 1 encoder increments per sub 2
  revolutions: the position's counts per turn.
"""

from __future__ import annotations

# ---- CiA 301 communication profile --------------------------------------------------------------
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
CONSUMER_HEARTBEAT = 0x1016
PRODUCER_HEARTBEAT = 0x1017
HEARTBEAT_COB = 0x700            # + node id: boot-up (state 0) and heartbeat (NMT state) frames
NMT_OPERATIONAL = 0x05           # heartbeat state byte of an OPERATIONAL node
ERR_REG_GENERIC = 0x01           # 0x1001 bit 0: generic error (set with any other)
ERR_REG_COMMUNICATION = 0x10     # 0x1001 bit 4: communication error (heartbeat, bus-off)

# ---- CiA 402 drive profile ----------------------------------------------------------------------
ABORT_CONNECTION = 0x6007
ERROR_CODE = 0x603F
QUICK_STOP_OPTION = 0x605A
FAULT_REACTION = 0x605E
ENCODER_RESOLUTION = 0x608F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
MAX_TORQUE = 0x6072
RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
DEVICE_PROFILE = 402             # 0x1000 bits 15..0
TORQUE_MODES = {"cst": 10, "tq": 4}  # 0x6060 values: cyclic synchronous torque, profile torque

# 0x6040 controlword device control commands (CiA 402): (mask, value), tested in this order. The
# values canopen's p402 writes (State402.CW_*) match them (tests/test_canopen.py checks it).
CONTROLWORD_COMMANDS = {
    "disable voltage": (0x82, 0x00),
    "quick stop": (0x86, 0x02),
    "shutdown": (0x87, 0x06),
    "switch on": (0x8F, 0x07),
    "enable operation": (0x8F, 0x0F),
}
CW_FAULT_RESET = 0x0080          # bit 7: its rising edge resets a fault


def command_of(controlword: int) -> str | None:
    """The device control command a controlword gives (None: none of them)."""
    for name, (mask, value) in CONTROLWORD_COMMANDS.items():
        if controlword & mask == value:
            return name
    return None


# 0x6007 values (CiA 402): the drive's own reaction to losing its master
ABORT_NO_ACTION = 0
ABORT_FAULT = 1
ABORT_DISABLE_VOLTAGE = 2
ABORT_QUICK_STOP = 3
ABORT_ACTIONS = {ABORT_NO_ACTION: "no action", ABORT_FAULT: "fault", ABORT_DISABLE_VOLTAGE: "disable voltage",
                 ABORT_QUICK_STOP: "quick stop"}

# 0x605A values that stay in QUICK STOP ACTIVE (the drive holds), and 0x605E's range
HOLDING_QUICK_STOPS = (5, 6, 7, 8)
QUICK_STOP_HOLD = 6              # stop on the quick stop ramp, then hold in QUICK STOP ACTIVE
FAULT_REACTIONS = (0, 1, 2, 3, 4)
FAULT_REACTION_QUICK_STOP = 2    # stop on the quick stop ramp, then FAULT (torque off)

# 0x6041 statusword -> CiA 402 state: (mask, value), in the order canopen's p402 (State402.SW_MASK)
# tests them; tests/test_architecture.py checks the table is canopen's. Here so that the RS232 box,
# whose frames carry the drives' statuswords, needs no python-canopen.
STATUSWORD_STATES = {
    "NOT READY TO SWITCH ON": (0x4F, 0x00),
    "SWITCH ON DISABLED": (0x4F, 0x40),
    "READY TO SWITCH ON": (0x6F, 0x21),
    "SWITCHED ON": (0x6F, 0x23),
    "OPERATION ENABLED": (0x6F, 0x27),
    "FAULT": (0x4F, 0x08),
    "FAULT REACTION ACTIVE": (0x4F, 0x0F),
    "QUICK STOP ACTIVE": (0x6F, 0x07),
}
OPERATION_ENABLED = "OPERATION ENABLED"


SW_VOLTAGE_ENABLED = 0x0010     # 0x6041 bit 4
SW_REMOTE = 0x0200              # 0x6041 bit 9: the controlword is obeyed (remote)


def statusword_of(state: str) -> int:
    """The statusword a drive in ``state`` shows (remote; voltage on but when disabled or faulted)."""
    voltage = 0 if state in ("SWITCH ON DISABLED", "FAULT") else SW_VOLTAGE_ENABLED
    return STATUSWORD_STATES[state][1] | SW_REMOTE | voltage


def state_of(statusword: int) -> str:
    """The CiA 402 state a 0x6041 statusword shows ("UNKNOWN" if none)."""
    for name, (mask, value) in STATUSWORD_STATES.items():
        if statusword & mask == value:
            return name
    return "UNKNOWN"


FAULT_STATES = ("FAULT", "FAULT REACTION ACTIVE")


def in_fault(statusword: int) -> bool:
    """Whether a 0x6041 statusword shows a fault (or its reaction under way)."""
    return state_of(statusword) in FAULT_STATES


# EMCY / 0x603F codes (CiA 301 / 402)
EMCY_HEARTBEAT = 0x8130          # heartbeat / life guard error


def consumer_heartbeat_entry(producer_id: int, time_ms: int) -> int:
    """0x1016 sub-index value: watch ``producer_id`` with a consumer time of ``time_ms``."""
    if not 1 <= producer_id <= 127:
        raise ValueError(f"producer node id {producer_id} must be 1..127")
    if not 0 <= time_ms <= 0xFFFF:
        raise ValueError(f"consumer heartbeat time {time_ms} ms must be 0..65535")
    return (producer_id << 16) | time_ms


def parse_consumer_heartbeat(entry: int) -> tuple[int, int]:
    """(producer node id, consumer time in ms) of a 0x1016 sub-index value."""
    return (entry >> 16) & 0xFF, entry & 0xFFFF
