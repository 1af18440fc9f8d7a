"""Fault injection over the whole real-time sim graph: each node killed and restarted in turn.

The graph is the `sim` profile's nodes, started one by one (`uwarm run`) on a domain of the
test's own, sim in realtime, the others on sim time, adrc_node with ``reference_sync: latest``
(the rig's setting). What each node promises, and what is asserted:

The graph starts disarmed; the test arms the plant and starts the reference through their
services (/plant/arm, /reference/start), as an operator would.

- adrc_node killed -9: the sim keeps stepping, and its command deadline (as the driver's) stops
  it within 3 periods, the simulated drives holding the arm, saying so on /diagnostics (WARN,
  "command deadline"). Restarted, the controller does not drive the arm (the plant stays stopped) until it
  is armed again; then every state is answered.
- reference_node killed: adrc_node keeps answering every state, extrapolating the newest
  reference (latest sync). Restarted, it holds where the arm is (the plant is armed) and
  references flow again.
- recorder_node killed -9 and restarted under another run name: the second bag gets the rest.
- sim_node killed: no state, so no command (adrc_node never commands without a state); on sim
  time its own clock stops, so its stale check cannot fire, but /diagnostics (steady clock) shows
  its rate at 0 (WARN). Restarted, it is a new run with time from 0, disarmed: reference_node and
  adrc_node see time go back, say so, start over (the controller re-initialized from where the
  arm is, the old run's references dropped); armed again, every new state is answered.
- a parameter flood (100 set_parameters/s, rho 1.0 <-> 1.01) while running: every state is answered.

Assertions are on behaviour (who answered which stamp, which level was reported), never on
wall time. UWARM_FAULTS_LONG=1 (bench/faults.py) repeats each kill/restart more times.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from support import RT_ENV, call_trigger, dds_env, pick_domain, stop
from uwarm_core.engagement import ARM_SERVICE

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
SCENARIO = CONFIG / "scenarios" / "realtime_endurance.yaml"
LONG = os.environ.get("UWARM_FAULTS_LONG", "") not in ("", "0")
REPEATS = 3 if LONG else 1
FLOOD_S = 10.0 if LONG else 2.0


class Graph:
    """The sim graph's processes on one domain; start/kill/restart by node name."""

    def __init__(self, domain: int, tmp: Path) -> None:
        self.domain, self.tmp = domain, tmp
        self.procs: dict[str, subprocess.Popen[str]] = {}
        self.logs: dict[str, list[str]] = {}
        self.starts: dict[str, int] = {}
        self.log_files: dict[str, Path] = {}

    def _override(self, node: str, params: dict[str, Any]) -> list[str]:
        # A params file under the node's own name, passed last: it beats the node sections above it.
        path = self.tmp / f"{node}-override.yaml"
        path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}))
        return ["--params-file", str(path)]

    def command(self, node: str, run: str = "faults-a") -> list[str]:
        def files(*names: str) -> list[str]:
            return [a for n in names for a in ("--params-file", str(CONFIG / f"{n}.yaml"))]
        scen = ["--params-file", str(SCENARIO)]
        base = [sys.executable, "-m", "uwarm_tools.cli", "run"]
        if node == "sim_node":
            return [*base, "uwarm_sim", "sim_node", "--ros-args", *files("arm", "sim"), *scen,
                    *self._override(node, {"clock_mode": "realtime"})]
        if node == "reference_node":
            return [*base, "uwarm_control", "reference_node", "--ros-args", *files("arm", "reference"), *scen,
                    *self._override(node, {"use_sim_time": True})]
        if node == "adrc_node":
            return [*base, "uwarm_control", "adrc_node", "--ros-args", *files("arm", "adrc", "pd_fl", "csmc"), *scen,
                    *self._override(node, {"use_sim_time": True, "reference_sync": "latest"})]
        return [*base, "uwarm_tools", "recorder_node", "--ros-args", "-p", f"output_dir:={self.tmp / run}",
                "-p", f"run_name:={run}", "-p", "use_sim_time:=true"]

    def start(self, node: str, **kw: str) -> None:
        # Output to a file, not a pipe nobody reads while the node runs: a full pipe (64 KB, ~500
        # log lines of a parameter flood) blocks the node's logger, and with it the node.
        self.starts[node] = self.starts.get(node, 0) + 1
        log = self.tmp / f"{node}-{self.starts[node]}.log"
        with log.open("w") as out:
            # The loop's nodes with the rig's real-time options (SCHED_FIFO where permitted, GC in the
            # slack), as on the rig: the plant's 3-period command deadline must judge the graph, not
            # whatever else a loaded 2-core machine runs while a node restarts.
            env = {**dds_env(self.domain), **(RT_ENV if node in ("sim_node", "adrc_node") else {})}
            self.procs[node] = subprocess.Popen(self.command(node, **kw), env=env, cwd=ROOT,
                                                stdout=out, stderr=subprocess.STDOUT, text=True)
        self.log_files[node] = log

    def kill(self, node: str, sig: int = signal.SIGKILL) -> str:
        stop(self.procs.pop(node), sig, timeout=20)
        out = self.log_files[node].read_text(errors="replace")
        self.logs.setdefault(node, []).append(out)
        return out

    def tail(self, *nodes: str, lines: int = 15) -> str:
        """The last log lines of running nodes (for an assertion's message)."""
        return "\n".join(f"--- {n}\n" + "\n".join(self.log_files[n].read_text(errors="replace").splitlines()[-lines:])
                         for n in nodes if n in self.log_files)

    def close(self) -> None:
        for node in list(self.procs)[::-1]:
            self.kill(node, signal.SIGINT)


