"""How long the rig's link takes, for the virtual hardware (pure: no ROS, no I/O).

The virtual hardware keeps the lockstep sim's timing (``plant_clock.PlantClock``): a command opens
a control period and is answered from the state at the period's end, so the host's own wait for
its next cycle is not counted (the lockstep sim does not count it either). What the link adds on
top is counted, in two places:

- **Plant time** (what the arm feels): the torque a command brings takes effect ``command_s``
  into the period it opens (the previous torque acts until then: the plant's own command delay,
  ``actuators.command_delay_s``, set to it); the state the reply carries was sampled
  ``sample_lead_s`` before that period's end. Sample to torque is their sum, the delay the
  lockstep sim is given (``actuators.command_delay_s``) to compare like with like.
- **Wall time** (what the driver's cycle sees), RS232 only: the bytes of each frame take their
  wire time (``byte_s`` each, 8N1, back to back, one line each way: ``Line``); a command frame
  reaches the box, and a feedback frame the host, only once its last byte is through.

RS232 (``rs232_timing``): a command frame's torque takes effect its wire time after the host
wrote it, and a feedback frame's state is its wire time old when the host has it: at 9600 bps
12 B = 12.5 ms and 24 B = 25.0 ms, 37.5 ms from sampling to torque (38 ms in whole 1 ms steps).
CANopen (``canopen_timing``): ``canopen.virtual_latency_s`` each way, a synchronous RPDO's torque
that long after the SYNC, the TPDO's sample that long before it is sent.

Plant-time values are whole physics steps (the plant steps whole steps): each is rounded to the
nearest, halves up, so at 1 ms steps each is within 0.5 ms of the wire's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from uwarm_core.config import ConfigError, control_rate_hz, period_s
from uwarm_driver.driver_params import RS232
from uwarm_sim.plant import PLANT

from uwarm_driver import rs232

from .virtual_params import VIRTUAL

DELAY_KEY = "actuators.command_delay_s"  # the simulator's stand-in for the link, replaced when it is modelled
BAUD_KEY = RS232["rs232.baudrate"].name
LATENCY_KEY = VIRTUAL["canopen.virtual_latency_s"].name


@dataclass(frozen=True)
class LinkTiming:
    """One link's timing, as the virtual hardware applies it (see the module doc)."""

    transport: str
    command_s: float       # plant time: a command's torque acts this long into the period it opens
    sample_lead_s: float   # plant time: the reply's state was sampled this long before that period's end
    byte_s: float = 0.0    # wall time: one byte on the serial line (0: frames are there at once)
    baud: int = 0          # RS232: the line's rate the wire times come from

    @property
    def sample_to_torque_s(self) -> float:
        """Plant time from a state's sampling to the torque that answers it taking effect (the host's
        compute and cycle wait not counted, as in the lockstep sim)."""
        return self.command_s + self.sample_lead_s

    def wire_s(self, n_bytes: int) -> float:
        """Wall time ``n_bytes`` take on the line."""
        return n_bytes * self.byte_s

    def describe(self) -> str:
        """One line for the log: what is modelled, with the numbers."""
        ms = 1e3
        head = f"{self.transport} link timing: sample to torque {self.sample_to_torque_s * ms:.0f} ms of plant time " \
               f"(torque {self.command_s * ms:.0f} ms into its period, state {self.sample_lead_s * ms:.0f} ms old)"
        if self.byte_s:
            head += (f"; wire time at {self.baud} bps 8N1: command frame {rs232.COMMAND_FRAME_BYTES} B = "
                     f"{self.wire_s(rs232.COMMAND_FRAME_BYTES) * ms:.1f} ms, feedback frame "
                     f"{rs232.FEEDBACK_FRAME_BYTES} B = {self.wire_s(rs232.FEEDBACK_FRAME_BYTES) * ms:.1f} ms")
        return head


