"""ADRC's ESO of order 3 (the default) against order 4 (the disturbance's rate as a state).

    bash -c 'source scripts/env.sh && python bench/eso_order.py'      (make bench BENCH=eso_order)

Order 4's gains are the ones the tuning procedure chose for it (``python -m uwarm_lab.tuning
--controllers adrc`` with ``eso.order: 4`` in config/adrc.yaml; ``ORDER4`` below); order 3's are
config/adrc.yaml's. Measured: paper_disturbance as ``make demo`` runs it (RMSE from t = 0 and per
window), the robustness study's held-out variations (seeds 0 and 7, 200 each, its failure rules),
and the linearized loop's worst spectral radius over 0-30 ms of delay at a plant gain of 0.4 (a
heavy payload with rho 0.7) for a grid of order-4 bandwidths. Prints Markdown.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_control.adrc_loop import adrc_linear_law  # noqa: E402
from uwarm_control.sampled import radius  # noqa: E402
from uwarm_core.config import load_params  # noqa: E402
from uwarm_lab.offline import JOINTS, run_scenario, sim_params  # noqa: E402

from uwarm_lab import robustness  # noqa: E402

CFG = ROOT / "config"
SCENARIO = "paper_disturbance"
ORDER4 = {"eso.order": 4, "eso.omega_o": [14.84, 14.67], "law.omega_c": [11.74, 12.23]}
WINDOWS = ((0.0, 3.0), (3.0, 10.0), (10.0, 13.0), (13.0, 20.0))
SEEDS = (0, 7)


def nominal(overrides: dict) -> str:
    run = run_scenario(CFG, SCENARIO, overrides, controller="adrc")
    cells = [f"{run.rmse()[0]:.4f} / {run.rmse()[1]:.4f}"]
    for a, b in WINDOWS:
        sel = (run.t >= a) & (run.t <= b)
        e = np.sqrt(np.mean(run.error[sel] ** 2, axis=0))
        cells.append(f"{e[0]:.4f} / {e[1]:.4f}")
    return " | ".join(cells)


def study(overrides: dict, seed: int) -> str:
    nom = sim_params(CFG, SCENARIO)
    recs = [robustness.run_variation("adrc", i, v, SCENARIO, robustness.RATE_HZ, str(CFG), overrides)
            for i, v in enumerate(robustness.sample_variations(robustness.N_DEFAULT, seed, float(nom["physics_dt"])))]
    r = np.array([[rec["rmse_rad"][j] for j in JOINTS] for rec in recs if "rmse_rad" in rec])
    corner = [(rec["variation"]["rho"], rec["variation"]["payload_kg"]) for rec in recs if rec["failure"]]
    where = (f"rho {min(c[0] for c in corner):.2f}-{max(c[0] for c in corner):.2f}, payload "
             f"{min(c[1] for c in corner):.2f}-{max(c[1] for c in corner):.2f} kg" if corner else "-")
    med, p95 = np.median(r, axis=0), np.percentile(r, 95, axis=0)
    return (f"{100 * len(corner) / len(recs):.1f} % | {med[0]:.4f} / {med[1]:.4f} | {p95[0]:.4f} / {p95[1]:.4f} "
            f"| {where}")


def main() -> int:
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)
    model = load_params(CFG / "arm.yaml", "adrc_node")["loop.command_delay_s"]
    print("paper_disturbance as `make demo` runs it, RMSE joint 1 / joint 2 [rad]:\n")
    print("| ESO | from t = 0 | [0, 3] s | [3, 10] s | [10, 13] s | [13, 20] s |")
    print("|---|---|---|---|---|---|")
    print(f"| order 3 (config/adrc.yaml) | {nominal({})} |")
    print(f"| order 4 (its tuned gains) | {nominal(ORDER4)} |")
    print("\nThe robustness study's held-out variations (200 per seed, delay 0-30 ms, its failure rules):\n")
    print("| ESO | seed | failed | median RMSE j1 / j2 | p95 RMSE j1 / j2 | failed runs at |")
    print("|---|---:|---:|---|---|---|")
    for name, ov in (("order 3", {}), ("order 4", ORDER4)):
        for seed in SEEDS:
            print(f"| {name} | {seed} | {study(ov, seed)} |", flush=True)
    print(f"\nOrder 4's linearized loop (model {1e3 * model:g} ms): worst spectral radius over plant delays "
          "0-30 ms at a plant gain of 0.4 (>= 1: unstable somewhere):\n")
    wcs = (4.0, 6.0, 8.0, 10.0, 12.0)
    print("| omega_o \\ omega_c [rad/s] | " + " | ".join(f"{w:g}" for w in wcs) + " |")
    print("|---|" + "---:|" * len(wcs))
    for wo in (8.0, 10.0, 12.0, 14.0, 16.0):
        cells = []
        for wc in wcs:
            law = adrc_linear_law(wo, wc, 0.05, True, model, 4)
            cells.append(f"{max(radius(law, 0.05, 0.4, d) for d in np.arange(0.0, 0.0301, 0.0025)):.3f}")
        print(f"| {wo:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
