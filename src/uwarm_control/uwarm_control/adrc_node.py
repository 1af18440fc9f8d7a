"""adrc_node: runs the active controller (ADRC or a baseline) at the control rate, event-driven.

Hosts every controller of ``uwarm_control.controllers`` (``controller``: adrc, adrc_paper,
pd_fl, csmc); the name stays adrc_node because users know it. Gains are ROS parameters and
can be changed at run time: a change (or a controller switch) builds a new controller from
the current parameters plus the change; if that fails validation the change is refused with
the reason and the running controller is untouched. The new controller takes over at the next
sample through ``reset_bumpless`` (it starts from the torque last commanded), so a switch
does not jump.

Event-driven rather than timer-driven: the command is computed the moment a joint state
arrives, which gives the lowest state-to-command latency on the rig and is what makes
lockstep simulation possible. The reference is matched to the state by stamp:

- ``reference_sync: exact`` waits for the reference with the state's stamp (sim graphs,
  where one clock stamps both);
- ``reference_sync: latest`` takes the newest reference not after the state and extrapolates
  it to the state's stamp with its velocity and acceleration (the rig, separate clocks).

It follows the plant's engagement (``/plant/engagement``, latched; uwarm_core.engagement):

- while the plant is not armed it sends no torque and re-initializes the controller from each
  measured state, so nothing integrates and nothing winds up while the drives are off;
- at an arming (a new epoch) it takes over from zero torque, from where the arm is (``reset``:
  the controller's own slew, ``arm.torque_rate_limit``, then limits every step from zero), and
  answers the latest state at once;
- the observer is fed the torque the plant reports it applied (the state's effort), not the
  torque asked for, so a plant that clamps harder (a stricter driver limit) cannot wind it up.

States, references, the engagement, /clock and the stale check run on the node's control
thread (uwarm_ros.control_thread), away from the executor that serves parameters and diagnostics.

A state whose stamp was already commanded (a lockstep resend) gets the same command again,
without stepping the controller twice. Non-finite measurements are refused and counted; the
last command is held.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Iterable

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from uwarm_core.config import RATE_KEY, ConfigError, control_rate_hz, get_float, get_str
from uwarm_core.engagement import ARMED, ENGAGEMENT_TOPIC
from uwarm_core.loop_stats import LoopStats
from uwarm_core.model import ArmModel, ArmParams
from uwarm_core.names import ADRC_STATE, JOINT_COMMAND, JOINT_STATES, REFERENCE
from uwarm_ros.control_thread import ControlThread
from uwarm_ros.diagnostics import DiagnosticsPublisher, apply_realtime_options
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
from uwarm_ros.rosutil import (
    PUBLISH_QOS,
    STATE_QOS,
    joint_order,
    make_node_options,
    node_params,
    ns_to_stamp,
    publish_run_config,
    run_node,
    stamp_to_ns,
)

from uwarm_msgs.msg import AdrcState, Engagement, JointReference, JointTorqueCommand

from .adrc import AdrcInternals
from .base import Controller
from .controllers import CONTROLLERS, make_controller

Reference = tuple[np.ndarray, np.ndarray, np.ndarray]


class AdrcNode(Node):
    def __init__(self) -> None:
        super().__init__("adrc_node", **make_node_options())
        p = node_params(self)
        self.model = ArmModel(ArmParams.from_params(p))  # the controller's nominal model
        self.joints = list(self.model.joint_names)
        rate = control_rate_hz(p)
        self.dt = 1.0 / rate
        self.sync = get_str(p, "reference_sync", ("exact", "latest"), "latest")
        self.stale_periods = get_float(p, "stale_periods", 1.0, 100.0, 3.0)
        self.params = p
        self.controller: Controller = make_controller(get_str(p, "controller", CONTROLLERS, "adrc"), p,
                                                      self.dt, self.model)
        hosted = {n: law for n in CONTROLLERS if (law := self._build(n)) is not None}  # params files given
        self.available = list(hosted)
        self._warm_up(hosted.values())
        self.next_controller: Controller | None = None  # takes over, bumpless, at the next sample
        self.refs: OrderedDict[int, Reference] = OrderedDict()
        self.pending: tuple[int, np.ndarray, np.ndarray, np.ndarray | None] | None = None  # stamp, q, dq, applied
        self.plant_state = "unknown"  # the plant's engagement, until its latched state arrives
        self.plant_epoch = 0
        self.ready = False  # it has had a state and a reference to answer it with: an arming can be answered
        self.last_seen: tuple[int, np.ndarray, np.ndarray, np.ndarray | None] | None = None  # newest state
        self.last_stamp: int | None = None
        self.last_command: JointTorqueCommand | None = None
        self.started = False
        self.seq = 0
        self.refused = 0
        self.last_state_ns: int | None = None  # node clock (sim time on sim graphs), for staleness
        self._last_check = time.monotonic()  # steady time of the last stale check (our own liveness)
        self.stale = False
        self.param_changes = 0
        self._change_logged = (-math.inf, 0)  # (monotonic time, param_changes) of the last "accepted" line
        self.pub_cmd = self.create_publisher(JointTorqueCommand, JOINT_COMMAND, PUBLISH_QOS)
        self.pub_state = self.create_publisher(AdrcState, ADRC_STATE, PUBLISH_QOS)
        # The control path (states, references, the law, the command) runs on a thread of its
        # own; parameters, the stale check and diagnostics stay on the executor, under its lock.
        self.control = ControlThread(self)
        # The engagement first: when it and a state are both waiting, the arming is seen first.
        self.control.subscribe(Engagement, ENGAGEMENT_TOPIC, ENGAGEMENT_QOS, self.on_engagement)
        self.control.subscribe(JointState, JOINT_STATES, STATE_QOS, self.on_state)
        self.control.subscribe(JointReference, REFERENCE, STATE_QOS, self.on_reference)
        self.add_on_set_parameters_callback(self.on_parameters)
        publish_run_config(self, "uwarm_control")
        # Staleness is judged on the node's clock: wall time on the rig, sim time on sim graphs, so
        # a lockstep sim waiting for us is never "stale" and runs stay deterministic. The check
        # itself runs every period on the steady clock, on the control thread with /clock.
        self.control.take_clock()
        self.control.every(self.dt, self.check_stale)
        # Timing hooks only: the control path above is untouched. Latency = state receipt -> command out.
        self.loop = LoopStats(self.dt)
        self.pending_t = 0.0  # perf_counter at the receipt of the pending state
        self.rt = apply_realtime_options(p)
        self.diag = DiagnosticsPublisher(self, self.loop, hardware_id="controller", options=self.rt.applied,
                                         extra=lambda: {"controller": self.controller.name, "stale": self.stale,
                                                        "plant": self.plant_state, "plant_epoch": self.plant_epoch,
                                                        "ready": self.ready,
                                                        "refused_states": self.refused,
                                                        "parameter_changes": self.param_changes},
                                         level=self.health)
        self.get_logger().info(f"controller '{self.controller.name}' at {rate:g} Hz, reference sync '{self.sync}', "
                               f"rho {p.get('rho', 1.0)}; switchable to {', '.join(self.available)}")
        self.control.start()

    def destroy_node(self) -> None:
        self.control.stop()
        super().destroy_node()

    @property
    def plant_armed(self) -> bool:
        return self.plant_state == ARMED

    def health(self) -> tuple[int, str] | None:
        if self.stale:
            return 2, "no joint state: not commanding"
        if not self.plant_armed:
            return 0, f"plant {self.plant_state}: not commanding"
        return None

    def _check_ready(self) -> None:
        """States and references both flow: an arming would be answered. Said at once on /diagnostics
        (uwarm engage waits for it), then in every report."""
        if not self.ready and self.last_seen is not None and self.refs:
            self.ready = True
            self.diag.publish()

    def on_engagement(self, msg: Engagement) -> None:
        """The plant's latched engagement: command only while it is armed, from zero at each arming."""
        was = self.plant_armed
        new_epoch = msg.state == ARMED and (not was or msg.epoch != self.plant_epoch)
        self.plant_state, self.plant_epoch = str(msg.state), int(msg.epoch)
        log = self.get_logger()
        if new_epoch:
            self.started, self.stale = False, False
            self.last_command = None
            log.info(f"plant armed (epoch {msg.epoch}): taking over from zero torque where the arm is")
            if self.pending is None and self.last_seen is not None:
                self.pending = self.last_seen  # answer the newest state now, not a period later
                self.try_compute()
        elif was and not self.plant_armed:
            self.started, self.pending, self.stale = False, None, False
            self.last_command = None
            log.info(f"plant {msg.state} ({msg.reason}): not commanding; following the measured state")

    def _warm_up(self, laws: Iterable[Controller]) -> None:
        """Run every hosted law once (fresh instances, thrown away): the first update compiles (or loads)
        the model's kernels, ~0.5 s here, which must not fall on the first sample after an arming."""
        q = np.asarray(self.params.get("initial_position", [0.0] * len(self.joints)), dtype=float)
        zero = np.zeros(len(self.joints))
        for law in laws:
            law.reset(q)
            law.update(q, zero, q, zero, zero, applied=zero)

    def _build(self, name: str) -> Controller | None:
        """The controller ``name`` from the node's parameters, or None if its params were not given."""
        try:
            return make_controller(name, self.params, self.dt, self.model)
        except ConfigError:
            return None

    def on_parameters(self, params) -> SetParametersResult:
        """Validate a run-time change by building the controller it implies; refuse on any error."""
        changes = {prm.name: prm.value for prm in params}
        fixed = sorted(set(changes) & {RATE_KEY, "reference_sync", "arm.joint_names"})
        if fixed:
            return SetParametersResult(successful=False, reason=f"{fixed} cannot change at run time")
        candidate = {**self.params, **changes}
        try:
            name = get_str(candidate, "controller", self.available, "adrc")
            # Every hosted controller must stay valid, not only the active one: a later switch
            # must never meet gains that were accepted without a check.
            built = {n: make_controller(n, candidate, self.dt, self.model) for n in self.available}
        except ConfigError as exc:
            self.get_logger().warning(f"parameter change {changes} refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        with self.control.lock:
            self.params = candidate
            self.next_controller = built[name]
            self.param_changes += 1
        # One line per second at most: a tuning script at 100 changes/s must not turn the log (and
        # /rosout, recorded) into the node's main load. Every change is on /parameter_events.
        now = time.monotonic()
        if now - self._change_logged[0] >= 1.0:
            more = self.param_changes - self._change_logged[1] - 1
            self.get_logger().info(f"parameter change {changes} accepted: '{name}' takes over at the next sample"
                                   + (f" ({more} more accepted since the last such line)" if more else ""))
            self._change_logged = (now, self.param_changes)
        return SetParametersResult(successful=True)

    def on_reference(self, msg: JointReference) -> None:
        order = joint_order(list(msg.name), self.joints)
        if order is None:
            self.get_logger().warning(f"reference for joints {list(msg.name)} ignored; expected {self.joints}",
                                      throttle_duration_sec=2.0)
            return
        ref = tuple(np.asarray(v, dtype=float)[order] for v in (msg.position, msg.velocity, msg.acceleration))
        if not all(np.all(np.isfinite(v)) for v in ref):
            self.get_logger().warning("non-finite reference ignored", throttle_duration_sec=2.0)
            return
        self.refs[stamp_to_ns(msg.header.stamp)] = ref  # type: ignore[assignment]
        while len(self.refs) > 64:
            self.refs.popitem(last=False)
        self._check_ready()
        self.try_compute()

    def on_state(self, msg: JointState) -> None:
        t_recv = time.perf_counter()
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp == self.last_stamp and self.last_command is not None:
            self.pub_cmd.publish(self.last_command)  # lockstep resend: same answer, no second step
            return
        order = joint_order(list(msg.name), self.joints)
        q = np.asarray(msg.position, dtype=float)
        dq = np.asarray(msg.velocity, dtype=float) if len(msg.velocity) == len(msg.name) else np.full(len(q), np.nan)
        if order is None or len(q) != len(msg.name) or not np.all(np.isfinite(q[order])):
            self.refused += 1
            self.loop.error(f"joint state refused (#{self.refused})")
            self.get_logger().warning(f"joint state refused (#{self.refused}): names {list(msg.name)}, "
                                      f"position {list(msg.position)}; holding the last command",
                                      throttle_duration_sec=1.0)
            return
        if self.last_stamp is not None and stamp < self.last_stamp:
            # Time went back: a new run (the sim restarted at t = 0; on the rig, a clock step).
            # Nothing of the old one applies: its references, its observer state.
            self.get_logger().warning(f"joint state stamp went back from {self.last_stamp / 1e9:.3f} s to "
                                      f"{stamp / 1e9:.3f} s: a new run; controller re-initialized from "
                                      "where the arm is, old references dropped")
            self.loop.error("state stamp went back: controller re-initialized")
            self.loop.restart()
            self.refs.clear()
            self.started = False
            self.last_stamp, self.last_command = None, None
        effort = np.asarray(msg.effort, dtype=float)
        applied = effort[order] if len(effort) == len(msg.name) and np.all(np.isfinite(effort[order])) else None
        state = (stamp, q[order], dq[order], applied)
        self.last_seen = state
        self.pending_t = t_recv
        if not self.plant_armed:
            # No torque reaches the arm: nothing may integrate. Start from here when it is armed.
            self.controller.reset(q[order])
            self.started, self.pending, self.last_state_ns = False, None, None
            self._check_ready()
            return
        self.last_state_ns = self.get_clock().now().nanoseconds
        if self.stale:
            self.stale = False
            self.started = False  # re-initialize the controller from where the arm is now
            self.get_logger().info("joint states are back: resuming control")
        self.pending = state
        self.try_compute()

    def check_stale(self) -> None:
        """No joint state for more than ``stale_periods`` periods: command zero torque once, say so."""
        now = time.monotonic()
        if now - self._last_check > 2 * self.dt:
            # This thread itself did not run (the process was stopped or starved): what is queued is
            # taken first, then judged; a gap that is ours is not the plant's.
            self._last_check = now
            return
        self._last_check = now
        if self.stale or self.last_state_ns is None or not self.plant_armed:
            return
        age = (self.get_clock().now().nanoseconds - self.last_state_ns) / 1e9
        if age <= self.stale_periods * self.dt:
            return
        self.stale = True
        self.pending = None
        cmd = JointTorqueCommand()
        cmd.header.stamp = self.get_clock().now().to_msg()
        cmd.name = self.joints
        cmd.effort = [0.0] * len(self.joints)
        cmd.controller = self.controller.name
        self.seq += 1
        cmd.seq = self.seq
        self.pub_cmd.publish(cmd)
        self.last_command = None
        self.loop.error(f"no joint state for {age:.3f} s: zero torque, not commanding")
        self.loop.restart()  # the gap is reported as this error, not as jitter
        self.get_logger().error(f"no joint state for {age:.3f} s (> {self.stale_periods:g} periods): "
                                "commanded zero torque and stopped commanding until states return")

    def _reference_for(self, stamp: int) -> Reference | None:
        if self.sync == "exact":
            return self.refs.get(stamp)
        older = [s for s in self.refs if s <= stamp]
        if not older:
            return None
        s = max(older)
        qd, dqd, ddqd = self.refs[s]
        h = (stamp - s) / 1e9
        return qd + dqd * h + 0.5 * ddqd * h * h, dqd + ddqd * h, ddqd

    def try_compute(self) -> None:
        if self.pending is None:
            return
        stamp, q, dq, applied = self.pending
        ref = self._reference_for(stamp)
        if ref is None:
            return  # wait for the reference of this instant
        self.pending = None
        qd, dqd, ddqd = ref
        if self.next_controller is not None:
            new, self.next_controller = self.next_controller, None
            if self.started and self.last_command is not None:
                new.reset_bumpless(q, dq, np.asarray(self.last_command.effort), qd, dqd, ddqd)
            else:
                self.started = False  # nothing to take over from: it starts below
            self.controller = new
        if not self.started:
            # From zero torque where the arm is: reset() starts the controller's slew at zero, so no
            # first command steps by more than the slew limit, and the plant's report of the torque
            # before it is not this controller's to correct (Controller.update).
            self.controller.reset(q)
            self.started = True
        tau = self.controller.update(q, dq, qd, dqd, ddqd, applied=applied)
        self.seq += 1
        cmd = JointTorqueCommand()
        cmd.header.stamp = ns_to_stamp(stamp)
        cmd.name = self.joints
        cmd.effort = [float(x) for x in tau]
        cmd.controller = self.controller.name
        cmd.seq = self.seq
        self.pub_cmd.publish(cmd)
        t_out = time.perf_counter()
        self.loop.latency(t_out - self.pending_t)
        self.loop.tick(t_out)
        self.last_stamp, self.last_command = stamp, cmd
        self.publish_internals(cmd.header.stamp)
        self.rt.idle()

    def publish_internals(self, stamp) -> None:
        s = getattr(self.controller, "internals", None)
        if not isinstance(s, AdrcInternals):
            return  # the baselines have no observer: their torque and error are in the other topics
        msg = AdrcState()
        msg.header.stamp = stamp
        msg.name = self.joints
        msg.td_v1, msg.td_v2 = s.v1.tolist(), s.v2.tolist()
        msg.eso_z1, msg.eso_z2, msg.eso_z3 = s.z1.tolist(), s.z2.tolist(), s.z3.tolist()
        msg.u, msg.u_comp, msg.tau, msg.error = s.u.tolist(), s.U.tolist(), s.tau.tolist(), s.error.tolist()
        self.pub_state.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(AdrcNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
