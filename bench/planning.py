"""Planning time for the paper_rrt scenario: RRT-Connect + shortcutting (+ time
parameterization), median over seeds. A benchmark, not a test: nothing here asserts wall time.

    bash -c 'source scripts/env.sh && python bench/planning.py [--seeds 20] [--scenario paper_rrt] [--out FILE]'
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_control.planning import TimedPath, TimingLimits, planner_from_params  # noqa: E402
from uwarm_core.config import get_floats, load_params  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenario", default="paper_rrt")
    ap.add_argument("--out", type=Path, help="also write the markdown table here")
    ns = ap.parse_args()
    cfg = ROOT / "config"
    params = load_params([cfg / "arm.yaml", cfg / "reference.yaml", cfg / "scenarios" / f"{ns.scenario}.yaml"],
                         "reference_node")
    P = "reference.planned."
    start, goal = get_floats(params, P + "start", 2), get_floats(params, P + "goal", 2)
    limits = TimingLimits.of(params[P + "velocity_limit"], params[P + "acceleration_limit"])
    planner, _ = planner_from_params(params)  # built once, as reference_node would

    rows = []
    for seed in range(ns.seeds):
        t = time.perf_counter()
        res = planner.plan_to_point(start, goal, np.random.default_rng(seed))
        t_plan = time.perf_counter() - t
        timed = TimedPath(res.path, limits, params.get(P + "profile", "quintic"))
        t_all = time.perf_counter() - t
        rows.append((seed, t_plan, t_all, res.iterations, res.nodes, len(res.raw_path), len(res.path),
                     timed.duration))

    plan_ms = [r[1] * 1e3 for r in rows]
    all_ms = [r[2] * 1e3 for r in rows]
    lines = [
        f"# Planning time, scenario `{ns.scenario}`",
        "",
        "Command: `bash -c 'source scripts/env.sh && python bench/planning.py --out bench/results/planning.md'` "
        f"({ns.seeds} seeds, 0..{ns.seeds - 1}; plan = RRT-Connect + shortcutting from the scenario's start "
        "to its goal;",
        "total adds the time parameterization). Machine: "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}.",
        "",
        f"**Median planning time: {statistics.median(plan_ms):.0f} ms** "
        f"(min {min(plan_ms):.0f}, max {max(plan_ms):.0f}); with timing {statistics.median(all_ms):.0f} ms. "
        f"Median iterations {statistics.median(r[3] for r in rows):.0f}, "
        f"nodes {statistics.median(r[4] for r in rows):.0f}, "
        f"trajectory {statistics.median(r[7] for r in rows):.2f} s.",
        "",
        "| seed | plan [ms] | plan + timing [ms] | iterations | nodes | raw waypoints | after shortcut "
        "| duration [s] |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {s} | {p * 1e3:.1f} | {a * 1e3:.1f} | {it} | {n} | {raw} | {k} | {d:.2f} |"
              for s, p, a, it, n, raw, k, d in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    if ns.out:
        ns.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
