"""The arm's dynamics as a linear-in-parameters model, and a nominal model built from identified values.

    tau = Y(q, q', q'') theta        (tau: the drive torque, gear friction not subtracted)

``theta`` holds the arm's **base parameters**: every combination of the physical ones the joint
torques depend on, each once (the planar 2R arm's, derived in closed form from uwarm_core.model's
equations, so no unidentifiable direction is left in Y; ``uwarm_control.identification`` checks
the rank numerically on the data). With ``a1`` link 1's length and ``c = cos q2``, ``s = sin q2``:

- ``m11``, ``m12``, ``m22`` [kg m^2]: the constant parts of M11, M12, M22. They lump the links'
  inertias, the reflected rotor inertias (on the diagonal, which is why M12 and M22 differ) and the
  added mass that does not vary with q2: rigid inertia, rotor and that added mass are one number
  each (not separable from torques alone).
- ``h_rigid`` = m2 a1 c2 [kg m^2]: the links' coupling (M12's cos q2 part and the Coriolis matrix).
- ``h_added`` = a1 sum(m_a r dr) over link 2 [kg m^2]: link 2's added-mass coupling. It adds to
  M's cos q2 terms like ``h_rigid`` but its velocity product differs (model.py: the strips' force
  m_a d(v_n)/dt), so the two are separable, weakly.
- ``m11_cc`` = a1^2 sum(m_a dr) over link 2 [kg m^2]: M11's cos^2 q2 term, added mass only.
- ``g1_sin``, ``g1_cos``, ``g2_sin``, ``g2_cos`` [N m]: weight minus buoyancy,
  G1 = g1_sin sin q1 + g1_cos cos q1 + g2_sin sin(q1+q2) + g2_cos cos(q1+q2), G2 = the link-2 part.
  Four numbers, not two: the mounting (arm.gravity_direction) and a centre of mass off the link
  axis need no separate knowledge.
- ``cd1``, ``cd2`` [-]: each link's Morison drag coefficient; its column is the strip drag of
  uwarm_core.model with Cd = 1 on that link (still water: no current, no waves), so the link
  geometry (arm.link_length, water.link_diameter, water.density) is the nominal config's.
- ``fc1``, ``fc2`` [N m], ``fv1``, ``fv2`` [N m s/rad]: gear friction Fc tanh(w / w_s) + b w
  (uwarm_sim.actuators); w_s is held at ``actuators.friction_velocity_scale`` (Y is not linear in it).

``IdentifiedModel`` evaluates the same Y, so the identified model and the regressor cannot
disagree; ``nominal_model(params)`` is the one factory of a controller's nominal model: the
identified one when an overlay's ``identified.*`` keys are given, else ``ArmModel`` of ``arm.*``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from . import kernel as kn
from .config import ConfigError
from .model import ArmModel, ArmParams
from .params import Param, ParamGroup

# name -> (unit, text): the base parameters in Y's column order.
BASE: dict[str, tuple[str, str]] = {
    "m11": ("kg m^2", "M11's constant part: links, rotor 1, added mass"),
    "m12": ("kg m^2", "M12's constant part: link 2, added mass"),
    "m22": ("kg m^2", "M22: link 2, rotor 2, added mass"),
    "h_rigid": ("kg m^2", "rigid coupling m2 a1 c2 (M's cos q2 terms, Coriolis)"),
    "h_added": ("kg m^2", "link 2's added-mass coupling a1 sum(m_a r dr)"),
    "m11_cc": ("kg m^2", "M11's cos^2 q2 term: link 2's added mass a1^2 sum(m_a dr)"),
    "g1_sin": ("N m", "G1's sin q1 coefficient (weight - buoyancy)"),
    "g1_cos": ("N m", "G1's cos q1 coefficient"),
    "g2_sin": ("N m", "the sin(q1+q2) coefficient of G1 and G2"),
    "g2_cos": ("N m", "the cos(q1+q2) coefficient of G1 and G2"),
    "cd1": ("-", "link 1's drag coefficient Cd"),
    "cd2": ("-", "link 2's drag coefficient Cd"),
    "fc1": ("N m", "joint 1's Coulomb friction"),
    "fc2": ("N m", "joint 2's Coulomb friction"),
    "fv1": ("N m s/rad", "joint 1's viscous friction"),
    "fv2": ("N m s/rad", "joint 2's viscous friction"),
}
NAMES = tuple(BASE)
N_BASE = len(NAMES)
FRICTION = ("fc1", "fc2", "fv1", "fv2")
DRAG = ("cd1", "cd2")
_LIMIT = 1e4  # |value| bound of an overlay's entry: far above any arm of this size, catches unit slips

PREFIX = "identified."
IDENTIFIED = ParamGroup("the identified model (uwarm_core.identified; written by uwarm identify)", (
    *(Param(PREFIX + name, "float", None, f"{text} [{unit}]", lo=-_LIMIT, hi=_LIMIT,
            default_doc="none: the nominal model is ArmModel of arm.*") for name, (unit, text) in BASE.items()),
), "identified model", (PREFIX,))


def drag_shapes(params: ArmParams) -> tuple[ArmModel, ArmModel] | None:
    """Per link, the arm with Cd = 1 on that link only, no added mass, still water: its hydro force is
    that link's drag column. None in vacuum (no drag column)."""
    if not params.water_enabled:
        return None
    still = {"added_mass_coefficient": (0.0, 0.0), "current_velocity": (0.0, 0.0), "waves_enabled": False}
    return (ArmModel(replace(params, drag_coefficient=(1.0, 0.0), **still)),
            ArmModel(replace(params, drag_coefficient=(0.0, 1.0), **still)))


