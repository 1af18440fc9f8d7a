"""Identification accuracy on the sim: the commissioning scenario (sensor model on), identified by
uwarm_control.identification, against the sim's true base parameters (config/arm.yaml through
uwarm_core.identified.true_parameters), and the identified model predicting paper_nominal's torques.

    bash -c 'source scripts/env.sh && python bench/identification.py [--seeds 0 1 2]'
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_control.excitation import condition, fourier_reference  # noqa: E402
from uwarm_control.identification import identify, prepare, segment_of_run  # noqa: E402
from uwarm_control.offline import run_scenario  # noqa: E402
from uwarm_core.config import load_params  # noqa: E402
from uwarm_core.identified import DRAG, NAMES, true_parameters  # noqa: E402
from uwarm_core.model import ArmParams  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[2, 3, 4], help="sim seeds (sensor noise)")
    ns = ap.parse_args()
    cfg = ROOT / "config"
    p = load_params([cfg / "arm.yaml", cfg / "sim.yaml", cfg / "scenarios" / "commissioning.yaml"], "sim_node")
    pr = load_params([cfg / "arm.yaml", cfg / "reference.yaml", cfg / "scenarios" / "commissioning.yaml"],
                     "reference_node")
    arm = ArmParams.from_params({k: v for k, v in p.items() if k.startswith(("arm.", "water."))})
    ws, delay = p["actuators.friction_velocity_scale"], p["actuators.command_delay_s"]
    true = true_parameters(arm, p["actuators.coulomb_friction"], p["actuators.viscous_friction"])
    cond = condition(fourier_reference(pr), arm, ws)
    print(f"Excitation: `reference.kind: fourier`, {p['duration_s']:g} s (3 periods), condition number of the "
          f"column-scaled regressor over one period (200 samples): {cond:.2f}. Sensor model on (14-bit "
          f"quantization), ADRC at 20 Hz, command delay {delay * 1e3:g} ms; seeds {ns.seeds}.\n")

    nominal = run_scenario(cfg, "paper_nominal")
    check = prepare(segment_of_run(nominal, "paper_nominal"), arm, ws, delay)
    true_vec = np.array([true[n] for n in NAMES])
    floor = np.sqrt(np.mean((check.tau - check.Y @ true_vec) ** 2, axis=0))
    size = np.sqrt(np.mean(check.tau ** 2, axis=0))

    for label, hold in (("every base parameter (the CLI's default)", {}),
                        ("drag held at the nominal Cd (--hold-drag)", {n: true[n] for n in DRAG})):
        results = []
        for seed in ns.seeds:
            run = run_scenario(cfg, "commissioning", seed=seed)
            results.append(identify([segment_of_run(run, "commissioning")], arm, ws, delay, hold))
        r0 = results[0]
        est = np.array([[r.theta[n] for n in NAMES] for r in results])
        print(f"## {label}\n")
        print(f"Seed {ns.seeds[0]}: identified, std (from the residual variance and (W'W)^-1), relative error; "
              f"spread: the largest |relative error| over seeds {ns.seeds}.\n")
        print("| parameter | true | identified | std | relative error | max over seeds |")
        print("|---|---|---|---|---|---|")
        for k, n in enumerate(NAMES):
            scale = abs(true[n]) if abs(true[n]) > 1e-9 else None
            if n in hold:
                print(f"| {n} | {true[n]:.4f} | held | - | - | - |")
                continue
            rel = f"{(r0.theta[n] - true[n]) / scale:+.1%}" if scale else f"{r0.theta[n] - true[n]:+.4f} (abs)"
            worst = np.max(np.abs(est[:, k] - true[n])) / scale if scale else np.max(np.abs(est[:, k] - true[n]))
            print(f"| {n} | {true[n]:.4f} | {r0.theta[n]:.4f} | {r0.std[n]:.4f} | {rel} | "
                  f"{worst:.1%}{'' if scale else ' (abs)'} |")
        print(f"\nFit (seed {ns.seeds[0]}): RMS residual {r0.rms[0]:.4f} / {r0.rms[1]:.4f} N m (joints 1 / 2), "
              f"{r0.samples} samples, regressor condition {r0.condition:.1f}.")
        pred = [np.sqrt(np.mean((check.tau - r.predict(check)) ** 2, axis=0)) for r in results]
        worst = np.max(pred, axis=0)
        print(f"\nCross-scenario: the model identified on commissioning predicts paper_nominal's torques "
              f"(the same filtering) with RMS error {pred[0][0]:.4f} / {pred[0][1]:.4f} N m (worst over seeds "
              f"{worst[0]:.4f} / {worst[1]:.4f}), against RMS torques {size[0]:.3f} / {size[1]:.3f} N m "
              f"({worst[0] / size[0]:.1%} / {worst[1] / size[1]:.1%}); the true parameters give "
              f"{floor[0]:.4f} / {floor[1]:.4f} N m (the filtering's own floor).\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
