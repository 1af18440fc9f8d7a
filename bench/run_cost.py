"""Benchmark: where one 20 s closed-loop run's time goes: the compiled physics, and everything else.

    .venv/bin/python bench/run_cost.py          (or: python bench/run_all.py run_cost)

Each controller runs ``paper_disturbance`` at 20 Hz with the encoders on (the sweep's runs) through
``offline.run_scenario`` in this process, ``RUNS`` seeds after a warm-up run; then the robustness
study's own runs (``robustness.run_variation``: the first ``RUNS`` variations of its seed 7, with their
delays, current, payload and noise), one at a time and then as the study steps them, 40 in one batch
(``offline.run_batch``). The plant's RK4 kernel (``uwarm_core.kernel.rk4``, or ``rk4_batch`` for a
batch; numba) is timed around each call. Its time is the floor of a run as the plant is built today (1 ms RK4 steps,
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


BATCH = 40  # the study's batch (uwarm_lab.distributed.BATCH_MAX): its runs stepped as one


def measure(controller: str, mode: str = "scenario") -> tuple[float, float]:
    """(median whole-run seconds, median kernel seconds) over RUNS runs, after one warm-up run: seeds of
    SCENARIO (``scenario``), the robustness study's first variations one at a time (``study``), or BATCH
    of them stepped as one batch (``batch``: the whole batch's time over its runs, once)."""
    sim = {"sensors.enabled": True}
    variations = robustness.sample_variations(BATCH + 1, STUDY_SEED, 1e-3)

    def task(i: int) -> dict[str, object]:
        return {"controller": controller, "index": i, "variation": variations[i], "scenario": robustness.SCENARIO,
                "rate": robustness.RATE_HZ, "cfg": str(ROOT / "config")}

    def one(i: int) -> None:
        if mode == "batch":
            records = robustness.run_variations([task(k) for k in range(1, BATCH + 1)])
            assert all("rmse_rad" in r or r.get("failure") for r in records), records
        elif mode == "study":
            record = robustness.run_variation(**task(i))
            assert "rmse_rad" in record or record.get("failure"), record
        else:
            run_scenario(ROOT / "config", SCENARIO, controller=controller, seed=i, sim_overrides=sim)

    one(0)  # compiled from here
    spent = [0.0]
    inner = {name: getattr(kernel, name) for name in ("rk4", "rk4_batch")}

    def timer(fn):  # type: ignore[no-untyped-def]
        def timed(*args: object) -> object:
            t0 = time.perf_counter()
            try:
                return fn(*args)
            finally:
                spent[0] += time.perf_counter() - t0
        return timed

    whole, kern = [], []
    for name, fn in inner.items():
        setattr(kernel, name, timer(fn))
    try:
        for i in range(1, (2 if mode == "batch" else RUNS + 1)):
            spent[0] = 0.0
            t0 = time.perf_counter()
            one(i)
            per = BATCH if mode == "batch" else 1
            whole.append((time.perf_counter() - t0) / per)
            kern.append(spent[0] / per)
    finally:
        for name, fn in inner.items():
            setattr(kernel, name, fn)
    return statistics.median(whole), statistics.median(kern)


def main() -> int:
    logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)  # the overheating warning, once per run
    print(f"`{SCENARIO}`, 20 Hz, encoders on, {DURATION_S:g} s per run; medians of {RUNS} runs in one process "
          f"(compiled kernel: {kernel.JIT}):\n")
    for mode in ("scenario", "study", "batch"):
        if mode == "study":
            print(f"\nThe robustness study's runs (`robustness.run_variation`, variations 1-{RUNS} of seed "
                  f"{STUDY_SEED}: delays 0-30 ms, current, payload, noise), medians; the 1200-run study in 25 s "
                  "on 2 cores needs ~42 ms of CPU a run, start-up and the cluster included:\n")
        if mode == "batch":
            print(f"\nThe same study's runs as the study steps them: variations 1-{BATCH} in one batch "
                  f"(`robustness.run_variations`, `offline.run_batch`), the batch's time over its {BATCH} runs:\n")
        print("| controller | whole run [ms] | physics kernel [ms] | kernel share | x real time | kernel ceiling |")
        print("|---|---:|---:|---:|---:|---:|")
        for name in CONTROLLERS:
            whole, kern = measure(name, mode)
            print(f"| {name} | {whole * 1e3:.1f} | {kern * 1e3:.1f} | {kern / whole:.0%} | {DURATION_S / whole:.0f}x | "
                  f"{DURATION_S / kern:.0f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
