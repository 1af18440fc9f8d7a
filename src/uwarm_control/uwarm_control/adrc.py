"""Decoupled ADRC for the 2-DOF arm (Tang et al. 2023, Sects. 3-4, Eqs. 7, 11, 13-16, 18).

One period of ``Adrc.update`` at sample k (all per joint, numpy arrays of shape (n,)):

1. ESO over the period that just ended, with the new measurement q_k and the virtual input
   U that was actually applied over it (after saturation: no windup). ``eso.kind``:
   ``nonlinear`` is the paper's Eq. 11 (fal; backward-Euler sub-steps, see eso.py),
   ``linear`` the bandwidth-parameterized LESO (Gao 2003) in exact current-estimator form
   (``eso.omega_o``; see ``eso.LinearEso``).
2. Reference: ``td`` mode runs the TD (Eq. 7, exact ZOH discretization) on qd; ``direct``
   mode takes v1 = qd, v2 = dqd from the analytic reference.
3. State error feedback, ``law.kind``: ``fhan`` is the paper's NLSEF (Eqs. 14-15),
   ``u = -fhan(v1 - z1, c (v2 - x2), r1, h1)`` with h1 raised where the sampled loop needs
   it (``AdrcConfig.effective_h1``); ``linear`` is ``u = kp (v1 - z1) + kd (v2 - x2)`` by
   controller bandwidth ``law.omega_c`` (``linear_law_gains``). x2 = z2 (the paper,
   ``nlsef.velocity: eso``) or the measured velocity (``measured``); + feedforward.
4. Compensation (Eq. 13) ``U = u - z3``; static decoupling (Eq. 16, 18)
   ``tau = rho M(q) U``; plus the nominal friction feedforward ``tau_ff`` (below); saturation
   to the actuator limits.

Friction feedforward (``friction.*``, ``uwarm_core.friction.NominalFriction``): ``tau = rho M(q) U
+ tau_ff`` with ``tau_ff = Fc tanh(dqd / w_s) + b dqd`` on the reference velocity. The ESO is
told it. Its input is the total torque applied ``tau_a`` (after saturation and slew, or the
plant's report), and its model holds the feedforward as a known part of the total
disturbance: ``z2' = z3 + (rho M)^-1 tau_a - (rho M)^-1 tau_ff``. Computed as one input, the
ESO steps with ``U_applied = (rho M)^-1 (tau_a - tau_ff)``: the law's part of the torque.
z3 then estimates only what the feedforward leaves over (the friction's error, every other
disturbance), and the law ``U = u - z3`` compensates that alone. Were the ESO fed the whole
``(rho M)^-1 tau_a`` with no knowledge of ``tau_ff``, z3 would learn the friction too, and
``u - z3`` plus ``tau_ff`` would compensate it twice. At zero friction it is the plain ADRC.

Discretization of the linear variant, by design: the observer's error poles and the
nominal tracking poles both sit at the ZOH images ``exp(-w dt)`` of the continuous design's
poles ``-w`` (w = omega_o, omega_c), so each is stable at any rate for the nominal plant.
``adrc_loop`` builds the exact sampled loop and refuses gains it finds unstable.

Command delay (``loop.command_delay_s``, the controllers' model of the time from a state's
sampling to its torque at the drives; linear ESO only): the ESO is fed each input as the plant
received it in time, and the law acts on the state predicted that delay ahead from the commands
still in flight (``LinearEso.ahead``), against the reference extrapolated as far. For a delay the
model knows, the loop's poles are the undelayed design's plus zeros (a predictor, Smith-like);
its margins against a delay it does not know are ``margins``'. Zero: the plain ADRC.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from uwarm_core.friction import NominalFriction

from .adrc_config import ADRC, AdrcConfig
from .adrc_loop import check_linear_loop, leso_map, linear_law_gains, observer_law, paper_eso_map
from .base import COMMAND_DELAY, Controller, JointLoop
from .batched import mass_rows, matvec_rows, solve_rows
from .eso import Eso, LinearEso, linear_gains
from .nonlinear import fhan
from .td import Td

# Of the torque limit: how far a plant's torque report may be from a command it applied. A drive reports in
# per-mille of its rated torque (uwarm_driver.units): within half a step, 3.4 / 2.1 mN m at the rig's; this is
# 28 / 11 mN m. A stricter drive's clip is larger.
REPORT_TOLERANCE = 1e-3


def _within(a: list[float], b: list[float], tol: list[float]) -> bool:
    """Each |a_j - b_j| <= tol_j (on floats: once a period in every sweep's run)."""
    return all(abs(x - y) <= t for x, y, t in zip(a, b, tol, strict=True))


def _a_clip_of(report: list[float], command: list[float], tol: list[float]) -> bool:
    """Whether ``report`` is what a limit makes of ``command``: each joint the command (within ``tol``) or cut
    towards zero (the same sign, or zero, and smaller)."""
    return all(abs(r - c) <= t or (r * c >= 0.0 and abs(r) < abs(c))
               for r, c, t in zip(report, command, tol, strict=True))


def report_is_news(report: list[float], in_effect: list[float] | None, others: Iterable[list[float]],
                   tol: list[float]) -> bool:
    """Whether a plant's torque report says something the observer's own input history does not.

    ``in_effect``: the command the modelled delay says acted at the sample (None: none yet); ``others``: the
    other last commands, read only when needed (once a period in every sweep's run). The report is no news
    if it is ``in_effect`` (within ``tol``: a drive reports quantized), or another of them (the torque in
    effect lagging behind by more than the model, or ahead), unless it is also a clip of ``in_effect``: a
    limit holds a clipped report still while the commands pass through it, so an older command near the
    limit is no evidence of a lag. Zero is always news: a plant that applies nothing (holding, before the
    arming takes) reports it, and an old command of zero (the first, from rest) must not hide that."""
    if in_effect is not None and _within(report, in_effect, tol):
        return False
    if in_effect is not None and _a_clip_of(report, in_effect, tol):
        return True
    return not (any(report) and any(_within(report, c, tol) for c in others))


@dataclass
class AdrcInternals:
    """Values from the last update, shape (n,) each (see uwarm_msgs/AdrcState)."""

    v1: np.ndarray
    v2: np.ndarray
    z1: np.ndarray
    z2: np.ndarray
    z3: np.ndarray
    u: np.ndarray  # state error feedback output (+ feedforward) [rad/s^2]
    U: np.ndarray  # commanded virtual input u - z3 [rad/s^2]
    tau: np.ndarray  # torque after decoupling and saturation [N m]
    error: np.ndarray  # qd - q [rad]
    U_applied: np.ndarray  # virtual input the saturated torque realizes (fed to the ESO)
    tau_applied: np.ndarray  # torque the ESO took as applied over the last period [N m]

    @classmethod
    def zeros(cls, n: int) -> AdrcInternals:
        return cls(*(np.zeros(n) for _ in range(11)))


class Adrc(Controller):
    """ADRC with static decoupling, one ``update`` per control period dt (contract: base.py).

    Over ~200 lines on purpose: the law's steps share the observer's input history (the applied
    torque, a lagging report, the bumpless start's state); the ESO, the TD, the sampled-loop check
    and the paper's preset are modules of their own."""

    name = "adrc"
    needs_velocity = False  # a missing/non-finite dq falls back to the observer's z2
    PARAMS = ADRC

    def __init__(self, config: AdrcConfig, model: Any, dt: float, friction: NominalFriction | None = None,
                 delay: float = 0.0) -> None:
        super().__init__(model, dt, config.n)
        self.config = config
        self.friction = friction or NominalFriction()
        self._ff = np.zeros(config.n)  # the friction feedforward of the last command [N m]
        n = config.n
        self.td = Td(config.td_r, self.dt)
        # The delay model needs the linear ESO and law (its predictor is linear); the paper's ADRC
        # stays the paper's.
        linear = config.eso_kind == "linear" and config.law_kind == "linear"
        self.delay = float(delay) if linear else 0.0
        if config.eso_kind == "linear":
            self.eso: Eso | LinearEso = LinearEso(config.eso_omega_o, self.dt, self.delay, config.eso_order)
        else:
            self.eso = Eso(config.eso_b1, config.eso_b2, config.eso_b3, config.eso_alpha,
                           config.eso_delta, self.dt, config.eso_substeps)
        self.linear_law = config.law_kind == "linear"
        self.measured_velocity = config.nlsef_velocity == "measured"
        if self.linear_law:
            gains = [linear_law_gains(w, self.dt) for w in config.law_omega_c]
            self.kp = np.array([g[0] for g in gains])
            self.kd = np.array([g[1] for g in gains])
            if config.eso_kind == "linear":
                check_linear_loop(config.eso_omega_o, config.law_omega_c, self.dt, config.rho,
                                  self.measured_velocity, delay=self.delay, order=config.eso_order)
        self.r1 = np.asarray(config.nlsef_r1, dtype=float)
        self.c = np.asarray(config.nlsef_c, dtype=float)
        self.h1 = config.effective_h1(self.dt)
        self.direct = config.reference_mode == "direct"
        self.feedforward = config.reference_feedforward
        self.internals = AdrcInternals.zeros(n)
        self._U_applied = np.zeros(n)
        self._tau_fed = np.zeros(n)  # the torque behind _U_applied (published as tau_applied)
        self._fresh = False  # observer initialized at this sample: skip its first step
        self._report_tol = (REPORT_TOLERANCE * self.torque_limit).tolist()  # N m, per joint
        self._reset(np.zeros(n))  # state allocated; update() still needs reset(q0) from where the arm is

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> Self:
        """From adrc_node's flat keys: the ADRC's, the nominal friction and the loop's delay."""
        return cls(AdrcConfig.from_params(params, n), model, dt, NominalFriction.from_params(params, n),
                   COMMAND_DELAY.read(params))

    @property
    def rho(self) -> float:
        """Eq. 18's inertia factor in use (as the baselines' ``rho``)."""
        return self.config.rho

    BATCHABLE = True  # both observers, both laws and the TD take rows

    def _alike_key(self) -> Any:
        return {**vars(self), "config": dataclasses.replace(self.config, rho=1.0)}  # rho: a row per run

    def _stack_rows(self, controllers: Sequence[Controller]) -> None:
        self._rho_rows = np.array([c.rho for c in controllers])[:, None, None]  # type: ignore[attr-defined]

    def _reset(self, q0: np.ndarray) -> None:
        """TD and ESO start at q0 at rest with zero disturbance estimate; no input applied yet."""
        self.td.reset(q0)
        self.eso.reset(q0)
        self._U_applied = np.zeros(self.n)
        self._tau_fed = np.zeros(self.n)
        self._ff = np.zeros(self.n)
        self._sent: list[np.ndarray] = []  # the commands before the last, newest first (a lagging report)
        self._issued: list[tuple[np.ndarray, np.ndarray]] = []  # rho M(q) and feedforward of each command, newest first
        self._in_effect: np.ndarray | None = None  # the report's input, for the ESO's next step (a modelled lag)
        self._M: np.ndarray | None = None  # rho M(q) of the last command computed
        self._fresh = False
        self.internals = AdrcInternals.zeros(self.n)
        self.internals.v1 = q0.copy()
        self.internals.z1 = q0.copy()

    def _law(self, z1: np.ndarray, x2: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
        if self.linear_law:
            return self.kp * (v1 - z1) + self.kd * (v2 - x2)
        return -fhan(v1 - z1, self.c * (v2 - x2), self.r1, self.h1)

    def _reference(self, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray) -> tuple[np.ndarray, ...]:
        if self.direct:
            return qd, dqd, ddqd
        v1, v2 = self.td.step(qd)
        return v1, v2, self.td.accel(qd)  # the TD's own acceleration: consistent with v1, v2

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        """``dq`` is used only with ``nlsef.velocity: measured`` (non-finite entries fall back to
        z2); ``dqd`` and ``ddqd`` only in ``direct`` mode and by the feedforward."""
        if self._fresh:
            self._fresh = False
            z1, z2, z3 = self.eso.z1, self.eso.z2, self.eso.z3
        else:
            z1, z2, z3 = self.eso.step(q, self._U_applied, self._take_in_effect())
        v1, v2, ff = self._reference(qd, dqd, ddqd)
        # A joint without a finite measured velocity (the node passes NaN when the
        # JointState has none) falls back to the observer's estimate; counted as the baselines count it.
        x2 = z2
        if self.measured_velocity:
            finite = np.isfinite(dq)
            if finite.all():
                x2 = dq
            else:
                self.rejected += 1
                self.last_rejection = f"dq = {dq.tolist()} is not finite (z2 used)"
                x2 = np.where(finite, dq, z2)
        u, f = self._virtual(z1, x2, v1, v2, ff, z3)
        U = u - f
        if self.batch is None:
            M = self.config.rho * np.asarray(self.model.mass_matrix(q), dtype=float)
            MU = M @ U
        else:  # a row per run: its own M(q) and rho (``batched``), the products and solves row by row
            M = self._rho_rows * mass_rows(self.model, q)
            MU = matvec_rows(M, U)
        self._M = M
        self.internals = AdrcInternals(v1=np.array(v1), v2=np.array(v2), z1=z1, z2=z2, z3=z3, u=u,
                                       U=U, tau=U, error=qd - q, U_applied=U, tau_applied=self._tau_fed.copy())
        if self.friction.zero:
            return MU
        self._ff = self._feedforward(dqd, ddqd)
        return MU + self._ff

    def _feedforward(self, dqd: np.ndarray, ddqd: np.ndarray) -> np.ndarray:
        """The nominal friction on the reference velocity when the torque acts (``delay`` ahead)."""
        return self.friction.torque(dqd + self.delay * ddqd)

    def _virtual(self, z1: np.ndarray, x2: np.ndarray, v1: np.ndarray, v2: np.ndarray,
                 acc: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The law's u and the disturbance ``f`` it compensates (``U = u - f``): on the state ``delay``
        ahead (``LinearEso.ahead``, from the ESO's present estimate; f there too when the ESO models
        its rate) against the reference extrapolated as far, when a delay is modelled."""
        if self.delay > 0.0:
            d = self.delay
            z1, x2, f = self.eso.ahead(x2)  # type: ignore[union-attr]  (linear ESO: see __init__)
            v1, v2 = v1 + d * v2 + 0.5 * d * d * acc, v2 + d * acc
        u = self._law(z1, x2, v1, v2)
        return (u + acc if self.feedforward else u), f

    def _applied(self, tau_sat: np.ndarray, tau: np.ndarray) -> None:
        # The ESO must see the input the plant really got, or z3 absorbs the clipped part
        # and winds up; without clipping U is exact, so skip the solve. Its input is the law's
        # part of the applied torque, the friction feedforward taken out (module doc).
        s = self.internals
        if self.batch is None:
            U_applied = np.linalg.solve(self._M, tau_sat - self._ff) if (tau_sat != tau).any() else s.U
        else:
            clipped = (tau_sat != tau).any(axis=-1)
            U_applied = np.where(clipped[:, None], solve_rows(self._M, tau_sat - self._ff), s.U) \
                if clipped.any() else s.U
        if self._M is not None:  # read by _plant_applied
            self._sent = [self._tau.copy(), *self._sent][: self.eso_lag + 2]  # self._tau: the command before
            self._issued = [(self._M, self._ff), *self._issued][: self.eso_lag + 1]
        self._U_applied = U_applied
        self._tau_fed = tau_sat.copy()
        s.tau, s.U_applied = tau_sat, U_applied

    @property
    def eso_lag(self) -> int:
        """Whole periods of the modelled delay: the ESO's input history is this + 2 long."""
        return getattr(self.eso, "lag", 0)

    def _plant_applied(self, tau: np.ndarray) -> None:
        # The period's input is what the plant applied, not what was asked, when the report is news
        # (``report_is_news``). Before this controller's first command since a reset there is nothing of its
        # own to correct.
        if self._M is None:
            return
        if self.batch is not None:
            self._plant_applied_rows(tau)
            return
        lag, last = self.eso_lag, self.internals.tau
        in_effect = last if lag == 0 else (self._sent[lag - 1] if len(self._sent) >= lag else None)
        if not report_is_news(tau.tolist(), None if in_effect is None else in_effect.tolist(),
                              (c.tolist() for c in (last, *self._sent)), self._report_tol):
            return
        # Something else was applied (a stricter drive's clip): the torque in effect at the sample, which
        # by the modelled delay is the command issued lag periods before the last (with that command's M
        # and feedforward), in the observer's input history.
        if lag == 0:
            self._U_applied = np.linalg.solve(self._M, tau - self._ff)
        elif len(self._issued) > lag:
            M, ff = self._issued[lag]
            self._in_effect = np.linalg.solve(M, tau - ff)
        else:
            return
        self._tau_fed = tau.copy()

    def _plant_applied_rows(self, tau: np.ndarray) -> None:
        """``_plant_applied`` row by row (``batched``): each row's report judged as its run's alone."""
        lag, shape = self.eso_lag, tau.shape
        last, sent = np.broadcast_to(self.internals.tau, shape), [np.broadcast_to(c, shape) for c in self._sent]
        in_effect = last if lag == 0 else (sent[lag - 1] if len(sent) >= lag else None)  # (n,) zeros before rows
        news = np.array([report_is_news(tau[b].tolist(), None if in_effect is None else in_effect[b].tolist(),
                                        (c[b].tolist() for c in (last, *sent)), self._report_tol)
                         for b in range(len(tau))])
        if not news.any():
            return
        rows = news[:, None]
        if lag == 0:
            self._U_applied = np.where(rows, solve_rows(self._M, tau - self._ff), self._U_applied)
        elif len(self._issued) > lag:
            M, ff = self._issued[lag]
            # rows without news keep the input the observer's history will hold there (the one shifted in)
            kept = np.asarray(self.eso.history[lag - 1])  # type: ignore[union-attr]  (linear ESO when batched)
            self._in_effect = np.where(rows, solve_rows(M, tau - ff), kept)
        else:
            return
        self._tau_fed = np.where(rows, tau, self._tau_fed)

    def _take_in_effect(self) -> np.ndarray | None:
        """The plant's report for the ESO's next step (``_plant_applied``), once."""
        in_effect, self._in_effect = self._in_effect, None
        return in_effect

    def _hold(self) -> None:
        # A refused sample: the plant still gets the held torque over this period, so the
        # observer follows it open loop (prediction without correction) instead of freezing.
        self.eso.predict(self._U_applied, self._take_in_effect())

    def reset_bumpless(self, q: Any, dq: Any, tau_prev: Any, qd: Any, dqd: Any, ddqd: Any) -> None:
        """Take over from a controller whose last command was ``tau_prev``, without a jump.

        Method: the observer starts at the measured state (z1 = q, z2 = dq, or 0 where dq is
        not finite) and its disturbance estimate is chosen so that the law reproduces the old
        torque, ``z3 = u(q, dq, ref) - (rho M(q))^-1 tau_prev``. The next ``update`` (same
        sample, same values) uses this state without an observer step and returns tau_prev
        exactly; from there z3 converges to the true total disturbance at the observer's
        bandwidth, so the torque moves smoothly from the old law to ADRC's.
        """
        start = self._take_over(q, dq, tau_prev, qd, dqd, ddqd)
        if start is None:
            return
        (q, dq, qd, dqd, ddqd), tau_prev = start
        z2 = np.where(np.isfinite(dq), dq, 0.0)
        if self.direct:
            v1, v2, ff = qd, dqd, ddqd
        else:
            self.td.reset(qd, dqd)
            v1, v2, ff = qd, dqd, self.td.accel(qd)
            self.td.reset(qd, dqd)  # the first update steps the TD from here
        x2 = z2 if not self.measured_velocity else np.where(np.isfinite(dq), dq, z2)
        # The old torque less this law's friction feedforward at the sample: the law's part (module doc).
        self._ff = self._feedforward(dqd, ddqd)
        U_prev = np.linalg.solve(self.config.rho * np.asarray(self.model.mass_matrix(q), dtype=float),
                                 tau_prev - self._ff)
        # Every input in flight is the old command. u is affine in z3 through the prediction ahead
        # (x1 += d^2/2 z3, x2 += d z3), so U_prev = u(z3) - z3 is solved for z3 in closed form.
        self.eso.reset(q, z2, 0.0, held=U_prev)
        u0, _ = self._virtual(q, x2, v1, v2, ff, np.zeros(self.n))
        d = self.delay
        slope = 1.0 + (self.kp * d * d / 2.0 + self.kd * d if d > 0.0 else 0.0)
        self.eso.reset(q, z2, (u0 - U_prev) / slope, held=U_prev)
        self._U_applied = U_prev
        self._tau_fed = tau_prev.copy()
        self._tau = tau_prev.copy()
        self._fresh = True

    def linear_joints(self) -> list[JointLoop]:
        c = self.config
        if c.eso_kind == "linear":
            maps = [leso_map(w, self.dt, self.delay, c.eso_order) for w in c.eso_omega_o]
        else:
            ls = linear_gains(c.eso_b1, c.eso_b2, c.eso_b3, c.eso_alpha, c.eso_delta)
            maps = [paper_eso_map((float(ls[0][j]), float(ls[1][j]), float(ls[2][j])), c.eso_substeps, self.dt)
                    for j in range(self.n)]
        if self.linear_law:
            pd = list(zip(self.kp.tolist(), self.kd.tolist(), strict=True))
        else:  # fhan's linear zone: kp = 1/h1^2, kd = 2 c/h1 (AdrcConfig.effective_h1)
            pd = [(1.0 / h ** 2, 2.0 * cj / h) for h, cj in zip(self.h1.tolist(), self.c.tolist(), strict=True)]
        return [JointLoop(observer_law(m, kp, kd, self.measured_velocity), (c.rho,))
                for m, (kp, kd) in zip(maps, pd, strict=True)]

    def extras(self) -> dict[str, np.ndarray]:
        s = self.internals
        return {"v1": s.v1, "v2": s.v2, "z1": s.z1, "z2": s.z2, "z3": s.z3, "u": s.u, "U": s.U,
                "tau": s.tau, "error": s.error, "U_applied": s.U_applied,
                "tau_applied": s.tau_applied, "tau_ff": self._ff.copy()}
