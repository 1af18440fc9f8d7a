"""``uwarm experiment``: scenarios run offline on the pure cores (no ROS), singly or as sweeps.

    uwarm experiment --scenario paper_disturbance --controller adrc --rate 20 [--rho 0.7] [--seed N]
                     [--json out.json] [--config-dir DIR] [--model OVERLAY] [--set KEY=VALUE ...]
                     [--sim-set KEY=VALUE ...]
    uwarm experiment sweep [--controllers adrc,pd_fl] --scenarios paper_nominal,paper_disturbance
                     --rho 0.7,1,1.3 --rates 20,100,1000 --seeds 0 [--jobs N] [--scheduler ADDRESS]
                     [--resume] --out DIR/NAME
                     -> NAME.csv and NAME.md (one row per run), NAME.jsonl (every record as it finished)
    uwarm experiment tune [--controllers ...]        (uwarm_lab.tuning, see there)
    uwarm experiment robustness [--n 200] ...        (uwarm_lab.robustness, see there)

Sweeps run on dask.distributed (uwarm_lab.distributed): a LocalCluster of ``--jobs``
processes (default: the cores) unless ``--scheduler ADDRESS`` names a running cluster, or
``--scheduler serial`` (in this process). ``--resume`` skips the runs NAME.jsonl already holds.

Each run is ``offline.run_scenario``: the loop the lockstep graph runs, so the numbers equal a
lockstep bag's ``uwarm report`` for the same scenario and files. ``--set`` takes only keys a
controller reads or adrc_node's files hold (a typo exits 2, naming close keys); the record's
``rho`` is the one the controller used, the files' when ``--rho`` is not given. Metrics, per joint, of
e = qd - q at the control instants (k = 0..N, the states the sim publishes):

- ``rmse_rad``: RMSE over the whole run (what ``uwarm report`` gives from the bag);
- ``rmse_after_3s_rad``, ``max_abs_error_after_3s_rad``: after the initial transient;
- ``max_abs_error_windows_rad``: max |e| in [3, 10] s and [13, end] s (the Eq. 19 step
  at 10 s is excluded with its 3 s transient);
- ``torque_total_variation_Nm``: sum over periods of |tau_k - tau_{k-1}| (chattering).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import difflib
import json
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_control.controllers import controller_params, known_keys
from uwarm_core.config import ConfigError
from uwarm_core.paths import config_dir
from uwarm_sim.scenarios import scenario_path

from uwarm_control import registry

from .distributed import add_backend_args, cluster, run_tasks
from .offline import JOINTS, Run, RunSpec, run_batch
from .overrides import key_values, model_overrides

T_SETTLE = 3.0  # s: the paper's "first 3 s" transient
WINDOWS = ((3.0, 10.0), (13.0, None))


def _per_joint(x: Iterable[float]) -> dict[str, float]:
    return {j: float(v) for j, v in zip(JOINTS, x, strict=True)}


def metrics(run: Run) -> dict[str, Any]:
    """The JSON metrics of one run (module doc)."""
    e, t = run.error, run.t
    late = t >= T_SETTLE - 1e-12
    windows = {}
    for lo, hi in WINDOWS:
        sel = (t >= lo - 1e-12) & ((t <= hi + 1e-12) if hi is not None else True)
        if np.any(sel):
            windows[f"{lo:g}-{hi:g}" if hi is not None else f"{lo:g}-end"] = _per_joint(np.max(np.abs(e[sel]), axis=0))
    none = dict.fromkeys(JOINTS)  # a run shorter than 3 s has no settled part
    return {
        "rmse_rad": _per_joint(run.rmse()),
        "rmse_after_3s_rad": _per_joint(run.rmse(T_SETTLE)) if np.any(late) else none,
        "max_abs_error_after_3s_rad": _per_joint(np.max(np.abs(e[late]), axis=0)) if np.any(late) else none,
        "max_abs_error_windows_rad": windows,
        "torque_total_variation_Nm": _per_joint(np.sum(np.abs(np.diff(run.tau, axis=0)), axis=0)),
        "rejected": int(run.rejected),
        "samples": int(t.size),
        "duration_s": float(t[-1]),
    }


def run_one(scenario: str, controller: str, rate: float | None = None, rho: float | None = None,
            seed: int | None = None, cfg: str | Path | None = None,
            overrides: Mapping[str, Any] | None = None,
            sim_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One run as a JSON-ready record; a refused configuration or a blown-up plant is a
    record with ``status`` saying so (a sweep goes on)."""
    return run_tasks_together([{"scenario": scenario, "controller": controller, "rate": rate, "rho": rho,
                                "seed": seed, "cfg": cfg, "overrides": overrides,
                                "sim_overrides": sim_overrides}])[0]


