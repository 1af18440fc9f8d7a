"""The driver's hardware lifecycle: one state object, pure (no ROS, no I/O, the clock given).

The states are named as ros2_control names a hardware component's (its ``lifecycle_state_names``),
and mean here:

- ``UNCONFIGURED``: built from its parameters; the transport not started, no wire open.
- ``INACTIVE``: the transport is up (the wire open, the drives configured, the state readable) and
  the driver's cycle does not run: between the start and the cycle's first period, and again while
  the node stops.
- ``ACTIVE``: the cycle runs on the transport: one command to every joint each period, its
  feedback back. Torque is applied only while the plant is armed: arming, holding and the drives'
  faults at run time are the plant's engagement (``uwarm_core.engagement``), not lifecycle states,
  because they come and go with the transport up (a fault reset clears them).
- ``FAULT``: the transport did not come up (``error`` says why). Nothing retries it: the node runs
  on, its cycle without a transport, refusing arming and fault resets with that reason, until it
  is restarted. (ros2_control's ``on_error``: a transition that failed.)
- ``FINALIZED``: the transport has been closed.

Beside the state, the start-up grace: for ``grace_s`` after the driver is built, a fault may be the
hardware (or the virtual hardware) still coming up, and is said as a warning, not an error
(``in_grace``); ``starting`` is the grace with the transport up (a failed start-up does not clear by
itself: it is not ``starting``).
"""

from __future__ import annotations

UNCONFIGURED = "unconfigured"
INACTIVE = "inactive"
ACTIVE = "active"
FAULT = "fault"
FINALIZED = "finalized"
STATES = (UNCONFIGURED, INACTIVE, ACTIVE, FAULT, FINALIZED)
NOT_UP = "transport not up"  # the reason given when there is no start-up error to give


class LifecycleError(RuntimeError):
    """A transition the state does not allow (a bug in the caller, not a hardware fault)."""


class Lifecycle:
    """Where the driver's hardware is in its lifecycle, and the start-up grace. ``now``: the clock's
    time at construction (seconds, monotonic); ``grace_s`` <= 0: no grace."""

    def __init__(self, grace_s: float, now: float) -> None:
        self.state = UNCONFIGURED
        self.error = ""
        self.grace_s = grace_s
        self.grace_end: float | None = now + grace_s if grace_s > 0 else None

    def __repr__(self) -> str:
        return f"Lifecycle({self.state}{': ' + self.error if self.error else ''})"

    def _move(self, allowed: tuple[str, ...], to: str) -> None:
        if self.state not in allowed:
            raise LifecycleError(f"driver lifecycle: {self.state} -> {to} (allowed from {', '.join(allowed)})")
        self.state = to

    # ---- transitions ---------------------------------------------------------------------------------
    def configured(self) -> None:
        """The transport came up."""
        self._move((UNCONFIGURED,), INACTIVE)

    def failed(self, error: str) -> None:
        """The transport did not come up: ``error`` is why (every refusal after this names it)."""
        self._move((UNCONFIGURED,), FAULT)
        self.error = error

    def activate(self) -> bool:
        """The cycle starts; False (and the state unchanged) if the transport is not up."""
        if self.state == FAULT:
            return False
        self._move((INACTIVE,), ACTIVE)
        return True

    def deactivate(self) -> None:
        """The cycle has stopped (the transport still up)."""
        if self.state == ACTIVE:
            self.state = INACTIVE

    def finalized(self) -> None:
        """The transport has been closed (or, never up, released)."""
        self.state = FINALIZED

    # ---- what the node asks ----------------------------------------------------------------------------
    @property
    def up(self) -> bool:
        """The transport is up: the node may poll, command and read it."""
        return self.state in (INACTIVE, ACTIVE)

    def ready(self) -> tuple[bool, str]:
        """Whether the plant may be armed as far as the hardware goes, and why not."""
        return self.up, self.error or NOT_UP

    @property
    def in_grace(self) -> bool:
        """Still in the start-up grace (a fault now is said as a warning)."""
        return self.grace_end is not None

    @property
    def starting(self) -> bool:
        """In the start-up grace with the transport up: a fault now may clear by itself."""
        return self.in_grace and self.up

    def grace_over(self, now: float) -> bool:
        """True once: at the first call at or after the grace's end."""
        if self.grace_end is None or now < self.grace_end:
            return False
        self.grace_end = None
        return True
