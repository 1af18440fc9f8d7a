"""SimNode: the simulated arm as a ROS node, behind the rig's topics; its contract, and the two clocks
that drive it (run_lockstep, run_realtime), are uwarm_sim.sim_node's.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from uwarm_core.config import ConfigError, control_rate_hz, period_ns
from uwarm_core.engagement import ARM_SERVICE, REFERENCE_STATE_TOPIC, CycleClock, Engagement
from uwarm_core.loop_stats import WARN, LoopStats
from uwarm_core.names import CLOCK, GROUND_TRUTH, JOINT_COMMAND, JOINT_STATES, joint_order
from uwarm_core.urdf import JointLimits
from uwarm_ros.control_thread import ControlThread
from uwarm_ros.diagnostics import DiagnosticsPublisher, apply_realtime_options
from uwarm_ros.engagement_ros import ENGAGEMENT_QOS, EngagementServer
from uwarm_ros.params import declare_params
from uwarm_ros.rosutil import (
    PUBLISH_QOS,
    STATE_QOS,
    make_node_options,
    ns_to_stamp,
    publish_robot_description,
    publish_run_config,
    stamp_to_ns,
)

from uwarm_msgs.msg import JointTorqueCommand, ReferenceState, SimGroundTruth

from .disturbance import ScenarioClockDisturbance
from .plant import make_plant, warm_up
from .scenarios import SCENARIO
from .sim_params import SIM_NODE, SIM_OWN


def parse_waits(items: list[str]) -> list[tuple[str, int]]:
    """``lockstep.wait_for_subscribers``' entries, '/topic:count', as (topic, count)."""
    out = []
    for item in items:
        topic, sep, count = item.rpartition(":")
        if not sep or not topic.startswith("/") or not count.isdigit():
            raise ConfigError(f"config key 'lockstep.wait_for_subscribers' entry {item!r} must be '/topic:count'")
        out.append((topic, int(count)))
    return out


