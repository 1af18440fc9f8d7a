"""Stability margins of every controller, from the exact sampled-data linearization of its loop.

    uwarm margins [--controller NAME[,NAME]] [--model FILE] [--delay S] [--json FILE]

Per joint, each controller's law in its linear zone (``Controller.linear_joints``: the same
matrices its stability check refuses gains with) closed over the decoupled joint ``q'' = g v``
sampled with ZOH at the loop's rate, with the command reaching the plant ``delay`` after the
sample (``sampled.closed_loop``). ``g`` is the plant's gain per unit of the law's: ``rho`` for
the model-based laws (the controller's ``rho M`` over the true inertia: Eq. 18's factor, a
payload's extra inertia lowers it), ``1/J`` over the arm's joint-inertia range for PID. What
linearization leaves out: saturation, the slew limit, friction and drag (which damp), and the
coupling the nominal model does not cancel.

- **delay margin**: the largest input delay added to ``--delay`` (default: the controllers' own
  ``loop.command_delay_s``) at which the loop stays stable, scanned in 1 ms steps from the
  plant's delay and bisected; also the whole interval of total delays that holds around it.
- **rho interval**: the plant gains g (per unit of the nominal) that keep it stable at that delay.
- **gain margins**: the same interval in dB (downward, upward).
- **phase margin**: at each frequency where the return ratio ``L = -K P`` (broken at the plant's
  input) has |L| = 1, the smallest phase shift, either way, that puts L on -1; the smallest over
  the crossings, with its frequency. (A law with an observer may be unstable open loop, so the
  sign of 180 deg + arg L alone says nothing; the stability itself is the eigenvalues'.)

A loop unstable at its nominal point has no margins: the row says so.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError

from .base import COMMAND_DELAY, Controller, JointLoop
from .sampled import boundary, loop_response, poles, radius, ringing_radius

DELAY_STEP_S = 1e-3
DELAY_SPAN_S = 0.5      # the scan's end: 10 periods at 20 Hz
GAIN_SPAN = (1e-3, 1e3)
FREQUENCIES = 800       # log-spaced up to Nyquist, for the crossings (each then bisected)


@dataclass(frozen=True)
class JointMargins:
    joint: int
    stable: bool
    radius: float
    delay_s: float                       # the plant's delay the margins are taken at
    delay_margin_s: float | None         # added delay the loop holds beyond delay_s
    delay_range_s: tuple[float, float] | None  # total delays that hold, the interval around delay_s
    rho_range: tuple[float, float] | None
    gain_margin_db: tuple[float, float] | None  # (down, up)
    phase_margin_deg: float | None
    crossover_hz: float | None


def _worst(loop: JointLoop, dt: float, delay: float) -> Callable[[float], bool]:
    """Stable at this scale of the plant gain for every nominal gain of the joint."""
    return lambda s: all(radius(loop.law, dt, g * s, delay) < 1.0 for g in loop.gains)


def _edge(stable: Callable[[float], bool], start: float, step: float, end: float, tol: float) -> float:
    """From a stable ``start``, the last stable value walking by ``step`` towards ``end``."""
    n = math.floor(abs(end - start) / abs(step) + 1e-9)
    x = start
    for i in range(1, n + 2):
        nxt = end if i > n else start + i * step
        if not stable(nxt):
            return boundary(stable, x, nxt, tol)
        x = nxt
    return end


def _gain_edge(stable: Callable[[float], bool], up: bool) -> float:
    """Geometric walk (x1.2) from 1, then bisection: the last stable gain scale."""
    x, f = 1.0, (1.2 if up else 1 / 1.2)
    end = GAIN_SPAN[1] if up else GAIN_SPAN[0]
    while (x * f <= end) if up else (x * f >= end):
        if not stable(x * f):
            return boundary(stable, x, x * f, 1e-4 * x)
        x *= f
    return end


def _phase_margin(loop: JointLoop, dt: float, delay: float) -> tuple[float | None, float | None]:
    w = np.geomspace(1e-3 / dt, math.pi / dt * (1 - 1e-9), FREQUENCIES)
    worst: tuple[float | None, float | None] = (None, None)
    for g in loop.gains:
        def ret(x: float, g: float = g) -> complex:
            return complex(loop_response(loop.law, np.exp(1j * x * dt), dt, g, delay))

        above = np.abs(loop_response(loop.law, np.exp(1j * w * dt), dt, g, delay)) > 1.0
        for i in np.nonzero(above[1:] != above[:-1])[0]:
            wc = boundary(lambda x, side=bool(above[i]): (abs(ret(x)) > 1.0) == side, w[i], w[i + 1], 1e-9 * w[i])
            # the smallest phase shift, either way, that puts L on -1 at this crossing
            pm = abs((math.degrees(np.angle(ret(wc))) + 360.0) % 360.0 - 180.0)
            if worst[0] is None or pm < worst[0]:
                worst = (pm, wc / (2 * math.pi))
    return worst


def joint_margins(loop: JointLoop, dt: float, delay: float, joint: int = 0) -> JointMargins:
    """The margins of one joint's loop with the plant's delay ``delay`` (module doc)."""
    r = max(radius(loop.law, dt, g, delay) for g in loop.gains)
    if not r < 1.0:
        return JointMargins(joint, False, r, delay, None, None, None, None, None, None)

    def at_delay(x: float) -> bool:
        return all(radius(loop.law, dt, g, x) < 1.0 for g in loop.gains)

    hi = _edge(at_delay, delay, DELAY_STEP_S, delay + DELAY_SPAN_S, 1e-6)
    lo = _edge(at_delay, delay, -DELAY_STEP_S, 0.0, 1e-6) if delay > 0.0 else 0.0
    stable = _worst(loop, dt, delay)
    g_lo, g_hi = _gain_edge(stable, up=False), _gain_edge(stable, up=True)
    pm, fc = _phase_margin(loop, dt, delay)
    return JointMargins(joint, True, r, delay, hi - delay, (lo, hi), (g_lo, g_hi),
                        (20 * math.log10(g_lo), 20 * math.log10(g_hi)), pm, fc)


def holds(ctrl: Controller, delays: Sequence[float], ringing_max: float = 1.0) -> bool:
    """Every joint's loop stable at its nominal plant gains for every plant delay of ``delays``;
    with ``ringing_max`` < 1, also damped: every oscillatory pole (``sampled.ringing_radius``)
    inside that radius."""
    for loop in ctrl.linear_joints():
        for g in loop.gains:
            for d in delays:
                z = poles(loop.law, ctrl.dt, g, d)
                if np.max(np.abs(z)) >= 1.0 or ringing_radius(z) >= ringing_max:
                    return False
    return True


def controller_margins(ctrl: Controller, delay: float | None = None) -> list[JointMargins]:
    """Every joint of ``ctrl``; ``delay`` None: the delay the controller assumes."""
    d = ctrl.command_delay if delay is None else delay
    return [joint_margins(loop, ctrl.dt, d, j) for j, loop in enumerate(ctrl.linear_joints())]


def summary(rows: Sequence[JointMargins]) -> dict[str, Any]:
    """The worst joint's figures, as the tuning records and the README table quote them."""
    if not all(r.stable for r in rows):
        return {"stable": False}
    return {"stable": True, "delay_s": rows[0].delay_s,
            "delay_margin_ms": round(1e3 * min(r.delay_margin_s or 0.0 for r in rows), 2),
            "delay_range_ms": [round(1e3 * max(r.delay_range_s[0] for r in rows if r.delay_range_s), 2),
                               round(1e3 * min(r.delay_range_s[1] for r in rows if r.delay_range_s), 2)],
            "rho_range": [round(max(r.rho_range[0] for r in rows if r.rho_range), 3),
                          round(min(r.rho_range[1] for r in rows if r.rho_range), 3)],
            "phase_margin_deg": round(min(r.phase_margin_deg for r in rows if r.phase_margin_deg is not None), 1)
            if any(r.phase_margin_deg is not None for r in rows) else None}


