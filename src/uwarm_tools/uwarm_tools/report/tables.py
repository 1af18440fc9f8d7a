"""Tables of runs' metrics: the paper's Table 4 layout and every metric, as Markdown and CSV."""

from __future__ import annotations

import csv
import io
from collections import Counter
from collections.abc import Sequence
from typing import Any

from .metrics import TRANSIENT_S
from .runs import Run


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _distinct_parts(names: Sequence[str]) -> list[str]:
    """Each name's ``-``-separated words without those every name starts or ends with."""
    words = [n.split("-") for n in names]
    head = 0
    while all(len(w) > head for w in words) and len({w[head] for w in words}) == 1:
        head += 1
    tail = 0
    while all(len(w) > head + tail for w in words) and len({w[-1 - tail] for w in words}) == 1:
        tail += 1
    return ["-".join(w[head:len(w) - tail]) for w in words]


def label_runs(runs: Sequence[Run]) -> None:
    """Legend labels: the controller name, and where runs share one, what their run names add to the
    name they have in common (``paper-adrc-T``, ``paper-adrc-commissioned-T``: ``adrc``, ``adrc
    (commissioned)``); the whole run name where that leaves two alike."""
    base = [r.controller or r.name for r in runs]
    counts = Counter(base)
    for b in counts:
        group = [r for r, x in zip(runs, base, strict=True) if x == b]
        if len(group) == 1:
            group[0].label = b
            continue
        names = [r.name for r in group]
        labels = [f"{b} ({x})" if x else b for x in _distinct_parts(names)]
        if len(set(labels)) < len(labels):
            labels = [f"{b} ({n})" for n in names]
        for r, label in zip(group, labels, strict=True):
            r.label = label


def table4_rows(reports: Sequence[dict[str, Any]], joints: Sequence[str]) -> list[list[str]]:
    return [[r["label"], *(_fmt(r["rmse_rad"].get(j)) for j in joints)] for r in reports]


def table4_markdown(reports: Sequence[dict[str, Any]], joints: Sequence[str]) -> str:
    head = "| controller | " + " | ".join(f"{j} RMSE [rad]" for j in joints) + " |"
    sep = "|---|" + "---:|" * len(joints)
    rows = ["| " + " | ".join(row) + " |" for row in table4_rows(reports, joints)]
    return "\n".join([head, sep, *rows])


METRIC_COLUMNS = (
    ("rmse_rad", "RMSE [rad]"),
    ("rmse_after_transient_rad", "RMSE t ≥ {transient:g} s [rad]"),
    ("max_abs_error_rad", "max abs error [rad]"),
    ("settling_time_s", "settling time [s]"),
    ("torque_total_variation_nm", "torque TV [N m]"),
)


def metrics_markdown(reports: Sequence[dict[str, Any]]) -> str:
    transient = reports[0]["transient_s"] if reports else TRANSIENT_S
    head = "| controller | joint | " + " | ".join(h.format(transient=transient) for _, h in METRIC_COLUMNS) + " |"
    sep = "|---|---|" + "---:|" * len(METRIC_COLUMNS)
    rows = []
    for r in reports:
        for j in r["joints"]:
            digits = {"settling_time_s": 2, "torque_total_variation_nm": 2}
            cells = [_fmt(r[k].get(j), digits.get(k, 4)) for k, _ in METRIC_COLUMNS]
            rows.append(f"| {r['label']} | {j} | " + " | ".join(cells) + " |")
    lines = [head, sep, *rows]
    ee = [(r["label"], r["ee_path_error"]) for r in reports if r.get("ee_path_error")]
    if ee:
        lines += ["", "| controller | end-effector path error RMSE [m] | end-effector path error max [m] |",
                  "|---|---:|---:|"]
        lines += [f"| {label} | {e['rmse_m']:.4f} | {e['max_m']:.4f} |" for label, e in ee]
    return "\n".join(lines)


def _csv(rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for row in rows:
        writer.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def metrics_csv(reports: Sequence[dict[str, Any]]) -> str:
    rows: list[list[Any]] = [["run", "controller", "joint", *(k for k, _ in METRIC_COLUMNS), "samples",
                              "duration_s", "complete", "bag"]]
    for r in reports:
        for j in r["joints"]:
            rows.append([r["run"], r["label"], j, *(r[k].get(j) for k, _ in METRIC_COLUMNS), r["samples"],
                         r["duration_s"], r["complete"], r["bag"]])
    return _csv(rows)


def table4_csv(reports: Sequence[dict[str, Any]], joints: Sequence[str]) -> str:
    rows: list[list[Any]] = [["controller", *(f"{j}_rmse_rad" for j in joints)]]
    rows += [[r["label"], *(r["rmse_rad"].get(j) for j in joints)] for r in reports]
    return _csv(rows)


def markdown_table(report: dict[str, Any]) -> str:
    """The printed summary of one run's report dict (kept for callers of the first version)."""
    return "\n".join([f"Run report: {report['bag']}", "", metrics_markdown([report])])


# --------------------------------------------------------------------------- report.md
