"""driver_node: the rig's actuators behind sim_node's topics. Thin: the cores decide.

Out: ``/joint_states`` (rad, rad/s, N m), ``/driver/status`` (uwarm_msgs/ActuatorStatus),
``/diagnostics``, and the plant's engagement, as sim_node offers it (uwarm_ros.engagement_ros):
``/plant/engagement`` latched, services ``/plant/arm``, ``/plant/disarm``, ``/plant/reset_faults``;
``/robot_description`` once, latched: the arm's URDF with this driver's position and torque limits
(uwarm_core.urdf). In: ``/joint_command``; or, with ``composed: true``, the control loop runs in this
node, on its control thread (the loop a host hands it: uwarm_driver.hosted, uwarm_host): ``/reference``
in, ``/joint_command`` and ``/adrc/state`` out.

The transport is the one ``transport`` names (uwarm_driver.transport's registry: canopen, rs232,
or one another package declares, such as uwarm_virtual's in-process drives); the node never asks
which. Each period (absolute deadlines on the steady clock): faults from the transport -> engagement;
the command deadline (no fresh command for 3 periods: a stop, the drives holding); the command
filter's torque (zero unless armed) -> the transport (RPDO + SYNC, or one RS232 frame; a hold
while the plant holds); the
feedback of that cycle -> ``/joint_states``. At start-up, drives the transport finds holding the arm
(a driver killed or stopped while they held: uwarm_driver.adoption) are adopted: the plant starts in
HOLDING (``Engagement.adopt``, its own hold timeout) and goes on commanding the hold; a hold it
cannot confirm is not adopted, and says why (the engagement's reason, ``adoption`` on /diagnostics).
The hardware's lifecycle (unconfigured,
inactive, active, fault: uwarm_driver.lifecycle) is one state object: the transport is held as a
context manager from the start to the node's destruction; one that does not come up leaves the node
running in FAULT, refusing arming with the reason. Wall clock always: the rig has no sim time.
The cycle and the commands run on a thread of their own (uwarm_ros.control_thread);
the services run on the executor, under the thread's lock. Health on ``/diagnostics``: the
cycle's rate, jitter, deadline misses (a cycle longer than a period, or a late one) and its
time from start to feedback published (latency), next to arming and faults.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from uwarm_core.config import ConfigError, control_rate_hz, period_s, refuse_retired
from uwarm_core.engagement import CycleClock, Engagement
from uwarm_core.events import Throttle
from uwarm_core.loop_stats import ERROR, OK, WARN, LoopStats
from uwarm_core.model import ARM, ArmParams
from uwarm_core.names import DRIVER_STATUS, JOINT_COMMAND, JOINT_STATES, joint_order
from uwarm_core.urdf import JointLimits
from uwarm_ros.control_thread import ControlThread
from uwarm_ros.diagnostics import DiagnosticsPublisher, apply_realtime_options
from uwarm_ros.engagement_ros import EngagementServer
from uwarm_ros.params import declare_params
from uwarm_ros.rosutil import (
    PUBLISH_QOS,
    STATE_QOS,
    make_node_options,
    node_params,
    publish_robot_description,
    publish_run_config,
    run_node,
)

from uwarm_msgs.msg import ActuatorStatus, JointTorqueCommand

from .adoption import UNCONFIRMED, Found
from .cycle_timing import feedback_wait_s, late_warning
from .driver_params import DRIVER_OWN, driver_node_params
from .hosted import HostedLoop, hosted_loop
from .lifecycle import Lifecycle
from .limits import CommandFilter, inside_pose, limits_from_params, outside, predicted_stop
from .transport import DriveLimits, make_transport

LIMIT_LOG_S = 1.0  # a limit the filter applies every period is logged at most once a second
RETIRED = {"canopen.virtual_hardware": "was replaced by transport: virtual_canopen (package uwarm_virtual)"}


class DriverNode(Node):
    """The driver's ROS node. Over 200 lines because it is the one adapter between ROS and the driver's
    pure parts (engagement, limits, lifecycle, adoption, the transport): each method is a few lines that
    call one of them, and all share the node's publishers and the control thread's lock."""

    def __init__(self, hosted: HostedLoop | None = None) -> None:
        super().__init__("driver_node", **make_node_options())
        given = node_params(self)
        composed = DRIVER_OWN["composed"].read(given)
        loop = hosted_loop(composed, hosted)
        p = declare_params(self, driver_node_params(DRIVER_OWN["transport"].read(given),
                                                    loop.PARAM_GROUPS if loop is not None else ()))
        self.joints = list(ARM["arm.joint_names"].read(p))
        n = len(self.joints)
        rate = control_rate_hz(p)
        self.period = period_s(rate)
        refuse_retired(p, RETIRED)
        rated = tuple(DRIVER_OWN["rated_torque"].read(p, n=n))
        self.limits, warnings = limits_from_params(p, n, self.period)
        for w in warnings:
            self.get_logger().warning(w)
        self.last_q: list[float] | None = None  # the last positions published (the arming checks the limits on them)
        self.limit_stop: tuple[int, str] | None = None  # (epoch, what was said) of the last predictive stop
        self.limit_log = Throttle(LIMIT_LOG_S)
        self.engagement = Engagement.from_params(self.period, p)
        self.cycle_clock = CycleClock(self.period)
        self.transport = make_transport(p, DriveLimits(self.period, rated, tuple(self.limits.torque)))
        self.limits = self.limits.with_link(self.transport.answer_s)  # the stop's lag counts the line's wire
        self.filter = CommandFilter(self.limits)
        self.life = Lifecycle(DRIVER_OWN["startup_grace_s"].read(p), time.monotonic())
        self.hardware = contextlib.ExitStack()  # the transport's ``with``, open from its start to destroy_node
        self.found: Found | None = None  # what the transport found the drives doing at start-up, once known
        self.warnings: dict[str, str] = {}
        self.pub_state = self.create_publisher(JointState, JOINT_STATES, PUBLISH_QOS)
        self.pub_status = self.create_publisher(ActuatorStatus, DRIVER_STATUS, PUBLISH_QOS)
        self.control = ControlThread(self)
        self.composed = None
        if loop is not None:  # the controller in this process: no /joint_command from outside
            self.composed = loop(self, p, self.control, self.engagement, self.accept,
                                 on_ready=lambda: self.diag.publish())  # uwarm arm waits for it
        else:
            self.control.subscribe(JointTorqueCommand, JOINT_COMMAND, STATE_QOS, self.on_command, publisher_gid=True)
        self.plant_if = EngagementServer(self, self.engagement, self.control.lock, self.transport.name,
                                         self.cycle_clock,
                                         ready=self.life.ready, reset_faults=self.reset_faults,
                                         starting=lambda: self.life.starting,
                                         outside=self.outside_limits,
                                         commands=None if composed else JOINT_COMMAND,  # one writer (uwarm_core.writer)
                                         states=self.pub_state)
        for name, service in self.transport.services().items():  # virtual hardware's fault injection
            self.create_service(Trigger, name, self._locked(self._trigger(name, service)))
        publish_run_config(self, "uwarm_driver")
        publish_robot_description(self, ArmParams.from_params(p), JointLimits(
            effort=self.limits.torque, lower=self.limits.position_min, upper=self.limits.position_max))
        try:
            self.hardware.enter_context(self.transport)
            self.life.configured()
            self.adopt()  # known at once over CAN; RS232: at the box's first answer (tick)
        except Exception as exc:  # a rig that does not come up is a fault, not a crash
            if not self.life.up:  # the transport's start failed (else the adoption did: the transport is up)
                self.life.failed(str(exc))
            self.engagement.fault("driver", 0, f"start-up failed: {exc}")
            self.plant_if.publish()
            self.get_logger().error(f"transport start-up failed: {exc}")
        self.loop = LoopStats(self.period)  # latency: the cycle, start -> feedback published
        self.rt = apply_realtime_options(p)
        late = late_warning(self.transport.name, self.period, self.transport.answer_s)
        # /diagnostics, read by `uwarm status`: fixed at start-up, as the link's timing is
        self.link_values = {"link": late or "answers within the cycle", "link.late": str(late is not None)}
        runner = self.composed.runner if self.composed is not None else None
        self.diag = DiagnosticsPublisher(self, self.loop, hardware_id=self.transport.name, options=self.rt.applied,
                                         extra=lambda: {"commands_refused": self.filter.refused,
                                                        "adoption": str(self.found) if self.found else
                                                        "looking" if self.life.up else "none: the transport is not up",
                                                        **self.link_values, **self.plant_if.values(),
                                                        **self.transport.health(),
                                                        **(runner.status() if runner is not None else {})},
                                         level=self.diagnostic_level,
                                         controller_stats=runner.stats if runner is not None else None)
        self.control.every(self.period, self.tick)
        self.life.activate()
        self.get_logger().info(f"{self.transport.name} driver at {rate:g} Hz"
                               + (f", composed with controller '{runner.controller.name}'" if runner else "")
                               + ", disarmed: call /plant/arm to apply torque"
                               f" (gc {self.rt.applied['gc']}, {self.rt.applied['sched']})")
        if late is not None:
            self.get_logger().warning(late)
        self.control.start()

    def _locked(self, callback: Any) -> Any:
        """A service callback run under the control thread's lock (it touches arming and the transport)."""
        def run(req: Any, res: Any) -> Any:
            with self.control.lock:
                return callback(req, res)
        return run

    def _trigger(self, name: str, service: Any) -> Any:
        """A transport's extra service as a Trigger, its answer logged."""
        def run(_req: Any, res: Trigger.Response) -> Trigger.Response:
            res.success, res.message = service()
            self.get_logger().warning(f"{name}: {res.message}")
            return res
        return run

    # ---- inputs -----------------------------------------------------------------------------------
    def on_command(self, msg: JointTorqueCommand, gid: bytes) -> None:
        order = joint_order(list(msg.name), self.joints)
        effort = list(msg.effort)
        why = "joint names do not match" if order is None or len(effort) != len(msg.name) else None
        if why is not None:
            self.get_logger().warning(f"command refused: {why}", throttle_duration_sec=1.0)
            return
        if not self.plant_if.admit(gid):  # another publisher than this arming's writer
            return
        self.accept([effort[i] for i in order])

    def accept(self, effort: list[float]) -> None:
        """A command in joint order (from /joint_command, or the composed loop): checked, then held
        for the next cycle if the plant is armed."""
        values, why = self.filter.check(effort)
        if why is not None:
            self.get_logger().warning(f"command refused: {why}", throttle_duration_sec=1.0)
        elif self.engagement.command(self.cycle_clock()):
            self.filter.submit(values)
        elif note := self.engagement.ignored_note(self.cycle_clock()):
            self.get_logger().warning(note, throttle_duration_sec=2.0)

    def adopt(self) -> None:
        """Once the transport knows what the drives were doing at start-up: a hold it confirmed is adopted
        (HOLDING, the transport holding on; refused by the engagement, the transport lets go); one it could
        not confirm is said, and not adopted (the transport's usual start already let it go)."""
        found = self.transport.found
        if self.found is not None or found is None:
            return
        self.found = found
        log = self.get_logger()
        if found.adopt:
            ok, why = self.engagement.adopt(self.cycle_clock(), found.text)
            if ok:
                log.warning(why)
            else:
                self.transport.release()
                log.warning(f"{why}: the drives let go")
        elif found.verdict == UNCONFIRMED:
            log.warning(self.engagement.not_adopted(found.text))
        else:
            log.info(f"start-up: the drives were not holding ({found.text})")
        self.plant_if.publish()

    def outside_limits(self) -> tuple[list[str], tuple[float, ...] | None]:
        """The joints outside the position limits at the last joint state, and the pose inside to return
        to; None before any joint state (where the arm is, nobody knows yet: no arming)."""
        if self.last_q is None:
            return ["no joint position read yet: the position limits cannot be checked"], None
        return outside(self.limits, self.last_q, self.joints), inside_pose(self.limits, self.last_q)

    def _cleared(self) -> None:
        """Every fault is gone: /diagnostics says the last error is history, not news."""
        if not self.engagement.faults:
            self.loop.clear_error()

    def _say_fault(self, text: str) -> None:
        """A fault in the start-up grace (the hardware, or the virtual hardware, still coming up) is a
        WARN: a clean start logs no ERROR. It is a fault all the same: arming is refused meanwhile."""
        if self.life.in_grace:
            self.get_logger().warning(f"{text} (start-up: waiting up to {self.life.grace_s:g} s for the hardware)")
        else:
            self.get_logger().error(text)

    def reset_faults(self) -> tuple[bool, str]:
        """/plant/reset_faults: the transport's fault reset, then clear what it says is gone."""
        if not self.life.up:
            return False, f"fault reset failed: the transport is not up ({self.life.error})"
        try:
            self.transport.reset_faults()
        except Exception as exc:  # report, keep the fault
            return False, f"fault reset failed: {exc}"
        for f in list(self.engagement.faults):
            if f.source != "driver" and self.transport.faults_gone(f.source):
                self.engagement.clear_fault(f.source)
        self._cleared()
        if self.engagement.faults:
            return False, "still active: " + "; ".join(str(f) for f in self.engagement.faults)
        return True, "faults cleared (still disarmed)"

    # ---- the cycle ----------------------------------------------------------------------------------
    def tick(self) -> None:
        t0 = time.perf_counter()
        self.cycle_clock.tick()
        if self.life.up:
            for ev in self.transport.poll():
                if ev.kind == "fault":
                    self.loop.error(f"{ev.source}: {ev.text}")
                    if self.engagement.fault(ev.source, ev.code, ev.text):
                        self._say_fault(f"fault: {ev.source}: {ev.text}: disarmed, zero torque")
                        self.diag.publish()  # a new fault on /diagnostics at once, not at the next report
                elif ev.kind == "warning":
                    self.warnings[ev.source] = ev.text
                elif ev.kind == "clear":  # the cause is gone: clear it, but stay disarmed
                    self.engagement.clear_fault(ev.source)
                    self._cleared()
                    self.get_logger().info(f"{ev.source}: {ev.text}: fault cleared, still disarmed")
        # the hardware did not come up in the grace time: now it is an error
        if self.life.grace_over(time.monotonic()) and self.engagement.faults:
            self.get_logger().error(f"still faulted after the start-up grace of {self.life.grace_s:g} s: "
                                    + "; ".join(str(f) for f in self.engagement.faults))
        tripped = self.engagement.check(self.cycle_clock())
        if tripped is not None:
            self.get_logger().warning(tripped)
        readings = self.transport.readings() if self.life.up else []
        q = [r.position for r in readings] if readings else None
        if self.engagement.armed and q is not None and (why := predicted_stop(
                self.limits, q, [r.velocity for r in readings], self.joints)) is not None:
            _, said = self.engagement.disarm(f"position limit: {why}", self.cycle_clock())
            self.limit_stop = (self.engagement.epoch, said)
            self.get_logger().error(said)
            self.diag.publish()  # the stop on /diagnostics at once
        if self.composed is not None:
            self.composed.follow()  # an arming is answered at once, from the last state, this cycle
        self.plant_if.publish()  # only when the engagement changed
        res = self.filter.step(self.engagement.armed, q)
        for e in res.events:
            if (text := self.limit_log.say(e, time.monotonic())) is not None:
                self.get_logger().warning(text)
        if self.life.up:
            self.transport.cycle(res.torque, enable=self.engagement.armed, hold=self.engagement.holding)
            self.transport.await_feedback(feedback_wait_s(self.period))
            received = time.perf_counter()
            self.adopt()  # before the state goes out: an arming needs one, and must find the hold adopted
            readings, fresh = self.transport.readings(), self.transport.has_feedback
            now = self.get_clock().now()
            if self.composed is not None and fresh:  # read, update, write: the answer first, the topics after
                self.composed.update(now.nanoseconds, self.joints, readings, now.nanoseconds, received)
            self.publish(readings, fresh, now)
            self.loop.latency(time.perf_counter() - t0)
        if self.composed is not None:
            self.composed.check_stale(self.get_clock().now().nanoseconds)
        self.loop.tick(t0)
        self.rt.idle()

    def publish(self, readings: list[Any], states: bool, now: Any) -> None:
        """/joint_states (once every joint has reported) and /driver/status, stamped ``now``."""
        stamp = now.to_msg()
        if states:  # never a placeholder 0 rad as a joint state: a controller would start from it
            js = JointState()
            js.header.stamp = stamp
            js.name = self.joints
            js.position = [r.position for r in readings]
            self.last_q = list(js.position)
            js.velocity = [r.velocity for r in readings]
            js.effort = [r.torque for r in readings]
            self.pub_state.publish(js)
        st = ActuatorStatus()
        st.header.stamp = stamp
        st.name = self.joints
        st.statusword = [r.statusword for r in readings]
        st.state = [r.state for r in readings]
        st.fault_code = [r.error_code for r in readings]
        st.fault_text = [r.error_text for r in readings]
        st.temperature = [math.nan] * len(readings)
        st.armed, st.arming_state = self.engagement.armed, self.engagement.state
        st.mode, st.transport = self.transport.mode, self.transport.name
        st.active_faults = [str(f) for f in self.engagement.faults]
        self.pub_status.publish(st)

    def diagnostic_level(self) -> tuple[int, str] | None:
        """/diagnostics: ERROR with the active faults, WARN with the transport's warnings, a deadline
        disarm or a position-limit stop; else the loop's own verdict (misses, rate, errors)."""
        e = self.engagement
        if e.faults:
            return ERROR, "; ".join(str(f) for f in e.faults)
        if self.warnings:
            return WARN, "; ".join(self.warnings.values())
        if e.disarmed_by_deadline:
            return WARN, e.reason
        if self.limit_stop is not None and self.limit_stop[0] == e.epoch and not e.armed:  # until armed again
            return WARN, self.limit_stop[1]
        if self.found is not None and self.found.verdict == UNCONFIRMED and not e.epoch:
            return WARN, f"start-up: the drives' hold not adopted: {self.found.text}"
        if self.composed is not None and (said := self.composed.runner.health()) is not None and said[0] > OK:
            return said
        return None

    def on_stop(self) -> None:
        """A clean stop of an armed plant holds (the transport leaves the drives holding under their own
        watch) and says so before the transport stops."""
        with self.control.lock:
            self.engagement.disarm(f"{self.get_name()} stopping", self.cycle_clock())
            if self.life.up and self.engagement.holding:
                self.transport.cycle([0.0] * len(self.joints), enable=False, hold=True)
            self.plant_if.publish()

    def destroy_node(self) -> None:
        try:
            self.control.stop()  # no cycle runs while the transport stops
            self.life.deactivate()
            self.hardware.close()  # the transport's ``with`` ends: closed if it was up
            self.life.finalized()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None, hosted: HostedLoop | None = None) -> int:
    """``hosted``: the control loop to run in the cycle when composed (a host's executable gives it)."""
    try:
        return run_node(lambda: DriverNode(hosted), args)
    except ConfigError as exc:
        print(f"configuration error: {exc}")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
