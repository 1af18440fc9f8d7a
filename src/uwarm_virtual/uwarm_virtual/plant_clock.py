"""The plant behind the virtual hardware (both transports). No ROS.

The simulator's own ``make_plant`` of the node's parameters, plus, when
``virtual_plant_files`` names params files (the hil profile passes config/sim.yaml and the
scenario), their ``sim_node`` sections on top: the virtual arm then has the scenario's water,
disturbances, sensors and start pose, as sim_node would. Without them: the node's own
parameters (config/arm.yaml, config/driver.yaml's initial_position).

``PlantClock`` runs that plant on the steady clock, whatever the master does (see there).
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from uwarm_core.config import ConfigError, load_params
from uwarm_core.events import EventSink, python_logging
from uwarm_sim.plant import Plant, make_plant

from .link_timing import LinkTiming, link_timing, with_link_delay
from .virtual_params import VIRTUAL


def virtual_plant_params(p: Mapping[str, Any]) -> dict[str, Any]:
    """The node's params with the ``sim_node`` sections of ``virtual_plant_files`` on top."""
    files = [str(f) for f in VIRTUAL["virtual_plant_files"].read(p) if str(f)]
    params = dict(p)
    if files:
        try:
            params.update(load_params(files, "sim_node"))
        except (OSError, ConfigError) as exc:
            raise ConfigError(f"config key 'virtual_plant_files' = {files}: {exc}") from exc
    return params


def timing_from_files(files: Sequence[str | Path], plant_files: Sequence[str | Path], transport: str
                      ) -> LinkTiming | None:
    """The link timing virtual_hw_node models given its params ``files`` and ``virtual_plant_files``
    (the hil profile: arm.yaml, driver.yaml, the scenario; sim.yaml and the scenario): for a test or a
    benchmark to give the lockstep sim the same delay."""
    node = load_params([str(f) for f in files], "virtual_hw_node")
    return link_timing(virtual_plant_params({**node, "virtual_plant_files": [str(f) for f in plant_files]}), transport)


def virtual_plant(p: Mapping[str, Any], transport: str) -> tuple[Plant, LinkTiming | None]:
    """The virtual arm, and the link timing its hardware models (``link_timing``; None: wire time off,
    the plant's own command delay as in the sim)."""
    params = virtual_plant_params(p)
    timing = link_timing(params, transport)
    return make_plant(with_link_delay(params, timing)), timing


# ---- the plant's own clock ---------------------------------------------------------------------

REST_SPEED = 0.05  # rad/s on every joint: the arm counts as at rest (3 deg/s; the FHA-C's top speed is 6.3 rad/s)
REST_TIME = 1.0    # s of plant time it must stay so before "at rest" is said
MAX_CATCH_UP = 100  # periods stepped per wake-up at most, so a long stall cannot hold the lock for long
PAUSE_PERIODS = 0.5  # the clock's thread woke this much later than it asked: this process was paused

log_event = python_logging(__name__)  # the default sink (the nodes give their ROS logger)


class Sample(NamedTuple):
    """What the hardware reports of a period: the state at its sampling instant, and the torque the
    drives applied then."""

    q: list[float]
    dq: list[float]
    applied: list[float]


def sample_of(plant: Plant) -> Sample:
    return Sample(plant.q.tolist(), plant.dq.tolist(), plant.applied_torque.tolist())