def run_tasks_together(tasks: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """``run_task``'s records of several runs, stepped as one batch where they share a scenario and a
    rate (``offline.run_batch``); each as its run alone gives it. ``wall_s``: the batch's wall time
    shared out over its runs."""
    recs, specs = [], []
    for t in tasks:
        cfg = Path(t["cfg"]) if t.get("cfg") is not None else config_dir()
        recs.append({"scenario": t["scenario"], "controller": t["controller"], "rate_hz": t["rate"], "rho": t["rho"],
                     "seed": t["seed"], "overrides": dict(t.get("overrides") or {}),
                     "sim_overrides": dict(t.get("sim_overrides") or {})})
        specs.append(RunSpec(cfg, t["scenario"], t.get("overrides"), controller=t["controller"], rate_hz=t["rate"],
                             rho=t["rho"], seed=t["seed"], sim_overrides=t.get("sim_overrides")))
    start = time.perf_counter()
    results = run_batch(specs)
    wall = (time.perf_counter() - start) / max(len(specs), 1)
    return [_record(rec, result, wall) for rec, result in zip(recs, results, strict=True)]


def _record(rec: dict[str, Any], result: Run | Exception, wall: float) -> dict[str, Any]:
    if isinstance(result, ConfigError):
        return {**rec, "status": f"refused: {result}"}
    if isinstance(result, FloatingPointError):
        return {**rec, "status": f"diverged: {result}"}
    if isinstance(result, Exception):  # a sweep records a run's bug as that run's status, never loses it
        return {**rec, "status": f"error: {type(result).__name__}: {result}"}
    rec.update(metrics(result))
    rec["rho"] = result.rho  # what the controller used: the files' value when --rho is not given
    rec["status"] = "ok"
    rec["wall_s"] = round(wall, 3)
    return rec


def check_inputs(cfg: Path | None, scenarios: Sequence[str], overrides: Mapping[str, Any]) -> Path:
    """The config directory, after checking it, the scenarios and the ``--set`` keys: a typo must
    not run with the files' value unnoticed. Known keys: adrc_node's files' and the controllers'."""
    cfg = Path(cfg) if cfg is not None else config_dir()
    if not cfg.is_dir():
        raise ConfigError(f"config directory {cfg} does not exist (--config-dir, or $UWARM_ROOT/config)")
    known = set(known_keys())
    for scenario in scenarios:
        known |= set(controller_params(cfg, scenario_file=scenario_path(cfg, scenario)))
    for key in overrides:
        if key not in known:
            close = difflib.get_close_matches(key, sorted(known), n=3, cutoff=0.6)
            files = ", ".join(str(f) for f in registry.config_files(cfg))
            hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else \
                f"; controller keys are those of {files} and {cfg / 'arm.yaml'}"
            raise ConfigError(f"--set {key!r}: unknown controller key{hint}")
    return cfg


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise ConfigError(f"{what} {text!r}: expected comma-separated numbers") from exc


def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _cell(x: Any) -> str:
    return f"{x:.4f}" if isinstance(x, float) else ("" if x is None else str(x))


COLUMNS = ("controller", "scenario", "rate_hz", "rho", "seed", "status")
METRIC_COLUMNS = (("rmse_rad", "rmse"), ("rmse_after_3s_rad", "rmse>=3s"),
                  ("max_abs_error_after_3s_rad", "max>=3s"), ("torque_total_variation_Nm", "TV"))


def table_rows(records: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    header = list(COLUMNS[:-1])
    for _key, short in METRIC_COLUMNS:
        header += [f"{short} j1", f"{short} j2"]
    header += ["max 3-10 j1", "max 3-10 j2", "max 13-end j1", "max 13-end j2", "rejected", "status"]
    rows = []
    for r in records:
        row: list[Any] = [r.get(c) for c in COLUMNS[:-1]]
        for key, _short in METRIC_COLUMNS:
            row += [r.get(key, {}).get(j) for j in JOINTS]
        for w in ("3-10", "13-end"):
            row += [r.get("max_abs_error_windows_rad", {}).get(w, {}).get(j) for j in JOINTS]
        row += [r.get("rejected"), r.get("status", "")[:60]]
        rows.append(row)
    return header, rows


def write_table(records: Sequence[Mapping[str, Any]], out: Path) -> tuple[Path, Path]:
    """``out.csv`` and ``out.md``; metrics in rad (TV in N m)."""
    header, rows = table_rows(records)
    out.parent.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out.with_suffix(".csv"), out.with_suffix(".md")
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([["" if x is None else x for x in row] for row in rows])
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(x) for x in row) + " |" for row in rows]
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path


