"""What a driver finds its drives doing at start-up, and whether it adopts their hold. Pure: no I/O.

A driver killed (or stopped) while the drives held the arm leaves them holding on their own loop:
CiA 402 drives in QUICK STOP ACTIVE (their heartbeat consumer's quick stop, 0x6007 = 3, or the
driver's own hold), the RS232 box in its watchdog's hold. A driver that starts then must not end
that hold before it knows of it: it looks first (CAN: each drive's statusword 0x6041 and quick stop
option 0x605A over SDO; RS232: the box's answer to a frame that neither enables nor releases), and
the verdict is one of:

- ``HOLDING``: every drive holds, confirmed. The driver adopts the hold: it keeps commanding it and
  the plant starts in HOLDING (``uwarm_core.engagement.Engagement.adopt``), with its own hold timeout.
- ``DRIVING`` (CAN): a drive still in OPERATION ENABLED with no master on the bus: a driver restarted
  within the drives' own heartbeat timeout finds them applying the dead driver's last torque, unwatched.
  The driver does not let them go (torque off would drop the arm): it sends each the quick stop, their
  own hold, then looks again, and a hold it then confirms is adopted as any other
  (``CanopenStartup.stop_driving``). A drive whose quick stop does not hold (0x605A outside 5-8)
  is then ``UNCONFIRMED``, as below.
- ``FREE``: no drive holds (none found in QUICK STOP ACTIVE, the box says no hold): the usual start-up.
- ``UNCONFIRMED``: a hold is shown that the driver cannot confirm: a drive in QUICK STOP ACTIVE whose
  0x605A is not 5-8 (CiA 402: it would end the stop in SWITCH ON DISABLED, not hold), a drive that did
  not answer or is not in QUICK STOP ACTIVE beside one that is, a box whose holding flag and drives'
  statuswords disagree. Not adopted: the driver says why (engagement reason, /diagnostics) and starts
  as usual, which lets the drives go (torque off): a hold the driver cannot confirm is not one it can
  time out or hand over.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from . import cia402 as cia
from . import rs232

HOLDING = "holding"
DRIVING = "driving"
FREE = "not holding"
UNCONFIRMED = "unconfirmed"
QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"


@dataclass(frozen=True)
class Found:
    """A start-up's look at the drives: the verdict (``HOLDING``, ``FREE``, ``UNCONFIRMED``) and what was seen."""

    verdict: str
    text: str

    @property
    def adopt(self) -> bool:
        return self.verdict == HOLDING

    def __str__(self) -> str:
        return f"{self.verdict}: {self.text}" if self.text else self.verdict


NOT_LOOKED = Found(FREE, "this transport does not look for a hold at start-up")


@dataclass(frozen=True)
class DriveLook:
    """One CiA 402 drive as start-up found it: None where it did not answer (or was not heard at all)."""

    node_id: int
    statusword: int | None
    quick_stop_option: int | None = None
    heard: bool = True  # its heartbeat was heard before the driver sent anything


def _say(d: DriveLook) -> str:
    if not d.heard:
        return f"node {d.node_id} not heard (no heartbeat)"
    if d.statusword is None:
        return f"node {d.node_id} did not answer 0x6041"
    state = cia.state_of(d.statusword)
    if state != QUICK_STOP_ACTIVE:
        return f"node {d.node_id} {state}"
    option = "unread" if d.quick_stop_option is None else d.quick_stop_option
    return f"node {d.node_id} {state} with 0x605A = {option}"


def canopen_found(drives: Sequence[DriveLook]) -> Found:
    """The verdict on CiA 402 drives: HOLDING only if every one is in QUICK STOP ACTIVE with a quick stop
    option that stays there (0x605A 5-8, CiA 402: the codes whose quick stop holds at standstill)."""
    seen = "; ".join(_say(d) for d in drives)
    driving = [d for d in drives if d.statusword is not None and cia.state_of(d.statusword) == cia.OPERATION_ENABLED]
    if driving:
        return Found(DRIVING, seen + ": " + ", ".join(f"node {d.node_id}" for d in driving)
                     + " still applying a gone master's torque")
    in_qs = [d for d in drives if d.statusword is not None and cia.state_of(d.statusword) == QUICK_STOP_ACTIVE]
    if not in_qs:
        return Found(FREE, seen)
    bad = [d for d in in_qs if d.quick_stop_option not in cia.HOLDING_QUICK_STOPS]
    if bad:
        return Found(UNCONFIRMED, seen + ": " + ", ".join(f"node {d.node_id}" for d in bad) + " would not be holding "
                     f"(0x605A must be {cia.HOLDING_QUICK_STOPS[0]}-{cia.HOLDING_QUICK_STOPS[-1]} to stay in "
                     f"{QUICK_STOP_ACTIVE})")
    if len(in_qs) != len(drives):
        return Found(UNCONFIRMED, seen + ": not every drive holds the arm")
    return Found(HOLDING, seen)


def rs232_found(fb: rs232.Feedback, status: rs232.Status) -> Found:
    """The verdict on the RS232 box's answer to a frame that neither enables nor releases (its feedback and
    status frames): HOLDING only if the box says its drives hold (``Feedback.holding``) and every joint's
    statusword says QUICK STOP ACTIVE, with CAN up and nothing enabled."""
    states = [cia.state_of(j.statusword) for j in status.joints]
    seen = "box " + ("holding" if fb.holding else "not holding") + "; " + \
        "; ".join(f"joint{i + 1} {s}" for i, s in enumerate(states))
    in_qs = [s == QUICK_STOP_ACTIVE for s in states]
    if not fb.holding and not any(in_qs):
        return Found(FREE, seen)
    why = []
    if not fb.holding:
        why.append("the box does not say it holds")
    if not all(in_qs):
        why.append("not every drive is in " + QUICK_STOP_ACTIVE)
    if fb.enabled:
        why.append("the box says its drives are enabled")
    if not fb.can_ok:
        why.append("the box reports CAN down")
    if why:
        return Found(UNCONFIRMED, seen + ": " + ", ".join(why))
    return Found(HOLDING, seen)
