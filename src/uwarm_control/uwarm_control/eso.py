"""Nonlinear extended state observer (Tang et al. 2023, Eq. 11), stable at any period by design.

Per joint, with ``e = z1 - q``::

    z1' = z2 - b1 fal(e, a1, d)
    z2' = z3 - b2 fal(e, a2, d) + U
    z3' =    - b3 fal(e, a3, d)

With Table 3's b1 = 2000 the observer has a pole near -2000 s^-1: explicit Euler needs
h < 1e-3 s and diverges at the paper's h = 0.01 s and at the 20 Hz experiment's 0.05 s.

Discretization (why this one): between samples q and U are held (ZOH). Over one period the
observer is integrated with ``substeps`` steps of linearly-implicit (backward) Euler in
which each fal is written ``k(e) e`` with the secant gain ``k(e) = fal(e)/e`` frozen at the
sub-step's start. Each sub-step is then one 3x3 linear solve, done in closed form. For frozen
gains this is A-stable (any Hurwitz gains are stable at any step) and L-stable (the stiff
-b1 pole is damped, not reflected into ringing as a trapezoidal rule would). The secant
form is exact at the frozen point (k(e) e = fal(e)), so the observer keeps fal's
nonlinearity rather than a linearization; only the gain's change within a sub-step lags.
Accuracy is first order in dt/substeps: at 20 Hz and 10 sub-steps the steady z3 differs
from a Radau solution of the continuous Eq. 11 by 0.007 rad/s^2 (tests/test_eso.py).

Timing convention: ``step(q_k, U_prev)`` integrates over the period that just ended, with
the measurement taken at its end and the input that was actually applied over it. The
result is the estimate at the sample time of q_k, which the control law then uses: no
one-period observer delay.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from uwarm_core.config import ConfigError

from uwarm_core import kernel as kn

from .sampled import chain_hold, hold_split, prediction

FloatArray = NDArray[np.float64]


def linear_gains(b1: ArrayLike, b2: ArrayLike, b3: ArrayLike, alpha: Sequence[float],
                 delta: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gains of the ESO linearized at e = 0: ``l_i = b_i delta^(alpha_i - 1)``."""
    d = np.asarray(delta, dtype=float)
    return (np.asarray(b1, dtype=float) * d ** (alpha[0] - 1.0),
            np.asarray(b2, dtype=float) * d ** (alpha[1] - 1.0),
            np.asarray(b3, dtype=float) * d ** (alpha[2] - 1.0))


def spectral_radius(l1: float, l2: float, l3: float, dt: float, substeps: int) -> float:
    """Spectral radius of the discrete observer map over one period, linearized at e = 0.

    The error dynamics are ``e' = A e`` with ``A = [[-l1, 1, 0], [-l2, 0, 1], [-l3, 0, 0]]``
    (characteristic polynomial ``s^3 + l1 s^2 + l2 s + l3``); one backward-Euler sub-step
    maps ``e -> (I - hA)^-1 e``, so the period map has radius ``max |1/(1 - h s)|^n``.
    """
    h = dt / substeps
    roots = np.roots([1.0, l1, l2, l3])
    return float(np.max(np.abs(1.0 / (1.0 - h * roots))) ** substeps)


