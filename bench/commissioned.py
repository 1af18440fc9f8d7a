"""ADRC on the simulated arm commissioned (its delay known) against the default ADRC (a delay nobody knows).

    bash -c 'source scripts/env.sh && python bench/commissioned.py'      (make bench BENCH=commissioned)

Offline runs (`uwarm experiment`'s loop, equal to the lockstep graph) of paper_disturbance at 20 Hz:
`make demo`'s run (exact states) and the same with the 14-bit encoder on. Two configurations of ADRC:

- **default**: config/adrc.yaml's gains, tuned for a delay of 0-30 ms nobody knows (15 ms model), and
  the arm's config/arm.yaml model, no friction feedforward;
- **commissioned**: the overlay ``config/commissioned/adrc_<D>ms.yaml`` for the simulator's own delay D
  (config/arm.yaml ``actuators.command_delay_s``): the model and friction `uwarm identify` gave from the
  commissioning scenario's lockstep run (config/commissioned/sim_identified.yaml, never the simulator's
  own friction), the delay D, and the gains `python -m uwarm_lab.tuning --controllers adrc
  --delay-known D --set eso.order=4 --model config/commissioned/sim_identified.yaml --write` tuned for
  it known to +-5 ms. `make demo` runs both.

Per configuration: the RMSE from t = 0 (`make demo`'s figure) and after 3 s, and the largest |error|
in issue 4's windows [3, 10] and [13, 20] s, joint 1 / joint 2 in rad. Deterministic. Prints Markdown.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_lab.offline import Run, run_scenario, sim_params  # noqa: E402
from uwarm_lab.overrides import model_overrides  # noqa: E402
from uwarm_lab.tuned_files import simulated_arm_overlay  # noqa: E402

CFG = ROOT / "config"
SCENARIO = "paper_disturbance"
WINDOWS = ((3.0, 10.0), (13.0, 20.0))
TARGET_RMSE = (0.0126, 0.0174)  # issue 21 item 4: the demo's ADRC before the robust retune


def pair(x: np.ndarray) -> str:
    return f"{x[0]:.4f} / {x[1]:.4f}"


def window_max(run: Run, lo: float, hi: float) -> np.ndarray:
    sel = (run.t >= lo - 1e-9) & (run.t <= hi + 1e-9)
    return np.max(np.abs(run.error[sel]), axis=0)


def main() -> int:
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)
    delay = float(sim_params(CFG, SCENARIO)["actuators.command_delay_s"])
    overlay = simulated_arm_overlay(CFG, "adrc", SCENARIO)
    configs = (("default (delay unknown, 0-30 ms)", {}), (f"commissioned ({overlay.name})", model_overrides(overlay)))
    print(f"The simulator's command delay: {1e3 * delay:g} ms. "
          f"Target of `make demo`'s ADRC row (issue 21): {pair(np.array(TARGET_RMSE))} rad.\n")
    for title, sim in (("`make demo`'s run (exact states)", {}), ("encoder on (14 bit)", {"sensors.enabled": True})):
        print(f"**{title}**\n")
        print("| ADRC | RMSE from t = 0 [rad] | RMSE after 3 s [rad] | "
              + " | ".join(f"max abs error [{lo:g}, {hi:g}] s [rad]" for lo, hi in WINDOWS) + " |")
        print("|---|---|---|" + "---|" * len(WINDOWS))
        for name, over in configs:
            run = run_scenario(CFG, SCENARIO, over, controller="adrc", sim_overrides=sim)
            cells = [pair(run.rmse()), pair(run.rmse(3.0)), *(pair(window_max(run, lo, hi)) for lo, hi in WINDOWS)]
            print(f"| {name} | " + " | ".join(cells) + " |")
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
