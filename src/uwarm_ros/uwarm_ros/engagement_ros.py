"""The engagement contract on ROS: one adapter for every plant node (sim_node, driver_node).

Offers ``/plant/arm``, ``/plant/arm_recover``, ``/plant/arm_take_over``, ``/plant/disarm`` (a stop
that holds), ``/plant/torque_off`` and ``/plant/reset_faults`` (std_srvs/Trigger) and
publishes ``/plant/engagement`` (uwarm_msgs/Engagement), latched (transient local, depth 1),
at every change and once a second. The rule itself is :class:`uwarm_core.engagement.Engagement`;
this only adapts it, so the sim and the driver cannot differ.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_srvs.srv import Trigger
from uwarm_core.engagement import (
    ARM_RECOVER_SERVICE,
    ARM_SERVICE,
    ARM_TAKE_OVER_SERVICE,
    ARMED,
    DISARM_SERVICE,
    ENGAGEMENT_TOPIC,
    RESET_FAULTS_SERVICE,
    TORQUE_OFF_SERVICE,
    Engagement,
)
from uwarm_core.plant_source import FIRST_REFUSED, FOLLOW, HEARTBEAT_S, PlantFollower, PlantsHeard, plant_instance

from uwarm_msgs.msg import Engagement as EngagementMsg

from .publisher_gid import own_gid
from .rosutil import ns_to_stamp
from .writer_ros import WriterGuard

# Latched: a node that starts (or restarts) later learns the plant's state at once.
ENGAGEMENT_QOS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


def follow_engagement(node: Node, plant: PlantFollower, msg: Any, role: str) -> tuple[bool, str | None]:
    """A plant's engagement message as a controller or reference (``role``) following one plant takes it:
    (follow it, the plant followed before when this one takes its place). The first refusal of each other
    plant, and a change of plant, are logged here, once."""
    before = plant.instance
    verdict = plant.admit(str(msg.instance), str(msg.state) == ARMED, time.monotonic(), bytes(msg.states_gid))
    if verdict != FOLLOW:
        if verdict == FIRST_REFUSED:
            node.get_logger().warning(
                f"the engagement of plant {msg.instance} ({msg.plant}) is refused: this {role} follows plant "
                f"{plant.instance}; another plant publishes on this ROS domain: stop it, or give one of the graphs "
                "another ROS_DOMAIN_ID")
        return False, None
    if before is None or plant.instance == before:
        return True, None
    node.get_logger().warning(f"now following plant {plant.instance} ({msg.plant}, {msg.state}) in place of plant "
                              f"{before}")
    return True, before


class EngagementServer:
    """Services and latched state of ``engagement`` for ``node``; callbacks run under ``lock``.

    ``clock()`` is the engagement's time, the plant's ``CycleClock``; ``lockstep`` says its cycles
    are paced by the controller's answers, not by the wall clock (the message's ``clock``);
    ``ready()`` says whether the plant can be armed now, and why not; ``reset_faults()`` asks
    the plant to clear what it can and returns (success, message); ``on_change()`` is called
    after every arm/disarm/reset, so the plant can act on it (zero its held command, ...);
    ``starting()`` says the plant is still coming up, so a fault now may clear by itself (the
    message's ``starting``: an operator's arming waits it out). ``outside()`` gives the joints
    outside the plant's position limits (each named with its position and limit) and the pose
    inside them to return to: an arming is then refused, and ``/plant/arm_recover`` arms with that
    pose as the arming's first (the reference brings the arm there, at its approach speed); no pose
    (None: the plant has not read where the arm is) refuses both.
    ``stamp_ns()`` stamps the state on the clock of the plant's joint states (default: the node's),
    so a report can place an arming among the samples. ``commands``: the command topic the plant
    takes with its publishers' GIDs, under the one-writer rule (``admit``; None: the controller is
    the plant's own, composed). The message's ``instance`` names this plant process and its
    ``states_gid`` the plant's ``states`` publisher (its /joint_states): a controller and a reference
    follow one plant by them (uwarm_core.plant_source). An arming is refused while another plant's
    engagement is heard on the domain.
    """

    def __init__(self, node: Node, engagement: Engagement, lock: Any, plant: str, clock: Callable[[], float],
                 lockstep: bool = False, ready: Callable[[], tuple[bool, str]] | None = None,
                 reset_faults: Callable[[], tuple[bool, str]] | None = None,
                 on_change: Callable[[], None] | None = None, starting: Callable[[], bool] | None = None,
                 outside: Callable[[], tuple[list[str], tuple[float, ...] | None]] | None = None,
                 stamp_ns: Callable[[], int] | None = None, commands: str | None = None,
                 states: Any | None = None) -> None:
        self.node, self.engagement, self.lock, self.plant = node, engagement, lock, plant
        self.clock_kind = "lockstep" if lockstep else "steady"
        self.clock = clock
        self.ready = ready or (lambda: (True, ""))
        self.reset_fn = reset_faults
        self.on_change = on_change
        self.starting = starting or (lambda: False)
        self.outside = outside or (lambda: ([], ()))
        self.stamp_ns = stamp_ns or (lambda: node.get_clock().now().nanoseconds)
        self.instance = plant_instance()
        self.states_gid = own_gid(states) if states is not None else b""
        self.others = PlantsHeard(self.instance)
        node.create_subscription(EngagementMsg, ENGAGEMENT_TOPIC, self._on_other, ENGAGEMENT_QOS)
        self.pub = node.create_publisher(EngagementMsg, ENGAGEMENT_TOPIC, ENGAGEMENT_QOS)
        self.writer = WriterGuard(node, commands) if commands is not None else None
        node.create_service(Trigger, ARM_TAKE_OVER_SERVICE, self._locked(self._on_take_over))
        node.create_service(Trigger, ARM_SERVICE, self._locked(self._on_arm))
        node.create_service(Trigger, ARM_RECOVER_SERVICE, self._locked(self._on_arm_recover))
        node.create_service(Trigger, DISARM_SERVICE, self._locked(self._on_disarm))
        node.create_service(Trigger, TORQUE_OFF_SERVICE, self._locked(self._on_torque_off))
        node.create_service(Trigger, RESET_FAULTS_SERVICE, self._locked(self._on_reset))
        self._last: tuple[Any, ...] | None = None
        # Steady clock: a lockstep sim's frozen time must not silence the state.
        node.create_timer(HEARTBEAT_S, self._heartbeat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.publish()

    def _locked(self, callback: Callable[[], tuple[bool, str]]) -> Callable[[Any, Any], Any]:
        def run(_req: Any, res: Trigger.Response) -> Trigger.Response:
            with self.lock:
                res.success, res.message = callback()
                if self.on_change is not None:
                    self.on_change()
                self.publish()
            log = self.node.get_logger()
            # Two call sites: rclpy refuses one call site logging at two severities.
            if res.success:
                log.info(res.message)
            else:
                log.warning(res.message)
            return res
        return run

    def _on_other(self, msg: EngagementMsg) -> None:
        """Every engagement on the domain, this plant's own included (ignored)."""
        instance = str(msg.instance)
        with self.lock:
            new = instance != self.instance and instance not in self.others.last
            self.others.heard(instance, str(msg.plant), time.monotonic())
        if new:
            self.node.get_logger().warning(
                f"another plant publishes on this ROS domain: {msg.plant} plant {instance}; arming is refused while "
                "it does: stop it, or give one of the graphs another ROS_DOMAIN_ID")

    def _ready(self) -> tuple[bool, str]:
        """The plant's own readiness, and no second plant heard on the domain."""
        ok, why = self.ready()
        others = self.others.alive(time.monotonic())
        if ok and not self.engagement.armed and others:
            ok, why = False, (f"arming refused: another plant publishes on this ROS domain ({', '.join(others)}); "
                              "stop it, or give one of the graphs another ROS_DOMAIN_ID")
        return ok, why

    def _on_arm(self) -> tuple[bool, str]:
        ok, why = self._ready()
        out, inside = self.outside()
        if ok and not self.engagement.armed and out:
            ok, why = False, "; ".join(out) + ("" if inside is None else
                                              " (uwarm arm --recover arms and brings it back inside first)")
        return self.engagement.arm(self.clock(), ok, why or "not ready")

    def _on_arm_recover(self) -> tuple[bool, str]:
        ok, why = self._ready()
        out, inside = self.outside()
        if ok and inside is None:
            ok, why = False, "; ".join(out)
        return self.engagement.arm(self.clock(), ok, why or "not ready", recover_to=inside if out else ())

    def _on_take_over(self) -> tuple[bool, str]:
        """Armed: hand the command input over (the next command from another publisher binds);
        disarmed: arm, as ``/plant/arm`` does (a new arming binds afresh anyway)."""
        if self.writer is None:
            return False, ("take-over refused: this plant does not gate its writers (its controller is composed "
                           "into it)")
        if not self.engagement.armed:
            return self._on_arm()
        return True, f"take-over (epoch {self.engagement.epoch}): " + self.writer.release(self.engagement.epoch)

    def admit(self, gid: bytes) -> bool:
        """A valid command from publisher ``gid``: False if the one-writer rule refuses it (not applied,
        not fresh). While not armed, the engagement itself ignores commands: nothing binds."""
        return self.writer is None or not self.engagement.armed or self.writer.admit(gid, self.engagement.epoch)

    def _on_disarm(self) -> tuple[bool, str]:
        return self.engagement.disarm("requested", self.clock())

    def _on_torque_off(self) -> tuple[bool, str]:
        return self.engagement.disarm("torque off requested", self.clock(), off=True)

    def _on_reset(self) -> tuple[bool, str]:
        if self.reset_fn is not None:
            return self.reset_fn()
        for f in list(self.engagement.faults):
            self.engagement.clear_fault(f.source)
        return True, "faults cleared (still disarmed)"

    def _heartbeat(self) -> None:
        with self.lock:
            if self.writer is not None:
                self.writer.heartbeat()
            self.publish(force=True)

    def publish(self, force: bool = False) -> bool:
        """Publish the state if it changed since the last time (or ``force``); True if published."""
        e = self.engagement
        starting = bool(self.starting())
        gate = self.writer.gate if self.writer is not None else None
        writers = (gate.writer_label, tuple(gate.refused_names())) if gate is not None else ()
        key = (e.state, e.reason, e.epoch, starting, writers)
        if key == self._last and not force:
            return False
        self._last = key
        msg = EngagementMsg()
        msg.header.stamp = ns_to_stamp(int(self.stamp_ns()))
        msg.state, msg.reason, msg.epoch = e.state, e.reason, e.epoch
        msg.active_faults = [str(f) for f in e.faults]
        msg.deadline_trips = e.deadline_trips
        msg.deadline_s = e.deadline_s
        msg.plant, msg.clock, msg.starting = self.plant, self.clock_kind, starting
        msg.instance, msg.states_gid = self.instance, self.states_gid
        msg.recover_to = list(e.recover_to)
        msg.hold_timeout_s = e.hold_timeout_s
        msg.hold_left_s = e.hold_left(self.clock())
        if gate is not None:
            msg.writer, msg.writer_refused, msg.refused_writers = gate.writer_label, gate.total_refused, \
                gate.refused_names()
        self.pub.publish(msg)
        return True

    def values(self) -> dict[str, Any]:
        """For /diagnostics: the engagement beside the loop's health."""
        e = self.engagement
        return {"engagement": e.state, "engagement_reason": e.reason, "arm_epoch": e.epoch,
                "deadline_trips": e.deadline_trips, "commands_ignored_disarmed": e.ignored,
                "holds": e.holds, "hold_left_s": round(e.hold_left(self.clock()), 2),
                "history": " | ".join(e.history[-5:]),
                "other_plants": "; ".join(self.others.alive(time.monotonic())) or "none",
                **(self.writer.values() if self.writer is not None else {})}
