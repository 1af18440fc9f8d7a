"""Benchmark: where one 20 s closed-loop run's time goes: the compiled physics, and everything else.

    .venv/bin/python bench/run_cost.py          (or: python bench/run_all.py run_cost)

Each controller runs ``paper_disturbance`` at 20 Hz with the encoders on (the sweep's runs) through
``offline.run_scenario`` in this process, ``RUNS`` seeds after a warm-up run; then the robustness
study's own runs (``robustness.run_variation``: the first ``RUNS`` variations of its seed 7, with their
delays, current, payload and noise). The plant's RK4 kernel (``uwarm_core.kernel.rk4``, numba) is
timed around each call. Its time is the floor of a run as the plant is built today (1 ms RK4 steps,
four stages each: 80 000 stage evaluations per 20 s run): "kernel ceiling" is the real-time factor
per core a run would reach were everything else free, against issue 21's 500x per core with start-up
and 1200 study runs in 25 s on 2 cores (~42 ms of CPU a run; bench/results/sweep_speed.md).
"""

from __future__ import annotations

import logging
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control", "uwarm_lab"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

from uwarm_lab.offline import run_scenario  # noqa: E402

from uwarm_core import kernel  # noqa: E402
from uwarm_lab import robustness  # noqa: E402

CONTROLLERS = ("adrc", "adrc_paper", "pd_fl", "csmc", "pid_fl", "pid")
SCENARIO = "paper_disturbance"
RUNS = 10
DURATION_S = 20.0


STUDY_SEED = 7  # the study's held-out seed (bench/results/robustness.md)


def measure(controller: str, study: bool = False) -> tuple[float, float]:
    """(median whole-run seconds, median kernel seconds) over RUNS runs, after one warm-up run: seeds of
    SCENARIO, or (``study``) the robustness study's first variations."""
    sim = {"sensors.enabled": True}
    variations = robustness.sample_variations(RUNS + 1, STUDY_SEED, 1e-3)

    def one(i: int) -> None:
        if study:
            record = robustness.run_variation(controller, i, variations[i], robustness.SCENARIO, robustness.RATE_HZ,
                                              str(ROOT / "config"))
            assert "rmse_rad" in record or record.get("failure"), record
        else:
            run_scenario(ROOT / "config", SCENARIO, controller=controller, seed=i, sim_overrides=sim)

    one(0)  # compiled from here
    inner = kernel.rk4
    spent = [0.0]

    def timed(*args: object) -> int:
        t0 = time.perf_counter()
        try:
            return inner(*args)
        finally:
            spent[0] += time.perf_counter() - t0

    whole, kern = [], []
    kernel.rk4 = timed
    try:
        for i in range(1, RUNS + 1):
            spent[0] = 0.0
            t0 = time.perf_counter()
            one(i)
            whole.append(time.perf_counter() - t0)
            kern.append(spent[0])
    finally:
        kernel.rk4 = inner
    return statistics.median(whole), statistics.median(kern)


def main() -> int:
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)  # the overheating warning, once per run
    print(f"`{SCENARIO}`, 20 Hz, encoders on, {DURATION_S:g} s per run; medians of {RUNS} runs in one process "
          f"(compiled kernel: {kernel.JIT}):\n")
    for study in (False, True):
        if study:
            print(f"\nThe robustness study's runs (`robustness.run_variation`, variations 1-{RUNS} of seed "
                  f"{STUDY_SEED}: delays 0-30 ms, current, payload, noise), medians; the 1200-run study in 25 s "
                  "on 2 cores needs ~42 ms of CPU a run, start-up and the cluster included:\n")
        print("| controller | whole run [ms] | physics kernel [ms] | kernel share | x real time | kernel ceiling |")
        print("|---|---:|---:|---:|---:|---:|")
        for name in CONTROLLERS:
            whole, kern = measure(name, study)
            print(f"| {name} | {whole * 1e3:.1f} | {kern * 1e3:.1f} | {kern / whole:.0%} | {DURATION_S / whole:.0f}x | "
                  f"{DURATION_S / kern:.0f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
