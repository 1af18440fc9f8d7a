"""The loop's runtime guard: the robustness study's limit-cycle rule, online, and what to do about it.

Pure (no ROS). ``ControlLoop`` feeds every torque it commands to :meth:`Guard.observe`; the rule
is ``uwarm_control.limit_cycle``'s (the study's classifier runs the same code), over the last
``guard.window_s`` s. On a detection the guard answers the reaction to take, and the loop takes it:

- ``fallback``: ADRC (linear ESO, linear law) with the fallback bandwidths
  ``guard.fallback.eso.omega_o`` / ``guard.fallback.law.omega_c`` takes over at the next sample,
  bumpless (the loop's ``reset_bumpless`` path), on the same reference;
- ``hold``: the same fallback law, and the loop's reference holds where it was at the detection,
  at rest (the incoming references are not followed): the arm is kept up against gravity and
  buoyancy by a law with a large delay margin, and nothing moves it on;
- ``disarm``: one zero-torque command, then none: the plant's command deadline
  (``plant.deadline_periods``) disarms it with zero torque. Under gravity that lets the arm sink.

A detection while a reaction is in force escalates to the next, fallback -> hold -> disarm: a
safety net that did not catch gives way to the last resort. It is counted from one window after
the reaction: the take-over from a cycling arm rings down for about a second (in HIL, 30 ms of
delay: 5-8 reversals in 1.2 s), and that is the new law's transient, not its cycle.

The reaction stays in force until a person acts: the next arming, or an accepted run-time
parameter change (the gains are a person's again); the guard then watches afresh.

Default reaction ``hold``: at the pool a limit cycle means the plant is not the one the gains
were tuned for. Holding stops the motion the operator asked for (the least the loop can be asked
to do) without dropping the arm, which ``disarm`` would; ``fallback`` goes on moving the arm
along the trajectory on gains that track 6-8x worse (docs/pool.md).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.events import EventSink
from uwarm_core.params import Param, ParamGroup

from .base import COMMAND_DELAY
from .limit_cycle import LC_STEP, ReversalCounter, window_samples
from .reference_match import Reference

REACTIONS = ("fallback", "hold", "disarm")  # in escalation order
WATCHING, OFF = "watching", "off"
ARMED_AGAIN = "armed again"  # the release that ends every reaction, a disarm too
# The fallback set, chosen by its margins (bench/results/guard_rule.md, docs/pool.md "The guard"): the
# linear loop holds any delay of 0-110 ms (a slow line's every state a cycle late: the link's + 50 ms), and
# offline no run of 9 plants (rho 0.7-1.3, friction x0.5-1.8) fails at 0-150 ms on paper_nominal or
# paper_disturbance. Faster observers track better and hold less: 80 / 5 rad/s hold 38 ms.
FALLBACK_OMEGA_O = (8.0, 8.0)  # rad/s
FALLBACK_OMEGA_C = (4.0, 4.0)    # rad/s
# The fallback law is the linear ADRC with these keys replaced (uwarm_control.adrc); its structure is
# pinned too, so a running set's observer order (a commissioned overlay's 4) never reaches it.
# The online threshold: 8 reversals in 2 s (docs/decisions.md "The guard's rule"): on the study's
# 200 variations (seed 0) it fires on 29 of the 31 runs the study calls limit-cycled and on 12 of the
# 160 it passes, all at command delays >= 10 ms; 10 in 2 s misses 6, 4 in 2 s (the study's rate)
# fires on 42 passing runs (transients: the start, Eq. 19's onset).
ONLINE_WINDOW_S = 2.0
ONLINE_REVERSALS = 8
FALLBACK_KEYS = {"guard.fallback.eso.omega_o": "eso.omega_o", "guard.fallback.law.omega_c": "law.omega_c",
                 "guard.fallback.command_delay_s": "loop.command_delay_s"}
FALLBACK_KINDS = {"eso.kind": "linear", "law.kind": "linear", "eso.order": 3}
FALLBACK_GAIN_KEYS = ("guard.fallback.eso.omega_o", "guard.fallback.law.omega_c")

GUARD = ParamGroup("the loop's runtime guard (uwarm_control.guard)", (
    Param("guard.enabled", "bool", True, "detect a torque limit cycle on the commanded torque and react",
          read_only=False),
    Param("guard.reaction", "str", "hold", "on a detection: fallback (the fallback gains take over, bumpless), "
          "hold (the same, the reference held where it is) or disarm (zero torque; the plant's deadline "
          "disarms it); a further detection escalates in that order", choices=REACTIONS, read_only=False),
    Param("guard.window_s", "float", ONLINE_WINDOW_S, "the online rule's window [s] (the study's: the last 5 s "
          "of a run)", lo=0.2, hi=30.0, read_only=False),
    Param("guard.step", "float", LC_STEP, "a torque increment that counts, as a fraction of the joint's torque "
          "limit (the study's rule)", lo=0.0, hi=2.0, lo_open=True, read_only=False),
    Param("guard.reversals", "int", ONLINE_REVERSALS, "reversals of such increments within the window that make "
          "a limit cycle (the study's: 10 in 5 s)", lo=2, hi=10000, read_only=False),
    Param("guard.fallback.eso.omega_o", "floats", FALLBACK_OMEGA_O, "the fallback ADRC's observer bandwidth "
          "[rad/s]", lo=0.0, hi=1e5, lo_open=True, n=2, read_only=False),
    Param("guard.fallback.law.omega_c", "floats", FALLBACK_OMEGA_C, "the fallback ADRC's controller bandwidth "
          "[rad/s]", lo=0.0, hi=1e5, lo_open=True, n=2, read_only=False),
    Param("guard.fallback.command_delay_s", "float", 0.0, "the delay the fallback ADRC models (0: no prediction, "
          "what the fallback set was chosen with; a predictor on a delay that proved wrong costs the fallback its "
          "margin) [s]", lo=0.0, hi=0.5, read_only=False),
), "guard", ("guard.",))


@dataclass(frozen=True)
class GuardConfig:
    enabled: bool
    reaction: str
    window_s: float
    step: float
    reversals: int
    window: int  # torque samples in the window at the loop's period

    @classmethod
    def read(cls, params: Mapping[str, Any], dt: float) -> GuardConfig:
        """The guard's keys, validated (a ConfigError names the key and its allowed range)."""
        v = GUARD.read(params)
        n = window_samples(v["guard.window_s"], dt)
        most = n - 2  # reversals a window of n samples can hold
        if v["guard.reversals"] > most:
            raise ConfigError(f"config key 'guard.reversals' = {v['guard.reversals']} is out of range; allowed "
                              f"range [2, {most}] (guard.window_s {v['guard.window_s']:g} s is {n} periods)")
        return cls(v["guard.enabled"], v["guard.reaction"], v["guard.window_s"], v["guard.step"],
                   v["guard.reversals"], n)


