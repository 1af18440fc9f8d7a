"""HIL with the rig's link delays against the lockstep sim given the same delay (issue 21 item 6).

    python bench/hil_delay.py [--only rs232-9600,rs232-38400,canopen,canopen-10ms,rs232-off] [--track S]

Each case is one `uwarm launch hil --engage` of `paper_nominal` (Eq. 17, 20 s) with the virtual
hardware's link model (uwarm_virtual.link_timing) set as the case says, one graph at a time, with
the rig's real-time options (gc idle, SCHED_FIFO 50 where permitted). From the bag
(uwarm_tools.report.engagement.analyse): the RMSE over ``--track`` s from Eq. 17's t = 0, less its first
``LONE_SIM_SETTLE_S`` (the lockstep run starts its controller there from zero torque, the graph's has held
the arm through the approach: that start is not the link's delay).

Against it, the offline loop (the lockstep graph's, to rounding: tests/test_e2e.py) of the same
scenario over the same span, started where the engaged run starts: at rest on Eq. 17's first point
(the HIL run approaches it before Eq. 17 starts; the scenario's own start is 0.1 rad off). Its
``actuators.command_delay_s`` is the link's sample-to-torque in plant time (``LinkTiming``), and,
when the driver's cycle did not get the box's answer within its wait (driver_node's latency p50 at
the wait, from /diagnostics in the bag), that plus one period: the driver then publishes each
state one cycle late. Ratio = HIL / lockstep; the issue's target is 1.2 or less.

"Repeated states" counts /joint_states that repeat the one before to the bit while the arm moves:
driver_node publishes its last feedback again when the box's answer misses its wait (a stall of the
host longer than the wait minus the wire's round trip); the control loop holds over them
(uwarm_control.repeated_state). ``--runs`` repeats each case; the summary gives the median ratio.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "paper_nominal"
# case: (transport, driver.yaml /** overrides, the controller's model overlay or None: the default gains); every
# other value is the committed config's
CASES: dict[str, tuple[str, dict[str, Any], str | None]] = {
    # the paper's line (38 ms), with the ADRC commissioned for it, as the rig would run it
    "rs232-9600": ("rs232", {}, "config/commissioned/adrc_38ms.yaml"),
    "rs232-38400": ("rs232", {"rs232.baudrate": 38400}, None),           # a line the tuned ADRC holds
    "rs232-off": ("rs232", {"virtual_wire_time": False}, None),          # before: the plant's 5 ms alone
    "canopen": ("canopen", {}, None),                                    # canopen.virtual_latency_s, 1 ms each way
    "canopen-10ms": ("canopen", {"canopen.virtual_latency_s": 0.010}, None),  # 20 ms sample to torque
}


def _set(doc: dict[str, Any], dotted: str, value: Any) -> None:
    node = doc
    *head, last = dotted.split(".")
    for key in head:
        node = node.setdefault(key, {})
    node[last] = value


def _driver_latency_p50_ms(bag: Path) -> float:
    """driver_node's last /diagnostics latency p50 (cycle start to feedback published) [ms]."""
    from uwarm_tools.report.runs import node_diagnostics

    said = [float(v["latency_p50_ms"]) for v in node_diagnostics(bag, "driver_node") if "latency_p50_ms" in v]
    return said[-1] if said else float("nan")


def repeated_states(bag: Path, period: float) -> int:
    """/joint_states equal to the previous one in position and velocity, the arm moving (see the doc): what
    the control loop takes for a repeat (uwarm_control.repeated_state.repeats) and holds."""
    from uwarm_control.repeated_state import repeats
    from uwarm_tools.bag import read_messages

    prev, n = None, 0
    for m in read_messages(bag, topics=["/joint_states"]):
        now = (list(m.message.position), list(m.message.velocity))
        n += repeats(*now, prev, period)
        prev = now
    return n


