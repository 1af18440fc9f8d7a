"""driver_node composed (``composed: true``): the control loop on the driver's own control thread.

As ros2_control's controller manager runs read, update and write in one cycle, the driver then
hosts ``uwarm_control.loop_runner.ControlLoop`` (adrc_node's loop, the same object), handed to it
through its injection point (uwarm_driver.hosted's ``HostedLoop``: this class): each cycle's
feedback goes to the runner the moment it is read, and its answer takes the driver's own command
path (the limits, the engagement's deadline) for the next cycle, with no DDS hop between
state and command. Everything else stays as in the two-node graph: /joint_command and
/adrc/state are published for the recorder and live tools, the controllers' gains are this
node's parameters (validated by the runner, refused with its reason), the engagement is the
plant's own (followed in-process), references come from reference_node, and /diagnostics carries
the runner's state (``ready``: what ``uwarm arm`` waits for) beside the driver's.

The driver imports no controller code: this host, above both, builds the node with the loop
(uwarm_host.driver_node, the composed profiles' executable).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from uwarm_control.adrc_params import LOOP_GROUPS
from uwarm_control.loop_ros import LoopOutput, on_reference, parameter_callback
from uwarm_control.loop_runner import Command, ControlLoop
from uwarm_core.engagement import Engagement
from uwarm_core.names import REFERENCE
from uwarm_driver.transport import JointReading
from uwarm_ros.rosutil import STATE_QOS, event_sink

from uwarm_msgs.msg import JointReference


class ComposedLoop:
    """The loop in driver_node's cycle (uwarm_driver.hosted's ``CycleLoop``); the class is the driver's
    ``HostedLoop``: it declares adrc_node's loop and controller keys with the driver's."""

    PARAM_GROUPS = LOOP_GROUPS

    def __init__(self, node: Any, params: Any, control: Any, engagement: Engagement,
                 accept: Callable[[list[float]], None], on_ready: Callable[[], None]) -> None:
        self.runner = ControlLoop(params, on_event=event_sink(node.get_logger()), on_ready=on_ready)
        self.output = LoopOutput(node, self.runner)
        self.engagement = engagement
        self.accept = accept
        self._seen: tuple[str, int] | None = None
        control.subscribe(JointReference, REFERENCE, STATE_QOS, self.on_reference)
        node.add_on_set_parameters_callback(parameter_callback(self.runner, control.lock))

    def on_reference(self, msg: JointReference) -> None:
        self._send(on_reference(self.runner, msg))

    def follow(self) -> None:
        """The plant's engagement, as adrc_node gets it latched: the runner sees each change once."""
        e = self.engagement
        if (e.state, e.epoch) != self._seen:
            self._seen = (e.state, e.epoch)
            self._send(self.runner.on_engagement(e.state, e.epoch, e.reason))

    def update(self, stamp_ns: int, names: Sequence[str], readings: Sequence[JointReading], now_ns: int,
               received_s: float) -> None:
        """This cycle's feedback: the runner's answer goes to the driver's command path."""
        self._send(self.runner.on_state(stamp_ns, names, [r.position for r in readings],
                                        [r.velocity for r in readings], [r.torque for r in readings],
                                        now_ns, received_s))

    def check_stale(self, now_ns: int) -> None:
        self._send(self.runner.check_stale(now_ns, time.monotonic()))

    def _send(self, command: Command | None) -> None:
        """To the driver's command path first (timed there: the loop's state -> command), then on
        /joint_command for the recorder and the live tools."""
        if command is not None:
            self.accept(list(command.effort))
            self.output.send(command, handed_s=time.perf_counter())
