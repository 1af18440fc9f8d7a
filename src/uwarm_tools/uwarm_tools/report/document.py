"""Tracking reports of recorded runs, from the bags alone (no ROS, no re-simulation).

    uwarm report BAG... [--out DIR] [--transient S] [--settle-band RAD] [--ee-path | --no-ee-path]
                        [--no-figures] [--no-progress]
    (also: python -m uwarm_tools.report ...)

BAG is a run's .mcap file or its bag directory (split bags are read in order). One bag or
several (e.g. ADRC, PD-FL and CSMC on one scenario: one table, one figure set comparing them).
DIR defaults to the bag's directory for one bag, ``./report`` for several. It receives:

* ``report.json``: ``{"runs": [run, ...], "complete", "run_complete", "warnings", "figures", "notes"}``; with
  one bag the run's keys (``rmse_rad``, ``max_abs_error_rad``, ``duration_s``...) are also at the
  top level, as ``uwarm demo`` reads them.
* ``table4.md`` / ``table4.csv``: the paper's Table 4 layout, RMSE per controller and joint.
* ``metrics.md`` / ``metrics.csv``: every metric per run and joint (definitions below).
* ``figures/*.png`` and ``report.md``, which links them and shows each run's scenario,
  controller gains and software version as the nodes published them on /uwarm/run_config.

Matching: each ``/joint_states`` sample is matched to the ``/reference`` sample with the same
header stamp (lockstep runs share stamps exactly); otherwise the reference is interpolated
linearly at the joint-state stamp, never extrapolated: joint states outside the reference's
stamp span are left out. Joints are matched by name. Stamps, not log times, decide: log times
carry the recorder's receive jitter. A repeated stamp (the lockstep sim resends a state when a
command is late) counts once, first message wins, on every topic.

Metrics, per joint, with error e = reference position - joint position and t = stamp minus
the first matched stamp:

* ``rmse_rad``: RMSE over all matched samples; ``rmse_after_transient_rad``: over t >= 3 s
  (``--transient``), the paper's "after the first 3 s".
* ``max_abs_error_rad``: max |e|.
* ``settling_time_s``: the first t after which |e| stays within the band (0.02 rad,
  ``--settle-band``) up to the end of the settling window; None if it is outside the band at
  the window's end. The window ends where the scenario's disturbance starts (sim_node's
  ``disturbance.start_s`` from the bag's run_config, when ``disturbance.kind`` is not none), else
  with the run: settling is about the initial transient, and a disturbance is not a transient.
* ``torque_total_variation_nm``: sum |tau[k+1] - tau[k]| of the commanded torque
  (/joint_command, by stamp), the usual measure of control chattering.

Bad input: a truncated or corrupt bag is reported up to the damage, with a warning naming the
file and byte offset in report.md, report.json (``complete: false``) and on stderr, and exit 1.
A run recorded for less than its scenario's ``duration_s`` (sim_node's, from run_config; stopped
by ``--duration`` or Ctrl-C) is cut short: ``run_complete: false`` with ``duration_s`` against
``scenario_duration_s``, a warning in report.md and on stderr, and exit 1 (``uwarm demo`` refuses
it). A wall-clock run (realtime sim, HIL, rig) is judged over its armed, started part from the
scenario's t = 0, and is not complete when cut short of reference_node's ``end_after_s``, never
armed (no tracking metrics), never started, recovered, or beside another plant whose states the
bag mixes in (``report.timeline``); every bag with the
plant's engagement gets an events table (``events``). A reader that closes the output early
(``| head``) ends the command quietly, exit 141.
A run whose recorder was restarted (``uwarm launch`` restarts a recorder that died, into the same run
directory: ``uwarm_tools.bag.parts``) is read whole from its directory, every part in order; each gap
is listed (``recording_gaps``: the files either side, the log times, its length, why), in report.md,
on stderr and in the events, and ``recorded_whole`` is false. The run itself went on, so it is judged
as any other (``run_complete``), over the recorded samples, and the truncated end of the file before
a gap is not damage (``complete`` stays true); the exit code is 1: the metrics miss the gap.
A bag without joint states or reference, an unreadable bag, or an output directory that cannot
be written is an error: exit 2, and nothing is written. Everything is built in a temporary
directory next to the output and moved in at the end, ``report.json`` last (and removed first),
so a report.json always belongs to complete files next to it.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from ..bag import BagError, bag_size
from .columns import ReportError
from .metrics import SETTLE_BAND_RAD, TRANSIENT_S, run_metrics
from .runs import Run, load_run
from .tables import label_runs, metrics_csv, metrics_markdown, table4_csv, table4_markdown

EXIT_OK, EXIT_PARTIAL, EXIT_ERROR = 0, 1, 2
EXIT_BROKEN_PIPE = 128 + 13  # what a shell reports for a tool killed by SIGPIPE
# Parameters that are not gains: the nominal arm model, water, and rclpy's own.
NOT_GAINS = ("arm.", "water.", "use_sim_time", "start_type_description_service", "qos_overrides.")


def compute_report(bag_path: str | os.PathLike[str], transient_s: float = TRANSIENT_S,
                   band: float = SETTLE_BAND_RAD) -> dict[str, Any]:
    """The report dict of one bag (no files written); :class:`ReportError` if it cannot be made."""
    return run_metrics(load_run(bag_path), transient_s, band)


# --------------------------------------------------------------------------- tables


def _gains(params: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in params.items() if not k.startswith(NOT_GAINS)}


def _value(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def _config_section(run: Run) -> list[str]:
    lines = [f"### {run.label}", "", f"Bag: `{run.bag}`", ""]
    if not run.configs:
        lines += ["No /uwarm/run_config in this bag (recorded before nodes published it, or by a "
                  "recorder that missed it): scenario, gains and versions are unknown.", ""]
        return lines
    scenario = run.scenario
    if scenario:
        lines += ["Scenario (sim_node, reference_node):", ""]
        lines += [f"- `{k}`: {_value(v)}" for k, v in scenario.items()]
        lines.append("")
    for node, doc in run.controller_nodes().items():
        gains = _gains(doc.get("parameters", {}) or {})
        lines += [f"Controller `{node}` ({doc.get('package', '?')}) parameters:", "",
                  "| parameter | value |", "|---|---|"]
        lines += [f"| `{k}` | {_value(v)} |" for k, v in gains.items()]
        lines.append("")
    lines += ["Software (as each node reported it):", "", "| node | package | version | source |",
              "|---|---|---|---|"]
    for node, doc in run.configs.items():
        lines.append(f"| `{node}` | {doc.get('package', '?')} | {doc.get('version', '?')} | "
                     f"`{doc.get('source', '?')}` |")
    lines.append("")
    lines += ["<details><summary>every parameter of every node</summary>", "", "```yaml",
              yaml.safe_dump({n: d.get("parameters", {}) for n, d in run.configs.items()}, sort_keys=True).rstrip(),
              "```", "", "</details>", ""]
    return lines


def cut_short(report: dict[str, Any]) -> str | None:
    """Why a run is not complete (cut short, never armed or started, recovered, two plants), or None if it is."""
    if report.get("run_complete", True):
        return None
    return (f"{report['label']}: {report['incomplete_reason']} (stamps {report['first_stamp_s']:.2f} .. "
            f"{report['last_stamp_s']:.2f} s)")


def gap_lines(report: dict[str, Any]) -> list[str]:
    """One line per gap in a run's recording (a restarted recorder: uwarm_tools.bag.parts)."""
    out = []
    for g in report.get("recording_gaps") or []:
        span = f"{g['gap_s']:.2f} s unrecorded ({g['from_s']:.3f} .. {g['to_s']:.3f} s, log time)" \
            if g["gap_s"] is not None else f"nothing recorded before {g['to_s']:.3f} s (log time)"
        out.append(f"{report['label']}: recording gap: {span} between {', '.join(g['previous_files']) or 'no file'} "
                   f"and {g['file']}: {g['reason']}; the metrics cover the recorded parts only")
    return out


