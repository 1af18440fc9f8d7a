"""Report figures (PNG, matplotlib Agg), in the paper's layout: joint 1 and joint 2 stacked.

Every figure takes all runs of a report, one line per run (labelled with its controller), so
one figure compares ADRC, PD-FL and CSMC on a scenario. Figures whose data is not in the bags
are skipped with a note saying why, never drawn empty.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .runs import JOINT_SPACE_REFERENCES, Run, arm_model

DPI = 130
SIZE = (9.0, 6.4)
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.3}
RUN_LINEWIDTH = 1.1


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only, never a display
    import matplotlib.pyplot as plt

    return plt


def _colors(n: int) -> list[Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _joint_axes(plt: Any, joints: Sequence[str], title: str) -> tuple[Any, list[Any]]:
    fig, axes = plt.subplots(len(joints), 1, figsize=SIZE, sharex=True, squeeze=False)
    axes = [a[0] for a in axes]
    fig.suptitle(title, fontsize=13)
    for k, (ax, joint) in enumerate(zip(axes, joints, strict=True)):
        ax.set_title(f"({chr(ord('a') + k)}) {joint.replace('joint', 'joint ')}", fontsize=11, loc="left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t [s]")
    return fig, axes


def _disturbance_marks(axes: Sequence[Any], runs: Sequence[Run]) -> None:
    starts = sorted({round(s, 6) for s in (r.disturbance_start_t() for r in runs) if s is not None})
    for s in starts:
        for i, ax in enumerate(axes):
            ax.axvline(s, color="grey", linestyle=":", linewidth=1.2,
                       label=f"disturbance on (t = {s:g} s)" if i == 0 else None)


def _save(fig: Any, plt: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _legend(ax: Any) -> None:
    ax.legend(loc="best", fontsize=9, framealpha=0.85)


def joint_angle(plt: Any, runs: Sequence[Run], joints: Sequence[str], path: Path) -> None:
    fig, axes = _joint_axes(plt, joints, "Joint angle vs reference")
    ref = runs[0]
    for j, ax in enumerate(axes):
        jr = ref.joints.index(joints[j]) if joints[j] in ref.joints else None
        if jr is not None:
            ax.plot(ref.t, ref.qd[:, jr], label="reference $q_d$", **REFERENCE_STYLE, zorder=3)
        for run, color in zip(runs, _colors(len(runs)), strict=True):
            if joints[j] in run.joints:
                ax.plot(run.t, run.q[:, run.joints.index(joints[j])], color=color, linewidth=RUN_LINEWIDTH,
                        label=f"{run.label} $q$")
        ax.set_ylabel("angle [rad]")
    _disturbance_marks(axes, runs)
    for ax in axes:
        _legend(ax)
    _save(fig, plt, path)


def tracking_error(plt: Any, runs: Sequence[Run], joints: Sequence[str], path: Path, band: float) -> None:
    fig, axes = _joint_axes(plt, joints, "Tracking error $e = q_d - q$")
    for j, ax in enumerate(axes):
        ax.axhspan(-band, band, color="tab:green", alpha=0.12, label=f"±{band:g} rad settling band")
        ax.axhline(0.0, color="black", linewidth=0.6)
        for run, color in zip(runs, _colors(len(runs)), strict=True):
            if joints[j] in run.joints:
                ax.plot(run.t, run.error[:, run.joints.index(joints[j])], color=color, linewidth=RUN_LINEWIDTH,
                        label=run.label)
        ax.set_ylabel("error [rad]")
    _disturbance_marks(axes, runs)
    for ax in axes:
        _legend(ax)
    _save(fig, plt, path)


def _torque_limits(run: Run) -> list[float] | None:
    for doc in run.controller_nodes().values():
        limits = (doc.get("parameters") or {}).get("arm.torque_limit")
        if isinstance(limits, list) and len(limits) == len(run.joints):
            return [float(x) for x in limits]
    return None


def joint_torque(plt: Any, runs: Sequence[Run], joints: Sequence[str], path: Path) -> None:
    fig, axes = _joint_axes(plt, joints, "Commanded joint torque")
    limits = next((lim for lim in (_torque_limits(r) for r in runs) if lim), None)
    for j, ax in enumerate(axes):
        for run, color in zip(runs, _colors(len(runs)), strict=True):
            if run.command is not None and joints[j] in run.joints:
                ax.plot(run.command_t, run.command[:, run.joints.index(joints[j])], color=color,
                        linewidth=RUN_LINEWIDTH, label=run.label)
        if limits is not None and j < len(limits):
            for sign in (1, -1):
                ax.axhline(sign * limits[j], color="tab:red", linestyle="-.", linewidth=0.9,
                           label=f"saturation ±{limits[j]:g} N m" if sign > 0 else None)
            lo, hi = ax.get_ylim()  # keep the limits in view without squashing the signal
            ax.set_ylim(min(lo, -limits[j] * 1.08), max(hi, limits[j] * 1.08))
        ax.set_ylabel("torque τ [N m]")
    _disturbance_marks(axes, runs)
    for ax in axes:
        _legend(ax)
    _save(fig, plt, path)


def disturbance(plt: Any, runs: Sequence[Run], joints: Sequence[str], path: Path) -> None:
    fig, axes = _joint_axes(plt, joints, "ESO total-disturbance estimate $z_3$ vs the true total disturbance")
    truth = next(r for r in runs if r.total_disturbance is not None)
    for j, ax in enumerate(axes):
        if joints[j] in truth.joints:
            ax.plot(truth.truth_t, truth.total_disturbance[:, truth.joints.index(joints[j])],
                    label="true total disturbance (simulator)", **REFERENCE_STYLE, zorder=3)
        for run, color in zip(runs, _colors(len(runs)), strict=True):
            if run.z3 is not None and joints[j] in run.joints:
                ax.plot(run.adrc_t, run.z3[:, run.joints.index(joints[j])], color=color, linewidth=RUN_LINEWIDTH,
                        label=f"{run.label} ESO $z_3$")
        ax.set_ylabel("disturbance [rad/s²]")
    _disturbance_marks(axes, runs)
    for ax in axes:
        _legend(ax)
    _save(fig, plt, path)


def _arm_model(run: Run) -> tuple[Any, str]:
    """The arm's kinematics from the bag's run_config (one rule for the figure and the metric)."""
    return arm_model(run)


def _tip_path(model: Any, q: np.ndarray) -> np.ndarray:
    """Tip positions (x, y) for joint angles q (rows with NaN left out)."""
    ok = np.all(np.isfinite(q[:, :2]), axis=1)
    return np.array([model.forward_kinematics(row)[1] for row in q[ok, :2]]).reshape(-1, 2)


PLANNED = "reference.planned."


def _numbers(value: Any) -> list[float] | None:
    if isinstance(value, list | tuple) and value and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return None


def _draw_task_space_setup(ax: Any, params: dict[str, Any]) -> None:
    """The planner's obstacles and goal, from the reference node's run_config (if planned)."""
    import matplotlib.patches as mpatches

    names = params.get(PLANNED + "obstacles") or []
    first = True
    for name in names if isinstance(names, list) else []:
        circle = _numbers(params.get(f"{PLANNED}obstacle.{name}.circle"))
        polygon = _numbers(params.get(f"{PLANNED}obstacle.{name}.polygon"))
        style = {"facecolor": "tab:gray", "alpha": 0.35, "edgecolor": "dimgray",
                 "label": "obstacle" if first else None}
        if circle is not None and len(circle) == 3:
            ax.add_patch(mpatches.Circle((circle[0], circle[1]), circle[2], **style))
        elif polygon is not None and len(polygon) >= 6 and len(polygon) % 2 == 0:
            ax.add_patch(mpatches.Polygon(np.reshape(polygon, (-1, 2)), closed=True, **style))
        else:
            continue
        first = False
    goal = _numbers(params.get(PLANNED + "goal"))
    if goal is not None and len(goal) == 2:
        ax.plot(goal[0], goal[1], marker="*", color="gold", markeredgecolor="black", markersize=14,
                linestyle="none", label="goal", zorder=4)


def end_effector_path(plt: Any, runs: Sequence[Run], path: Path) -> str:
    fig, ax = plt.subplots(figsize=(7.2, 6.6))
    model, source = _arm_model(runs[0])
    _draw_task_space_setup(ax, runs[0].node_config("reference_node"))
    ref = _tip_path(model, runs[0].qd)
    ax.plot(ref[:, 0], ref[:, 1], label="planned path (reference)", **REFERENCE_STYLE, zorder=3)
    for run, color in zip(runs, _colors(len(runs)), strict=True):
        xy = _tip_path(_arm_model(run)[0], run.q)
        ax.plot(xy[:, 0], xy[:, 1], color=color, linewidth=RUN_LINEWIDTH, label=f"{run.label} end effector")
        if len(xy):
            ax.plot(*xy[0], marker="o", color=color, markersize=5)
    if len(ref):
        ax.plot(*ref[0], marker="s", color="black", markersize=6, linestyle="none", label="start", zorder=4)
    ax.plot(0.0, 0.0, marker="P", color="black", markersize=8, linestyle="none", label="base (joint 1)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (base frame, horizontal)")
    ax.set_ylabel("y [m] (base frame, up)")
    ax.set_title("End-effector path in the task plane")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    _save(fig, plt, path)
    return source


def draw_all(runs: Sequence[Run], out: Path, *, settle_band: float, ee_path: bool | None = None
             ) -> tuple[dict[str, str], list[str]]:
    """Draw every figure the bags allow into ``out``: ({key: file name}, notes on what was skipped)."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    joints: list[str] = []
    for r in runs:
        joints.extend(j for j in r.joints if j not in joints)
    made: dict[str, str] = {}
    notes: list[str] = []
    joint_angle(plt, runs, joints, out / "joint_angle.png")
    made["joint_angle"] = "joint_angle.png"
    tracking_error(plt, runs, joints, out / "tracking_error.png", settle_band)
    made["tracking_error"] = "tracking_error.png"
    if any(r.command is not None for r in runs):
        joint_torque(plt, runs, joints, out / "joint_torque.png")
        made["joint_torque"] = "joint_torque.png"
    else:
        notes.append("Joint torque figure skipped: no /joint_command in the bag(s).")
    if not any(r.z3 is not None for r in runs):
        notes.append("ESO z3 figure skipped: no /adrc/state in the bag(s) (no ADRC run).")
    elif not any(r.total_disturbance is not None for r in runs):
        notes.append("ESO z3 figure skipped: /sim/ground_truth has no total_disturbance field in the "
                     "bag(s) (recorded before the simulator published it, or on the rig).")
    else:
        disturbance(plt, runs, joints, out / "disturbance.png")
        made["disturbance"] = "disturbance.png"
        doc = next((r.total_disturbance_doc for r in runs if r.total_disturbance_doc), None)
        if doc:
            notes.append(f"total_disturbance, as the bag's message definition describes it: \"{doc}\".")
    kinds = {str(r.scenario.get("reference.kind", "")) for r in runs}
    planned = any(k and k not in JOINT_SPACE_REFERENCES for k in kinds)
    if ee_path is None:
        ee_path = planned
        if not planned:
            notes.append("End-effector path figure not drawn: the reference is a joint-space curve "
                         f"({', '.join(sorted(k or 'unknown' for k in kinds))}), not a planned path "
                         "(`--ee-path` draws it anyway).")
    if ee_path:
        if len(joints) < 2:
            notes.append("End-effector path figure skipped: it needs two joints.")
        else:
            try:
                source = end_effector_path(plt, runs, out / "ee_path.png")
            except ImportError as exc:
                notes.append(f"End-effector path figure skipped: the arm model is not importable ({exc}).")
            else:
                made["ee_path"] = "ee_path.png"
                notes.append(f"End-effector path: forward kinematics with {source}.")
    return made, notes


__all__ = ["draw_all"]
