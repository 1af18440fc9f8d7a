"""A command-line process's bounded exit: once its answer is out, its teardown may not hang the terminal."""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
from collections.abc import Callable
from typing import Any

EXIT_GRACE_S = 10.0  # a CLI's teardown (rclpy, DDS) after its answer is out, before it exits regardless


def close_bounded(op: Any, code: int, grace_s: float = EXIT_GRACE_S) -> None:
    """A command-line process's last step: its answer is printed, so the teardown (``op.close``, then the
    interpreter's: rclpy and DDS threads) gets ``grace_s``; past it the process exits with ``code``
    anyway, every thread's stack on stderr. A terminal at the pool must not hang on an answer given."""
    sys.stdout.flush()
    sys.stderr.flush()

    def force() -> None:
        print(f"uwarm: the teardown outlasted {grace_s:g} s after the answer; exiting with {code}. Threads:",
              file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        os._exit(code)

    timer = threading.Timer(grace_s, force)
    timer.daemon = True  # never what keeps the process alive
    timer.start()
    op.close()


def run_bounded(op: Any, work: Callable[[], int]) -> int:
    """``work()``'s exit code (1 if it raises), then ``close_bounded(op, code)``."""
    code = 1
    try:
        code = work()
        return code
    finally:
        close_bounded(op, code)
