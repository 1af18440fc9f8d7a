"""The one contract every uwarm controller keeps (ADRC, PD-FL, CSMC, PID-FL, PID), no ROS.

    ctrl.reset(q0)                                   # q0: (n,) rad, at rest
    tau = ctrl.update(q, dq, qd, dqd, ddqd[, applied])   # (n,) each -> (n,) N m, saturated, slewed;
                                                     # applied: what the plant says it applied last period
    ctrl.extras()                                    # dict of (n,) arrays: internals to log/publish
    ctrl.reset_bumpless(q, dq, tau_prev, qd, dqd, ddqd)   # take over from another controller
    ctrl.rejected, ctrl.last_rejection               # refused samples (non-finite input)
    tau = ctrl.hold()                                # a period without a measurement: the last command

Bad input: a non-finite q or reference entry (or dq, for a law that needs it) computes no
torque: the last safe command (zero before the first) is returned again, ``rejected`` counts
the event and ``last_rejection`` says which input. The caller (adrc_node) reports it. ADRC
with measured velocity counts a non-finite dq the same way, but computes with its z2 instead.
Misuse raises: ``update`` before ``reset`` (RuntimeError), an input of the wrong shape (ValueError).

Bumpless take-over, default method (laws without an integrator, PD-FL and CSMC): the law
cannot reproduce an arbitrary torque, so the mismatch ``offset_0 = tau_prev - tau_law`` at the
switch is added to the law's output and fades out as a critically damped second-order
blend, ``offset_k = offset_0 (1 + k dt / T) exp(-k dt / T)`` with ``T = bumpless.tau_s``. It
starts with zero slope, so the largest torque step the blend adds is
``|offset_0| dt / (e T)`` (at k dt = T), e times less than a first-order blend's first step.
Called with the switching sample's values and followed by ``update`` with the same values,
the first command equals ``tau_prev`` (within the limits). ADRC overrides it with an
observer initialization (see ``Adrc.reset_bumpless``), the PID laws with an integrator
initialization (``integral_laws.Integrating``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.params import Param

from .sampled import LinearLaw, radius

DEFAULT_BUMPLESS_TAU_S = 0.25  # s: 5 periods at 20 Hz; assumption, long next to one period,
# short next to the reference's ~8 s period, so the blend hides the jump, not the new law.
# Read by every controller (controllers.SHARED); settable while the node runs.
RHO = Param("rho", "float", 1.0, "Eq. 18's inertia factor: tau = rho M(q) U, in every controller", lo=0.0,
            hi=10.0, lo_open=True, read_only=False)
# The controllers' model of the loop's delay: from a state's sampling to its torque at the drives.
COMMAND_DELAY = Param("loop.command_delay_s", "float", 0.015, "the controllers' model of the delay from a "
                      "state's sampling to its torque at the drives (ADRC's ESO and predictor; every "
                      "controller's margins) [s]", lo=0.0, hi=0.5, read_only=False)
BUMPLESS_TAU = Param("bumpless.tau_s", "float", DEFAULT_BUMPLESS_TAU_S, "time constant of the blend when "
                     "PD-FL or CSMC takes over from another controller [s]", lo=0.0, hi=10.0, lo_open=True,
                     read_only=False)
_OFFSET_EPS = 1e-9  # N m: below this the blend has ended


def bumpless_tau(params: Mapping[str, Any]) -> float:
    """``bumpless.tau_s``: blend time constant, s."""
    return BUMPLESS_TAU.read(params)


def check_dt(dt: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0.0):
        raise ConfigError(f"control period dt = {dt!r} is out of range; allowed range (0, inf)")
    return float(dt)


def sampled_pd_limit(kp: float, kd: float, dt: float) -> str | None:
    """Why ``q'' = -kp q - kd q'`` sampled with ZOH at dt is unstable, or None if stable.

    Exact for a double integrator with position and velocity measured at the samples:
    characteristic polynomial ``z^2 - (2 - kd dt - kp dt^2/2) z + (1 - kd dt + kp dt^2/2)``;
    Jury: ``kp > 0``, ``kd dt < 2`` and ``kp dt / 2 < kd``.
    """
    if not kp > 0.0:
        return "kp must be > 0"
    if not kd * dt < 2.0:
        return f"kd dt = {kd * dt:.4g} >= 2 (Jury); need kd < {2.0 / dt:.6g} at dt = {dt:g} s"
    if not kp * dt / 2.0 < kd:
        return f"kp dt / 2 = {kp * dt / 2:.4g} >= kd = {kd:.4g} (Jury); need kp < {2.0 * kd / dt:.6g}"
    return None


def pid_law(kp: float, ki: float, kd: float, dt: float) -> LinearLaw:
    """One joint's sampled PID at zero reference, ``v = kp e + kd e' + I`` with ``e = -q``: the
    integral advances after the command, ``I += ki e dt`` (the controllers' order: the command of
    sample k uses the integral of the errors before k). ``ki = 0`` is the PD of
    ``sampled_pd_limit`` plus the integral's pole at 1."""
    return LinearLaw(np.array([[1.0]]), np.array([[-ki * dt, 0.0]]), np.array([1.0]), np.array([-kp, -kd]))


