"""A joint state that is the last one again: a transport's artifact, not a measurement. Pure.

A driver whose drives' answer missed its cycle publishes its last feedback again with a new stamp
(uwarm_driver.cycle_timing). Its position and velocity are the last state's to the bit; with the arm
moving, a real measurement never is. Taken as one, it tells an observer the arm stopped for a period:
at the 9600 bps line's 38 ms, one state in ten repeated took ADRC's paper_nominal from 0.021 to 0.067
rad (tests/test_controllers.py). The control loop holds instead (uwarm_control.loop_runner).
"""

from __future__ import annotations

from typing import Any

import numpy as np

# rad: the motion over a period, by the measured velocity, past which an unchanged position is no measurement
# (2.6 counts of the 14-bit output encoder; at 20 Hz a speed of 0.02 rad/s)
REPEAT_MOTION_RAD = 1e-3


def repeats(q: list[float], dq: list[float], last: tuple[list[float], list[float]] | None, dt: float) -> bool:
    """Whether a state (``q``, ``dq``) is the ``last`` one again while its velocity says the arm moved at least
    ``REPEAT_MOTION_RAD`` over the period ``dt``: a repeat, not a measurement."""
    return last is not None and last[0] == q and last[1] == dq and max(map(abs, dq)) * dt >= REPEAT_MOTION_RAD


def repeat_rows(q: np.ndarray, dq: np.ndarray, last: tuple[np.ndarray, np.ndarray], dt: float) -> np.ndarray:
    """``repeats`` for rows of states (B, n) against the rows ``last``: which rows are a repeat."""
    return (q == last[0]).all(axis=1) & (dq == last[1]).all(axis=1) & \
        (np.abs(dq).max(axis=1) * dt >= REPEAT_MOTION_RAD)


class RepeatGate:
    """The control loop's side of it: each state either updates the controller or, a repeat, holds it
    (``Controller.hold``: the last command, its observer predicting without correction); ``count`` of
    those held, for /diagnostics (``repeated_states``)."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.count = 0
        self._last: tuple[list[float], list[float]] | None = None

    def step(self, controller: Any, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
             ddqd: np.ndarray, applied: np.ndarray | None) -> np.ndarray:
        sample = (q.tolist(), dq.tolist())
        held = repeats(*sample, self._last, self.dt)
        self._last = sample
        if held:
            self.count += 1
            return controller.hold()
        return controller.update(q, dq, qd, dqd, ddqd, applied=applied)
