"""Dynamics of the planar 2-link underwater arm (Tang et al. 2023, Eq. 1), without ROS.

    tau + w = M(q) q'' + C(q, q') q' + D(q, q', t) q' + G(q)

Vertical plane; q1 from the base x axis, q2 relative to link 1; gravity along
``arm.gravity_direction`` in the base frame (default -y: the paper's simulation frame).
- M: rigid links + reflected actuator inertia on the diagonal + hydrodynamic added mass.
- C: rigid-body Coriolis/centrifugal matrix (Christoffel symbols); the rotor and
  added-mass parts are not in C (rotor inertia is constant; the added-mass velocity
  product is reported with the hydrodynamics, as the paper's D term).
- D q': strip-theory (Morison) forces: drag on the velocity relative to the water (uniform
  current plus linear waves), the flow-acceleration inertia (Froude-Krylov + added mass,
  Cm = 1 + Ca) and the added-mass velocity-product term. Time enters only through waves.
- G: weight minus buoyancy (every strip counted as submerged; see config/arm.yaml).

Strip theory: a strip at distance r along link i has normal unit vector n_i and normal
velocity v_n = n_i . p' = J_n(r) q' with J_n affine in r. Drag per unit length
0.5 rho Cd D |v_rel| v_rel acts along the relative flow; added mass per unit length
m_a = Ca rho pi D^2/4 carries fluid momentum m_a v_n, so its force is m_a d(v_n)/dt =
m_a (J_n q'' + J_n' q'). With that form the fluid kinetic energy is exactly 1/2 q'^T M_A q', so
energy is conserved when drag is off (a test relies on it). The axial (Munk-type) force of a
rotating strip is neglected.

The equations themselves are in ``uwarm_core.kernel`` (compiled with numba); this module turns
parameters into the kernel's coefficient arrays and offers the array API. The same class
serves the simulator and the controllers' nominal models: only the parameters differ.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import catalog
from . import kernel as kn
from .config import ConfigError, load_params
from .params import Param, ParamGroup

WAVE_STRETCHING = ("wheeler", "none")
_MAX_STRIPS = 1000


def _pair(key: str, lo: float, lo_open: bool, default: tuple[float, float] | None, text: str,
          default_doc: str = "") -> Param:
    """Per link (or a 2-vector): two finite numbers above ``lo``."""
    return Param(key, "floats", default, text, lo=lo, lo_open=lo_open, hi_open=True, n=2, default_doc=default_doc)


def _scalar(key: str, default: float, text: str, lo: float = 0.0, lo_open: bool = False,
            hi: float = math.inf) -> Param:
    return Param(key, "float", default, text, lo=lo, hi=hi, lo_open=lo_open, hi_open=math.isinf(hi))


# ArmParams field -> its declaration, in the order they are read. Defaults: the paper's arm and the
# assumptions documented in config/arm.yaml (a test keeps them equal).
_ARM: dict[str, Param] = {
    "joint_names": Param("arm.joint_names", "strs", ("joint1", "joint2"), "the joints' names, as in every "
                         "JointState", n=2, distinct=True),
    "link_mass": _pair("arm.link_mass", 0.0, True, (2.38, 1.96), "link masses, actuator housings included [kg]"),
    "link_length": _pair("arm.link_length", 0.0, True, (0.32, 0.32), "link lengths, D-H a_i [m]"),
    "link_com": _pair("arm.link_com", 0.0, False, None, "joint to centre of mass, at most the link length [m]",
                      "mid-link"),
    "link_izz": _pair("arm.link_izz", 0.0, True, (0.0198, 0.0168), "link inertias about the centre of mass "
                      "[kg m^2]"),
    "rotor_inertia": _pair("arm.rotor_inertia", 0.0, False, catalog.ROTOR_INERTIA, "output-side rotor inertias, on M's "
                           "diagonal [kg m^2]"),
    "torque_limit": _pair("arm.torque_limit", 0.0, True, catalog.PEAK_TORQUE_NM, "maximum joint torques: every "
                          "command's saturation [N m]"),
    "torque_rate_limit": _pair("arm.torque_rate_limit", 0.0, True, (280.0, 110.0), "torque slew limits of every "
                               "command [N m/s]"),
    "continuous_torque": _pair("arm.continuous_torque", 0.0, True, catalog.CONTINUOUS_TORQUE_NM, "allowable "
                               "continuous torques, for warnings [N m]"),
    "gravity_direction": _pair("arm.gravity_direction", -math.inf, False, (0.0, -1.0), "direction of gravity "
                               "in the base frame, non-zero"),
    "link_diameter": _pair("water.link_diameter", 0.0, True, (0.06, 0.06), "link diameters (cylinders): "
                           "buoyancy, drag, added mass [m]"),
    "drag_coefficient": _pair("water.drag_coefficient", 0.0, False, (1.1, 1.1), "cross-flow drag coefficients "
                              "Cd"),
    "added_mass_coefficient": _pair("water.added_mass_coefficient", 0.0, False, (1.0, 1.0), "added-mass "
                                    "coefficients Ca"),
    "current_velocity": _pair("water.current_velocity", -math.inf, False, (0.0, 0.0), "uniform water velocity "
                              "in the base frame [m/s]"),
    "gravity": _scalar("arm.gravity", 9.81, "gravitational acceleration [m/s^2]"),
    "water_density": _scalar("water.density", 1000.0, "water density [kg/m^3]"),
    "water_depth": _scalar("water.depth", 1.5, "still-water depth, with waves [m]", lo_open=True),
    "joint1_depth": _scalar("water.joint1_depth", 0.0, "joint 1's axis below the still-water level [m]"),
    "wave_height": _scalar("water.waves.height", 0.1, "wave height, crest to trough, below breaking [m]"),
    "wave_frequency": _scalar("water.waves.frequency_hz", 0.5, "wave frequency [Hz]", lo_open=True),
    "wave_phase": _scalar("water.waves.phase", 0.0, "wave phase above joint 1 at t = 0 [rad]", lo=-math.inf),
    "wave_heading": _scalar("water.waves.heading_deg", 0.0, "waves' travel from the arm plane's horizontal "
                            "axis [deg]", lo=-180.0, hi=180.0),
    "water_enabled": Param("water.enabled", "bool", True, "water: buoyancy, drag, added mass (false: vacuum)"),
    "waves_enabled": Param("water.waves.enabled", "bool", False, "linear (Airy) waves on a free surface"),
    "wave_stretching": Param("water.waves.stretching", "str", "wheeler", "wheeler: kinematics stretched to the "
                             "surface; none: linear theory to the still-water level", choices=WAVE_STRETCHING),
    "strips": Param("water.strips", "int", 16, "Gauss-Legendre strips per link", lo=1, hi=_MAX_STRIPS),
}
ARM = ParamGroup("the arm and the water (uwarm_core.model.ArmParams)", tuple(_ARM.values()), "arm/water",
                 ("arm.", "water."))
_PAIRS = tuple(name for name, p in _ARM.items() if p.type == "floats")
_OTHERS = tuple(name for name, p in _ARM.items() if p.type != "floats" and name != "joint_names")


def _read(params: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """Validated field values from flat dotted params; errors name the (prefixed) key."""
    group = ARM.with_prefix(prefix)
    group.check_known(params)

    def decl(name: str) -> Param:
        return group[prefix + _ARM[name].name]

    out: dict[str, Any] = {"joint_names": tuple(decl("joint_names").read(params))}
    for name in _PAIRS:
        # link_com's default: homogeneous links (paper Sect. 2)
        default = tuple(0.5 * x for x in out["link_length"]) if name == "link_com" else decl(name).default
        out[name] = tuple(decl(name).read(params, default))
    for i, (com, length) in enumerate(zip(out["link_com"], out["link_length"], strict=True)):
        if com > length:
            raise ConfigError(f"config key '{prefix}arm.link_com[{i}]' = {com} is out of range; "
                              f"allowed range [0, {length:g}] (the link length)")
    if math.hypot(*out["gravity_direction"]) < 1e-9:
        raise ConfigError(f"config key '{prefix}arm.gravity_direction' = {list(out['gravity_direction'])} "
                          "must be a non-zero 2-vector (the direction of gravity in the base frame)")
    for name in _OTHERS:
        out[name] = decl(name).read(params)

    if out["waves_enabled"] and out["water_enabled"]:
        reach = sum(out["link_length"])
        if out["joint1_depth"] + reach > out["water_depth"]:
            raise ConfigError(f"config key '{prefix}water.depth' = {out['water_depth']:g} m is too shallow: "
                              f"joint 1 at {out['joint1_depth']:g} m plus the arm's reach {reach:g} m "
                              "must stay above the bottom")
        if out["gravity"] <= 0.0:
            raise ConfigError(f"config key '{prefix}arm.gravity' must be > 0 for waves (dispersion relation)")
        length = 2.0 * math.pi / wave_number(2.0 * math.pi * out["wave_frequency"], out["water_depth"],
                                             out["gravity"])
        limit = min(length / 7.0, 0.78 * out["water_depth"])
        if out["wave_height"] > limit:
            raise ConfigError(f"config key '{prefix}water.waves.height' = {out['wave_height']:g} m is out of "
                              f"range; allowed range [0, {limit:.3g}] (a wave breaks beyond H/L = 1/7 or "
                              "H = 0.78 d; linear theory is not valid there)")
    return out


def wave_number(omega: float, depth: float, g: float) -> float:
    """k solving the linear dispersion relation omega^2 = g k tanh(k d) (Newton from deep water)."""
    k = max(omega * omega / g, omega / math.sqrt(g * depth))
    for _ in range(100):
        th = math.tanh(k * depth)
        f = g * k * th - omega * omega
        df = g * th + g * k * depth * (1.0 - th * th)
        step = f / df
        k -= step
        if abs(step) <= 1e-15 * k:
            break
    return k


def _frozen(values: Sequence[float]) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


def _default(name: str) -> Callable[[], np.ndarray]:
    """Dataclass default factory: the declared default as a read-only array."""
    return lambda: _frozen(_ARM[name].default or ())


@dataclass(frozen=True, eq=False)  # eq=False: ndarray fields make generated __eq__/__hash__ meaningless
class ArmParams:
    """Validated physical parameters; per-link values are read-only float arrays of shape (2,).

    Direct construction (and ``dataclasses.replace``) takes sequences too and is validated like
    ``from_params``. link_com: joint -> COM distance (None: mid-link); link_izz: about the COM;
    rotor_inertia: output side, added to M's diagonal; continuous_torque: for warnings only;
    gravity_direction: of gravity in the base frame (normalized by the model);
    current_velocity: uniform water velocity in the base frame (drag is relative to it);
    water_depth, joint1_depth and wave_*: linear waves on a free surface joint1_depth above
    joint 1, used only when waves_enabled (otherwise the water is unbounded).
    """

    joint_names: tuple[str, str] = _ARM["joint_names"].default
    link_mass: np.ndarray = field(default_factory=_default("link_mass"))
    link_length: np.ndarray = field(default_factory=_default("link_length"))
    link_com: np.ndarray | None = None
    link_izz: np.ndarray = field(default_factory=_default("link_izz"))
    rotor_inertia: np.ndarray = field(default_factory=_default("rotor_inertia"))
    torque_limit: np.ndarray = field(default_factory=_default("torque_limit"))
    torque_rate_limit: np.ndarray = field(default_factory=_default("torque_rate_limit"))
    continuous_torque: np.ndarray = field(default_factory=_default("continuous_torque"))
    gravity: float = _ARM["gravity"].default
    gravity_direction: np.ndarray = field(default_factory=_default("gravity_direction"))
    water_enabled: bool = _ARM["water_enabled"].default
    water_density: float = _ARM["water_density"].default
    link_diameter: np.ndarray = field(default_factory=_default("link_diameter"))
    drag_coefficient: np.ndarray = field(default_factory=_default("drag_coefficient"))
    added_mass_coefficient: np.ndarray = field(default_factory=_default("added_mass_coefficient"))
    strips: int = _ARM["strips"].default
    current_velocity: np.ndarray = field(default_factory=_default("current_velocity"))
    water_depth: float = _ARM["water_depth"].default
    joint1_depth: float = _ARM["joint1_depth"].default
    waves_enabled: bool = _ARM["waves_enabled"].default
    wave_height: float = _ARM["wave_height"].default
    wave_frequency: float = _ARM["wave_frequency"].default
    wave_phase: float = _ARM["wave_phase"].default
    wave_heading: float = _ARM["wave_heading"].default
    wave_stretching: str = _ARM["wave_stretching"].default

    def __post_init__(self) -> None:
        raw = {p.name: getattr(self, name) for name, p in _ARM.items() if getattr(self, name) is not None}
        for name, value in _read(raw, "").items():
            object.__setattr__(self, name, _frozen(value) if name in _PAIRS else value)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], prefix: str = "") -> ArmParams:
        """From flat dotted keys (``arm.link_mass``, ``water.strips``, ...), as produced by
        ``uwarm_core.config.load_params``. Missing keys take the paper's arm; ``prefix`` lets a
        node keep a second arm (e.g. a controller's nominal model) under ``prefix + 'arm.'``."""
        return cls(**_read(params, prefix))

    @classmethod
    def from_file(cls, path: str | Path, node: str = "/**", prefix: str = "") -> ArmParams:
        """From a ROS 2 params file: section ``/**`` (plus ``node``'s section if given)."""
        return cls.from_params(load_params(path, node), prefix)


def _pair(x: Any, name: str) -> tuple[float, float]:
    try:
        a, b = x
        return float(a), float(b)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be 2 numbers, got {x!r}") from exc


def _trig(q1: float, q2: float) -> tuple[float, float, float, float, float, float]:
    return (math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2), math.sin(q1 + q2), math.cos(q1 + q2))