def whole_steps(seconds: float, physics_dt: float) -> float:
    """``seconds`` to the nearest whole number of physics steps, halves up (12.5 ms -> 13 ms at 1 ms)."""
    return math.floor(seconds / physics_dt + 0.5 + 1e-9) * physics_dt


def rs232_timing(baud: int, period: float, physics_dt: float) -> LinkTiming:
    """The RS232 box's link at ``baud``: each frame's wire time, the feedback's as its sample's age.

    A feedback frame must fit in a period (one is sampled per period, and its age is taken inside
    that period); slower lines are refused, naming the key and the rates allowed."""
    feedback = rs232.wire_time(rs232.FEEDBACK_FRAME_BYTES, baud)
    lead = whole_steps(feedback, physics_dt)
    if feedback >= period or lead >= period:
        slowest = rs232.FEEDBACK_FRAME_BYTES * rs232.bits_per_byte() / period
        hi = RS232["rs232.baudrate"].hi
        raise ConfigError(f"config key '{BAUD_KEY}' = {baud} cannot carry a {rs232.FEEDBACK_FRAME_BYTES}-byte feedback "
                          f"frame per control period of {period:g} s ({feedback:.4f} s on the wire); allowed range "
                          f"({slowest:g}, {hi:g}] with the virtual wire time on (virtual_wire_time: false: no wire)")
    return LinkTiming("rs232", whole_steps(rs232.wire_time(rs232.COMMAND_FRAME_BYTES, baud), physics_dt), lead,
                      byte_s=rs232.wire_time(1, baud), baud=baud)


def canopen_timing(latency_s: float, period: float, physics_dt: float) -> LinkTiming:
    """The CiA 402 drives' link: ``latency_s`` each way (RPDO to torque, sample to TPDO)."""
    lead = whole_steps(latency_s, physics_dt)
    if lead >= period:
        raise ConfigError(f"config key '{LATENCY_KEY}' = {latency_s:g} s is not shorter than the control period "
                          f"{period:g} s; allowed range [0, {period:g})")
    return LinkTiming("canopen", lead, lead)


def link_timing(params: Mapping[str, Any], transport: str) -> LinkTiming | None:
    """The timing the virtual hardware of ``transport`` models from its params (the plant's merged:
    ``physics_dt`` is the scenario's), or None with ``virtual_wire_time: false``."""
    wired = VIRTUAL["virtual_wire_time"].read(params)
    baud = RS232["rs232.baudrate"].read(params)  # both read whatever the transport: a bad value is refused
    latency = VIRTUAL["canopen.virtual_latency_s"].read(params)
    if not wired:
        return None
    period = period_s(control_rate_hz(params))
    dt = PLANT["physics_dt"].read(params)
    if transport == "rs232":
        return rs232_timing(baud, period, dt)
    return canopen_timing(latency, period, dt)


def with_link_delay(params: Mapping[str, Any], timing: LinkTiming | None) -> dict[str, Any]:
    """The plant's params with the link's command delay in place of the simulator's stand-in for it
    (``actuators.command_delay_s``, config/arm.yaml: an estimate of the same RS232 command frame)."""
    out = dict(params)
    if timing is not None:
        out[DELAY_KEY] = timing.command_s
    return out


class Line:
    """One direction of a serial line: bytes go out back to back, each ``byte_s`` long; a byte given
    while the line is busy waits its turn (back-to-back frames queue)."""

    def __init__(self, byte_s: float) -> None:
        if not (math.isfinite(byte_s) and byte_s > 0.0):
            raise ValueError(f"byte_s must be a positive finite number of seconds, got {byte_s!r}")
        self.byte_s = byte_s
        self.free_at = -math.inf  # when the last byte given so far is through

    def send(self, n_bytes: int, at: float) -> float:
        """``n_bytes`` handed to the line at ``at``: when their last byte is through."""
        self.free_at = max(at, self.free_at) + n_bytes * self.byte_s
        return self.free_at

    def clear(self) -> None:
        """The cable pulled: what was on it is lost, the line is free."""
        self.free_at = -math.inf
