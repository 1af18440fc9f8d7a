"""``uwarm experiment robustness``: Monte Carlo over plant variations, every controller on the same ones.

    uwarm experiment robustness [--n 200] [--controllers adrc,pd_fl,...] [--scenario paper_disturbance]
                                [--rate 20] [--seed 0] [--delay-known S [--model FILE]] [--jobs N]
                                [--scheduler ADDRESS] [--resume] [--out bench/results/robustness]
    -> OUT.md (table, ranges, rules), OUT.csv (the table), OUT.png (figure), OUT.jsonl (every run)

Run i applies variation i to every controller (``--controllers``, default: every registered one):
the N variations are drawn once from ``numpy.random.default_rng(--seed)``, factor by factor, so
they do not depend on the controllers listed; the plant's own seed (sensor noise) is i. Each
variation goes through ``run_scenario``'s existing paths, the controller's nominal model is the
files' (it knows none of this):

- inertia: ``rho`` ~ U(0.7, 1.3), the controller's Eq. 18 model-error factor (controller key);
- friction: ``actuators.coulomb_friction`` and ``.viscous_friction`` of both joints times one
  factor, log-uniform on [0.5, 2] (as likely halved as doubled; config/arm.yaml's values are
  themselves assumptions);
- command delay: ``actuators.command_delay_s`` = k physics steps, k uniform on 0..30 ms / physics_dt (the
  paper's RS232 rig will likely have 15-30 ms; the controllers assume ``loop.command_delay_s``).
  ``--delay-known S`` studies a commissioned arm instead: the controllers are told S
  (``loop.command_delay_s``) and the plant's delay is drawn within ``DELAY_TOLERANCE_S`` of it
  (``delay_range``); ``--model FILE`` adds a params overlay's controller keys (``uwarm identify``'s,
  or the commissioned gains ``uwarm experiment tune --delay-known S`` writes);
- encoders: ``sensors.enabled`` (14-bit quantization, config/sim.yaml) with
  ``position_noise_std`` ~ U(0, 5e-4) rad (up to 1.3 counts of the 16384-count encoder:
  assumption, electrical noise and backlash jitter; the FHA-C catalog gives no noise figure) and
  ``velocity_noise_std`` ~ U(0, 0.02) rad/s (assumption: on top of the differentiated,
  quantized position, whose own noise is 1 count per period, 0.0077 rad/s at 20 Hz);
- current: ``water.current_velocity`` of speed ~ U(0, 0.3) m/s in a direction ~ U(0, 2 pi) in the
  arm's plane (sim only);
- payload: a point mass ~ U(0, 1) kg at link 2's tip (assumption: a gripper and a small tool;
  its volume, so its buoyancy and added mass, neglected), as sim overrides of ``arm.link_mass``,
  ``arm.link_com`` and ``arm.link_izz`` of link 2 (``payload_link``: parallel-axis theorem).

Failure of a run, first cause that applies (``classify``):

- **diverged**: the plant blew up (non-finite state), the controller refused its configuration,
  another error, or ``max |qd - q| > pi`` rad (half a turn: the arm is lost);
- **limit-cycled**: in the last ``LC_WINDOW_S`` s, some joint's torque increments reverse sign
  with both increments at least ``LC_STEP`` of its torque limit at least ``LC_REVERSALS`` times
  (>= 5 full swings of >= 20 % of the limit peak to peak: a slew/limit cycle or chattering,
  not tracking, which moves the torque smoothly at 0.5-0.8 rad/s; the rule and its constants:
  ``uwarm_control.limit_cycle``, which the loop's online guard runs too);
- **saturated**: |tau| at its limit (within 1e-9) on some joint in more than 20 % of the periods.

Statistics per controller: median and 95th percentile of each joint's RMSE over the runs that
did not diverge (a diverged run has no meaningful RMSE), and the failure rates.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_control.base import COMMAND_DELAY
from uwarm_control.limit_cycle import LC_REVERSALS, limit_cycle_reversals
from uwarm_core.config import ConfigError
from uwarm_core.paths import config_dir

from uwarm_control import registry

from .distributed import SERIAL, add_backend_args, cluster, run_tasks
from .offline import JOINTS, Run, RunSpec, run_batch, run_spec, sim_params
from .overrides import model_overrides

N_DEFAULT = 200
SCENARIO = "paper_disturbance"
RATE_HZ = 20.0
RHO = (0.7, 1.3)
FRICTION = (0.5, 2.0)        # factor, log-uniform
DELAY_MAX_S = 0.030
# A commissioned delay: the plant's within +-5 ms of the controllers' model (the RS232 rig's frames
# are timed to about that from the link budget, docs/pool.md; issue 21 item 2).
DELAY_TOLERANCE_S = 0.005
POSITION_NOISE = (0.0, 5e-4)  # rad
VELOCITY_NOISE = (0.0, 0.02)  # rad/s
CURRENT = (0.0, 0.3)          # m/s
PAYLOAD = (0.0, 1.0)          # kg
DIVERGED_ERROR = math.pi      # rad
SATURATED_FRACTION = 0.2
CAUSES = ("diverged", "limit-cycled", "saturated")
# Notes written by hand below this line in OUT.md survive a rerun (e.g. with more controllers).
NOTES_MARKER = "<!-- notes written by hand: kept when the study is rerun -->"


def payload_link(mass: float, com: float, izz: float, length: float, payload: float) -> tuple[float, float, float]:
    """A link with a point mass ``payload`` [kg] at its tip: (mass, joint-to-COM distance, inertia
    about the new COM), by the parallel-axis theorem."""
    m = mass + payload
    c = (mass * com + payload * length) / m
    return m, c, izz + mass * (com - c) ** 2 + payload * (length - c) ** 2


def delay_range(known: float | None = None) -> tuple[float, float]:
    """The plant delays the study draws [s]: 0-DELAY_MAX_S when the controllers do not know the delay,
    else ``known`` +- DELAY_TOLERANCE_S (not below 0)."""
    if known is None:
        return 0.0, DELAY_MAX_S
    if not (math.isfinite(known) and 0.0 <= known <= 0.1):
        raise ConfigError(f"--delay-known {known}: allowed range [0, 0.1] s")
    return max(0.0, known - DELAY_TOLERANCE_S), known + DELAY_TOLERANCE_S


def sample_variations(n: int, seed: int, physics_dt: float,
                      delays: tuple[float, float] = (0.0, DELAY_MAX_S)) -> list[dict[str, float]]:
    """N variations, each factor drawn as a whole block from one seeded Generator (module doc);
    ``delays``: the plant delay's range [s] (``delay_range``)."""
    if n < 1:
        raise ConfigError(f"--n {n}: allowed range [1, inf)")
    rng = np.random.default_rng(seed)
    rho = rng.uniform(*RHO, n)
    friction = np.exp(rng.uniform(*np.log(FRICTION), n))
    delay = rng.integers(round(delays[0] / physics_dt), round(delays[1] / physics_dt), n, endpoint=True) * physics_dt
    pos_noise = rng.uniform(*POSITION_NOISE, n)
    vel_noise = rng.uniform(*VELOCITY_NOISE, n)
    speed = rng.uniform(*CURRENT, n)
    heading = rng.uniform(0.0, 2.0 * math.pi, n)
    payload = rng.uniform(*PAYLOAD, n)
    return [{"rho": float(rho[i]), "friction_factor": float(friction[i]), "command_delay_s": float(delay[i]),
             "position_noise_std": float(pos_noise[i]), "velocity_noise_std": float(vel_noise[i]),
             "current_speed": float(speed[i]), "current_heading": float(heading[i]), "payload_kg": float(payload[i])}
            for i in range(n)]


