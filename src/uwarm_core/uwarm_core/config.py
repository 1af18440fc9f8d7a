"""Reading ROS 2 params files and validating values, without ROS.

Every uwarm parameter lives in a ROS 2 params file (``node: ros__parameters: ...``).
Pure cores take a flat mapping of dotted names (``eso.b1``), exactly what a node gets from
``rclpy`` parameters, so one validation path serves files, nodes and tests. Errors always
name the key and the allowed range.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

Params = Mapping[str, Any]
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's, where PyYAML was built with it


def load_yaml(text: str) -> Any:
    """``yaml.safe_load`` through the C loader when there is one (the same documents, faster)."""
    return yaml.load(text, Loader=_YAML_LOADER)  # a safe loader, C or Python


@functools.lru_cache(maxsize=64)
def _parsed(text: str) -> Any:
    # A sweep builds thousands of runs from the same few files: parse each text once. Callers
    # get deep copies (load_params), never the cached document.
    return load_yaml(text)


class ConfigError(ValueError):
    """A parameter is missing, malformed or out of range; the message names the key."""


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts to dotted keys, the way ROS 2 names nested parameters."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def load_params(paths: str | Path | Iterable[str | Path], node: str) -> dict[str, Any]:
    """Parameters for ``node`` from one or more params files, later files overriding.

    Sections ``/**`` (all nodes) and ``node`` / ``/node`` are merged in that order, as
    ``rclpy`` does when it loads a params file.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    texts = []
    for path in map(Path, paths):
        if not path.is_file():
            raise ConfigError(f"params file not found: {path}")
        texts.append((str(path), path.read_text()))
    # A sweep loads the same files for each of its thousands of runs: merged once per content of them,
    # handed out as deep copies (the caller may change its dict).
    key = (node, tuple(texts))
    merged = _MERGED.get(key)
    if merged is None:
        if len(_MERGED) >= 64:
            _MERGED.clear()
        merged = _MERGED[key] = _merge(texts, node)
    return _copied(merged)


def _copied(tree: Any) -> Any:
    """A copy of parsed YAML (mappings, lists, scalars): ``copy.deepcopy``'s result, its cost a fifth."""
    if isinstance(tree, dict):
        return {k: _copied(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_copied(v) for v in tree]
    return tree


_MERGED: dict[tuple[Any, ...], dict[str, Any]] = {}


def _merge(texts: Iterable[tuple[str, str]], node: str) -> dict[str, Any]:
    merged: dict[str, Any] = {}
    for path, text in texts:
        try:
            doc = _parsed(text) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"params file {path} is not valid YAML: {exc}") from exc
        if not isinstance(doc, Mapping):
            raise ConfigError(f"params file {path}: top level must be a mapping of node names")
        for section in ("/**", node, "/" + node):
            body = doc.get(section)
            if body is None:
                continue
            if not isinstance(body, Mapping) or "ros__parameters" not in body:
                raise ConfigError(f"params file {path}: section '{section}' needs 'ros__parameters'")
            merged.update(flatten(body["ros__parameters"] or {}))
    return merged


def range_text(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> str:
    """``[lo, hi]`` with ``(`` / ``)`` for open ends, as every range in a message is written."""
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _check_number(key: str, value: Any, lo: float, hi: float, lo_open: bool, hi_open: bool,
                  index: int | None = None) -> float:
    """``value`` as a float in range, else a ConfigError naming ``key`` (``key[index]``) and the range. The
    message is only built for an error: a study checks thousands of numbers a run."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"config key '{_entry(key, index)}' = {value!r} is not a number; allowed range "
                          f"{range_text(lo, hi, lo_open, hi_open)}")
    x = float(value)
    ok = math.isfinite(x) or (math.isinf(x) and math.isinf(hi) and x > 0 and not hi_open)
    ok = ok and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        raise ConfigError(f"config key '{_entry(key, index)}' = {value!r} is out of range; allowed range "
                          f"{range_text(lo, hi, lo_open, hi_open)}")
    return x


def _entry(key: str, index: int | None) -> str:
    return key if index is None else f"{key}[{index}]"


def get_float(
    params: Params,
    key: str,
    lo: float = -math.inf,
    hi: float = math.inf,
    default: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """A finite float in [lo, hi] (or open ends); missing keys take ``default`` or fail."""
    if key not in params:
        if default is None:
            raise ConfigError(f"config key '{key}' is missing; allowed range "
                              f"{range_text(lo, hi, lo_open, hi_open)}")
        return float(default)
    return _check_number(key, params[key], lo, hi, lo_open, hi_open)


def get_floats(
    params: Params,
    key: str,
    n: int,
    lo: float = -math.inf,
    hi: float = math.inf,
    default: Iterable[float] | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> list[float]:
    """A list of ``n`` floats in range; a scalar is broadcast to all ``n`` entries."""
    if key not in params:
        if default is None:
            raise ConfigError(f"config key '{key}' is missing; expected {n} numbers in "
                              f"{range_text(lo, hi, lo_open, hi_open)}")
        value: Any = list(default)
    else:
        value = params[key]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * n
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(f"config key '{key}' = {value!r} must be a list of {n} numbers")
    return [_check_number(key, v, lo, hi, lo_open, hi_open, i) for i, v in enumerate(value)]


def get_str(params: Params, key: str, choices: Iterable[str] | None = None,
            default: str | None = None) -> str:
    """A string, optionally one of ``choices``."""
    if key not in params:
        if default is None:
            raise ConfigError(f"config key '{key}' is missing")
        return default
    value = params[key]
    options = list(choices) if choices is not None else None
    if not isinstance(value, str) or (options is not None and value not in options):
        allowed = f"one of {options}" if options is not None else "a string"
        raise ConfigError(f"config key '{key}' = {value!r} is invalid; allowed: {allowed}")
    return value


def get_bool(params: Params, key: str, default: bool | None = None) -> bool:
    """A boolean (true/false in YAML)."""
    if key not in params:
        if default is None:
            raise ConfigError(f"config key '{key}' is missing")
        return default
    value = params[key]
    if not isinstance(value, bool):
        raise ConfigError(f"config key '{key}' = {value!r} is invalid; allowed: true or false")
    return value


def int_text(lo: int | None, hi: int | None) -> str:
    """How an integer's bounds are written in a message: ``an integer in [1, 1000]``, ``an integer >= 0``."""
    if lo is not None and hi is not None:
        return f"an integer in [{lo}, {hi}]"
    if lo is not None:
        return f"an integer >= {lo}"
    return "an integer" if hi is None else f"an integer <= {hi}"


def get_int(params: Params, key: str, lo: int | None = None, hi: int | None = None,
            default: int | None = None) -> int:
    """An integer (numpy's too, never a bool or a float) in [lo, hi]; None: no bound that side."""
    allowed = int_text(lo, hi)
    if key not in params:
        if default is None:
            raise ConfigError(f"config key '{key}' is missing; allowed: {allowed}")
        return int(default)
    value = params[key]
    ok = not isinstance(value, bool) and isinstance(value, numbers.Integral)  # numpy's integers too
    if not ok or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ConfigError(f"config key '{key}' = {value!r} is invalid; allowed: {allowed}")
    return int(value)


_COUNTS = {2: "two"}


def strs_text(n: int | None, distinct: bool) -> str:
    """What a string list must be, in a message: ``two distinct non-empty strings``, ``a list of strings``."""
    if n is not None:
        return f"{_COUNTS.get(n, n)} {'distinct ' if distinct else ''}non-empty strings"
    return "a list of distinct names" if distinct else "a list of strings"


def get_strs(params: Params, key: str, n: int | None = None, distinct: bool = False,
             default: Iterable[str] | None = None) -> list[str]:
    """A list of strings: ``n`` of them (each non-empty) or any number; ``distinct``: no repeats,
    none empty."""
    if key not in params:
        if default is None:
            raise ConfigError(f"config key '{key}' is missing; allowed: {strs_text(n, distinct)}")
        return list(default)
    value = params[key]
    ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)
    if ok and (n is not None or distinct):
        ok = all(value) and (n is None or len(value) == n) and (not distinct or len(set(value)) == len(value))
    if not ok:
        raise ConfigError(f"config key '{key}' = {value!r} must be {strs_text(n, distinct)}")
    return list(value)


def check_known(params: Params, known: Iterable[str], what: str, prefixes: str | tuple[str, ...] = "") -> None:
    """Refuse keys nobody reads: a typo in a gain name must not pass silently. Only the keys under
    ``prefixes`` are judged (every key when empty): the rest of a node's parameters are not ``what``'s."""
    known_set = set(known)
    unknown = sorted(k for k in params if k.startswith(prefixes) and k not in known_set)
    if unknown:
        raise ConfigError(f"unknown {what} config key(s) {unknown}; known keys: {sorted(known_set)}")


RATE_KEY = "loop.rate_hz"  # the control loop's rate, every node's (config/arm.yaml)
DEFAULT_RATE_HZ = 20.0     # paper Sect. 6.2: a 0.05 s control period
RATE_RANGE_HZ = (1.0, 1000.0)  # declared as uwarm_core.params.RATE
_OLD_RATE_KEYS = ("rate_hz", "control_rate_hz")


def refuse_retired(params: Params, retired: Mapping[str, str]) -> None:
    """Refuse a key that another replaced, by name, not by ignoring it: ``retired`` maps each old
    key to what the message says became of it (the first one present is named)."""
    for key, fate in retired.items():
        if key in params:
            raise ConfigError(f"config key '{key}' {fate}")


def control_rate_hz(params: Params) -> float:
    """``loop.rate_hz``: one rate for the sim, the driver, the controller and the reference. The
    keys it replaced (``rate_hz``, ``control_rate_hz``) are refused by name, not ignored."""
    refuse_retired(params, {k: f"was renamed '{RATE_KEY}' (config/arm.yaml): every node runs at that one rate"
                            for k in _OLD_RATE_KEYS})
    return get_float(params, RATE_KEY, *RATE_RANGE_HZ, DEFAULT_RATE_HZ)


def period_ns(rate_hz: float) -> int:
    """The control period of ``rate_hz`` in whole nanoseconds: the one rounding of the period. Stamps
    are k periods on a nanosecond clock (sim_node, reference_node), so a controller's dt must be this
    same period, not 1 / rate, or a rate that does not divide 1e9 ns puts the law and the plant on two
    clocks (``period_s``)."""
    return round(1e9 / rate_hz)


def period_s(rate_hz: float) -> float:
    """``period_ns`` in seconds: a controller's dt, a host's timer period."""
    return period_ns(rate_hz) / 1e9
