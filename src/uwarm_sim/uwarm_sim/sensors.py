"""What the rig measures: the joint positions the drives report, and the velocity derived from them.

Config under ``sensors.*`` (config/sim.yaml; scenarios switch it on):
- position: the true angle plus optional Gaussian noise (``position_noise_std``), quantized to
  the output encoder's ``counts_per_rev`` (FHA-C integrated drive: 14 bit, 16384 counts/rev);
- velocity: the backward difference of the measured positions between two measurements (one
  control period apart in the loop), plus optional Gaussian noise (``velocity_noise_std``).
  The rig returns joint angles only (paper Sect. 6.2), so a velocity is what the host can
  differentiate from them. The first measurement after a reset has no predecessor and reports
  the true velocity (plus noise).
Measuring again at the same plant time returns the same values (a resent state stays the same).
Disabled, ``measure`` returns the true state exactly. Randomness: a numpy Generator seeded from
the plant's seed, so the same seed gives the same measurements.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from uwarm_core.catalog import COUNTS_PER_REV
from uwarm_core.params import Param, ParamGroup

SENSORS = ParamGroup("sensors (uwarm_sim.sensors)", (
    Param("sensors.enabled", "bool", False, "report quantized, noisy measurements (false: the true state)"),
    Param("sensors.counts_per_rev", "int", COUNTS_PER_REV, "output encoder counts per revolution", lo=2, hi=2**31),
    Param("sensors.quantize", "bool", True, "quantize the position to the encoder's counts"),
    Param("sensors.position_noise_std", "float", 0.0, "Gaussian position noise, before quantization [rad]",
          lo=0.0, hi=1.0),
    Param("sensors.velocity_noise_std", "float", 0.0, "Gaussian noise on the backward-difference velocity "
          "[rad/s]", lo=0.0, hi=10.0),
), "sensor", ("sensors.",))
KEYS = SENSORS.names
_DEFAULT = {p.name.removeprefix("sensors."): p.default for p in SENSORS}


@dataclass(frozen=True)
class SensorConfig:
    enabled: bool = _DEFAULT["enabled"]
    quantize: bool = _DEFAULT["quantize"]
    counts_per_rev: int = _DEFAULT["counts_per_rev"]
    position_noise_std: float = _DEFAULT["position_noise_std"]   # rad
    velocity_noise_std: float = _DEFAULT["velocity_noise_std"]   # rad/s

    @property
    def step(self) -> float:
        """Quantization step of the published position [rad]."""
        return 2.0 * math.pi / self.counts_per_rev

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> SensorConfig:
        v = SENSORS.read(params)
        return cls(**{name.removeprefix("sensors."): value for name, value in v.items()})


def _round(x: float) -> float:
    """``np.round(x)`` on a float: half to even, and the sign of a zero kept (-0.3 gives -0.0)."""
    r = float(round(x))
    return r if r != 0.0 else math.copysign(0.0, x)


class Sensors:
    """Stateful measurement: remembers the last measured position for the velocity."""

    def __init__(self, config: SensorConfig | None = None, rng: np.random.Generator | None = None) -> None:
        self.config = config or SensorConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.reset()

    def reset(self) -> None:
        self._last: tuple[int, tuple[float, float], tuple[float, float]] | None = None  # (step, q_meas, dq_meas)

    def measure(self, step: int, dt: float, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured (q, dq) of the true state at plant step ``step`` (time t0 + step dt)."""
        cfg = self.config
        if not cfg.enabled:
            return q.copy(), dq.copy()
        last = self._last
        if last is not None and last[0] == step:
            return np.array(last[1]), np.array(last[2])
        # On Python floats: the same IEEE operations numpy would do elementwise, without a numpy call
        # per operation on these 2-vectors (a sweep measures once a period, millions of times).
        q1, q2 = q.tolist()
        if cfg.position_noise_std > 0.0:
            n1, n2 = self.rng.standard_normal(2).tolist()
            q1, q2 = q1 + cfg.position_noise_std * n1, q2 + cfg.position_noise_std * n2
        if cfg.quantize:
            s = cfg.step
            q1, q2 = _round(q1 / s) * s, _round(q2 / s) * s
        if last is not None and step > last[0]:
            h = (step - last[0]) * dt
            d1, d2 = (q1 - last[1][0]) / h, (q2 - last[1][1]) / h
        else:
            d1, d2 = dq.tolist()
        if cfg.velocity_noise_std > 0.0:
            n1, n2 = self.rng.standard_normal(2).tolist()
            d1, d2 = d1 + cfg.velocity_noise_std * n1, d2 + cfg.velocity_noise_std * n2
        self._last = (step, (q1, q2), (d1, d2))
        return np.array((q1, q2)), np.array((d1, d2))
