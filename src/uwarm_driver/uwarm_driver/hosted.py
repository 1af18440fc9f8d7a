"""What driver_node hosts in its own cycle when composed: the interface a host above the driver fills.

With ``composed: true`` the control loop runs on the driver's control thread, read, update and
write in one cycle (as ros2_control's controller manager runs them). The loop is controller code,
and the driver imports none: a host package above both the driver and the controllers
(uwarm_host) hands driver_node a :class:`HostedLoop` when it builds the node
(``driver_node.main(hosted=...)``, the host's own driver_node executable). The driver declares the
loop's parameters with its own and calls it each cycle. Without a host, ``composed: true`` is
refused at start-up, naming the executable that hosts the loop.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from uwarm_core.config import ConfigError
from uwarm_core.engagement import Engagement
from uwarm_core.loop_stats import LoopStats
from uwarm_core.params import ParamGroup

from .transport import JointReading

HOST = "uwarm_host"  # the package whose driver_node executable hosts the control loop


class LoopRunner(Protocol):
    """What the driver reads of the hosted loop's runner (its /diagnostics, its start-up line)."""

    stats: LoopStats
    controller: Any  # the running controller: its ``name``

    def status(self) -> dict[str, Any]: ...

    def health(self) -> tuple[int, str] | None: ...


class CycleLoop(Protocol):
    """The loop in the driver's cycle: the plant's engagement followed, each cycle's feedback
    answered through the driver's command path, and the stale check."""

    runner: LoopRunner

    def follow(self) -> None: ...

    def update(self, stamp_ns: int, names: Sequence[str], readings: Sequence[JointReading], now_ns: int,
               received_s: float) -> None: ...

    def check_stale(self, now_ns: int) -> None: ...


class HostedLoop(Protocol):
    """Builds the :class:`CycleLoop` for a driver_node: ``node``, its declared parameters, its control
    thread, the plant's engagement, the driver's command path ``accept`` (a command in joint order)
    and ``on_ready`` (once the loop can answer an arming). ``PARAM_GROUPS``: the loop's parameters,
    declared with the driver's."""

    PARAM_GROUPS: tuple[ParamGroup, ...]

    def __call__(self, node: Any, params: Mapping[str, Any], control: Any, engagement: Engagement,
                 accept: Callable[[list[float]], None], on_ready: Callable[[], None]) -> CycleLoop: ...


def hosted_loop(composed: bool, hosted: HostedLoop | None) -> HostedLoop | None:
    """The loop to host: ``hosted`` when composed, None when not; composed without one is refused."""
    if not composed:
        return None
    if hosted is None:
        raise ConfigError(f"composed: true: this driver_node hosts no control loop; the composed driver is "
                          f"package {HOST}'s (uwarm run {HOST} driver_node)")
    return hosted
