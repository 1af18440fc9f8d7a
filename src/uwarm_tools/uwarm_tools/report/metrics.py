"""Tracking metrics of a run, per joint (definitions: uwarm_tools.report's module doc): RMSE, after the
transient, max |e|, settling time, torque total variation, and the end-effector path error of a planned run.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .judged import events, judge
from .runs import (
    JOINT_SPACE_REFERENCES,
    Run,
    arm_model,
)

TRANSIENT_S = 3.0  # paper Sect. 5: "the first 3 s" are the initial transient
SETTLE_BAND_RAD = 0.02


def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def settling_time(t: np.ndarray, e: np.ndarray, band: float, window_end: float | None = None) -> float | None:
    """First t after which |e| stays within ``band`` until ``window_end`` (None: never settles)."""
    ok = np.isfinite(e)
    t, e = t[ok], e[ok]
    if window_end is not None:
        inside = t < window_end
        t, e = t[inside], e[inside]
    if len(t) == 0:
        return None
    outside = np.flatnonzero(np.abs(e) > band)
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    return float(t[last + 1]) if last + 1 < len(t) else None


def is_planned(run: Run) -> bool:
    """A task-space plan (Fig. 8) rather than a joint-space curve such as Eq. 17."""
    kind = str(run.scenario.get("reference.kind", ""))
    return bool(kind) and kind not in JOINT_SPACE_REFERENCES


def ee_path_error(run: Run) -> dict[str, Any] | None:
    """Tip position error |FK(q_ref) - FK(q)| over the matched samples [m]: RMSE and max.

    None unless the run has two joints; the error is in the task plane, where a plan is given."""
    if len(run.joints) < 2:
        return None
    cols = [run.joints.index(j) for j in ("joint1", "joint2")] if {"joint1", "joint2"} <= set(run.joints) else [0, 1]
    q, qd = run.q[:, cols], run.qd[:, cols]
    ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(qd), axis=1)
    if not ok.any():
        return None
    model, source = arm_model(run)
    d = np.array([model.forward_kinematics(a)[1] - model.forward_kinematics(b)[1] for a, b in zip(qd[ok], q[ok],
                                                                                              strict=True)])
    dist = np.hypot(d[:, 0], d[:, 1])
    return {"rmse_m": float(np.sqrt(np.mean(dist ** 2))), "max_m": float(np.max(dist)), "samples": int(ok.sum()),
            "arm": source}


def run_metrics(whole: Run, transient_s: float = TRANSIENT_S, band: float = SETTLE_BAND_RAD) -> dict[str, Any]:
    """The report dict of one run (JSON-ready: NaN/inf become None), over the part of it judged
    (``report.judged``: a wall-clock run's armed, started part from the scenario's t = 0)."""
    judged = judge(whole)
    run = judged.run if judged.run is not None else dataclasses.replace(whole, t=whole.t[:0], q=whole.q[:0],
                                                                         qd=whole.qd[:0], command=None)
    err = run.error
    per: dict[str, dict[str, float | None]] = {k: {} for k in (
        "rmse_rad", "rmse_after_transient_rad", "max_abs_error_rad", "settling_time_s",
        "torque_total_variation_nm")}
    window = run.disturbance_start_t()
    joints = []
    for j, joint in enumerate(run.joints):
        e = err[:, j]
        ok = np.isfinite(e)
        if not ok.any():
            continue
        joints.append(joint)
        per["rmse_rad"][joint] = _finite(math.sqrt(float(np.mean(e[ok] ** 2))))
        late = ok & (run.t >= transient_s)
        per["rmse_after_transient_rad"][joint] = _finite(math.sqrt(float(np.mean(e[late] ** 2)))) \
            if late.any() else None
        per["max_abs_error_rad"][joint] = _finite(float(np.max(np.abs(e[ok]))))
        per["settling_time_s"][joint] = settling_time(run.t, e, band, window)
        if run.command is not None:
            tau = run.command[:, j]
            tau = tau[np.isfinite(tau)]
            per["torque_total_variation_nm"][joint] = float(np.sum(np.abs(np.diff(tau)))) if len(tau) > 1 else None
        else:
            per["torque_total_variation_nm"][joint] = None
    warnings = [f"{d.path}: {d.detail}" for d in run.unexplained_damage]
    return {
        "bag": str(run.bag),
        "run": run.name,
        "label": run.label or run.controller or run.name,
        "controller": run.controller,
        "joints": joints,
        **per,
        "transient_s": transient_s,
        "settling_band_rad": band,
        "settling_window_end_s": window,
        "samples": len(run.t),
        "duration_s": judged.duration_s,
        # False: cut short (stopped early), never armed or started, recovered after a crash, two plants.
        "run_complete": judged.incomplete is None,
        "incomplete": None if judged.incomplete is None else judged.incomplete[0],
        "incomplete_reason": None if judged.incomplete is None else judged.incomplete[1],
        "scenario_duration_s": judged.planned_s,
        "wall_clock": whole.timeline.wall_clock,
        "engagement": judged.engaged,
        "events": events(whole, judged.origin_ns),
        "first_stamp_s": run.t0_ns / 1e9 + (float(run.t[0]) if len(run.t) else 0.0),
        "last_stamp_s": run.t0_ns / 1e9 + (float(run.t[-1]) if len(run.t) else 0.0),
        "matching": run.matching,
        "topics": run.topics,
        "complete": not run.unexplained_damage,
        # False: the recorder was restarted mid-run; the metrics are over the recorded parts (gaps: bag.parts)
        "recorded_whole": not whole.gaps,
        "recording_gaps": [g.as_dict() for g in whole.gaps],
        "damage": [{"file": str(d.path), "byte_offset": d.offset, "kind": d.kind, "detail": d.detail}
                   for d in run.damage],
        "warnings": warnings,
        "scenario": run.scenario,
        # planned references only: a joint-space curve is judged per joint
        "ee_path_error": ee_path_error(run) if is_planned(run) else None,
        "recording": run.recording,
        "software": {n: {k: d.get(k) for k in ("package", "version", "source")} for n, d in run.configs.items()},
    }
