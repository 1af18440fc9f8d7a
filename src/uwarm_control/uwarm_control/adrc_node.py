"""adrc_node: runs the active controller (ADRC or a baseline) at the control rate, event-driven.

The loop's logic (reference matching, engagement, staleness, bumpless switching) is the pure
``uwarm_control.loop_runner.ControlLoop``, so another host (driver_node, composed) can run the
same loop; this node only adapts it to ROS:

- messages in, plain values out: states, references and the plant's latched engagement
  (``/plant/engagement``) go to the runner; its commands go out on /joint_command, the ADRC's
  internals on /adrc/state;
- it hosts every registered controller (``controller``: uwarm_control.registry, uwarm's six and
  those other packages declare; the name stays adrc_node because users know it); a ROS parameter
  change is validated by the runner (which builds every hosted controller from it) and refused
  with the runner's reason;
- event-driven rather than timer-driven: the command is computed the moment a joint state
  arrives, the lowest state-to-command latency and what makes lockstep simulation possible;
- states, references, the engagement, /clock and the stale check run on the node's control
  thread (uwarm_ros.control_thread), away from the executor that serves parameters and
  diagnostics; staleness is judged on the node's clock (sim time on sim graphs, so a lockstep
  sim waiting for us is never stale);
- one plant: it follows the engagement of one plant process (its ``instance``) and uses only the
  states of that plant's publisher (its ``states_gid``; uwarm_core.plant_source); another plant's
  are refused, counted and named (``plant.*`` in /diagnostics, one WARN each);
- /diagnostics carries the loop's timing (latency: state receipt to command out) and the
  runner's status, its guard's (``guard.*``: the limit-cycle rule online, uwarm_control.guard) included.
"""

from __future__ import annotations

import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from uwarm_core.engagement import ENGAGEMENT_TOPIC
from uwarm_core.names import JOINT_STATES, REFERENCE
from uwarm_core.plant_source import FIRST_REFUSED, FOLLOW, PlantFollower
from uwarm_ros.control_thread import ControlThread
from uwarm_ros.diagnostics import DiagnosticsPublisher, apply_realtime_options
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS, follow_engagement
from uwarm_ros.params import declare_params
from uwarm_ros.publisher_gid import publisher_nodes
from uwarm_ros.rosutil import (
    STATE_QOS,
    event_sink,
    make_node_options,
    publish_run_config,
    run_node,
    stamp_to_ns,
)

from uwarm_core import kernel
from uwarm_msgs.msg import Engagement, JointReference

from .adrc_params import ADRC_NODE
from .loop_ros import LoopOutput, on_reference, parameter_callback
from .loop_runner import Command, ControlLoop


class AdrcNode(Node):
    def __init__(self) -> None:
        super().__init__("adrc_node", **make_node_options())
        p = declare_params(self, ADRC_NODE)
        self.runner = ControlLoop(p, on_event=event_sink(self.get_logger()),
                                  on_ready=lambda: self.diag.publish())  # said at once: uwarm engage waits for it
        self.joints = self.runner.joints
        self.loop = self.runner.stats
        self.output = LoopOutput(self, self.runner)
        # The control path (states, references, the law, the command) runs on a thread of its
        # own; parameters and diagnostics stay on the executor, under its lock.
        self.control = ControlThread(self)
        # The engagement first: when it and a state are both waiting, the arming is seen first.
        self.control.subscribe(Engagement, ENGAGEMENT_TOPIC, ENGAGEMENT_QOS, self.on_engagement)
        self.control.subscribe(JointState, JOINT_STATES, STATE_QOS, self.on_state, publisher_gid=True)
        self.plant = PlantFollower()
        self.control.subscribe(JointReference, REFERENCE, STATE_QOS, self.on_reference)
        self.add_on_set_parameters_callback(parameter_callback(self.runner, self.control.lock))
        publish_run_config(self, "uwarm_control")
        # The stale check runs every period on the steady clock, on the control thread with /clock.
        self.control.take_clock()
        self.control.every(self.runner.dt, self.check_stale)
        self.rt = apply_realtime_options(p)
        self.diag = DiagnosticsPublisher(self, self.loop, hardware_id="controller", options=self.rt.applied,
                                         extra=self.status, level=self.runner.health)
        self.control.start()

    def destroy_node(self) -> None:
        self.control.stop()
        super().destroy_node()

    def status(self) -> dict[str, object]:
        p = self.plant
        return {**self.runner.status(), "plant.instance": p.instance or "none", "plant.refused": p.total_refused,
                "plant.others": "; ".join(p.others()) or "none", "plant.refused_states": p.total_refused_states}

    def on_engagement(self, msg: Engagement) -> None:
        follow, before = follow_engagement(self, self.plant, msg, "controller")
        if not follow:
            return
        if before is not None:
            self.runner.forget_plant()
        self.send(self.runner.on_engagement(str(msg.state), int(msg.epoch), str(msg.reason)))

    def on_reference(self, msg: JointReference) -> None:
        self.send(on_reference(self.runner, msg))

    def on_state(self, msg: JointState, gid: bytes) -> None:
        t_recv = time.perf_counter()
        verdict = self.plant.admit_state(gid)
        if verdict != FOLLOW:
            if verdict == FIRST_REFUSED:
                who = publisher_nodes(self, JOINT_STATES).get(gid, f"gid {gid.hex()}")
                self.get_logger().warning(
                    f"joint states from {who} refused (not used): this controller uses those of plant "
                    f"{self.plant.instance}; another plant publishes on this ROS domain")
            return
        self.send(self.runner.on_state(stamp_to_ns(msg.header.stamp), msg.name, msg.position, msg.velocity,
                                       msg.effort, self.get_clock().now().nanoseconds, t_recv))

    def check_stale(self) -> None:
        self.send(self.runner.check_stale(self.get_clock().now().nanoseconds, time.monotonic()))

    def send(self, command: Command | None) -> None:
        if self.output.send(command):
            self.rt.idle()  # GC in the slack after the answer


def main(args: list[str] | None = None) -> int:
    kernel.interpret()
    return run_node(AdrcNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