def _headline(report: dict[str, Any]) -> str:
    named = {"cut short": "run cut short", "two plants": "two plants on the domain"}
    return named.get(str(report.get("incomplete")), f"run {report.get('incomplete')}")


def events_markdown(reports: Sequence[dict[str, Any]]) -> list[str]:
    """The events table of the runs that have one (the plant's engagement and the reference's state)."""
    lines: list[str] = []
    for r in reports:
        if not r.get("events"):
            continue
        origin = "the scenario's t = 0" if r["engagement"].get("scenario_zero_stamp_s") is not None and \
            r.get("wall_clock") else "the first sample"
        lines += [f"### {r['label']}", "", f"| t [s] from {origin} | stamp [s] | event | detail |",
                  "|---:|---:|---|---|"]
        lines += [f"| {e['t_s']:.3f} | {e['stamp_s']:.3f} | {e['event']} | {e['detail']} |" for e in r["events"]]
        eng = r.get("engagement") or {}
        if "hold_max_rad" in eng:
            lines += ["", f"- Armed {eng['armed_to_start_s']:.2f} s before the reference moved; held within "
                      f"{eng['hold_max_rad']:.4f} rad meanwhile; largest command step after the arming "
                      f"{eng['step_max_nm']} N m."]
        lines.append("")
    return lines


