"""What the tuning writes: gains into a controller's params file in place, its record into config/tuned/,
and a commissioned delay's overlay (config/commissioned/NAME_<S in ms>ms.yaml) with its record beside it."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from uwarm_control.base import COMMAND_DELAY
from uwarm_core.config import ConfigError, load_params

from uwarm_control import registry

from .offline import sim_params
from .robustness import DELAY_TOLERANCE_S

_LINE = re.compile(r"^(?P<indent>\s*)(?P<key>[A-Za-z_][\w]*):(?P<sp>\s*)(?P<value>[^#\n]*?)(?P<comment>\s+#.*)?$")


def _render(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_render(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def set_values(path: Path, section: str, values: Mapping[str, Any]) -> None:
    """Set dotted keys of ``section``'s ros__parameters in a params file, in place.

    Only the value of each key's existing line changes; comments and layout stay. Every key
    must already be in the file (a tuned key nobody reads would be a silent typo)."""
    lines = path.read_text().splitlines(keepends=True)
    stack: list[tuple[int, str]] = []
    pending = dict(values)
    for i, line in enumerate(lines):
        m = _LINE.match(line.rstrip("\n"))
        if not m:
            continue
        indent = len(m["indent"])
        while stack and stack[-1][0] >= indent:
            stack.pop()
        path_keys = [k for _, k in stack] + [m["key"]]
        if m["value"].strip() == "":
            stack.append((indent, m["key"]))
            continue
        if len(path_keys) >= 3 and path_keys[0] in (section, "/" + section) and path_keys[1] == "ros__parameters":
            dotted = ".".join(path_keys[2:])
            if dotted in pending:
                value = _render(pending.pop(dotted))
                lines[i] = f"{m['indent']}{m['key']}:{m['sp'] or ' '}{value}{m['comment'] or ''}\n"
    if pending:
        raise ConfigError(f"{path}: keys {sorted(pending)} not found in section '{section}'; add them by hand first")
    path.write_text("".join(lines))
    _check_read_back(path, section, values)


def _check_read_back(path: Path, section: str, values: Mapping[str, Any]) -> None:
    """What was written reads back as ``values`` for ``section`` (else the file is wrong: refused)."""
    loaded = load_params(path, section)
    for key, value in values.items():
        if loaded.get(key) != value:
            raise ConfigError(f"{path}: writing {key} = {value!r} read back as {loaded.get(key)!r}")


def write(record: Mapping[str, Any], cfg: Path) -> Path:
    """The gains into the controller's config file; the record into config/tuned/NAME.json."""
    name = record["controller"]
    set_values(registry.descriptor(name).config_path(cfg), "adrc_node", record["gains"])
    out = cfg / "tuned" / f"{name}.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    return out


def commissioned_path(cfg: Path, name: str, delay_known: float) -> Path:
    """Where ``--delay-known`` writes NAME's overlay (its record beside it, .json)."""
    return cfg / "commissioned" / f"{name}_{1e3 * delay_known:g}ms.yaml"


def simulated_arm_overlay(cfg: Path, name: str, scenario: str) -> Path:
    """NAME's overlay for the simulated arm commissioned: the one for the plant delay ``scenario``'s
    simulator has (config/commissioned/; it may not exist)."""
    return commissioned_path(cfg, name, float(sim_params(cfg, scenario)["actuators.command_delay_s"]))


def _yaml_value(value: Any) -> str:
    return _render([float(v) for v in value] if isinstance(value, (list, tuple)) else value)


def _sections(keys: Mapping[str, Any], indent: str) -> list[str]:
    """Dotted keys as a params file's nested lines, one group per prefix."""
    groups: dict[str, list[str]] = {}
    for key, value in sorted(keys.items()):
        head, _, leaf = key.rpartition(".")
        groups.setdefault(head, []).append(f"{indent}  {leaf}: {_yaml_value(value)}")
    return [line for head, items in groups.items() for line in (f"{indent}{head}:", *items)]


def commissioned_fallback(record: Mapping[str, Any], cfg: Path) -> dict[str, list[float]]:
    """The guard's fallback bandwidths a commissioned delay's overlay must carry ({}: the default set
    holds its delay plus a period, ``LoopLaws.fallback``'s rule; else the default scaled down to hold)."""
    from uwarm_control.controllers import controller_params
    from uwarm_control.loop_laws import LoopLaws
    from uwarm_core.config import control_rate_hz, period_s
    from uwarm_core.identified import nominal_model

    params = controller_params(Path(cfg), None, {**record.get("model", {}).get("keys", {}), **record["fixed"],
                                                 **record["gains"], COMMAND_DELAY.name: record["delay_known_s"]})
    return LoopLaws(nominal_model(params), period_s(control_rate_hz(params))).fallback_for_delay(params)


def overlay_text(record: Mapping[str, Any], command: str, fallback: Mapping[str, Any] | None = None) -> str:
    """A commissioned delay's params overlay: for every node the delay and the model's keys (``--model``:
    ``uwarm identify``'s overlay, which it stands in for), for adrc_node the tuned and fixed keys, and
    ``fallback`` (``commissioned_fallback``), the guard's set for a delay the default does not hold."""
    delay = record["delay_known_s"]
    shared = {**record.get("model", {}).get("keys", {}), COMMAND_DELAY.name: delay}
    keys = {k: v for k, v in {**record["fixed"], **record["gains"], **(fallback or {})}.items() if k not in shared}
    model = record.get("model", {}).get("file")
    lines = [f"# {record['controller']} for a command delay known to be {1e3 * delay:g} +- "
             f"{1e3 * DELAY_TOLERANCE_S:g} ms",
             "# (uwarm_lab.tuning: the one procedure, with the delay commissioned).",
             f"# Written by: {command}", "# The record (every run's cost, the margins): the .json beside this file.",
             *([f"# The arm's model and friction: {model} (uwarm identify's overlay), carried over below."]
               if model else []),
             "# Load it as the profiles' model (uwarm launch sim --arg model=THIS_FILE). The default gains",
             "# (config/adrc.yaml) stay the ones for a delay nobody knows (0-30 ms).",
             "/**:", "  ros__parameters:", *_sections(shared, "    "),
             "adrc_node:", "  ros__parameters:", *_sections(keys, "    ")]
    return "\n".join(lines) + "\n"


def write_commissioned(record: Mapping[str, Any], cfg: Path, command: str) -> Path:
    """``--delay-known``'s overlay and its record; the controller's own file is left alone."""
    out = commissioned_path(cfg, record["controller"], record["delay_known_s"])
    out.parent.mkdir(exist_ok=True)
    out.write_text(overlay_text(record, command, commissioned_fallback(record, cfg)))
    out.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    _check_read_back(out, "adrc_node", {**record["fixed"], **record["gains"],
                                        COMMAND_DELAY.name: record["delay_known_s"]})
    return out
