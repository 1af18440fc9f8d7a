"""A controller from another package: PD with gravity compensation at the reference, no inertia model.

Not one of uwarm's laws: tests/test_plugins.py installs it for one process, through its entry
point (entry_points.txt, as a setup.py's ``entry_points`` writes it), and finds it wherever a
built-in controller is. docs/adding_a_controller.md walks through it.

    tau = Kp e + Kd e' + G(qd) (+ the contract's saturation and slew),   e = qd - q

Keys ``pd_gravity.kp`` [N m/rad] and ``pd_gravity.kd`` [N m s/rad] per joint, in
uwarm_pd_gravity.yaml. Sampled stability on each joint's inertia range (Pid's rule), checked at
construction, so adrc_node refuses gains it cannot run.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_control.base import Controller, JointLoop, bumpless_tau, sampled_pd_limit
from uwarm_control.descriptor import ControllerDescriptor, TuningSpace, per_joint
from uwarm_control.integral_laws import joint_inertia_range
from uwarm_control.sampled import LinearLaw
from uwarm_core.config import ConfigError
from uwarm_core.params import Param, ParamGroup


def _gain(key: str, default: tuple[float, float], text: str) -> Param:
    return Param(key, "floats", default, text, lo=0.0, hi=1e6, lo_open=True, n=2, read_only=False)


class PdGravity(Controller):
    """``tau = Kp e + Kd e' + G(qd)`` per joint (module doc)."""

    name = "pd_gravity"
    PARAMS = ParamGroup("PD + gravity (uwarm_pd_gravity.PdGravity, a plug-in)", (
        _gain("pd_gravity.kp", (40.0, 8.0), "position gain per joint [N m/rad]"),
        _gain("pd_gravity.kd", (6.0, 1.0), "velocity gain per joint [N m s/rad]"),
    ), "PD + gravity", ("pd_gravity.",))
    _INERTIA_POINTS = 7

    def __init__(self, model: Any, dt: float, kp: Any, kd: Any, n: int = 2, blend_tau_s: float = 0.25) -> None:
        super().__init__(model, dt, n, blend_tau_s)
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self.plant_gains = [tuple(1.0 / m for m in np.geomspace(lo, hi, self._INERTIA_POINTS))
                            for lo, hi in joint_inertia_range(model, n)]
        for j, gains in enumerate(self.plant_gains):
            for g in gains:
                why = sampled_pd_limit(g * self.kp[j], g * self.kd[j], self.dt)
                if why is not None:
                    raise ConfigError(f"config keys 'pd_gravity.kp', 'pd_gravity.kd' (joint {j}): unstable at "
                                      f"dt = {self.dt:g} s: {why}")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> PdGravity:
        g = cls.PARAMS
        g.check_known(params)
        return cls(model, dt, g["pd_gravity.kp"].read(params, n=n), g["pd_gravity.kd"].read(params, n=n), n,
                   bumpless_tau(params))

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        return self.kp * (qd - q) + self.kd * (dqd - dq) + np.asarray(self.model.gravity(qd), dtype=float)

    def linear_joints(self) -> list[JointLoop]:
        # torque gains on 1/J, J anywhere in the nominal joint-inertia range
        return [JointLoop(LinearLaw.static(-kp, -kd), g) for kp, kd, g in zip(self.kp, self.kd, self.plant_gains,
                                                                                 strict=True)]


CONTROLLER = ControllerDescriptor(
    "pd_gravity", PdGravity, Path(__file__).with_name("uwarm_pd_gravity.yaml"),
    "PD with gravity compensation at the reference (a plug-in)",
    # the gains themselves are the variables: no mapping
    TuningSpace(per_joint((("pd_gravity.kp", 1.0, 300.0), ("pd_gravity.kd", 0.1, 30.0)))))
