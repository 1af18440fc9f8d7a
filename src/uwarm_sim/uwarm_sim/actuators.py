"""The joint actuators as they are: Harmonic Drive FHA-C mini (FHA-14C-100 on joint 1, FHA-11C-100
on joint 2 by default), and the rig's command link. Config under ``actuators.*`` (config/arm.yaml).

Per joint, at every RK4 stage (``kernel.motor_torque`` / ``kernel.friction``):
- the command is saturated at the maximum torque (``arm.torque_limit``, the model's);
- speed limit: torque in the direction of motion falls linearly to zero over the last
  ``speed_limit_band`` below ``speed_limit`` (the catalog's maximum output speed), like a drive
  running out of voltage; braking torque is untouched, so an external torque can still push a
  joint past the limit, as on the real drive;
- gear friction opposes the motion: ``Fc tanh(w / w_s) + b w`` (smooth Coulomb + viscous). The
  tanh scale w_s is checked against the RK4 step: its stiffness Fc / w_s over the smallest joint
  inertia must keep h * lambda <= ``_MAX_STIFF_STEP``.

The command reaches the drives ``command_delay_s`` after it was issued (RS232 transport); the
plant applies the previous command until then (piecewise constant, whole physics steps).
Running above the allowable continuous torque for longer than ``continuous_warn_s`` is logged
once per joint, never refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError
from uwarm_core.model import ArmModel
from uwarm_core.params import Param, ParamGroup

from uwarm_core import kernel as kn

# RK4's real-axis stability limit is h lambda = 2.785; stay well inside it so the friction's
# stiff zone is also integrated accurately.
_MAX_STIFF_STEP = 1.0


def _pair(key: str, default: tuple[float, float], lo_open: bool, text: str) -> Param:
    return Param(key, "floats", default, text, lo=0.0, lo_open=lo_open, n=2)


_INV_MAX: dict[bytes, float] = {}  # by the model's coefficients: a sweep builds thousands of plants of few arms


def _inverse_inertia_bound(model: ArmModel) -> float:
    """The largest eigenvalue of M^-1 over a fine grid of q2 (M depends on q2 only)."""
    key = model.kernel_params.tobytes()
    bound = _INV_MAX.get(key)
    if bound is None:
        if len(_INV_MAX) >= 256:
            _INV_MAX.clear()
        stack = np.array([model.mass_matrix((0.0, q2)) for q2 in np.linspace(-math.pi, math.pi, 181)])
        bound = _INV_MAX[key] = float(np.max(1.0 / np.linalg.eigvalsh(stack)[:, 0]))  # one LAPACK call
    return bound


# The defaults are ideal actuators (a bare Plant); config/arm.yaml holds the real ones.
ACTUATORS = ParamGroup("actuators (uwarm_sim.actuators)", (
    Param("actuators.models", "strs", ("ideal", "ideal"), "the drives' model names, for messages", n=2),
    _pair("actuators.speed_limit", (math.inf, math.inf), True, "maximum output speeds [rad/s]"),
    _pair("actuators.speed_limit_band", (1.0, 1.0), True, "drive torque falls to zero over this band below the "
          "speed limit [rad/s]"),
    _pair("actuators.coulomb_friction", (0.0, 0.0), False, "gear Coulomb friction at the output [N m]"),
    _pair("actuators.viscous_friction", (0.0, 0.0), False, "gear viscous friction [N m s/rad]"),
    _pair("actuators.friction_velocity_scale", (1.0, 1.0), True, "w_s of the smooth Coulomb term "
          "Fc tanh(w / w_s), stiff enough for RK4 [rad/s]"),
    Param("actuators.command_delay_s", "float", 0.0, "a command reaches the drives this late, whole physics "
          "steps [s]", lo=0.0, hi=1.0),
    Param("actuators.continuous_warn_s", "float", math.inf, "log once above the continuous torque this long [s]",
          lo=0.0, lo_open=True),
    _pair("actuators.hold_stiffness", (400.0, 66.0), False, "the drives' own position hold (uwarm_sim.drive_hold): "
          "proportional gain [N m/rad]"),
    _pair("actuators.hold_damping", (40.0, 6.6), False, "the drives' own position hold: velocity gain [N m s/rad]"),
    Param("actuators.hold_integral_s", "float", 0.5, "the drives' own position hold: integral time (0: none) [s]",
          lo=0.0, hi=100.0),
), "actuator", ("actuators.",))
KEYS = ACTUATORS.names
_DEFAULT = {p.name.removeprefix("actuators."): p.default for p in ACTUATORS}


@dataclass(frozen=True)
class Actuators:
    """Per-joint actuator data (tuples of 2) and the command link's delay.

    The defaults are ideal actuators: no speed limit, no friction, no delay (a bare ``Plant``);
    ``from_params`` reads the real ones from config.
    """

    models: tuple[str, str] = _DEFAULT["models"]
    speed_limit: tuple[float, float] = _DEFAULT["speed_limit"]                          # rad/s
    speed_limit_band: tuple[float, float] = _DEFAULT["speed_limit_band"]                # rad/s
    coulomb_friction: tuple[float, float] = _DEFAULT["coulomb_friction"]                # N m
    viscous_friction: tuple[float, float] = _DEFAULT["viscous_friction"]                # N m s/rad
    friction_velocity_scale: tuple[float, float] = _DEFAULT["friction_velocity_scale"]  # rad/s
    command_delay_s: float = _DEFAULT["command_delay_s"]
    continuous_warn_s: float = _DEFAULT["continuous_warn_s"]
    hold_stiffness: tuple[float, float] = _DEFAULT["hold_stiffness"]                    # N m/rad
    hold_damping: tuple[float, float] = _DEFAULT["hold_damping"]                        # N m s/rad
    hold_integral_s: float = _DEFAULT["hold_integral_s"]                                # s

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Actuators:
        v = ACTUATORS.read(params)
        return cls(**{name.removeprefix("actuators."): tuple(value) if isinstance(value, list) else value
                      for name, value in v.items()})

    def kernel_params(self, model: ArmModel) -> np.ndarray:
        """The kernel's ACT vector (torque limits from the model)."""
        act = np.zeros(kn.N_ACT)
        for base, values in ((kn.LIM, model.torque_limit.tolist()), (kn.WMAX, self.speed_limit),
                             (kn.BAND, self.speed_limit_band), (kn.COULOMB, self.coulomb_friction),
                             (kn.VISCOUS, self.viscous_friction), (kn.VSCALE, self.friction_velocity_scale)):
            act[base:base + 2] = values
        act.setflags(write=False)
        return act

    def check_step(self, model: ArmModel, physics_dt: float) -> None:
        """Refuse a friction model too stiff for RK4 at ``physics_dt`` (names the key)."""
        inv_max = _inverse_inertia_bound(model)
        for j in range(2):
            slope = self.coulomb_friction[j] / self.friction_velocity_scale[j] + self.viscous_friction[j]
            if slope * inv_max * physics_dt > _MAX_STIFF_STEP:
                smallest = self.coulomb_friction[j] / (_MAX_STIFF_STEP / (inv_max * physics_dt)
                                                       - self.viscous_friction[j]) \
                    if _MAX_STIFF_STEP / (inv_max * physics_dt) > self.viscous_friction[j] else math.inf
                raise ConfigError(
                    f"config key 'actuators.friction_velocity_scale[{j}]' = {self.friction_velocity_scale[j]:g} "
                    f"rad/s makes the friction too stiff for RK4 at physics_dt = {physics_dt:g} s; "
                    f"allowed range [{smallest:.3g}, inf)")
        steps = self.command_delay_s / physics_dt
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError(f"config key 'actuators.command_delay_s' = {self.command_delay_s:g} s must be a "
                              f"whole number of physics steps of {physics_dt:g} s")
