"""Wall-clock runs as right as lockstep (issue 12 item 8): the "Done when" sequence, measured.

    python bench/engaged_tracking.py [--runs N] [--only sim,hil-rs232,hil-canopen] [--hold S] [--track S]

Each run does what a person at the pool does: `uwarm launch` (no --engage), wait until the graph
is ready, `uwarm arm`, hold ``--hold`` s, `uwarm start`, let the approach and ``--track`` s of
Eq. 17 (paper_nominal) run, stop. From the bag (uwarm_tools.report.engagement.analyse): the
largest command step after the arming (against the slew limit), the hold's largest deviation
(target 0.02 rad), and the RMSE over the ``--track`` s from Eq. 17's t = 0 (the approach apart),
against the lockstep run of the same scenario over the same span, started on Eq. 17's first point
(target: within 1.2x); both leave out the first ``LONE_SIM_SETTLE_S``, where the lockstep run's
controller starts from zero torque and the engaged one has held the arm through the approach. Nodes
run with the rig's real-time options (gc idle, SCHED_FIFO 50 where permitted).
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"sim": ["sim", "--arg", "clock=realtime", "--arg", "reference_sync=latest"],
           "hil-rs232": ["hil", "--arg", "transport=rs232"], "hil-canopen": ["hil", "--arg", "transport=canopen"]}
SCENARIO = "paper_nominal"
NODES = ["recorder_node", "reference_node", "adrc_node"]


def one_run(name: str, tmp: Path, hold_s: float, track_s: float) -> dict[str, object]:
    from uwarm_control.reference_sources import make_analytic
    from uwarm_core.config import load_params
    from uwarm_lab.offline import run_scenario
    from uwarm_tools.operate import Operator
    from uwarm_tools.report.engagement import LONE_SIM_SETTLE_S, analyse
    from uwarm_tools.report.runs import load_run

    domain = random.randint(1, 101)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "UWARM_RT_GC": "idle", "UWARM_RT_FIFO": "50"}
    run_dir = tmp / f"{name}-{domain}"
    args = [*CONFIGS[name], "--arg", f"scenario={SCENARIO}", "--arg", f"run={run_dir.name}", "--arg",
            f"run_dir={run_dir}"]
    # A config copy (the pty link is the graph's own: the hil profiles derive it from the domain), and a
    # scenario that runs until the person stops it (the sim's scenario time starts at the arming, the hold
    # eats into it).
    shutil.copytree(ROOT / "config", tmp / f"cfg-{domain}" / "config")
    cfg = tmp / f"cfg-{domain}" / "config"
    scen = cfg / "scenarios" / f"{SCENARIO}.yaml"
    doc = yaml.safe_load(scen.read_text())
    doc["sim_node"]["ros__parameters"]["duration_s"] = 600.0
    scen.write_text(yaml.safe_dump(doc))
    env["UWARM_ROOT"] = str(cfg.parent)
    launch = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "launch", *args], env=env, cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    op = Operator("engaged_bench", domain_id=domain)
    try:
        op.listen("/joint_states", "/reference")
        nodes = NODES + (["sim_node"] if name == "sim" else ["driver_node"])
        if not op.spin_until(lambda: not op.graph_ready(nodes), 60.0):
            raise RuntimeError(f"{name}: graph not ready: {op.graph_ready(nodes)}")
        for cmd, wait in (("arm", hold_s), ("start", 2.0 + track_s)):
            out = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", cmd], env=env, capture_output=True,
                                 text=True, timeout=60)
            if out.returncode != 0:
                raise RuntimeError(f"{name}: uwarm {cmd}: {out.stdout}{out.stderr}")
            op.spin_until(lambda: False, wait)  # the person waits, watching
        disarmed = op.engagement.state != "ARMED"
    finally:
        op.close()
        launch.send_signal(signal.SIGINT)
        launch.wait(timeout=60)
    run = load_run(run_dir if not (run_dir / f"{run_dir.name}.mcap").is_file() else run_dir / f"{run_dir.name}.mcap")
    eq17 = make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", scen], "reference_node"))
    got = analyse(run.t, run.q, run.qd, run.command_t, run.command, eq17.sample, window_s=track_s,
                  from_s=LONE_SIM_SETTLE_S)
    # Lockstep over the same stretch, started as the engaged run meets Eq. 17: on its first point (at rest,
    # the controller from zero torque there: both judged from LONE_SIM_SETTLE_S on).
    lock = run_scenario(cfg, SCENARIO, sim_overrides={"duration_s": got.window_s}, on_reference=True)
    slew = np.array(load_params(cfg / "arm.yaml", "adrc_node")["arm.torque_rate_limit"]) * 0.05
    return {"run": got, "lock": lock.rmse(LONE_SIM_SETTLE_S), "slew": slew, "disarmed": disarmed}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--only", default=",".join(CONFIGS))
    parser.add_argument("--hold", type=float, default=3.0)
    parser.add_argument("--track", type=float, default=20.0)
    ns = parser.parse_args(argv)
    print("| graph | run | largest step after arming [N m] (slew limit) | hold max [rad] | window [s] | "
          "RMSE [rad] | lockstep RMSE [rad] | ratio | targets |\n|---|---:|---|---:|---:|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="uwarm-engaged-") as tmp:
        for name in ns.only.split(","):
            for k in range(ns.runs):
                t0 = time.monotonic()
                r = one_run(name, Path(tmp), ns.hold, ns.track)
                got, lock, slew = r["run"], r["lock"], r["slew"]
                ratio = got.rmse / lock
                met = bool(np.all(got.step_max <= slew + 1e-9) and got.hold_max_rad < 0.02 and np.all(ratio <= 1.2)
                           and not r["disarmed"])
                print(f"| {name} | {k + 1} | {np.round(got.step_max, 2).tolist()} ({np.round(slew, 1).tolist()}) | "
                      f"{got.hold_max_rad:.4f} | {got.window_s:.1f} | {np.round(got.rmse, 4).tolist()} | "
                      f"{np.round(lock, 4).tolist()} | {np.round(ratio, 2).tolist()} | "
                      f"{'met' if met else 'NOT met'} ({time.monotonic() - t0:.0f} s) |", flush=True)
    print(f"\nScenario {SCENARIO}; hold {ns.hold:g} s; RMSE over {ns.track:g} s from Eq. 17's t = 0 (the "
          "approach from the arm's pose apart), less its first second (report.engagement.LONE_SIM_SETTLE_S); "
          "lockstep: the same stretch of a run started on Eq. 17's first point at rest (the scenario's own start "
          "is 0.1 rad off it, which the engaged runs approach instead).")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
