"""Every uwarm controller behind one contract (base.py), built by name, no ROS.

    from uwarm_control.controllers import make_controller
    ctrl = make_controller("adrc", dt=0.05)   # or "pd_fl", "csmc", "adrc_paper": the project's files
    ctrl.reset(q0)
    tau = ctrl.update(q, dq, qd, dqd, ddqd)

From a plain shell: ``source scripts/env.sh`` (after ``make setup``) puts the packages on
sys.path through the colcon overlay; or add ``src/uwarm_core`` and ``src/uwarm_control`` to
PYTHONPATH.

Names:

- ``adrc``: the ADRC of config/adrc.yaml (tuned linear ESO + linear law at 20 Hz).
- ``adrc_paper``: the paper's ADRC, Table 3 gains, nonlinear ESO, fhan (the code defaults of
  ``AdrcConfig`` with the 20 Hz choices documented there); only ``rho`` and the arm are taken
  from the config.
- ``pd_fl``: feedback-linearized PD on the nominal model (``PdFl``), config/pd_fl.yaml.
- ``csmc``: continuous sliding-mode control on the nominal model (``Csmc``), config/csmc.yaml.

The nominal model is the arm of the config (``arm.*`` / ``water.*`` keys, config/arm.yaml's
``/**`` section, ``ArmParams.from_params``), or an identified overlay's (``identified.*`` keys,
``uwarm_core.identified.nominal_model``, docs/commissioning.md); ``rho`` (Eq. 18) scales its inertia matrix in
every controller that uses it: ``tau = rho M(q) v + ...``. The saturation is the model's
torque limit for all.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError, control_rate_hz, load_params
from uwarm_core.identified import IDENTIFIED, nominal_model
from uwarm_core.model import ARM
from uwarm_core.params import RATE, Param, ParamGroup
from uwarm_core.paths import config_dir

from .adrc import _PREFIXES as ADRC_PREFIXES
from .adrc import ADRC, Adrc, AdrcConfig
from .base import BUMPLESS_TAU, RHO, Controller, bumpless_tau, sampled_pd_limit

CONTROLLERS = ("adrc", "adrc_paper", "pd_fl", "csmc")
CONFIG_FILES = {"adrc": "adrc.yaml", "adrc_paper": "adrc.yaml", "pd_fl": "pd_fl.yaml", "csmc": "csmc.yaml"}
# The keys that hold a controller's own gains: a params file without any is not its file.
OWN_PREFIXES = {"adrc": ADRC_PREFIXES, "pd_fl": ("pd_fl.",), "csmc": ("csmc.",)}
SHARED = ParamGroup("every controller (uwarm_control.base)", (RHO, RATE, BUMPLESS_TAU))
SHARED_KEYS = SHARED.names
NODE = "adrc_node"  # adrc_node hosts every controller: the files' section
_GAIN_MAX = 1e6


def _gain(key: str, default: tuple[float, float], text: str) -> Param:
    """A baseline's per-joint gain in (0, 1e6]; settable while the node runs."""
    return Param(key, "floats", default, text, lo=0.0, hi=_GAIN_MAX, lo_open=True, n=2, read_only=False)


def known_keys() -> frozenset[str]:
    """Every key the controllers read, but the nominal arm's (``arm.*``, ``water.*``: config/arm.yaml)."""
    return frozenset(name for group in CONTROLLER_GROUPS if group is not ARM for name in group.names)


def _gains(params: Mapping[str, Any], group: ParamGroup, key: str, n: int) -> np.ndarray:
    return np.array(group[key].read(params, n=n))


