"""Each drive's own position hold, as a CiA 402 drive does it in QUICK STOP ACTIVE. No ROS.

A quick stop with option code 5-8 (0x605A) brings the motor to standstill and keeps the drive
in QUICK STOP ACTIVE, holding its position on its own loop, whatever the master sends (the RS232
box's quick stop passes the same to its drives). The model: a PID on the joint's output position
at the physics step (a drive's position loop runs at kHz, far above the 20 Hz master), about the
position where the hold began, saturated at the drive's torque limit, its integral clamped to the
same limit (anti-windup). Gains are ``actuators.hold_*`` (config/arm.yaml: assumed, not a
catalog value). The hold needs no master: the link's command delay does not apply to it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


class DriveHold:
    """Per joint: held or not, the position held, the loop's integral."""

    def __init__(self, stiffness: Sequence[float], damping: Sequence[float], integral_s: float,
                 limit: Sequence[float]) -> None:
        self.kp = [float(v) for v in stiffness]
        self.kd = [float(v) for v in damping]
        self.ti = float(integral_s)
        self.limit = [float(v) for v in limit]
        n = len(self.kp)
        self.target: list[float | None] = [None] * n  # the position held, or None: not holding
        self.integral = [0.0] * n                     # rad s, of the position error

    @property
    def any(self) -> bool:
        return any(t is not None for t in self.target)

    def engaged(self, j: int) -> bool:
        return self.target[j] is not None

    def engage(self, j: int, q: float) -> None:
        """Hold joint j where it is now (a hold under way keeps its position)."""
        if self.target[j] is None:
            self.target[j] = float(q)
            self.integral[j] = 0.0

    def release(self, j: int) -> None:
        self.target[j] = None

    def follow(self, held: Sequence[bool], q: Sequence[float]) -> None:
        """Each joint held (from ``q``, where it is now, unless its hold is under way) or released, as
        ``held`` says."""
        for j, (h, x) in enumerate(zip(held, q, strict=True)):
            if h:
                self.engage(j, x)
            else:
                self.release(j)

    def torque(self, j: int, q: float, dq: float, dt: float) -> float:
        """The drive's torque on joint j at this physics step (its integral advanced by ``dt``)."""
        target = self.target[j]
        assert target is not None, "joint not held"
        e = target - q
        lim = self.limit[j]
        if self.ti > 0.0 and self.kp[j] > 0.0:
            bound = lim * self.ti / self.kp[j]  # the integral term alone never exceeds the limit
            self.integral[j] = min(max(self.integral[j] + e * dt, -bound), bound)
            i_term = self.kp[j] * self.integral[j] / self.ti
        else:
            i_term = 0.0
        tau = self.kp[j] * e + i_term - self.kd[j] * dq
        return math.copysign(min(abs(tau), lim), tau)
