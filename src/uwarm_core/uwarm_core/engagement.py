"""The engagement contract every plant keeps (sim_node, driver_node): pure, no ROS.

A plant starts DISARMED (zero torque). Only an arm request arms it; every fault and every
missed command deadline stops it; re-arming is always a fresh, explicit request. States:

- ``DISARMED``: zero torque; commands are ignored.
- ``ARMED``: fresh commands pass (through the plant's own limits).
- ``HOLDING``: a stop of an armed plant (a disarm request, the command deadline, the plant's own
  stop): the drives hold their position on their own loop (CiA 402 quick stop that stays in
  QUICK STOP ACTIVE; the RS232 box's quick stop), commands are ignored; after ``hold_timeout_s``
  with nobody arming, torque off (DISARMED). An arming takes over from the hold. A torque-off
  request (or ``hold_timeout_s`` = 0) goes to DISARMED at once. A plant that starts up and finds
  its drives already holding the arm (a driver killed, or stopped, while they held) adopts that
  hold (``adopt``): HOLDING from its start, with a fresh ``hold_timeout_s``.
- ``FAULT``: zero torque; arming refused until every fault is cleared, which leaves DISARMED.

The command deadline (``deadline_periods`` control periods, 3 by default as the driver had):
while armed, no fresh command for longer than the deadline (counted from the arming for the
first) disarms the plant with the reason. So a dead, frozen or restarted controller never
keeps torque on, and never drives the arm again without a new arming, in the sim as on the rig.

Time is the plant's cycle clock (``CycleClock``): one period per plant cycle begun. The
controller's commands answer the plant's states, so a plant that stalls itself publishes no
state and must not blame the controller: counting its own cycles, it does not. In lockstep the
cycle clock is sim time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .config import refuse_retired
from .params import Param, ParamGroup

DISARMED = "DISARMED"
ARMED = "ARMED"
HOLDING = "HOLDING"
FAULT = "FAULT"

# The contract's names, one home: the plant's latched state and services, the reference's services.
ENGAGEMENT_TOPIC = "/plant/engagement"
ARM_SERVICE = "/plant/arm"
ARM_RECOVER_SERVICE = "/plant/arm_recover"  # arm outside the position limits: the reference returns inside first
DISARM_SERVICE = "/plant/disarm"  # a stop that holds: HOLDING, then torque off after the hold timeout
TORQUE_OFF_SERVICE = "/plant/torque_off"  # zero torque now: the arm sinks under its own weight
ARM_TAKE_OVER_SERVICE = "/plant/arm_take_over"  # armed: the next command from another publisher is the writer
RESET_FAULTS_SERVICE = "/plant/reset_faults"
START_SERVICE = "/reference/start"
HOLD_SERVICE = "/reference/hold"
# The reference's phase, latched: its scenario_zero (the started reference's t = 0) is the scenario clock.
REFERENCE_STATE_TOPIC = "/reference/state"
NO_POSE = "no joint state yet"  # the reference's refusal that passes once it has seen the arm: retry

DEFAULT_DEADLINE_PERIODS = 3.0
DEFAULT_HOLD_TIMEOUT_S = 30.0
DEADLINE = Param("plant.deadline_periods", "float", DEFAULT_DEADLINE_PERIODS, "while armed, no fresh command for "
                 "this many control periods stops the plant (a hold)", lo=1.0, hi=100.0)
HOLD_TIMEOUT = Param("plant.hold_timeout_s", "float", DEFAULT_HOLD_TIMEOUT_S, "a stop holds the arm where it is "
                     "this long, then torque off unless armed again; 0: torque off at once [s]", lo=0.0, hi=3600.0)
ENGAGEMENT = ParamGroup("the engagement (uwarm_core.engagement; the old deadline_periods is refused)",
                        (DEADLINE, HOLD_TIMEOUT))
DEADLINE_CAUSE = "command deadline"  # a deadline stop's reason: "holding: command deadline: ..." (or "disarmed: ...")
HOLD_TIMEOUT_REASON = "disarmed: hold timeout"  # how the end of an unattended hold begins
ADOPTED_CAUSE = "adopted from the drives at start-up"  # an adopted hold's reason: "holding: adopted ...: ..."
NOT_ADOPTED_CAUSE = "the drives' hold not adopted"  # "start-up: disarmed: the drives' hold not adopted: ..."


def deadline_periods(params: Mapping[str, Any]) -> float:
    """``plant.deadline_periods`` (config/arm.yaml), the one key for every plant; the old key is refused."""
    refuse_retired(params, {"deadline_periods": "was renamed 'plant.deadline_periods' (config/arm.yaml): the sim "
                                                 "and the driver share it"})
    return DEADLINE.read(params)


def hold_timeout_s(params: Mapping[str, Any]) -> float:
    """``plant.hold_timeout_s`` (config/arm.yaml): how long a stop holds before torque off."""
    return HOLD_TIMEOUT.read(params)


class CycleClock:
    """The engagement's time: cycles begun x period. ``tick()`` at the start of every plant cycle."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.cycles = 0

    def tick(self) -> None:
        self.cycles += 1

    def __call__(self) -> float:
        return self.cycles * self.period_s