def sim_overrides(variation: Mapping[str, float], nominal: Mapping[str, Any]) -> dict[str, Any]:
    """The sim keys of one variation, from the scenario's nominal plant parameters."""
    f = variation["friction_factor"]
    mass, com, izz = (list(map(float, nominal[k])) for k in ("arm.link_mass", "arm.link_com", "arm.link_izz"))
    length = float(nominal["arm.link_length"][1])
    mass[1], com[1], izz[1] = payload_link(mass[1], com[1], izz[1], length, variation["payload_kg"])
    v, h = variation["current_speed"], variation["current_heading"]
    return {
        "actuators.coulomb_friction": [f * float(x) for x in nominal["actuators.coulomb_friction"]],
        "actuators.viscous_friction": [f * float(x) for x in nominal["actuators.viscous_friction"]],
        "actuators.command_delay_s": variation["command_delay_s"],
        "sensors.enabled": True,
        "sensors.position_noise_std": variation["position_noise_std"],
        "sensors.velocity_noise_std": variation["velocity_noise_std"],
        "water.current_velocity": [v * math.cos(h), v * math.sin(h)],
        "arm.link_mass": mass, "arm.link_com": com, "arm.link_izz": izz,
    }


def saturated_fraction(tau: np.ndarray, limit: Sequence[float]) -> float:
    """Fraction of the periods with some joint's |tau| at its limit."""
    at = np.abs(tau) >= np.asarray(limit, dtype=float) * (1.0 - 1e-9)
    return float(np.mean(np.any(at, axis=1))) if tau.size else 0.0