def sampled_pid_radius(kp: float, ki: float, kd: float, dt: float) -> float:
    """Spectral radius of the PID loop on a double integrator, ZOH: the largest root of its cubic."""
    return radius(pid_law(kp, ki, kd, dt), dt)


@functools.lru_cache(maxsize=1024)  # pure; every PID built checks the same gains on the same plant gains
def sampled_pid_limit(kp: float, ki: float, kd: float, dt: float) -> str | None:
    """Why the PID loop ``pid_law`` is unstable, or None if stable (all three roots
    of its characteristic cubic inside the unit circle). The message says which gain to lower:
    the PD part's Jury limit if that alone fails, else the largest stable ki (bisection, kp and
    kd held; the continuous loop's Routh condition is ``ki < kp kd``)."""
    if not ki > 0.0:
        return "ki must be > 0"
    pd = sampled_pd_limit(kp, kd, dt)
    if pd is not None:
        return pd
    r = sampled_pid_radius(kp, ki, kd, dt)
    if r < 1.0:
        return None
    lo, hi = 0.0, ki
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sampled_pid_radius(kp, mid, kd, dt) < 1.0 else (lo, mid)
    return (f"spectral radius {r:.6g} >= 1 at ki = {ki:.6g}; need ki < {lo:.6g} for kp = {kp:.6g}, "
            f"kd = {kd:.6g} at dt = {dt:g} s")


class BatchRefusedError(RuntimeError):
    """A stacked controller met what only a run alone can answer (a refused sample): step its runs alone."""


@dataclass(frozen=True)
class JointLoop:
    """One joint's law in its linear zone and the plant gains it must hold at (``margins``)."""

    law: LinearLaw
    gains: tuple[float, ...]


