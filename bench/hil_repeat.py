"""The HIL tests, N times in a row, with the other core loaded (issue 12 item 8): a pass count.

    python bench/hil_repeat.py [--runs 20] [--no-load] [--load-nice N] [-k EXPR]

Each round runs every HIL test, `pytest tests/test_hil*.py tests/test_split_hosts.py` (both transports:
engaged tracking, the driver-kill tests, the rig without hardware, the guard on a delay limit cycle,
stops that hold, adoption, one writer, arming inside the limits, two graphs side by side, the split
graph and its cut tether), serially in a fresh pytest process.
With load (the default), a busy loop pinned to the last core runs throughout, at normal priority,
as another job on a shared 2-core CI machine would. `--load-nice N` runs it at niceness N, so other
work pinned to that core (`taskset -c 1`) takes the core's time in its place and the load stays one
busy core (needs kernel.sched_autogroup_enabled = 0, else niceness only ranks within a session).
Prints one row per round and the count.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HIL_TESTS = [*sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").glob("test_hil*.py")),
             "tests/test_split_hosts.py"]
HOG = "import os\nos.sched_setaffinity(0, {max(os.sched_getaffinity(0))})\nwhile True:\n    pass\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--no-load", action="store_true")
    parser.add_argument("--load-nice", type=int, default=0, help="the busy loop's niceness (default 0)")
    parser.add_argument("-k", default="", help="pytest -k expression (default: every HIL test)")
    ns = parser.parse_args(argv)
    hog = None if ns.no_load else subprocess.Popen(
        [sys.executable, "-c", HOG], preexec_fn=(lambda: os.nice(ns.load_nice)) if ns.load_nice else None)
    passed = 0
    print(f"Load: {'none' if hog is None else f'a busy loop on the last core at niceness {ns.load_nice}'}.\n")
    print("| round | result | wall [s] |\n|---:|---|---:|")
    try:
        for k in range(1, ns.runs + 1):
            t0 = time.monotonic()
            cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *HIL_TESTS] + (
                ["-k", ns.k] if ns.k else [])
            out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=os.environ)
            last = (out.stdout.strip().splitlines() or ["(no output)"])[-1]
            ok = out.returncode == 0
            passed += ok
            print(f"| {k} | {'pass' if ok else 'FAIL'}: {last} | {time.monotonic() - t0:.0f} |", flush=True)
            if not ok:
                failed = [ln for ln in out.stdout.splitlines() if ln.startswith(("FAILED", "E   "))][:12]
                print("\n".join(f"    {ln[:300]}" for ln in failed), flush=True)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()
    print(f"\n{passed} of {ns.runs} rounds passed, every HIL test in each.")
    return 0 if passed == ns.runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