def fallback_params(params: Mapping[str, Any]) -> dict[str, Any]:
    """The loop's parameters with the fallback's gains in place of the running ones (the linear ADRC)."""
    def value(g: str) -> Any:
        v = GUARD[g].read(params)
        return list(v) if isinstance(v, (list, tuple)) else v

    return {**params, **FALLBACK_KINDS, **{key: value(g) for g, key in FALLBACK_KEYS.items()}}


def fallback_must_hold_s(params: Mapping[str, Any], dt: float) -> float:
    """The longest delay the fallback's linear loop must hold, from no delay up: the running loop's own
    model (``loop.command_delay_s``) plus one period. The fallback takes over when the running gains
    cycle, most often on a delay longer than they model; a state a whole cycle late is the commonest
    such delay (a line whose answer comes after the driver's wait: uwarm_driver.cycle_timing)."""
    return float(COMMAND_DELAY.read(params)) + dt


@dataclass(frozen=True)
class Detection:
    """A detection: the reaction to take now, why, and at which state stamp."""

    reaction: str
    stamp_ns: int
    joint: str
    reversals: int
    text: str


class Guard:
    """The rule online over the commanded torque, and the reaction's state (module doc)."""

    def __init__(self, config: GuardConfig, joints: Sequence[str], limit: Sequence[float]) -> None:
        self.joints = list(joints)
        self.limit = [float(x) for x in limit]
        self.detections = 0
        self.last: Detection | None = None
        self.configure(config)

    def configure(self, config: GuardConfig) -> None:
        """New settings (a run-time change): counted afresh, watching again."""
        self.config = config
        self.counter = ReversalCounter(self.limit, config.step, config.window)
        self.reset()

    @property
    def state(self) -> str:
        """off, watching, or the reaction in force."""
        if not self.config.enabled:
            return OFF
        return self.reaction or WATCHING

    def reset(self) -> None:
        """Watching again (an arming, a person's gains): no reaction in force, the window empty."""
        self.reaction: str | None = None
        self.grace = 0  # samples not counted after a reaction (module doc)
        self.counter.clear()

    def restart(self) -> None:
        """The torque starts afresh (the controller reset from zero): its step is no increment."""
        self.counter.clear()

    def observe(self, tau: Sequence[float], stamp_ns: int) -> Detection | None:
        """A commanded torque; a :class:`Detection` when the rule holds now (the reaction to take)."""
        if not self.config.enabled or self.reaction == "disarm":
            return None
        if self.grace > 0:
            self.grace -= 1
            return None
        counts = self.counter.push(tau)
        j = int(np.argmax(counts))
        if counts[j] < self.config.reversals:
            return None
        nxt = self.config.reaction if self.reaction is None else \
            REACTIONS[min(REACTIONS.index(self.reaction) + 1, len(REACTIONS) - 1)]
        again = "" if self.reaction is None else f" again under '{self.reaction}'"
        self.reaction = nxt
        self.detections += 1
        self.counter.clear()  # the reaction's own window starts after its grace
        self.grace = self.config.window
        text = (f"guard: torque limit cycle on {self.joints[j]}{again}: {int(counts[j])} reversals of >= "
                f"{self.config.step:g} x its {self.limit[j]:g} N m limit within {self.config.window_s:g} s "
                f"(at {stamp_ns / 1e9:.3f} s): {nxt}")
        self.last = Detection(nxt, int(stamp_ns), self.joints[j], int(counts[j]), text)
        return self.last

    def status(self) -> dict[str, Any]:
        """For /diagnostics (``guard.*`` keys): state, detections, the last one, the live counts."""
        last = self.last
        return {"guard": self.state, "guard.reaction": self.config.reaction, "guard.detections": self.detections,
                "guard.reversals": [int(c) for c in self.counter.counts], "guard.threshold": self.config.reversals,
                "guard.window_s": self.config.window_s,
                "guard.last": "" if last is None else last.text,
                # As text to the ms: a stamp in wall-clock seconds loses its fraction in a float's 6 digits.
                "guard.last_stamp_s": "" if last is None else f"{last.stamp_ns / 1e9:.3f}"}