def regressor(q: Any, dq: Any, ddq: Any, params: ArmParams, velocity_scale: Sequence[float],
              shapes: tuple[ArmModel, ArmModel] | None = None) -> np.ndarray:
    """Y at N samples: ``q``, ``dq``, ``ddq`` of shape (N, 2) (or (2,)) -> (N, 2, N_BASE) (or (2, N_BASE)).

    ``params``: the arm's geometry (a1 and the drag strips); ``velocity_scale``: w_s per joint.
    """
    q, dq, ddq = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, dq, ddq))
    single = np.ndim(q) == 2 and len(q) == 1
    n = len(q)
    s1, c1 = np.sin(q[:, 0]), np.cos(q[:, 0])
    s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
    s12, c12 = np.sin(q[:, 0] + q[:, 1]), np.cos(q[:, 0] + q[:, 1])
    w1, w2 = dq[:, 0], dq[:, 1]
    a1, a2 = ddq[:, 0], ddq[:, 1]
    Y = np.zeros((n, 2, N_BASE))
    col = {name: i for i, name in enumerate(NAMES)}
    Y[:, 0, col["m11"]] = a1
    Y[:, 0, col["m12"]], Y[:, 1, col["m12"]] = a2, a1
    Y[:, 1, col["m22"]] = a2
    coupling_m1, coupling_m2 = c2 * (2.0 * a1 + a2), c2 * a1  # M's cos q2 terms, both couplings
    # Rigid: C q' of kernel.rigid_cdq; added mass: kernel.hydro's velocity product (J_n' q' on link 2).
    Y[:, 0, col["h_rigid"]] = coupling_m1 - s2 * (2.0 * w1 + w2) * w2
    Y[:, 1, col["h_rigid"]] = coupling_m2 + s2 * w1 * w1
    Y[:, 0, col["h_added"]] = coupling_m1 - s2 * w1 * w2
    Y[:, 1, col["h_added"]] = coupling_m2 - s2 * w1 * w2
    Y[:, 0, col["m11_cc"]] = c2 * c2 * a1 - c2 * s2 * w1 * w2
    Y[:, 0, col["g1_sin"]], Y[:, 0, col["g1_cos"]] = s1, c1
    Y[:, :, col["g2_sin"]], Y[:, :, col["g2_cos"]] = s12[:, None], c12[:, None]
    if shapes is None:
        shapes = drag_shapes(params)
    if shapes is not None:
        moving = np.flatnonzero(np.any(dq != 0.0, axis=1))  # drag is zero at rest: skip the strips there
        for k, shape in zip((col["cd1"], col["cd2"]), shapes, strict=True):
            P, R, KD, KI = shape.kernel_params, shape.strip_r, shape.strip_drag, shape.strip_inertia
            for i in moving.tolist():
                Y[i, :, k] = kn.hydro(P, R, KD, KI, s1[i], c1[i], s2[i], c2[i], s12[i], c12[i],
                                      w1[i], w2[i], 0.0, 0.0, 0.0)
    ws = np.asarray(velocity_scale, dtype=float)
    Y[:, 0, col["fc1"]], Y[:, 1, col["fc2"]] = np.tanh(w1 / ws[0]), np.tanh(w2 / ws[1])
    Y[:, 0, col["fv1"]], Y[:, 1, col["fv2"]] = w1, w2
    return Y[0] if single else Y


