"""The baselines on the nominal model without integral action, and what every baseline shares.

``ModelBased``: ``tau = rho M(q) v + bias(q, dq) + tau_ff(dqd)`` from the nominal ArmModel and the
nominal friction (uwarm_control.controllers' module doc: the friction feedforward); ``PdFl``
(``pd_fl``) and ``Csmc`` (``csmc``) choose ``v``. The laws with an integral of the error build on
``ModelBased`` in uwarm_control.integral_laws. Built by name through ``make_controller``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.friction import NominalFriction
from uwarm_core.params import Param, ParamGroup

from .base import RHO, Controller, JointLoop, bumpless_tau, sampled_pd_limit
from .batched import mass_rows, matvec_rows
from .sampled import LinearLaw

GAIN_MAX = 1e6


def gain_param(key: str, default: tuple[float, ...], text: str) -> Param:
    """A baseline's per-joint gain in (0, 1e6]; settable while the node runs."""
    return Param(key, "floats", default, text, lo=0.0, hi=GAIN_MAX, lo_open=True, n=2, read_only=False)


def read_gains(params: Mapping[str, Any], group: ParamGroup, key: str, n: int) -> np.ndarray:
    """A per-joint gain of ``group`` from flat parameters, as an array of ``n``."""
    return np.array(group[key].read(params, n=n))


class ModelBased(Controller):
    """Shared by the baselines: ``tau = rho M(q) v + bias(q, dq) + tau_ff(dqd)`` from the nominal
    ArmModel and the nominal friction (``tau_ff``: uwarm_control.controllers' module doc)."""

    def __init__(self, model: Any, dt: float, rho: float, n: int, blend_tau_s: float,
                 friction: NominalFriction | None = None) -> None:
        super().__init__(model, dt, n, blend_tau_s)
        self.rho = rho
        self.friction = friction or NominalFriction()
        self.internals: dict[str, np.ndarray] = {}

    def _friction_ff(self, dqd: np.ndarray) -> np.ndarray:
        """The nominal friction along the reference [N m] (zeros without a friction model)."""
        return self.friction.torque(dqd)

    # Stacked (``batched``; each law declares BATCHABLE), rho is a row per run: every run's own Eq. 18 factor, (B, 1)
    def _alike_key(self) -> Any:
        return {k: v for k, v in vars(self).items() if k != "rho"}

    def _stack_rows(self, controllers: Sequence[Controller]) -> None:
        self._rho_rows = np.array([c.rho for c in controllers])[:, None]  # type: ignore[attr-defined]

    def _mass(self, q: np.ndarray) -> np.ndarray:
        """rho M(q): (n, n), or a matrix per row (B, n, n)."""
        if self.batch is None:
            return self.rho * np.asarray(self.model.mass_matrix(q), dtype=float)
        return self._rho_rows[..., None] * mass_rows(self.model, q)

    def _torque(self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, dqd: np.ndarray) -> np.ndarray:
        # ArmModel.inverse_dynamics is M v + bias; rho scales only M (Eq. 18), so use its parts.
        if self.batch is None:
            tau = self.rho * (self.model.mass_matrix(q) @ v) + self.model.bias(q, dq)
        else:  # row by row: each run's M(q) v (one stacked product) and bias
            tau = self._rho_rows * matvec_rows(mass_rows(self.model, q), v) + np.array(
                [self.model.bias(qb, dqb) for qb, dqb in zip(q, dq, strict=True)])
        if not self.friction.zero:
            ff = self._friction_ff(dqd)
            self.internals["tau_ff"] = ff
            tau = tau + ff
        return tau

    def _check_sampled(self, kp: np.ndarray, kd: np.ndarray, keys: str, hint: str) -> None:
        """The linear (zone of the) law sampled at dt on the exactly linearized plant
        ``q'' = rho v``, for the configured rho: refuse if unstable."""
        for j in range(self.n):
            why = sampled_pd_limit(self.rho * kp[j], self.rho * kd[j], self.dt)
            if why is not None:
                raise ConfigError(f"config keys {keys} (joint {j}): unstable at dt = {self.dt:g} s with "
                                  f"rho = {self.rho:g}: {why} (loop gains include rho; {hint})")

    def extras(self) -> dict[str, np.ndarray]:
        return {**self.internals, "tau": self._tau.copy()}


