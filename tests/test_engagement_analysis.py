"""uwarm_tools.report.engagement.analyse on a synthetic engaged run (pure: no bag, no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from uwarm_tools.report.engagement import LONE_SIM_SETTLE_S, analyse


def _run(start_error: float, error: float) -> tuple[np.ndarray, ...]:
    """20 Hz: commands from 1 s, the reference at rest until 3 s, then moving; the arm off it by ``start_error``
    in the first LONE_SIM_SETTLE_S after t0 = 3 s and by ``error`` after."""
    t = np.arange(0.0, 12.0, 0.05)
    qd = np.column_stack([np.where(t < 3.0, 0.5, 0.5 + 0.1 * np.sin(t - 3.0))] * 2)
    off = np.where((t >= 3.0) & (t < 3.0 + LONE_SIM_SETTLE_S), start_error, np.where(t >= 3.0, error, 0.0))
    q = qd - off[:, None]
    command_t = t[t >= 1.0]
    return t, q, qd, command_t, np.zeros((len(command_t), 2))


def test_the_rmse_leaves_out_the_first_from_s_after_the_references_t0():
    t, q, qd, command_t, command = _run(0.1, 0.01)
    whole = analyse(t, q, qd, command_t, command, t0=3.0)
    settled = analyse(t, q, qd, command_t, command, t0=3.0, from_s=LONE_SIM_SETTLE_S)
    assert settled.rmse == pytest.approx([0.01, 0.01], abs=1e-12)
    assert np.all(whole.rmse > 0.03)  # the start's 0.1 rad is in it
    # The window is the same stretch either way: its span is from t0, the judgement starts later.
    assert settled.window_s == whole.window_s == pytest.approx(t[-1] - 3.0)
    assert settled.reference_t0_s == whole.reference_t0_s == 3.0
