"""Benchmark: the pure-core plant (no controller, no ROS) over each scenario at its physics rate.

Each run builds the scenario's plant with ``make_plant`` and steps it in control periods (50 ms,
as sim_node and the offline loop do), measuring the state once per period and commanding a
smooth torque. Wall time is the best of 3 runs after a warm-up (the compiled kernel is cached on
disk, so the warm-up only loads it). The pure-Python reference path (UWARM_SIM_JIT=0, the same
kernel source uncompiled) is timed over 1 s in a subprocess and scaled to 20 s.

    .venv/bin/python bench/plant.py          (or: make bench BENCH=plant)

Prints Markdown. Target (issue 3): a 20 s scenario at 1 kHz in <= 0.2 s wall (>= 100x real time).

The closed-loop rows (issue 14 item 7) time what a sweep spends per core: ``run_one`` (the
records of ``uwarm experiment sweep``: files read, plant, reference and controller built, the
loop stepped, metrics) for every built-in controller (uwarm_control.registry.BUILTIN_NAMES) x
paper_nominal, paper_disturbance x rho 0.7, 1, 1.3 x 4 seeds (96 runs of 20 s with the encoders on),
serially in this one process: wall time per core, no pool start-up in it. Target: >= 100x real time per core.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "src" / "uwarm_core"), str(ROOT / "src" / "uwarm_sim"), str(ROOT / "src" / "uwarm_control"),
               str(ROOT / "src" / "uwarm_lab")]

from uwarm_core.config import load_params  # noqa: E402
from uwarm_sim.plant import make_plant  # noqa: E402

CONFIG = ROOT / "config"
PERIOD = 0.05


def params(scenario: str, **overrides: object) -> dict:
    files = [CONFIG / "arm.yaml", CONFIG / "sim.yaml", CONFIG / "scenarios" / f"{scenario}.yaml"]
    return {**load_params(files, "sim_node"), **overrides}


def run(p: dict, seconds: float) -> float:
    plant = make_plant(p)
    t0 = time.perf_counter()
    for k in range(round(seconds / PERIOD)):
        plant.measure()
        plant.step((3.0 * math.sin(0.3 * k), 1.0 * math.cos(0.2 * k)), PERIOD)
    return time.perf_counter() - t0


CASES = [
    ("vacuum (no water), ideal actuators", "paper_nominal",
     {"water.enabled": False, "actuators.coulomb_friction": [0.0, 0.0], "actuators.viscous_friction": [0.0, 0.0],
      "actuators.command_delay_s": 0.0}),
    ("paper_nominal (water, friction, delay)", "paper_nominal", {}),
    ("paper_disturbance (+ Eq. 19)", "paper_disturbance", {}),
    ("paper_disturbance_noise (+ band-limited noise)", "paper_disturbance_noise", {}),
    ("pool_waves (waves, sensors on)", "pool_waves", {}),
]


def pure_python(scenario: str, seconds: float = 1.0) -> float:
    here = str(Path(__file__).resolve().parent)
    code = (f"import sys; sys.path[:0] = [{here!r}]\n"
            "from plant import params, run\n"
            "from uwarm_core import kernel\n"
            "assert not kernel.JIT\n"
            f"print(run(params({scenario!r}), {seconds!r}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "UWARM_SIM_JIT": "0"})
    return float(out.stdout.strip().splitlines()[-1])


SWEEP_SCENARIOS = ("paper_nominal", "paper_disturbance")
SWEEP_RHOS = (0.7, 1.0, 1.3)
SWEEP_SEEDS = (0, 1, 2, 3)
SWEEP_SIM = {"sensors.enabled": True}


def closed_loop(rate_hz: float, seeds: tuple[int, ...] = SWEEP_SEEDS) -> tuple[int, float, float]:
    """(runs, simulated s, wall s) of the closed-loop grid at ``rate_hz``, serially, one core."""
    import logging
    from itertools import product

    from uwarm_control.registry import BUILTIN_NAMES as CONTROLLERS
    from uwarm_lab.experiment import run_one

    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)  # the overheating warning, per run
    run_one("paper_disturbance", "adrc", rate_hz, 1.0, 0, CONFIG, None, SWEEP_SIM)  # warm-up
    grid = list(product(CONTROLLERS, SWEEP_SCENARIOS, SWEEP_RHOS, seeds))
    t0 = time.perf_counter()
    recs = [run_one(sc, c, rate_hz, rho, seed, CONFIG, None, SWEEP_SIM) for c, sc, rho, seed in grid]
    wall = time.perf_counter() - t0
    return len(recs), sum(r.get("duration_s", 0.0) for r in recs), wall


def main() -> int:
    from uwarm_core import kernel

    t0 = time.perf_counter()
    run(params("pool_waves"), PERIOD)  # loads (or compiles, the first time ever) the kernel
    first = time.perf_counter() - t0
    print("Command: `make bench BENCH=plant` (= `source scripts/env.sh && python bench/run_all.py plant`); "
          "the table alone: `.venv/bin/python bench/plant.py`.\n")
    print(f"Kernel: numba {'on' if kernel.JIT else 'OFF'}; first plant step incl. loading the cached "
          f"kernel: {first:.2f} s\n")
    print("| case | simulated [s] | wall, best of 3 [s] | x real time | 20 s target <= 0.2 s |")
    print("|---|---:|---:|---:|---|")
    for name, scenario, overrides in CASES:
        for seconds in ((20.0, 43.0) if scenario == "pool_waves" else (20.0,)):
            p = params(scenario, **overrides)
            run(p, 1.0)
            wall = min(run(p, seconds) for _ in range(3))
            per20 = wall * 20.0 / seconds
            print(f"| {name} | {seconds:g} | {wall:.3f} | {seconds / wall:.0f} | "
                  f"{'yes' if per20 <= 0.2 else 'NO'} ({per20:.3f} s per 20 s) |")
    print("\nPure-Python reference path (UWARM_SIM_JIT=0: the same kernel source, not compiled), "
          "1 s simulated, scaled to 20 s:\n")
    print("| case | wall for 1 s [s] | 20 s would take [s] | x real time |")
    print("|---|---:|---:|---:|")
    for name, scenario in (("paper_disturbance", "paper_disturbance"), ("pool_waves", "pool_waves")):
        wall = pure_python(scenario)
        print(f"| {name} | {wall:.2f} | {20 * wall:.1f} | {1 / wall:.2f} |")
    print("\nClosed loop, as a sweep runs it per core (`uwarm experiment sweep --controllers "
          "<CONTROLLERS> --scenarios paper_nominal,paper_disturbance --rho 0.7,1,1.3 --seeds 0,1,2,3 "
          "--rates R --sim-set sensors.enabled=true --scheduler serial`; here `run_one` in this process):\n")
    print("| rate [Hz] | runs | simulated [s] | wall [s] | x real time per core | target >= 100x |")
    print("|---:|---:|---:|---:|---:|---|")
    for rate, seeds in ((20.0, SWEEP_SEEDS), (100.0, SWEEP_SEEDS[:1])):
        runs, simulated, wall = closed_loop(rate, seeds)
        print(f"| {rate:g} | {runs} | {simulated:.0f} | {wall:.2f} | {simulated / wall:.0f} | "
              f"{'yes' if simulated / wall >= 100 else 'NO'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
