"""bench/run_all.py's results files: a rerun replaces the measured output and keeps the notes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("bench_run_all", ROOT / "bench" / "run_all.py")
assert _spec is not None and _spec.loader is not None
run_all = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(run_all)


def _header(date: str, source: str) -> str:
    return f"# Benchmark `x`\n\n- date: {date}\n- source: {source}\n\n"


def test_a_file_without_notes_is_replaced_whole() -> None:
    old = _header("2026-01-01", "aaa") + "| old | table |\n"
    assert run_all.compose(_header("2026-02-02", "bbb"), "| new |\n", old) == _header("2026-02-02", "bbb") + "| new |\n"
    assert run_all.compose(_header("2026-02-02", "bbb"), "| new |\n", "") == _header("2026-02-02", "bbb") + "| new |\n"


def test_notes_survive_a_rerun_and_say_which_run_they_were_written_against() -> None:
    notes = f"{run_all.NOTES_MARKER}\n## Why\n\n- jitter: the machine.\n"
    old = _header("2026-01-01", "aaa") + "| old |\n\n" + notes
    new = run_all.compose(_header("2026-02-02", "bbb"), "| new |\n", old)
    assert "| old |" not in new and "| new |" in new
    assert new.index("| new |") < new.index(run_all.NOTES_MARKER)
    assert "## Why\n\n- jitter: the machine.\n" in new
    assert "_Written against the run of date: 2026-01-01; source: aaa" in new
    # A second rerun keeps the run the notes were first written against, once.
    again = run_all.compose(_header("2026-03-03", "ccc"), "| newer |\n", new)
    assert again.count("_Written against") == 1 and "source: aaa" in again and "| new |\n" not in again
    assert again.endswith("- jitter: the machine.\n")


def test_the_committed_loop_timing_record_keeps_its_notes() -> None:
    text = (ROOT / "bench" / "results" / "loop_timing.md").read_text()
    assert "Why the targets not met are not met" in run_all.kept_notes(text)
