"""Stall dumps for a loop thread: every thread's Python stack when a round overruns its wait.

Two watchers, because each is safe where the other is not:

- a Python thread takes the GIL and dumps ``sys._current_frames()``: safe while other threads
  run Python, but it cannot run while the loop is stuck in C holding the GIL;
- faulthandler's C watchdog, armed further out (``FALLBACK_ALLOWANCES``), walks the threads with
  no GIL: safe only when no Python runs (CPython says its walk "is not reliable if other threads
  are running"; it read a frame as it was freed and crashed a test run), which is exactly the case
  the Python watcher cannot reach. The Python watcher cancels it once it has dumped the round.

faulthandler's watchdog is one per process: a process has one StallWatch.
"""

from __future__ import annotations

import faulthandler
import sys
import threading
import time
import traceback
from typing import Any, TextIO

FALLBACK_ALLOWANCES = 2.0  # faulthandler fires this many allowances past the due time
STALL_HEADER = "Stall"


class StallWatch:
    """Dumps every thread's stack when a round has not ended ``allowance_s`` after its wait was due."""

    def __init__(self, allowance_s: float, file: TextIO | Any, loop_name: str) -> None:
        self.allowance_s = allowance_s
        self.file = file
        self.loop_name = loop_name
        self._cv = threading.Condition()
        self._due: float | None = None  # monotonic time this round's dump is due; None: nothing armed
        self._armed_at = 0.0
        self._wait_s = 0.0
        self._round = 0
        self._stopped = False
        self._thread = threading.Thread(target=self._watch, name=f"{loop_name}-stall-watch", daemon=True)

    def start(self) -> StallWatch:
        self._thread.start()
        return self

    def arm(self, wait_s: float) -> None:
        """A round begins: its wait ends in ``wait_s``; any earlier round is over."""
        now = time.monotonic()
        with self._cv:
            idle = self._due is None
            self._due, self._armed_at, self._wait_s = now + wait_s + self.allowance_s, now, wait_s
            self._round += 1
            faulthandler.dump_traceback_later(wait_s + FALLBACK_ALLOWANCES * self.allowance_s, file=self.file)
            if idle:  # else the watcher wakes at the old due time and sleeps on to the new one
                self._cv.notify()

    def stop(self) -> None:
        with self._cv:
            self._stopped = True
            self._due = None
            faulthandler.cancel_dump_traceback_later()
            self._cv.notify()

    def _watch(self) -> None:
        while True:
            with self._cv:
                while not self._stopped and (self._due is None or time.monotonic() < self._due):
                    self._cv.wait(None if self._due is None else max(0.0, self._due - time.monotonic()))
                if self._stopped:
                    return
                stalled_round, late, wait_s = self._round, time.monotonic() - self._armed_at, self._wait_s
                self._due = None  # one dump per stalled round
            text = self._dump(late, wait_s)
            with self._cv:
                if self._round == stalled_round:  # the loop is still in that round: the C fallback is not needed
                    faulthandler.cancel_dump_traceback_later()
            self.file.write(text)
            self.file.flush()

    def _dump(self, late: float, wait_s: float) -> str:
        names = {t.ident: t.name for t in threading.enumerate()}
        lines = [f"{STALL_HEADER}: the {self.loop_name} loop has not come round {late:.3f} s after its round began "
                 f"(its wait: {wait_s:.3f} s, allowance {self.allowance_s:g} s); every thread's stack, "
                 "most recent call last:\n"]
        for ident, frame in sys._current_frames().items():
            if ident == threading.get_ident():
                continue
            lines.append(f"\nThread {ident:#x} ({names.get(ident, '?')}):\n")
            lines.extend(traceback.format_stack(frame))
        return "".join(lines)
