"""Named scenarios: ``<config_dir>/scenarios/<name>.yaml``, for every tool that takes a scenario name."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uwarm_core.config import ConfigError, load_params
from uwarm_core.params import Param, ParamGroup

# What a scenario file says about itself (sim_node's section); the offline loop reads the same.
SCENARIO = ParamGroup("the scenario (uwarm_sim.scenarios)", (
    Param("scenario", "str", "unnamed", "the scenario's name, for the log and the report"),
    Param("scenario_version", "int", 0, "the scenario's version, for the log and the report", lo=0),
    Param("duration_s", "float", 20.0, "scenario time to run; lockstep ends there [s]", lo=0.0, hi=1e6,
          lo_open=True),
))

_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def available(config_dir: str | Path) -> list[str]:
    """Names of the scenarios in ``config_dir/scenarios``, sorted."""
    folder = Path(config_dir) / "scenarios"
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def scenario_path(config_dir: str | Path, name: str) -> Path:
    """The file of scenario ``name``; ConfigError naming the available ones if there is none."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ConfigError(f"scenario name {name!r} is invalid: a file stem such as 'paper_nominal'; "
                          f"available: {', '.join(available(config_dir)) or 'none'}")
    path = Path(config_dir) / "scenarios" / f"{name}.yaml"
    if not path.is_file():
        names = available(config_dir)
        raise ConfigError(f"unknown scenario '{name}' (no {path}); available: {', '.join(names) or 'none'}")
    return path


def scenario_duration_s(config_dir: str | Path, name: str) -> float:
    """Scenario ``name``'s ``duration_s`` (its sim_node section), the length every clock runs it for."""
    return float(SCENARIO["duration_s"].read(load_params(scenario_path(config_dir, name), "sim_node")))


def sim_node_params(config_dir: str | Path, name: str, extra_files: Sequence[str | Path] = ()) -> dict[str, Any]:
    """sim_node's parameters for scenario ``name``, as the sim profile loads them: arm.yaml, sim.yaml,
    the scenario, then ``extra_files``; ConfigError for an unknown scenario (``scenario_path``)."""
    cfg = Path(config_dir)
    return load_params([cfg / "arm.yaml", cfg / "sim.yaml", scenario_path(cfg, name), *extra_files], "sim_node")