def _fmt(r: JointMargins) -> list[str]:
    if not r.stable:
        return [str(r.joint + 1), f"UNSTABLE (radius {r.radius:.3f})", "-", "-", "-", "-"]
    lo, hi = r.delay_range_s or (0.0, 0.0)
    rl, rh = r.rho_range or (0.0, 0.0)
    gd, gu = r.gain_margin_db or (0.0, 0.0)
    pm = "-" if r.phase_margin_deg is None else f"{r.phase_margin_deg:.1f} @ {r.crossover_hz:.2f} Hz"
    floor = rl <= GAIN_SPAN[0]  # stable down to the scan's end: any smaller gain holds too
    return [str(r.joint + 1), f"{1e3 * (r.delay_margin_s or 0.0):.1f}", f"{1e3 * lo:.1f}-{1e3 * hi:.1f}",
            f"{'0' if floor else f'{rl:.3g}'}-{rh:.3g}", f"{'-inf' if floor else f'{gd:.1f}'} / +{gu:.1f}", pm]


HEADER = ["joint", "delay margin [ms]", "holds delays [ms]", "rho interval", "gain margins [dB]",
          "phase margin [deg]"]


def table(results: Mapping[str, Sequence[JointMargins]]) -> str:
    lines = ["| controller | " + " | ".join(HEADER) + " |", "|---|" + "---|" * len(HEADER)]
    for name, rows in results.items():
        lines += [f"| {name} | " + " | ".join(_fmt(r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except ConfigError as exc:
        print(f"uwarm margins: error: {exc}", file=sys.stderr)
        return 2


def _main(argv: Sequence[str] | None) -> int:
    from . import registry
    from .controllers import controller_params, make_controller

    p = argparse.ArgumentParser(prog="uwarm margins", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", default=",".join(registry.names()), help="comma-separated names (default: all)")
    p.add_argument("--model", type=Path, default=None, help="a params overlay (uwarm identify's output): the "
                   "controllers' model and their loop.command_delay_s")
    p.add_argument("--delay", type=float, default=None, help="the plant's command delay [s] the margins are "
                   "taken at (default: each controller's loop.command_delay_s)")
    p.add_argument("--config-dir", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None, help="also write every figure as JSON")
    ns = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    names = registry.parse(ns.controller)
    if ns.delay is not None and not (COMMAND_DELAY.lo <= ns.delay <= COMMAND_DELAY.hi):
        raise ConfigError(f"--delay {ns.delay!r}: allowed range [{COMMAND_DELAY.lo:g}, {COMMAND_DELAY.hi:g}] s")
    from uwarm_core.paths import config_dir

    cfg = ns.config_dir or config_dir()
    params = controller_params(Path(cfg), None, None)
    if ns.model is not None:
        from uwarm_core.config import load_params

        if not ns.model.is_file():
            raise ConfigError(f"--model {ns.model}: no such file")
        params.update(load_params(ns.model, "adrc_node"))
    results = {n: controller_margins(make_controller(n, params), ns.delay) for n in names}
    print(table(results), end="")
    if ns.json is not None:
        ns.json.write_text(json.dumps({n: [asdict(r) for r in rows] for n, rows in results.items()}, indent=2) + "\n")
        print(f"wrote {ns.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
