"""The guard's two choices, measured. (1) Its online threshold against the robustness study's
verdicts: the tuned ADRC on the study's plant variations; for each (window, reversals) of the
online rule, on how many runs it would fire (anywhere in the run), by the study's verdict.
(2) Its fallback gains: the default set and its neighbours, their linear delay interval, and on
paper_nominal and paper_disturbance over long command delays, rho and friction, the study's
verdicts and the max error. A benchmark of choices, not a test.

    bash -c 'source scripts/env.sh && python bench/guard_rule.py [--n 200] [--seed 0] [--out FILE]'
    bash -c 'source scripts/env.sh && python bench/guard_rule.py --fallback-only'   (part 2 alone)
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
from uwarm_control.controllers import make_controller  # noqa: E402
from uwarm_control.guard import FALLBACK_OMEGA_C, FALLBACK_OMEGA_O, fallback_params  # noqa: E402
from uwarm_control.limit_cycle import LC_STEP, ReversalCounter, window_samples  # noqa: E402
from uwarm_control.margins import controller_margins, summary  # noqa: E402
from uwarm_core.config import load_params, period_s  # noqa: E402
from uwarm_lab.offline import run_scenario, sim_params  # noqa: E402

from uwarm_lab import robustness  # noqa: E402

WINDOWS_S = (2.0,)
THRESHOLDS = tuple(range(4, 13))
DELAYS_S = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)
RHOS = (0.7, 1.0, 1.3)
FRICTION = (0.5, 1.0, 1.8)  # x the nominal; 2 makes the friction too stiff for the plant's RK4 step
SCENARIOS = ("paper_nominal", robustness.SCENARIO)
# Sets compared with the fallback: the one it replaced (80 / 5 rad/s) and its neighbours on the margin's edge.
CANDIDATES = ((80.0, 5.0), (8.0, 4.0), (12.0, 2.5), (10.0, 3.0), (15.0, 3.0), (20.0, 3.0), (8.0, 2.0))


def _gains(omega_o: float, omega_c: float) -> dict[str, Any]:
    return {**fallback_params({}), "eso.omega_o": [omega_o] * 2, "law.omega_c": [omega_c] * 2}


def _margin_ms(gains: dict[str, Any], cfg: Path) -> str:
    """The set's linear delay interval (uwarm_control.margins), as the guard checks it at start-up."""
    params = {**load_params([cfg / f"{f}.yaml" for f in ("arm", "adrc")], "adrc_node"), **gains}
    law = make_controller("adrc", params, period_s(robustness.RATE_HZ), None)
    got = summary(controller_margins(law, 0.0))
    return f"{got['delay_range_ms'][0]:g}-{got['delay_range_ms'][1]:g}" if got["stable"] else "unstable"


def _plant(nominal: dict[str, Any], delay: float, friction: float) -> dict[str, Any]:
    keys = ("actuators.coulomb_friction", "actuators.viscous_friction")
    return {"actuators.command_delay_s": delay, **{k: [friction * float(x) for x in nominal[k]] for k in keys}}


def fallback_table(cfg: Path, nominal: dict[str, Any], limit: list[float]) -> list[str]:
    """Each candidate set on each scenario: per command delay, the study's verdicts over rho x friction."""
    lines = ["", "## The fallback set (guard.fallback.*: linear ESO of order 3 and linear law, no predictor)", "",
             "Per set, scenario and command delay (sim key `actuators.command_delay_s`): of the "
             f"{len(RHOS) * len(FRICTION)} plants rho {RHOS} x friction x{FRICTION}, how many the study's classifier "
             "fails (uwarm_lab.robustness.classify: limit-cycled, saturated, diverged) and the largest error after 3 s "
             "[rad]. The linear interval is `uwarm margins`' (delays from none up that the linearized loop holds), "
             f"the guard's start-up check; the default set is {list(FALLBACK_OMEGA_O)} / {list(FALLBACK_OMEGA_C)} "
             "rad/s.",
             "", "| omega_o / omega_c [rad/s] | linear holds [ms] | scenario | "
             + " | ".join(f"{1e3 * d:.0f} ms" for d in DELAYS_S) + " |", "|---|---:|---|" + "---|" * len(DELAYS_S)]
    for wo, wc in CANDIDATES:
        gains = _gains(wo, wc)
        for scenario in SCENARIOS:
            cells = []
            for d in DELAYS_S:
                failed, worst_e = 0, 0.0
                for rho in RHOS:
                    for f in FRICTION:
                        run = run_scenario(cfg, scenario, gains, rho=rho, sim_overrides=_plant(nominal, d, f))
                        failed += robustness.classify(run, limit)[0] is not None
                        worst_e = max(worst_e, float(np.abs(run.error[run.t >= 3.0]).max()))
                cells.append(f"{failed} failed, {worst_e:.2f}")
            lines.append(f"| {wo:g} / {wc:g} | {_margin_ms(gains, cfg)} | {scenario} | " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--fallback-only", action="store_true", help="only part (2), the fallback sets")
    ns = ap.parse_args()
    cfg = ROOT / "config"
    nominal = sim_params(cfg, robustness.SCENARIO)
    limit = [float(x) for x in nominal["arm.torque_limit"]]
    if ns.fallback_only:
        t0 = time.perf_counter()
        lines = fallback_table(cfg, nominal, limit)
        lines[3] = (f"Command: `python bench/guard_rule.py --fallback-only` ({time.perf_counter() - t0:.0f} s, one "
                    f"process, {time.strftime('%Y-%m-%d')}). " + lines[3])
        print("\n".join(lines))
        return 0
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