class SimNode(Node):
    """The plant behind sim_node's topics. One class over 200 lines, because every part of it (the
    commands, the engagement's callbacks, the messages, the step) reads and writes the one plant's
    state under the control thread's lock, and either clock drives the same methods."""

    def __init__(self) -> None:
        super().__init__("sim_node", **make_node_options())
        p = declare_params(self, SIM_NODE)
        # The plant's warnings reach the log through this node's logger (advance), not twice.
        logging.getLogger("uwarm_sim.plant").addHandler(logging.NullHandler())
        self.plant = make_plant(p)
        warm_up(self.plant).start()
        self.model = self.plant.model
        self.joints = list(self.model.joint_names)
        rate = control_rate_hz(p)
        self.period_ns = period_ns(rate)
        self.period = self.period_ns / 1e9
        physics_dt = self.plant.physics_dt
        if abs(self.period / physics_dt - round(self.period / physics_dt)) > 1e-6:
            raise ConfigError(f"config key 'physics_dt' = {physics_dt} must divide the control period "
                              f"{self.period} s into whole steps")
        self.mode = SIM_OWN["clock_mode"].read(p)
        self.duration = SCENARIO["duration_s"].read(p)
        self.scenario = SCENARIO["scenario"].read(p)
        self.scenario_version = SCENARIO["scenario_version"].read(p)
        self.warned = 0  # plant overload warnings already logged
        self.waits = parse_waits(SIM_OWN["lockstep.wait_for_subscribers"].read(p))
        self.wait_timeout = SIM_OWN["lockstep.wait_timeout_s"].read(p)
        self.resend_s = SIM_OWN["lockstep.resend_s"].read(p)
        self.command_timeout = SIM_OWN["lockstep.command_timeout_s"].read(p)

        self.step = 0
        self.physics_steps = 0  # plant time, in periods: none before the first arming
        self.plant_lag: int | None = None  # sim steps minus plant steps, from the first arming on
        self.scenario_zero_ns: int | None = None  # realtime: sim time of the started reference's t = 0
        self.scenario_w: ScenarioClockDisturbance | None = None
        if self.mode == "realtime":
            self.scenario_w = ScenarioClockDisturbance(self.plant.disturbance)
            self.plant.disturbance = self.scenario_w
        self.holding = True  # on the stand at the start pose until the first arming
        self.command = np.zeros(2)
        self.command_step: int | None = None  # the step the held command answers
        self.stepped_ahead = False  # realtime: this period already stepped on the command's arrival
        self.prebuilt: tuple[int, tuple[Clock, JointState, SimGroundTruth]] | None = None  # for a step
        self.rejected = 0
        self.pub_state = self.create_publisher(JointState, JOINT_STATES, PUBLISH_QOS)
        self.pub_truth = self.create_publisher(SimGroundTruth, GROUND_TRUTH, PUBLISH_QOS)
        self.pub_clock = self.create_publisher(Clock, CLOCK, PUBLISH_QOS)
        # The commands come on a thread of their own (ControlThread), taken with their publishers' GIDs
        # for the one-writer rule. Realtime: the tick runs there too, away from the executor's latency;
        # lockstep: run_lockstep steps in this thread, woken by an applied command (``answered``).
        self.control = ControlThread(self)
        self.control.subscribe(JointTorqueCommand, JOINT_COMMAND, STATE_QOS, self.on_command, publisher_gid=True)
        if self.mode == "realtime":
            self.control.every(self.period, lambda: None if self.done else self.advance())
        self.answered = self.create_guard_condition(lambda: None)
        self.engagement = Engagement.from_params(self.period, p)
        self.cycle_clock = CycleClock(self.period)  # one period per step: in lockstep, sim time
        self.plant_if = EngagementServer(self, self.engagement, self.control.lock, "sim", self.cycle_clock,
                                         lockstep=self.mode == "lockstep", on_change=self.on_engagement,
                                         stamp_ns=lambda: self.now_ns, commands=JOINT_COMMAND,
                                         states=self.pub_state)
        if self.mode == "realtime":
            self.create_subscription(ReferenceState, REFERENCE_STATE_TOPIC, self.on_reference_state, ENGAGEMENT_QOS)
        publish_run_config(self, "uwarm_sim")
        # The sim limits no joint's position: continuous joints, its torque limits.
        publish_robot_description(self, self.model.params, JointLimits(effort=tuple(self.model.torque_limit.tolist())))
        # Health: period = the step timer's (realtime); latency = the round trip the rig's drives
        # see, state published -> the command answering it received (both DDS hops and the
        # controller); a miss = a step taken while that command had not arrived (after the first).
        # The physics' own compute time per step is kept apart (self.compute).
        self.loop = LoopStats(self.period)
        self.compute = LoopStats(self.period)
        self.published_at: tuple[int, float] | None = None  # (step, perf_counter) of the last state
        self.commanded = False
        self.rt = apply_realtime_options(p)
        self.diag = DiagnosticsPublisher(self, self.loop, hardware_id="sim", options=self.rt.applied,
                                         extra=lambda: {"mode": self.mode, "sim_time_s": self.now_ns / 1e9,
                                                        "scenario_time_s": self.scenario_time_text(),
                                                        "rejected_commands": self.rejected,
                                                        "latency_meaning": "state published -> its command received",
                                                        "step_compute_p99_ms": self.compute.latency_pct()[1] * 1e3,
                                                        **self.plant_if.values()},
                                         level=self.engagement_level)
        act = self.plant.actuators
        self.get_logger().info(
            f"scenario '{self.scenario}' v{self.scenario_version}, {self.mode}, {rate:g} Hz control, physics dt "
            f"{physics_dt:g} s, {self.duration:g} s; actuators {list(act.models)}, command delay "
            f"{act.command_delay_s * 1e3:g} ms; sensors {'on' if self.plant.sensors.config.enabled else 'off'}; "
            f"waves {'on' if self.model.waves_enabled else 'off'}")
        self.say_holding()

    def destroy_node(self) -> None:
        self.control.stop()
        super().destroy_node()

    def on_stop(self) -> None:
        """A clean stop disarms and says so: the controller knows the plant went on purpose."""
        with self.control.lock:
            self.engagement.disarm(f"{self.get_name()} stopping")
            self.on_engagement()
            self.plant_if.publish()

    @property
    def now_ns(self) -> int:
        return self.step * self.period_ns

    @property
    def scenario_s(self) -> float | None:
        """Scenario time: lockstep, the physics' own, which starts at the first arming; realtime, from
        the started reference's t = 0 (None before a start)."""
        if self.mode == "lockstep":
            return self.physics_steps * self.period_ns / 1e9
        return None if self.scenario_zero_ns is None else (self.now_ns - self.scenario_zero_ns) / 1e9

    def scenario_time_text(self) -> float | str:
        scen = self.scenario_s
        return "not started" if scen is None else scen

    def on_reference_state(self, msg: ReferenceState) -> None:
        """Realtime: the scenario clock follows the started reference's t = 0; a hold or a disarm
        leaves it running (the world goes on), a new start moves it."""
        if not msg.scenario_started:
            return
        zero = stamp_to_ns(msg.scenario_zero)
        assert self.scenario_w is not None
        with self.control.lock:
            if zero == self.scenario_zero_ns or self.plant_lag is None:
                return
            self.scenario_zero_ns = zero
            self.scenario_w.start_at(zero / 1e9 - self.plant_lag * self.period)
        self.get_logger().info(f"scenario clock: t = 0 at sim time {zero / 1e9:.3f} s (the reference's start); "
                               "the disturbance runs from there")

    def say_holding(self) -> None:
        q0 = self.plant.q
        hold = self.model.gravity(q0)
        text = (f"disarmed: the arm rests on its stand at the scenario's start pose {np.round(q0, 4).tolist()} rad, "
                f"scenario time {self.scenario_s or 0.0:g} s, until {ARM_SERVICE} (uwarm arm); holding it there "
                f"takes {np.round(hold, 2).tolist()} N m against gravity and buoyancy")
        over = np.abs(hold) > self.model.torque_limit
        if np.any(over):
            self.get_logger().warning(text + f", beyond the torque limits {self.model.torque_limit.tolist()}: "
                                      "once armed it will sag under the drives' full torque")
        else:
            self.get_logger().info(text)

    def on_engagement(self) -> None:
        """After an arm/disarm/reset request (under the control lock): act on the new state."""
        q = self.plant.q.tolist()  # a stop: the drives hold where the arm is now
        self.plant.drive_hold.follow([self.engagement.holding and not self.holding] * len(q), q)
        if not self.engagement.armed:
            self.command = np.zeros(2)  # zero torque now; a later arming starts from a fresh command
            self.commanded = False
        elif self.holding:
            self.holding = False
            self.plant_lag = self.step - self.physics_steps
            self.get_logger().info("armed: the arm leaves its stand, " + (
                f"scenario time runs from {self.scenario_s:g} s" if self.mode == "lockstep" else
                "the scenario's time starts with the reference's (uwarm start)"))

    def engagement_level(self) -> tuple[int, str] | None:
        e = self.engagement
        if e.disarmed_by_deadline:
            return WARN, e.reason
        return None

    def on_command(self, msg: JointTorqueCommand, gid: bytes | None = None) -> None:
        order = joint_order(list(msg.name), self.joints)
        effort = np.asarray(msg.effort, dtype=float)
        if order is None or len(effort) != len(msg.name) or not np.all(np.isfinite(effort)):
            self.rejected += 1
            self.loop.error(f"rejected command #{self.rejected}")
            self.get_logger().warning(
                f"rejected command #{self.rejected} (names {list(msg.name)}, effort {list(msg.effort)}): "
                f"holding the last valid command {self.command.tolist()}", throttle_duration_sec=1.0)
            return
        if gid is not None and not self.plant_if.admit(gid):  # another publisher than the writer
            return
        if not self.engagement.command(self.cycle_clock()):
            if note := self.engagement.ignored_note(self.cycle_clock()):
                self.get_logger().warning(note, throttle_duration_sec=2.0)
            return
        self.command = effort[order]
        self.commanded = True
        step, rest = divmod(stamp_to_ns(msg.header.stamp), self.period_ns)
        self.command_step = step if rest == 0 else None
        if self.mode == "lockstep":
            self.answered.trigger()  # run_lockstep's wait, on the executor, looks again
        # Realtime only: in lockstep the sim waits for every answer, a slow one is no missed deadline.
        if self.mode == "realtime" and self.published_at is not None and self.command_step == self.published_at[0]:
            self.loop.latency(time.perf_counter() - self.published_at[1])
            self.published_at = None  # a resend's second answer is not a second round trip
        if self.mode == "realtime" and self.command_step == self.step and not self.stepped_ahead \
                and not self.simulated_all:
            self.step_plant()  # the coming period's physics now; its state is published on the tick
            self.stepped_ahead = True
            self.prebuilt = (self.step + 1, self._messages(self.step + 1))  # the tick only publishes
            self.rt.idle()  # GC ('idle' mode) here, in the slack before the tick, never mid-cycle

    def _messages(self, step: int) -> tuple[Clock, JointState, SimGroundTruth]:
        """The /clock, /joint_states and /sim/ground_truth messages of the plant's present state."""
        stamp = ns_to_stamp(step * self.period_ns)
        q, dq = self.plant.measure()  # idempotent at one plant time: a resend publishes the same
        applied = self.plant.applied_torque.tolist()
        state = JointState()
        state.header.stamp = stamp
        state.name = self.joints
        state.position = q.tolist()
        state.velocity = dq.tolist()
        state.effort = applied
        truth = SimGroundTruth()
        truth.header.stamp = stamp
        truth.name = self.joints
        truth.position = self.plant.q.tolist()
        truth.velocity = self.plant.dq.tolist()
        truth.acceleration = self.plant.acceleration.tolist()
        truth.total_disturbance = self.plant.total_disturbance.tolist()
        truth.external_torque = self.plant.external_torque.tolist()
        truth.applied_torque = applied
        return Clock(clock=stamp), state, truth

    def publish(self) -> None:
        prebuilt, self.prebuilt = self.prebuilt, None
        clock, state, truth = prebuilt[1] if prebuilt is not None and prebuilt[0] == self.step \
            else self._messages(self.step)
        # Lockstep: /clock first, so every node's clock reads the state's time when the state comes.
        # Realtime: the state first; it is what the controller waits for, and a node woken by
        # /clock at the same instant (reference_node, the recorder) would stand in its way.
        if self.mode == "lockstep":
            self.pub_clock.publish(clock)
        self.pub_state.publish(state)
        if self.published_at is None or self.published_at[0] != self.step:  # a resend keeps the first
            self.published_at = (self.step, time.perf_counter())
        if self.mode != "lockstep":
            self.pub_clock.publish(clock)
        self.pub_truth.publish(truth)

    def step_plant(self) -> None:
        """One control period of physics under the held command (none while on the stand)."""
        if self.holding:
            return
        t0 = time.perf_counter()
        self.plant.step(self.command, self.period)
        self.physics_steps += 1
        for msg in self.plant.overload_warnings[self.warned:]:
            self.get_logger().warning(msg)
        self.warned = len(self.plant.overload_warnings)
        self.compute.latency(time.perf_counter() - t0)

    def advance(self) -> None:
        t0 = time.perf_counter()
        self.cycle_clock.tick()
        tripped = self.engagement.check(self.cycle_clock())
        if tripped is not None:
            self.on_engagement()
            self.get_logger().warning(tripped)
        self.plant_if.publish()  # only when the engagement changed
        if not self.stepped_ahead:
            if self.mode == "realtime" and self.commanded and self.engagement.armed:
                self.loop.miss()  # the controller's answer to the last state is not here: held command
            self.step_plant()
        self.stepped_ahead = False
        self.step += 1
        self.publish()
        self.loop.tick(t0)

    @property
    def done(self) -> bool:
        """The scenario's last period is simulated and its state published (realtime steps a period on
        its command's arrival, ahead of the tick that publishes it)."""
        return self.simulated_all and not self.stepped_ahead

    @property
    def simulated_all(self) -> bool:
        """Lockstep: the scenario's duration is simulated. Realtime never: reference_node ends the run."""
        return self.mode == "lockstep" and self.physics_steps * self.period_ns >= round(self.duration * 1e9)
