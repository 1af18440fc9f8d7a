"""The limit-cycle rule, one implementation: the robustness study's classifier and the loop's guard.

**The rule** (the study's failure cause "limit-cycled"; its values: docs/decisions.md, "The loop's
guard"): within a window, a joint's torque increments reverse sign with both increments at least
``step`` of its torque limit at least ``reversals`` times. A reversal is counted at the sample
between its two increments, so a window of n torque samples holds n - 1 increments and up to n - 2
reversals. Tracking moves the torque smoothly (0.5-0.8 rad/s references): >= 10 such reversals
are 5 full swings of >= 20 % of the limit peak to peak, a slew/limit cycle or chattering.

- :class:`ReversalCounter`: the rule online, one torque sample at a time, O(1) per sample: a ring
  buffer of the last window's reversal flags and their running count, per joint.
- :func:`limit_cycle_reversals`: the rule offline on a finished run (``robustness.classify``):
  the samples of its last ``LC_WINDOW_S`` s fed through the same counter.

The study's constants live here: ``LC_WINDOW_S``, ``LC_STEP``, ``LC_REVERSALS``. The loop's guard
(``uwarm_control.guard``) takes ``LC_STEP`` and ``LC_REVERSALS`` as its defaults and a shorter
window of its own, so that it can react within 2 s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

LC_WINDOW_S = 5.0     # s: the study's window, the end of a 20 s run
LC_STEP = 0.1         # of the torque limit: an increment that counts
LC_REVERSALS = 10     # reversals within the window: limit-cycled


def window_samples(window_s: float, dt: float) -> int:
    """Torque samples in a window of ``window_s`` s at period ``dt`` (each acts for one period)."""
    return max(round(window_s / dt), 1)


class ReversalCounter:
    """The rule online: ``push(tau)`` per commanded torque; ``counts`` per joint over the last
    ``window`` samples. ``limit``: each joint's torque limit (N m); ``step``: the fraction of it an
    increment must reach. ``clear()`` forgets every sample (a new start, other gains)."""

    def __init__(self, limit: Sequence[float], step: float, window: int) -> None:
        if window < 3:
            raise ValueError(f"window = {window} samples: a reversal needs 3 (two increments)")
        self.big = np.asarray(limit, dtype=float) * step  # N m, per joint
        self.window = int(window)
        # One flag per sample that can be the middle of a reversal inside the window.
        self._flags = np.zeros((self.window - 2, len(self.big)), dtype=bool)
        self.clear()

    def clear(self) -> None:
        self._flags[:] = False
        self._i = 0
        self.counts = np.zeros(len(self.big), dtype=int)
        self._last: np.ndarray | None = None   # the previous torque
        self._inc: np.ndarray | None = None    # the previous increment

    def push(self, tau: Sequence[float]) -> np.ndarray:
        """One commanded torque; the reversal counts (per joint) of the window ending at it."""
        x = np.asarray(tau, dtype=float)
        inc = None if self._last is None else x - self._last
        if self._inc is not None and inc is not None:
            # The sample before this one is the middle of two increments: a reversal there?
            flip = ((np.abs(self._inc) >= self.big) & (np.abs(inc) >= self.big)
                    & (np.sign(self._inc) != np.sign(inc)))
            self.counts += flip.astype(int) - self._flags[self._i]
            self._flags[self._i] = flip
            self._i = (self._i + 1) % len(self._flags)
        self._last, self._inc = x, inc
        return self.counts


def limit_cycle_reversals(t: np.ndarray, tau: np.ndarray, limit: Sequence[float]) -> list[int]:
    """Per joint: the rule's reversals in a finished run's last ``LC_WINDOW_S`` s (``tau[k]`` acts
    from ``t[k]``; ``t`` may hold one instant more, the run's end)."""
    late = t[: tau.shape[0]] >= t[-1] - LC_WINDOW_S - 1e-12
    samples = tau[late]
    counter = ReversalCounter(limit, LC_STEP, max(len(samples), 3))
    for x in samples:
        counter.push(x)
    return [int(c) for c in counter.counts]
