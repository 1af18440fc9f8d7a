"""Launch profiles: declarative node graphs in YAML, shared by ``uwarm launch`` and ``ros2 launch``.

A profile (``config/profiles/NAME.yaml``) lists nodes with package, executable, params files,
inline parameters and remaps; ``${var}`` substitutions come from the profile's ``args``
defaults and the command line. A node with ``when: "${arg}"`` is in the graph only if the
argument is true (``--arg live=true`` adds the live bridge); anything but true or false is
refused.

What a node's death does and how a graph stops: ``required`` (default true) nodes keep the arm
engaged, and the death of one stops the graph; ``restart: {max: N, backoff_s: S}`` (the recorder)
is started again instead, and is not required; the ``plant: true`` node (sim_node, driver_node) is
disarmed through ``/plant/disarm`` before anything stops, and stops after the nodes in its
``stop_after`` (those that command it). The rest stop in reverse start order.

This module only reads and checks; it starts nothing, so the ROS launch file and the uwarm
launcher build the same graph from the same code.

An argument whose default is ``null`` is unset unless given: an inline parameter that is exactly
that argument is then left out, so the node's params files decide (the rig's port comes from
config/driver.yaml unless ``--arg rs232_port=...``). Beside the arguments a profile may use
``${config}`` (its config/ directory), ``${scenario_duration_s}``, and this graph's own names on
the host, from the ROS domain (``graph_names``): ``${graph}`` and ``${graph_dir}``. Two graphs on
two domains never share them; two on one domain would cross-talk over DDS anyway, and are then
refused by the hardware they would share. An entry ``${controller_files}`` of a node's ``params``
stands for every registered controller's params file (uwarm_control.registry), in its place: the
node that hosts the controllers gets the files of those other packages add too.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml
from uwarm_core.config import ConfigError, load_params, load_yaml
from uwarm_core.paths import config_dir, runtime_dir

from uwarm_driver import transport

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NODE_KEYS = {"name", "package", "executable", "params", "parameters", "remaps", "required", "nice",
              "exit_ends_graph", "start_delay_s", "stop_timeout_s", "args", "sections", "when", "plant", "restart",
              "stop_after"}
_RESTART_KEYS = {"max", "backoff_s"}
CONTROLLER_FILES = "${controller_files}"


class ProfileError(ValueError):
    """A profile is unknown or malformed; the message names the profile and the field."""


# Inline node parameters with a closed set of values, checked before anything starts: a bad
# --arg must not reach a node that dies after the recorder has made the run's directory.
# The declared nodes' choices come from their declarations (uwarm_tools.paramdocs); the driver's
# transports from its registry (uwarm_driver.transport: the built-ins and every package's entry points).


def parameter_choices() -> dict[tuple[str, str], tuple[str, ...]]:
    """(executable, parameter) -> its allowed values; the controllers from uwarm_control's registry, the
    driver's transports from uwarm_driver's."""
    from uwarm_control import registry

    from .paramdocs import declared_nodes

    table = {(node.node, p.name): p.choices for node in declared_nodes() for p in node.params if p.choices}
    return {**table, ("adrc_node", "controller"): registry.names(), ("driver_node", "controller"): registry.names(),
            ("driver_node", "transport"): tuple(transport.available())}


def declared_params() -> dict[tuple[str, str], Any]:
    """(executable, parameter) -> its declaration (uwarm_core.params.Param), for the declared nodes."""
    from .paramdocs import declared_nodes

    return {(node.node, p.name): p for node in declared_nodes() for p in node.params if not p.pattern}


def _check_choices(raw: Mapping[str, Any], node: Mapping[str, Any], where: str,
                   choices: Mapping[tuple[str, str], tuple[str, ...]],
                   declared: Mapping[tuple[str, str], Any] | None = None) -> None:
    """Each inline parameter against its closed choices and, where declared, its type and range."""
    for key, value in (node.get("parameters") or {}).items():
        source = (raw.get("parameters") or {}).get(key)
        arg = _VAR.fullmatch(source) if isinstance(source, str) else None
        what = f"--arg {arg.group(1)}={value}" if arg else f"parameter {key} = {value!r}"
        allowed = choices.get((node["executable"], key))
        if allowed is not None and value not in allowed:
            raise ProfileError(f"{where} ({node['name']}): {what} is not a valid {node['executable']} {key}; "
                               f"allowed: {', '.join(allowed)}")
        param = (declared or {}).get((node["executable"], key))
        if param is not None and arg is not None:
            try:
                param.read({key: value})
            except ConfigError as exc:
                raise ProfileError(f"{where} ({node['name']}): {what}: {exc}") from exc


NICE_MAX = 19  # Linux's lowest priority
RESTART_BACKOFF_S = 1.0  # s before a restart, doubled at each further one: a node dying at once is not hammered
RESUME_PARAMETER = "resume_after"  # what a restarted node is told: why the one before it ended


@dataclass(frozen=True)
class Restart:
    """A node the launcher starts again when it dies: up to ``max`` times in one launch, the n-th after
    ``backoff_s * 2**(n-1)`` s. The new process gets the inline parameter ``resume_after`` (why the
    previous one ended), so it continues the run instead of starting one."""

    max: int
    backoff_s: float = RESTART_BACKOFF_S

    def delay_s(self, n: int) -> float:
        return self.backoff_s * 2 ** (n - 1)


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    params_files: tuple[Path, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remaps: Mapping[str, str] = field(default_factory=dict)
    args: tuple[str, ...] = ()
    required: bool = True
    exit_ends_graph: bool = False
    start_delay_s: float = 0.0
    stop_timeout_s: float = 5.0
    nice: int = 0  # added to the node's nice value: an observer yields the CPU to the loop's nodes
    plant: bool = False  # the node owns /plant/* (sim_node, driver_node): disarmed before a stop
    restart: Restart | None = None
    stop_after: tuple[str, ...] = ()  # stopped only once these are (the plant after the nodes that command it)

    def ros_args(self, overrides_file: Path | None = None) -> list[str]:
        """The ``--ros-args`` part of the command line, as ``ros2 run`` users would type it.

        Inline ``parameters`` go into ``overrides_file`` (see ``write_overrides``), passed after
        the params files, under the node's own name: rclpy applies ``/**`` sections and ``-p``
        before node-specific sections whatever their order, so only a later file with a
        node-specific section overrides a params file's ``node_name:`` section.
        """
        out = ["--ros-args", "-r", f"__node:={self.name}"]
        for path in self.params_files:
            out += ["--params-file", str(path)]
        if self.parameters:
            if overrides_file is None:
                raise ValueError(f"node {self.name} has inline parameters: pass the overrides file")
            out += ["--params-file", str(overrides_file)]
        for src, dst in self.remaps.items():
            out += ["-r", f"{src}:={dst}"]
        return out

    def write_overrides(self, path: Path) -> Path:
        """Write the inline parameters as a params file for this node."""
        path.write_text(yaml.safe_dump({self.name: {"ros__parameters": dict(self.parameters)}}))
        return path


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    nodes: tuple[NodeSpec, ...]
    variables: Mapping[str, str | None]
    plant: str | None = None  # the graph's plant node, whichever host runs it (``part`` keeps it)

    def part(self, only: Sequence[str] = (), without: Sequence[str] = ()) -> Profile:
        """The nodes of this graph that run on one host (``only`` these, or all ``without`` those):
        a graph split over the network starts each part on its own host, one profile for both."""
        names = [n.name for n in self.nodes]
        unknown = sorted(set(only) - set(names)) + sorted(set(without) - set(names))
        if unknown:
            raise ProfileError(f"profile '{self.name}' has no node(s) {unknown}; its nodes: {names}")
        if only and without:
            raise ProfileError("give the nodes to run (--only) or those to leave out (--without), not both")
        nodes = tuple(n for n in self.nodes if (n.name in only if only else n.name not in without))
        if not nodes:
            raise ProfileError(f"profile '{self.name}': no node left to run on this host")
        return replace(self, nodes=nodes)

    @property
    def engage_nodes(self) -> tuple[str, ...]:
        """The nodes an engagement waits for (``uwarm engage --nodes``): the required ones and those the
        launcher restarts (the recorder: a run is armed only once it is recorded). A node the graph runs
        without (the live bridge, its port taken) must not hold the arming up."""
        return tuple(n.name for n in self.nodes if n.required or n.restart is not None)


def config_root() -> Path:
    """The directory holding ``config/`` (uwarm_core.paths.config_dir: UWARM_ROOT, the sources, the share)."""
    try:
        return config_dir().parent
    except ConfigError as exc:
        raise ProfileError(str(exc)) from exc


def graph_names(environ: Mapping[str, str] = os.environ) -> dict[str, str]:
    """``graph`` (``d<ROS_DOMAIN_ID>``) and ``graph_dir`` (this user's runtime directory for it): the
    keys of a graph's host-side endpoints, the virtual box's pty link and the virtual CAN bus."""
    graph = f"d{int(environ.get('ROS_DOMAIN_ID') or 0)}"
    return {"graph": graph, "graph_dir": str(runtime_dir() / graph)}


class _Unset:
    """An inline parameter fed by an unset argument: left out of the node's parameters."""


UNSET = _Unset()


def available_profiles(root: Path | None = None) -> list[str]:
    root = root or config_root()
    return sorted(p.stem for p in (root / "config" / "profiles").glob("*.yaml"))


def _typed(text: str) -> Any:
    """A bool, a number or a list of numbers if ``text`` reads as one (``--arg node_ids=[3,4]``), else ``text``."""
    try:
        typed = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if isinstance(typed, (bool, int, float)):
        return typed
    if isinstance(typed, list) and typed and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 for v in typed):
        return typed
    return text


