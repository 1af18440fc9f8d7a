"""The controllers' belief about the gear friction, beside their nominal arm (config/arm.yaml,
``friction:``), without ROS.

Zero until the arm is commissioned: ``uwarm identify`` writes these three keys into a config overlay.
Not the simulator's friction (``actuators.*``, the plant's truth), which no controller reads. The law
itself is ``uwarm_core.kernel.coulomb_viscous``, the one the simulator's gear friction evaluates.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import kernel as kn
from .params import Param, ParamGroup

FRICTION = ParamGroup("the nominal friction (uwarm_core.friction.NominalFriction)", (
    Param("friction.coulomb", "floats", (0.0, 0.0), "nominal Coulomb friction per joint, the controllers' "
          "feedforward Fc tanh(dqd / w_s) [N m]", lo=0.0, hi=1000.0, n=2, read_only=False),
    Param("friction.viscous", "floats", (0.0, 0.0), "nominal viscous friction per joint, the feedforward "
          "b dqd [N m s/rad]", lo=0.0, hi=1000.0, n=2, read_only=False),
    Param("friction.velocity_scale", "floats", (0.02, 0.02), "w_s of the nominal Coulomb term's tanh [rad/s]",
          lo=0.0, hi=100.0, lo_open=True, n=2, read_only=False),
), "friction", ("friction.",))


@dataclass(frozen=True)
class NominalFriction:
    """Per-joint nominal friction: ``Fc tanh(w / w_s) + b w`` (``kernel.coulomb_viscous``).

    ``torque(w)`` is what the friction takes at speed w, so a controller that adds
    ``torque(dqd)`` to its command compensates it along the reference. Zero by default: no
    feedforward until the friction is configured or identified.
    """

    coulomb: tuple[float, ...] = FRICTION["friction.coulomb"].default
    viscous: tuple[float, ...] = FRICTION["friction.viscous"].default
    velocity_scale: tuple[float, ...] = FRICTION["friction.velocity_scale"].default

    @classmethod
    def from_params(cls, params: Mapping[str, Any], n: int = 2) -> NominalFriction:
        FRICTION.check_known(params)
        return cls(*(tuple(FRICTION[f"friction.{k}"].read(params, n=n if n != 2 else None))
                     for k in ("coulomb", "viscous", "velocity_scale")))

    @property
    def zero(self) -> bool:
        """No friction to compensate (the default): the feedforward is skipped."""
        return not (any(self.coulomb) or any(self.viscous))

    def torque(self, w: Any) -> np.ndarray:
        """The nominal friction torque at joint speeds ``w`` (n,) [N m]."""
        w = np.asarray(w, dtype=float)
        if self.zero:
            return np.zeros(w.shape)
        return np.array([kn.coulomb_viscous(fc, b, ws, float(x)) for fc, b, ws, x
                         in zip(self.coulomb, self.viscous, self.velocity_scale, w.tolist(), strict=True)])
