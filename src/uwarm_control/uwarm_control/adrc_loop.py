"""The ADRC's sampled loop per joint, exactly: the law's gains matched to the rate, the loop as a
``sampled.LinearLaw`` (linear ESO + linear law, delay-aware; the paper's ESO and fhan in their
linear zones), and the stability check that refuses unstable gains. No ROS.

What the rate and the delay limit is the loop with a wrong inertia (rho != 1: the plant's input
gain is rho, the observer assumes 1) or a delay other than the one the controller assumes:
``check_linear_loop`` computes the exact sampled closed loop and refuses unstable gains,
naming the keys and the largest stable omega_c and omega_o.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from uwarm_core.config import ConfigError

from .eso import leso_gains, leso_plant
from .sampled import LinearLaw, hold_split, prediction, radius


def linear_law_gains(omega_c: float, dt: float) -> tuple[float, float]:
    """``(kp, kd)`` of the linear law, matched to the rate.

    The continuous design ``kp = w^2, kd = 2 w`` puts the double integrator's two tracking
    poles at ``-w``. Sampled with ZOH at dt the loop's characteristic polynomial is
    ``z^2 - (2 - kd dt - kp dt^2/2) z + (1 - kd dt + kp dt^2/2)``; equating it to
    ``(z - g)^2`` with ``g = exp(-w dt)`` (the poles' ZOH image) gives
    ``kp = (1 - g)^2 / dt^2`` and ``kd = (1 - g)(3 + g) / (2 dt)``: exactly ``w^2, 2 w`` as
    dt -> 0, and stable for every w at every rate (the continuous gains need w dt < 1).
    """
    g = math.exp(-omega_c * dt)
    return (1.0 - g) ** 2 / (dt * dt), (1.0 - g) * (3.0 + g) / (2.0 * dt)


@dataclass(frozen=True)
class ObserverMap:
    """One period of an ESO as a linear map: ``z_k = s_map s + q_map q_k`` on the law's state
    ``s = (z_(k-1) (order), U_(k-1) .. U_(k-lag-2))``, and the prediction ``delay`` ahead,
    ``x = ahead (z1, v, z3, ..) + flight h`` (``sampled.prediction``; identity and zero without one)."""

    s_map: np.ndarray
    q_map: np.ndarray
    lag: int
    ahead: np.ndarray
    flight: np.ndarray

    @property
    def order(self) -> int:
        return self.s_map.shape[0]

    @property
    def states(self) -> int:
        return self.order + self.lag + 2


def leso_map(omega_o: float, dt: float, delay: float = 0.0, order: int = 3) -> ObserverMap:
    """``LinearEso``: predict with the inputs as the plant received them, correct with q_k."""
    phi, _ = leso_plant(dt, order)
    lag, g1, g0 = hold_split(order, dt, delay)
    e, g = prediction(order, dt, delay)
    lc = leso_gains(omega_o, dt, order)
    ns = order + lag + 2
    prior = np.zeros((order, ns))
    prior[:, :order] = phi
    prior[:, order + lag] += g0
    prior[:, order + lag + 1] += g1
    flight = np.zeros((order, ns))
    flight[:, order:order + lag + 1] = g
    c = np.zeros(order)
    c[0] = 1.0
    return ObserverMap((np.eye(order) - np.outer(lc, c)) @ prior, lc, lag, e, flight)


def paper_eso_map(gains: tuple[float, float, float], substeps: int, dt: float) -> ObserverMap:
    """``Eso`` (Eq. 11) at its secant gains for |e| < delta (``eso.linear_gains``), integrated as
    ``Eso.step`` does: backward-Euler sub-steps, q and U held over the period."""
    l1, l2, l3 = gains
    h = dt / substeps
    inv = np.linalg.inv(np.array([[1.0 + h * l1, -h, 0.0], [h * l2, 1.0, -h], [h * l3, 0.0, 1.0]]))
    # one sub-step on (z, q, U): e = z1 - q, (e+, z2+, z3+) = inv ((e, z2, z3) + (0, h U, 0)), z1+ = e+ + q
    step = np.eye(5)
    step[:3, :3] = inv
    step[:3, 3] = -inv[:, 0]
    step[:3, 4] = h * inv[:, 1]
    step[0, 3] += 1.0
    period = np.linalg.matrix_power(step, substeps)[:3]  # z_k from (z_(k-1), q_k, U_(k-1))
    s_map = np.zeros((3, 5))
    s_map[:, :3] = period[:, :3]
    s_map[:, 3] = period[:, 4]
    return ObserverMap(s_map, period[:, 3], 0, np.eye(3), np.zeros((3, 5)))


def observer_law(obs: ObserverMap, kp: float, kd: float, measured_velocity: bool) -> LinearLaw:
    """One joint of ``Adrc`` at zero reference, for a plant input U, exactly as ``Adrc._compute``
    computes: the ESO's step, then ``U = kp (0 - x1) + kd (0 - x2) - f`` on the state ahead (x1, x2,
    f), whose velocity base is the measured one (or z2); the input history shifts."""
    ns, no = obs.states, obs.order
    w = np.zeros(no)
    w[:2] = (-kp, -kd)
    w[2] = -1.0  # the compensation of the disturbance ahead
    base = np.eye(no)
    if measured_velocity:
        base[1, 1] = 0.0
    k = w @ obs.ahead @ base
    out_s = k @ obs.s_map + w @ obs.flight
    out_y = np.array([k @ obs.q_map, float(w @ obs.ahead[:, 1]) if measured_velocity else 0.0])
    a = np.zeros((ns, ns))
    b = np.zeros((ns, 2))
    a[:no] = obs.s_map
    b[:no, 0] = obs.q_map
    a[no] = out_s
    b[no] = out_y
    for i in range(1, obs.lag + 2):
        a[no + i, no + i - 1] = 1.0
    return LinearLaw(a, b, out_s, out_y)


def adrc_linear_law(omega_o: float, omega_c: float, dt: float, measured_velocity: bool = True,
                    delay: float = 0.0, order: int = 3) -> LinearLaw:
    """The linear ESO and law of one joint (``leso_map``, ``linear_law_gains``)."""
    return observer_law(leso_map(omega_o, dt, delay, order), *linear_law_gains(omega_c, dt), measured_velocity)


def linear_loop_radius(omega_o: float, omega_c: float, dt: float, gain: float = 1.0,
                       measured_velocity: bool = True, delay: float = 0.0,
                       plant_delay: float | None = None, order: int = 3) -> float:
    """Spectral radius of the linear ADRC's sampled loop on ``q'' = gain U``, the controller
    assuming ``delay`` and the plant's being ``plant_delay`` (default: the same)."""
    law = adrc_linear_law(omega_o, omega_c, dt, measured_velocity, delay, order)
    return radius(law, dt, gain, delay if plant_delay is None else plant_delay)