@dataclass
class Fault:
    source: str      # "joint1", "can", "serial", "driver", ...
    code: int        # CiA 402 / EMCY code where there is one, else 0
    text: str

    def __str__(self) -> str:
        return f"{self.source}: {self.text}" + (f" (0x{self.code:04X})" if self.code else "")


@dataclass
class Engagement:
    """Arming, faults and the command deadline of one plant."""

    deadline_s: float
    deadline_periods: float = DEFAULT_DEADLINE_PERIODS
    hold_timeout_s: float = DEFAULT_HOLD_TIMEOUT_S
    state: str = DISARMED
    reason: str = "start-up: disarmed until armed"
    epoch: int = 0                  # +1 at every arming
    deadline_trips: int = 0         # disarms by the command deadline
    ignored: int = 0                # commands that came while not armed
    faults: list[Fault] = field(default_factory=list)   # active
    history: list[str] = field(default_factory=list)    # every transition, for diagnostics
    recover_to: tuple[float, ...] = ()  # this arming's first pose (inside the limits), or () to hold where armed
    holds: int = 0                  # stops that held the arm
    _deadline_stop: bool = False    # the last stop was the command deadline's (until the next arming)
    _fresh_at: float = -math.inf    # time of the last fresh command (or of the arming)
    _hold_end: float = math.inf     # when the hold under way ends in torque off

    def __post_init__(self) -> None:
        if not (math.isfinite(self.deadline_s) and self.deadline_s > 0):
            raise ValueError(f"deadline_s = {self.deadline_s!r} must be > 0 and finite")
        if not (math.isfinite(self.hold_timeout_s) and self.hold_timeout_s >= 0):
            raise ValueError(f"hold_timeout_s = {self.hold_timeout_s!r} must be >= 0 and finite")

    @classmethod
    def for_period(cls, period_s: float, deadline_periods: float = DEFAULT_DEADLINE_PERIODS,
                   hold_timeout: float = DEFAULT_HOLD_TIMEOUT_S) -> Engagement:
        return cls(deadline_s=deadline_periods * period_s, deadline_periods=deadline_periods,
                   hold_timeout_s=hold_timeout)

    @classmethod
    def from_params(cls, period_s: float, params: Mapping[str, Any]) -> Engagement:
        """The plant's engagement from its params (``plant.deadline_periods``, ``plant.hold_timeout_s``)."""
        return cls.for_period(period_s, deadline_periods(params), hold_timeout_s(params))

    @property
    def armed(self) -> bool:
        return self.state == ARMED

    @property
    def holding(self) -> bool:
        """Stopped, the drives holding the arm where it was (until armed, or the hold timeout)."""
        return self.state == HOLDING

    def hold_left(self, now: float) -> float:
        """Seconds of the hold under way still to go (0 when not holding)."""
        # clamped: a hold's end is the stop's time plus the timeout, which a float sum can overshoot
        return min(self.hold_timeout_s, max(0.0, self._hold_end - now)) if self.holding else 0.0

    @property
    def disarmed_by_deadline(self) -> bool:
        """Stopped by the command deadline, through its hold and after (a WARN until someone arms again)."""
        return not self.armed and self._deadline_stop

    def _say(self, text: str) -> None:
        self.reason = text
        self.history.append(text)
        del self.history[:-50]

    def arm(self, now: float, ready: bool = True, why_not_ready: str = "transport not ready",
            recover_to: tuple[float, ...] = ()) -> tuple[bool, str]:
        """Arm (a new epoch), or refuse with the reason. Arming an armed plant changes nothing.
        ``recover_to``: the pose inside the limits the reference must bring the arm to first."""
        if self.faults:
            msg = "arm refused: fault active: " + "; ".join(str(f) for f in self.faults)
            self.history.append(msg)
            return False, msg
        if not ready:
            msg = f"arm refused: {why_not_ready}"
            self.history.append(msg)
            return False, msg
        if self.armed:
            return True, f"already armed (epoch {self.epoch})"
        held = self.holding
        self.state = ARMED
        self._hold_end = math.inf
        self._deadline_stop = False
        self.epoch += 1
        self.recover_to = tuple(float(x) for x in recover_to)
        self._fresh_at = now  # the first command is due within the deadline of the arming
        back = f": returning inside the limits to {[round(x, 4) for x in self.recover_to]} rad" if recover_to else ""
        self._say(f"armed (epoch {self.epoch}){back}" + (": taking over from the hold" if held else ""))
        return True, self.reason

    def disarm(self, reason: str = "requested", now: float = 0.0, off: bool = False) -> tuple[bool, str]:
        """Stop: an armed plant holds (HOLDING, torque off ``hold_timeout_s`` after ``now``), unless
        ``off`` or no hold is configured; a holding plant with ``off`` goes to torque off now."""
        self.recover_to = ()
        if self.state == ARMED and not off and self.hold_timeout_s > 0:
            self._hold(reason, now)
            return True, self.reason
        if self.state == HOLDING and not off:
            return True, f"{self.reason} (already holding: {reason})"
        if self.state in (ARMED, HOLDING):
            self.state = DISARMED
            self._hold_end = math.inf
        self._say(f"disarmed: {reason}" + (": torque off" if off else ""))
        return True, self.reason

    def _hold(self, reason: str, now: float) -> None:
        """HOLDING from ``now``: torque off ``hold_timeout_s`` later unless armed."""
        self.state = HOLDING
        self.holds += 1
        self._hold_end = now + self.hold_timeout_s
        self._say(f"holding: {reason}: the drives hold the arm where it is; torque off in "
                  f"{self.hold_timeout_s:g} s unless armed again")

    def adopt(self, now: float, found: str) -> tuple[bool, str]:
        """The plant's start-up found the drives holding the arm (``found`` says how: a driver killed or
        stopped while they held): HOLDING from ``now``, as if this plant had stopped then, with a fresh
        ``hold_timeout_s``. Only a plant just started (never armed, no fault) adopts; with no hold
        configured (``hold_timeout_s`` 0: torque off at every stop) it does not. False: not adopted
        (the reason says why): the drives must be let go, torque off."""
        if self.epoch or self.state != DISARMED or self.faults:
            why = "fault active: " + "; ".join(str(f) for f in self.faults) if self.faults else \
                f"the plant is {self.state} (epoch {self.epoch}), not just started"
            msg = f"{NOT_ADOPTED_CAUSE} ({found}): {why}"
            self.history.append(msg)  # the state's own reason (the fault) stays what it says
            return False, msg
        if self.hold_timeout_s <= 0:
            self._say(f"start-up: disarmed: {NOT_ADOPTED_CAUSE} ({found}): plant.hold_timeout_s is 0 (no hold): "
                      "torque off")
            return False, self.reason
        self._hold(f"{ADOPTED_CAUSE} ({found})", now)
        return True, self.reason

    def not_adopted(self, why: str) -> str:
        """The start-up saw a hold it could not confirm (``why``): not adopted, disarmed, torque off."""
        if self.state == DISARMED:
            self._say(f"start-up: disarmed: {NOT_ADOPTED_CAUSE}: {why}: torque off")
        else:
            self.history.append(f"{NOT_ADOPTED_CAUSE}: {why}")
        return self.reason

    def command(self, now: float) -> bool:
        """A valid command arrived at ``now``: True if it may drive the arm (armed), else it is ignored."""
        if not self.armed:
            self.ignored += 1
            return False
        self._fresh_at = now
        return True

    def ignored_note(self, now: float) -> str | None:
        """What to log for a command just ignored, or None while it may still be in flight: within a
        deadline of the last fresh one, it answers a state from before the plant left ARMED."""
        if now - self._fresh_at <= self.deadline_s * (1 + 1e-9):
            return None
        return f"command ignored: the plant is {self.state} ({self.reason})"

    def check(self, now: float) -> str | None:
        """Once per period: the deadline's and the hold's verdicts. Returns the reason if either stopped
        the plant (or ended its hold) now."""
        if self.holding and now >= self._hold_end - 1e-9:
            self.state = DISARMED
            self._hold_end = math.inf
            self._say(f"{HOLD_TIMEOUT_REASON}: nobody armed within {self.hold_timeout_s:g} s of the stop: torque off")
            return self.reason
        if not self.armed:
            return None
        age = now - self._fresh_at
        if age <= self.deadline_s * (1 + 1e-9):  # cycles x period: exactly 3 periods must not trip on rounding
            return None
        self.deadline_trips += 1
        self._deadline_stop = True
        periods = age * self.deadline_periods / self.deadline_s
        self.disarm(f"{DEADLINE_CAUSE}: no fresh command for {periods:.0f} periods ({age:.3f} s of the plant's "
                    f"cycles; the deadline is {self.deadline_periods:g} periods)", now)
        return self.reason

    def fault(self, source: str, code: int, text: str) -> bool:
        """Raise a fault (idempotent per source+code); returns True if it is new."""
        if any(f.source == source and f.code == code for f in self.faults):
            return False
        f = Fault(source, code, text)
        self.faults.append(f)
        self.state = FAULT
        self._hold_end = math.inf
        self.recover_to = ()
        self._say(f"fault: {f}")
        return True

    def clear_fault(self, source: str) -> bool:
        """The cause behind ``source`` is gone; True if that cleared the last fault (now DISARMED)."""
        before = len(self.faults)
        self.faults = [f for f in self.faults if f.source != source]
        if before != len(self.faults):
            self.history.append(f"fault cleared: {source}")
        if not self.faults and self.state == FAULT:
            self.state = DISARMED
            self._say(f"fault cleared ({source}): disarmed until armed")
            return True
        return False