def _substitute(value: Any, variables: Mapping[str, str | None], where: str) -> Any:
    if isinstance(value, str):
        whole = _VAR.fullmatch(value)
        if whole and whole.group(1) in variables and variables[whole.group(1)] is None:
            return UNSET

        def repl(m: re.Match[str]) -> str:
            key = m.group(1)
            if key not in variables:
                raise ProfileError(f"{where}: unknown substitution ${{{key}}}; "
                                   f"known: {sorted(variables)}")
            if variables[key] is None:
                raise ProfileError(f"{where}: ${{{key}}} has no value (its default is null): give --arg {key}=...")
            return str(variables[key])
        text = _VAR.sub(repl, value)
        # A value that was exactly one substitution becomes a bool, number or list of numbers if it
        # reads as one (use_sim_time: ${sim_time}); anything else stays text (dates, paths, names).
        return _typed(text) if whole and text else text
    if isinstance(value, list):
        items = [_substitute(v, variables, where) for v in value]
        if any(v is UNSET for v in items):
            raise ProfileError(f"{where}: an argument with no value (default null) in a list: give it with --arg")
        return items
    if isinstance(value, dict):
        out = {k: _substitute(v, variables, f"{where}.{k}") for k, v in value.items()}
        return {k: v for k, v in out.items() if v is not UNSET}
    return value


