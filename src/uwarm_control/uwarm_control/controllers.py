"""Every uwarm controller behind one contract (base.py), built by name, no ROS; the baselines' laws.

    from uwarm_control.controllers import make_controller
    ctrl = make_controller("adrc", dt=0.05)   # or "pd_fl", "csmc", "adrc_paper": the project's files
    ctrl.reset(q0)
    tau = ctrl.update(q, dq, qd, dqd, ddqd)

From a plain shell: ``source scripts/env.sh`` (after ``make setup``) puts the packages on
sys.path through the colcon overlay; or add ``src/uwarm_core`` and ``src/uwarm_control`` to
PYTHONPATH.

Names: ``uwarm_control.registry.names()``. The six built-ins (uwarm_control.builtin_laws) are
``adrc`` (config/adrc.yaml's tuned linear ADRC), ``adrc_paper`` (the paper's Table 3,
uwarm_control.adrc_paper), and the baselines here: ``pd_fl`` (``PdFl``), ``csmc`` (``Csmc``),
``pid_fl`` (``PidFl``) and ``pid`` (``Pid``, the industrial default), each with its file
config/NAME.yaml; other packages add theirs (docs/adding_a_controller.md).

The nominal model is the arm of the config (``arm.*`` / ``water.*`` keys, config/arm.yaml's
``/**`` section, ``ArmParams.from_params``), or an identified overlay's (``identified.*`` keys,
``uwarm_core.identified.nominal_model``, docs/commissioning.md); ``rho`` (Eq. 18) scales its inertia matrix in
every controller that uses it: ``tau = rho M(q) v + ...``. The saturation is the model's
torque limit for all.

Friction feedforward: every controller adds the nominal friction on the reference velocity,
``tau_ff = Fc tanh(dqd / w_s) + b dqd`` (``friction.*`` keys, config/arm.yaml;
``uwarm_core.model.NominalFriction``), to its torque before the contract's limits. Zero (the
default) adds nothing. ADRC's observer is told it: see ``Adrc``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError, control_rate_hz, load_params, period_s
from uwarm_core.identified import IDENTIFIED, nominal_model
from uwarm_core.model import ARM, FRICTION, NominalFriction
from uwarm_core.params import RATE, Param, ParamGroup
from uwarm_core.paths import config_dir

from . import registry
from .base import (
    BUMPLESS_TAU,
    COMMAND_DELAY,
    RHO,
    Controller,
    JointLoop,
    bumpless_tau,
    pid_law,
    sampled_pd_limit,
    sampled_pid_limit,
)
from .descriptor import ControllerDescriptor
from .sampled import LinearLaw

SHARED = ParamGroup("every controller (uwarm_control.base)", (RHO, RATE, BUMPLESS_TAU, COMMAND_DELAY))
SHARED_KEYS = SHARED.names
NODE = "adrc_node"  # adrc_node hosts every controller: the files' section
_GAIN_MAX = 1e6


def _gain(key: str, default: tuple[float, ...], text: str) -> Param:
    """A baseline's per-joint gain in (0, 1e6]; settable while the node runs."""
    return Param(key, "floats", default, text, lo=0.0, hi=_GAIN_MAX, lo_open=True, n=2, read_only=False)


def controller_groups() -> tuple[ParamGroup, ...]:
    """What make_controller reads: the shared keys, every registered law's own (each group once), the
    nominal friction and arm (adrc_node hosts them all)."""
    laws = dict.fromkeys(d.params for d in registry.descriptors())
    return (SHARED, *laws, FRICTION, ARM, IDENTIFIED)


def known_keys() -> frozenset[str]:
    """Every key the controllers read, but the nominal arm's (``arm.*``, ``water.*``: config/arm.yaml)."""
    return frozenset(name for group in controller_groups() if group is not ARM for name in group.names)


def _gains(params: Mapping[str, Any], group: ParamGroup, key: str, n: int) -> np.ndarray:
    return np.array(group[key].read(params, n=n))


class _ModelBased(Controller):
    """Shared by the baselines: ``tau = rho M(q) v + bias(q, dq) + tau_ff(dqd)`` from the nominal
    ArmModel and the nominal friction (``tau_ff``: module doc)."""

    def __init__(self, model: Any, dt: float, rho: float, n: int, blend_tau_s: float,
                 friction: NominalFriction | None = None) -> None:
        super().__init__(model, dt, n, blend_tau_s)
        self.rho = rho
        self.friction = friction or NominalFriction()
        self.internals: dict[str, np.ndarray] = {}

    def _friction_ff(self, dqd: np.ndarray) -> np.ndarray:
        """The nominal friction along the reference [N m] (zeros without a friction model)."""
        return self.friction.torque(dqd)

    def _torque(self, q: np.ndarray, dq: np.ndarray, v: np.ndarray, dqd: np.ndarray) -> np.ndarray:
        # ArmModel.inverse_dynamics is M v + bias; rho scales only M (Eq. 18), so use its parts.
        tau = self.rho * (self.model.mass_matrix(q) @ v) + self.model.bias(q, dq)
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