def classify(run: Run, limit: Sequence[float]) -> tuple[str | None, dict[str, Any]]:
    """(failure cause or None, the measured quantities behind it) of a finished run."""
    e = run.error
    max_e = float(np.max(np.abs(e))) if np.all(np.isfinite(e)) else math.inf
    reversals = limit_cycle_reversals(run.t, run.tau, limit)
    sat = saturated_fraction(run.tau, limit)
    facts = {"max_abs_error_rad": max_e, "torque_reversals": reversals, "saturated_fraction": sat}
    if not (math.isfinite(max_e) and max_e <= DIVERGED_ERROR):
        return "diverged", facts
    if max(reversals) >= LC_REVERSALS:
        return "limit-cycled", facts
    if sat > SATURATED_FRACTION:
        return "saturated", facts
    return None, facts


def variation_run(cfg: Path, scenario: str, controller: str, index: int, variation: Mapping[str, float],
                  rate: float, nominal: Mapping[str, Any], overrides: Mapping[str, Any] | None = None) -> Run:
    """Variation ``index`` of the study run under ``controller`` (``overrides``: its keys, as the tuning
    tries them); ``nominal``: the scenario's plant parameters (``sim_params``). Raises as run_scenario."""
    return run_spec(variation_spec(cfg, scenario, controller, index, variation, rate, nominal, overrides))


def variation_spec(cfg: Path, scenario: str, controller: str, index: int, variation: Mapping[str, float],
                   rate: float, nominal: Mapping[str, Any], overrides: Mapping[str, Any] | None = None) -> RunSpec:
    """``variation_run``'s run, as ``offline.run_batch`` takes it."""
    return RunSpec(cfg, scenario, overrides, controller=controller, rate_hz=rate, rho=variation["rho"], seed=index,
                   sim_overrides=sim_overrides(variation, nominal))


def torque_limit(nominal: Mapping[str, Any]) -> list[float]:
    """The arm's torque limit per joint, the failure rules' scale."""
    return [float(x) for x in nominal["arm.torque_limit"]]


