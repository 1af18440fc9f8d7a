"""What happened in a run, from its bag: the events (arming, start, hold, disarm, deadline trips, a hold
a restarted plant adopted, faults, the writer bound and the other writers refused, guard actions) and
the part of a wall-clock run that a report judges. Where two plants published their engagement
(another plant on the domain), the events are the judged plant's, and the run is not complete. Pure: plain records in.

A wall-clock run (realtime sim, HIL, rig: the plant's engagement clock is ``steady``) is judged
over its armed, started part from the scenario's t = 0: the ``scenario_zero`` of the last start on
``/reference/state`` (the started reference's own t = 0, the end of its approach), until the
reference stopped running that start (a hold, a disarm, another start), the plant left ARMED, the
planned length (reference_node's ``end_after_s``) was reached, or the recording ended. The run is
complete when that part reached the planned length (within one control period); a run never
armed, never started, stopped short of the planned length, or recovered from a crash is not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

ARMED = "ARMED"  # uwarm_core.engagement's state names; tools read them from the bag, as any reader does
HOLDING = "HOLDING"
FAULT = "FAULT"
DEADLINE_REASONS = ("holding: command deadline", "disarmed: command deadline")  # a deadline stop's reason
STEADY = "steady"  # Engagement.clock of a plant paced by the wall clock


@dataclass(frozen=True)
class PlantState:
    """One /plant/engagement message: stamp on the clock of the plant's joint states."""

    stamp_ns: int
    state: str
    reason: str
    epoch: int
    faults: tuple[str, ...]
    deadline_trips: int
    clock: str
    writer: str = ""  # the publisher whose commands drive the arm (uwarm_core.writer); "" : none bound, or an older bag
    refused_writers: tuple[str, ...] = ()
    instance: str = ""  # the plant process (uwarm_core.plant_source); "": an older bag
    plant: str = ""     # sim | canopen | rs232


@dataclass(frozen=True)
class ReferencePhase:
    """One /reference/state message; ``zero_ns``: the started scenario's t = 0 (None: not started)."""

    stamp_ns: int
    phase: str
    source: str
    epoch: int
    zero_ns: int | None


@dataclass(frozen=True)
class GuardStatus:
    """The guard's figures in one /diagnostics status of a loop's host."""

    stamp_ns: int
    node: str
    detections: int
    state: str
    last: str
    last_stamp_ns: int | None


@dataclass(frozen=True)
class Event:
    stamp_ns: int
    kind: str  # arm | disarm | deadline trip | hold adopted | torque off | fault | fault cleared | writer
    # | refused writer | other plant | start | t = 0 | hold | held | guard
    detail: str


@dataclass
class Timeline:
    events: list[Event] = field(default_factory=list)
    armed: list[tuple[int, int | None]] = field(default_factory=list)  # [from, to) ns; None: to the end
    wall_clock: bool = False
    ever_armed: bool = False
    zero_ns: int | None = None  # the judged start's t = 0
    started_until_ns: int | None = None  # when that start stopped running (None: still running at the end)
    other_plants: list[str] = field(default_factory=list)  # plants beside the judged one on the domain


def _plant_events(states: list[PlantState]) -> tuple[list[Event], list[tuple[int, int | None]]]:
    events: list[Event] = []
    armed: list[tuple[int, int | None]] = []
    last: PlantState | None = None
    for s in sorted(states, key=lambda s: s.stamp_ns):
        if last is not None and (s.state, s.reason, s.epoch) == (last.state, last.reason, last.epoch):
            continue  # the once-a-second heartbeat
        was = last.state if last is not None else None
        if s.state == ARMED and (was != ARMED or (last is not None and s.epoch != last.epoch)):
            events.append(Event(s.stamp_ns, "arm", s.reason))
            armed.append((s.stamp_ns, None))
        elif s.state != ARMED and was == ARMED:
            armed[-1] = (armed[-1][0], s.stamp_ns)
        if s.state == FAULT and was != FAULT:
            events.append(Event(s.stamp_ns, "fault", "; ".join(s.faults) or s.reason))
        elif was == FAULT and s.state != FAULT:
            events.append(Event(s.stamp_ns, "fault cleared", s.reason))
        elif s.state != ARMED and was == ARMED:
            tripped = last is not None and s.deadline_trips > last.deadline_trips
            deadline = tripped or s.reason.startswith(DEADLINE_REASONS)
            events.append(Event(s.stamp_ns, "deadline trip" if deadline else "disarm", s.reason))
        elif was == HOLDING and s.state != HOLDING and s.state != ARMED:  # the stop's hold ended
            events.append(Event(s.stamp_ns, "torque off", s.reason))
        elif s.state == HOLDING and was not in (HOLDING, ARMED):  # a plant that started up and found the drives holding
            events.append(Event(s.stamp_ns, "hold adopted", s.reason))
        last = s
    return events, armed


def _writer_events(states: list[PlantState]) -> list[Event]:
    """The writer each time one binds, and each other publisher the first time the plant refused it."""
    events: list[Event] = []
    writer, refused = "", set()
    for s in sorted(states, key=lambda s: s.stamp_ns):
        if s.writer and s.writer != writer:
            events.append(Event(s.stamp_ns, "writer", f"{s.writer}: its commands drive the arm (epoch {s.epoch})"))
        writer = s.writer or writer
        for name in s.refused_writers:
            if name not in refused:
                refused.add(name)
                events.append(Event(s.stamp_ns, "refused writer", f"{name}: its commands refused, not applied (the "
                                                                  f"writer is {s.writer or 'being handed over'})"))
    return events


