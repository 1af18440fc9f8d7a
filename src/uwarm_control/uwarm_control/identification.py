"""Least-squares identification of the arm's base parameters from recorded runs (pure: no ROS, no I/O
but ``write_overlay``). ``uwarm identify`` (uwarm_tools.identify) reads the bags and calls ``identify``.

The model is uwarm_core.identified's ``tau = Y(q, q', q'') theta``. Per run (a segment of uniformly
sampled joint states):

1. q', q'' from the measured positions by Savitzky-Golay differentiation (scipy.signal.savgol_filter
   with ``deriv``): offline and zero-phase, so no lag enters the regressor. The measured velocity
   (a backward difference on the rig and in the sim) is not used: it lags half a sample.
2. The torque sample at t_k is the torque the plant reports in effect then: the command held over
   the period before t_k (the drives apply a command ``delay_s`` after it is issued). Its mean over
   (t_{k-1}, t_k] is ``d held_{k-1} + (1 - d) held_k`` with d = delay / period, paired with the
   regressor's mean over the same interval (trapezoid: (Y_{k-1} + Y_k) / 2; 0.2 % error for the
   excitation's 0.5 Hz top harmonic at 20 Hz).
3. Parallel filtering (Gautier 1997): the torque and every regressor column go through the same
   zero-phase low-pass (Butterworth, scipy.signal.filtfilt), so the equation stays exact while the
   controller's sample-rate chatter is removed; the ends (the filters' transients) are dropped.
4. Weighted least squares over all runs' samples: an ordinary fit gives each joint's residual
   variance, the weighted fit uses it; std = sqrt(diag((W' S^-1 W)^-1)). The rank is checked on
   the column-scaled regressor (SVD): a direction the data do not excite is refused with its name,
   or can be held at a given value (``hold``), as drag is when it is too small to see.

5. The command delay (``estimate_delay``), when not given: the torque samples are in effect at
   their instants, so the fit sees only where in the period the torque switches. The fit above is
   repeated for every switch time of a 1 ms grid over the period, and the one whose weighted
   residual sum of squares S is least is taken (profile least squares). The whole periods come from
   the commands: the torque in effect lags the command issued by ``whole_periods``. The interval is
   where ``S - S_min <= s2 N / N_eff`` (s2 the weighted residual variance at the best): the 1-sigma
   profile interval of N_eff white samples, as the residuals are low-passed at ``cutoff_hz`` and of N
   samples only about ``N_eff = 2 cutoff dt N`` are independent. In closed loop the torque's fast part
   answers the measurement noise, and model errors shift the optimum: the interval is statistical
   only; bench/results/identification.md measures the estimate's real error on the simulator.

The standard deviations assume white residuals; filtered residuals are correlated, so they are a
lower bound (bench/results/identification.md compares them with the actual errors on the sim).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.identified import BASE, NAMES, PREFIX, regressor
from uwarm_core.model import ArmParams


@dataclass(frozen=True)
class Filtering:
    """The offline filters: Savitzky-Golay window [s] and order; the low-pass cutoff [Hz] and order."""

    savgol_window_s: float = 0.55
    savgol_order: int = 4
    cutoff_hz: float = 1.0  # measured best on the commissioning run (bench/results/identification.md)
    butter_order: int = 4
    drop_s: float = 1.5  # each segment's ends dropped: the filters' transients


@dataclass
class Segment:
    """One run's samples: times (N,) [s], measured positions (N, 2) [rad], the torque in effect at each
    sample (N, 2) [N m] (the plant's report, or the command of the period before)."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    name: str = ""
    commanded: np.ndarray | None = None  # (N, 2): the command answering each sample, where recorded


@dataclass
class Prepared:
    """A segment after filtering: its regressor (N, 2, p) and torque (N, 2), both filtered."""

    name: str
    t: np.ndarray
    Y: np.ndarray
    tau: np.ndarray


@dataclass(frozen=True)
class DelayEstimate:
    """The command delay that fits the runs best, with its interval (module doc, step 5)."""

    delay_s: float
    low_s: float
    high_s: float
    grid_s: tuple[float, ...]
    cost: tuple[float, ...]  # the weighted residual sum of squares at each grid delay


@dataclass
class Result:
    names: tuple[str, ...]
    theta: dict[str, float]
    std: dict[str, float]
    held: dict[str, float]
    rms: np.ndarray                 # (2,) RMS residual per joint over the fit's samples [N m]
    sigma: np.ndarray               # (2,) residual std per joint (the weights) [N m]
    condition: float                # of the column-scaled regressor of the estimated parameters
    samples: int
    segments: list[Prepared] = field(default_factory=list)
    velocity_scale: tuple[float, float] = (0.02, 0.02)
    delay: DelayEstimate | None = None  # the command delay, when estimated (``estimate_delay``)

    def predict(self, seg: Prepared) -> np.ndarray:
        return seg.Y @ np.array([self.theta[n] for n in NAMES])

    def residual_rms(self, segs: Sequence[Prepared]) -> np.ndarray:
        r = np.concatenate([s.tau - self.predict(s) for s in segs])
        return np.sqrt(np.mean(r * r, axis=0))


def uniform(seg: Segment) -> Segment:
    """The samples on a uniform grid of the median step (lockstep runs already are; the rig's stamps
    jitter): linear interpolation, positions unwrapped first."""
    t = np.asarray(seg.t, dtype=float)
    if len(t) < 3 or np.any(np.diff(t) <= 0):
        raise ConfigError(f"run {seg.name or '?'}: joint-state stamps must increase (got {len(t)} samples)")
    dt = float(np.median(np.diff(t)))
    grid = t[0] + dt * np.arange(math.floor((t[-1] - t[0]) / dt + 1e-9) + 1)
    if len(grid) == len(t) and np.allclose(grid, t, atol=1e-6 * dt):
        return seg
    q = np.unwrap(seg.q, axis=0)
    return Segment(grid, np.column_stack([np.interp(grid, t, q[:, j]) for j in range(2)]),
                   np.column_stack([np.interp(grid, t, seg.tau[:, j]) for j in range(2)]), seg.name)


def prepare(seg: Segment, arm: ArmParams, velocity_scale: Sequence[float], delay_s: float = 0.0,
            filtering: Filtering = Filtering()) -> Prepared:
    """Steps 1-3 of the module docstring for one segment."""
    from scipy.signal import butter, filtfilt, savgol_filter

    seg = uniform(seg)
    dt = float(seg.t[1] - seg.t[0])
    f = filtering
    window = max(f.savgol_order + 1 + (f.savgol_order % 2 == 0), 2 * round(f.savgol_window_s / dt / 2) + 1)
    drop = max(window, round(f.drop_s / dt))
    if len(seg.t) <= 2 * drop + 10:
        raise ConfigError(f"run {seg.name or '?'}: {len(seg.t) * dt:.1f} s of joint states is too short to "
                          f"identify from (the filters drop {f.drop_s:g} s at each end)")
    if not 0.0 < f.cutoff_hz < 0.5 / dt:
        raise ConfigError(f"identification cutoff {f.cutoff_hz:g} Hz is out of range; allowed range "
                          f"(0, {0.5 / dt:g}) Hz (below Nyquist at {1 / dt:g} Hz)")
    q = np.unwrap(seg.q, axis=0)
    qs, dq, ddq = (savgol_filter(q, window, f.savgol_order, deriv=k, delta=dt, axis=0) for k in range(3))
    Y = regressor(qs, dq, ddq, arm, velocity_scale)
    # The samples are the torque in effect at each instant, so whole periods of delay are in them
    # already: only the switch within the period, delay mod dt, is modelled here.
    r = max(delay_s, 0.0) / dt
    d = max(r - math.floor(r + 1e-9), 0.0)
    Y_mean = 0.5 * (Y[1:] + Y[:-1])                       # over (t_{k-1}, t_k]
    tau_mean = d * seg.tau[:-1] + (1.0 - d) * seg.tau[1:]  # the held torques' mean over it
    b, a = butter(f.butter_order, f.cutoff_hz * 2.0 * dt)
    Yf = filtfilt(b, a, Y_mean, axis=0)
    tf = filtfilt(b, a, tau_mean, axis=0)
    keep = slice(drop, len(tf) - drop)
    t_mid = 0.5 * (seg.t[1:] + seg.t[:-1])
    return Prepared(seg.name, t_mid[keep], Yf[keep], tf[keep])


def _stack(segs: Sequence[Prepared]) -> tuple[np.ndarray, np.ndarray]:
    Y = np.concatenate([s.Y for s in segs])
    tau = np.concatenate([s.tau for s in segs])
    return Y, tau


def identify(segments: Sequence[Segment], arm: ArmParams, velocity_scale: Sequence[float] = (0.02, 0.02),
             delay_s: float = 0.0, hold: Mapping[str, float] | None = None,
             filtering: Filtering = Filtering(), rank_tol: float = 1e-6) -> Result:
    """The base parameters from ``segments``; ``hold``: parameters fixed at the given values."""
    hold = dict(hold or {})
    unknown = sorted(set(hold) - set(NAMES))
    if unknown:
        raise ConfigError(f"cannot hold {unknown}: not base parameters; known: {list(NAMES)}")
    if not segments:
        raise ConfigError("nothing to identify from: no run")
    prepared = [prepare(s, arm, velocity_scale, delay_s, filtering) for s in segments]
    Y, tau = _stack(prepared)
    free = [i for i, n in enumerate(NAMES) if n not in hold]
    held_vec = np.array([hold.get(n, 0.0) for n in NAMES])
    rhs = tau - Y @ held_vec                     # (N, 2): what the free parameters must explain
    W = Y[:, :, free]                            # (N, 2, p)
    norms = np.linalg.norm(W.reshape(-1, len(free)), axis=0)
    dead = [NAMES[free[i]] for i in np.flatnonzero(norms == 0.0)]
    if dead:
        raise ConfigError(f"parameters {dead} have no excitation in these runs (a zero regressor column): "
                          "hold them (e.g. drag in vacuum) or record a richer run (the commissioning scenario)")
    sv = np.linalg.svd(W.reshape(-1, len(free)) / norms, compute_uv=False)
    if sv[-1] < rank_tol * sv[0]:
        _, _, vt = np.linalg.svd(W.reshape(-1, len(free)) / norms)
        worst = [NAMES[free[i]] for i in np.argsort(-np.abs(vt[-1]))[:3]]
        raise ConfigError(f"the runs do not separate the parameters {worst} (regressor condition "
                          f"{sv[0] / sv[-1]:.3g}): record the commissioning excitation, or hold one of them")
    # Ordinary fit -> each joint's residual std -> weighted fit (joints differ in noise and size).
    sigma = np.ones(2)
    for _ in range(2):
        A = (W / sigma[None, :, None]).reshape(-1, len(free))
        x, *_ = np.linalg.lstsq(A, (rhs / sigma).ravel(), rcond=None)
        res = rhs - W @ x
        dof = max(1, res.size - len(free))
        sigma = np.sqrt(np.sum(res * res, axis=0) / (dof / 2.0))
    A = (W / sigma[None, :, None]).reshape(-1, len(free))
    x, *_ = np.linalg.lstsq(A, (rhs / sigma).ravel(), rcond=None)
    cov = np.linalg.inv(A.T @ A)  # the weighted residual variance is 1 by construction of sigma
    theta = {n: float(hold[n]) for n in hold}
    std = {n: 0.0 for n in hold}
    for k, i in enumerate(free):
        theta[NAMES[i]] = float(x[k])
        std[NAMES[i]] = float(math.sqrt(cov[k, k]))
    theta = {n: theta[n] for n in NAMES}
    result = Result(NAMES, theta, {n: std[n] for n in NAMES}, hold, np.zeros(2), sigma,
                    float(sv[0] / sv[-1]), len(rhs), prepared, (float(velocity_scale[0]), float(velocity_scale[1])))
    result.rms = result.residual_rms(prepared)
    return result


def whole_periods(effort: np.ndarray, commanded: np.ndarray, most: int = 4) -> int | None:
    """Whole periods m by which the torque in effect lags the command, ``effort_k = commanded_(k-1-m)``
    (within the drives' clipping): the m of the smallest median mismatch over the samples with both
    and some torque; None without commands."""
    both = np.all(np.isfinite(commanded), axis=1) & np.all(np.isfinite(effort), axis=1)
    if np.count_nonzero(both) < 10:
        return None
    errs = []
    for m in range(most + 1):
        e, c = effort[1 + m:], commanded[:len(commanded) - 1 - m]
        ok = both[1 + m:] & both[:len(both) - 1 - m] & np.any(e != 0.0, axis=1)
        errs.append(float(np.median(np.abs(e[ok] - c[ok]))) if np.any(ok) else math.inf)
    return int(np.argmin(errs))


def estimate_delay(segments: Sequence[Segment], arm: ArmParams, velocity_scale: Sequence[float] = (0.02, 0.02),
                   hold: Mapping[str, float] | None = None, filtering: Filtering = Filtering(), periods: int = 0,
                   step_s: float = 1e-3) -> Result:
    """The identification at the command delay that fits best (module doc, step 5), with that delay and
    its interval in ``Result.delay``: ``periods`` whole periods (``whole_periods``) plus the switch
    within the period, which the fit sees."""
    if not segments:
        raise ConfigError("nothing to identify from: no run")
    dt = float(np.median(np.diff(uniform(segments[0]).t)))
    grid = np.arange(0.0, dt - 0.5 * step_s, step_s)
    fits = [identify(segments, arm, velocity_scale, float(d), hold, filtering) for d in grid]
    sigma = fits[0].sigma  # one weighting for every delay, so their sums compare

    def cost(res: Result) -> float:
        r = np.concatenate([s.tau - res.predict(s) for s in res.segments])
        return float(np.sum((r / sigma) ** 2))

    costs = [cost(f) for f in fits]
    i = int(np.argmin(costs))
    best_cost, best = costs[i], fits[i]
    n = best.samples * 2
    s2 = best_cost / max(1, n - len(NAMES))
    allowed = best_cost + s2 / (2.0 * filtering.cutoff_hz * dt)  # S - S_min <= s2 N / N_eff
    inside = [float(grid[j]) for j, c in enumerate(costs) if c <= allowed]
    whole = periods * dt
    best.delay = DelayEstimate(whole + float(grid[i]), whole + min(inside), whole + max(inside),
                               tuple(whole + float(x) for x in grid), tuple(costs))
    return best


def overlay_text(result: Result, source: str = "") -> str:
    """The identified model as a ROS 2 params file (``/**``: every node may load it)."""
    lines = ["# The arm identified by `uwarm identify` (uwarm_control.identification)" +
             (f" from {source}" if source else "") + ".",
             "# Load it after config/arm.yaml: the controllers' nominal model becomes the identified one",
             "# (uwarm_core.identified.nominal_model); the friction.* keys are the identified gear friction.",
             f"# Weighted least squares over {result.samples} samples; RMS residual "
             f"{result.rms[0]:.4f} / {result.rms[1]:.4f} N m; regressor condition {result.condition:.1f}.",
             "/**:", "  ros__parameters:", "    identified:"]
    for n in NAMES:
        unit, text = BASE[n]
        note = "held, not identified" if n in result.held else f"std {result.std[n]:.3g}"
        lines.append(f"      {n}: {result.theta[n]:.6g}    # {unit}, {note}: {text}")
    t = result.theta
    if result.delay is not None:
        e = result.delay
        lines += ["    loop:",
                  f"      command_delay_s: {e.delay_s:.4g}    # s, estimated (profile least squares), 1-sigma interval "
                  f"[{e.low_s:.4g}, {e.high_s:.4g}] s: the controllers' model of the loop's delay"]
    lines += ["    friction:",
              f"      coulomb: [{t['fc1']:.6g}, {t['fc2']:.6g}]          # N m per joint, Fc of Fc tanh(w / w_s)",
              f"      viscous: [{t['fv1']:.6g}, {t['fv2']:.6g}]          # N m s/rad per joint",
              f"      velocity_scale: [{result.velocity_scale[0]:g}, {result.velocity_scale[1]:g}]"
              "   # rad/s, w_s: held (actuators.friction_velocity_scale)"]
    return "\n".join(lines) + "\n"


def write_overlay(result: Result, path: str | Path, source: str = "") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(overlay_text(result, source))
    return path


def overlay_params(result: Result) -> dict[str, Any]:
    """The overlay's keys as flat params (what load_params gives from the written file)."""
    t = result.theta
    out = {**{PREFIX + n: t[n] for n in NAMES}, "friction.coulomb": [t["fc1"], t["fc2"]],
           "friction.viscous": [t["fv1"], t["fv2"]], "friction.velocity_scale": list(result.velocity_scale)}
    if result.delay is not None:
        out["loop.command_delay_s"] = float(f"{result.delay.delay_s:.4g}")
    return out


def segment_of_run(run: Any, name: str = "") -> Segment:
    """An offline run (uwarm_lab.offline.Run) as the bag would hold it: the torque in effect at t_k is
    the command issued at t_(k-1) (zero before the first), the joint states the measured positions."""
    return Segment(run.t, run.q, np.vstack((np.zeros((1, 2)), run.tau)), name)
