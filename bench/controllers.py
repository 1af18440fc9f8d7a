"""Issue 4's controller targets, measured with `uwarm experiment` sweeps: prints Markdown.

    bash -c 'source scripts/env.sh && python bench/controllers.py'      (make bench BENCH=controllers)

Conditions (issue 4 item 6): 20 Hz, actuator limits (saturation, speed limit, friction and the
5 ms command delay of config/arm.yaml), 14-bit encoder quantization on (sim key
sensors.enabled=true; the paper scenarios default to exact states). A benchmark, not a
test: nothing here asserts; every target gets its measured value, met or not, and why.

Issue 14: ADRC against every baseline (PD-FL, CSMC, PID-FL, PID), the ratio to the best one per
joint; and ADRC with the friction feedforward on a commissioned model: the nominal model and
friction identified from the ``commissioning`` scenario's run (``uwarm_control.identification``, as
``uwarm identify`` does from its bag), or ``$UWARM_FRICTION_OVERLAY`` (an overlay ``uwarm identify``
wrote) when set. Never the simulator's own friction (``actuators.*``).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

NO_SLEW = {"arm.torque_rate_limit": [1e6, 1e6]}  # N m/s: no slew to speak of, for the rate comparison
ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from eso_order import ORDER4  # noqa: E402  (bench/, the script's own folder)
from uwarm_control.controllers import make_controller  # noqa: E402
from uwarm_control.registry import BUILTIN_NAMES  # noqa: E402
from uwarm_core.config import load_params  # noqa: E402
from uwarm_lab.experiment import JOINTS, sweep, table_rows  # noqa: E402
from uwarm_lab.offline import run_scenario  # noqa: E402
from uwarm_lab.overrides import model_overrides  # noqa: E402

CFG = ROOT / "config"
SIM = {"sensors.enabled": True}
SIM_ARG = "--sim-set sensors.enabled=true"
CONTROLLERS = BUILTIN_NAMES  # uwarm's own: the recorded table is theirs, whatever else is installed
BASELINES = ("pd_fl", "csmc", "pid_fl", "pid")
LABEL = {"pd_fl": "PD-FL", "csmc": "CSMC", "pid_fl": "PID-FL", "pid": "PID"}
FRICTION_KEYS = ("friction.coulomb", "friction.viscous", "friction.velocity_scale")


def commissioned_overrides() -> tuple[dict[str, Any], str]:
    """The feedforward's nominal model and friction, and where they come from (module doc)."""
    overlay = os.environ.get("UWARM_FRICTION_OVERLAY")
    if overlay:
        return model_overrides(Path(overlay)), f"identified ({overlay})"
    from uwarm_control.identification import identify, overlay_params, segment_of_run
    from uwarm_core.model import ArmParams

    # What `uwarm identify` gives from the commissioning run's bag (the offline loop equals a lockstep
    # bag: tests/test_identification.py): the arm's geometry, w_s and the delay from the run's config.
    p = load_params([CFG / "arm.yaml", CFG / "sim.yaml", CFG / "scenarios" / "commissioning.yaml"], "sim_node")
    arm = ArmParams.from_params({k: v for k, v in p.items() if k.startswith(("arm.", "water."))})
    result = identify([segment_of_run(run_scenario(CFG, "commissioning"), "commissioning")], arm,
                      p["actuators.friction_velocity_scale"], p["actuators.command_delay_s"])
    return overlay_params(result), ("the model and friction identified from a commissioning run (offline, sensor "
                                    "model on; uwarm identify's defaults), not the simulator's config")


SCENARIOS = [s for s in ("paper_disturbance", "paper_nominal", "pool_waves")
             if (CFG / "scenarios" / f"{s}.yaml").is_file()]
RHOS = (0.7, 1.0, 1.3)
RATES = (20.0, 100.0, 1000.0)


def md_table(records: list[dict[str, Any]]) -> str:
    header, rows = table_rows(records)
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        out.append("| " + " | ".join(f"{x:.4f}" if isinstance(x, float) else ("" if x is None else str(x))
                                     for x in row) + " |")
    return "\n".join(out)


def find(records: list[dict[str, Any]], **kw: Any) -> dict[str, Any]:
    for r in records:
        if all(r.get(k) == v for k, v in kw.items()):
            return r
    raise KeyError(kw)


def pair(d: dict[str, Any]) -> str:
    return " / ".join(f"{d[j]:.4f}" for j in JOINTS)


