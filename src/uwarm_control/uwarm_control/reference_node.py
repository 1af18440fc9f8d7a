"""reference_node: publishes the joint reference on /reference at the control rate.

Sources (``uwarm_control.reference_sources``), switchable at run time with the ``source``
parameter or by sending input:

- ``analytic``: the configured ``reference.kind`` (Eq. 17, or a plan made from the params);
- ``trajectory``: trajectory_msgs/JointTrajectory on ``/reference/trajectory`` (accepted or
  rejected with a reason in the log; a rejected one leaves the reference running);
- ``planned``: geometry_msgs/PointStamped tip goals on ``/reference/goal`` (x, y in the task
  plane, m), planned from the current reference.

On sim time it is driven by /clock: each time the clock reaches a new control instant
k * period it publishes the reference for exactly that instant, so stamps match the sim's
joint states (and a repeated clock, a lockstep resend, repeats the same reference). On wall
time a timer does the same.

The reference starts at engagement, from where the arm is (``uwarm_control.engaged_reference``):
while the plant (``/plant/engagement``) is not armed it is the measured pose (``/joint_states``);
armed, it holds the pose of the arming until ``/reference/start`` (std_srvs/Trigger: the
``source`` parameter's source), which approaches the source's first point within
``approach.*`` limits and then runs it from its t = 0; ``/reference/hold`` brings it to rest
where it is. Trajectories, goals and starts while the plant is not armed are refused with the
reason. With ``clock_mode: lockstep`` (the lockstep sim holds sim time until armed) the source
runs from sim time 0, as the run starts.

One plant: like the controller, it follows one plant's engagement and uses only that plant's states
(uwarm_core.plant_source); those come on a thread of their own (uwarm_ros.control_thread), taken with
their publishers' GIDs.

``/reference/state`` (uwarm_msgs/ReferenceState, latched) says the phase at every change, with the
started analytic source's t = 0: the scenario clock, on which the realtime sim runs its disturbance
and a report measures the run. Off lockstep, ``end_after_s`` ends the run that long after that t = 0
(the reference of that instant is published first); a hold, a disarm or another source stops the count.
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from uwarm_core.config import control_rate_hz, period_ns
from uwarm_core.engagement import ARMED, ENGAGEMENT_TOPIC, HOLD_SERVICE, REFERENCE_STATE_TOPIC, START_SERVICE
from uwarm_core.loop_stats import LoopStats
from uwarm_core.names import CLOCK, JOINT_STATES, REFERENCE, joint_order
from uwarm_core.plant_source import FOLLOW, PlantFollower
from uwarm_ros.control_thread import ControlThread
from uwarm_ros.diagnostics import DiagnosticsPublisher
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS, follow_engagement
from uwarm_ros.params import declare_params
from uwarm_ros.rosutil import (
    PUBLISH_QOS,
    STATE_QOS,
    make_node_options,
    ns_to_stamp,
    publish_run_config,
    run_node,
    stamp_to_ns,
)

from uwarm_core import kernel
from uwarm_msgs.msg import Engagement, JointReference, ReferenceState

from .engaged_reference import ApproachLimits, EngagedReference
from .reference_params import REFERENCE_NODE, REFERENCE_OWN
from .reference_sources import KIND, ReferenceMux
from .trajectory import JointTrajectory, TrajectoryPoint


def _duration_s(d) -> float:
    return d.sec + d.nanosec * 1e-9


class ReferenceNode(Node):
    def __init__(self) -> None:
        super().__init__("reference_node", **make_node_options())
        p = declare_params(self, REFERENCE_NODE)
        rate = control_rate_hz(p)
        self.period_ns = period_ns(rate)
        self.joints = REFERENCE_OWN["joints"].read(p)
        self.params = p
        self.immediate = REFERENCE_OWN["clock_mode"].read(p) == "lockstep"
        self.limits = ApproachLimits.from_params(p, len(self.joints))
        self.source0 = REFERENCE_OWN["source"].read(p)
        self.end_after_s = REFERENCE_OWN["end_after_s"].read(p)
        self.gate = self._new_gate()
        self.last_k: int | None = None
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.t0 = 0 if self.sim_time else self.get_clock().now().nanoseconds
        self.pub = self.create_publisher(JointReference, REFERENCE, PUBLISH_QOS)
        self.pub_state = self.create_publisher(ReferenceState, REFERENCE_STATE_TOPIC, ENGAGEMENT_QOS)
        self._said: tuple[object, ...] | None = None
        # Engagement and states before /clock: in lockstep the arming is known before t = 0 comes.
        self.plant = PlantFollower()
        self.create_subscription(Engagement, ENGAGEMENT_TOPIC, self.on_engagement, ENGAGEMENT_QOS)
        self.states = ControlThread(self, "states")
        self.states.subscribe(JointState, JOINT_STATES, STATE_QOS, self.on_state, publisher_gid=True)
        self.create_subscription(JointTrajectoryMsg, "/reference/trajectory", self.on_trajectory, STATE_QOS)
        self.create_subscription(PointStamped, "/reference/goal", self.on_goal, STATE_QOS)
        self.create_service(Trigger, START_SERVICE, self.on_start)
        self.create_service(Trigger, HOLD_SERVICE, self.on_hold)
        self.add_on_set_parameters_callback(self.on_parameters)
        if self.sim_time:
            self.create_subscription(Clock, CLOCK, self.on_clock,
                                     QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        else:
            self.create_timer(self.period_ns / 1e9, self.on_timer)
        publish_run_config(self, "uwarm_control")
        # Health: period between published references; latency = /clock (or timer) -> publish.
        self.loop = LoopStats(self.period_ns / 1e9)
        self.diag = DiagnosticsPublisher(self, self.loop, hardware_id="reference",
                                         extra=lambda: {"source": self.gate.source, "phase": self.gate.phase,
                                                        "plant_armed": self.gate.armed,
                                                        "plant.instance": self.plant.instance or "none",
                                                        "plant.refused": self.plant.total_refused,
                                                        "plant.refused_states": self.plant.total_refused_states})
        self.get_logger().info(f"reference '{KIND.read(p)}' at {rate:g} Hz, "
                               f"source '{self.source0}', "
                               + ("lockstep: runs from sim time 0" if self.immediate else
                                  f"holds the arm's pose until armed and started ({START_SERVICE})"))
        self.publish_state()
        self.states.start()

    def destroy_node(self) -> None:
        self.states.stop()
        super().destroy_node()

    def _new_gate(self) -> EngagedReference:
        return EngagedReference(ReferenceMux(self.params, self.joints), self.limits, self.source0, self.immediate)

    @property
    def mux(self) -> ReferenceMux:
        return self.gate.mux

    def now_s(self) -> float:
        """The reference's own time: sim time, or wall time since the node started."""
        return (self.get_clock().now().nanoseconds - self.t0) / 1e9

    def publish_state(self) -> None:
        """/reference/state, when the phase, source, epoch or scenario zero changed since the last one."""
        g = self.gate
        zero = g.scenario_zero
        key = (g.phase, g.source, g.epoch, zero)
        if key == self._said:
            return
        self._said = key
        msg = ReferenceState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.phase, msg.source, msg.epoch = g.phase, g.source, int(g.epoch)
        msg.scenario_started = zero is not None
        if zero is not None:
            msg.scenario_zero = ns_to_stamp(self.t0 + round(zero * 1e9))
        self.pub_state.publish(msg)

    def run_over(self, now_s: float) -> bool:
        """Off lockstep: the started analytic source has run ``end_after_s`` from its t = 0."""
        ran = self.gate.analytic_time(now_s)
        return not self.immediate and self.end_after_s > 0 and ran is not None and ran >= self.end_after_s

    def end_run(self) -> None:
        self.get_logger().info(f"run complete: '{KIND.read(self.params)}' ran {self.end_after_s:g} s from its "
                               "start (end_after_s)")
        raise SystemExit(0)  # run_node's cleanup runs on the way out; the launcher ends the graph

    def on_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "source":
                outcome = self.gate.select(str(param.value), self.now_s())
                if not outcome.accepted:
                    return SetParametersResult(successful=False, reason=outcome.reason)
                self.get_logger().info(f"reference source '{param.value}': {outcome.reason or 'selected'}")
                self.publish_state()
        return SetParametersResult(successful=True)

    def on_engagement(self, msg: Engagement) -> None:
        with self.states.lock:  # the states' thread admits states by the plant followed, into the gate
            self._on_engagement(msg)

    def _on_engagement(self, msg: Engagement) -> None:
        follow, before = follow_engagement(self, self.plant, msg, "reference")
        if not follow:
            return
        if before is not None:  # nothing of the plant before (its pose, its hold) is this one's: its pose is held
            self.gate = self._new_gate()  # once it is known
        said = self.gate.on_engagement(msg.state == ARMED, int(msg.epoch), tuple(msg.recover_to))
        if said:
            self.get_logger().info(said)
        self.publish_state()

    def on_state(self, msg: JointState, gid: bytes) -> None:
        if self.plant.admit_state(gid) != FOLLOW:
            return  # another plant's (the controller names it)
        order = joint_order(list(msg.name), self.joints)
        if order is None or len(msg.position) != len(msg.name):
            return
        q = [float(msg.position[i]) for i in order]
        if all(math.isfinite(x) for x in q):
            self.gate.on_measured(q)

    def _answer(self, res: Trigger.Response, accepted: bool, reason: str) -> Trigger.Response:
        self.publish_state()
        res.success, res.message = accepted, reason
        if accepted:
            self.get_logger().info(reason)
        else:
            self.get_logger().warning(reason)
        return res

    def on_start(self, _req, res: Trigger.Response) -> Trigger.Response:
        outcome = self.gate.start(self.now_s())
        return self._answer(res, outcome.accepted, outcome.reason)

    def on_hold(self, _req, res: Trigger.Response) -> Trigger.Response:
        outcome = self.gate.hold(self.now_s())
        return self._answer(res, outcome.accepted, outcome.reason)

    def on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        traj = JointTrajectory(
            joint_names=list(msg.joint_names),
            points=[TrajectoryPoint(list(pt.positions), list(pt.velocities), list(pt.accelerations),
                                    _duration_s(pt.time_from_start)) for pt in msg.points],
            stamp=0.0 if stamp == 0 else (stamp - self.t0) / 1e9)
        result = self.gate.submit_trajectory(traj, self.now_s())
        self.publish_state()
        if result.accepted:
            self.get_logger().info(f"trajectory accepted ({result.mode}, {len(msg.points)} points, "
                                   f"until t = {result.end_time:.3f} s)")
        else:
            self.loop.error(f"trajectory rejected: {result.reason}")
            self.get_logger().warning(f"trajectory rejected: {result.reason}; the reference keeps going")

    def on_goal(self, msg: PointStamped) -> None:
        outcome = self.gate.plan_to((msg.point.x, msg.point.y), self.now_s())
        self.publish_state()
        if outcome.accepted:
            plan = self.mux.plan
            self.get_logger().info(f"goal ({msg.point.x:.3f}, {msg.point.y:.3f}) m planned: {plan}")
        else:
            self.loop.error(str(outcome.reason))
            self.get_logger().warning(f"{outcome.reason}; the reference keeps going")

    def publish_at(self, t_ns: int, stamp_ns: int) -> None:
        """The reference at time ``t_ns`` of the run, stamped ``stamp_ns`` (nothing before a pose is known)."""
        sample = self.gate.sample(t_ns / 1e9)
        if sample is None:
            return
        qd, dqd, ddqd = sample
        msg = JointReference()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.name = self.joints
        msg.position, msg.velocity, msg.acceleration = qd.tolist(), dqd.tolist(), ddqd.tolist()
        self.pub.publish(msg)
        self.publish_state()  # sampling ends an approach or a stop

    def on_clock(self, msg: Clock) -> None:
        t0 = time.perf_counter()
        k = stamp_to_ns(msg.clock) // self.period_ns
        if self.last_k is not None and k < self.last_k:
            # One publisher, reliable and in order: time going back is a new run (the sim was
            # restarted), not reordering. Start over with it, from the configured source.
            self.get_logger().warning(f"sim time went back from {self.last_k * self.period_ns / 1e9:.3f} s to "
                                      f"{k * self.period_ns / 1e9:.3f} s: a new run; the reference restarts "
                                      f"with it (source '{self.source0}')")
            self.loop.error("sim time went back: reference restarted")
            self.loop.restart()
            old, self.gate = self.gate, self._new_gate()
            if old.measured is not None:
                self.gate.on_measured(old.measured)
            self.gate.on_engagement(old.armed, old.epoch)
            self.last_k = None
        if self.last_k is None or k >= self.last_k:
            new = k != self.last_k  # a lockstep resend repeats the instant: not a cycle
            self.last_k = k
            self.publish_at(k * self.period_ns, k * self.period_ns)
            if new:
                t1 = time.perf_counter()
                self.loop.latency(t1 - t0)
                self.loop.tick(t1)
            if self.run_over(k * self.period_ns / 1e9):
                self.end_run()

    def on_timer(self) -> None:
        t0 = time.perf_counter()
        now = self.get_clock().now().nanoseconds
        self.publish_at(now - self.t0, now)
        t1 = time.perf_counter()
        self.loop.latency(t1 - t0)
        self.loop.tick(t1)
        if self.run_over((now - self.t0) / 1e9):
            self.end_run()


def main(args: list[str] | None = None) -> int:
    kernel.interpret()
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