class Peer:
    """The test's view of the graph: states and commands by stamp, newest diagnostics per node."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
        from sensor_msgs.msg import JointState
        from uwarm_ros.rosutil import init_rclpy

        from uwarm_msgs.msg import JointReference, JointTorqueCommand

        # A context of its own on the graph's domain (the session's context is on another one).
        self.context = Context()
        self.domain = domain
        init_rclpy(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("faults_peer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        qos = QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)
        self.states: list[int] = []
        self.commands: list[int] = []
        self.references = 0
        self.diag: dict[str, tuple[int, dict[str, str]]] = {}
        self.diag_seen: dict[str, int] = {}
        self.node.create_subscription(JointState, "/joint_states", lambda m: self.states.append(self._ns(m)), qos)
        self.node.create_subscription(JointTorqueCommand, "/joint_command",
                                      lambda m: self.commands.append(self._ns(m)), qos)
        self.node.create_subscription(JointReference, "/reference", self._on_ref, qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos)
        from uwarm_tools.operate import Operator

        self.op = Operator("faults_operator", domain_id=domain)  # one participant for the test's life

    def _on_ref(self, _msg: Any) -> None:
        self.references += 1

    @staticmethod
    def _ns(msg: Any) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            self.diag[st.name] = (st.level[0], {kv.key: kv.value for kv in st.values})
            self.diag_seen[st.name] = self.diag_seen.get(st.name, 0) + 1

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, cond: Any, timeout: float, what: str) -> None:
        t_end = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < t_end, f"timed out waiting for: {what}"
            self.executor.spin_once(timeout_sec=0.02)

    def call(self, service: str) -> str:
        ok, msg = call_trigger(self.node, service, executor=self.executor)
        assert ok, f"{service}: {msg}"
        return msg

    def start(self) -> str:
        """/reference/start, as `uwarm start` does it (it waits for the reference to see the arm and the arming)."""
        from uwarm_tools import operate

        out = io.StringIO()
        assert operate.start(self.op, 30.0, out=out) == 0, out.getvalue()
        return out.getvalue()

    def engage(self) -> None:
        """Start the restarted reference on the plant that stayed armed throughout, as an operator would."""
        self.spin_until(lambda: self.op.engagement is not None, 10, "the plant's engagement")
        assert self.op.engagement.state == "ARMED", f"the plant did not stay armed: {self.op.engagement.reason}"
        self.start()

    def close(self) -> None:
        self.op.close()
        self.node.destroy_node()
        self.context.try_shutdown()

    def answered(self, since_state: int) -> tuple[int, list[int]]:
        """States from index ``since_state`` (but the newest few, in flight) and those without a command."""
        states = self.states[since_state:-3]
        got = set(self.commands)
        return len(states), [s for s in states if s not in got]

    def diag_level(self, name: str) -> int | None:
        return self.diag[name][0] if name in self.diag else None

    def fresh_diag(self, name: str, cond: Any, timeout: float, what: str) -> None:
        """Wait for a /diagnostics report of ``name``, newer than now, that satisfies ``cond(level, values)``."""
        self.diag.pop(name, None)
        self.spin_until(lambda: name in self.diag and cond(*self.diag[name]), timeout, what)


def _commands_flowing(peer: Peer, n: int = 10) -> None:
    start = len(peer.commands)
    peer.spin_until(lambda: len(peer.commands) >= start + n, 60, f"{n} more commands")


def _flood(peer: Peer, seconds: float) -> tuple[int, int]:
    """set_parameters(rho) at 100/s, alternating 1.0 and 1.01, without waiting for answers."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = peer.node.create_client(SetParameters, "/adrc_node/set_parameters")
    assert client.wait_for_service(timeout_sec=20), "adrc_node has no parameter service"
    futures = []
    t_next = time.monotonic()
    t_end = t_next + seconds
    while time.monotonic() < t_end:
        value = 1.01 if len(futures) % 2 else 1.0
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        futures.append(client.call_async(SetParameters.Request(parameters=[Parameter(name="rho", value=pv)])))
        t_next += 0.01
        while time.monotonic() < t_next:
            peer.executor.spin_once(timeout_sec=max(0.0, t_next - time.monotonic()))
    # A service's request queue is keep-last 10 (rmw's services default): requests beyond what the
    # node can serve are lost, not queued; so wait until the answers stop coming, not for all of them.
    done, t_quiet = -1, time.monotonic()
    while time.monotonic() - t_quiet < 2.0 and not all(f.done() for f in futures):
        if (n := sum(f.done() for f in futures)) != done:
            done, t_quiet = n, time.monotonic()
        peer.executor.spin_once(timeout_sec=0.05)
    accepted = sum(1 for f in futures if f.done() and f.result().results[0].successful)
    peer.node.destroy_client(client)
    return accepted, len(futures)