class _ModelBased(Controller):
    """Shared by the baselines: ``tau = rho M(q) v + bias(q, dq)`` from the nominal ArmModel."""

    def __init__(self, model: Any, dt: float, rho: float, n: int, blend_tau_s: float) -> None:
        super().__init__(model, dt, n, blend_tau_s)
        self.rho = rho
        self.internals: dict[str, np.ndarray] = {}

    def _torque(self, q: np.ndarray, dq: np.ndarray, v: np.ndarray) -> np.ndarray:
        # ArmModel.inverse_dynamics is M v + bias; rho scales only M (Eq. 18), so use its parts.
        return self.rho * (self.model.mass_matrix(q) @ v) + self.model.bias(q, dq)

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
                 blend_tau_s: float = 0.25) -> None:
        super().__init__(model, dt, rho, n, blend_tau_s)
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (n,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (n,)).copy()
        self._check_sampled(self.kp, self.kd, "'pd_fl.kp', 'pd_fl.kd'", "lower pd_fl.kd or pd_fl.kp")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> PdFl:
        g = cls.PARAMS
        g.check_known(params)
        return cls(model, dt, _gains(params, g, "pd_fl.kp", n), _gains(params, g, "pd_fl.kd", n), RHO.read(params),
                   n, bumpless_tau(params))

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        e = qd - q
        de = dqd - dq
        v = ddqd + self.kd * de + self.kp * e
        self.internals = {"error": e, "derror": de, "v": v}
        return self._torque(q, dq, v)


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
                 rho: float = 1.0, n: int = 2, blend_tau_s: float = 0.25) -> None:
        super().__init__(model, dt, rho, n, blend_tau_s)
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
                   bumpless_tau(params))

    def _compute(self, q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray,
                 ddqd: np.ndarray) -> np.ndarray:
        e = qd - q
        de = dqd - dq
        s = de + self.lam * e
        x = s / self.phi
        psi = np.tanh(x) if self.tanh else np.clip(x, -1.0, 1.0)
        v = ddqd + self.lam * de + self.k * psi
        self.internals = {"error": e, "derror": de, "s": s, "v": v}
        return self._torque(q, dq, v)


# What make_controller reads, every controller's and the nominal arm (adrc_node hosts them all).
CONTROLLER_GROUPS = (SHARED, ADRC, PdFl.PARAMS, Csmc.PARAMS, ARM, IDENTIFIED)


def _load(config: str | Path | Mapping[str, Any] | None, name: str) -> dict[str, Any]:
    if config is None:
        # adrc_node's view of the project: arm.yaml and every controller file (the shared rho is
        # in adrc.yaml), so make_controller(name) is the node's controller `name`.
        cfg = config_dir()
        return load_params([cfg / "arm.yaml", *(cfg / f for f in dict.fromkeys(CONFIG_FILES.values()))], NODE)
    if isinstance(config, Mapping):
        return dict(config)
    path = Path(config)
    arm = path.parent / "arm.yaml"  # the nominal model: the arm file beside the controller's
    files = [arm, path] if arm.is_file() and arm.resolve() != path.resolve() else [path]
    params = load_params(files, NODE)
    own = OWN_PREFIXES.get(name)
    if own and not any(k.startswith(own) for k in params):
        # e.g. make_controller("pd_fl", config="config/adrc.yaml") ran on default gains, unnoticed.
        raise ConfigError(f"{path} has no {name} gains (keys {', '.join(p + '*' for p in own)}); its file is "
                          f"config/{CONFIG_FILES[name]}, or omit config= for the project's files")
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
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; known controllers: {list(CONTROLLERS)}")
    params = {**_load(config, name), **(overrides or {})}
    if dt is None:
        dt = 1.0 / control_rate_hz(params)
    elif isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"control period dt = {dt!r} is out of range; allowed range (0, inf)")
    if model is None:
        model = nominal_model(params)
    if name == "adrc_paper":
        # The paper's gains and kinds: drop the file's ADRC keys, keep rho (and the arm).
        params = {k: v for k, v in params.items()
                  if not k.startswith(ADRC_PREFIXES) and not k.startswith("reference.")}
    if name in ("adrc", "adrc_paper"):
        ctrl: Controller = Adrc(AdrcConfig.from_params(params), model, dt)
        ctrl.name = name
        return ctrl
    if name == "pd_fl":
        return PdFl.from_params(params, model, dt)
    return Csmc.from_params(params, model, dt)
