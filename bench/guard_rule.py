"""The guard's two choices, measured. (1) Its online threshold against the robustness study's
verdicts: the tuned ADRC on the study's plant variations; for each (window, reversals) of the
online rule, on how many runs it would fire (anywhere in the run), by the study's verdict.
(2) Its fallback gains: paper_disturbance over long command delays, rho and friction; the rule's
reversals in the last 5 s and the max error. A benchmark of choices, not a test.

    bash -c 'source scripts/env.sh && python bench/guard_rule.py [--n 200] [--seed 0] [--out FILE]'
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_control.guard import FALLBACK_KEYS, fallback_params  # noqa: E402
from uwarm_control.limit_cycle import LC_STEP, ReversalCounter, limit_cycle_reversals, window_samples  # noqa: E402
from uwarm_core.config import period_s  # noqa: E402
from uwarm_lab.offline import run_scenario, sim_params  # noqa: E402

from uwarm_lab import robustness  # noqa: E402

WINDOWS_S = (2.0,)
THRESHOLDS = tuple(range(4, 13))
DELAYS_S = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
RHOS = (0.7, 1.3)
FRICTION = (0.5, 1.8)  # x the nominal; 2 makes the friction too stiff for the plant's RK4 step


def fallback_table(cfg: Path, nominal: dict[str, Any], limit: list[float]) -> list[str]:
    """The fallback set (guard.fallback.*) on paper_disturbance: worst over rho and friction per delay."""
    gains = {key: fallback_params({})[key] for key in FALLBACK_KEYS.values()}
    lines = ["", f"## The fallback set {gains} (linear ESO and law) on {robustness.SCENARIO}", "",
             f"Worst over rho {RHOS} and friction x{FRICTION} per command delay (sim key "
             "`actuators.command_delay_s`); reversals: the study's rule in the last 5 s (limit-cycled at 10).", "",
             "| command delay [ms] | reversals, worst joint | max error after 3 s [rad] |", "|---:|---:|---:|"]
    for d in DELAYS_S:
        worst_rev, worst_e = 0, 0.0
        for rho in RHOS:
            for f in FRICTION:
                sim = {"actuators.command_delay_s": d,
                       "actuators.coulomb_friction": [f * float(x) for x in nominal["actuators.coulomb_friction"]],
                       "actuators.viscous_friction": [f * float(x) for x in nominal["actuators.viscous_friction"]]}
                run = run_scenario(cfg, robustness.SCENARIO, gains, rho=rho, sim_overrides=sim)
                worst_rev = max(worst_rev, *limit_cycle_reversals(run.t, run.tau, limit))
                worst_e = max(worst_e, float(np.abs(run.error[run.t >= 3.0]).max()))
        lines.append(f"| {1e3 * d:.0f} | {worst_rev} | {worst_e:.2f} |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    ns = ap.parse_args()
    cfg = ROOT / "config"
    nominal = sim_params(cfg, robustness.SCENARIO)
    limit = [float(x) for x in nominal["arm.torque_limit"]]
    dt = period_s(robustness.RATE_HZ)
    t0 = time.perf_counter()
    runs = []  # (verdict, delay, {window: the largest online count over the run})
    for i, v in enumerate(robustness.sample_variations(ns.n, ns.seed, float(nominal.get("physics_dt", 1e-3)))):
        run = run_scenario(cfg, robustness.SCENARIO, controller="adrc", rate_hz=robustness.RATE_HZ, rho=v["rho"],
                           seed=i, sim_overrides=robustness.sim_overrides(v, nominal))
        verdict, _ = robustness.classify(run, limit)
        peak = {}
        for w in WINDOWS_S:
            counter = ReversalCounter(limit, LC_STEP, window_samples(w, dt))
            peak[w] = max(int(counter.push(x).max()) for x in run.tau)
        runs.append((verdict or "passed", v["command_delay_s"], peak))
    wall = time.perf_counter() - t0
    verdicts = ("limit-cycled", "passed", "saturated", "diverged")
    total = {c: sum(r[0] == c for r in runs) for c in verdicts}
    lines = [f"# The guard's online rule against the study's verdicts (tuned ADRC, {ns.n} variations, seed {ns.seed})",
             "", f"Command: `python bench/guard_rule.py --n {ns.n} --seed {ns.seed}` ({wall:.0f} s, one process, "
             f"{time.strftime('%Y-%m-%d')}). "
             "Each run: the study's variation (uwarm_lab.robustness), the study's verdict on it, and the "
             "online rule (uwarm_control.limit_cycle, the study's increment of "
             f"{LC_STEP:g} x the torque limit) over every window of the run: does it reach the threshold anywhere?",
             "", "| window [s] | reversals | " + " | ".join(f"fires on {c} ({total[c]})" for c in verdicts)
             + " | least delay of a passed run it fires on [ms] |",
             "|---:|---:|" + "---:|" * (len(verdicts) + 1)]
    for w in WINDOWS_S:
        for n in THRESHOLDS:
            fired = [r for r in runs if r[2][w] >= n]
            passed = [r[1] for r in fired if r[0] == "passed"]
            cells = [str(sum(r[0] == c for r in fired)) for c in verdicts]
            cells.append(f"{1e3 * min(passed):.0f}" if passed else "-")
            lines.append(f"| {w:g} | {n} | " + " | ".join(cells) + " |")
    delays = np.array([r[1] for r in runs])
    lines += ["", f"Command delays of the variations: 0-{1e3 * delays.max():.0f} ms (the study's DELAY_MAX_S)."]
    lines += fallback_table(cfg, nominal, limit)
    text = "\n".join(lines) + "\n"
    print(text)
    if ns.out is not None:
        ns.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