def _with_controller_files(raw: Mapping[str, Any], root: Path, where: str) -> Mapping[str, Any]:
    """``raw`` with a ``${controller_files}`` entry of its params replaced by the controllers' files."""
    params = raw.get("params")
    if not isinstance(params, list) or CONTROLLER_FILES not in params:
        return raw
    from uwarm_control import registry

    try:
        files = [str(f) for f in registry.config_files(root / "config")]
    except ConfigError as exc:
        raise ProfileError(f"{where}: {exc}") from exc
    return {**raw, "params": [f for p in params for f in (files if p == CONTROLLER_FILES else [p])]}


def _parameters(node: Mapping[str, Any], files: list[Path], where: str) -> dict[str, Any]:
    """A node's inline parameters, after what ``sections`` takes from its params files: the sections
    of the nodes it stands in for (a composed driver_node hosts adrc_node's loop and takes its gains
    as its own parameters); the node's own sections and inline parameters win."""
    sections = node.get("sections") or []
    if not isinstance(sections, list) or not all(isinstance(n, str) for n in sections):
        raise ProfileError(f"{where}: 'sections' must be a list of node names")
    taken: dict[str, Any] = {}
    try:
        own = load_params(files, node["name"]) if sections else {}
        for other in sections:
            taken.update({k: v for k, v in load_params(files, other).items() if k not in own})
    except ConfigError as exc:
        raise ProfileError(f"{where}: {exc}") from exc
    return {**taken, **dict(node.get("parameters") or {})}