def report_markdown(runs: Sequence[Run], reports: Sequence[dict[str, Any]], joints: Sequence[str],
                    figures: dict[str, str], notes: list[str], warnings: list[str]) -> str:
    names = ", ".join(r["label"] for r in reports)
    lines = [f"# Run report: {names}", ""]
    for w in warnings:
        lines += [f"> **Warning: incomplete bag.** {w}. The report covers only the data before the damage.", ""]
    for r in reports:
        if text := cut_short(r):
            lines += [f"> **Warning: {_headline(r)}.** {text}. The metrics cover only what was judged.", ""]
        lines += [line for text in gap_lines(r) for line in (f"> **Warning: recording gap.** {text}.", "")]
    if any(r.get("wall_clock") for r in reports):
        lines += ["A wall-clock run (realtime sim, HIL, rig) is judged over its armed, started part, with t from the "
                  "scenario's t = 0 (the started reference's own t = 0, after its approach), up to the scenario's "
                  "duration; the events table lists the whole run.", ""]
    lines += [f"Computed from the bag{'s' if len(runs) > 1 else ''} alone by `uwarm report` on "
              f"{time.strftime('%Y-%m-%d %H:%M:%S')}.", "", "## Runs", "",
              "| controller | scenario | samples | duration [s] | source | bag |", "|---|---|---:|---:|---|---|"]
    for run, r in zip(runs, reports, strict=True):
        sources = sorted({str(d.get("source", "?")) for d in run.configs.values()}) or ["unknown"]
        lines.append(f"| {r['label']} | {r['scenario'].get('scenario', 'unknown')} | {r['samples']} | "
                     f"{r['duration_s']:.2f} | {', '.join(f'`{s}`' for s in sources)} | `{run.bag.name}` |")
    scenarios = {str(r["scenario"].get("scenario")) for r in reports}
    if len(scenarios) > 1:
        lines += ["", f"Note: the runs come from different scenarios ({', '.join(sorted(scenarios))}); "
                  "the figures draw the first run's reference."]
    transient = reports[0]["transient_s"]
    band = reports[0]["settling_band_rad"]
    lines += ["", "## Tracking RMSE (Table 4 layout)", "", table4_markdown(reports, joints), "",
              "## All metrics", "", metrics_markdown(reports), "",
              "- e = reference position - measured joint position; t from the first matched sample.",
              f"- RMSE t ≥ {transient:g} s: after the initial transient.",
              f"- Settling time: first t after which |e| stays within ±{band:g} rad up to the end of the "
              "settling window (the disturbance start when the scenario has one, else the run's end); "
              "— = not settled.",
              "- Torque TV: total variation Σ|τ[k+1] - τ[k]| of the commanded torque (/joint_command).",
              *(["- End-effector path error (planned references): |FK(q_ref) - FK(q)|, the tip's distance "
                 "from where the reference puts it, over every matched sample; FK from the arm parameters "
                 "in the bag's run_config."] if any(r.get("ee_path_error") for r in reports) else []),
              "", *(["## Events", "", *events_markdown(reports)] if any(r.get("events") for r in reports) else []),
              "## Figures", ""]
    titles = {
        "joint_angle": "Joint angle vs reference (paper Fig. 5/12)",
        "tracking_error": "Tracking error (paper Fig. 4/7)",
        "joint_torque": "Joint torque (paper Fig. 6)",
        "disturbance": "ESO z3 vs the simulator's true total disturbance",
        "ee_path": "End-effector path in the task plane (paper Fig. 8)",
    }
    for key, title in titles.items():
        if key in figures:
            lines += [f"### {title}", "", f"![{title}]({figures[key]})", ""]
    if notes:
        lines += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["## Configuration (from /uwarm/run_config in the bag)", ""]
    for run in runs:
        lines += _config_section(run)
    lines += ["## Recording", "", "| controller | topic | messages |", "|---|---|---:|"]
    for run in runs:
        for topic, count in sorted(run.topics.items()):
            lines.append(f"| {run.label} | `{topic}` | {count} |")
    lines.append("")
    for run in runs:
        dropped = run.recording.get("dropped_messages")
        if dropped is not None:
            lines.append(f"- {run.label}: the recorder dropped {dropped} message(s) "
                         f"({run.recording.get('dropped_messages_by_topic', '{}')}).")
        elif not run.damage:
            lines.append(f"- {run.label}: the bag does not say whether the recorder dropped messages.")
        for d in run.damage:
            lines.append(f"- {run.label}: **damaged**: {d.detail}.")
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------- writing