class PdFl(ModelBased):
    """Feedback-linearized PD: ``tau = rho M(q) (ddqd + Kd e' + Kp e) + C q' + D q' + G``.

    e = qd - q, e' = dqd - dq (measured velocity). Keys ``pd_fl.kp`` [1/s^2], ``pd_fl.kd``
    [1/s] per joint. On the exact model the loop is ``e'' + Kd e' + Kp e = 0``; sampled at dt
    it needs ``kd dt < 2`` and ``kp dt / 2 < kd`` (times rho), checked at construction.
    """

    name = "pd_fl"
    BATCHABLE = True  # elementwise on its state; M(q) and the bias row by row (ModelBased)
    DEFAULT_KP = (100.0, 100.0)  # assumption: 10 rad/s, critically damped; tuned values in the file
    DEFAULT_KD = (20.0, 20.0)
    PARAMS = ParamGroup("PD-FL (uwarm_control.model_based.PdFl)", (
        gain_param("pd_fl.kp", DEFAULT_KP, "position gain per joint [1/s^2]"),
        gain_param("pd_fl.kd", DEFAULT_KD, "velocity gain per joint [1/s]"),
    ), "PD-FL", ("pd_fl.",))
    KEYS = PARAMS.names

    def __init__(self, model: Any, dt: float, kp: Any, kd: Any, rho: float = 1.0, n: int = 2,
                 blend_tau_s: float = 0.25, friction: NominalFriction | None = None) -> None:
        super().__init__(model, dt, rho, n, blend_tau_s, friction)
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (n,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (n,)).copy()
        self._check_sampled(self.kp, self.kd, "'pd_fl.kp', 'pd_fl.kd'", "lower pd_fl.kd or pd_fl.kp")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> PdFl:
        g = cls.PARAMS
        g.check_known(params)
        return cls(model, dt, read_gains(params, g, "pd_fl.kp", n), read_gains(params, g, "pd_fl.kd", n),
                   RHO.read(params), n, bumpless_tau(params), NominalFriction.from_params(params, n))

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        e = qd - q
        de = dqd - dq
        v = ddqd + self.kd * de + self.kp * e
        self.internals = {"error": e, "derror": de, "v": v}
        return self._torque(q, dq, v, dqd)

    def linear_joints(self) -> list[JointLoop]:
        return [JointLoop(LinearLaw.static(-kp, -kd), (self.rho,)) for kp, kd in zip(self.kp, self.kd, strict=True)]


SWITCHING = ("sat", "tanh")


class Csmc(ModelBased):
    """Continuous sliding-mode control on the nominal model (boundary layer).

    ``s = e' + lambda e`` (e = qd - q); ``tau = rho M(q) (ddqd + lambda e' + k psi(s / phi))
    + C q' + D q' + G`` with ``psi = sat`` (linear inside the layer |s| < phi) or ``tanh``.
    The model-based part is the equivalent control that keeps s' = 0 on the nominal plant;
    k [rad/s^2] is the switching gain that must exceed the unmodelled acceleration, phi
    [rad/s] the layer that makes it continuous (no chattering). Keys ``csmc.lambda`` [1/s],
    ``csmc.k``, ``csmc.phi`` per joint, ``csmc.switching``. Inside the layer it is a PD with
    ``kd = lambda + k/phi``, ``kp = lambda k/phi``: checked at the rate like PD-FL.
    """

    name = "csmc"
    BATCHABLE = True  # elementwise on its state; M(q) and the bias row by row (ModelBased)
    DEFAULT_LAMBDA = (5.0, 5.0)  # assumptions; tuned values in config/csmc.yaml
    DEFAULT_K = (5.0, 5.0)
    DEFAULT_PHI = (0.5, 0.5)
    PARAMS = ParamGroup("CSMC (uwarm_control.model_based.Csmc)", (
        gain_param("csmc.lambda", DEFAULT_LAMBDA, "sliding surface slope per joint [1/s]"),
        gain_param("csmc.k", DEFAULT_K, "switching gain per joint [rad/s^2]"),
        gain_param("csmc.phi", DEFAULT_PHI, "boundary layer per joint [rad/s]"),
        Param("csmc.switching", "str", "sat", "psi: sat (linear inside the layer) or tanh", choices=SWITCHING,
              read_only=False),
    ), "CSMC", ("csmc.",))
    KEYS = PARAMS.names

    def __init__(self, model: Any, dt: float, lam: Any, k: Any, phi: Any, switching: str = "sat",
                 rho: float = 1.0, n: int = 2, blend_tau_s: float = 0.25,
                 friction: NominalFriction | None = None) -> None:
        super().__init__(model, dt, rho, n, blend_tau_s, friction)
        self.lam = np.broadcast_to(np.asarray(lam, dtype=float), (n,)).copy()
        self.k = np.broadcast_to(np.asarray(k, dtype=float), (n,)).copy()
        self.phi = np.broadcast_to(np.asarray(phi, dtype=float), (n,)).copy()
        if switching not in SWITCHING:
            raise ConfigError(f"config key 'csmc.switching' = {switching!r} is invalid; allowed: one of "
                              f"{list(SWITCHING)}")
        self.tanh = switching == "tanh"
        slope = self.k / self.phi
        self._check_sampled(self.lam * slope, self.lam + slope, "'csmc.lambda', 'csmc.k', 'csmc.phi'",
                            "inside the layer kd = lambda + k/phi and kp = lambda k/phi: lower k/phi or lambda")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> Csmc:
        g = cls.PARAMS
        g.check_known(params)
        return cls(model, dt, read_gains(params, g, "csmc.lambda", n), read_gains(params, g, "csmc.k", n),
                   read_gains(params, g, "csmc.phi", n), g["csmc.switching"].read(params), RHO.read(params), n,
                   bumpless_tau(params), NominalFriction.from_params(params, n))

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        e = qd - q
        de = dqd - dq
        s = de + self.lam * e
        x = s / self.phi
        psi = np.tanh(x) if self.tanh else np.clip(x, -1.0, 1.0)
        v = ddqd + self.lam * de + self.k * psi
        self.internals = {"error": e, "derror": de, "s": s, "v": v}
        return self._torque(q, dq, v, dqd)

    def linear_joints(self) -> list[JointLoop]:
        # inside the boundary layer: kd = lambda + k/phi, kp = lambda k/phi
        slope = self.k / self.phi
        return [JointLoop(LinearLaw.static(-lam * sl, -(lam + sl)), (self.rho,))
                for lam, sl in zip(self.lam, slope, strict=True)]
