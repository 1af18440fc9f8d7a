"""What a controller is to the rest of uwarm: one descriptor per law. Pure, and light to import.

A law is a ``uwarm_control.base.Controller`` subclass with ``PARAMS`` (the ``ParamGroup`` of its
own keys) and ``from_params(params, model, dt)`` (built from adrc_node's flat parameters). Its
descriptor says the rest: the name adrc_node, the launcher and the lab tools know it by, its
params file, the search space of the tuning procedure, and one line for the listings. The
registry (``uwarm_control.registry``) finds descriptors by name; docs/adding_a_controller.md
shows one end to end.

``law`` may be the class itself or its ``"module:Class"`` path: the launcher reads names and
files of every controller before it starts a node, and a path lets it do so without importing
numpy or the laws (the built-ins' descriptors are all paths).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from uwarm_core.config import ConfigError

if TYPE_CHECKING:
    from uwarm_core.params import ParamGroup

    from .base import Controller

Gains = Callable[[Mapping[str, list[float]]], dict[str, list[float]]]


class Variable(NamedTuple):
    """One searched dimension: ``name`` for joint ``joint`` in [lo, hi] (searched in log10)."""

    name: str
    joint: int
    lo: float
    hi: float


def per_joint(bounds: Sequence[tuple[str, float, float]], joints: int = 2) -> tuple[Variable, ...]:
    """Each (name, lo, hi) once per joint, in that order: the usual space."""
    return tuple(Variable(name, j, lo, hi) for name, lo, hi in bounds for j in range(joints))


@dataclass(frozen=True)
class TuningSpace:
    """What the one tuning procedure (``uwarm_lab.tuning``) searches for a law.

    ``variables``: the searched dimensions, chosen so that the box is mostly admissible (a
    bandwidth and a damping rather than two coupled gains); ``gains``: their values per joint
    ({name: [joint1, joint2]}) to the law's config keys (None: the variables are the keys);
    ``fixed``: keys set with every point (the ADRC's kinds); ``ringing_max``: the radius the
    linearized loop's oscillatory poles must stay inside over the tuning's delays
    (``sampled.ringing_radius``; 1: stable only).
    """

    variables: tuple[Variable, ...]
    gains: Gains | None = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    ringing_max: float = 1.0

    def overrides(self, values: Mapping[str, list[float]]) -> dict[str, Any]:
        """The config keys of one point of the space (``fixed`` first)."""
        return {**self.fixed, **(self.gains(values) if self.gains is not None else dict(values))}


@dataclass(frozen=True)
class ControllerDescriptor:
    """One controller: ``name`` (adrc_node's ``controller`` value), ``law`` (the class or its
    ``"module:Class"``), ``config_file`` (its params file, section ``adrc_node``: a name in the
    project's config/ or an absolute path, e.g. beside the law's module), ``description`` (one
    line), ``tuning`` (None: not tuned, its gains are fixed)."""

    name: str
    law: str | type
    config_file: str | Path
    description: str
    tuning: TuningSpace | None = None

    @property
    def law_class(self) -> type[Controller]:
        """The law's class, imported on first use; refused unless it keeps the contract."""
        law = self.law
        if isinstance(law, str):
            module, _, attr = law.partition(":")
            try:
                law = getattr(importlib.import_module(module), attr)
            except (ImportError, AttributeError) as exc:
                raise ConfigError(f"controller {self.name!r}: its law {self.law!r} does not load: {exc}") from exc
        from .base import Controller

        if not (isinstance(law, type) and issubclass(law, Controller) and hasattr(law, "PARAMS")
                and hasattr(law, "from_params")):
            raise ConfigError(f"controller {self.name!r}: {self.law!r} is not a uwarm_control.base.Controller "
                              "with PARAMS and from_params(params, model, dt)")
        return law

    @property
    def params(self) -> ParamGroup:
        """The law's own keys (its class's ``PARAMS``)."""
        return self.law_class.PARAMS

    def build(self, params: Mapping[str, Any], model: Any, dt: float) -> Controller:
        """The law from flat parameters (``make_controller`` adds the shared keys' handling)."""
        return self.law_class.from_params(params, model, dt)

    def config_path(self, config_dir: Path) -> Path:
        """Its params file: ``config_dir / config_file`` (an absolute ``config_file`` stays itself)."""
        return Path(config_dir) / self.config_file

    @property
    def config_text(self) -> str:
        """The file as messages name it: ``config/pd_fl.yaml``, or the absolute path."""
        path = Path(self.config_file)
        return str(path) if path.is_absolute() else f"config/{path}"
