"""make bench: run every bench/<name>.py and record its output in bench/results/<name>.md.

Each benchmark script prints Markdown on stdout. The record adds the exact command, the date,
the source version and the machine, so a figure in a results file can always be traced back
to the run that produced it. Benchmarks measure; tests never assert wall-clock times.

A results file may end with notes written by hand (why a target is not met, what a figure
means): everything from the NOTES_MARKER line on is kept when the benchmark is rerun, under
the new output, with the date and source of the run it was written against.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
NOTES_MARKER = "<!-- notes written by hand: kept by bench/run_all.py when the benchmark is rerun -->"


def machine() -> str:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node()}: {os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def kept_notes(old: str) -> str:
    """The hand-written notes of a results file (from NOTES_MARKER on, marker included), or ''."""
    i = old.find(NOTES_MARKER)
    return "" if i < 0 else old[i:]


def compose(header: str, output: str, old: str) -> str:
    """A results file: the run's header and output, then the old file's notes if it had any,
    saying which run they were written against (that run's date and source lines)."""
    notes = kept_notes(old)
    if not notes:
        return header + output
    written = [ln for ln in old[:old.find(NOTES_MARKER)].splitlines() if ln.startswith(("- date:", "- source:"))]
    against = "; ".join(ln[2:] for ln in written) or "an earlier run"
    first, _, rest = notes.partition("\n")
    if rest.startswith("_Written against"):  # kept before: keep the run it was first written against
        return header + output.rstrip("\n") + "\n\n" + notes
    return (header + output.rstrip("\n") + "\n\n" + first + "\n"
            + f"_Written against the run of {against}; the figures above may be newer._\n" + rest)


def main(argv: list[str]) -> int:
    # bench/_*.py are helpers the benchmarks start (e.g. _param_flood.py), not benchmarks.
    names = argv or sorted(p.stem for p in HERE.glob("*.py") if p.stem != "run_all" and not p.stem.startswith("_"))
    failed = []
    for name in names:
        script = HERE / f"{name}.py"
        cmd = [sys.executable, str(script.relative_to(HERE.parent))]
        print(f"== bench {name}: {' '.join(cmd)}", flush=True)
        t0 = time.monotonic()
        proc = subprocess.run(cmd, cwd=HERE.parent, capture_output=True, text=True)
        wall = time.monotonic() - t0
        sys.stdout.write(proc.stdout)
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr[-4000:])
            failed.append(name)
            continue
        header = (f"# Benchmark `{name}`\n\n"
                  f"- command: `make bench` → `python bench/{name}.py` (run from the repository root)\n"
                  f"- date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}\n"
                  f"- source: {os.environ.get('UWARM_SOURCE_VERSION', 'unknown')}\n"
                  f"- machine: {machine()}\n"
                  f"- wall time of the whole benchmark: {wall:.1f} s\n\n")
        out = HERE / "results" / f"{name}.md"
        out.write_text(compose(header, proc.stdout, out.read_text() if out.is_file() else ""))
    if failed:
        print(f"bench: failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
