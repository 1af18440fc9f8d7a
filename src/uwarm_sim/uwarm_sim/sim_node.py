"""sim_node: the simulated arm behind the same topics as the rig's driver.

Publishes ``/joint_states`` (sensor_msgs/JointState) and ``/sim/ground_truth`` at the control
rate and ``/clock``, ``/robot_description`` once, latched (the arm's URDF, uwarm_core.urdf: continuous
joints, the sim limiting no position); applies the latest ``/joint_command``. Two clocks:

- ``realtime``: a wall timer paces the simulation; the latest command is held (ZOH). The
  period is stepped the moment the answer to the last state arrives, and the new state goes
  out on the next tick, so the sample instant is the timer's, as on a sampled rig, not the
  timer's plus the physics' compute time; without an answer by the tick, the tick steps with
  the held command (a deadline miss). The scenario's clock is the reference's, as in HIL: the
  disturbance runs from the started reference's t = 0 (``/reference/state``'s scenario_zero; a
  new start moves it), and the run ends when reference_node ends it (``end_after_s``), not here.
- ``lockstep``: the sim advances one control period only when the command computed from the
  state it published arrives (matched by stamp), so a run is as fast as the graph allows and
  gives the same result every time. It starts once every expected peer listens, resends its
  state if a command is slow to come (every consumer is idempotent by stamp), and exits 0 at
  the end of the scenario.

The plant is ``uwarm_sim.plant.make_plant`` of the node's parameters (the offline loop builds
the same). ``/joint_states`` carries what the rig's sensors report (``Plant.measure``: quantized
and noisy when the scenario turns sensors on) and the drives' applied torque; the true state,
acceleration and disturbances go on ``/sim/ground_truth``. A command with a non-finite torque, a
missing joint or mismatched lengths is rejected, counted and logged, and the last valid one is
held.

Engagement, as on the rig (uwarm_core.engagement, the same rule and adapter as driver_node):
the sim starts DISARMED, offers the plant's services and publishes ``/plant/engagement`` latched.
Commands drive the arm only while armed; no fresh command for ``plant.deadline_periods`` periods,
a disarm or the node's own stop holds it (the simulated drives' own position hold,
uwarm_sim.drive_hold), and ``plant.hold_timeout_s`` later, nobody arming, torque is off.
Until the first arming the arm rests on its stand at the scenario's start pose and scenario
time does not advance: realtime publishes that pose on every tick (the clock runs); lockstep
publishes nothing and waits. With torque off the arm moves on under its physics. Lockstep time
stands still whenever the plant is not armed, so there a hold never times out.

Here: the two clocks' loops (``run_lockstep``, ``run_realtime``) and the executable; the node itself
(its plant, commands, engagement and messages) is uwarm_sim.simulated_arm.SimNode.
"""

from __future__ import annotations

import time

from uwarm_core.engagement import ARM_SERVICE
from uwarm_core.names import CLOCK, GROUND_TRUTH, JOINT_STATES
from uwarm_ros.rosutil import run_node, spin_until

from .simulated_arm import SimNode


def run_lockstep(node: SimNode) -> int:
    log = node.get_logger()

    own = {JOINT_STATES: node.pub_state, GROUND_TRUTH: node.pub_truth, CLOCK: node.pub_clock}

    def listeners(topic: str) -> int:
        # Our own topics: DDS-matched readers (discovery lists a reader before it is matched).
        # Other topics: the graph's count, their publishers' transient-local history covers the gap.
        return own[topic].get_subscription_count() if topic in own else node.count_subscribers(topic)

    def peers_ready() -> bool:
        return all(listeners(t) >= n for t, n in node.waits)

    if not spin_until(node, peers_ready, node.wait_timeout):
        missing = [f"{t} ({listeners(t)}/{n})" for t, n in node.waits if listeners(t) < n]
        log.error(f"lockstep: peers not there after {node.wait_timeout:g} s: {', '.join(missing)}")
        return 1
    log.info("lockstep: all peers listening")
    node.control.start()  # takes the commands; this thread steps when the one it waits for is applied
    lock = node.control.lock
    wall0 = time.monotonic()
    first = True
    while True:
        if first or not node.engagement.armed:
            wall0 += wait_armed(node)
            with lock:
                node.publish()
            first = False
        t_wait = time.monotonic()
        while node.command_step != node.step and node.engagement.armed:
            if not spin_until(node, lambda: node.command_step == node.step or not node.engagement.armed,
                              node.resend_s):
                if time.monotonic() - t_wait > node.command_timeout:
                    log.error(f"lockstep: no command for t = {node.now_ns / 1e9:.3f} s "
                              f"within {node.command_timeout:g} s; stopping")
                    return 1
                with lock:
                    node.publish()  # resend: consumers are idempotent by stamp
        if not node.engagement.armed:
            continue  # disarmed mid-run: time stands still until armed again
        if node.done:
            # The last state's command is not applied, but waiting for it proves the whole graph
            # (reference, controller, their topics) got the final instant before the graph stops.
            break
        with lock:
            node.advance()
    wall = time.monotonic() - wall0
    log.info(f"lockstep: scenario complete, {node.duration:g} s simulated in {wall:.2f} s wall "
             f"({node.duration / max(wall, 1e-9):.1f}x real time), {node.rejected} command(s) rejected")
    return 0


def wait_armed(node: SimNode) -> float:
    """Lockstep: hold sim time until the plant is armed; returns the wall time waited.

    Once armed, wait until every reader has the new engagement state before the first state goes
    out, so the controller and the recorder see the arming before the instant it applies to: a
    lockstep run stays deterministic however long the arming took.
    """
    from rclpy.duration import Duration

    log = node.get_logger()
    t0 = time.monotonic()
    if not node.engagement.armed:
        log.info(f"lockstep: waiting for {ARM_SERVICE} (uwarm arm, or uwarm launch --engage); sim time stays at "
                 f"{node.now_ns / 1e9:g} s")
    while not spin_until(node, lambda: node.engagement.armed, 10.0):
        log.info(f"lockstep: still disarmed after {time.monotonic() - t0:.0f} s ({node.engagement.reason}); "
                 f"waiting for {ARM_SERVICE}")
    with node.control.lock:
        node.plant_if.publish()
    if not node.plant_if.pub.wait_for_all_acked(Duration(seconds=node.wait_timeout)):
        log.warning("lockstep: not every reader acknowledged the arming; starting anyway")
    log.info(f"lockstep: armed, running from t = {node.now_ns / 1e9:g} s")
    return time.monotonic() - t0


def run_realtime(node: SimNode) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    node.publish()
    node.control.start()  # steps and publishes on the tick; the executor keeps diagnostics
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.done and node.control.running:
            executor.spin_once(timeout_sec=0.1)
        node.control.raise_failure()
    finally:  # also on Ctrl-C: the count of rejected commands is part of the run's record
        scen = node.scenario_s
        node.get_logger().info(f"realtime: stopped at t = {node.now_ns / 1e9:.2f} s ("
                               + ("scenario not started" if scen is None else f"scenario time {scen:.2f} s")
                               + f"), {node.rejected} command(s) rejected")
    return 0


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args, body=lambda n: run_lockstep(n) if n.mode == "lockstep" else run_realtime(n))


if __name__ == "__main__":
    raise SystemExit(main())
