"""What every transport of the driver hands it, whatever the wire (CANopen, the RS232 box). Pure."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class JointReading:
    position: float = 0.0      # rad
    velocity: float = 0.0      # rad/s
    torque: float = 0.0        # N m
    statusword: int = 0
    state: str = "UNKNOWN"
    error_code: int = 0
    error_text: str = ""


@dataclass
class Event:
    kind: str        # "fault" | "warning" | "clear"
    source: str
    code: int
    text: str