def _prepare_out(out: Path) -> Path:
    """Create ``out`` and a temporary build directory in it; a clear ReportError if impossible."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=".report-tmp-", dir=out))
    except OSError as exc:
        raise ReportError(f"cannot write the report to {out}: {exc.strerror or exc}") from exc


def _install(tmp: Path, out: Path, names: Sequence[str]) -> None:
    """Move the built files into ``out``: report.json removed first and put back last."""
    (out / "report.json").unlink(missing_ok=True)
    for name in names:
        src, dst = tmp / name, out / name
        if src.is_dir():
            if dst.exists():
                old = tmp / f"old-{name}"
                dst.rename(old)
            src.rename(dst)
        else:
            os.replace(src, dst)
    os.replace(tmp / "report.json", out / "report.json")


class _Progress:
    """A byte-count progress bar on stderr (tqdm), or nothing."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="B", unit_scale=True, desc="reading", file=sys.stderr,
                            mininterval=0.2, leave=False)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def stage(self, text: str) -> None:
        if self.bar is not None:
            self.bar.set_description(text)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def write_report(
    bags: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    transient_s: float = TRANSIENT_S,
    settle_band: float = SETTLE_BAND_RAD,
    ee_path: bool | None = None,
    figures: bool = True,
    progress: bool = False,
    quiet: bool = False,
) -> dict[str, Any]:
    """Compute and write the report of one or several bags; returns report.json's content.

    Prints the tables (unless ``quiet``). Raises :class:`ReportError` (nothing written) when a
    bag cannot give a report or ``out_dir`` cannot be written; a damaged bag gives a report with
    ``complete: false`` and warnings.
    """
    paths = [Path(bags)] if isinstance(bags, str | os.PathLike) else [Path(b) for b in bags]
    if not paths:
        raise ReportError("no bag given")
    for p in paths:
        if not p.exists():
            raise ReportError(f"no such file or bag directory: {p}")
    if out_dir is not None:
        out = Path(out_dir)
    elif len(paths) == 1:
        out = paths[0] if paths[0].is_dir() else paths[0].parent
    else:
        out = Path("report")
    try:
        total = sum(bag_size(p) for p in paths)
    except BagError as exc:
        raise ReportError(str(exc)) from exc
    tmp = _prepare_out(out)
    bar = _Progress(total, progress)
    try:
        runs = []
        for p in paths:
            bar.stage(f"reading {p.name}")
            runs.append(load_run(p, bar.update))
        label_runs(runs)
        reports = [run_metrics(r, transient_s, settle_band) for r in runs]
        joints = []
        for r in reports:
            joints.extend(j for j in r["joints"] if j not in joints)
        warnings = [w for r in reports for w in r["warnings"]]
        notes: list[str] = []
        made: dict[str, str] = {}
        if figures:
            bar.stage("figures")
            from .figures import draw_all
            from .judged import judge

            judged = [judge(r).run or r for r in runs]  # a wall-clock run's figures: the part judged
            made, fig_notes = draw_all(judged, tmp / "figures", settle_band=settle_band, ee_path=ee_path)
            made = {k: f"figures/{v}" for k, v in made.items()}
            notes += fig_notes
        bar.stage("writing")
        doc: dict[str, Any] = {"runs": reports, "complete": not warnings, "warnings": warnings,
                               "run_complete": all(r["run_complete"] for r in reports),
                               "recorded_whole": all(r["recorded_whole"] for r in reports),
                               "figures": made, "notes": notes}
        if len(reports) == 1:
            doc = {**reports[0], **doc}
        files = {
            "table4.md": table4_markdown(reports, joints) + "\n",
            "table4.csv": table4_csv(reports, joints),
            "metrics.md": metrics_markdown(reports) + "\n",
            "metrics.csv": metrics_csv(reports),
            "report.md": report_markdown(runs, reports, joints, made, notes, warnings),
        }
        try:
            for name, text in files.items():
                (tmp / name).write_text(text, encoding="utf-8")
            (tmp / "report.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")
            _install(tmp, out, [*files, *(["figures"] if figures else [])])
        except OSError as exc:
            raise ReportError(f"cannot write the report to {out}: {exc}") from exc
    finally:
        bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    if not quiet:
        print(f"Run report: {', '.join(str(p) for p in paths)}\n")
        print(table4_markdown(reports, joints) + "\n")
        print(metrics_markdown(reports) + "\n")
        for r in reports:
            print(f"{r['label']}: controller {r['controller'] or 'unknown'}, samples: {r['samples']}, "
                  f"duration: {r['duration_s']:.3f} s ({r['first_stamp_s']:.3f} .. {r['last_stamp_s']:.3f} s)")
        print(f"\nreport: {out / 'report.md'}")
    for w in warnings:
        print(f"uwarm report: warning: incomplete bag: {w}; reported up to the damage", file=sys.stderr)
    for r in reports:
        if text := cut_short(r):
            print(f"uwarm report: warning: {_headline(r)}: {text}", file=sys.stderr)
        for text in gap_lines(r):
            print(f"uwarm report: warning: {text}", file=sys.stderr)
    return doc
