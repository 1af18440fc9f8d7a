"""Controller keys from outside the config files: a params overlay (``--model FILE``) and ``--set KEY=VALUE``
pairs, as the experiment, the robustness study and the tuning read them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from uwarm_core.config import ConfigError, load_params


def _value(text: str) -> Any:
    return yaml.safe_load(text)  # KEY=VALUE with YAML values: 0.7, [1, 2], linear, true


def model_overrides(path: Path | None) -> dict[str, Any]:
    """A params overlay's controller keys (``uwarm identify``'s: ``identified.*``, ``friction.*``),
    as adrc_node would load it after its files; ``--set`` goes on top."""
    if path is None:
        return {}
    if not Path(path).is_file():
        raise ConfigError(f"--model {path}: no such file (write one with `uwarm identify BAG --out FILE`)")
    return load_params(Path(path), "adrc_node")


def key_values(pairs: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs (``--set``), each value read as YAML."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {pair!r}: expected KEY=VALUE")
        out[key] = _value(value)
    return out