def run_variation(controller: str, index: int, variation: Mapping[str, float], scenario: str, rate: float,
                  cfg: str | None = None, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One run of the study as a record (a worker's task); ``overrides``: controller keys, as
    ``variation_run`` takes them."""
    return run_variations([{"controller": controller, "index": index, "variation": variation, "scenario": scenario,
                            "rate": rate, "cfg": cfg, **({"overrides": overrides} if overrides else {})}])[0]


def run_variations(tasks: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The records of several of the study's runs (``run_variation``'s tasks), stepped as one batch where
    they share a scenario and a rate (``offline.run_batch``): each record as its run alone gives it."""
    recs, specs, nominals = [], [], []
    nominal_of: dict[tuple[Path, str], dict[str, Any]] = {}  # read once per scenario (only read from)
    for task in tasks:
        cfg = task.get("cfg")
        cfg_path = Path(cfg) if cfg is not None else config_dir()
        overrides = task.get("overrides")
        recs.append({"controller": task["controller"], "index": task["index"], "scenario": task["scenario"],
                     "rate_hz": task["rate"], "variation": dict(task["variation"]),
                     **({"overrides": dict(overrides)} if overrides else {})})
        key = (cfg_path, task["scenario"])
        if key not in nominal_of:
            nominal_of[key] = sim_params(cfg_path, task["scenario"])
        nominal = nominal_of[key]
        nominals.append(nominal)
        specs.append(variation_spec(cfg_path, task["scenario"], task["controller"], task["index"], task["variation"],
                                    task["rate"], nominal, overrides))
    results = run_batch(specs)
    return [_record(rec, result, nominal) for rec, result, nominal in zip(recs, results, nominals, strict=True)]


def _record(rec: dict[str, Any], result: Run | Exception, nominal: Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(result, ConfigError):
        return {**rec, "status": "ok", "failure": "diverged", "cause": f"refused: {result}"[:300]}
    if isinstance(result, FloatingPointError):
        return {**rec, "status": "ok", "failure": "diverged", "cause": f"non-finite: {result}"[:300]}
    if isinstance(result, Exception):  # a bug in one run is that run's record, the study goes on
        return {**rec, "status": "ok", "failure": "diverged",
                "cause": f"error: {type(result).__name__}: {result}"[:300]}
    failure, facts = classify(result, torque_limit(nominal))
    rmse = result.rmse()
    return {**rec, "status": "ok", "failure": failure, **facts,
            "rmse_rad": {j: float(v) for j, v in zip(JOINTS, rmse, strict=True)}}


run_variation.batch = run_variations  # type: ignore[attr-defined]  # distributed: a chunk of tasks as one batch


def tasks_for(controllers: Sequence[str], variations: Sequence[Mapping[str, float]], scenario: str, rate: float,
              cfg: Path | None, overrides: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    extra = {"overrides": dict(overrides)} if overrides else {}
    return [{"controller": c, "index": i, "variation": dict(v), "scenario": scenario, "rate": rate,
             "cfg": None if cfg is None else str(cfg), **extra} for c in controllers for i, v in enumerate(variations)]


def summarize(records: Sequence[Mapping[str, Any]], controllers: Sequence[str]) -> list[dict[str, Any]]:
    """Per controller: runs, median and p95 RMSE per joint (runs not diverged), failure rates."""
    rows = []
    for c in controllers:
        recs = [r for r in records if r["controller"] == c]
        # A run whose worker was lost every try (distributed: status "failed ...") counts as diverged.
        causes = [r.get("failure") if r.get("status") == "ok" else "diverged" for r in recs]
        ok = [r for r, f in zip(recs, causes, strict=True) if f != "diverged"]
        row: dict[str, Any] = {"controller": c, "runs": len(recs)}
        for j in JOINTS:
            vals = np.array([r["rmse_rad"][j] for r in ok])
            row[f"median_rmse_{j}"] = float(np.median(vals)) if vals.size else None
            row[f"p95_rmse_{j}"] = float(np.percentile(vals, 95)) if vals.size else None
        n = max(len(recs), 1)
        row["failure_rate"] = sum(f is not None for f in causes) / n
        for cause in CAUSES:
            row[cause] = sum(f == cause for f in causes) / n
        rows.append(row)
    return rows


HEADER = ["controller", "runs", "median RMSE j1 [rad]", "p95 RMSE j1 [rad]", "median RMSE j2 [rad]",
          "p95 RMSE j2 [rad]", "failed", "diverged", "limit-cycled", "saturated >20 %"]


def _cells(row: Mapping[str, Any]) -> list[Any]:
    return [row["controller"], row["runs"], row["median_rmse_joint1"], row["p95_rmse_joint1"],
            row["median_rmse_joint2"], row["p95_rmse_joint2"], row["failure_rate"], *(row[c] for c in CAUSES)]


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    def fmt(i: int, x: Any) -> str:
        if x is None:
            return "-"
        if isinstance(x, float):
            return f"{100 * x:.1f} %" if i >= 6 else f"{x:.4f}"
        return str(x)
    lines = ["| " + " | ".join(HEADER) + " |", "|---|" + "---:|" * (len(HEADER) - 1)]
    lines += ["| " + " | ".join(fmt(i, x) for i, x in enumerate(_cells(r))) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        w.writerows([["" if x is None else x for x in _cells(r)] for r in rows])


def figure(records: Sequence[Mapping[str, Any]], rows: Sequence[Mapping[str, Any]], path: Path,
           title: str) -> None:
    """Box plot of each controller's worst-joint RMSE (runs not diverged), log axis, failure rate above."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["controller"] for r in rows]
    data = [[max(r["rmse_rad"].values()) for r in records
             if r["controller"] == c and r.get("status") == "ok" and r.get("failure") != "diverged"] or [math.nan]
            for c in names]
    fig, ax = plt.subplots(figsize=(1.6 * len(names) + 2.5, 4.5))
    ax.boxplot(data, whis=(5, 95), showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_yscale("log")
    ax.set_ylabel("worst-joint RMSE [rad] (whiskers: p5-p95)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    top = ax.get_ylim()[1]
    for k, r in enumerate(rows, start=1):
        ax.annotate(f"failed {100 * r['failure_rate']:.0f} %", (k, top), xytext=(0, -12), textcoords="offset points",
                    ha="center", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def study(controllers: Sequence[str], n: int = N_DEFAULT, *, scenario: str = SCENARIO, rate: float = RATE_HZ,
          seed: int = 0, cfg: Path | None = None, client: Any = None, scheduler: str | None = None,
          jobs: int | None = None, journal: Path | None = None, resume: bool = False,
          progress: bool = False, delay_known: float | None = None,
          overrides: Mapping[str, Any] | None = None) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(records, summary rows) of the study; records in (controller, index) order. ``delay_known``: a
    commissioned arm (module doc); ``overrides``: controller keys for every run (``--model``)."""
    nominal = sim_params(cfg or config_dir(), scenario)
    variations = sample_variations(n, seed, float(nominal.get("physics_dt", 1e-3)), delay_range(delay_known))
    overrides = {**(overrides or {}), **({} if delay_known is None else {COMMAND_DELAY.name: delay_known})}
    tasks = tasks_for(controllers, variations, scenario, rate, cfg, overrides)
    if client is not None:
        records = run_tasks(run_variation, tasks, client=client, journal=journal, resume=resume, progress=progress)
    else:
        with cluster(scheduler, jobs) as cl:
            records = run_tasks(run_variation, tasks, client=cl, journal=journal, resume=resume, progress=progress)
    return records, summarize(records, controllers)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uwarm experiment robustness", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=N_DEFAULT, help="runs per controller")
    p.add_argument("--controllers", default=",".join(registry.names()))
    p.add_argument("--scenario", default=SCENARIO)
    p.add_argument("--rate", type=float, default=RATE_HZ, help="control rate [Hz]")
    p.add_argument("--seed", type=int, default=0, help="seeds the variations")
    p.add_argument("--out", type=Path, default=Path("robustness"), help="path without suffix (.md .csv .png .jsonl)")
    p.add_argument("--delay-known", type=float, default=None, metavar="S",
                   help="a commissioned arm: the controllers told S, the plant's delay within +-5 ms of it")
    p.add_argument("--model", type=Path, default=None, metavar="FILE",
                   help="a params overlay for the controllers (uwarm identify --out; uwarm experiment tune "
                        "--delay-known S --write)")
    p.add_argument("--config-dir", type=Path, default=None)
    p.add_argument("--no-progress", action="store_true")
    add_backend_args(p)
    ns = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    names = registry.parse(ns.controllers)
    if not (math.isfinite(ns.rate) and ns.rate > 0):
        raise ConfigError(f"--rate {ns.rate}: allowed range (0, inf)")
    start = time.perf_counter()
    ns.out.parent.mkdir(parents=True, exist_ok=True)
    records, rows = study(names, ns.n, scenario=ns.scenario, rate=ns.rate, seed=ns.seed, cfg=ns.config_dir,
                          scheduler=ns.scheduler, jobs=ns.jobs, journal=ns.out.with_suffix(".jsonl"),
                          resume=ns.resume, progress=not ns.no_progress, delay_known=ns.delay_known,
                          overrides=model_overrides(ns.model))
    wall = time.perf_counter() - start
    table = markdown_table(rows)
    where = (f"a LocalCluster of {ns.jobs or os.cpu_count()} workers" if ns.scheduler is None
             else "in this process" if ns.scheduler == SERIAL else f"the cluster at {ns.scheduler}")
    write_csv(rows, ns.out.with_suffix(".csv"))
    lo, hi = delay_range(ns.delay_known)
    known = ("unknown to the controllers" if ns.delay_known is None
             else f"the controllers told {1e3 * ns.delay_known:g} ms")
    title = (f"{ns.scenario} at {ns.rate:g} Hz, {ns.n} plant variations per controller (seed {ns.seed}), "
             f"delay {1e3 * lo:g}-{1e3 * hi:g} ms, {known}" + (f", {ns.model.name}" if ns.model else ""))
    figure(records, rows, ns.out.with_suffix(".png"), title)
    command = "uwarm experiment robustness " + " ".join(list(sys.argv[1:] if argv is None else argv))
    md = (f"# Robustness study\n\n- command: `{command.strip()}`\n- date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}\n"
          f"- wall time: {wall:.1f} s for {len(records)} runs ({where}, {os.cpu_count()} cores here)\n"
          f"- {title}\n\n{table}\n![distribution per controller]({ns.out.with_suffix('.png').name})\n\n"
          f"Variations, failure rules and statistics: uwarm_lab/robustness.py (module doc); "
          f"every run: {ns.out.with_suffix('.jsonl').name}.\n")
    md_path = ns.out.with_suffix(".md")
    old = md_path.read_text() if md_path.is_file() else ""
    if NOTES_MARKER in old:
        md += "\n" + old[old.index(NOTES_MARKER):]
    md_path.write_text(md)
    print(table, end="")
    print(f"wrote {ns.out.with_suffix('.md')}, .csv, .png, .jsonl in {wall:.1f} s")
    lost = [r for r in records if r.get("status") != "ok"]
    if lost:
        print(f"{len(lost)} runs lost their worker every try (counted as diverged): {json.dumps(lost[0])[:200]}",
              file=sys.stderr)
    return 0