def _largest_stable(f: Callable[[float], float], lo: float, hi: float) -> float:
    """Largest x in [lo, hi] with f(x) < 1, by bisection from a stable lo (or lo if none)."""
    if f(hi) < 1.0:
        return hi
    if f(lo) >= 1.0:
        return 0.0
    for _ in range(50):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if f(mid) < 1.0 else (lo, mid)
    return lo


def check_linear_loop(omega_o: tuple[float, ...], omega_c: tuple[float, ...], dt: float, rho: float,
                      measured_velocity: bool, margin: float = 1.0, delay: float = 0.0, order: int = 3) -> None:
    """Refuse linear ESO + linear law gains whose sampled loop is unstable at this rho, on a
    plant with the delay the controller assumes.

    Per joint: spectral radius of the loop below ``margin`` (1 = stable). The message names the
    keys and the largest stable omega_c (omega_o held) and omega_o (omega_c held) at this rate,
    rho and delay.
    """
    def r(wo: float, wc: float) -> float:
        return linear_loop_radius(wo, wc, dt, rho, measured_velocity, delay, order=order)

    for j, (wo, wc) in enumerate(zip(omega_o, omega_c, strict=True)):
        rj = r(wo, wc)
        if rj < margin:
            continue
        wc_max = _largest_stable(lambda w, wo=wo: r(wo, w) / margin, 1e-3, wc)
        wo_max = _largest_stable(lambda w, wc=wc: r(w, wc) / margin, 1e-3, wo)
        raise ConfigError(
            f"config keys 'eso.omega_o', 'law.omega_c', 'rho', 'loop.command_delay_s' (joint {j}): the "
            f"sampled loop at dt = {dt:g} s with rho = {rho:g} and a {1e3 * delay:g} ms command delay is "
            f"unstable (spectral radius {rj:.6g} >= {margin:g}) for eso.omega_o[{j}] = {wo:g}, "
            f"law.omega_c[{j}] = {wc:g}; stable limits at this rate: law.omega_c[{j}] < {wc_max:.4g} "
            f"(this omega_o) or eso.omega_o[{j}] < {wo_max:.4g} (this omega_c)")
