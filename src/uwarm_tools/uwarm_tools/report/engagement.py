"""How an engaged wall-clock run went, from its bag: arming, hold, approach, tracking.

A run engaged as a person does it (arm, wait, start) has four parts: disarmed (no command), armed
and holding (the reference at rest where the arm was), the approach to the reference's first
point, and the reference from its own t = 0. :func:`analyse` finds them and measures what the
contract promises: no torque step above the slew limit at the arming, the hold's largest
deviation, and the tracking RMSE from the reference's t = 0 over a window, to set beside the
lockstep run of the same scenario. Pure: numpy on a loaded :class:`uwarm_tools.report.runs.Run`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Sampler = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]

# A lone sim set beside an engaged run starts its controller at the reference's t = 0, from zero torque at rest
# on the first point, where the graph's has held the arm through the approach: their first second differs by
# that start alone (measured: bench/results/hil_delay.md). A comparison of the two judges from this far past
# t = 0 (``analyse(from_s=...)``, ``offline.Run.rmse(t_from)``).
LONE_SIM_SETTLE_S = 1.0


def reference_start(reference: Sampler, t: np.ndarray, qd: np.ndarray, step: float = 1e-3,
                    margin_s: float = 0.5) -> tuple[float, float]:
    """(t0, fit): the time from which the recorded ``qd`` at ``t`` is ``reference(t - t0)``, to
    ``step``, judged ``margin_s`` past t0 (the approach ends there); ``fit`` is the RMS mismatch."""
    def cost(t0: float) -> float:
        late = t >= t0 + margin_s
        if late.sum() < 10:
            return np.inf
        want = np.array([reference(x - t0)[0] for x in t[late][::10]])
        return float(np.sqrt(np.mean((want - qd[late][::10]) ** 2)))

    coarse = min(np.arange(float(t[0]), float(t[-1]) - 2.0, 10 * step), key=cost)
    fit, t0 = min((cost(x), float(x)) for x in np.arange(coarse - 10 * step, coarse + 10 * step, step))
    return t0, fit


@dataclass(frozen=True)
class EngagedRun:
    armed_s: float          # the first command (the controller's answer to the arming)
    moving_s: float         # the reference's first move (the start)
    reference_t0_s: float   # the reference's own t = 0 (the approach's end)
    reference_fit: float    # rad RMS: how exactly the recorded reference is the source, shifted
    hold_max_rad: float     # largest |q - q(arming)| between the arming and the start
    step_max: np.ndarray    # N m per joint: largest command step, from zero at the arming
    window_s: float         # tracking judged over [reference_t0_s, reference_t0_s + window_s]
    rmse: np.ndarray        # rad per joint, over that window (less its first ``from_s``)

    def summary(self) -> dict[str, object]:
        return {"armed_s": round(self.armed_s, 3), "moving_s": round(self.moving_s, 3),
                "reference_t0_s": round(self.reference_t0_s, 3), "hold_max_rad": round(self.hold_max_rad, 5),
                "step_max_nm": np.round(self.step_max, 3).tolist(), "window_s": round(self.window_s, 2),
                "rmse_rad": np.round(self.rmse, 5).tolist()}


def analyse(t: np.ndarray, q: np.ndarray, qd: np.ndarray, command_t: np.ndarray, command: np.ndarray,
            reference: Sampler | None = None, window_s: float | None = None, until_s: float | None = None,
            t0: float | None = None, from_s: float = 0.0) -> EngagedRun:
    """Measure one engaged run: matched samples ``t, q, qd`` and the commands, all in s from the
    run's start; ``window_s`` (default: to the end, or ``until_s``) of tracking from the reference's t = 0:
    ``t0`` where the bag says it (/reference/state), else found by fitting ``reference`` (fit NaN when given).
    The RMSE leaves out the first ``from_s`` of that window (LONE_SIM_SETTLE_S beside a lone sim)."""
    if t0 is None and reference is None:
        raise ValueError("analyse needs the reference's t0 or the reference to find it")
    armed = float(command_t[0])
    still = np.all(np.abs(np.diff(qd, axis=0)) < 1e-12, axis=1)
    after = np.nonzero((t[1:] > armed) & ~still)[0]
    moving = float(t[after[0] + 1]) if len(after) else float(t[-1])
    end = float(t[-1]) if until_s is None else until_s
    if t0 is None:
        assert reference is not None
        t0, fit = reference_start(reference, t[t <= end], qd[t <= end])
    else:
        fit = float("nan")
    held = (t >= armed) & (t < moving)
    q_arm = q[np.searchsorted(t, armed)]
    hold = float(np.abs(q[held] - q_arm).max()) if held.any() else 0.0
    steps = np.abs(np.diff(np.vstack([np.zeros(command.shape[1]), command[:40]]), axis=0)).max(axis=0)
    span = (end - t0) if window_s is None else window_s
    judged = (t >= t0 - 1e-9) & (t <= t0 + span + 1e-9) & (t <= end)
    err = (qd - q)[judged & (t >= t0 + from_s - 1e-9)]
    return EngagedRun(armed, moving, t0, fit, hold, steps, float(t[judged][-1] - t0),
                      np.sqrt(np.mean(err ** 2, axis=0)))
