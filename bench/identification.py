"""Identification accuracy on the sim: the commissioning scenario (sensor model on), identified by
uwarm_control.identification, against the sim's true base parameters (config/arm.yaml through
uwarm_core.identified.true_parameters), and the identified model predicting paper_nominal's torques.

    bash -c 'source scripts/env.sh && python bench/identification.py'

The sensor model's only error here is the 14-bit quantization, which is deterministic: the sim's seed
changes nothing, so one run is the measurement (its errors are systematic, not noise).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_control.excitation import condition, fourier_reference  # noqa: E402
from uwarm_control.identification import estimate_delay, identify, prepare, segment_of_run  # noqa: E402
from uwarm_core.config import load_params  # noqa: E402
from uwarm_core.identified import BASE, DRAG, NAMES, true_parameters  # noqa: E402
from uwarm_core.model import ArmParams  # noqa: E402
from uwarm_lab.offline import run_scenario  # noqa: E402


def main() -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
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
          f"quantization), ADRC at 20 Hz, command delay {delay * 1e3:g} ms.\n")

    nominal = run_scenario(cfg, "paper_nominal")
    check = prepare(segment_of_run(nominal, "paper_nominal"), arm, ws, delay)
    true_vec = np.array([true[n] for n in NAMES])
    floor = np.sqrt(np.mean((check.tau - check.Y @ true_vec) ** 2, axis=0))
    size = np.sqrt(np.mean(check.tau ** 2, axis=0))

    for label, hold in (("every base parameter (the CLI's default)", {}),
                        ("drag held at the nominal Cd (--hold-drag)", {n: true[n] for n in DRAG})):
        r = identify([segment_of_run(run_scenario(cfg, "commissioning"), "commissioning")], arm, ws, delay, hold)
        print(f"## {label}\n")
        print("std: from the weighted residual variance and (W'W)^-1 (white residuals assumed); error: "
              "identified - true, relative to |true| (absolute where the true value is 0).\n")
        print("| parameter | unit | true | identified | std | error | error / std |")
        print("|---|---|---|---|---|---|---|")
        for n in NAMES:
            unit = BASE[n][0]
            if n in hold:
                print(f"| {n} | {unit} | {true[n]:.4f} | held | - | - | - |")
                continue
            err = r.theta[n] - true[n]
            rel = f"{err / abs(true[n]):+.1%}" if abs(true[n]) > 1e-9 else f"{err:+.4f} (abs)"
            print(f"| {n} | {unit} | {true[n]:.4f} | {r.theta[n]:.4f} | {r.std[n]:.4f} | {rel} | "
                  f"{abs(err) / r.std[n]:.1f} |")
        print(f"\nFit: RMS residual {r.rms[0]:.4f} / {r.rms[1]:.4f} N m (joints 1 / 2; the filtered torques' RMS "
              f"{np.sqrt(np.mean(np.concatenate([s.tau for s in r.segments]) ** 2, axis=0))[0]:.3f} / "
              f"{np.sqrt(np.mean(np.concatenate([s.tau for s in r.segments]) ** 2, axis=0))[1]:.3f} N m), "
              f"{r.samples} samples, regressor condition {r.condition:.1f}.")
        pred = np.sqrt(np.mean((check.tau - r.predict(check)) ** 2, axis=0))
        print(f"\nCross-scenario: identified on commissioning, predicting paper_nominal's torques (the same "
              f"filtering): RMS error {pred[0]:.4f} / {pred[1]:.4f} N m against RMS torques {size[0]:.3f} / "
              f"{size[1]:.3f} N m ({pred[0] / size[0]:.1%} / {pred[1] / size[1]:.1%}); the true parameters "
              f"give {floor[0]:.4f} / {floor[1]:.4f} N m (the filtering's own floor).\n")
    delay_estimates(cfg, arm, ws)
    return 0


def delay_estimates(cfg: Path, arm: ArmParams, ws: list[float]) -> None:
    """uwarm identify's delay estimate against the plant's true command delay: the commissioning run with
    the plant's delay D, the controllers' model at D too (a commissioned rig) and at the default."""
    default = load_params(cfg / "arm.yaml", "adrc_node")["loop.command_delay_s"]
    print("## The command delay (estimated: `uwarm identify`'s default)\n")
    print(f"Commissioning run, encoder on, the plant's delay D; the controllers' model of it D, or the default "
          f"{1e3 * default:g} ms. The interval is the estimate's 1-sigma profile interval (statistical only).\n")
    print("| D [ms] | model D: estimate [ms] (interval) | error [ms] | model default: estimate [ms] | error [ms] |")
    print("|---:|---|---:|---|---:|")
    for d_ms in (0, 5, 15, 30, 45):
        d = d_ms / 1e3
        cells = []
        for over in ({"loop.command_delay_s": d}, {}):
            run = run_scenario(cfg, "commissioning", over,
                               sim_overrides={"actuators.command_delay_s": d, "sensors.enabled": True})
            e = estimate_delay([segment_of_run(run, "commissioning")], arm, ws).delay
            cells.append((e, 1e3 * (e.delay_s - d)))
        (a, ea), (b, eb) = cells
        print(f"| {d_ms} | {1e3 * a.delay_s:.0f} ({1e3 * a.low_s:.0f}-{1e3 * a.high_s:.0f}) | {ea:+.0f} | "
              f"{1e3 * b.delay_s:.0f} ({1e3 * b.low_s:.0f}-{1e3 * b.high_s:.0f}) | {eb:+.0f} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
