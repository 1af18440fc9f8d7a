"""Parameters declared once: name, type, default, range or choices, and a one-line description.

What generate_parameter_library's YAML is to a C++ node, without code generation and without ROS
(docs/decisions.md, "Parameters"). Each pure core exports the ``ParamGroup`` of the keys it reads;
a node's ``NodeParams`` composes the groups of the cores it runs. From that one declaration come:

- the validation, here: ``Param.read`` checks through ``uwarm_core.config``'s getters (the same
  rules and messages as a direct ``get_float``), ``ParamGroup.check_known`` refuses unknown keys
  under the group's prefixes;
- the ROS parameter descriptors (``uwarm_ros.params``: ranges, choices, read-only);
- the table in docs/parameters.md (``uwarm_tools.paramdocs``, kept in step by a test).

A ``Param`` without a fixed default (``default=None``) is required, or its default is computed
by the core that reads it (``default_doc`` says how, e.g. "mid-link"). A name with ``<...>`` in it
is a pattern (``reference.planned.obstacle.<name>.circle``): documented here, read by its core.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from .config import (
    DEFAULT_RATE_HZ,
    RATE_KEY,
    RATE_RANGE_HZ,
    check_known,
    get_bool,
    get_float,
    get_floats,
    get_int,
    get_str,
    get_strs,
    int_text,
    range_text,
    strs_text,
)

TYPES = ("float", "int", "bool", "str", "floats", "strs")
_DECLARED: Any = object()  # read(): the declaration's own default


def _plain(value: Any) -> Any:
    """numpy arrays and rclpy's array.array to lists: the getters check YAML's types."""
    return value.tolist() if hasattr(value, "tolist") and not isinstance(value, (str, bytes)) else value


@dataclass(frozen=True)
class Param:
    """One parameter: ``type`` is one of ``TYPES`` (``floats``/``strs``: lists, of ``n`` if given).

    Numbers lie in [lo, hi] (``lo_open`` / ``hi_open`` for open ends; ints ignore infinite ends);
    ``choices`` closes a ``str``. ``read_only``: fixed once the node runs (a running node cannot
    change it); the rest may be set at run time, where the node says so.
    """

    name: str
    type: str
    default: Any = None
    description: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    n: int | None = None
    distinct: bool = False
    read_only: bool = True
    default_doc: str = ""

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"parameter {self.name}: type {self.type!r} is not one of {TYPES}")
        if self.choices is not None and self.type != "str":
            raise ValueError(f"parameter {self.name}: choices need type str")
        if self.type == "floats" and self.n is None and not self.pattern:
            raise ValueError(f"parameter {self.name}: a float list needs its length n")
        if self.default is not None and not self.pattern:
            self.read({self.name: self.default})  # a default that breaks its own rule fails at import

    @property
    def pattern(self) -> bool:
        """A family of keys (``<name>`` in it): documented, not declared to ROS nor read here."""
        return "<" in self.name

    def read(self, params: Mapping[str, Any], default: Any = _DECLARED, n: int | None = None) -> Any:
        """The validated value of this key in ``params`` (missing: ``default``, else the declared one).

        ``n`` reads a list of another length (a default per joint becomes its first entry n times).
        Errors are ``ConfigError`` naming the key and what is allowed, as the getters word them.
        """
        if self.pattern:
            raise TypeError(f"parameter {self.name} is a pattern: its core reads the keys it stands for")
        key = self.name
        value = self.default if default is _DECLARED else default
        given = {key: _plain(params[key])} if key in params else {}
        kind = self.type
        if kind == "float":
            return get_float(given, key, self.lo, self.hi, value, lo_open=self.lo_open, hi_open=self.hi_open)
        if kind == "floats":
            size = n or self.n
            if value is not None and n is not None and n != self.n:
                value = (next(iter(value)),) * n
            return get_floats(given, key, size, self.lo, self.hi, value, lo_open=self.lo_open, hi_open=self.hi_open)
        if kind == "int":
            return get_int(given, key, *self.int_bounds, value)
        if kind == "bool":
            return get_bool(given, key, value)
        if kind == "str":
            return get_str(given, key, self.choices, value)
        return get_strs(given, key, n or self.n, self.distinct, value)

    @property
    def int_bounds(self) -> tuple[int | None, int | None]:
        return (None if math.isinf(self.lo) else int(self.lo), None if math.isinf(self.hi) else int(self.hi))

    @property
    def type_text(self) -> str:
        """``float``, ``float[2]``, ``str[]``: the type as the docs write it."""
        if self.type in ("floats", "strs"):
            return f"{self.type[:-1]}[{self.n or ''}]"
        return self.type

    @property
    def allowed(self) -> str:
        """What the value may be, in words (the docs' column, the descriptor's constraints)."""
        bounded = not (math.isinf(self.lo) and math.isinf(self.hi))
        rng = range_text(self.lo, self.hi, self.lo_open, self.hi_open)
        finite = "finite " if self.hi_open else ""  # unbounded: +inf passes only a closed upper end
        if self.type == "float":
            return rng if bounded else f"any {finite}number"
        if self.type == "floats":
            count = f"{self.n} {finite}numbers" if self.n else f"{finite}numbers"
            return f"{self.n or ''} numbers, each in {rng}".lstrip() if bounded else count
        if self.type == "int":
            return int_text(*self.int_bounds)
        if self.type == "bool":
            return "true or false"
        if self.type == "str":
            return f"one of: {', '.join(self.choices)}" if self.choices else "a string"
        return strs_text(self.n, self.distinct)

    @property
    def default_text(self) -> str:
        """The default as the docs write it (``default_doc`` where the core computes it)."""
        if self.default is None:
            return self.default_doc or "required"
        value = self.default
        if isinstance(value, bool):
            return str(value).lower()
        if isinstance(value, (list, tuple)):
            return "[" + ", ".join(_scalar_text(v) for v in value) + "]"
        return _scalar_text(value)


def _scalar_text(value: Any) -> str:
    if value == "":
        return '""'
    if isinstance(value, float):
        return "inf" if value == math.inf else ("-inf" if value == -math.inf else f"{value:g}")
    return str(value)


@dataclass(frozen=True)
class ParamGroup:
    """The keys one core reads. ``what`` and ``prefixes`` are ``check_known``'s: an unknown key under
    a prefix is refused and called a ``what`` key (no prefixes: nothing is judged)."""

    title: str
    params: tuple[Param, ...]
    what: str = ""
    prefixes: tuple[str, ...] = ()
    _index: dict[str, Param] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index: dict[str, Param] = {}
        for p in self.params:
            if p.name in index:
                raise ValueError(f"{self.title}: parameter {p.name} declared twice")
            index[p.name] = p
        object.__setattr__(self, "_index", index)

    def __getitem__(self, name: str) -> Param:
        return self._index[name]

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params)

    @property
    def names(self) -> tuple[str, ...]:
        """Every declared key (patterns left out)."""
        return tuple(p.name for p in self.params if not p.pattern)

    def check_known(self, params: Mapping[str, Any], extra: Iterable[str] = ()) -> None:
        """Refuse unknown keys under ``prefixes``; ``extra``: keys a pattern stands for in these params."""
        if self.prefixes:
            check_known(params, (*self.names, *extra), self.what, self.prefixes)

    def read(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """``check_known``, then every key given or with a fixed default, validated, in declared order."""
        self.check_known(params)
        return {p.name: p.read(params) for p in self.params
                if not p.pattern and (p.default is not None or p.name in params)}

    def with_prefix(self, prefix: str) -> ParamGroup:
        """The same group under ``prefix`` (a second arm: a controller's nominal model)."""
        if not prefix:
            return self
        key = (id(self), prefix)
        if key not in _PREFIXED:
            _PREFIXED[key] = ParamGroup(self.title, tuple(replace(p, name=prefix + p.name) for p in self.params),
                                        self.what, tuple(prefix + x for x in self.prefixes))
        return _PREFIXED[key]


_PREFIXED: dict[tuple[int, str], ParamGroup] = {}  # groups are module constants: their ids stay theirs


@dataclass(frozen=True)
class NodeParams:
    """A node's parameters: the groups of the cores it runs, plus its own. A key in two groups
    (``rho``, read by every controller) must be the same declaration."""

    node: str
    summary: str
    groups: tuple[ParamGroup, ...]
    note: str = ""
    _index: dict[str, Param] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index: dict[str, Param] = {}
        for group in self.groups:
            for p in group:
                if index.setdefault(p.name, p) != p:
                    raise ValueError(f"{self.node}: parameter {p.name} declared differently in {group.title}")
        object.__setattr__(self, "_index", index)

    @property
    def params(self) -> tuple[Param, ...]:
        """Every parameter once, in the order of the groups."""
        return tuple(self._index.values())

    def __getitem__(self, name: str) -> Param:
        return self._index[name]


RATE = Param(RATE_KEY, "float", DEFAULT_RATE_HZ, "the control loop's rate, one for every node [Hz]",
             lo=RATE_RANGE_HZ[0], hi=RATE_RANGE_HZ[1])
LOOP = ParamGroup("the control loop (uwarm_core.config.control_rate_hz; the old rate_hz, control_rate_hz are "
                  "refused)", (RATE,))