def run_task(scenario: str, controller: str, rate: float | None, rho: float | None, seed: int | None,
             cfg: Path | None = None, overrides: Mapping[str, Any] | None = None,
             sim_overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The task form of :func:`run_one` (keyword arguments: a journal keys a run by them)."""
    return run_one(scenario, controller, rate, rho, seed, cfg, overrides, sim_overrides)


run_task.batch = run_tasks_together  # type: ignore[attr-defined]  # distributed: a chunk of tasks as one batch


def _describe(task: Mapping[str, Any]) -> dict[str, Any]:
    return {"scenario": task["scenario"], "controller": task["controller"], "rate_hz": task["rate"],
            "rho": task["rho"], "seed": task["seed"], "overrides": dict(task.get("overrides") or {}),
            "sim_overrides": dict(task.get("sim_overrides") or {})}


def journal_path(out: Path) -> Path:
    """Where a sweep's records go as they finish: beside the table, ``NAME.jsonl``."""
    return out.with_suffix(".jsonl")


def sweep(controllers: Sequence[str], scenarios: Sequence[str], rhos: Sequence[float | None],
          rates: Sequence[float | None], seeds: Sequence[int | None], cfg: Path | None = None,
          jobs: int | None = None, overrides: Mapping[str, Any] | None = None,
          progress: bool = True, sim_overrides: Mapping[str, Any] | None = None, *,
          scheduler: str | None = None, journal: Path | None = None, resume: bool = False,
          client: Any = None) -> list[dict[str, Any]]:
    """Every combination, on dask.distributed (``client``, or the cluster ``scheduler`` names:
    None a LocalCluster of ``jobs`` processes, ``serial`` this process), in the grid's order
    whatever the completion order; ``journal``/``resume`` as in uwarm_lab.distributed."""
    tasks = [{"scenario": s, "controller": c, "rate": rate, "rho": rho, "seed": seed,
              "cfg": None if cfg is None else str(cfg), "overrides": dict(overrides or {}),
              "sim_overrides": dict(sim_overrides or {})}
             for c, s, rate, rho, seed in product(controllers, scenarios, rates, rhos, seeds)]
    with contextlib.nullcontext(client) if client is not None else cluster(scheduler, jobs) as cl:
        return run_tasks(run_task, tasks, client=cl, journal=journal, resume=resume, progress=progress,
                         describe=_describe)


def _print_summary(rec: Mapping[str, Any]) -> None:
    if rec["status"] != "ok":
        print(f"{rec['controller']} on {rec['scenario']}: {rec['status']}")
        return
    print(f"{rec['controller']} on {rec['scenario']} ({rec['samples']} samples, {rec['wall_s']} s wall)")
    windows = rec["max_abs_error_windows_rad"]
    for j in JOINTS:
        in_windows = "".join(f", max|e| in {w} s {windows[w][j]:.4f}" for w in windows)
        print(f"  {j}: RMSE {rec['rmse_rad'][j]:.4f} rad, after 3 s {_cell(rec['rmse_after_3s_rad'][j])}, "
              f"max|e| after 3 s {_cell(rec['max_abs_error_after_3s_rad'][j])}{in_windows}, "
              f"TV {rec['torque_total_variation_Nm'][j]:.1f} N m")


def _single(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="uwarm experiment", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", required=True)
    p.add_argument("--controller", default=registry.DEFAULT, help=f"one of {', '.join(registry.names())}")
    p.add_argument("--rate", type=float, default=None, help="control rate, Hz (default: the files', 20)")
    p.add_argument("--rho", type=float, default=None, help="Eq. 18 inertia factor of the nominal model")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--json", type=Path, default=None, help="write the metrics here")
    p.add_argument("--config-dir", type=Path, default=None)
    p.add_argument("--model", type=Path, default=None, metavar="FILE",
                   help="a params overlay for the controllers' nominal model and friction (uwarm identify --out)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="controller key override")
    p.add_argument("--sim-set", action="append", default=[], metavar="KEY=VALUE",
                   help="sim_node key override, e.g. sensors.enabled=true")
    ns = p.parse_args(argv)
    if ns.controller not in registry.names():
        print(f"uwarm experiment: unknown controller {ns.controller!r}; known: {list(registry.names())}",
              file=sys.stderr)
        return 2
    overrides = {**model_overrides(ns.model), **key_values(ns.set)}
    cfg = check_inputs(ns.config_dir, [ns.scenario], overrides)
    rec = run_one(ns.scenario, ns.controller, ns.rate, ns.rho, ns.seed, cfg, overrides, key_values(ns.sim_set))
    if ns.json is not None:
        ns.json.parent.mkdir(parents=True, exist_ok=True)
        ns.json.write_text(json.dumps(rec, indent=2) + "\n")
    _print_summary(rec)
    return 0 if rec["status"] == "ok" else 1


def _sweep(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="uwarm experiment sweep")
    p.add_argument("--controllers", default=",".join(registry.tuned()),
                   help="comma-separated (default: the tuned ones, compared by the one procedure)")
    p.add_argument("--scenarios", default="paper_disturbance")
    p.add_argument("--rho", default="1")
    p.add_argument("--rates", default="20")
    p.add_argument("--seeds", default="0")
    add_backend_args(p)
    p.add_argument("--out", type=Path, required=True, help="table path without suffix (.csv, .md; .jsonl: records)")
    p.add_argument("--json", type=Path, default=None, help="also write every record")
    p.add_argument("--config-dir", type=Path, default=None)
    p.add_argument("--model", type=Path, default=None, metavar="FILE",
                   help="a params overlay for the controllers' nominal model and friction (uwarm identify --out)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--sim-set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--no-progress", action="store_true")
    ns = p.parse_args(argv)
    controllers = registry.parse(ns.controllers)
    seeds = [int(x) for x in _floats(ns.seeds, "--seeds")]
    scenarios, overrides = _names(ns.scenarios), {**model_overrides(ns.model), **key_values(ns.set)}
    cfg = check_inputs(ns.config_dir, scenarios, overrides)
    records = sweep(controllers, scenarios, _floats(ns.rho, "--rho"), _floats(ns.rates, "--rates"), seeds, cfg,
                    ns.jobs, overrides, progress=not ns.no_progress, sim_overrides=key_values(ns.sim_set),
                    scheduler=ns.scheduler, journal=journal_path(ns.out), resume=ns.resume)
    csv_path, md_path = write_table(records, ns.out)
    if ns.json is not None:
        ns.json.write_text(json.dumps(records, indent=2) + "\n")
    print(md_path.read_text(), end="")
    print(f"wrote {csv_path} and {md_path}")
    return 0 if all(r["status"] == "ok" for r in records) else 1


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "sweep":
            return _sweep(argv[1:])
        if argv and argv[0] == "robustness":
            from .robustness import main as robustness_main

            return robustness_main(argv[1:])
        if argv and argv[0] == "tune":
            from .tuning import main as tune_main

            return tune_main(argv[1:])
        return _single(argv)
    except ConfigError as exc:
        print(f"uwarm experiment: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
