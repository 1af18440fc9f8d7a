"""The controllers one control loop runs (uwarm_control.loop_runner), on its nominal model and period.

Pure (no ROS). The loop builds every law it hosts here: the running one and the switchable set
from its parameters, each accepted change's candidates (every hosted law must stay valid, not
only the active one), and the guard's fallback (uwarm_control.guard: the linear ADRC with the
fallback bandwidths), which is refused at start-up rather than at the detection.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError

from .base import Controller
from .controllers import make_controller
from .guard import FALLBACK_GAIN_KEYS, GUARD, fallback_must_hold_s, fallback_params
from .margins import DELAY_STEP_S, controller_margins, holds, summary


class LoopLaws:
    """``make_controller`` with the loop's ``model`` (the controllers' nominal model) and period ``dt`` [s]."""

    def __init__(self, model: Any, dt: float) -> None:
        self.model = model
        self.dt = dt

    def make(self, name: str, params: Mapping[str, Any]) -> Controller:
        """Controller ``name`` from the loop's flat parameters (a ConfigError names a bad key)."""
        return make_controller(name, params, self.dt, self.model)

    def build(self, name: str, params: Mapping[str, Any]) -> Controller | None:
        """The controller ``name`` from the parameters, or None if its params were not given."""
        try:
            return self.make(name, params)
        except ConfigError:
            return None

    def _fallback(self, params: Mapping[str, Any]) -> tuple[Controller, float, bool]:
        """The fallback law of ``params``, the delay it must hold from none up, and whether it does."""
        law = self.make("adrc", fallback_params(params))
        need = fallback_must_hold_s(params, self.dt)
        return law, need, holds(law, np.arange(0.0, need + 0.5 * DELAY_STEP_S, DELAY_STEP_S))

    def fallback(self, params: Mapping[str, Any]) -> Controller:
        """The guard's fallback: the linear ADRC with the fallback bandwidths, refused (a ConfigError
        names its keys) if invalid or if its linear loop does not hold every delay from none up to
        ``guard.fallback_must_hold_s``: a safety net must hold where the running gains may not."""
        keys = ", ".join(k for k in GUARD.names if k.startswith("guard.fallback."))
        try:
            law, need, ok = self._fallback(params)
        except ConfigError as exc:
            raise ConfigError(f"the guard's fallback ({keys}): {exc}") from exc
        if not ok:
            got = summary(controller_margins(law, 0.0))
            held = f"{got['delay_range_ms'][0]:g}-{got['delay_range_ms'][1]:g} ms" if got["stable"] else "none"
            raise ConfigError(f"the guard's fallback ({keys}) must hold every command delay of 0-{1e3 * need:g} ms "
                              f"(loop.command_delay_s plus one period), its linear loop holds {held}: lower its "
                              "bandwidths (uwarm margins, docs/pool.md \"The guard\")")
        return law

    def fallback_for_delay(self, params: Mapping[str, Any]) -> dict[str, list[float]]:
        """The fallback bandwidths (``guard.fallback.*`` keys) the loop's delay needs: none ({}) if the
        configured ones hold it (``fallback``'s rule), else both scaled down together, 5 % at a time, to the
        first that does (a longer delay is held by a slower law). A ConfigError if none down to a tenth does."""
        if self._fallback(params)[2]:
            return {}
        base = {k: [float(x) for x in GUARD[k].read(params)] for k in FALLBACK_GAIN_KEYS}
        for step in range(1, 19):
            scale = 1.0 - 0.05 * step
            gains = {k: [round(scale * x, 3) for x in v] for k, v in base.items()}
            if self._fallback({**params, **gains})[2]:
                return gains
        raise ConfigError(f"no fallback down to a tenth of {base} holds 0-"
                          f"{1e3 * fallback_must_hold_s(params, self.dt):g} ms")

    @staticmethod
    def warm_up(laws: Iterable[Controller], params: Mapping[str, Any], n: int) -> None:
        """Run every law once (fresh instances, thrown away): a first update's one-time costs
        (numba's kernels where they are compiled, ~0.5 s) must not fall on the first sample after an arming."""
        q = np.asarray(params.get("initial_position", [0.0] * n), dtype=float)
        zero = np.zeros(n)
        for law in laws:
            law.reset(q)
            law.update(q, zero, q, zero, zero, applied=zero)
