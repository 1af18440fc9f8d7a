"""How accurate the order-3 linear ADRC can be on `make demo` while it keeps the tuning's margins.

    bash -c 'source scripts/env.sh && python bench/adrc_front.py'      (make bench BENCH=adrc_front)

Scans the bandwidths around config/adrc.yaml's (omega_o and omega_c, both joints scaled alike)
and, for each pair, asks the tuning's own admissibility test (``tuning.Objective.admissible``:
the linearized loop stable, its oscillatory poles inside ADRC's ringing_max, for every plant
delay 0-30 ms at rho 0.68, 1, 1.333, with the 15 ms delay model) and runs paper_disturbance
as ``make demo`` does (RMSE from t = 0). Then the same test with the nominal envelope only
(rho 1, plant delay 5 ms: what the pre-robust tuning saw).
Prints Markdown: the most accurate admissible pair under each envelope.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from uwarm_core.config import load_params  # noqa: E402
from uwarm_lab.offline import run_scenario  # noqa: E402

from uwarm_lab import tuning  # noqa: E402

CFG = ROOT / "config"
SCENARIO = "paper_disturbance"
SCALE_O = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0, 5.0)
SCALE_C = (0.75, 1.0, 1.25, 1.5, 2.0, 3.0)
NOMINAL_ENVELOPE = ((1.0,), (0.005,))  # rho, plant delays [s]
TARGET = (0.0126, 0.0174)  # issue 21 item 4: `make demo`'s ADRC row before the robust tuning


def _holds(ov: dict, rhos: tuple[float, ...], delays: tuple[float, ...]) -> bool:
    return tuning.Objective("adrc", str(CFG)).admissible(ov, rhos, delays)


def main() -> int:
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)
    base = load_params(CFG / "adrc.yaml", "adrc_node")
    wo0, wc0 = list(base["eso.omega_o"]), list(base["law.omega_c"])
    robust = (tuning.RHO_ADMISSIBLE, tuning.DELAY_GRID_S)
    best: dict[str, tuple[float, str]] = {}
    print(f"paper_disturbance as `make demo` runs it: RMSE j1 / j2 [rad] from t = 0; omega_o = s_o x {wo0}, "
          f"omega_c = s_c x {wc0}; R: the tuning's envelope holds (damped, rho 0.68-1.333, 0-30 ms), "
          "N: only the nominal one (rho 1, 5 ms), -: neither\n")
    print("| s_o \\ s_c | " + " | ".join(f"{s:g}" for s in SCALE_C) + " |")
    print("|---|" + "---|" * len(SCALE_C))
    for so in SCALE_O:
        cells = []
        for sc in SCALE_C:
            ov = {"eso.omega_o": [so * w for w in wo0], "law.omega_c": [sc * w for w in wc0]}
            if not _holds(ov, *NOMINAL_ENVELOPE):
                cells.append("-")
                continue
            rmse = run_scenario(CFG, SCENARIO, ov, controller="adrc").rmse()
            tag = "R" if _holds(ov, *robust) else "N"
            text = f"{rmse[0]:.4f} / {rmse[1]:.4f} {tag}"
            cells.append(text)
            for env in {tag, "N"}:
                if env not in best or max(rmse) < best[env][0]:
                    best[env] = (float(max(rmse)), f"s_o {so:g}, s_c {sc:g}: {text}")
        print(f"| {so:g} | " + " | ".join(cells) + " |", flush=True)
    print(f"\nMost accurate (worst joint) under the tuning's envelope: {best.get('R', (0, 'none'))[1]}")
    print(f"Most accurate under the nominal envelope only: {best.get('N', (0, 'none'))[1]}")
    print(f"Target (issue 21 item 4): {TARGET[0]} / {TARGET[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
