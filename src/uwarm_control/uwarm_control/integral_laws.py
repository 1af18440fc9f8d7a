"""The baselines with an integral of the error: PID-FL (computed torque) and the independent-joint PID.

Both keep their integral within the contract's limits by conditional integration
(``Integrating``); ``joint_inertia_range`` is the nominal inertia a joint's torque meets, the
plant gains the PID's stability check and its linearization use. Built by name through
``make_controller``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.friction import NominalFriction
from uwarm_core.model import ArmModel
from uwarm_core.params import ParamGroup

from .base import RHO, JointLoop, bumpless_tau, pid_law, sampled_pid_limit
from .batched import solve_rows
from .model_based import ModelBased, gain_param, read_gains


class Integrating(ModelBased):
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


class PidFl(Integrating):
    """Computed torque with integral action: ``tau = rho M(q) (ddqd + Kd e' + Kp e + Ki int e)
    + C q' + D q' + G + tau_ff``, anti-windup by conditional integration (``Integrating``).

    e = qd - q, e' = dqd - dq (measured velocity). Keys ``pid_fl.kp`` [1/s^2], ``pid_fl.ki``
    [1/s^3], ``pid_fl.kd`` [1/s] per joint. On the exact model the error obeys
    ``e''' + Kd e'' + Kp e' + Ki e = 0`` (differentiated once), so a constant disturbance is
    rejected, where PD-FL leaves it as an offset. Sampled at dt with ZOH on the plant
    ``q'' = rho v``, all three roots of the loop's cubic must lie inside the unit circle
    (``base.sampled_pid_limit``); checked at construction for the configured rho, naming the keys.
    """

    name = "pid_fl"
    BATCHABLE = True  # elementwise on its state; M(q) and the bias row by row (ModelBased)
    # assumption: poles (s + 2)(s + 10)^2, PD-FL's 10 rad/s plus a slower integral; tuned values in the file
    DEFAULT_KP = (140.0, 140.0)
    DEFAULT_KI = (200.0, 200.0)
    DEFAULT_KD = (22.0, 22.0)
    PARAMS = ParamGroup("PID-FL (uwarm_control.integral_laws.PidFl)", (
        gain_param("pid_fl.kp", DEFAULT_KP, "position gain per joint [1/s^2]"),
        gain_param("pid_fl.ki", DEFAULT_KI, "integral gain per joint [1/s^3]"),
        gain_param("pid_fl.kd", DEFAULT_KD, "velocity gain per joint [1/s]"),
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
        return cls(model, dt, *(read_gains(params, g, f"pid_fl.{k}", n) for k in ("kp", "ki", "kd")), RHO.read(params),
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
        self._M = self._mass(q)
        return super()._compute(q, dq, qd, dqd, ddqd)

    def _excess(self, tau_sat: np.ndarray, tau: np.ndarray) -> np.ndarray:
        if self.batch is None:
            return np.linalg.solve(self._M, tau - tau_sat)
        return solve_rows(self._M, tau - tau_sat)

    def linear_joints(self) -> list[JointLoop]:
        return [JointLoop(pid_law(kp, ki, kd, self.dt), (self.rho,))
                for kp, ki, kd in zip(self.kp, self.ki, self.kd, strict=True)]

    def _integral_for(self, tau: np.ndarray, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                      ddqd: np.ndarray) -> np.ndarray:
        rest = tau - self.model.bias(q, dq) - self._friction_ff(dqd)
        v = np.linalg.solve(self.rho * np.asarray(self.model.mass_matrix(q), dtype=float), rest)
        return v - (ddqd + self.kd * (dqd - dq) + self.kp * (qd - q))


_RANGES: dict[tuple[bytes, int, int], list[tuple[float, float]]] = {}  # ArmModel's, by its coefficients


def joint_inertia_range(model: Any, n: int = 2, samples: int = 73) -> list[tuple[float, float]]:
    """Per joint, the smallest and largest inertia a torque on it meets, over q2 in [-pi, pi]:
    ``1 / (M^-1)_jj`` (the other joint free) to ``M_jj`` (the other joint held). M depends on
    q2 alone (model.py)."""
    if type(model) is not ArmModel:
        return _inertia_range(model, n, samples)
    # An ArmModel's M is its coefficients': a sweep's thousands of PIDs share a few nominal arms.
    key = (model.kernel_params.tobytes(), n, samples)
    if key not in _RANGES:
        if len(_RANGES) >= 64:
            _RANGES.clear()
        _RANGES[key] = _inertia_range(model, n, samples)
    return list(_RANGES[key])


def _inertia_range(model: Any, n: int, samples: int) -> list[tuple[float, float]]:
    lo, hi = [math.inf] * n, [0.0] * n
    for q2 in np.linspace(-math.pi, math.pi, samples):
        m = np.asarray(model.mass_matrix((0.0, q2)), dtype=float)
        free = 1.0 / np.diag(np.linalg.inv(m))
        for j in range(n):
            lo[j] = min(lo[j], float(free[j]))
            hi[j] = max(hi[j], float(m[j, j]))
    return list(zip(lo, hi, strict=True))


class Pid(Integrating):
    """Independent-joint PID with gravity and buoyancy feedforward, no inertia model (the industrial
    default): ``tau = Kp e + Ki int e + Kd e' + G(qd) + tau_ff`` per joint, anti-windup by
    conditional integration (``Integrating``).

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
    BATCHABLE = True  # elementwise on its state; G(qd) and the friction feedforward are of the shared reference
    # assumption: PID-FL-like poles on inertias of ~0.7 / 0.12 kg m^2, inside the sampled limits; tuned in the file
    DEFAULT_KP = (100.0, 16.0)
    DEFAULT_KI = (100.0, 16.0)
    DEFAULT_KD = (12.0, 2.0)
    PARAMS = ParamGroup("PID (uwarm_control.integral_laws.Pid)", (
        gain_param("pid.kp", DEFAULT_KP, "position gain per joint [N m/rad]"),
        gain_param("pid.ki", DEFAULT_KI, "integral gain per joint [N m/(rad s)]"),
        gain_param("pid.kd", DEFAULT_KD, "velocity gain per joint [N m s/rad]"),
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
        return cls(model, dt, *(read_gains(params, g, f"pid.{k}", n) for k in ("kp", "ki", "kd")), n,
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
