"""``uwarm report BAG [BAG ...]``: the report's command line (also ``python -m uwarm_tools.report``)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .columns import ReportError
from .document import EXIT_BROKEN_PIPE, EXIT_ERROR, EXIT_OK, EXIT_PARTIAL, write_report
from .metrics import SETTLE_BAND_RAD, TRANSIENT_S


def main(argv: list[str] | None = None) -> int:
    try:
        code = _main(argv)
        sys.stdout.flush()  # a closed pipe fails here, not in the interpreter's final flush
        return code
    except BrokenPipeError:
        # `uwarm report ... | head`: the reader left. Nothing more to say, and no traceback; stdout
        # goes to devnull so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="uwarm report", description="Tracking report of recorded runs "
                                     "(tables, figures, report.md) from the bags alone")
    parser.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="a run's .mcap file or bag directory")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default: the bag's directory; ./report for several bags)")
    parser.add_argument("--transient", type=float, default=TRANSIENT_S, metavar="S",
                        help=f"RMSE after the transient counts t >= S (default {TRANSIENT_S:g})")
    parser.add_argument("--settle-band", type=float, default=SETTLE_BAND_RAD, metavar="RAD",
                        help=f"settling band on |e| (default {SETTLE_BAND_RAD:g} rad)")
    ee = parser.add_mutually_exclusive_group()
    ee.add_argument("--ee-path", dest="ee_path", action="store_const", const=True, default=None,
                    help="draw the end-effector path even for a joint-space reference")
    ee.add_argument("--no-ee-path", dest="ee_path", action="store_const", const=False)
    parser.add_argument("--no-figures", action="store_true", help="tables and report.md only")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ns = parser.parse_args(argv)
    if ns.settle_band <= 0 or ns.transient < 0:
        parser.error("--settle-band must be > 0 and --transient >= 0")
    try:
        doc = write_report(ns.bags, ns.out, transient_s=ns.transient, settle_band=ns.settle_band,
                           ee_path=ns.ee_path, figures=not ns.no_figures, progress=not ns.no_progress)
    except ReportError as exc:
        print(f"uwarm report: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK if doc["complete"] and doc["run_complete"] and doc["recorded_whole"] else EXIT_PARTIAL