class PdFl(_ModelBased):
    """Feedback-linearized PD: ``tau = rho M(q) (ddqd + Kd e' + Kp e) + C q' + D q' + G``.

    e = qd - q, e' = dqd - dq (measured velocity). Keys ``pd_fl.kp`` [1/s^2], ``pd_fl.kd``
    [1/s] per joint. On the exact model the loop is ``e'' + Kd e' + Kp e = 0``; sampled at dt
    it needs ``kd dt < 2`` and ``kp dt / 2 < kd`` (times rho), checked at construction.
    """

    name = "pd_fl"
    DEFAULT_KP = (100.0, 100.0)  # assumption: 10 rad/s, critically damped; tuned values in the file
    DEFAULT_KD = (20.0, 20.0)
    PARAMS = ParamGroup("PD-FL (uwarm_control.controllers.PdFl)", (
        _gain("pd_fl.kp", DEFAULT_KP, "position gain per joint [1/s^2]"),
        _gain("pd_fl.kd", DEFAULT_KD, "velocity gain per joint [1/s]"),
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
        return cls(model, dt, _gains(params, g, "pd_fl.kp", n), _gains(params, g, "pd_fl.kd", n), RHO.read(params),
                   n, bumpless_tau(params), NominalFriction.from_params(params, n))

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


class Csmc(_ModelBased):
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
    DEFAULT_LAMBDA = (5.0, 5.0)  # assumptions; tuned values in config/csmc.yaml
    DEFAULT_K = (5.0, 5.0)
    DEFAULT_PHI = (0.5, 0.5)
    PARAMS = ParamGroup("CSMC (uwarm_control.controllers.Csmc)", (
        _gain("csmc.lambda", DEFAULT_LAMBDA, "sliding surface slope per joint [1/s]"),
        _gain("csmc.k", DEFAULT_K, "switching gain per joint [rad/s^2]"),
        _gain("csmc.phi", DEFAULT_PHI, "boundary layer per joint [rad/s]"),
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
        return cls(model, dt, _gains(params, g, "csmc.lambda", n), _gains(params, g, "csmc.k", n),
                   _gains(params, g, "csmc.phi", n), g["csmc.switching"].read(params), RHO.read(params), n,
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


class _Integrating(_ModelBased):
    """A law with an integral of the error, ``I`` (per joint), kept within the contract's limits.

    The integral advances after each command, ``I += ki e dt`` (the command of sample k uses the
    errors before k, as ``base.pid_law`` models), by **conditional integration**
    against the limits the contract applies (``Controller.update``: saturation at
    ``torque_limit``, then the slew ``torque_rate_limit``): where a joint's command was clipped
    by either, its integral only moves if the move unwinds the clip (``ki e`` opposite to the
    excess ``tau - tau_sat``). So a saturated joint's integral stops growing and holds the value
    it had when the limit was reached, not the error accumulated while the arm could not follow:
    no overshoot on release (tests/test_controllers.py). It is control_toolbox's
    ``conditional_integration`` (ros2_control's PID), with no extra gain to tune. The excess is
    measured in the integral's own units: torque for PID; for PID-FL, whose integral is an
    acceleration entering through ``rho M(q)``, the virtual input the clip took away,
    ``(rho M)^-1 (tau - tau_sat)`` (a clip on one joint can then stop both integrals: through M
    the other joint's integral would push the clipped torque further too).

    ``reset``: integral zero. ``reset_bumpless``: the integral is set so that the law reproduces
    the old controller's last torque at the switching sample, exactly (the standard bumpless
    transfer of a PID, like ADRC's observer initialization): no blend, and the integral then
    holds the old controller's disturbance compensation, which is what it is for.
    """

    ki: np.ndarray

    def _reset(self, q0: np.ndarray) -> None:
        self.integral = np.zeros(self.n)
        self._step = np.zeros(self.n)

    def _law(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
             integral: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _integral_for(self, tau: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                      ddqd: np.ndarray) -> np.ndarray:
        """The integral with which ``_law`` gives ``tau`` at this sample."""
        raise NotImplementedError

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        tau = self._law(q, dq, qd, dqd, ddqd, self.integral)
        self._step = self.ki * (qd - q) * self.dt
        return tau

    def _peek(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
              ddqd: np.ndarray) -> np.ndarray:
        return self._law(q, dq, qd, dqd, ddqd, self.integral)

    def _excess(self, tau_sat: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """What the limits cut off, in the integral's own units (torque by default)."""
        return tau - tau_sat

    def _applied(self, tau_sat: np.ndarray, tau: np.ndarray) -> None:
        excess = self._excess(tau_sat, tau) if (tau_sat != tau).any() else np.zeros(self.n)
        free = (excess == 0.0) | (self._step * excess < 0.0)
        self.integral = self.integral + np.where(free, self._step, 0.0)
        self.internals["integral"] = self.integral.copy()
        self.internals["integrating"] = free.astype(float)

    def reset_bumpless(self, q: Any, dq: Any, tau_prev: Any, qd: Any, dqd: Any, ddqd: Any) -> None:
        """Take over from a controller whose last command was ``tau_prev``: the integral matched."""
        start = self._take_over(q, dq, tau_prev, qd, dqd, ddqd)
        if start is None:
            return
        args, tau_prev = start
        self.integral = self._integral_for(tau_prev, *args)
        self._tau = tau_prev.copy()  # the slew goes on from the old command


def _check_pid(kp: np.ndarray, ki: np.ndarray, kd: np.ndarray, gains: Sequence[Sequence[float]], dt: float,
               keys: str, what: str) -> None:
    """Refuse PID gains whose sampled loop (``base.sampled_pid_limit``) is unstable at any of the
    plant gains ``gains[j]`` of joint j (the loop's gain per unit of the law's gains)."""
    for j in range(len(kp)):
        for g in gains[j]:
            why = sampled_pid_limit(g * kp[j], g * ki[j], g * kd[j], dt)
            if why is not None:
                raise ConfigError(f"config keys {keys} (joint {j}): unstable at dt = {dt:g} s with {what} "
                                  f"{g:.4g}: {why} (loop gains include it; lower the gain named)")


class PidFl(_Integrating):
    """Computed torque with integral action: ``tau = rho M(q) (ddqd + Kd e' + Kp e + Ki int e)
    + C q' + D q' + G + tau_ff``, anti-windup by conditional integration (``_Integrating``).

    e = qd - q, e' = dqd - dq (measured velocity). Keys ``pid_fl.kp`` [1/s^2], ``pid_fl.ki``
    [1/s^3], ``pid_fl.kd`` [1/s] per joint. On the exact model the error obeys
    ``e''' + Kd e'' + Kp e' + Ki e = 0`` (differentiated once), so a constant disturbance is
    rejected, where PD-FL leaves it as an offset. Sampled at dt with ZOH on the plant
    ``q'' = rho v``, all three roots of the loop's cubic must lie inside the unit circle
    (``base.sampled_pid_limit``); checked at construction for the configured rho, naming the keys.
    """

    name = "pid_fl"
    # assumption: poles (s + 2)(s + 10)^2, PD-FL's 10 rad/s plus a slower integral; tuned values in the file
    DEFAULT_KP = (140.0, 140.0)
    DEFAULT_KI = (200.0, 200.0)
    DEFAULT_KD = (22.0, 22.0)
    PARAMS = ParamGroup("PID-FL (uwarm_control.controllers.PidFl)", (
        _gain("pid_fl.kp", DEFAULT_KP, "position gain per joint [1/s^2]"),
        _gain("pid_fl.ki", DEFAULT_KI, "integral gain per joint [1/s^3]"),
        _gain("pid_fl.kd", DEFAULT_KD, "velocity gain per joint [1/s]"),
    ), "PID-FL", ("pid_fl.",))
    KEYS = PARAMS.names

    def __init__(self, model: Any, dt: float, kp: Any, ki: Any, kd: Any, rho: float = 1.0, n: int = 2,
                 blend_tau_s: float = 0.25, friction: NominalFriction | None = None) -> None:
        super().__init__(model, dt, rho, n, blend_tau_s, friction)
        self.kp, self.ki, self.kd = (np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy() for x in (kp, ki, kd))
        _check_pid(self.kp, self.ki, self.kd, [(rho,)] * n, self.dt, "'pid_fl.kp', 'pid_fl.ki', 'pid_fl.kd'",
                   "rho =")
        self._reset(np.zeros(n))

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> PidFl:
        g = cls.PARAMS
        g.check_known(params)
        return cls(model, dt, *(_gains(params, g, f"pid_fl.{k}", n) for k in ("kp", "ki", "kd")), RHO.read(params),
                   n, bumpless_tau(params), NominalFriction.from_params(params, n))

    def _law(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
             integral: np.ndarray) -> np.ndarray:
        e = qd - q
        de = dqd - dq
        v = ddqd + self.kd * de + self.kp * e + integral
        self.internals = {"error": e, "derror": de, "v": v}
        return self._torque(q, dq, v, dqd)

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        self._M = self.rho * np.asarray(self.model.mass_matrix(q), dtype=float)
        return super()._compute(q, dq, qd, dqd, ddqd)

    def _excess(self, tau_sat: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self._M, tau - tau_sat)

    def linear_joints(self) -> list[JointLoop]:
        return [JointLoop(pid_law(kp, ki, kd, self.dt), (self.rho,))
                for kp, ki, kd in zip(self.kp, self.ki, self.kd, strict=True)]

    def _integral_for(self, tau: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                      ddqd: np.ndarray) -> np.ndarray:
        rest = tau - self.model.bias(q, dq) - self._friction_ff(dqd)
        v = np.linalg.solve(self.rho * np.asarray(self.model.mass_matrix(q), dtype=float), rest)
        return v - (ddqd + self.kd * (dqd - dq) + self.kp * (qd - q))


def joint_inertia_range(model: Any, n: int = 2, samples: int = 73) -> list[tuple[float, float]]:
    """Per joint, the smallest and largest inertia a torque on it meets, over q2 in [-pi, pi]:
    ``1 / (M^-1)_jj`` (the other joint free) to ``M_jj`` (the other joint held). M depends on
    q2 alone (model.py)."""
    lo, hi = [math.inf] * n, [0.0] * n
    for q2 in np.linspace(-math.pi, math.pi, samples):
        m = np.asarray(model.mass_matrix((0.0, q2)), dtype=float)
        free = 1.0 / np.diag(np.linalg.inv(m))
        for j in range(n):
            lo[j] = min(lo[j], float(free[j]))
            hi[j] = max(hi[j], float(m[j, j]))
    return list(zip(lo, hi, strict=True))


class Pid(_Integrating):
    """Independent-joint PID with gravity and buoyancy feedforward, no inertia model (the industrial
    default): ``tau = Kp e + Ki int e + Kd e' + G(qd) + tau_ff`` per joint, anti-windup by
    conditional integration (``_Integrating``).

    What ros2_control's pid_controller runs with a feedforward term (control_toolbox's PID:
    ``command = p e + i_term + d de``, ``conditional_integration`` anti-windup; e' from the
    measured velocity): the feedforward here is the nominal model's weight minus buoyancy
    (``ArmModel.gravity``) plus the nominal friction. G is evaluated at the **reference** qd, not
    the measured q: a feedforward is a function of the reference alone, so the encoder's
    quantization and noise cannot enter through it, and the feedback is the PID's alone (the loop
    the check below describes is the loop that runs). The mismatch ``G(q) - G(qd) ~ dG/dq e`` is
    a small position-dependent disturbance that the integral takes up (PD plus desired-gravity
    compensation needs Kp to dominate dG/dq: Kelly 1997, "PD control with desired gravity
    compensation of robotic manipulators: a review"; the tuning admits only gains that track).

    Keys ``pid.kp`` [N m/rad], ``pid.ki`` [N m/(rad s)], ``pid.kd`` [N m s/rad] per joint. rho
    does not apply (no inertia model). Sampled stability: each joint as a double integrator with
    an inertia anywhere in ``joint_inertia_range`` of the nominal model (7 points from the
    smallest to the largest), all roots of the loop's cubic inside the unit circle
    (``base.sampled_pid_limit``); refused otherwise, naming the keys.
    """

    name = "pid"
    # assumption: PID-FL-like poles on inertias of ~0.7 / 0.12 kg m^2, inside the sampled limits; tuned in the file
    DEFAULT_KP = (100.0, 16.0)
    DEFAULT_KI = (100.0, 16.0)
    DEFAULT_KD = (12.0, 2.0)
    PARAMS = ParamGroup("PID (uwarm_control.controllers.Pid)", (
        _gain("pid.kp", DEFAULT_KP, "position gain per joint [N m/rad]"),
        _gain("pid.ki", DEFAULT_KI, "integral gain per joint [N m/(rad s)]"),
        _gain("pid.kd", DEFAULT_KD, "velocity gain per joint [N m s/rad]"),
    ), "PID", ("pid.",))
    KEYS = PARAMS.names
    _INERTIA_POINTS = 7

    def __init__(self, model: Any, dt: float, kp: Any, ki: Any, kd: Any, n: int = 2, blend_tau_s: float = 0.25,
                 friction: NominalFriction | None = None) -> None:
        super().__init__(model, dt, 1.0, n, blend_tau_s, friction)
        self.kp, self.ki, self.kd = (np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy() for x in (kp, ki, kd))
        self.plant_gains = [tuple(1.0 / m for m in np.geomspace(lo, hi, self._INERTIA_POINTS))
                            for lo, hi in joint_inertia_range(model, n)]
        _check_pid(self.kp, self.ki, self.kd, self.plant_gains, self.dt, "'pid.kp', 'pid.ki', 'pid.kd'",
                   "1 / (nominal joint inertia) =")
        self._reset(np.zeros(n))

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> Pid:
        g = cls.PARAMS
        g.check_known(params)
        return cls(model, dt, *(_gains(params, g, f"pid.{k}", n) for k in ("kp", "ki", "kd")), n,
                   bumpless_tau(params), NominalFriction.from_params(params, n))

    def linear_joints(self) -> list[JointLoop]:
        # torque gains on 1/J, J anywhere in the nominal joint-inertia range (no inertia model)
        return [JointLoop(pid_law(kp, ki, kd, self.dt), g)
                for kp, ki, kd, g in zip(self.kp, self.ki, self.kd, self.plant_gains, strict=True)]

    def _feedforward(self, qd: np.ndarray, dqd: np.ndarray) -> np.ndarray:
        ff = np.asarray(self.model.gravity(qd), dtype=float)
        return ff if self.friction.zero else ff + self._friction_ff(dqd)

    def _law(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
             integral: np.ndarray) -> np.ndarray:
        e = qd - q
        de = dqd - dq
        ff = self._feedforward(qd, dqd)
        self.internals = {"error": e, "derror": de, "tau_ff": ff}
        return self.kp * e + self.kd * de + integral + ff

    def _integral_for(self, tau: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                      ddqd: np.ndarray) -> np.ndarray:
        return tau - (self.kp * (qd - q) + self.kd * (dqd - dq) + self._feedforward(qd, dqd))


def _load(config: str | Path | Mapping[str, Any] | None, law: ControllerDescriptor) -> dict[str, Any]:
    if config is None:
        # adrc_node's view of the project: arm.yaml and every controller file (the shared rho is
        # in adrc.yaml), so make_controller(name) is the node's controller `name`.
        cfg = config_dir()
        return load_params([cfg / "arm.yaml", *registry.config_files(cfg)], NODE)
    if isinstance(config, Mapping):
        return dict(config)
    path = Path(config)
    arm = path.parent / "arm.yaml"  # the nominal model: the arm file beside the controller's
    files = [arm, path] if arm.is_file() and arm.resolve() != path.resolve() else [path]
    params = load_params(files, NODE)
    own = law.params.prefixes  # the keys of its own gains: a params file without any is not its file
    if own and not any(k.startswith(own) for k in params):
        # e.g. make_controller("pd_fl", config="config/adrc.yaml") ran on default gains, unnoticed.
        raise ConfigError(f"{path} has no {law.name} gains (keys {', '.join(p + '*' for p in own)}); its file is "
                          f"{law.config_text}, or omit config= for the project's files")
    return params


def make_controller(name: str, config: str | Path | Mapping[str, Any] | None = None, dt: float | None = None,
                    model: Any = None, overrides: Mapping[str, Any] | None = None) -> Controller:
    """Build controller ``name`` from a params file (section ``adrc_node``) or a flat mapping.

    ``config``: a path (config/arm.yaml beside it supplies the nominal arm; it must hold the
    controller's gains), a mapping of dotted keys (as adrc_node's parameters), or None for the
    project's files as adrc_node reads them: config/arm.yaml and every controller's file.
    ``dt``: control period [s]; None takes ``loop.rate_hz`` from the config (default 20 Hz).
    ``model``: the nominal model (anything with ``mass_matrix``, ``bias``, ``torque_limit``);
    None builds ``uwarm_core.identified.nominal_model(config)``: ``ArmModel`` of the ``arm.*`` keys,
    or the identified model of an overlay's ``identified.*`` keys. ``overrides``: keys applied last
    (e.g. ``{"rho": 0.7}``).
    """
    law = registry.descriptor(name)
    params = {**_load(config, law), **(overrides or {})}
    if dt is None:
        dt = period_s(control_rate_hz(params))
    elif isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"control period dt = {dt!r} is out of range; allowed range (0, inf)")
    if model is None:
        model = nominal_model(params)
    ctrl = law.build(params, model, dt)
    ctrl.name = law.name
    ctrl.command_delay = COMMAND_DELAY.read(params)
    return ctrl
