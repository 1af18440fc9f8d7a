"""The driver's transports behind one interface, and their registry by name. Pure: no I/O here.

As python-can puts its backends behind ``BusABC`` and finds them by name (its own, then the
``can.interface`` entry points), every transport of driver_node is a ``Transport`` and is found by
the ``transport`` parameter: the built-in ones (``canopen``, ``rs232``) first, then the
``uwarm_driver.transports`` entry points other packages declare (uwarm_virtual's in-process
drives). A transport's module is imported only when chosen, so an RS232 rig never loads
python-can or canopen.

The driver's cycle, whatever the wire: ``poll()`` (faults, warnings, clears since the last call),
``cycle(torque, enable)`` (one command to every joint), ``await_feedback(timeout)`` (this cycle's
answer), ``readings()``. Around it: ``start``, ``found`` (whether the drives were found holding the
arm at start-up, before anything was commanded that would end a hold: uwarm_driver.adoption) and
``release`` (let such a hold go), ``reset_faults`` / ``faults_gone``, ``health`` (counters for
/diagnostics), ``services`` (extra Trigger services, e.g. a virtual fault), ``close``. A transport
is a context manager: ``with transport:`` starts it and closes it at the end (driver_node holds it
so from its start to its destruction; where it is in between: uwarm_driver.lifecycle).
"""

from __future__ import annotations

import contextlib
import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib.metadata import entry_points
from types import TracebackType
from typing import Any, ClassVar, Self

from uwarm_core.config import ConfigError, get_str
from uwarm_core.params import ParamGroup

from .adoption import NOT_LOOKED, Found


@dataclass
class JointReading:
    position: float = 0.0      # rad
    velocity: float = 0.0      # rad/s
    torque: float = 0.0        # N m
    statusword: int = 0
    state: str = "UNKNOWN"
    error_code: int = 0
    error_text: str = ""


@dataclass
class Event:
    kind: str        # "fault" | "warning" | "clear"
    source: str
    code: int
    text: str


@dataclass(frozen=True)
class DriveLimits:
    """What every transport is built with beside its own parameters (driver_node's)."""

    period: float                      # s, the control period
    rated_torque_nm: tuple[float, ...]  # per joint: the drives' per-mille base (0x6076)
    max_torque_nm: tuple[float, ...]    # per joint: the driver's torque limit


Service = Callable[[], tuple[bool, str]]  # a Trigger service's answer: (success, message)


class Transport(ABC):
    """One wire to the arm's drives. Methods run on the driver's control thread, under its lock."""

    name: ClassVar[str]  # the ``transport`` parameter's value that selects it
    # Parameters of driver_node that only this transport reads, beyond uwarm_driver.driver_params'
    # (declared on the node when it is chosen; a package's own transport brings its own).
    extra_params: ClassVar[tuple[ParamGroup, ...]] = ()

    @classmethod
    @abstractmethod
    def from_params(cls, params: Mapping[str, Any], limits: DriveLimits) -> Transport:
        """Built from driver_node's parameters (its own keys checked, naming the key and range)."""

    @property
    def mode(self) -> str:
        """What /driver/status shows as the drives' mode."""
        return self.name

    @abstractmethod
    def start(self) -> None:
        """Bring the hardware up (raise with the reason if it does not come)."""

    @property
    def found(self) -> Found | None:
        """What start-up found the drives doing (uwarm_driver.adoption), once known (None: not yet, e.g. the RS232
        box's first answer still to come). Until then the transport commands nothing that would end a hold.
        With ``found.adopt``, the transport holds the drives (its cycles with ``hold``) until told otherwise."""
        return NOT_LOOKED

    def release(self) -> None:
        """A hold found at start-up is not adopted (the plant's engagement refused it): let the drives go, torque
        off, as the usual start-up leaves them. (A transport that finds none has none to let go.)"""
        return

    @abstractmethod
    def cycle(self, torque_nm: Sequence[float], enable: bool, hold: bool = False) -> None:
        """One command: torque per joint (N m); without ``enable`` the drives apply none; ``hold``: the
        drives hold the arm where it is on their own loop (a quick stop that stays stopped), whatever
        the torque, until a cycle without it."""

    @abstractmethod
    def await_feedback(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the answer to the last cycle (return as soon as it is in)."""

    @property
    def answer_s(self) -> float:
        """Seconds the wire itself takes from a cycle's command to its answer (the command's frame down, the
        state's up); 0: nothing worth counting (a bus at 1 Mbit/s)."""
        return 0.0

    @abstractmethod
    def readings(self) -> list[JointReading]:
        """The latest reading per joint (placeholders until ``has_feedback``)."""

    @property
    @abstractmethod
    def has_feedback(self) -> bool:
        """Every joint has reported at least once."""

    @abstractmethod
    def poll(self) -> list[Event]:
        """Faults, warnings and clears since the last call."""

    @abstractmethod
    def faults_gone(self, source: str) -> bool:
        """Whether the fault of ``source`` may be cleared now."""

    @abstractmethod
    def reset_faults(self) -> None:
        """Ask the drives to reset their faults (the arm stays disarmed)."""

    def health(self) -> dict[str, Any]:
        """Counters for /diagnostics (frames, resyncs, reconnects, ...)."""
        return {}

    def services(self) -> dict[str, Service]:
        """Extra Trigger services by name (virtual hardware's fault injection); none on a real rig."""
        return {}

    @abstractmethod
    def close(self) -> None:
        """Leave the drives safe and release the wire: after a hold, holding under their own watch (the
        drives' heartbeat consumer, the box's watchdog); else zero torque, disabled."""

    def __enter__(self) -> Self:
        """``start``; one that fails releases what it had opened (``close``) before the error goes on."""
        try:
            self.start()
        except BaseException:
            with contextlib.suppress(Exception):  # the start-up's error is the one to report
                self.close()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


BUILTIN = {"canopen": "uwarm_driver.canopen_drive:CanopenTransport",
           "rs232": "uwarm_driver.serial_link:SerialLink"}
ENTRY_POINTS = "uwarm_driver.transports"
DEFAULT = "canopen"


@cache
def _declared() -> tuple[tuple[str, str], ...]:
    """The entry points' (name, ``module:class``), scanned once a process (the installed packages do not
    change under a running node; a scan reads every distribution's metadata, ~15 ms)."""
    return tuple((ep.name, ep.value) for ep in entry_points(group=ENTRY_POINTS))


def available() -> dict[str, str]:
    """Every transport's name and ``module:class``: the built-ins, then the entry points."""
    found = dict(BUILTIN)
    for name, value in _declared():
        found.setdefault(name, value)
    return found


def transport_class(name: str) -> type[Transport]:
    where = available().get(name)
    if where is None:
        raise ConfigError(f"config key 'transport' = {name!r} is invalid; allowed: one of {sorted(available())}")
    module, _, attr = where.partition(":")
    cls = getattr(importlib.import_module(module), attr)
    if not (isinstance(cls, type) and issubclass(cls, Transport)):
        raise ConfigError(f"transport {name!r} ({where}) is not a uwarm_driver.transport.Transport")
    return cls


def make_transport(params: Mapping[str, Any], limits: DriveLimits) -> Transport:
    """The transport ``params['transport']`` names, built from the parameters."""
    return transport_class(get_str(params, "transport", sorted(available()), DEFAULT)).from_params(params, limits)
