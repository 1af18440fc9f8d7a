"""Benchmark: `uwarm bag info` and `uwarm bag recover` on a 1-hour bag at the rig's rates.

    source scripts/env.sh && python bench/bag_tools.py [--bag PATH] [--hours H] [--repeat N]

The bag is bench/report.py's synthetic hour (the graph's layout, 432 k messages, zstd chunks of
1 MiB, as recorder_node writes them), generated once and reused. A damaged copy is that file cut
at 90 % of its size, inside a chunk, as a power cut leaves it: no summary, no footer.

Timed, each as the command a user types (a fresh process: Python start, imports, the work):
`uwarm bag info` on the complete bag (read from its summary), on the damaged one (a scan up to
the damage), and `uwarm bag recover` of the damaged one (scan, rewrite through the mcap Writer,
fsync). Benchmarks are not tests: nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from report import generate  # noqa: E402  (bench/report.py: the one synthetic hour)

ROOT = HERE.parent


def timed(cmd: list[str], repeat: int) -> tuple[list[float], str]:
    times, out = [], ""
    for _ in range(repeat):
        t0 = time.monotonic()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        times.append(time.monotonic() - t0)
        if proc.returncode not in (0, 1):  # 1: info on a damaged bag
            raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        out = proc.stdout
    return times, out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--bag", type=Path, default=Path("/tmp/uwarm-bench/hour/hour.mcap"))
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=3)
    ns = parser.parse_args()
    if not ns.bag.is_file():
        generate(ns.bag, ns.hours)
    work = ns.bag.parent / "bag_tools"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    damaged = work / "cut.mcap"
    data = ns.bag.read_bytes()
    damaged.write_bytes(data[:int(len(data) * 0.9)])
    uwarm = [sys.executable, "-m", "uwarm_tools.cli", "bag"]
    rows = []
    t, info_out = timed([*uwarm, "info", str(ns.bag)], ns.repeat)
    rows.append(("`uwarm bag info` complete bag (summary)", t))
    t, damaged_out = timed([*uwarm, "info", str(damaged)], ns.repeat)
    rows.append(("`uwarm bag info` damaged bag (scan)", t))
    out = work / "cut-recovered.mcap"
    t, recover_out = timed([*uwarm, "recover", str(damaged), "--out", str(out), "--force"], ns.repeat)
    rows.append(("`uwarm bag recover` damaged bag", t))

    print(f"bag: {ns.bag} ({len(data) / 1e6:.1f} MB); "
          f"damaged copy: the first 90 % ({damaged.stat().st_size / 1e6:.1f} MB)")
    print(f"recovered: {out} ({out.stat().st_size / 1e6:.1f} MB)\n")
    print(f"| command | wall time over {ns.repeat} runs: median (min-max) [s] |")
    print("|---|---:|")
    for name, times in rows:
        print(f"| {name} | {statistics.median(times):.2f} ({min(times):.2f}-{max(times):.2f}) |")
    print("\n`uwarm bag info` of the complete bag:\n\n```" + info_out.rstrip() + "\n```\n")
    state = next(line for line in damaged_out.splitlines() if line.startswith("State:"))
    print(f"damaged bag's state line:\n\n```\n{state}\n```\n")
    print("`uwarm bag recover` of the damaged bag:\n\n```\n" + recover_out.rstrip() + "\n```")
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
