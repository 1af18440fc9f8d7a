"""Every uwarm controller behind one contract (base.py), built by name, no ROS.

    from uwarm_control.controllers import make_controller
    ctrl = make_controller("adrc", dt=0.05)   # or "pd_fl", "csmc", "adrc_paper": the project's files
    ctrl.reset(q0)
    tau = ctrl.update(q, dq, qd, dqd, ddqd)

From a plain shell: ``source scripts/env.sh`` (after ``make setup``) puts the packages on
sys.path through the colcon overlay; or add ``src/uwarm_core`` and ``src/uwarm_control`` to
PYTHONPATH.

Names: ``uwarm_control.registry.names()``. The six built-ins (uwarm_control.builtin_laws) are
``adrc`` (config/adrc.yaml's tuned linear ADRC), ``adrc_paper`` (the paper's Table 3,
uwarm_control.adrc_paper), and the baselines: ``pd_fl`` (``PdFl``) and ``csmc`` (``Csmc``) in
uwarm_control.model_based, ``pid_fl`` (``PidFl``) and ``pid`` (``Pid``, the industrial default) in
uwarm_control.integral_laws, each with its file config/NAME.yaml; other packages add theirs
(docs/adding_a_controller.md).

The nominal model is the arm of the config (``arm.*`` / ``water.*`` keys, config/arm.yaml's
``/**`` section, ``ArmParams.from_params``), or an identified overlay's (``identified.*`` keys,
``uwarm_core.identified.nominal_model``, docs/commissioning.md); ``rho`` (Eq. 18) scales its inertia matrix in
every controller that uses it: ``tau = rho M(q) v + ...``. The saturation is the model's
torque limit for all.

Friction feedforward: every controller adds the nominal friction on the reference velocity,
``tau_ff = Fc tanh(dqd / w_s) + b dqd`` (``friction.*`` keys, config/arm.yaml;
``uwarm_core.friction.NominalFriction``), to its torque before the contract's limits. Zero (the
default) adds nothing. ADRC's observer is told it: see ``Adrc``; the baselines' share of it:
``model_based.ModelBased``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from uwarm_core.config import ConfigError, control_rate_hz, load_params, period_s
from uwarm_core.friction import FRICTION
from uwarm_core.identified import IDENTIFIED, nominal_model
from uwarm_core.model import ARM
from uwarm_core.params import RATE, ParamGroup
from uwarm_core.paths import config_dir

from . import registry
from .base import BUMPLESS_TAU, COMMAND_DELAY, RHO, Controller
from .descriptor import ControllerDescriptor

SHARED = ParamGroup("every controller (uwarm_control.base)", (RHO, RATE, BUMPLESS_TAU, COMMAND_DELAY))
NODE = "adrc_node"  # adrc_node hosts every controller: the files' section


def controller_groups() -> tuple[ParamGroup, ...]:
    """What make_controller reads: the shared keys, every registered law's own (each group once), the
    nominal friction and arm (adrc_node hosts them all)."""
    laws = dict.fromkeys(d.params for d in registry.descriptors())
    return (SHARED, *laws, FRICTION, ARM, IDENTIFIED)


def known_keys() -> frozenset[str]:
    """Every key the controllers read, but the nominal arm's (``arm.*``, ``water.*``: config/arm.yaml)."""
    return frozenset(name for group in controller_groups() if group is not ARM for name in group.names)


def controller_params(cfg: Path, controller_config: str | Path | None = None,
                      overrides: Mapping[str, Any] | None = None, scenario_file: Path | None = None) -> dict[str, Any]:
    """adrc_node's parameters, as the sim profile gives them: arm.yaml + every controller file
    (adrc_node hosts them all), or arm.yaml + ``controller_config``; then the scenario (its
    ``/**`` section: the arm's mounting); ``overrides`` last."""
    files = [cfg / "arm.yaml"]
    if controller_config is not None:
        files.append(Path(controller_config))
    else:
        files += [f for f in registry.config_files(cfg) if f.is_file()]
    if scenario_file is not None:
        files.append(scenario_file)
    return {**load_params(files, "adrc_node"), **(overrides or {})}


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