class Controller:
    """Input checks, saturation and slew, held command on bad input and the bumpless blend.

    Slew: each command moves at most ``torque_rate_limit * dt`` from the last one (from zero
    after ``reset``), the rig's limit (``arm.torque_rate_limit``). The driver enforces the same
    limit; applying it here keeps the law's own state (ADRC's observer, fed in ``_applied``)
    consistent with the torque the plant really gets.

    Subclasses implement ``_reset(q0)`` and ``_compute(q, dq, qd, dqd, ddqd) -> tau`` (the
    law's torque before saturation), and may hook ``_applied(tau_sat, tau)`` (ADRC feeds
    its observer there) and ``_hold()`` (what to do over a period with a refused sample).
    """

    name = "controller"
    needs_velocity = True  # False: a non-finite dq is handled by the law itself
    # Declared by a law whose arithmetic is elementwise on (B, n) rows too: ``batched.stack`` may then step
    # B alike runs as one. Not inherited: a subclass that changes the arithmetic declares it again.
    BATCHABLE = False
    batch: int | None = None  # B rows per update (a stacked controller), or None: one run, (n,)

    @property
    def batchable(self) -> bool:
        """Whether this controller's own class declares that its law takes rows (``batched.stack``)."""
        return bool(vars(type(self)).get("BATCHABLE", False))

    def _alike_key(self) -> Any:
        """What must be alike between controllers that stack (all of it, unless a law takes a parameter by row)."""
        return self

    def _stack_rows(self, controllers: Sequence[Controller]) -> None:
        """Take ``controllers``' row parameters (those ``_alike_key`` leaves out), one row each."""

    def __init__(self, model: Any, dt: float, n: int = 2, blend_tau_s: float = DEFAULT_BUMPLESS_TAU_S) -> None:
        self.dt = check_dt(dt)
        self.model = model
        self.n = n
        limit = np.broadcast_to(np.asarray(model.torque_limit, dtype=float), (n,)).copy()
        if not np.all(limit > 0.0):
            raise ConfigError(f"model torque_limit = {limit.tolist()} must be positive")
        self.torque_limit = limit
        # The rig's slew limit (arm.torque_rate_limit, enforced again by uwarm_driver): applied
        # here so the torque a law's state sees (ADRC's observer) is the torque the arm gets.
        rate = np.broadcast_to(np.asarray(getattr(model, "torque_rate_limit", np.inf), dtype=float), (n,))
        if not np.all(rate > 0.0):
            raise ConfigError(f"model torque_rate_limit = {rate.tolist()} must be positive")
        self.torque_step = rate * self.dt  # N m per period
        # the saturation's bounds and the slew's step as floats, for update()'s float arithmetic
        self._floor_l, self._limit_l, self._step_l = (-limit).tolist(), limit.tolist(), self.torque_step.tolist()
        self.rejected = 0
        self.last_rejection: str | None = None
        self._tau = np.zeros(n)
        self._offset: np.ndarray | None = None
        self._blend_k = 0
        self._blend_rate = self.dt / blend_tau_s
        self._decay = math.exp(-self._blend_rate)
        self._ready = False  # reset() not called yet: no start state to compute from
        self.command_delay = 0.0  # the loop's delay the controller was configured with (COMMAND_DELAY)

    # ------------------------------------------------------------------ contract
    def reset(self, q0: Any) -> None:
        """Start at q0 at rest: no command applied yet, no blend, rejection count kept."""
        q0 = np.asarray(q0, dtype=float)
        shape = self._shape
        if q0.shape not in ((), shape):
            raise ValueError(f"{self.name}.reset: q0 has shape {q0.shape}, expected {shape}")
        q0 = np.broadcast_to(q0, shape)
        if not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be finite, got {q0.tolist()}")
        self._tau = np.zeros(self.n)
        self._offset = None
        self._reset(q0.copy())
        self._ready = True

    def update(self, q: Any, dq: Any, qd: Any, dqd: Any, ddqd: Any, applied: Any = None) -> np.ndarray:
        """One control period: the saturated torque command [N m], shape (n,).

        ``applied``: the torque the plant reports it applied over the last period (the sim's or
        the drives' JointState effort), or None. A law with an observer (ADRC) takes it as the
        input of that period instead of its own command, so a plant that clamps harder than
        the controller (a stricter driver limit) does not wind the observer up.
        """
        if not self._ready:
            raise RuntimeError(f"{self.name}: update() before reset(q0); call reset(q0) (or reset_bumpless) "
                               "with the arm's position first")
        if applied is not None:
            applied = np.asarray(applied, dtype=float)
            # ndarray methods, not np.all / np.any: a third of the cost, once a period in every sweep's run
            if applied.shape == self._shape and np.isfinite(applied).all():
                self._plant_applied(applied)
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        qd = np.asarray(qd, dtype=float)
        dqd = np.asarray(dqd, dtype=float)
        ddqd = np.asarray(ddqd, dtype=float)
        bad = self._bad_input(q, dq, qd, dqd, ddqd)
        if bad is not None:
            if self.batch is not None:  # a held row among stepped ones: the runs are stepped alone instead
                raise BatchRefusedError(f"{self.name}: {bad}")
            self.rejected += 1
            self.last_rejection = bad
            self._hold()
            return self._tau.copy()
        tau = self._compute(q, dq, qd, dqd, ddqd)
        if self._offset is not None:
            k = self._blend_k
            weight = (1.0 + k * self._blend_rate) * self._decay ** k
            tau = tau + weight * self._offset
            self._blend_k = k + 1
            if weight * float(np.max(np.abs(self._offset))) < _OFFSET_EPS:
                self._offset = None
        # Saturation, then the slew from the last command: on floats, each as np.minimum(np.maximum(x, lo), hi)
        # (x first, so a NaN stays NaN), without six numpy calls on (n,) arrays every period; rows elementwise.
        if self.batch is None:
            bounds = zip(tau.tolist(), self._floor_l, self._limit_l, self._tau.tolist(), self._step_l, strict=True)
            tau_sat = np.array([min(max(min(max(x, lo), hi), p - d), p + d) for x, lo, hi, p, d in bounds])
        else:
            prev = self._tau
            tau_sat = np.minimum(np.maximum(np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit),
                                            prev - self.torque_step), prev + self.torque_step)
        self._applied(tau_sat, tau)
        self._tau = tau_sat
        return tau_sat.copy()

    def hold(self) -> np.ndarray:
        """A period with no new measurement (a repeated state: uwarm_control.repeated_state): the last
        command again, and an observer predicting without correction, as over a refused sample."""
        self._hold()
        return self._tau.copy()

    def _take_over(self, q: Any, dq: Any, tau_prev: Any, qd: Any, dqd: Any,
                   ddqd: Any) -> tuple[tuple[np.ndarray, ...], np.ndarray] | None:
        """A bumpless take-over's start: reset at q, then the inputs as arrays and the old torque
        within the limits; None when there is nothing safe to match (the plain reset stands)."""
        q = np.asarray(q, dtype=float)
        tau_prev = np.asarray(tau_prev, dtype=float)
        self.reset(q)
        args = (q, np.asarray(dq, dtype=float), np.asarray(qd, dtype=float), np.asarray(dqd, dtype=float),
                np.asarray(ddqd, dtype=float))
        if self._bad_input(*args) is not None or not np.all(np.isfinite(tau_prev)):
            return None
        return args, np.minimum(np.maximum(tau_prev, -self.torque_limit), self.torque_limit)

    def reset_bumpless(self, q: Any, dq: Any, tau_prev: Any, qd: Any, dqd: Any, ddqd: Any) -> None:
        """Take over from a controller whose last command was ``tau_prev`` (see module doc)."""
        start = self._take_over(q, dq, tau_prev, qd, dqd, ddqd)
        if start is None:
            return
        args, tau_prev = start
        self._offset = tau_prev - self._peek(*args)
        self._blend_k = 0
        self._tau = tau_prev.copy()  # the held command, should the first sample be refused

    def extras(self) -> dict[str, np.ndarray]:
        """Internal signals of the last update (for /adrc/state-like topics and logs)."""
        return {"tau": self._tau.copy()}

    @property
    def last_command(self) -> np.ndarray:
        return self._tau.copy()

    # ------------------------------------------------------------------ hooks
    @property
    def _shape(self) -> tuple[int, ...]:
        """The shape of a state: (n,), or (B, n) rows for a stacked controller."""
        return (self.n,) if self.batch is None else (self.batch, self.n)

    def _bad_input(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                   ddqd: np.ndarray) -> str | None:
        n = self.n
        shape = (n,)
        if self.batch is not None:  # rows of the runs; the reference is theirs alike, (n,)
            if q.shape != (self.batch, n) or dq.shape != q.shape:
                raise ValueError(f"{self.name}: q, dq have shapes {q.shape}, {dq.shape}, expected {self._shape}")
            if np.isfinite(q).all() and np.isfinite(dq).all() and np.isfinite(qd).all() \
                    and np.isfinite(dqd).all() and np.isfinite(ddqd).all():
                return None
            return "a row's input is not finite"
        if not (q.shape == shape and dq.shape == shape and qd.shape == shape and dqd.shape == shape
                and ddqd.shape == shape):  # (one test in the usual case)
            for name, x in (("q", q), ("dq", dq), ("qd", qd), ("dqd", dqd), ("ddqd", ddqd)):
                if x.shape != shape:  # a caller's bug, not a sensor's: no sample to hold over
                    raise ValueError(f"{self.name}: {name} has shape {x.shape}, expected ({n},)")
        # Every sample of a run passes: one finiteness test of all of them (no numpy call: the per-period
        # Python is what a closed-loop sweep spends its time on). A finite sum means every term is finite;
        # one that is not (a NaN, an infinity, or finite values whose sum overflows) is looked at below.
        total = sum(q.tolist()) + sum(qd.tolist()) + sum(dqd.tolist()) + sum(ddqd.tolist())
        if math.isfinite(total + sum(dq.tolist()) if self.needs_velocity else total):
            return None
        for name, x in (("q", q), ("qd", qd), ("dqd", dqd), ("ddqd", ddqd)) + ((("dq", dq),)
                                                                             if self.needs_velocity else ()):
            if not np.isfinite(x).all():
                return f"{name} = {x.tolist()} is not finite"
        return None

    def _reset(self, q0: np.ndarray) -> None:
        pass

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _peek(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
              ddqd: np.ndarray) -> np.ndarray:
        """The law's torque for these inputs without advancing any state (stateless laws)."""
        return self._compute(q, dq, qd, dqd, ddqd)

    def _applied(self, tau_sat: np.ndarray, tau: np.ndarray) -> None:
        pass

    def _plant_applied(self, tau: np.ndarray) -> None:
        """The plant's report of the last period's torque (laws without an observer ignore it)."""

    def _hold(self) -> None:
        pass

    def linear_joints(self) -> list[JointLoop]:
        """Per joint, the law in its linear zone (``sampled.LinearLaw``) and its nominal plant gains."""
        raise NotImplementedError(f"{self.name}: no linearization")
