"""ADRC against the command delay: known to within +-5 ms, and unknown (the default configuration).

    bash -c 'source scripts/env.sh && python bench/delay.py'      (make bench BENCH=delay)

Offline runs (`uwarm experiment`'s loop) of paper_disturbance at 20 Hz with the encoder on, the
plant's command delay ``actuators.command_delay_s`` = D. Known: the controllers' model
``loop.command_delay_s`` = D - 5 ms, D and D + 5 ms (the worst of the three is shown; a model
below 0 is taken as 0); unknown: the model is config/arm.yaml's. Each at rho = 0.7, 1.0 and 1.3.
A run fails as the robustness study says (uwarm_lab.robustness.classify). Prints Markdown.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_core.config import ConfigError, load_params  # noqa: E402
from uwarm_lab.offline import run_scenario, sim_params  # noqa: E402

from uwarm_lab import robustness  # noqa: E402

CFG = ROOT / "config"
SCENARIO = "paper_disturbance"
DELAYS_MS = (0, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60, 70)
RHOS = (0.7, 1.0, 1.3)


def run(plant_s: float, model_s: float | None, rho: float) -> tuple[str | None, np.ndarray]:
    over = {} if model_s is None else {"loop.command_delay_s": max(model_s, 0.0)}
    try:
        r = run_scenario(CFG, SCENARIO, over, controller="adrc", rho=rho,
                         sim_overrides={"sensors.enabled": True, "actuators.command_delay_s": plant_s})
    except (ConfigError, FloatingPointError) as exc:
        return f"diverged ({type(exc).__name__})", np.full(2, np.inf)
    limit = [float(x) for x in sim_params(CFG, SCENARIO)["arm.torque_limit"]]
    return robustness.classify(r, limit)[0], r.rmse()


def cell(results: list[tuple[str | None, np.ndarray]]) -> str:
    failed = [f for f, _ in results if f]
    worst = np.max([r for _, r in results], axis=0)
    text = f"{worst[0]:.4f} / {worst[1]:.4f}" if np.all(np.isfinite(worst)) else "-"
    return f"**{len(failed)} failed** ({failed[0]}), {text}" if failed else text


def main() -> int:
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)
    default = load_params(CFG / "arm.yaml", "adrc_node")["loop.command_delay_s"]
    print(f"Worst joint-1 / joint-2 RMSE [rad] over rho = {', '.join(map(str, RHOS))} and, for the known delay, "
          f"over the model at D - 5, D, D + 5 ms; the unknown delay is modelled as {1e3 * default:g} ms "
          "(config/arm.yaml). A cell with failures names the first cause.\n")
    print("| plant delay D [ms] | delay known to +-5 ms | delay unknown (default) |")
    print("|---:|---|---|")
    for d_ms in DELAYS_MS:
        d = d_ms / 1e3
        known = [run(d, d + off, rho) for off in (-0.005, 0.0, 0.005) for rho in RHOS]
        unknown = [run(d, None, rho) for rho in RHOS]
        print(f"| {d_ms} | {cell(known)} | {cell(unknown)} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