@functools.lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """numpy's n-point Gauss-Legendre nodes and weights on [-1, 1], read-only: every arm built (two a
    study run: the plant's and the controller's) asks for the same few."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


class ArmModel:
    """Closed-form 2x2 terms and Gauss-Legendre strips, as coefficient arrays for ``kernel``.

    ``kernel_params`` (P), ``strip_r`` (R), ``strip_drag`` (KD) and ``strip_inertia`` (KI) are
    what the compiled kernels take; the methods below are the array API on top of them.
    """

    def __init__(self, params: ArmParams) -> None:
        self.params = params
        self.joint_names = params.joint_names
        self.torque_limit = params.torque_limit.copy()
        self.torque_rate_limit = params.torque_rate_limit.copy()
        self.continuous_torque = params.continuous_torque.copy()

        m1, m2 = params.link_mass.tolist()
        l1, l2 = params.link_length.tolist()
        c1, c2 = params.link_com.tolist()
        i1, i2 = params.link_izz.tolist()
        r1, r2 = params.rotor_inertia.tolist()
        g = params.gravity
        a1 = l1  # joint 2 sits at the tip of link 1 (D-H a1, Table 2)
        P = np.zeros(kn.N_P)

        # Rigid M = [[p1 + p2 + 2 p3 cos q2, p2 + p3 cos q2], [., p2]] (+ rotors on the diagonal)
        p1 = i1 + m1 * c1 * c1 + m2 * a1 * a1
        p2 = i2 + m2 * c2 * c2
        p3 = m2 * a1 * c2
        P[kn.P3], P[kn.A1] = p3, a1

        water = params.water_enabled
        rho = params.water_density if water else 0.0
        area = math.pi * params.link_diameter**2 / 4.0  # cross-section of the cylinder model
        buoyant_mass = rho * area * params.link_length  # displaced water, centre at mid-link
        m_a = params.added_mass_coefficient * rho * area  # added mass per unit length

        # Potential V = -(k1 g.e1 + k2 g.e12), g the unit gravity direction. Buoyancy at mid-link.
        P[kn.K1] = g * (m1 * c1 - buoyant_mass[0] * l1 / 2.0) + g * (m2 - buoyant_mass[1]) * a1
        P[kn.K2] = g * (m2 * c2 - buoyant_mass[1] * l2 / 2.0)
        gx, gy = params.gravity_direction.tolist()
        norm = math.hypot(gx, gy)
        gx, gy = (gx, gy) if norm == 1.0 else (gx / norm, gy / norm)
        P[kn.GX], P[kn.GY] = gx, gy
        # Up = -g; the in-plane horizontal is up turned by -90 deg ((1, 0) for the default frame).
        P[kn.UPX], P[kn.UPY] = -gx, -gy
        P[kn.HX], P[kn.HY] = -gy, gx

        # Strips: Gauss-Legendre nodes r and weights dr on [0, l_i] (exact for the polynomial
        # added-mass integrals with n >= 2; drag |v|v has a kink where v_n = 0).
        x, w = _gauss_legendre(params.strips)
        lengths = params.link_length[:, None]
        r = 0.5 * lengths * (x + 1.0)  # (2, N)
        dr = 0.5 * lengths * w
        # Added-mass moments sum(m_a r^k dr): J_n = [r, 0] on link 1, [a1 cos q2 + r, r] on link 2.
        s0 = m_a[1] * dr[1].sum()
        s1 = m_a[1] * (dr[1] * r[1]).sum()
        s2 = m_a[1] * (dr[1] * r[1] ** 2).sum()
        a_link1 = m_a[0] * (dr[0] * r[0] ** 2).sum()
        P[kn.AM0], P[kn.AM1] = s0, s1
        # M as polynomials in cos q2: M11 = m11[0] + m11[1] c + m11[2] c^2, M12 = m12[0] + m12[1] c
        P[kn.M11_0] = p1 + p2 + r1 + float(a_link1 + s2)
        P[kn.M11_1] = 2.0 * (p3 + a1 * float(s1))
        P[kn.M11_2] = a1 * a1 * float(s0)
        P[kn.M12_0], P[kn.M12_1] = p2 + float(s2), p3 + a1 * float(s1)
        P[kn.M22] = p2 + r2 + float(s2)

        # Strip coefficients with the quadrature weight folded in: drag 0.5 rho Cd D dr, flow
        # inertia rho A (1 + Ca) dr (Froude-Krylov + added mass of the flow acceleration).
        kd = 0.5 * rho * params.drag_coefficient * params.link_diameter
        self.strip_r = np.ascontiguousarray(r)
        self.strip_drag = np.ascontiguousarray(kd[:, None] * dr)
        self.strip_inertia = np.ascontiguousarray((rho * area * (1.0 + params.added_mass_coefficient))[:, None] * dr)
        P[kn.DRAG] = float(water and bool(np.any(kd > 0.0)))
        P[kn.CX], P[kn.CY] = params.current_velocity.tolist()

        self.waves_enabled = bool(water and params.waves_enabled)
        self.wave_number = 0.0
        if self.waves_enabled:
            omega = 2.0 * math.pi * params.wave_frequency
            k = wave_number(omega, params.water_depth, g)
            heading = math.radians(params.wave_heading)
            self.wave_number = k
            P[kn.WAVES], P[kn.WHEELER] = 1.0, float(params.wave_stretching == "wheeler")
            P[kn.AMP], P[kn.OMEGA], P[kn.WAVENUM] = 0.5 * params.wave_height, omega, k
            P[kn.KX], P[kn.COS_HEADING], P[kn.SIN_HEADING] = k * math.cos(heading), math.cos(heading), math.sin(heading)
            P[kn.DEPTH], P[kn.JOINT1_DEPTH], P[kn.PHASE] = params.water_depth, params.joint1_depth, params.wave_phase
            P[kn.INV_SINH_KD] = 1.0 / math.sinh(k * params.water_depth)
        P.setflags(write=False)
        self.kernel_params = P
        self._a1 = a1

    # ----------------------------------------------------------------- array API
    def forward_kinematics(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """Elbow and tip positions (x, y) in the base frame [m]."""
        q1, q2 = _pair(q, "q")
        l1, l2 = self.params.link_length.tolist()
        ex, ey = l1 * math.cos(q1), l1 * math.sin(q1)
        return np.array((ex, ey)), np.array((ex + l2 * math.cos(q1 + q2), ey + l2 * math.sin(q1 + q2)))

    def mass_matrix(self, q: Any) -> np.ndarray:
        """M(q): rigid links + actuator rotors + added mass (water only); SPD."""
        m11, m12, m22 = kn.mass(self.kernel_params, math.cos(_pair(q, "q")[1]))
        return np.array(((m11, m12), (m12, m22)))

    def coriolis_matrix(self, q: Any, dq: Any) -> np.ndarray:
        """Rigid-body C(q, q') from Christoffel symbols (M' - 2C is skew)."""
        dq1, dq2 = _pair(dq, "dq")
        h = self.kernel_params[kn.P3] * math.sin(_pair(q, "q")[1])
        return np.array(((-h * dq2, -h * (dq1 + dq2)), (h * dq1, 0.0)))

    def gravity(self, q: Any) -> np.ndarray:
        """G(q): weight minus buoyancy [N m]."""
        s1, c1, _, _, s12, c12 = _trig(*_pair(q, "q"))
        return np.array(kn.gravity(self.kernel_params, s1, c1, s12, c12))

    def hydro_force(self, q: Any, dq: Any, water_velocity: Any = None, t: float = 0.0) -> np.ndarray:
        """D(q, q', t) q': every hydrodynamic generalized force but buoyancy and the added mass's
        M q'' part, on the left of Eq. 1 (a driving flow gives negative values).

        Drag on the velocity relative to the water, the waves' inertia force at time ``t`` and
        the added-mass velocity product. ``water_velocity`` replaces the configured uniform
        current (waves, if enabled, still add to it). Zero in vacuum.
        """
        q1, q2 = _pair(q, "q")
        dq1, dq2 = _pair(dq, "dq")
        P = self.kernel_params
        cx, cy = (P[kn.CX], P[kn.CY]) if water_velocity is None else _pair(water_velocity, "water_velocity")
        return np.array(kn.hydro(P, self.strip_r, self.strip_drag, self.strip_inertia, *_trig(q1, q2),
                                dq1, dq2, cx, cy, float(t)))

    def water_flow(self, point: Any, t: float = 0.0) -> tuple[np.ndarray, np.ndarray, bool]:
        """Water velocity and (local) acceleration at a base-frame point, and whether it is wet.

        Current plus waves; the in-plane components only (waves heading off the arm's plane also
        move the water across it, which loads the links but gives no joint torque)."""
        px, py = _pair(point, "point")
        P = self.kernel_params
        vel, acc, wet = np.array((P[kn.CX], P[kn.CY])), np.zeros(2), True
        if self.waves_enabled:
            vx, vy, ax, ay, _, w = kn.waves(P, px, py, float(t))
            wet = w != 0.0
            vel, acc = vel + np.array((vx, vy)), np.array((ax, ay))
        return vel, acc, wet

    def bias(self, q: Any, dq: Any, t: float = 0.0) -> np.ndarray:
        """C q' + D q' + G, so that M q'' + bias = tau + w."""
        return (self.coriolis_matrix(q, dq) @ np.asarray(dq, float) + self.hydro_force(q, dq, t=t)
                + self.gravity(q))

    def forward_dynamics(self, q: Any, dq: Any, tau: Any, t: float = 0.0) -> np.ndarray:
        """q'' from M q'' = tau - bias (tau is the total joint torque, disturbance included)."""
        return np.array(kn.accel(self.kernel_params, self.strip_r, self.strip_drag, self.strip_inertia,
                                *_pair(q, "q"), *_pair(dq, "dq"), *_pair(tau, "tau"), float(t)))

    def inverse_dynamics(self, q: Any, dq: Any, ddq: Any, t: float = 0.0) -> np.ndarray:
        """tau = M q'' + bias (computed-torque style controllers)."""
        return self.mass_matrix(q) @ np.asarray(ddq, float) + self.bias(q, dq, t)

    def energy(self, q: Any, dq: Any) -> float:
        """1/2 q'^T M q' + V(q) (net of buoyancy; V = 0 with both links across gravity).
        Conserved with zero torque in vacuum, or in still water with zero drag."""
        q1, q2 = _pair(q, "q")
        dq1, dq2 = _pair(dq, "dq")
        m11, m12, m22 = kn.mass(self.kernel_params, math.cos(q2))
        kinetic = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
        s1, c1, _, _, s12, c12 = _trig(q1, q2)
        return kinetic + kn.potential(self.kernel_params, s1, c1, s12, c12)