def check_eso(b1: Sequence[float], b2: Sequence[float], b3: Sequence[float],
              alpha: Sequence[float], delta: Sequence[float], dt: float | None = None,
              substeps: int = 1) -> None:
    """Refuse observer gains that are unstable, continuously or at period ``dt``.

    Continuous: the linearization must be Hurwitz; by Routh for a cubic with positive
    coefficients that is ``l1 l2 > l3``. With alpha <= 1 the secant gains at any other e
    only make this margin larger, so e = 0 is the binding case.
    """
    l1, l2, l3 = linear_gains(b1, b2, b3, alpha, delta)
    for j in range(len(l1)):
        if not (l1[j] > 0 and l2[j] > 0 and l3[j] > 0 and l1[j] * l2[j] > l3[j]):
            limit = l1[j] * l2[j] * float(delta[j]) ** (1.0 - alpha[2])
            raise ConfigError(
                f"config keys 'eso.b1', 'eso.b2', 'eso.b3' (joint {j}): ESO linearized at e = 0 "
                f"is not Hurwitz: l1 = b1*delta^(a1-1) = {l1[j]:.6g}, l2 = b2*delta^(a2-1) = "
                f"{l2[j]:.6g}, l3 = b3*delta^(a3-1) = {l3[j]:.6g}; Routh needs l1*l2 > l3 > 0, "
                f"i.e. eso.b3[{j}] < {limit:.6g} for these b1, b2, delta")
        if dt is not None:
            rho = spectral_radius(float(l1[j]), float(l2[j]), float(l3[j]), dt, substeps)
            if not rho < 1.0:
                raise ConfigError(
                    f"config keys 'eso.b1', 'eso.b2', 'eso.b3', 'eso.substeps' (joint {j}): "
                    f"discrete ESO at dt = {dt:g} s with {substeps} sub-step(s) has spectral "
                    f"radius {rho:.6g} >= 1 (l1 = {l1[j]:.6g}, l2 = {l2[j]:.6g}, "
                    f"l3 = {l3[j]:.6g}); lower the gains or raise eso.substeps")


def _state(shape: tuple[int, ...], *values: ArrayLike) -> list[FloatArray]:
    """Observer states (z1, z2, z3) of ``shape``, each broadcast from a scalar or per-joint value."""
    return [np.array(np.broadcast_to(np.asarray(v, dtype=float), shape)) for v in values]