def _fed_by(raw: Mapping[str, Any], args: set[str]) -> bool:
    """Whether one of ``args`` (given on the command line) reaches one of the node's inline parameters."""
    params = raw.get("parameters") or {}
    return isinstance(params, Mapping) and any(
        isinstance(v, str) and set(_VAR.findall(v)) & args for v in params.values())


def _included(raw: Mapping[str, Any], node: Mapping[str, Any], where: str) -> bool:
    """A node's ``when`` (true unless given): a boolean, as the profile or an --arg sets it."""
    when = node.get("when", True)
    if isinstance(when, str) and when.lower() in ("true", "false"):
        when = when.lower() == "true"
    if not isinstance(when, bool):
        source = raw.get("when")
        arg = _VAR.fullmatch(source) if isinstance(source, str) else None
        what = f"--arg {arg.group(1)}={when}" if arg else f"when = {when!r}"
        raise ProfileError(f"{where} ({node['name']}): {what} must be true or false")
    return when


def _nice(node: Mapping[str, Any], where: str) -> int:
    value = node.get("nice", 0)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= NICE_MAX:
        raise ProfileError(f"{where} ({node['name']}): 'nice' = {value!r}: allowed range [0, {NICE_MAX}] (an integer)")
    return value


def _restart(node: Mapping[str, Any], where: str) -> Restart | None:
    """A node's ``restart``: ``{max: N, backoff_s: S}`` (``true``: 3 times, the default backoff)."""
    value = node.get("restart", False)
    if value is False or value is None:
        return None
    if value is True:
        value = {"max": 3}
    if not isinstance(value, Mapping) or set(value) - _RESTART_KEYS or "max" not in value:
        raise ProfileError(f"{where} ({node['name']}): 'restart' must be true, false or {{max: N, backoff_s: S}}, "
                           f"got {value!r}")
    count, backoff = value["max"], value.get("backoff_s", RESTART_BACKOFF_S)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ProfileError(f"{where} ({node['name']}): restart.max = {count!r}: an integer >= 1")
    if isinstance(backoff, bool) or not isinstance(backoff, int | float) or backoff < 0:
        raise ProfileError(f"{where} ({node['name']}): restart.backoff_s = {backoff!r}: a number >= 0")
    return Restart(count, float(backoff))


def _stop_after(node: Mapping[str, Any], where: str) -> tuple[str, ...]:
    value = node.get("stop_after") or []
    if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
        raise ProfileError(f"{where} ({node['name']}): 'stop_after' must be a list of node names")
    return tuple(value)


