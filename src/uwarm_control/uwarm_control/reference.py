"""Joint references with exact derivatives (Tang et al. 2023, Eq. 17).

    qd1 = pi/4 + pi/4 sin(0.5 t + pi/4),   qd2 = pi/6 sin(0.8 t + pi/4)   [rad]

Analytic first and second derivatives, so a controller in ``direct`` reference mode (or a
feedforward) gets them without numerical differentiation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from uwarm_core.params import Param

KINDS = ("eq17",)  # what make_reference builds; the planned kind is uwarm_control.planning's
KIND = Param("reference.kind", "str", "eq17", "the analytic source: eq17 (paper Eq. 17), planned "
             "(reference.planned.*) or fourier (the excitation, reference.fourier.*)",
             choices=(*KINDS, "planned", "fourier"))


class Eq17Reference:
    """Eq. 17 as ``offset + amp sin(omega t + phase)`` per joint."""

    offset = (math.pi / 4.0, 0.0)
    amp = (math.pi / 4.0, math.pi / 6.0)
    omega = (0.5, 0.8)
    phase = (math.pi / 4.0, math.pi / 4.0)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(qd, dqd, ddqd)`` at time t [s], each shape (2,)."""
        qd, dqd, ddqd = [], [], []
        for c, a, w, p in zip(self.offset, self.amp, self.omega, self.phase, strict=True):
            s, co = math.sin(w * t + p), math.cos(w * t + p)
            qd.append(c + a * s)
            dqd.append(a * w * co)
            ddqd.append(-a * w * w * s)
        return np.array(qd), np.array(dqd), np.array(ddqd)

    def __repr__(self) -> str:
        return "Eq17Reference()"


def make_reference(params: Mapping[str, Any]) -> Eq17Reference:
    """From flat key ``reference.kind`` (default ``eq17``, the only kind this builder makes)."""
    replace(KIND, choices=KINDS).read(params)
    return Eq17Reference()
