"""One joint's sampled-data loop, exactly: a discrete linear controller on a ZOH double integrator
with an input delay. Pure numpy; the stability checks and ``margins`` build on it.

The plant is the decoupled joint every controller here is designed for, ``q'' = g v``: v is the
law's input (a virtual acceleration for the model-based laws, a torque for PID) and ``g`` the
true gain per unit of the assumed one (``rho`` for ``tau = rho M U``; ``1/J`` for PID). v_k,
issued at the sample t_k, reaches the plant ``delay`` seconds later and is held until the next
command arrives (ZOH). With ``delay = m T + d`` (0 <= d < T) the period from t_k to t_k+1 sees
v_(k-m-1) for its first d seconds, then v_(k-m): ``x+ = Phi x + G1 v_(k-m-1) + G0 v_(k-m)``.
``hold_split`` gives both halves; the controllers' delay-aware observer uses the same split.

The controller (``LinearLaw``) is ``xc+ = a xc + b y``, ``v = c xc + d y`` with ``y = (q, q')``
sampled at t_k (a law reading ``y = (q,)`` closes a single integrator, the tests' analytic case).
``closed_loop`` stacks plant, delay line and controller; the loop is stable iff its spectral
radius is below 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def chain_hold(n: int, tau: float, inp: int = 1) -> tuple[FloatArray, FloatArray]:
    """``(e^(N tau), int_0^tau e^(N s) ds e_inp)`` of the n-integrator chain ``x_i' = x_(i+1)`` with
    the input on state ``inp`` (the ESO's chain and the double integrator: the second, x2' = x3 + u):
    the nilpotent series, exactly."""
    e = np.zeros((n, n))
    g = np.zeros(n)
    for i in range(n):
        for j in range(i, n):
            e[i, j] = tau ** (j - i) / math.factorial(j - i)
    for i in range(inp + 1):  # the integral of column inp of e^(N s)
        g[i] = tau ** (inp + 1 - i) / math.factorial(inp + 1 - i)
    return e, g


def hold_split(n: int, dt: float, delay: float, inp: int = 1) -> tuple[int, FloatArray, FloatArray]:
    """``(m, G1, G0)``: over one period, the command issued ``m + 1`` periods ago acts for the first
    ``d = delay - m dt`` seconds (``G1``) and the one issued m periods ago for the rest (``G0``), on
    the n-state chain of ``chain_hold``. ``G0 + G1`` is the undelayed ZOH input matrix."""
    if not (math.isfinite(delay) and delay >= 0.0):
        raise ValueError(f"delay = {delay!r} s must be finite and >= 0")
    m = math.floor(delay / dt + 1e-9)
    d = min(max(delay - m * dt, 0.0), dt)
    e_rest, g0 = chain_hold(n, dt - d, inp)
    _, g_first = chain_hold(n, d, inp)
    return m, e_rest @ g_first, g0


def prediction(n: int, dt: float, delay: float) -> tuple[FloatArray, FloatArray]:
    """``(E, G)`` with ``x(t_k + delay) = E x(t_k) + G h`` for the n-state chain, ``h[i]`` the
    command issued i + 1 periods before t_k (i = 0 .. m): the commands still in flight at t_k.
    The one issued m + 1 periods ago acts first, for ``delay - m dt``, then each younger one for a
    whole period (``hold_split``'s timing)."""
    m, _, _ = hold_split(n, dt, delay)
    d = delay - m * dt
    e_total, _ = chain_hold(n, delay)
    g = np.zeros((n, m + 1))
    t = 0.0
    # history index m acts over [0, d), index i < m over [d + (m - 1 - i) dt, d + (m - i) dt)
    for i, span in [(m, d)] + [(i, dt) for i in range(m - 1, -1, -1)]:
        e_after, _ = chain_hold(n, delay - t - span)
        _, g_span = chain_hold(n, span)
        g[:, i] = e_after @ g_span
        t += span
    return e_total, g


@dataclass(frozen=True)
class LinearLaw:
    """A discrete controller of one joint, from ``y = (q, q')`` to the plant's input v."""

    a: FloatArray  # (nc, nc)
    b: FloatArray  # (nc, 2)
    c: FloatArray  # (nc,)
    d: FloatArray  # (2,)

    @classmethod
    def static(cls, *k: float) -> LinearLaw:
        """``v = k0 q + k1 q' ...`` (no state)."""
        return cls(np.zeros((0, 0)), np.zeros((0, len(k))), np.zeros(0), np.array(k, dtype=float))


def _plant(order: int, dt: float, delay: float) -> tuple[int, FloatArray, FloatArray, FloatArray]:
    """``(m, Phi, G1, G0)`` of the plant ``q^(order) = v`` (the joints: order 2) with its delay."""
    m, g1, g0 = hold_split(order, dt, delay, order - 1)
    return m, chain_hold(order, dt, order - 1)[0], g1, g0


def closed_loop(law: LinearLaw, dt: float, gain: float = 1.0, delay: float = 0.0) -> FloatArray:
    """The closed loop's matrix, state ``(q, q', v_(k-1) .. v_(k-m-1), xc)``; the plant's order is the
    length of ``y`` the law reads (2 for every controller here)."""
    p = law.d.size
    m, phi, g1, g0 = _plant(p, dt, delay)
    g1, g0 = gain * g1, gain * g0
    nc = law.a.shape[0]
    nw = m + 1
    n = p + nw + nc
    a = np.zeros((n, n))
    iw, ic = p, p + nw
    # v_k = c xc + d y
    v = np.zeros(n)
    v[:p] = law.d
    v[ic:] = law.c
    a[:p, :p] = phi
    a[:p, iw + m] += g1  # v_(k-m-1), the oldest in the line
    if m == 0:
        a[:p] += np.outer(g0, v)
    else:
        a[:p, iw + m - 1] += g0
    a[iw] = v  # the line shifts: v_k becomes v_(k-1)
    for i in range(1, nw):
        a[iw + i, iw + i - 1] = 1.0
    a[ic:, :p] = law.b
    a[ic:, ic:] = law.a
    return a


def poles(law: LinearLaw, dt: float, gain: float = 1.0, delay: float = 0.0) -> NDArray[np.complex128]:
    """The eigenvalues of ``closed_loop``."""
    return np.linalg.eigvals(closed_loop(law, dt, gain, delay))


def radius(law: LinearLaw, dt: float, gain: float = 1.0, delay: float = 0.0) -> float:
    """Spectral radius of ``closed_loop``: < 1 is stable."""
    return float(np.max(np.abs(poles(law, dt, gain, delay))))


RINGING_ANGLE = 0.1  # rad of arg z: 0.32 Hz at 20 Hz; below it a mode is a slow return, not an oscillation


def ringing_radius(z: ArrayLike, min_angle: float = RINGING_ANGLE) -> float:
    """The largest |z| among the oscillatory poles ``z`` (|arg z| >= ``min_angle``), 0 if none: how
    slowly the loop's most persistent oscillation dies. A real pole near 1 (an integrator's slow
    return) is not one."""
    zz = np.asarray(z, dtype=complex)
    ringing = np.abs(zz[np.abs(np.angle(zz)) >= min_angle])
    return float(ringing.max()) if ringing.size else 0.0


def plant_response(z: ArrayLike, dt: float, gain: float = 1.0, delay: float = 0.0,
                   order: int = 2) -> NDArray[np.complex128]:
    """``P(z)``: the transfer from v to y = (q, .., q^(order-1)) of the delayed ZOH chain, at each
    z given: shape ``z.shape + (order,)``."""
    m, phi, g1, g0 = _plant(order, dt, delay)
    zz = np.asarray(z, dtype=complex)[..., None]
    inp = gain * (g0 * zz ** (-m) + g1 * zz ** (-m - 1))
    lhs = zz[..., None] * np.eye(order) - phi
    return np.linalg.solve(lhs, inp[..., None])[..., 0]


def loop_response(law: LinearLaw, z: ArrayLike, dt: float, gain: float = 1.0,
                  delay: float = 0.0) -> NDArray[np.complex128]:
    """The return ratio broken at the plant's input, ``L = -K P`` (the loop is ``v = K P v``), at
    each z given."""
    zz = np.asarray(z, dtype=complex)
    p = plant_response(zz, dt, gain, delay, law.d.size)
    k = np.broadcast_to(law.d.astype(complex), p.shape).copy()
    nc = law.a.shape[0]
    if nc:
        lhs = zz[..., None, None] * np.eye(nc) - law.a
        k += np.einsum("i,...ij->...j", law.c, np.linalg.solve(lhs, np.broadcast_to(law.b, (*zz.shape, *law.b.shape))))
    return -np.sum(k * p, axis=-1)


def boundary(stable: Callable[[float], bool], inside: float, outside: float, tol: float) -> float:
    """Bisection between a stable ``inside`` and an unstable ``outside``: the last stable value."""
    for _ in range(200):
        if abs(outside - inside) <= tol:
            break
        mid = 0.5 * (inside + outside)
        inside, outside = (mid, outside) if stable(mid) else (inside, mid)
    return inside