def load_profile(name: str, overrides: Mapping[str, str] | None = None,
                 root: Path | None = None, strict: bool = False) -> Profile:
    """Read ``config/profiles/<name>.yaml``, substitute variables, check every node and file. The
    closed choices are checked where a given argument feeds a parameter (``strict``: everywhere)."""
    root = root or config_root()
    path = root / "config" / "profiles" / f"{name}.yaml"
    if not path.is_file():
        raise ProfileError(f"unknown profile '{name}'; available: {', '.join(available_profiles(root))}")
    try:
        doc = load_yaml(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ProfileError(f"profile {path} is not valid YAML: {exc}") from exc
    defaults = doc.get("args") or {}
    if not isinstance(defaults, dict):
        raise ProfileError(f"profile '{name}': 'args' must be a mapping")
    unknown = sorted(set(overrides or {}) - set(defaults))
    if unknown:
        raise ProfileError(f"profile '{name}' has no argument(s) {unknown}; its arguments: {sorted(defaults)}")
    variables: dict[str, str | None] = {k: None if v is None else str(v) for k, v in defaults.items()}
    variables.update({k: str(v) for k, v in (overrides or {}).items()})
    variables["config"] = str(root / "config")
    variables.update(graph_names())
    # Arguments may refer to each other (run_dir: bags/${run}); resolve in order.
    for key in list(defaults):
        if variables[key] is not None:
            variables[key] = str(_substitute(variables[key], variables, f"profile '{name}' args.{key}"))
    if "scenario" in variables:
        # ${scenario_duration_s}: the scenario's own length, for the nodes that end a wall-clock run
        # with it; an unknown scenario is reported below, where its params file is looked for.
        from uwarm_sim.scenarios import scenario_duration_s

        variables["scenario_duration_s"] = "0"
        with contextlib.suppress(ConfigError):
            variables["scenario_duration_s"] = str(scenario_duration_s(root / "config", variables["scenario"]))

    raw_nodes = doc.get("nodes")
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise ProfileError(f"profile '{name}': 'nodes' must be a non-empty list")
    nodes: list[NodeSpec] = []
    # The choice table imports every node's declarations (numba, the simulator, canopen: ~1 s, all of it
    # before the first node starts), so it is built only when an --arg feeds a parameter, or ``strict``.
    given = set(overrides or {})
    choices: dict[tuple[str, str], tuple[str, ...]] | None = None
    declared: dict[tuple[str, str], Any] | None = None
    for i, raw in enumerate(raw_nodes):
        where = f"profile '{name}' nodes[{i}]"
        if not isinstance(raw, dict):
            raise ProfileError(f"{where}: must be a mapping")
        extra = sorted(set(raw) - _NODE_KEYS)
        if extra:
            raise ProfileError(f"{where}: unknown field(s) {extra}; allowed: {sorted(_NODE_KEYS)}")
        for key in ("name", "package", "executable"):
            if not isinstance(raw.get(key), str) or not raw[key]:
                raise ProfileError(f"{where}: '{key}' is required and must be a string")
        raw = _with_controller_files(raw, root, where)
        node = _substitute(raw, variables, where)
        if not _included(raw, node, where):
            continue
        if strict or _fed_by(raw, given):
            choices = choices if choices is not None else parameter_choices()
            declared = declared if declared is not None else declared_params()
            _check_choices(raw, node, where, choices, declared)
        params_files = []
        for p in node.get("params") or []:
            fp = Path(p) if Path(p).is_absolute() else root / p
            if not fp.is_file() and fp.parent == root / "config" / "scenarios":
                from uwarm_sim.scenarios import available

                raise ProfileError(f"{where} ({node['name']}): unknown scenario '{fp.stem}' (no {fp}); "
                                   f"available: {', '.join(available(root / 'config')) or 'none'}")
            if not fp.is_file():
                raise ProfileError(f"{where} ({node['name']}): params file not found: {fp}")
            params_files.append(fp)
        nodes.append(NodeSpec(
            name=node["name"], package=node["package"], executable=node["executable"],
            params_files=tuple(params_files), parameters=_parameters(node, params_files, where),
            remaps=dict(node.get("remaps") or {}), args=tuple(str(a) for a in node.get("args") or []),
            required=bool(node.get("required", True)), exit_ends_graph=bool(node.get("exit_ends_graph", False)),
            start_delay_s=float(node.get("start_delay_s", 0.0)),
            stop_timeout_s=float(node.get("stop_timeout_s", 5.0)), nice=_nice(node, where),
            plant=node.get("plant", False) is True, restart=_restart(node, where), stop_after=_stop_after(node, where),
        ))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise ProfileError(f"profile '{name}': node names must be unique, got {names}")
    for n in nodes:
        if n.restart is not None and n.required:
            raise ProfileError(f"profile '{name}' ({n.name}): a restarted node is not required (required: false): "
                               "its death must not stop the graph")
        if unknown := sorted(set(n.stop_after) - set(names)):
            raise ProfileError(f"profile '{name}' ({n.name}): stop_after names no node of the graph: {unknown}")
    plants = [n.name for n in nodes if n.plant]
    if len(plants) > 1:
        raise ProfileError(f"profile '{name}': one plant per graph, got {plants}")
    return Profile(name=name, description=str(doc.get("description", "")), nodes=tuple(nodes),
                   variables=variables, plant=plants[0] if plants else None)