class Reactions:
    """What the loop does about its guard's detections, until a person acts (module doc): the fallback
    law's take-over, the held reference, the disarm's silence. ``fallback(params)`` builds the fallback law."""

    def __init__(self, guard: Guard, fallback: Callable[[Mapping[str, Any]], Any], on_event: EventSink) -> None:
        self.guard = guard
        self.fallback = fallback
        self.on_event = on_event
        self.fallback_active = False  # the guard's fallback law is running
        self.held: Reference | None = None  # the hold: the reference at the detection, at rest
        self.halted = False  # the disarm: not commanding until the next arming

    def react(self, d: Detection, qd: np.ndarray, params: Mapping[str, Any]) -> Any:
        """Take ``d``'s reaction from the next sample (disarm: from this one, ``halted``). Returns the law
        to take over at the next sample (the fallback, when it is not running yet), else None."""
        if d.reaction == "disarm":
            self.halted = True
            self.on_event("error", f"{d.text}: commanded zero torque and stopped commanding; the plant's "
                                   "command deadline disarms it (arm again to move)")
            return None
        law = None
        if not self.fallback_active:
            # The loop's own switch path: the next sample takes over bumpless from this torque.
            law = self.fallback(params)
            self.fallback_active = True
        if d.reaction == "hold" and self.held is None:
            self.held = (qd.copy(), np.zeros_like(qd), np.zeros_like(qd))
        where = f", the reference held at {np.round(qd, 3).tolist()} rad" if d.reaction == "hold" else ""
        self.on_event("error", f"{d.text}: the fallback gains take over (bumpless){where}, until the next arming "
                               "or a parameter change")
        return law

    def release(self, why: str, params: Mapping[str, Any], dt: float) -> bool:
        """A person acted (an arming, a parameter change): the reaction ends, the guard watches again.
        A disarm stays until the next arming (a parameter change does not bring the torque back). The
        guard's own settings, changed with the parameters, apply from here. True: the fallback law was
        running, so the parameters' controller is to take over again."""
        if self.halted and why != ARMED_AGAIN:
            return False
        reacting = self.guard.reaction is not None
        if reacting:
            self.on_event("info", f"guard: {why}: the reaction '{self.guard.reaction}' ends; watching again")
        was_fallback = self.fallback_active
        self.fallback_active, self.held, self.halted = False, None, False
        config = GuardConfig.read(params, dt)
        if config != self.guard.config:
            self.guard.configure(config)
        elif reacting:
            self.guard.reset()  # else the window goes on: a tuning script's changes must not blind it
        return was_fallback