def update_times(n: int = 20000) -> dict[str, float]:
    """Median wall time of one update() (both joints) in a realistic loop, us."""
    out = {}
    rng = np.random.default_rng(0)
    q = 0.5 + 0.01 * rng.standard_normal((n, 2))
    for name in CONTROLLERS:
        ctrl = make_controller(name, dt=0.05)
        ctrl.reset(q[0])
        samples = []
        qd, dqd, ddqd = np.array([0.5, 0.1]), np.array([0.1, 0.0]), np.zeros(2)
        for k in range(n):
            t0 = time.perf_counter_ns()
            ctrl.update(q[k], q[k] * 0.0, qd, dqd, ddqd)
            samples.append(time.perf_counter_ns() - t0)
        out[name] = statistics.median(samples[1000:]) / 1000.0
    return out


def segments(overrides: dict[str, Any]) -> dict[str, np.ndarray]:
    """ADRC on paper_disturbance: RMS error per joint in the transients and inside the windows."""
    run = run_scenario(CFG, "paper_disturbance", overrides, controller="adrc", sim_overrides=SIM)
    t, e = run.t, run.error

    def rms(sel: np.ndarray) -> np.ndarray:
        return np.sqrt(np.mean(e[sel] ** 2, axis=0))

    return {"start": rms(t <= 3.0), "onset": rms((t >= 10.0) & (t <= 13.0)),
            "onset_max": np.max(np.abs(e[(t >= 10.0) & (t <= 13.0)]), axis=0),
            "windows": rms(((t >= 3.0) & (t <= 10.0)) | (t >= 13.0))}


def worst_instant(scenario: str, lo: float, hi: float | None) -> tuple[float, float, int]:
    """Time and size of ADRC's largest |error| in [lo, hi] (joint2 or joint1, the larger)."""
    run = run_scenario(CFG, scenario, controller="adrc", sim_overrides=SIM)
    sel = (run.t >= lo) & ((run.t <= hi) if hi is not None else True)
    e = np.abs(run.error[sel])
    k, j = np.unravel_index(np.argmax(e), e.shape)
    return float(run.t[sel][k]), float(e[k, j]), int(j)