def _reference_events(phases: list[ReferencePhase]) -> tuple[list[Event], int | None, int | None]:
    """Events of the reference, the last start's t = 0 and when that start stopped running."""
    events: list[Event] = []
    zero: int | None = None
    until: int | None = None
    last: ReferencePhase | None = None
    for p in sorted(phases, key=lambda p: p.stamp_ns):
        if last is not None and (p.phase, p.source, p.epoch, p.zero_ns) == (
                last.phase, last.source, last.epoch, last.zero_ns):
            continue
        was = last.phase if last is not None else None
        if p.zero_ns is not None and p.zero_ns != zero:
            zero, until = p.zero_ns, None
            events.append(Event(p.stamp_ns, "start", f"'{p.source}': approach to its first point, its t = 0 "
                                f"{(p.zero_ns - p.stamp_ns) / 1e9:.2f} s later"))
            events.append(Event(p.zero_ns, "t = 0", f"'{p.source}' runs from its t = 0: the scenario's clock"))
        elif p.zero_ns is None and zero is not None and until is None:
            until = p.stamp_ns
        if p.zero_ns is None and p.phase == "running" and was != "running":
            events.append(Event(p.stamp_ns, "start", f"'{p.source}'"))
        if p.phase == "stopping" and was != "stopping":
            events.append(Event(p.stamp_ns, "hold", "to rest where it is"))
        elif p.phase == "holding" and was == "stopping":
            events.append(Event(p.stamp_ns, "held", "at rest"))
        last = p
    return events, zero, until


def _guard_events(statuses: list[GuardStatus]) -> list[Event]:
    events: list[Event] = []
    seen: dict[str, int] = {}
    for g in sorted(statuses, key=lambda g: g.stamp_ns):
        if g.detections > seen.get(g.node, 0):
            events.append(Event(g.last_stamp_ns if g.last_stamp_ns is not None else g.stamp_ns, "guard",
                                f"{g.node}: {g.state}: {g.last}"))
        seen[g.node] = max(seen.get(g.node, 0), g.detections)
    return events


def _one_plant(states: list[PlantState]) -> tuple[list[PlantState], list[Event], list[str]]:
    """The judged plant's engagement (the one armed most, else the first heard), and an event and a name
    for each other plant heard on the domain (a second sim_node, another graph: uwarm_core.plant_source)."""
    heard: dict[str, list[PlantState]] = {}
    for s in sorted(states, key=lambda s: s.stamp_ns):
        heard.setdefault(s.instance, []).append(s)
    if len(heard) <= 1:
        return states, [], []
    judged = max(heard, key=lambda i: sum(s.state == ARMED for s in heard[i]))  # ties: the first heard
    others = [i for i in heard if i != judged]
    events = [Event(heard[i][0].stamp_ns, "other plant",
                    f"{heard[i][0].plant} plant {i} published on this domain beside the judged plant {judged}: its "
                    "engagement is left out of these events; its /joint_states share the topic and this bag "
                    "cannot tell them apart") for i in others]
    return heard[judged], events, [f"{heard[i][0].plant} plant {i}" for i in others]


def build(plant: list[PlantState], reference: list[ReferencePhase], guard: list[GuardStatus]) -> Timeline:
    plant, other_events, others = _one_plant(plant)
    plant_events, armed = _plant_events(plant)
    ref_events, zero, until = _reference_events(reference)
    events = sorted(plant_events + _writer_events(plant) + other_events + ref_events + _guard_events(guard),
                    key=lambda e: e.stamp_ns)
    return Timeline(events, armed, wall_clock=any(s.clock == STEADY for s in plant), ever_armed=bool(armed),
                    zero_ns=zero, started_until_ns=until, other_plants=others)


def judged_window(tl: Timeline, planned_s: float | None, last_ns: int) -> tuple[int, int] | None:
    """[from, to] ns of a wall-clock run's judged part (see the module doc), or None: never started."""
    if tl.zero_ns is None:
        return None
    end = last_ns
    for limit in (tl.started_until_ns, None if not planned_s else tl.zero_ns + round(planned_s * 1e9)):
        if limit is not None:
            end = min(end, limit)
    return tl.zero_ns, end


def armed_mask(tl: Timeline, stamps_ns: Any) -> Any:
    """Boolean mask: the plant was ARMED at each stamp (numpy int64 array)."""
    import numpy as np

    stamps = np.asarray(stamps_ns, dtype=np.int64)
    on = np.zeros(stamps.shape, dtype=bool)
    for start, stop in tl.armed:
        on |= (stamps >= start) & (stamps < stop if stop is not None else True)
    return on


def verdict(tl: Timeline, planned_s: float | None, judged_s: float, period_s: float,
            recovered: str | None) -> tuple[str, str] | None:
    """(kind, why) a wall-clock run is not complete, or None if it is."""
    if not tl.ever_armed:
        return "never armed", "the plant was never armed: no tracking to report"
    if tl.zero_ns is None:
        return "never started", "armed, but the scenario's reference was never started (uwarm start): no tracking"
    if tl.other_plants:
        return "two plants", (f"another plant published on this domain ({', '.join(tl.other_plants)}): the bag's "
                              "/joint_states mix its states with the judged plant's, so the tracking figures are "
                              "not that plant's alone (the controller used only its own plant's)")
    if recovered:
        return "recovered", f"the bag was recovered after a crash ({recovered}): the run did not end as planned"
    if planned_s and judged_s + period_s + 1e-6 < planned_s:
        return "cut short", (f"{judged_s:.2f} s of the scenario's {planned_s:g} s ran from its t = 0: the run was "
                             "stopped before the scenario's end (Ctrl-C, --duration, a hold or a disarm)")
    return None