def true_parameters(params: ArmParams, coulomb: Sequence[float], viscous: Sequence[float]) -> dict[str, float]:
    """The base parameters of a physical arm (ArmParams + the actuators' friction), from
    uwarm_core.model's own coefficients: what identification on the sim must recover."""
    m = ArmModel(params)
    P = m.kernel_params
    a1 = float(params.link_length[0])
    gx, gy = P[kn.GX], P[kn.GY]
    cd = params.drag_coefficient if params.water_enabled else np.zeros(2)
    return {"m11": P[kn.M11_0], "m12": P[kn.M12_0], "m22": P[kn.M22], "h_rigid": P[kn.P3],
            "h_added": a1 * P[kn.AM1], "m11_cc": P[kn.M11_2],
            "g1_sin": P[kn.K1] * gx, "g1_cos": -P[kn.K1] * gy, "g2_sin": P[kn.K2] * gx, "g2_cos": -P[kn.K2] * gy,
            "cd1": float(cd[0]), "cd2": float(cd[1]),
            "fc1": float(coulomb[0]), "fc2": float(coulomb[1]), "fv1": float(viscous[0]), "fv2": float(viscous[1])}


class IdentifiedModel:
    """A nominal model from base parameters: ``mass_matrix``, ``bias``, ``inverse_dynamics`` and the
    limits of ``arm.*`` (identification does not change them), all from ``regressor``.

    ``bias`` holds what ArmModel's does (Coriolis, added-mass velocity product, drag, weight minus
    buoyancy) and no friction: the identified friction is the overlay's ``friction.*`` keys (the
    controllers' feedforward reads those); ``theta``'s friction entries are kept for the record only.
    """

    def __init__(self, theta: Mapping[str, float], arm: ArmParams) -> None:
        missing = [n for n in NAMES if n not in theta]
        if missing:
            raise ConfigError(f"identified model: missing base parameter(s) {missing}")
        self.theta = {n: float(theta[n]) for n in NAMES}
        self._vec = np.array([self.theta[n] for n in NAMES])
        self._rigid = self._vec.copy()
        self._rigid[[NAMES.index(n) for n in FRICTION]] = 0.0
        self.params = arm
        self.velocity_scale = np.ones(2)  # friction columns are zeroed in _rigid: any w_s will do
        self._shapes = drag_shapes(arm)
        self.joint_names = arm.joint_names
        self.torque_limit = arm.torque_limit.copy()
        self.torque_rate_limit = arm.torque_rate_limit.copy()
        self.continuous_torque = arm.continuous_torque.copy()
        if any(np.linalg.eigvalsh(self.mass_matrix((0.0, q2)))[0] <= 0.0
                                               for q2 in np.linspace(-math.pi, math.pi, 73)):
            raise ConfigError("identified model: M(q) is not positive definite for every q2 (keys "
                              "identified.m11, m12, m22, h_rigid, h_added, m11_cc); re-identify on a richer run")

    def _y(self, q: Any, dq: Any, ddq: Any) -> np.ndarray:
        return regressor(q, dq, ddq, self.params, self.velocity_scale, self._shapes)

    def mass_matrix(self, q: Any) -> np.ndarray:
        zero = np.zeros(2)
        eye = np.eye(2)
        g = self._y(q, zero, zero) @ self._rigid
        return np.column_stack([self._y(q, zero, eye[j]) @ self._rigid - g for j in range(2)])

    def bias(self, q: Any, dq: Any, t: float = 0.0) -> np.ndarray:
        """C q' + D q' + G (no friction), so that M q'' + bias = tau - friction. ``t`` unused (still water)."""
        return self._y(q, dq, np.zeros(2)) @ self._rigid

    def inverse_dynamics(self, q: Any, dq: Any, ddq: Any, t: float = 0.0) -> np.ndarray:
        return self._y(q, dq, ddq) @ self._rigid

    def gravity(self, q: Any) -> np.ndarray:
        """G(q): weight minus buoyancy [N m], the bias at rest (what the PID baseline feeds forward)."""
        return self.bias(q, np.zeros(2))

    def __repr__(self) -> str:
        return f"IdentifiedModel({', '.join(f'{n}={v:.4g}' for n, v in self.theta.items())})"


def nominal_model(params: Mapping[str, Any], prefix: str = "") -> ArmModel | IdentifiedModel:
    """A controller's nominal model from flat params: ``IdentifiedModel`` if any ``identified.*`` key
    is given (then all base parameters are required; limits and drag geometry from ``arm.*``,
    ``water.*``), else ``ArmModel(ArmParams.from_params(params))``."""
    arm = ArmParams.from_params(params, prefix)
    given = {k[len(PREFIX):]: v for k, v in params.items() if k.startswith(PREFIX)}
    if not given:
        return ArmModel(arm)
    IDENTIFIED.check_known(params)
    missing = [PREFIX + n for n in NAMES if n not in given]
    if missing:
        raise ConfigError(f"config keys {missing} are missing: an identified model needs every base parameter "
                          f"(the overlay written by `uwarm identify`)")
    return IdentifiedModel({n: IDENTIFIED[PREFIX + n].read(params) for n in NAMES}, arm)
