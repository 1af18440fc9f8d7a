"""What the driver sends, whatever the controller asks: torque, rate and position limits,
bad and stale commands. Pure: no ROS, no I/O; the node feeds it one call per period.

Rules (each reported in ``CommandResult.events``):

- Not armed, or no command since the arming: zero torque, and the held command is dropped,
  so a re-arming never applies a command from before it. The command deadline (no fresh
  command for 3 periods: zero torque and disarmed) is the engagement's rule,
  ``uwarm_core.engagement``, shared with the sim; dropping to zero is the fail-safe direction
  (the arm is nearly neutrally buoyant), ramping down would keep a dead controller's torque.
- A non-finite value or a wrong joint count: the command is refused and the last output
  is held (never a jump to whatever the garbage decodes to).
- |torque| above the actuator limit: clipped to the limit.
- Changes faster than the rate limit: slewed at the limit, so a step from the controller
  becomes a ramp (gear and structure see no torque step).
- Joint beyond a position limit: torque pushing further out is removed, torque back in
  passes. Arming there is refused (``outside``); the recovery arming brings the arm back to
  ``inside_pose`` first.
- Joint that could no longer stop inside its limits (``predicted_stop``): the driver stops the
  plant, and the drives hold the arm on their own loop. Cutting the torque at the limit is too late
  for an arm in motion, judged on a state a period old: it coasts on by radians (docs/decisions.md,
  "A stop before a position limit").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any


@dataclass(frozen=True)
class Limits:
    torque: tuple[float, ...]          # N m per actuator (|tau| <= torque[i])
    rate: tuple[float, ...]            # N m/s per actuator
    position_min: tuple[float, ...]    # rad
    position_max: tuple[float, ...]    # rad
    period: float                      # s, the control period
    recover_margin: float = 0.05       # rad inside a limit that a recovery returns a joint to
    stop_deceleration: tuple[float, ...] | None = None  # rad/s^2 the drives' hold stops a joint at; None: no stop
    stop_lag_s: float | None = None    # s from a state's sampling to the drives holding, at most; None: computed

    def __post_init__(self) -> None:
        n = len(self.torque)
        for name in ("rate", "position_min", "position_max"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"limits.{name} needs {n} values")
        if any(not (t > 0 and math.isfinite(t)) for t in self.torque + self.rate):
            raise ValueError("torque and rate limits must be positive and finite")
        if any(lo >= hi for lo, hi in zip(self.position_min, self.position_max, strict=True)):
            raise ValueError("position_min must be below position_max")
        if not self.period > 0:
            raise ValueError("period must be > 0")
        if self.stop_deceleration is not None and (len(self.stop_deceleration) != n
                                                   or not all(a > 0 for a in self.stop_deceleration)):
            raise ValueError(f"limits.stop_deceleration needs {n} positive values")

    @property
    def n(self) -> int:
        return len(self.torque)

    @property
    def lag_s(self) -> float:
        """The stop's lag: ``stop_lag_s`` as given, else ``stop_lag`` without a line's wire time."""
        return self.stop_lag_s if self.stop_lag_s is not None else stop_lag(self.period, 0.0)

    def with_link(self, link_s: float) -> Limits:
        """These limits on a transport whose wire takes ``link_s`` from a command to its answer: a computed
        lag counts it, a given one stays."""
        return self if self.stop_lag_s is not None else replace(self, stop_lag_s=stop_lag(self.period, link_s))


def stop_lag(period: float, link_s: float) -> float:
    """The longest time from a state's sampling to the drives holding: the state is up to a period old
    when the driver judges it (more on a slow line: ``link_s``, the link's sample to torque), and the
    stop goes out with the next cycle's command, up to a period later."""
    return 2.0 * period + link_s


def limits_from_params(p: Mapping[str, Any], n: int, period: float) -> tuple[Limits, list[str]]:
    """The driver's limits from its parameters, and a warning per limit stricter than the arm's.

    ``limits.torque`` / ``limits.torque_rate`` default to ``arm.torque_limit`` /
    ``arm.torque_rate_limit`` (config/arm.yaml), which every controller also saturates and
    slews to, so on a healthy loop this filter never acts and the controller's observer knows
    the torque applied. Stricter values are allowed (commissioning) but reported: the
    controllers do not know them.
    """
    from uwarm_core.model import ARM

    from .driver_params import LIMITS

    arm_torque = tuple(ARM["arm.torque_limit"].read(p, n=n))
    arm_rate = tuple(ARM["arm.torque_rate_limit"].read(p, n=n))
    torque = tuple(LIMITS["limits.torque"].read(p, arm_torque, n=n))
    rate = tuple(LIMITS["limits.torque_rate"].read(p, arm_rate, n=n))
    warnings = [f"{key} {list(mine)} is stricter than the arm's {list(arm)} ({arm_key}): the controllers do "
                "not know it, and their observers will see torque they did not get"
                for key, arm_key, mine, arm in (("limits.torque", "arm.torque_limit", torque, arm_torque),
                                                ("limits.torque_rate", "arm.torque_rate_limit", rate, arm_rate))
                if any(a < b for a, b in zip(mine, arm, strict=True))]
    limits = Limits(
        torque=torque, rate=rate,
        position_min=tuple(LIMITS["limits.position_min"].read(p, n=n)),
        position_max=tuple(LIMITS["limits.position_max"].read(p, n=n)),
        period=period, recover_margin=LIMITS["limits.recover_margin"].read(p),
        stop_deceleration=tuple(LIMITS["limits.stop_deceleration"].read(p, n=n))
        if LIMITS["limits.predictive_stop"].read(p) else None,
        stop_lag_s=LIMITS["limits.stop_lag_s"].read(p) if "limits.stop_lag_s" in p else None)
    return limits, warnings


def outside(limits: Limits, q: Sequence[float], names: Sequence[str]) -> list[str]:
    """Each joint of ``q`` outside ``limits.position_min/max``, named with its position and the limit."""
    out = []
    for name, x, lo, hi in zip(names, q, limits.position_min, limits.position_max, strict=True):
        if x < lo:
            out.append(f"{name} at {x:.3f} rad is below limits.position_min {lo:g} rad")
        elif x > hi:
            out.append(f"{name} at {x:.3f} rad is above limits.position_max {hi:g} rad")
    return out


def predicted_stop(limits: Limits, q: Sequence[float], dq: Sequence[float], names: Sequence[str]) -> str | None:
    """Why the plant must stop now, or None: a joint inside its limits, moving out, that would not stop
    inside them if the drives began holding ``stop_lag_s`` from now (at its velocity until then, then
    at ``stop_deceleration``). A joint already outside is the outward-torque rule's (a recovery
    starts there)."""
    if limits.stop_deceleration is None:
        return None
    for name, x, v, lo, hi, a in zip(names, q, dq, limits.position_min, limits.position_max,
                                     limits.stop_deceleration, strict=True):
        if not (lo <= x <= hi and math.isfinite(v)) or v == 0.0:
            continue
        stop = x + v * limits.lag_s + v * abs(v) / (2.0 * a)
        edge, key = (hi, "limits.position_max") if v > 0 else (lo, "limits.position_min")
        if (stop - edge) * v > 0:
            return (f"{name} at {x:.3f} rad moving {v:+.2f} rad/s would stop at {stop:.2f} rad, past {key} {edge:g} "
                    f"rad (held {limits.lag_s * 1e3:.0f} ms from its state, then {a:g} rad/s^2)")
    return None


def inside_pose(limits: Limits, q: Sequence[float]) -> tuple[float, ...]:
    """``q`` with every joint outside its limits brought ``recover_margin`` inside (the others kept);
    a range narrower than two margins gives its middle."""
    pose = []
    for x, lo, hi in zip(q, limits.position_min, limits.position_max, strict=True):
        m = min(limits.recover_margin, 0.5 * (hi - lo))
        pose.append(lo + m if x < lo else hi - m if x > hi else float(x))
    return tuple(pose)


@dataclass
class CommandResult:
    torque: list[float]
    events: list[str] = field(default_factory=list)


class CommandFilter:
    """One call per period: ``step(armed, q)`` gives the torque to send."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.output = [0.0] * limits.n
        self.command: list[float] | None = None
        self.refused = 0

    def check(self, effort: Sequence[float]) -> tuple[list[float], str | None]:
        """A controller command as floats, and why it is refused (None: valid); counts refusals."""
        """A controller command; returns why it was refused, or None."""
        values = [float(v) for v in effort] if effort is not None else []
        if len(values) != self.limits.n:
            self.refused += 1
            return values, f"command has {len(values)} values, expected {self.limits.n}: holding last output"
        if not all(math.isfinite(v) for v in values):
            self.refused += 1
            return values, f"non-finite command {values}: holding last output"
        return values, None

    def submit(self, values: Sequence[float]) -> None:
        """A command checked valid and accepted by the engagement: the one to apply."""
        self.command = [float(v) for v in values]

    def step(self, armed: bool, q: Sequence[float] | None = None) -> CommandResult:
        lim = self.limits
        res = CommandResult([0.0] * lim.n)
        if not armed or self.command is None:
            self.output = [0.0] * lim.n
            self.command = None  # a re-arming starts from a fresh command, never a held one
            return res
        for i, want in enumerate(self.command):
            tau = want
            if abs(tau) > lim.torque[i]:
                tau = math.copysign(lim.torque[i], tau)
                res.events.append(f"joint {i + 1}: {want:.3f} N m clipped to {tau:.3f} N m")
            outward = q is not None and ((q[i] >= lim.position_max[i] and tau > 0)
                                         or (q[i] <= lim.position_min[i] and tau < 0))
            if outward:
                res.events.append(f"joint {i + 1}: at position limit ({q[i]:.3f} rad): outward torque removed")
                tau = 0.0
            step = lim.rate[i] * lim.period
            prev = self.output[i]
            if abs(tau - prev) > step:
                tau = prev + math.copysign(step, tau - prev)
            res.torque[i] = tau
        self.output = list(res.torque)
        return res