class Eso:
    """Eq. 11 for n joints at once; state ``z1, z2, z3`` of shape (n,)."""

    def __init__(self, b1: ArrayLike, b2: ArrayLike, b3: ArrayLike, alpha: Sequence[float],
                 delta: ArrayLike, dt: float, substeps: int = 1) -> None:
        self.b1 = np.atleast_1d(np.asarray(b1, dtype=float))
        n = self.b1.size
        self.b2 = np.broadcast_to(np.asarray(b2, dtype=float), (n,)).copy()
        self.b3 = np.broadcast_to(np.asarray(b3, dtype=float), (n,)).copy()
        self.delta = np.broadcast_to(np.asarray(delta, dtype=float), (n,)).copy()
        self.alpha = tuple(float(a) for a in alpha)
        if len(self.alpha) != 3 or not all(0.0 < a <= 1.0 for a in self.alpha):
            raise ConfigError(f"config key 'eso.alpha' = {alpha!r} must be 3 numbers in (0, 1]")
        if substeps < 1:
            raise ConfigError(f"config key 'eso.substeps' = {substeps!r} is out of range; "
                              f"allowed range [1, inf)")
        self.dt = float(dt)
        self.substeps = int(substeps)
        check_eso(self.b1, self.b2, self.b3, self.alpha, self.delta, self.dt, self.substeps)
        self._h = self.dt / self.substeps
        # Loop-invariant products, so each sub-step is a handful of (n,) array operations.
        h = self._h
        self._coef = np.array([(h * b1j, h * h * b2j, h ** 3 * b3j, h * b2j, h * b3j, dj) for b1j, b2j, b3j, dj
                               in zip(self.b1.tolist(), self.b2.tolist(), self.b3.tolist(), self.delta.tolist(),
                                      strict=True)])
        self._p = tuple(a - 1.0 for a in self.alpha)  # exponents of the secant gains, all <= 0
        self.z1 = np.zeros(n)
        self.z2 = np.zeros(n)
        self.z3 = np.zeros(n)

    def reset(self, q0: ArrayLike, z2: ArrayLike = 0.0, z3: ArrayLike = 0.0, held: ArrayLike = 0.0) -> None:
        """At q0 (z2, z3). ``held``, the input in flight, is LinearEso's: Eq. 11 takes one input a period."""
        self.z1, self.z2, self.z3 = _state(np.broadcast_shapes(np.shape(q0), self.b1.shape), q0, z2, z3)

    def step(self, q: ArrayLike, U: ArrayLike, in_effect: ArrayLike | None = None
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Integrate over one period with q and U held; returns the new ``(z1, z2, z3)``. ``in_effect``
        (``LinearEso.step``'s): the input the plant reports in effect; with no delay modelled, U itself.

        In error coordinates ``e = z1 - q`` (q constant over the period) one backward-Euler
        sub-step with frozen secant gains ``l_i = b_i k_i`` solves::

            (1 + h l1) e+ - h z2+        = e
             h l2 e+      + z2+ - h z3+  = z2 + h U
             h l3 e+             + z3+   = z3

        whose closed form is below (determinant ``1 + h l1 + h^2 l2 + h^3 l3 > 0``).
        """
        shape = self.z1.shape  # (n,), or rows (B, n) (``batched``)
        # new writable arrays, always: the compiled kernel is specialized on that (uwarm_sim.precompile)
        q = np.array(np.broadcast_to(np.asarray(q, dtype=float), shape)).reshape(-1)
        U = np.array(np.broadcast_to(np.asarray(U if in_effect is None else in_effect, dtype=float), shape)).reshape(-1)
        z1, z2, z3 = (np.array(z, dtype=float).reshape(-1) for z in (self.z1, self.z2, self.z3))
        kn.fal_eso(z1, z2, z3, q, U, self._coef, *self._p, self._h, self.substeps)
        self.z1, self.z2, self.z3 = z1.reshape(shape), z2.reshape(shape), z3.reshape(shape)
        return self.z1, self.z2, self.z3

    def predict(self, U: ArrayLike, in_effect: ArrayLike | None = None) -> None:
        """Open-loop step over one period (no measurement): the chain z1' = z2, z2' = z3 + U.

        Used when a sample is refused (non-finite q): the held input still acts on the plant,
        so the estimate follows it instead of freezing. Exact for the chain with U held.
        ``in_effect``: as ``step``'s.
        """
        h = self.dt
        U = np.broadcast_to(np.asarray(U if in_effect is None else in_effect, dtype=float), self.z1.shape)
        acc = self.z3 + U
        self.z1 = self.z1 + h * self.z2 + 0.5 * h * h * acc
        self.z2 = self.z2 + h * acc


# ----------------------------------------------------------------------------- linear ESO
ORDERS = (3, 4)  # the linear ESO's states: (q, q', f), or (q, q', f, f') with the disturbance's rate


@lru_cache(maxsize=32)
def _leso_plant(dt: float, order: int) -> tuple[FloatArray, FloatArray]:
    # The chain is nilpotent, so its exponential is a finite series, exactly (sampled.chain_hold);
    # scipy.linalg.expm (the tests' check) is not imported here: 0.4 s of a start-up.
    return chain_hold(order, dt)


def leso_plant(dt: float, order: int = 3) -> tuple[FloatArray, FloatArray]:
    """ZOH model of the extended plant ``x = (q, q', f)`` (order 3) or ``(q, q', f, f')`` (order 4):
    ``x+ = Phi x + Gamma U``.

    Continuous ``x' = A x + B U`` with ``A`` the chain of integrators and ``B = e2`` (the last
    state held constant over the period: the ESO's model; order 4 models f as a ramp):
    ``Phi = e^(A dt)`` and ``Gamma = int_0^dt e^(A s) ds B``, computed once per dt.
    """
    phi, gamma = _leso_plant(float(dt), int(order))
    return phi.copy(), gamma.copy()


def leso_gains(omega_o: float, dt: float, order: int = 3) -> FloatArray:
    """Current-estimator gains ``Lc`` placing all the observer's error poles at ``exp(-omega_o dt)``.

    The continuous LESO ``z' = A z + B U + L (q - z1)`` of order 3, ``L = (3 w, 3 w^2, w^3)``, has
    its three error poles at ``-w`` (order 4: ``L = (4 w, 6 w^2, 4 w^3, w^4)``, four). Its discrete
    counterpart here is the current (predictor-corrector) form (Miklosovic & Gao 2005; Herbst 2013,
    Sect. 3): ``z- = Phi z + Gamma U_prev``, ``z = z- + Lc (q_k - z1-)``, whose error map
    ``(I - Lc C) Phi`` gets the ZOH image ``exp(-w dt)`` of each continuous pole (Ackermann
    on the pair (Phi, C Phi)). Stable for every w > 0 at every dt, and ``Lc / dt -> L`` as
    dt -> 0. Order 3 in closed form (Herbst): ``l1 = 1 - b^3, l2 = 3 (1-b)^2 (1+b) / (2 dt),
    l3 = (1-b)^3 / dt^2`` with ``b = exp(-w dt)``; tests check both agree. The error map does
    not depend on how the input is timed, so a delay-aware observer keeps these gains.
    """
    return np.array(_leso_gains(float(omega_o), float(dt), int(order)))


def checked_order(order: int) -> int:
    """``order`` if it is one of ``ORDERS``, else a ConfigError naming the key."""
    if order not in ORDERS:
        raise ConfigError(f"config key 'eso.order' = {order!r}: allowed values {list(ORDERS)}")
    return int(order)


@lru_cache(maxsize=256)
def _leso_gains(omega_o: float, dt: float, order: int) -> tuple[float, ...]:
    # Cached: every run-time gain change rebuilds (and so validates) every hosted controller.
    checked_order(order)
    phi, _ = leso_plant(dt, order)
    h = phi[0]
    rows = [h]
    for _ in range(order - 1):
        rows.append(rows[-1] @ phi)
    beta = math.exp(-omega_o * dt)
    p = np.linalg.matrix_power(phi - beta * np.eye(order), order)
    unit = np.zeros(order)
    unit[-1] = 1.0
    return tuple(float(x) for x in p @ np.linalg.solve(np.vstack(rows), unit))


class LinearEso:
    """Linear ESO by observer bandwidth (Gao 2003), discretized exactly; same API as ``Eso``.

    ``order`` 3 estimates ``(q, q', f)``; 4 adds the disturbance's rate ``f'`` (a generalized
    proportional-integral observer: a ramp in f is followed without lag, where order 3 lags it by
    ``3 f' / omega_o``). ``z3`` is f at the sample either way; ``z4`` is f' (zero at order 3).

    Timing as ``Eso.step``: ``step(q_k, U_prev)`` predicts over the period that just ended
    with the input the plant actually received over it, then corrects with ``q_k`` (no
    one-period observer delay: the estimate is at the sample time of q_k).

    Input delay (``delay`` [s], the controllers' ``loop.command_delay_s``): a command reaches the
    plant that long after it was issued, so over the period that just ended the plant got the
    command of ``m + 1`` periods ago for its first ``delay - m dt`` seconds and the one of m
    periods ago for the rest (``sampled.hold_split``); the prediction uses exactly those (a
    delay-designed ESO, Zhao & Gao 2014). ``ahead()`` is the state ``delay`` after the sample
    from the commands still in flight (``sampled.prediction``): what the next command will act
    on. With ``delay = 0`` both are the plain current-estimator ESO.
    """

    def __init__(self, omega_o: ArrayLike, dt: float, delay: float = 0.0, order: int = 3) -> None:
        self.omega_o = np.atleast_1d(np.asarray(omega_o, dtype=float))
        if not np.all(np.isfinite(self.omega_o) & (self.omega_o > 0.0)):
            raise ConfigError(f"config key 'eso.omega_o' = {self.omega_o.tolist()} is out of range; "
                              f"allowed range (0, inf)")
        self.order = checked_order(order)
        self.dt = float(dt)
        self.delay = float(delay)
        phi, _ = leso_plant(self.dt, self.order)
        self.lag, g1, g0 = hold_split(self.order, self.dt, self.delay)
        e, g = prediction(self.order, self.dt, self.delay)
        # Both joints at once as small matrix products on z (order, n): fewer numpy calls than a
        # Python loop over joints and states.
        self._phi, self._g0, self._g1 = phi, g0[:, None], g1[:, None]
        self._ahead_e, self._ahead_g = e, g  # g[:, i]: the command issued i + 1 periods ago
        self._ahead_e3, self._ahead_g3 = e[:3].copy(), g[:3].copy()  # the rows ahead() returns
        self.gains = np.array([leso_gains(float(w), self.dt, self.order) for w in self.omega_o])  # (n, order)
        self._lc = self.gains.T.copy()  # (order, n)
        n = self.omega_o.size
        self.z = np.zeros((self.order, n))  # z[i]: state i + 1 per joint (z[b, i] of row b)
        # history[i]: the input issued i + 1 periods before the last step's sample, per joint
        self.history: list[list[float]] = [[0.0] * n for _ in range(self.lag + 2)]

    @property
    def _shape(self) -> tuple[int, ...]:
        """A state's shape: (n,), or (B, n) for an observer of rows (z is (..., order, n))."""
        return self.z.shape[:-2] + self.z.shape[-1:]

    @property
    def z1(self) -> FloatArray:
        return self.z[..., 0, :]

    @property
    def z2(self) -> FloatArray:
        return self.z[..., 1, :]

    @property
    def z3(self) -> FloatArray:
        return self.z[..., 2, :]

    @property
    def z4(self) -> FloatArray:
        """The disturbance's rate (order 4; zeros at order 3)."""
        return self.z[..., 3, :] if self.order > 3 else np.zeros_like(self.z[..., 2, :])

    def reset(self, q0: ArrayLike, z2: ArrayLike = 0.0, z3: ArrayLike = 0.0, held: ArrayLike = 0.0) -> None:
        """At q0 (z2, z3; f' = 0); every input in flight is ``held`` (zero: at rest, nothing commanded).
        A q0 of rows (B, n) gives an observer per row (``batched``): z of shape (B, order, n)."""
        shape = np.broadcast_shapes(np.shape(q0), self.omega_o.shape)
        self.z = np.stack(_state(shape, q0, z2, z3, *([0.0] * (self.order - 3))), axis=-2)
        u = np.broadcast_to(np.asarray(held, dtype=float), shape).tolist()
        self.history = [list(u) for _ in range(self.lag + 2)]

    def _predict(self, U: ArrayLike, in_effect: ArrayLike | None = None) -> FloatArray:
        """The prior ``Phi z + G0 u_new + G1 u_old`` (order, n)."""
        u = np.asarray(U, dtype=float)
        if u.shape != self._shape:
            u = np.broadcast_to(u, self._shape)
        self.history = [u.tolist(), *self.history[:-1]]
        if in_effect is not None:
            self.history[self.lag] = np.broadcast_to(np.asarray(in_effect, dtype=float), self._shape).tolist()
        new, old = np.asarray(self.history[self.lag]), np.asarray(self.history[self.lag + 1])
        # [..., None, :]: an input per joint (and row) against the gains' state axis
        return self._phi @ self.z + self._g0 * new[..., None, :] + self._g1 * old[..., None, :]

    def step(self, q: ArrayLike, U: ArrayLike, in_effect: ArrayLike | None = None
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Take U as the input issued at the last sample, predict over the period, correct with q;
        returns ``(z1, z2, z3)``. ``in_effect``: the input the plant reports in effect at this sample, the
        one issued ``lag + 1`` periods before it (the delay's whole periods): it replaces that one's entry."""
        prior = self._predict(U, in_effect)
        self.z = prior + self._lc * (np.asarray(q, dtype=float) - prior[..., 0, :])[..., None, :]
        return self.z1, self.z2, self.z3

    def predict(self, U: ArrayLike, in_effect: ArrayLike | None = None) -> None:
        """Open-loop step (a refused sample): the prediction without correction."""
        self.z = self._predict(U, in_effect)

    def ahead(self, z2: ArrayLike | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, q', f)`` predicted ``delay`` after the last sample, from the estimate (its velocity
        ``z2`` replaced by a measured one where given) and the inputs still in flight."""
        x = self.z
        if z2 is not None:
            x = x.copy()
            x[..., 1, :] = z2
        flight = np.moveaxis(np.array(self.history[: self._ahead_g.shape[1]]), 0, -2)  # (m + 1, n), or rows of it
        p = self._ahead_e3 @ x + self._ahead_g3 @ flight
        return p[..., 0, :], p[..., 1, :], p[..., 2, :]


def leso_continuous_gains(omega_o: float) -> tuple[float, float, float]:
    """The continuous LESO's gains (Gao 2003): all three error poles at ``-omega_o``."""
    return 3.0 * omega_o, 3.0 * omega_o ** 2, omega_o ** 3
