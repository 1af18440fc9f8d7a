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
from collections.abc import Mapping, Sequence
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


NOISE_BLOCK = 64  # measurements whose noise a row draws at once


class SensorBatch:
    """The measurement of B arms at once, each with its own config and noise stream (rows of (B, 2) arrays):
    the one implementation (``Sensors`` is a batch of one). Remembers the last measured positions for the
    velocity. Elementwise, the same IEEE operations on every row as on the arm alone."""

    def __init__(self, configs: Sequence[SensorConfig], rngs: Sequence[np.random.Generator]) -> None:
        self.configs, self.rngs = list(configs), list(rngs)
        on = np.array([c.enabled for c in self.configs])
        self._on = on
        self._all_on = bool(on.all())
        self._any_on = bool(on.any())
        self._pos_noisy = [b for b, c in enumerate(self.configs) if c.enabled and c.position_noise_std > 0.0]
        self._vel_noisy = [b for b, c in enumerate(self.configs) if c.enabled and c.velocity_noise_std > 0.0]
        quant = [b for b, c in enumerate(self.configs) if c.enabled and c.quantize]
        self._quant = np.array(quant, dtype=np.intp)
        self._quant_all = len(quant) == len(self.configs)
        self._qstep = np.array([[self.configs[b].step] for b in quant])
        self._pos_rows = np.array(self._pos_noisy, dtype=np.intp)
        self._vel_rows = np.array(self._vel_noisy, dtype=np.intp)
        self._pos_std = np.array([[self.configs[b].position_noise_std] for b in self._pos_noisy])
        self._vel_std = np.array([[self.configs[b].velocity_noise_std] for b in self._vel_noisy])
        # The noise of NOISE_BLOCK measurements drawn at once per row: a Generator's normals are the same
        # stream however many a call draws (tests/test_sensors.py), so each row's values are those drawn
        # two at a time, position then velocity, as a measurement uses them.
        self._pos_buf = self._vel_buf = np.zeros((0, NOISE_BLOCK, 2))
        self._drawn = NOISE_BLOCK  # measurements of the buffers used
        self.reset()

    def _draw(self) -> None:
        pos, vel = set(self._pos_noisy), set(self._vel_noisy)
        pos_buf, vel_buf = [], []
        for b in sorted(pos | vel):
            width = 2 * ((b in pos) + (b in vel))
            draws = self.rngs[b].standard_normal(NOISE_BLOCK * width).reshape(NOISE_BLOCK, width)
            if b in pos:
                pos_buf.append(draws[:, :2])
            if b in vel:
                vel_buf.append(draws[:, width - 2:])
        self._pos_buf = np.array(pos_buf).reshape(-1, NOISE_BLOCK, 2)
        self._vel_buf = np.array(vel_buf).reshape(-1, NOISE_BLOCK, 2)
        self._drawn = 0

    @classmethod
    def of(cls, sensors: Sequence[Sensors]) -> SensorBatch:
        """A batch of these arms' sensors: their configs and noise streams, none measured yet."""
        return cls([s.config for s in sensors], [s.rng for s in sensors])

    def reset(self) -> None:
        self._step: int | None = None   # the plant step last measured, and what was reported then
        self._q = self._dq = np.zeros((len(self.configs), 2))

    def measure(self, step: int, dt: float, Q: np.ndarray, DQ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured (q, dq), (B, 2) new arrays, of the true states Q, DQ at plant step ``step``."""
        if not self._any_on:
            return Q.copy(), DQ.copy()
        if self._step == step:
            return self._q.copy(), self._dq.copy()
        q = Q.copy()
        noisy = self._pos_noisy or self._vel_noisy
        if noisy:
            if self._drawn == NOISE_BLOCK:
                self._draw()
            k, self._drawn = self._drawn, self._drawn + 1
            if self._pos_noisy:
                rows = self._pos_rows
                q[rows] = q[rows] + self._pos_std * self._pos_buf[:, k]
        if self._quant_all:
            q = np.round(q / self._qstep) * self._qstep  # half to even, a zero's sign kept, as the arm alone
        elif self._quant.size:
            rows = self._quant
            q[rows] = np.round(q[rows] / self._qstep) * self._qstep
        if self._step is not None and step > self._step:
            h = (step - self._step) * dt
            d = (q - self._q) / h
        else:
            d = DQ.copy()
        if self._vel_noisy:
            rows = self._vel_rows
            d[rows] = d[rows] + self._vel_std * self._vel_buf[:, k]
        if not self._all_on:  # an arm without sensors reports its true state
            off = ~self._on
            q[off], d[off] = Q[off], DQ[off]
        self._step, self._q, self._dq = step, q, d
        return q.copy(), d.copy()


class Sensors:
    """One arm's measurement (a ``SensorBatch`` of one): remembers the last measured position for the velocity."""

    def __init__(self, config: SensorConfig | None = None, rng: np.random.Generator | None = None) -> None:
        self.config = config or SensorConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._batch = SensorBatch([self.config], [self.rng])

    def reset(self) -> None:
        self._batch.reset()

    def measure(self, step: int, dt: float, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Measured (q, dq) of the true state at plant step ``step`` (time t0 + step dt)."""
        mq, mdq = self._batch.measure(step, dt, q[None], dq[None])
        return mq[0], mdq[0]
