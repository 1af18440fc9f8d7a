"""External joint disturbances w(t) of Eq. 1 [N m per joint], as callables of time.

Eq. 19 (paper Sect. 5.2), applied from t = 10 s, zero before, with t the absolute
simulation time (the paper writes sin(0.5 t - pi/4), not sin(0.5 (t - 10) - pi/4)):
    w1 = 5 + 15 sin(0.5 t - pi/4),   w2 = 5 + 2 sin(0.5 t + pi/6)

The noisy version (paper Sect. 5.2, Fig. 7: "noise power of 0.5 on link 1 and 0.1 on link 2")
is read with Simulink's Band-Limited White Noise semantics, the tool the paper simulated with:
"noise power" is the height P of the (two-sided) power spectral density, and the block emits a
Gaussian sample of variance P / t_c held for each correlation time t_c, so that a continuous
system sees white noise of intensity P. Noise samples are drawn in order from a seeded numpy
Generator, so the same seed gives the same noise whatever the query pattern.

Besides ``__call__(t)``, every disturbance here has ``sample(times) -> (n, 2)``, vectorized; the
plant uses it when present (one call per control period instead of one per RK4 stage).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.params import Param, ParamGroup

KINDS = ("none", "eq19", "constant")
DISTURBANCE = ParamGroup("the external disturbance w(t) (uwarm_sim.disturbance)", (
    Param("disturbance.kind", "str", "none", "none, eq19 (paper Eq. 19) or constant", choices=KINDS),
    Param("disturbance.start_s", "float", None, "the disturbance starts here, zero before [s]",
          default_doc="10 for eq19 (the paper's), 0 for constant"),
    Param("disturbance.torque", "floats", None, "the constant torque per joint [N m]", n=2,
          default_doc="required by kind constant"),
    Param("disturbance.noise.power", "floats", (0.0, 0.0), "band-limited white noise PSD height per joint, "
          "Simulink's noise power (0: none) [N^2 m^2 s]", lo=0.0, hi=1e6, n=2),
    Param("disturbance.noise.sample_time_s", "float", 0.1, "the noise's correlation time t_c [s]", lo=0.0,
          hi=100.0, lo_open=True),
    Param("disturbance.noise.start_s", "float", None, "the noise starts here [s]",
          default_doc="the disturbance's start (0 for kind none)"),
), "disturbance", ("disturbance.",))
KEYS = DISTURBANCE.names
_NOISE_BLOCK = 1024  # noise samples are drawn in blocks of this many, always, for determinism


class Disturbance(Protocol):
    def __call__(self, t: float) -> np.ndarray:
        """Disturbance torque on each joint at time t [N m], shape (2,)."""
        ...


def _zeros() -> np.ndarray:
    z = np.zeros(2)
    z.setflags(write=False)  # shared, so callers must not be able to change it
    return z


class NoDisturbance:
    """w = 0."""

    _zero = _zeros()

    def __call__(self, t: float) -> np.ndarray:
        return self._zero

    def sample(self, times: np.ndarray) -> np.ndarray:
        return np.zeros((len(times), 2))

    def __repr__(self) -> str:
        return "NoDisturbance()"


class Eq19Disturbance:
    """Paper Eq. 19 from ``start_s`` on (10 s in the paper), zero before."""

    def __init__(self, start_s: float = 10.0) -> None:
        if not math.isfinite(start_s):
            raise ValueError(f"start_s must be finite, got {start_s!r}")
        self.start_s = float(start_s)
        self._zero = _zeros()

    def __call__(self, t: float) -> np.ndarray:
        if t < self.start_s:
            return self._zero
        return np.array((5.0 + 15.0 * math.sin(0.5 * t - math.pi / 4.0),
                         5.0 + 2.0 * math.sin(0.5 * t + math.pi / 6.0)))

    def sample(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=float)
        out = np.zeros((t.size, 2))
        # A whole control period before the onset (half a paper run) needs no sines; the same
        # expressions as __call__'s, elementwise, so the values are those of before.
        if t.size and t[-1] >= self.start_s:
            on = t >= self.start_s
            out[:, 0] = np.where(on, 5.0 + 15.0 * np.sin(0.5 * t - math.pi / 4.0), 0.0)
            out[:, 1] = np.where(on, 5.0 + 2.0 * np.sin(0.5 * t + math.pi / 6.0), 0.0)
        return out

    def __repr__(self) -> str:
        return f"Eq19Disturbance(start_s={self.start_s})"


class ConstantDisturbance:
    """A constant torque from ``start_s`` on (default: always)."""

    def __init__(self, torque: Sequence[float], start_s: float = 0.0) -> None:
        value = np.array(torque, dtype=float)
        if value.shape != (2,) or not np.all(np.isfinite(value)) or not math.isfinite(start_s):
            raise ValueError(f"torque must be 2 finite numbers and start_s finite, got {torque!r}, "
                             f"{start_s!r}")
        value.setflags(write=False)
        self.torque = value
        self.start_s = float(start_s)
        self._zero = _zeros()

    def __call__(self, t: float) -> np.ndarray:
        return self.torque if t >= self.start_s else self._zero

    def sample(self, times: np.ndarray) -> np.ndarray:
        on = np.asarray(times, dtype=float) >= self.start_s
        return np.where(on[:, None], self.torque[None, :], 0.0)

    def __repr__(self) -> str:
        return f"ConstantDisturbance(torque={self.torque.tolist()}, start_s={self.start_s})"


class NoisyDisturbance:
    """``base(t)`` plus band-limited white noise from ``start_s``: sample k, held over
    [start + k t_c, start + (k+1) t_c), is N(0, power / t_c) per joint (Simulink semantics)."""

    def __init__(self, base: Disturbance, power: Sequence[float], sample_time_s: float,
                 rng: np.random.Generator, start_s: float = 0.0) -> None:
        p = np.array(power, dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)) or np.any(p < 0.0):
            raise ValueError(f"noise power must be 2 finite numbers >= 0, got {power!r}")
        if not (math.isfinite(sample_time_s) and sample_time_s > 0.0) or not math.isfinite(start_s):
            raise ValueError(f"sample_time_s must be > 0 and start_s finite, got {sample_time_s!r}, {start_s!r}")
        self.base = base
        self.power = p
        self.sample_time_s = float(sample_time_s)
        self.start_s = float(start_s)
        self.std = np.sqrt(p / self.sample_time_s)
        self._rng = rng
        self._z = np.zeros((0, 2))

    def _index(self, t: np.ndarray) -> np.ndarray:
        # 1e-9 of a sample: a stage time that is a boundary up to rounding belongs to the new sample
        return np.floor((t - self.start_s) / self.sample_time_s + 1e-9).astype(np.int64)

    def _noise(self, t: np.ndarray) -> np.ndarray:
        k = self._index(t)
        on = k >= 0
        need = int(k.max()) + 1 if on.any() else 0
        while len(self._z) < need:
            self._z = np.concatenate((self._z, self._rng.standard_normal((_NOISE_BLOCK, 2))))
        out = np.zeros((len(t), 2))
        out[on] = self._z[k[on]] * self.std
        return out

    def __call__(self, t: float) -> np.ndarray:
        return np.asarray(self.base(t), dtype=float) + self._noise(np.array([float(t)]))[0]

    def sample(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=float)
        base = getattr(self.base, "sample", None)
        values = base(t) if base is not None else np.array([self.base(x) for x in t.tolist()], dtype=float)
        return values + self._noise(t)

    def __repr__(self) -> str:
        return (f"NoisyDisturbance({self.base!r}, power={self.power.tolist()}, "
                f"sample_time_s={self.sample_time_s}, start_s={self.start_s})")


class ScenarioClockDisturbance:
    """``base`` on the scenario's clock, whose origin in plant time is set when the scenario starts
    (``start_at``): zero before, ``base(t - origin)`` after. The realtime sim's scenario starts at the
    reference's t = 0, which the operator's start sets, not the plant's first step."""

    def __init__(self, base: Disturbance) -> None:
        self.base = base
        self.origin: float | None = None
        self._zero = _zeros()

    def start_at(self, origin: float) -> None:
        if not math.isfinite(origin):
            raise ValueError(f"origin must be finite, got {origin!r}")
        self.origin = float(origin)

    def __call__(self, t: float) -> np.ndarray:
        if self.origin is None:
            return self._zero
        return np.asarray(self.base(t - self.origin), dtype=float)

    def sample(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=float)
        if self.origin is None:
            return np.zeros((t.size, 2))
        base = getattr(self.base, "sample", None)
        shifted = t - self.origin
        return base(shifted) if base is not None else np.array([self.base(x) for x in shifted.tolist()], dtype=float)

    def __repr__(self) -> str:
        return f"ScenarioClockDisturbance({self.base!r}, origin={self.origin})"


