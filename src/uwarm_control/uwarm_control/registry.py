"""Every controller by name: the built-ins, then those other packages declare. Pure, light to import.

As the driver's transports (uwarm_driver.transport) and python-can's interfaces, a controller is
found by name: uwarm's own six (uwarm_control.builtin_laws) first, then the
``uwarm_control.controllers`` entry points, each naming a ``ControllerDescriptor``::

    # setup.py of another package
    entry_points={"uwarm_control.controllers": ["my_law = my_pkg.my_law:CONTROLLER"]}

Everything that lists controllers asks here: ``make_controller``, adrc_node's switchable set and
its ``controller`` choices, the launcher's choices and the profiles' params files
(``${controller_files}``), the tuner, the robustness study, ``uwarm experiment``, ``uwarm
margins`` and docs/parameters.md. The installed packages do not change under a running process,
so the entry points are read once per process. An entry point with a built-in's name is ignored
(with a warning): a package cannot replace uwarm's own laws.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from functools import cache
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from uwarm_core.config import ConfigError

from .builtin_laws import BUILTIN
from .descriptor import ControllerDescriptor

ENTRY_POINTS = "uwarm_control.controllers"
DEFAULT = "adrc"

log = logging.getLogger("uwarm_control.registry")
_BUILTIN = {d.name: d for d in BUILTIN}
BUILTIN_NAMES = tuple(_BUILTIN)  # uwarm's own six, whatever else is installed


@cache
def _declared() -> dict[str, EntryPoint]:
    """The entry points by name, read once a process (a scan reads every distribution's metadata)."""
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=ENTRY_POINTS):
        if ep.name in _BUILTIN:
            log.warning("controller entry point %s = %s ignored: %r is a built-in controller", ep.name, ep.value,
                        ep.name)
        else:
            found.setdefault(ep.name, ep)
    return found


def names() -> tuple[str, ...]:
    """Every controller's name, the built-ins first (nothing is imported to list them)."""
    return (*_BUILTIN, *_declared())


@cache
def descriptor(name: str) -> ControllerDescriptor:
    """The descriptor of ``name``; an unknown name is refused with the known ones."""
    if name in _BUILTIN:
        return _BUILTIN[name]
    ep = _declared().get(name)
    if ep is None:
        raise ConfigError(f"unknown controller {name!r}; known controllers: {list(names())}")
    try:
        found = ep.load()
    except Exception as exc:  # a broken plug-in is named, whatever its import raised
        raise ConfigError(f"controller {name!r} (entry point {ep.value}) does not load: "
                          f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(found, ControllerDescriptor) or found.name != name:
        raise ConfigError(f"controller entry point {name} = {ep.value} must name a "
                          f"uwarm_control.descriptor.ControllerDescriptor called {name!r}, got {found!r}")
    return found


def descriptors() -> tuple[ControllerDescriptor, ...]:
    """Every controller's descriptor, in ``names()`` order."""
    return tuple(descriptor(n) for n in names())


def tuned() -> tuple[str, ...]:
    """The controllers the tuning procedure searches (those with a tuning space): the compared set."""
    return tuple(d.name for d in descriptors() if d.tuning is not None)


def check(given: Iterable[str], what: str = "controllers") -> list[str]:
    """``given`` as a list, every name known (else a ConfigError naming the unknown and the known)."""
    given = list(given)
    known = names()
    bad = [x for x in given if x not in known]
    if bad:
        raise ConfigError(f"unknown {what} {bad}; known: {list(known)}")
    return given


def parse(text: str) -> list[str]:
    """A comma-separated list of controller names (``--controllers a,b``), checked."""
    return check(x.strip() for x in text.split(",") if x.strip())


def config_files(config_dir: Path) -> list[Path]:
    """Every controller's params file, each once, in order: what adrc_node, hosting them all, reads
    after config/arm.yaml."""
    return list(dict.fromkeys(d.config_path(config_dir) for d in descriptors()))