def main() -> int:
    start = time.perf_counter()
    main_sweep = sweep(CONTROLLERS, SCENARIOS, RHOS, [20.0], [0], CFG, sim_overrides=SIM, progress=False)
    rate_sweep = sweep(("adrc", *BASELINES), ["paper_disturbance"], [1.0], list(RATES[1:]), [0], CFG,
                       sim_overrides=SIM, progress=False)
    friction, friction_source = commissioned_overrides()
    ff_sweep = sweep(("adrc",), ["paper_disturbance"], [1.0], [20.0], [0], CFG, overrides=friction,
                     sim_overrides=SIM, progress=False)
    ff4_sweep = sweep(("adrc",), ["paper_disturbance"], [1.0], [20.0], [0], CFG, overrides={**friction, **ORDER4},
                      sim_overrides=SIM, progress=False)
    # The same rates with the rig's slew limit lifted (the paper's fine-step simulations had none):
    # at high rates the slew, not the rate, binds with gains tuned for 20 Hz.
    free_sweep = sweep(("adrc",), ["paper_disturbance"], [1.0], list(RATES), [0], CFG,
                       overrides=NO_SLEW, sim_overrides=SIM, progress=False)
    times = update_times()
    wall = time.perf_counter() - start

    adrc = find(main_sweep, controller="adrc", scenario="paper_disturbance", rho=1.0)
    rows: list[tuple[str, str, str, bool, str]] = []

    r = adrc["rmse_rad"]
    rows.append(("paper_disturbance: ADRC RMSE over the run <= 0.02 rad per joint", "<= 0.02", pair(r),
                 all(v <= 0.02 for v in r.values()), ""))
    for name, lo, hi in (("3-10", 3.0, 10.0), ("13-end", 13.0, None)):
        w = adrc["max_abs_error_windows_rad"][name]
        ok = all(v <= 0.01 for v in w.values())
        why = ""
        if not ok:
            t, e, j = worst_instant("paper_disturbance", lo, hi)
            why = (f"largest at t = {t:.2f} s on {JOINTS[j]} ({e:.4f} rad), just after joint 2's reference "
                   "velocity changes sign (Eq. 17: t = 8.85 s, 12.78 s): the Coulomb friction (0.6 N m, "
                   "config/arm.yaml assumption) flips within ~0.2 s, and a 20 Hz observer needs a few samples "
                   "to see it; the same peak is there with exact states. The committed nominal friction is "
                   "zero (not commissioned), so no feedforward runs here; with it, see the rows below.")
        rows.append((f"paper_disturbance: ADRC max abs error in [{name.replace('-', ', ').replace('end', '20')}] s "
                     "<= 0.01 rad", "<= 0.01", pair(w), ok, why))
    ff = ff_sweep[0]
    w_ff = ff["max_abs_error_windows_rad"]
    for name in ("3-10", "13-end"):
        w = w_ff[name]
        rows.append((f"paper_disturbance: ADRC with friction feedforward, max abs error in "
                     f"[{name.replace('-', ', ').replace('end', '20')}] s <= 0.01 rad", "<= 0.01", pair(w),
                     all(v <= 0.01 for v in w.values()),
                     f"friction: {friction_source}" + ("" if name == "3-10" else
                     "; the [13, 20] s peaks follow the reversals of joint 1 (14.14 s) and joint 2 (16.71 s): the "
                     "feedforward is held over the period and reaches the arm 5 ms late, while the friction flips "
                     "when the arm's own velocity crosses zero (evaluating it at the reference velocity of mid-period "
                     "+ delay measured 0.0074 / 0.0105, its peak no longer at a reversal); the rest is Eq. 19's "
                     "slow variation seen by the 20 Hz observer")))
    for name, w in ff4_sweep[0]["max_abs_error_windows_rad"].items():
        rows.append((f"paper_disturbance: ADRC with friction feedforward and eso.order 4, max abs error in "
                     f"[{name.replace('-', ', ').replace('end', '20')}] s <= 0.01 rad", "<= 0.01", pair(w),
                     all(v <= 0.01 for v in w.values()),
                     "a commissioned arm: the same friction, the order-4 ESO with its tuned gains "
                     "(bench/eso_order.py); it follows Eq. 19's slow variation without lag"))
    seg = {k: dict(zip(JOINTS, v.tolist(), strict=True)) for k, v in segments(friction).items()}
    for key, what in (("rmse_rad", "over the run"), ("rmse_after_3s_rad", "after 3 s")):
        r = ff[key]
        rows.append((f"paper_disturbance: ADRC with friction feedforward, RMSE {what} <= 0.01 rad per joint",
                     "<= 0.01", pair(r), all(v <= 0.01 for v in r.values()),
                     (f"not friction: the initial 0.1 rad offset (RMS {pair(seg['start'])} in [0, 3] s) and " if
                      key == "rmse_rad" else "not friction: ")
                     + f"Eq. 19's onset at 10 s (an 8 / 3.6 N m step; peak {pair(seg['onset_max'])}, RMS "
                     f"{pair(seg['onset'])} in [10, 13] s) carry it; inside the two windows the RMSE is "
                     f"{pair(seg['windows'])}. Its rejection is the observer's bandwidth at 20 Hz; ADRC's gains are "
                     "not retuned here"))
    for scen in [s for s in ("paper_disturbance", "paper_nominal") if s in SCENARIOS]:
        a = find(main_sweep, controller="adrc", scenario=scen, rho=1.0)["rmse_rad"]
        base = {b: find(main_sweep, controller=b, scenario=scen, rho=1.0)["rmse_rad"] for b in BASELINES}
        best = {j: min(BASELINES, key=lambda b, j=j: base[b][j]) for j in JOINTS}
        ratio = {j: base[best[j]][j] / a[j] for j in JOINTS}
        rows.append((f"{scen}: ADRC RMSE >= 2x lower than the best of all baselines, per joint", ">= 2",
                     " / ".join(f"{ratio[j]:.1f}x (vs {LABEL[best[j]]})" for j in JOINTS) + "; "
                     + ", ".join(f"{LABEL[b]} {pair(base[b])}" for b in BASELINES),
                     all(v >= 2.0 for v in ratio.values()),
                     "all tuned by one procedure (uwarm_lab.tuning: paper_nominal and paper_disturbance at rho "
                     "0.7, 1, 1.3, mean cost). PD-FL has no integral action, CSMC holds Eq. 19 only to within its "
                     "boundary layer; PID-FL and PID integrate it out"))
    for scen in [s for s in ("paper_nominal", "paper_disturbance") if s in SCENARIOS]:
        base = find(main_sweep, controller="adrc", scenario=scen, rho=1.0)["rmse_rad"]
        for rho in (0.7, 1.3):
            other = find(main_sweep, controller="adrc", scenario=scen, rho=rho)["rmse_rad"]
            q = {j: other[j] / base[j] for j in JOINTS}
            rows.append((f"{scen}: ADRC RMSE at rho = {rho:g} within 1.5x of rho = 1", "<= 1.5",
                         " / ".join(f"{q[j]:.2f}x" for j in JOINTS) + f" ({pair(other)})",
                         all(v <= 1.5 for v in q.values()), ""))
    if "pool_waves" in SCENARIOS:
        pw = find(main_sweep, controller="adrc", scenario="pool_waves", rho=1.0)["rmse_rad"]
        rows.append(("pool_waves: ADRC RMSE <= 0.05 rad per joint (paper's pool 0.1401 / 0.2137)", "<= 0.05",
                     pair(pw), all(v <= 0.05 for v in pw.values()),
                     "sensor noise of one count on; the waves act through the hydrodynamics"))
    else:
        rows.append(("pool_waves: ADRC RMSE <= 0.05", "<= 0.05", "-", False, "scenario not present"))
    rt = {rate: find(main_sweep + rate_sweep, controller="adrc", scenario="paper_disturbance", rho=1.0,
                     rate_hz=rate)["rmse_rad"] for rate in RATES}
    free = {rate: find(free_sweep, controller="adrc", scenario="paper_disturbance", rho=1.0,
                       rate_hz=rate)["rmse_rad"] for rate in RATES}
    rows.append(("ADRC also at 100 Hz and 1 kHz (what 20 Hz costs)", "measured",
                 "; ".join(f"{rate:g} Hz {pair(v)}" for rate, v in rt.items()), True,
                 "same committed bandwidths at every rate, with the rig's slew limit (arm.torque_rate_limit "
                 "280 / 110 N m/s), which binds at high rates; without it (1e6 N m/s): "
                 + "; ".join(f"{rate:g} Hz {pair(v)}" for rate, v in free.items())))
    rows.append(("ADRC update() median step time, both joints, pure Python", "<= 50 us",
                 f"{times['adrc']:.1f} us", times["adrc"] <= 50.0,
                 "adrc_paper (nonlinear ESO, 10 sub-steps) " f"{times['adrc_paper']:.1f} us, "
                 + ", ".join(f"{LABEL[b]} {times[b]:.1f} us" for b in BASELINES)))

    print("## Targets (issue 4 item 6)\n")
    print("| target | required | measured (joint1 / joint2) | met | why / note |")
    print("|---|---|---|---|---|")
    for name, req, got, ok, why in rows:
        print(f"| {name} | {req} | {got} | {'yes' if ok else '**no**'} | {why} |")
    print("\n## Commands\n")
    print("```")
    print(f"python -m uwarm_lab.experiment sweep --controllers {','.join(CONTROLLERS)} "
          f"--scenarios {','.join(SCENARIOS)} --rho {','.join(f'{r:g}' for r in RHOS)} --rates 20 --seeds 0 "
          f"{SIM_ARG} --out OUT")
    print(f"python -m uwarm_lab.experiment sweep --controllers adrc,{','.join(BASELINES)} --scenarios "
          f"paper_disturbance --rho 1 --rates 100,1000 --seeds 0 {SIM_ARG} --out OUT")
    print("uwarm launch sim --arg scenario=commissioning --arg run=comm --engage    # the excitation run")
    print("uwarm identify bags/comm --out identified.yaml                         # its model and friction")
    print(f"python -m uwarm_lab.experiment --scenario paper_disturbance --controller adrc --model identified.yaml "
          f"{SIM_ARG}")
    print("python -m uwarm_lab.tuning --write     # the committed gains (config/tuned/*.json)")
    print("```")
    print("\n## Tuning (uwarm_lab.tuning, same procedure for all)\n")
    print("Cost of a case: sum_j RMSE_j(t >= 3 s) + 1e-5 sum_j TV_j; the tuning minimizes their mean.\n")
    print("| controller | evaluations | wall [s] | mean cost of the written gains | cost per case (scenario rho) "
          "| gains |")
    print("|---|---|---|---|---|---|")
    for name in ("adrc", *BASELINES):
        path = CFG / "tuned" / f"{name}.json"
        if path.is_file():
            rec = json.loads(path.read_text())
            per = "; ".join(f"{c['scenario'].removeprefix('paper_')} {c['rho']:g}: {c['cost']:.4f}"
                            for c in rec.get("cases", []))
            print(f"| {name} | {rec['evaluations']} | {rec['wall_s']} | {rec['cost_of_written_gains']:.5f} | "
                  f"{per} | {rec['gains']} |")
    print(f"\n## Sweep at 20 Hz (rad; TV in N m), {len(main_sweep)} runs\n")
    print(md_table(main_sweep))
    print(f"\n## paper_disturbance at 100 Hz and 1 kHz, {len(rate_sweep)} runs\n")
    print(md_table(rate_sweep))
    print(f"\n## ADRC with the friction feedforward at 20 Hz ({friction_source})\n")
    print(f"Feedforward keys: `{json.dumps({k: v for k, v in friction.items() if k.startswith('friction.')})}`; "
          f"nominal model: {len([k for k in friction if k.startswith('identified.')])} identified base parameters\n")
    print(md_table(ff_sweep))
    print(f"\nBenchmark wall time: {wall:.1f} s on all cores.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