class PlantClock:
    """The virtual plant on the steady clock, for the virtual drives and the RS232 box alike.

    Time goes on whether or not a master commands: a thread steps the plant one control
    period at a time with the torque the hardware holds (``held_torque()``: zero once its
    watchdog has tripped), so a dead driver is seen as on the rig, the arm moving under
    gravity and buoyancy. While commands come (a SYNC, a command frame), each steps the
    period it opens with the torque it brings, and the hardware answers from the state after
    it: the lockstep sim's timing, the command computed from state k acting over the next
    period (answering from the state at the SYNC would add a period to the loop: docs/pool.md
    says what that costs). The thread steps a
    period only when no command has done so half a period after it was due: with a live
    master it never steps, with a late one it keeps the pace, with a dead one it takes over.
    The plant's time is the wall clock's, whatever the master does: a late command first lets the
    last torque run on until it came, and one that comes soon after the clock stepped its period
    steps only what is left of it, so a burst of catch-up commands or a phase that shifts cannot
    run the arm's time ahead (each would have gained up to half a period).

    A pause of this process itself (its thread wakes more than half a period after it asked: a
    host that deschedules the VM, a starved process) is not time for the arm: the virtual world
    waits with it, as sim_node's does, instead of stepping the held torque over the lost time
    on resuming. A dead or late master is still time for the arm (``paused_s`` counts the rest).

    ``sample_lead_s`` (whole physics steps, below the period): the hardware's sample of each period
    (``sampled``) is the state that long before its end, the link's age of a reply (link_timing); 0:
    the state at the end. ``hold_until_torque``: the arm rests at its start pose (the plant is not
    stepped, its time stands) until torque is first applied, so a graph that comes up slowly starts there.
    ``watchdogs`` are called on the thread with the time; each returns when it next wants
    to be called (or None), so a watchdog trips on time, not at the next period. ``held()`` says
    which joints the hardware holds on its own loop now (a quick stop: the plant's ``drive_hold``),
    looked at before every period stepped.
    """

    def __init__(self, plant: Plant, period: float, held_torque: Callable[[], Sequence[float]],
                 hold_until_torque: bool = False, on_event: EventSink | None = None,
                 clock: Callable[[], float] = time.monotonic, sample_lead_s: float = 0.0,
                 held: Callable[[], Sequence[bool]] | None = None) -> None:
        if not 0.0 <= sample_lead_s < period:
            raise ValueError(f"sample_lead_s must be in [0, {period:g}) s (the period), got {sample_lead_s!r}")
        self.plant = plant
        self.period = period
        self.sample_lead_s = sample_lead_s
        self.sampled = sample_of(plant)  # the last period's sample (before any: the start pose)
        self.held_torque = held_torque
        self.held = held or (lambda: [False] * len(plant.q))
        self._held_now = False
        self.on_event = on_event or log_event
        self.clock = clock
        self.lock = threading.RLock()
        self.holding = hold_until_torque
        if hold_until_torque:  # compile the plant's kernel now: a first step mid-run would stall the bus
            copy.deepcopy(plant).step([0.0] * len(plant.q), period)
        self.steps = 0
        self.command_steps = 0     # periods stepped by a command
        self.free_steps = 0        # periods stepped by the clock, no command in time
        self.watchdogs: list[Callable[[float], float | None]] = []
        self._next_due: float | None = None  # steady time the next unstepped period starts
        self.pauses = 0            # times this process was paused (see the class doc)
        self.paused_s = 0.0        # their total, s: time the virtual world did not see
        self._last_tau = [0.0] * len(plant.q)  # the torque of the last period stepped
        self._torque_on = False
        self._moving = False
        self._rest_since: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> PlantClock:
        self._thread = threading.Thread(target=self._run, name="virtual-plant-clock", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def command(self, tau: Sequence[float]) -> bool:
        """A command came now: step the period it opens with ``tau`` (False: the clock already had)."""
        with self.lock:
            now = self.clock()
            if self._next_due is not None and now < self._next_due - 0.5 * self.period:
                return False  # a second command within the period (a late master catching up)
            # The plant's time is the wall's: the last torque went on until now (a late command, up to half a
            # period: later, the clock would have stepped it), and this period ends a period from now, less
            # what the plant already ran of it (a command soon after the clock stepped the period itself).
            due = now if self._next_due is None else self._next_due
            if now > due and not self.holding:
                self._continue(self._whole(min(now - due, 0.5 * self.period)))
            duration = self.period if now >= due else self._whole(now + self.period - due)
            self._step(tau, duration)
            self.command_steps += 1
            self._next_due = now + self.period  # the master's phase: its next command is due then
            return True

    def _whole(self, seconds: float) -> float:
        """``seconds`` in whole physics steps (the plant steps no other durations)."""
        dt = self.plant.physics_dt
        return round(seconds / dt) * dt

    def _continue(self, duration: float) -> None:
        """The last torque applied a while longer (not a period: no sample, no count)."""
        if duration > 0.0:
            self.plant.step(self._last_tau, duration)

    def _step(self, tau: Sequence[float], duration: float | None = None) -> None:
        """One period (``duration``: what is left of it) with ``tau``, and its sample."""
        tau = [float(t) for t in tau]
        duration = self.period if duration is None else duration
        self.plant.drive_hold.follow(self.held(), self.plant.q.tolist())
        self.holding = self.holding and not any(tau)
        if self.holding:
            self.sampled = sample_of(self.plant)
        elif self.sample_lead_s:  # sampled within the period, then the period stepped whole
            lead = min(self.sample_lead_s, duration)
            self.plant.step(tau, duration - lead)
            self.sampled = sample_of(self.plant)
            self.plant.step(tau, lead)  # the same command: its delay is not restarted
        else:
            self.plant.step(tau, duration)
            self.sampled = sample_of(self.plant)
        self._last_tau = tau
        self.steps += 1
        self._watch(tau)

    def _watch(self, tau: list[float]) -> None:
        """Torque on/off and "at rest" events, for the logs a test or an operator reads."""
        held = self.plant.drive_hold.any
        if held != self._held_now:
            self._held_now = held
            if held:
                q = ", ".join(f"{v:.3f}" for v in self.plant.q.tolist())
                self.on_event("info", f"drives holding: the arm held at q = [{q}] rad on the drives' own loop")
        on = any(tau) or held
        if on != self._torque_on:
            self._torque_on = on
            if on and not held:
                self.on_event("info", f"torque on: [{', '.join(f'{t:.2f}' for t in tau)}] N m")
            elif not on:
                self.on_event("info", "torque off: zero on every joint")
        if on or self.holding:
            self._moving, self._rest_since = False, None
            return
        if max(abs(v) for v in self.plant.dq.tolist()) >= REST_SPEED:
            self._moving, self._rest_since = True, None
        elif self._moving:
            t = self.plant.t
            if self._rest_since is None:
                self._rest_since = t
            elif t - self._rest_since >= REST_TIME:
                self._moving = False
                q = ", ".join(f"{v:.3f}" for v in self.plant.q.tolist())
                self.on_event("info", f"at rest with zero torque: q = [{q}] rad, every |dq| < {REST_SPEED:g} rad/s "
                                      f"for {REST_TIME:g} s (plant time {t:.2f} s)")

    def advance(self, now: float, paused_s: float = 0.0) -> float:
        """The clock's part at ``now``: the watchdogs, then every period overdue; returns when to come
        back. ``paused_s``: this process was paused that long just before (not stepped over)."""
        with self.lock:
            wake = [w for w in (check(now) for check in self.watchdogs) if w is not None]
            if self._next_due is None:
                self._next_due = now
            if paused_s > 0.0:  # the world resumes with this process: its next period starts now
                self._next_due = max(self._next_due, now)
                self.pauses += 1
                self.paused_s += paused_s
            for _ in range(MAX_CATCH_UP):
                if now < self._next_due + 0.5 * self.period:
                    break
                self._step(self.held_torque())
                self.free_steps += 1
                self._next_due += self.period
            wake.append(self._next_due + 0.5 * self.period)
            return min(wake)

    def _run(self) -> None:
        try:
            wake = self.advance(self.clock())
            while not self._stop.is_set():
                self._stop.wait(max(0.0, wake - self.clock()))
                now = self.clock()
                late = now - wake
                paused = late if late > PAUSE_PERIODS * self.period else 0.0
                if paused >= 2 * self.period:
                    self.on_event("info", f"this process was paused {paused:.3f} s (the host?): the virtual arm "
                                          "waited with it")
                wake = self.advance(now, paused)
        except Exception as exc:  # said, then raised: a frozen plant must not look like a resting arm
            self.on_event("error", f"virtual plant clock stopped: {exc!r}")
            raise
