"""The control loop's logic as one pure object (no ROS): what a host feeds it, what it answers.

A host (adrc_node; driver_node, composed; the offline runs of uwarm_lab.offline) converts its
inputs to plain values and calls :class:`ControlLoop`: messages through ``on_state`` /
``on_reference`` (joints by name, checked), values already in the loop's joint order through
``take_state`` / ``take_reference``. Every call that can produce a torque returns a
:class:`Command` (or None) for the host to send. Times are passed in: stamps and the host
clock's now in ns (sim time on sim graphs), a steady time in s for the loop's own liveness.

- **Reference matching by stamp** (``reference_sync``: ``exact`` on sim graphs, ``latest`` on
  the rig; uwarm_control.reference_match). A state without its reference waits, pending.
- **Engagement:** while the plant is not armed no torque is commanded and the controller is
  re-initialized from each measured state, so nothing winds up while the drives are off; at an
  arming (a new epoch) it takes over from zero torque where the arm is and answers the latest
  state at once. The observer is fed the torque the plant reports it applied (the state's effort).
- **Stale states:** none for ``stale_periods`` periods of the host clock: one zero-torque
  command, then none until states return, then a fresh start from where the arm is.
- **Bumpless changes:** :meth:`ControlLoop.propose` builds every hosted controller from the
  parameters plus the change, refuses it with the reason on any ConfigError (the running one
  untouched), else the new one takes over at the next sample through ``reset_bumpless``.
- **The guard** (``uwarm_control.guard``): every torque the law commands goes through the
  robustness study's limit-cycle rule, online; on a detection the loop takes the configured
  reaction (``guard.reaction``: the fallback gains through the same ``reset_bumpless`` path, the
  reference held, or zero torque and silence for the plant's deadline), until the next arming
  or an accepted parameter change.
- A stamp already commanded (a lockstep resend) gets the same command, the law stepped once;
  a stamp that goes back is a new run (references dropped, controller re-initialized);
  non-finite and repeated states (uwarm_control.repeated_state) are counted, the last command held.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from typing import Any, Literal, NamedTuple

import numpy as np
from uwarm_core.config import RATE_KEY, ConfigError, control_rate_hz, get_str, period_s
from uwarm_core.engagement import ARMED
from uwarm_core.events import EventSink, python_logging
from uwarm_core.identified import nominal_model
from uwarm_core.loop_stats import ERROR, OK, WARN, LoopStats
from uwarm_core.names import joint_order
from uwarm_core.params import Param, ParamGroup

from . import registry
from .adrc import AdrcInternals
from .base import RHO, Controller
from .guard import ARMED_AGAIN, Detection, Guard, GuardConfig, Reactions
from .loop_laws import LoopLaws
from .reference_match import SYNCS, Reference, References
from .repeated_state import RepeatGate

FIXED_KEYS = frozenset({RATE_KEY, "reference_sync", "arm.joint_names"})  # cannot change at run time
LOOP_RUNNER = ParamGroup("the control loop (uwarm_control.loop_runner, hosted by adrc_node or driver_node)", (
    Param("controller", "str", registry.DEFAULT, "the running controller; switchable while running (bumpless)",
          choices=registry.names(), read_only=False),
    Param("reference_sync", "str", "latest", "exact: the reference of the state's stamp (one clock, sim graphs); "
          "latest: the newest one, extrapolated to the state's stamp (the rig)", choices=SYNCS),
    Param("stale_periods", "float", 3.0, "no joint state for this many periods: one zero command, then none "
          "until states return", lo=1.0, hi=100.0),
))

log_event = python_logging("uwarm_control.loop")  # the default sink (a node gives its ROS logger)


class Command(NamedTuple):
    """A torque command for the host to send (immutable; a tuple, not a frozen dataclass: one is made
    every period, and a sweep's offline runs make millions).

    ``kind``: ``law`` (the controller's answer to the state stamped ``stamp_ns``), ``resend``
    (that same answer again, for a state whose stamp was already answered) or ``zero`` (the
    stale stop, stamped with the host's now; or the guard's disarm, stamped as the state it
    answers). ``received_s``: the host's receipt time of the state answered, as given to
    :meth:`ControlLoop.on_state` (for its latency measurement).
    """

    stamp_ns: int
    effort: tuple[float, ...]
    controller: str
    seq: int
    kind: Literal["law", "resend", "zero"] = "law"
    received_s: float = math.nan


class _State(NamedTuple):
    stamp: int
    q: np.ndarray
    dq: np.ndarray
    applied: np.ndarray | None
    received_s: float


class ControlLoop:
    """Reference matching, engagement, staleness and bumpless switching of one control loop.

    ``params``: the node's flat parameters (arm, controllers, ``reference_sync``,
    ``stale_periods``, ``loop.rate_hz``); a ConfigError names a bad key. ``on_event(level,
    text)`` receives what to log; ``on_ready()`` is called once, when a state and a reference
    have both been seen (an arming can then be answered). ``stats``: the loop's timing (the
    runner records its errors there; the host its latency and ticks). ``steady()``: seconds on a
    steady clock, for throttling log lines only. ``hosted``: the controllers it may switch to (None:
    every registered one the parameters build; an offline run hosts its one). ``warm_up``: run each
    hosted law once first (a node's first armed sample must not pay a kernel's first call). Not
    thread-safe: the host serializes calls (``propose`` takes the host's lock for its commit).

    Over ~200 lines on purpose: every input (a state, a reference, an arming, a switch) meets one
    per-sample decision whose invariants (which law commands, from which state) must stay in one
    place; the parts with a job of their own are modules already (reference_match, loop_laws, guard).
    """

    def __init__(self, params: Mapping[str, Any], *, on_event: EventSink | None = None,
                 on_ready: Callable[[], None] | None = None, stats: LoopStats | None = None,
                 steady: Callable[[], float] = time.monotonic, warm_up: bool = True,
                 hosted: Sequence[str] | None = None) -> None:
        p = dict(params)
        self.model = nominal_model(p)  # the controllers' nominal model (arm.* or an identified overlay)
        self.joints = list(self.model.joint_names)
        self.rate_hz = control_rate_hz(p)
        self.dt = period_s(self.rate_hz)
        self.sync = LOOP_RUNNER["reference_sync"].read(p)
        self.stale_periods = LOOP_RUNNER["stale_periods"].read(p)
        self.params = p
        self.on_event = on_event or log_event
        self.on_ready = on_ready
        self.stats = stats if stats is not None else LoopStats(self.dt)
        self.steady = steady
        active = LOOP_RUNNER["controller"].read(p)
        self.laws = LoopLaws(self.model, self.dt)
        self.controller: Controller = self.laws.make(active, p)
        laws: dict[str, Controller] = {}  # every hosted law its parameters build: the switchable set
        for name in registry.names() if hosted is None else hosted:
            # The running law, just built, stands for its own name unless the warm-up needs a fresh one.
            law = self.controller if name == active and not warm_up else self.laws.build(name, p)
            if law is not None:
                laws[name] = law
        self.available = list(laws)
        self.guard = Guard(GuardConfig.read(p, self.dt), self.joints, self.model.torque_limit)
        # The guard's fallback is refused at start-up, not at the detection; with the guard off it never runs
        # (an offline study's loop spares its build), and propose() checks a change that turns it on.
        fallback = [self.laws.fallback(p)] if self.guard.config.enabled else []
        if warm_up:
            self.laws.warm_up([*laws.values(), *fallback], p, len(self.joints))
        self.reactions = Reactions(self.guard, self.laws.fallback, self.on_event)  # the held reference, the halt
        self.next_controller: Controller | None = None  # takes over, bumpless, at the next sample
        self.refs = References(self.sync)
        self.pending: _State | None = None
        self.last_seen: _State | None = None  # the newest accepted state
        self.plant_state = "unknown"  # the plant's engagement, until its latched state arrives
        self.plant_epoch = 0
        self.ready = False  # it has had a state and a reference to answer it with
        self.last_stamp: int | None = None
        self.last_command: Command | None = None
        self.started = False
        self.seq = 0
        self.refused = 0
        self.repeats = RepeatGate(self.dt)
        self._order_of: tuple[tuple[str, ...], np.ndarray | None] = ((), None)  # _order's last names
        self.last_state_ns: int | None = None  # host clock at the last armed state, for staleness
        self._last_check: float | None = None  # steady time of the last stale check (our own liveness)
        self.stale = False
        self.param_changes = 0
        self._change_logged = (-math.inf, 0)  # (steady time, param_changes) of the last "accepted" line
        self._logged: dict[str, float] = {}  # steady time of each throttled line's last showing
        g = self.guard.config
        self.on_event("info", f"controller '{self.controller.name}' at {self.rate_hz:g} Hz, reference sync "
                              f"'{self.sync}', rho {RHO.read(p)}; switchable to {', '.join(self.available)}; guard "
                              + (f"on: {g.reversals} reversals in {g.window_s:g} s -> {g.reaction}" if g.enabled
                                 else "off"))

    # ------------------------------------------------------------------ what a host reads
    @property
    def plant_armed(self) -> bool:
        return self.plant_state == ARMED

    def health(self) -> tuple[int, str] | None:
        """A diagnostic level and message that override the loop's timing, or None."""
        if self.stale:
            return ERROR, "no joint state: not commanding"
        if self.guard.reaction is not None and self.guard.last is not None:
            return (ERROR if self.reactions.halted else WARN), self.guard.last.text
        if not self.plant_armed:
            return OK, f"plant {self.plant_state}: not commanding"
        return None

    def status(self) -> dict[str, Any]:
        """The loop's state for /diagnostics."""
        return {"controller": self.controller.name, "stale": self.stale, "plant": self.plant_state,
                "plant_epoch": self.plant_epoch, "ready": self.ready, "refused_states": self.refused,
                "repeated_states": self.repeats.count, "parameter_changes": self.param_changes, **self.guard.status()}

    def internals(self) -> AdrcInternals | None:
        """The running ADRC's TD, ESO and law values of its last update (None for the baselines)."""
        s = getattr(self.controller, "internals", None)
        return s if isinstance(s, AdrcInternals) else None

    # ------------------------------------------------------------------ inputs
    def on_engagement(self, state: str, epoch: int, reason: str = "") -> Command | None:
        """The plant's latched engagement: command only while it is armed, from zero at each arming."""
        was = self.plant_armed
        new_epoch = state == ARMED and (not was or epoch != self.plant_epoch)
        self.plant_state, self.plant_epoch = str(state), int(epoch)
        if new_epoch:
            self.started, self.stale = False, False
            self.last_command = None
            self._release(ARMED_AGAIN)
            self.on_event("info", f"plant armed (epoch {epoch}): taking over from zero torque where the arm is")
            if self.pending is None and self.last_seen is not None:
                self.pending = self.last_seen  # answer the newest state now, not a period later
                return self._try_compute()
        elif was and not self.plant_armed:
            self.started, self.pending, self.stale = False, None, False
            self.last_command = None
            self.on_event("info", f"plant {state} ({reason}): not commanding; following the measured state")
        return None

    def _new_run(self) -> None:
        """Nothing of the run before applies: its references, its stamps, its statistics; the
        controller starts again from the next state (``started``)."""
        self.stats.restart()
        self.refs.clear()
        self.started = False
        self.last_stamp, self.last_command = None, None

    def forget_plant(self) -> None:
        """Another plant is followed now (uwarm_core.plant_source): a new run, as when time goes back,
        and no state seen of the one before may answer this one's arming."""
        self._new_run()
        self.pending, self.last_seen = None, None

    def on_reference(self, stamp_ns: int, names: Sequence[str], qd: Sequence[float], dqd: Sequence[float],
                     ddqd: Sequence[float]) -> Command | None:
        """A reference message; it may complete a pending state (the answer is returned)."""
        order = self._order(names)
        if order is None:
            self._throttled("ref-joints", 2.0, "warning",
                            f"reference for joints {list(names)} ignored; expected {self.joints}")
            return None
        ref = (np.asarray(qd, dtype=float)[order], np.asarray(dqd, dtype=float)[order],
               np.asarray(ddqd, dtype=float)[order])
        if not np.isfinite(np.concatenate(ref)).all():
            self._throttled("ref-finite", 2.0, "warning", "non-finite reference ignored")
            return None
        return self.take_reference(int(stamp_ns), ref)

    def take_reference(self, stamp_ns: int, ref: Reference) -> Command | None:
        """A reference sample in the loop's joint order, finite (``on_reference`` makes one of a message;
        a host whose values are already so, the offline loop, gives it here)."""
        self.refs.add(stamp_ns, ref)
        if not self.ready:
            self._check_ready()
        return self._try_compute() if self.pending is not None else None  # usually nothing is pending

    def on_state(self, stamp_ns: int, names: Sequence[str], q: Sequence[float], dq: Sequence[float],
                 effort: Sequence[float], now_ns: int, received_s: float = math.nan) -> Command | None:
        """A measured joint state (``dq``, ``effort`` may be empty); the answer, if it can be given now.

        ``now_ns``: the host clock (staleness is judged on it); ``received_s``: the host's receipt
        time, handed back in the command for the host's latency measurement.
        """
        stamp = int(stamp_ns)
        if stamp == self.last_stamp and self.last_command is not None:
            return self.last_command._replace(kind="resend")  # lockstep resend: same answer, no second step
        names = list(names)
        order = self._order(names)
        qa = np.asarray(q, dtype=float)
        if order is None or len(qa) != len(names) or not np.isfinite(qa := qa[order]).all():
            self.refused += 1
            self.stats.error(f"joint state refused (#{self.refused})")
            self._throttled("state-refused", 1.0, "warning",
                            f"joint state refused (#{self.refused}): names {names}, position {list(q)}; "
                            "holding the last command")
            return None
        dqa = np.asarray(dq, dtype=float)[order] if len(dq) == len(names) else np.full(len(qa), np.nan)
        ea = np.asarray(effort, dtype=float)[order] if len(effort) == len(names) else None
        applied = ea if ea is not None and np.isfinite(ea).all() else None
        return self.take_state(stamp, qa, dqa, applied, now_ns, received_s)

    def take_state(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray, applied: np.ndarray | None, now_ns: int,
                   received_s: float = math.nan) -> Command | None:
        """A joint state in the loop's joint order, ``q`` finite (``on_state`` makes one of a message; a
        host whose values are already so, the offline loop, gives it here); ``applied``: the plant's
        report of the torque it applied, or None."""
        last = self.last_stamp
        if last is not None and stamp_ns <= last:  # (one test in the usual case: a later stamp)
            if stamp_ns == last and self.last_command is not None:
                return self.last_command._replace(kind="resend")
            if stamp_ns < last:
                # Time went back: a new run (the sim restarted at t = 0; on the rig, a clock step).
                # Nothing of the old one applies: its references, its observer state.
                self.on_event("warning", f"joint state stamp went back from {last / 1e9:.3f} s to "
                                         f"{stamp_ns / 1e9:.3f} s: a new run; controller re-initialized from "
                                         "where the arm is, old references dropped")
                self.stats.error("state stamp went back: controller re-initialized")
                self._new_run()
        state = _State(stamp_ns, q, dq, applied, received_s)
        self.last_seen = state
        if self.plant_state != ARMED:
            # No torque reaches the arm: nothing may integrate. Start from here when it is armed.
            self.controller.reset(state.q)
            self.started, self.pending, self.last_state_ns = False, None, None
            self._check_ready()
            return None
        self.last_state_ns = int(now_ns)
        if self.stale:
            self.stale = False
            self.started = False  # re-initialize the controller from where the arm is now
            self.on_event("info", "joint states are back: resuming control")
        self.pending = state
        return self._try_compute()

    def _order(self, names: Sequence[str]) -> np.ndarray | None:
        """The indices that put ``names`` into the loop's joint order (None: a joint missing), kept
        for the names last seen: every message of a run names its joints alike."""
        key = tuple(names)
        if key != self._order_of[0]:
            order = joint_order(list(key), self.joints)
            self._order_of = (key, None if order is None else np.array(order, dtype=np.intp))
        return self._order_of[1]

    def check_stale(self, now_ns: int, steady_s: float) -> Command | None:
        """Call every period: no joint state for more than ``stale_periods`` periods of the host
        clock (``now_ns``) gives one zero-torque command, and none after it until states return."""
        last, self._last_check = self._last_check, steady_s
        if last is None or steady_s - last > 2 * self.dt:
            # This check itself did not run (the process was stopped or starved): what is queued is
            # taken first, then judged; a gap that is ours is not the plant's.
            return None
        if self.stale or self.last_state_ns is None or not self.plant_armed:
            return None
        age = (now_ns - self.last_state_ns) / 1e9
        if age <= self.stale_periods * self.dt:
            return None
        self.stale = True
        self.pending = None
        self.seq += 1
        cmd = Command(int(now_ns), (0.0,) * len(self.joints), self.controller.name, self.seq, "zero")
        self.last_command = None
        self.stats.error(f"no joint state for {age:.3f} s: zero torque, not commanding")
        self.stats.restart()  # the gap is reported as this error, not as jitter
        self.on_event("error", f"no joint state for {age:.3f} s (> {self.stale_periods:g} periods): "
                               "commanded zero torque and stopped commanding until states return")
        return cmd

    def propose(self, changes: Mapping[str, Any],
                lock: AbstractContextManager[Any] | None = None) -> tuple[bool, str]:
        """Validate a run-time parameter change by building the controllers it implies; refuse on any
        error, with the reason (naming the key). Built outside ``lock``, swapped in under it."""
        changes = dict(changes)
        fixed = sorted(set(changes) & FIXED_KEYS)
        if fixed:
            return False, f"{fixed} cannot change at run time"
        candidate = {**self.params, **changes}
        try:
            name = get_str(candidate, "controller", self.available, LOOP_RUNNER["controller"].default)
            # Every hosted controller must stay valid, not only the active one: a later switch
            # must never meet gains that were accepted without a check.
            built = {n: self.laws.make(n, candidate) for n in self.available}
            GuardConfig.read(candidate, self.dt)
            self.laws.fallback(candidate)
        except ConfigError as exc:
            self.on_event("warning", f"parameter change {changes} refused: {exc}")
            return False, str(exc)
        with lock if lock is not None else nullcontext():
            self.params = candidate
            self.next_controller = built[name]
            self.param_changes += 1
            self._release("a parameter change was accepted")
        # One line per second at most: a tuning script at 100 changes/s must not make the log (and /rosout,
        # recorded) the host's main load. Every change is on /parameter_events.
        now = self.steady()
        if now - self._change_logged[0] >= 1.0:
            more = self.param_changes - self._change_logged[1] - 1
            self.on_event("info", f"parameter change {changes} accepted: '{name}' takes over at the next sample"
                                  + (f" ({more} more accepted since the last such line)" if more else ""))
            self._change_logged = (now, self.param_changes)
        return True, ""

    # ------------------------------------------------------------------ the loop
    def _try_compute(self) -> Command | None:
        if self.pending is None:
            return None
        if self.reactions.halted:
            self.pending = None
            return None  # the guard disarmed: silence, until the next arming
        stamp, q, dq, applied, received_s = self.pending
        held = self.reactions.held
        ref = held if held is not None else self.refs.match(stamp)
        if ref is None:
            return None  # wait for the reference of this instant
        self.pending = None
        qd, dqd, ddqd = ref
        if self.next_controller is not None:
            new, self.next_controller = self.next_controller, None
            if self.started and self.last_command is not None:
                new.reset_bumpless(q, dq, np.asarray(self.last_command.effort), qd, dqd, ddqd)
            else:
                self.started = False  # nothing to take over from: it starts below
            self.controller = new
        if not self.started:
            # From zero torque where the arm is: reset() starts the slew at zero (no first command steps past the
            # slew limit), and the plant's report of the torque before it is not this controller's to correct.
            self.controller.reset(q)
            self.started = True
            self.guard.restart()  # the torque starts from zero here: that step is no increment
        tau = self.repeats.step(self.controller, q, dq, qd, dqd, ddqd, applied)
        self.seq += 1
        cmd = Command(stamp, tuple(tau.tolist()), self.controller.name, self.seq, "law", received_s)
        if (detection := self.guard.observe(tau, stamp)) is not None:
            cmd = self._react(detection, cmd, qd)
        self.last_stamp, self.last_command = stamp, cmd
        return cmd

    # ------------------------------------------------------------------ the guard's reactions
    def _react(self, d: Detection, cmd: Command, qd: np.ndarray) -> Command:
        """Take the guard's reaction from the next sample (disarm: from this one)."""
        law = self.reactions.react(d, qd, self.params)
        if self.reactions.halted:
            self.next_controller = None
            return cmd._replace(effort=(0.0,) * len(self.joints), kind="zero")
        if law is not None:
            self.next_controller = law
        return cmd

    def _release(self, why: str) -> None:
        """The guard's reaction ends (guard.Reactions.release); the parameters' controller takes over
        from the fallback, unless a change already brings one."""
        if self.reactions.release(why, self.params, self.dt) and self.next_controller is None:
            self.next_controller = self.laws.make(self.controller_name, self.params)

    @property
    def controller_name(self) -> str:
        """The controller the parameters name (the guard's fallback runs in its place)."""
        return LOOP_RUNNER["controller"].read(self.params)

    def _check_ready(self) -> None:
        if not self.ready and self.last_seen is not None and self.refs:
            self.ready = True
            if self.on_ready is not None:
                self.on_ready()

    def _throttled(self, key: str, period_s: float, level: str, text: str) -> None:
        """``text`` at most once per ``period_s`` for each ``key`` (as rclpy's throttle_duration_sec)."""
        now = self.steady()
        if now < self._logged.get(key, -math.inf) + period_s:
            return
        self._logged[key] = now
        self.on_event(level, text)
