"""Which part of a run a report judges, and whether the run is whole (rules: ``report.timeline``).

A lockstep run (or a bag without the plant's engagement) is judged whole, from its first matched
sample, as always. A wall-clock run is judged over its armed, started part, with t from the
scenario's t = 0, and the engaged figures of ``report.engagement`` (the hold, the first torque
steps) are added. Pure: numpy on a loaded :class:`uwarm_tools.report.runs.Run`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import timeline as tl
from .engagement import analyse
from .runs import RUN_END_TOL_S, Run


@dataclass
class Judged:
    run: Run | None            # the part judged (None: nothing to judge)
    duration_s: float          # its length (wall clock: from the scenario's t = 0)
    planned_s: float | None    # how long the scenario is to run
    incomplete: tuple[str, str] | None  # (kind, why) the run is not whole, or None
    origin_ns: int             # t = 0 of the events' times
    engaged: dict[str, Any] = field(default_factory=dict)


def _recovered(run: Run) -> str | None:
    by = run.recording.get("recovered_by")
    return f"{by}: {run.recording.get('recovered_damage', 'damage unknown')}" if by else None


def judge(run: Run) -> Judged:
    recovered = _recovered(run)
    if not run.timeline.wall_clock:
        duration = float(run.t[-1] - run.t[0]) if len(run.t) else 0.0
        planned = run.scenario_duration_s()
        why = None
        if recovered:
            why = "recovered", f"the bag was recovered after a crash ({recovered}): the run did not end as planned"
        elif planned is not None and duration + RUN_END_TOL_S < planned:
            why = "cut short", (f"{duration:.2f} s of the scenario's {planned:g} s recorded: the run was stopped "
                                "before the scenario's end (e.g. by --duration)")
        return Judged(run, duration, planned, why, run.t0_ns)
    timeline = run.timeline
    planned = run.planned_s() or run.scenario_duration_s()
    last_ns = run.t0_ns + round(float(run.t[-1]) * 1e9)
    window = tl.judged_window(timeline, planned, last_ns)
    part = None
    duration = 0.0
    if window is not None and timeline.ever_armed:
        stamps = run.t0_ns + np.round(run.t * 1e9).astype(np.int64)
        part = run.part(*window, keep=tl.armed_mask(timeline, stamps))
        duration = float(part.t[-1]) if len(part.t) else 0.0
        if not len(part.t):
            part = None
    why = tl.verdict(timeline, planned, duration, run.period_s(), recovered)
    origin = timeline.zero_ns if timeline.zero_ns is not None else run.t0_ns
    return Judged(part, duration, planned, why, origin, _engaged(run, timeline, window))


def _engaged(run: Run, timeline: tl.Timeline, window: tuple[int, int] | None) -> dict[str, Any]:
    """The engagement's figures: arming, hold and first torque steps (``report.engagement.analyse``)."""
    out: dict[str, Any] = {"ever_armed": timeline.ever_armed,
                           "scenario_zero_stamp_s": None if timeline.zero_ns is None else timeline.zero_ns / 1e9}
    if window is not None:
        out["judged_stamp_s"] = [window[0] / 1e9, window[1] / 1e9]
    if window is None or window[1] <= window[0] or run.command is None or run.command_t is None \
            or not len(run.command_t):
        return out
    t0 = (window[0] - run.t0_ns) / 1e9
    got = analyse(run.t, run.q, run.qd, run.command_t, run.command, t0=t0, until_s=(window[1] - run.t0_ns) / 1e9)
    out.update({"hold_max_rad": round(got.hold_max_rad, 5), "step_max_nm": np.round(got.step_max, 3).tolist(),
                "armed_to_start_s": round(got.moving_s - got.armed_s, 3)})
    return out


def events(run: Run, origin_ns: int) -> list[dict[str, Any]]:
    """The timeline's events, t from ``origin_ns`` (the scenario's t = 0, else the first sample)."""
    return [{"t_s": round((e.stamp_ns - origin_ns) / 1e9, 3), "stamp_s": e.stamp_ns / 1e9, "event": e.kind,
             "detail": e.detail} for e in run.timeline.events]
