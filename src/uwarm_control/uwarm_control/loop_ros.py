"""The control loop's ROS side, for every host of ``loop_runner.ControlLoop`` (adrc_node, and
driver_node composed): its commands on /joint_command, the ADRC's internals on /adrc/state, a
reference message as the runner's plain values, and a parameter change handed to the runner."""

from __future__ import annotations

import time
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from uwarm_core.names import ADRC_STATE, JOINT_COMMAND
from uwarm_ros.rosutil import PUBLISH_QOS, ns_to_stamp, stamp_to_ns

from uwarm_msgs.msg import AdrcState, JointReference, JointTorqueCommand

from .loop_runner import Command, ControlLoop


class LoopOutput:
    """The runner's publishers on ``node``; ``send`` also times a law's answer in the runner's stats."""

    def __init__(self, node: Any, runner: ControlLoop) -> None:
        self.runner = runner
        self.pub_cmd = node.create_publisher(JointTorqueCommand, JOINT_COMMAND, PUBLISH_QOS)
        self.pub_state = node.create_publisher(AdrcState, ADRC_STATE, PUBLISH_QOS)

    def send(self, command: Command | None, handed_s: float | None = None) -> bool:
        """Publish the runner's command; True if it was the law's answer (timed, internals out). The
        answer is timed from its state's receipt to ``handed_s`` (a host that takes the command in
        process, before this publishes it for the recorder) or to its publication here."""
        if command is None:
            return False
        cmd = JointTorqueCommand()
        cmd.header.stamp = ns_to_stamp(command.stamp_ns)
        cmd.name = self.runner.joints
        cmd.effort = list(command.effort)
        cmd.controller = command.controller
        cmd.seq = command.seq
        self.pub_cmd.publish(cmd)
        if command.kind != "law":
            return False
        t_out = time.perf_counter() if handed_s is None else handed_s
        self.runner.stats.latency(t_out - command.received_s)
        self.runner.stats.tick(t_out)
        self._internals(cmd.header.stamp)
        return True

    def _internals(self, stamp: Any) -> None:
        s = self.runner.internals()
        if s is None:
            return  # the baselines have no observer: their torque and error are in the other topics
        msg = AdrcState()
        msg.header.stamp = stamp
        msg.name = self.runner.joints
        msg.td_v1, msg.td_v2 = s.v1.tolist(), s.v2.tolist()
        msg.eso_z1, msg.eso_z2, msg.eso_z3 = s.z1.tolist(), s.z2.tolist(), s.z3.tolist()
        msg.u, msg.u_comp, msg.tau, msg.error = s.u.tolist(), s.U.tolist(), s.tau.tolist(), s.error.tolist()
        msg.tau_applied = s.tau_applied.tolist()
        self.pub_state.publish(msg)


def on_reference(runner: ControlLoop, msg: JointReference) -> Command | None:
    return runner.on_reference(stamp_to_ns(msg.header.stamp), msg.name, msg.position, msg.velocity, msg.acceleration)


def parameter_callback(runner: ControlLoop, lock: Any) -> Any:
    """An on-set-parameters callback: the runner validates the change (building every hosted law)."""
    def check(params: list[Any]) -> SetParametersResult:
        ok, reason = runner.propose({prm.name: prm.value for prm in params}, lock)
        return SetParametersResult(successful=ok, reason=reason)
    return check