@pytest.mark.timeout(240 if LONG else 120)
def test_kill_restart_each_node_others_notice_stay_safe_recover(ros_workspace, tmp_path):
    graph = Graph(pick_domain(), tmp_path)
    peer = None
    try:
        for node in ("recorder_node", "reference_node", "adrc_node", "sim_node"):
            graph.start(node)
        peer = Peer(graph.domain)
        # Ready to arm: the controller follows the plant, and references flow (reference_node has
        # seen the arm), so the first state after the arming is answered within the deadline.
        peer.spin_until(lambda: peer.diag.get("adrc_node", (0, {}))[1].get("plant") == "DISARMED"
                        and len(peer.states) >= 10 and peer.references > 0, 60, "adrc_node following the sim")
        assert not peer.commands, "commands before the plant was armed"
        peer.call(ARM_SERVICE)
        peer.start()
        _commands_flowing(peer, 40)
        peer.spin_until(lambda: {"sim_node", "adrc_node", "reference_node", "recorder_node"} <= set(peer.diag),
                        30, "every node on /diagnostics")

        for _ in range(REPEATS):
            # adrc_node -9: the sim's deadline stops it (a hold) and says so; restarted, the controller
            # does not command until the plant is armed again, then it answers every state.
            graph.kill("adrc_node")
            peer.fresh_diag("sim_node", lambda lvl, v: lvl == 1 and v.get("engagement") == "HOLDING"
                            and "command deadline" in v.get("engagement_reason", ""), 20,
                            "sim_node WARN: stopped by the command deadline while adrc_node is dead")
            n_states = len(peer.states)
            peer.spin(0.5)
            assert len(peer.states) > n_states, "the sim must keep stepping"
            graph.start("adrc_node")
            peer.fresh_diag("adrc_node", lambda lvl, v: v.get("plant") == "HOLDING", 60,
                            "the restarted adrc_node following the held plant")
            peer.fresh_diag("adrc_node", lambda lvl, v: v.get("plant") == "HOLDING", 60,
                            "the restarted adrc_node reporting again (its subscriptions are up)")
            n_cmd = len(peer.commands)
            n_states = len(peer.states)
            peer.spin_until(lambda n=n_states: len(peer.states) > n + 10, 30, "states")
            assert len(peer.commands) == n_cmd, "the restarted controller commanded a held plant"
            peer.call(ARM_SERVICE)
            _commands_flowing(peer, 20)
            mark = len(peer.states)
            peer.spin(1.0)
            n, missing = peer.answered(mark)
            assert n > 0 and not missing, f"after the restart {len(missing)} of {n} states were not answered"
            peer.fresh_diag("sim_node", lambda lvl, v: lvl == 0, 20, "sim_node back to OK")

            # reference_node killed: adrc_node (latest sync) extrapolates and answers every state.
            graph.kill("reference_node", signal.SIGKILL)
            mark = len(peer.states)
            peer.spin(1.5)
            n, missing = peer.answered(mark)
            assert n > 0 and not missing, f"without references {len(missing)} of {n} states were not answered"
            refs = peer.references
            graph.start("reference_node")
            peer.spin_until(lambda refs=refs: peer.references > refs + 10, 60, "references after the restart")
            peer.engage()  # the new reference_node holds where the arm is until started
            peer.fresh_diag("adrc_node", lambda lvl, v: lvl == 0, 20, "adrc_node OK with the reference back")

        # Parameter flood: 100 updates/s of a harmless gain; every state keeps its answer.
        mark = len(peer.states)
        accepted, sent = _flood(peer, FLOOD_S)
        peer.spin(0.3)
        n, missing = peer.answered(mark)
        assert accepted > 0, f"none of {sent} updates accepted"
        assert n > 0 and not missing, (f"during the flood ({accepted} of {sent} updates accepted) "
                                       f"{len(missing)} of {n} states were not answered")
        print(f"parameter flood: {accepted} of {sent} updates accepted, {n} states all answered")

        # recorder -9, restarted under another run: the second bag gets the rest.
        graph.kill("recorder_node")
        graph.start("recorder_node", run="faults-b")
        peer.spin_until(lambda: peer.diag.get("recorder_node", (0, {}))[1].get("bag", "").endswith("faults-b.mcap")
                        and int(peer.diag["recorder_node"][1].get("received", "0")) > 100, 60,
                        "the restarted recorder recording")
        graph.kill("recorder_node", signal.SIGINT)
        meta = yaml.safe_load((tmp_path / "faults-b" / "metadata.yaml").read_text())
        counts = {t["topic_metadata"]["name"]: t["message_count"]
                  for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
        assert counts.get("/joint_states", 0) > 20 and counts.get("/joint_command", 0) > 20, counts
        assert (tmp_path / "faults-a" / "faults-a.mcap").stat().st_size > 0  # the first bag holds the start

        # sim_node killed: nothing to answer, nothing commanded; adrc_node reports its rate at 0.
        graph.kill("sim_node")
        peer.spin(0.5)
        n_cmd = len(peer.commands)
        peer.fresh_diag("adrc_node", lambda lvl, v: lvl != 0 and float(v["rate_hz"]) == 0.0, 20,
                        "adrc_node WARN at rate 0 without the sim")
        assert len(peer.commands) == n_cmd, "adrc_node commanded without joint states"

        # sim_node restarted: a new plant (another instance), its time from 0 again. adrc_node follows
        # it once the old one is silent and starts over (new references, the controller re-initialized
        # from where the arm is), reference_node sees its time go back, and every new state is answered.
        peer.states.clear()
        peer.commands.clear()
        graph.start("sim_node")
        peer.fresh_diag("adrc_node", lambda lvl, v: v.get("plant") == "DISARMED", 60,
                        "adrc_node following the restarted, disarmed sim")
        refs = peer.references
        peer.spin_until(lambda: len(peer.states) >= 10 and peer.references > refs, 60, "the restarted sim's loop")
        peer.call(ARM_SERVICE)
        peer.start()

        def recovered(k: int = 20) -> bool:
            # The new run's first states can come before DDS matched reference_node to the new sim
            # (no reference yet: no answer); what is promised is that the loop comes back whole.
            states, got = peer.states[:-3], set(peer.commands)
            return len(states) >= k and all(st in got for st in states[-k:])

        t_restart = time.monotonic()
        while not recovered():
            assert time.monotonic() - t_restart < 30, (
                f"no 20 consecutive answered states within 30 s of the sim restart ({len(peer.states)} states, "
                f"{len(peer.commands)} commands)\n" + graph.tail("adrc_node", "reference_node", "sim_node"))
            peer.executor.spin_once(timeout_sec=0.02)
        assert max(peer.states) < 30e9, "the restarted sim's time starts at 0"
        graph.kill("sim_node", signal.SIGINT)
        assert "now following plant" in graph.kill("adrc_node", signal.SIGINT)
        assert "went back" in graph.kill("reference_node", signal.SIGINT)
    finally:
        if peer is not None:
            peer.close()
        graph.close()