def make_disturbance(params: Mapping[str, Any], rng: np.random.Generator | None = None) -> Disturbance:
    """From flat keys ``disturbance.kind`` (none|eq19|constant, default none),
    ``disturbance.start_s`` (default 10 s for eq19, as in the paper; 0 s for constant),
    ``disturbance.torque`` (constant only, 2 numbers in N m) and the optional noise:
    ``disturbance.noise.power`` (2 numbers >= 0, PSD height in N^2 m^2 s; all zero: no noise),
    ``disturbance.noise.sample_time_s`` (t_c, default 0.1 s) and ``disturbance.noise.start_s``
    (default: the disturbance's start). ``rng`` draws the noise (default: seed 0)."""
    d = DISTURBANCE
    d.check_known(params)
    kind = d["disturbance.kind"].read(params)
    start = d["disturbance.start_s"].read(params, 10.0 if kind == "eq19" else 0.0)
    base: Disturbance
    if kind == "none":
        base = NoDisturbance()
    elif kind == "eq19":
        base = Eq19Disturbance(start)
    else:
        if "disturbance.torque" not in params:
            raise ConfigError("config key 'disturbance.torque' is missing; kind 'constant' needs "
                              "2 numbers in N m")
        base = ConstantDisturbance(d["disturbance.torque"].read(params), start)
    power = d["disturbance.noise.power"].read(params)
    if not any(power):
        return base
    return NoisyDisturbance(base, power, d["disturbance.noise.sample_time_s"].read(params),
                            rng if rng is not None else np.random.default_rng(0),
                            d["disturbance.noise.start_s"].read(params, start if kind != "none" else 0.0))