def one_case(name: str, tmp: Path, track_s: float) -> dict[str, Any]:
    from uwarm_control.reference_sources import make_analytic
    from uwarm_core.config import control_rate_hz, load_params, period_s
    from uwarm_driver.cycle_timing import feedback_wait_s
    from uwarm_lab.offline import run_scenario
    from uwarm_lab.overrides import model_overrides
    from uwarm_sim.actuators import ACTUATORS
    from uwarm_tools.report.engagement import LONE_SIM_SETTLE_S, analyse
    from uwarm_tools.report.runs import load_run
    from uwarm_virtual.plant_clock import timing_from_files

    transport, overrides, model = CASES[name]
    domain = random.randint(1, 101)
    ws = tmp / f"{name}-{domain}"
    cfg = ws / "config"
    shutil.copytree(ROOT / "config", cfg)
    drv = yaml.safe_load((cfg / "driver.yaml").read_text())
    shared = drv["/**"]["ros__parameters"]
    for key, value in overrides.items():
        _set(shared, key, value)
    (cfg / "driver.yaml").write_text(yaml.safe_dump(drv))
    run_dir = ws / "run"
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "UWARM_ROOT": str(ws), "UWARM_RT_GC": "idle",
           "UWARM_RT_FIFO": "50"}
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "launch", "hil", "--engage", "--arg", f"transport={transport}",
           "--arg", f"scenario={SCENARIO}", "--arg", "run=run", "--arg", f"run_dir={run_dir}"]
    cmd += ["--arg", f"model={ws / model}"] if model else []
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=180)
    if out.returncode != 0 or "engaged: plant armed, reference started" not in out.stdout:
        raise RuntimeError(f"{name}: launch failed ({out.returncode}):\n{out.stdout[-3000:]}{out.stderr[-2000:]}")
    bag = run_dir / "run.mcap"
    run = load_run(bag)
    scen = cfg / "scenarios" / f"{SCENARIO}.yaml"
    eq17 = make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", scen], "reference_node"))
    got = analyse(run.t, run.q, run.qd, run.command_t, run.command, eq17.sample, window_s=track_s,
                  from_s=LONE_SIM_SETTLE_S)

    # What virtual_hw_node modelled, from the same files it read (the hil profile's)
    timing = timing_from_files([cfg / "arm.yaml", cfg / "driver.yaml", scen], [cfg / "sim.yaml", scen], transport)
    p_sim = load_params([cfg / "arm.yaml", cfg / "sim.yaml", scen], "sim_node")
    period = period_s(control_rate_hz(p_sim))
    delay = timing.sample_to_torque_s if timing is not None else ACTUATORS["actuators.command_delay_s"].read(p_sim)
    latency_ms = _driver_latency_p50_ms(bag)
    late = latency_ms >= feedback_wait_s(period) * 1e3 - 0.5  # the driver's wait ran out: the answer came later
    effective = delay + (period if late else 0.0)

    def lockstep(d: float) -> np.ndarray:
        r = run_scenario(cfg, SCENARIO, model_overrides(ws / model) if model else None,
                         sim_overrides={"duration_s": got.window_s, "actuators.command_delay_s": d}, on_reference=True)
        return r.rmse(LONE_SIM_SETTLE_S)

    sims = {round(delay, 4): lockstep(round(delay, 3))}
    if late:
        sims[round(effective, 4)] = lockstep(round(effective, 3))
    return {"name": name, "got": got, "timing": timing, "delay": delay, "effective": effective, "late": late,
            "latency_ms": latency_ms, "sims": sims, "repeated": repeated_states(bag, period)}


def main(argv: list[str] | None = None) -> int:
    from uwarm_tools.report.engagement import LONE_SIM_SETTLE_S

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", default=",".join(CASES))
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--track", type=float, default=20.0)
    ns = parser.parse_args(argv)
    print("| case | run | link (plant time) | driver latency p50 [ms] | driver got the answer in its cycle | "
          "repeated states | window [s] | HIL RMSE [rad] | lockstep delay [ms] | lockstep RMSE [rad] | ratio | "
          "within 1.2x |\n|---|---:|---|---:|---|---:|---:|---|---:|---|---|---|")
    ratios: dict[tuple[str, str], list[np.ndarray]] = {}
    with tempfile.TemporaryDirectory(prefix="uwarm-hil-delay-") as tmp:
        for name in ns.only.split(","):
            for k in range(1, ns.runs + 1):
                t0 = time.monotonic()
                r = one_case(name, Path(tmp), ns.track)
                got, timing = r["got"], r["timing"]
                link = timing.describe().split(": ", 1)[1].split(";")[0] if timing is not None else \
                    f"wire time off: the plant's command delay {r['delay'] * 1e3:.0f} ms"
                for d, rmse in r["sims"].items():
                    ratio = got.rmse / rmse
                    what = "the link's" if abs(d - r["delay"]) < 1e-9 else "the link's + 1 period (driver late)"
                    ratios.setdefault((name, what), []).append(ratio)
                    print(f"| {name} | {k} | {link} | {r['latency_ms']:.1f} | {'no' if r['late'] else 'yes'} | "
                          f"{r['repeated']} | {got.window_s:.1f} | {np.round(got.rmse, 4).tolist()} | "
                          f"{d * 1e3:.0f} ({what}) | {np.round(rmse, 4).tolist()} | {np.round(ratio, 2).tolist()} | "
                          f"{'yes' if np.all(ratio <= 1.2) else 'NO'} ({time.monotonic() - t0:.0f} s) |", flush=True)
    print("\n| case | lockstep given | runs | median ratio (joint1, joint2) | runs within 1.2x |\n"
          "|---|---|---:|---|---:|")
    for (name, what), rs in ratios.items():
        med = np.median(np.array(rs), axis=0)
        print(f"| {name} | {what} | {len(rs)} | {np.round(med, 2).tolist()} | "
              f"{sum(bool(np.all(x <= 1.2)) for x in rs)} of {len(rs)} |")
    print(f"\nScenario {SCENARIO} under adrc at 20 Hz; RMSE over up to {ns.track:g} s from Eq. 17's t = 0, less "
          f"its first {LONE_SIM_SETTLE_S:g} s (report.engagement.LONE_SIM_SETTLE_S). Lockstep: "
          "uwarm_lab.offline.run_scenario from Eq. 17's first point at rest, actuators.command_delay_s as in "
          "the column. One graph at a time on this 2-core machine.")
    for name in ns.only.split(","):
        model = CASES[name][2]
        print(f"- {name}: {'the model overlay ' + model + ' (launch and lockstep)' if model else 'the default gains'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
