"""Benchmark: the CLI's wall time for a closed-loop sweep and for the robustness study, start-up included.

    .venv/bin/python bench/sweep_speed.py             (or: python bench/run_all.py sweep_speed)
    .venv/bin/python bench/sweep_speed.py --root ../other-checkout --only sweep --repeat 3

Each case is the ``uwarm`` command as a user types it, timed from the outside (a fresh process:
imports, the dask LocalCluster and its workers, the kernels' load, every run, the tables written):

- **sweep**: ``uwarm experiment sweep`` of adrc, pid_fl and pid on paper_nominal and
  paper_disturbance, rho 0.7, 1, 1.3, 24 seeds, encoders on, 20 Hz: 432 runs of 20 s. Target
  (issue 21 item 7): >= 500x real time per core (simulated seconds / wall / cores).
- **robustness**: ``uwarm experiment robustness --n 200 --seed 7``: six controllers x 200 plant
  variations, 1200 runs of 20 s. Target: <= 25 s wall.

``--root`` times another checkout's ``uwarm`` (its scripts/env.sh), for before/after comparisons;
run them interleaved (``--repeat``), since the machine's load moves. Prints Markdown, with the load
average before each timing.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEEDS = ",".join(str(s) for s in range(24))
SWEEP = ["experiment", "sweep", "--controllers", "adrc,pid_fl,pid", "--scenarios", "paper_nominal,paper_disturbance",
         "--rho", "0.7,1,1.3", "--seeds", SEEDS, "--rates", "20", "--sim-set", "sensors.enabled=true",
         "--no-progress"]
SWEEP_RUNS = 3 * 2 * 3 * 24
ROBUSTNESS = ["experiment", "robustness", "--n", "200", "--seed", "7", "--no-progress"]
ROBUSTNESS_RUNS = 6 * 200
DURATION_S = 20.0


def load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def timed(root: Path, args: list[str], out: Path) -> float:
    """Wall seconds of ``uwarm ARGS --out OUT`` in ``root``'s environment (scripts/env.sh)."""
    cmd = f"source scripts/env.sh >/dev/null && exec uwarm {' '.join(args)} --out {out}"
    t0 = time.perf_counter()
    proc = subprocess.run(["bash", "-c", cmd], cwd=root, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # 1: some run not ok, still timed
        sys.stderr.write(proc.stderr[-3000:])
        raise SystemExit(f"uwarm {' '.join(args[:2])} failed ({proc.returncode}) in {root}")
    return wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, action="append", default=None,
                   help="checkout(s) to time, in turn (default: this one)")
    p.add_argument("--only", choices=("sweep", "robustness"), default=None)
    p.add_argument("--repeat", type=int, default=1)
    ns = p.parse_args(argv)
    roots = [r.resolve() for r in ns.root] if ns.root else [ROOT]
    cores = os.cpu_count() or 1
    cases = [(name, args, runs) for name, args, runs in (("sweep", SWEEP, SWEEP_RUNS),
                                                        ("robustness", ROBUSTNESS, ROBUSTNESS_RUNS))
             if ns.only in (None, name)]
    print(f"Commands (from the repository root, after `source scripts/env.sh`; {cores} cores here):\n")
    for name, args, _ in cases:
        print(f"- {name}: `uwarm {' '.join(args)} --out /tmp/<dir>/{name}`")
    print("\n| case | checkout | runs | simulated [s] | wall [s] | x real time per core | target | load before |")
    print("|---|---|---:|---:|---:|---:|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(ns.repeat):
            for name, args, runs in cases:
                for root in roots:
                    before = load()
                    wall = timed(root, args, Path(tmp) / f"{name}-{root.name}")
                    simulated = runs * DURATION_S
                    per_core = simulated / wall / cores
                    target = (f"{'yes' if per_core >= 500 else 'NO'} (>= 500x)" if name == "sweep"
                              else f"{'yes' if wall <= 25.0 else 'NO'} (<= 25 s)")
                    label = "this" if root == ROOT else root.name
                    print(f"| {name} | {label} | {runs} | {simulated:.0f} | {wall:.1f} | {per_core:.0f} | {target} | "
                          f"{before} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
