"""Issue 12, item 2, "when the driver itself dies", over RS232: virtual_hw_node and driver_node as the hil
profile starts them, in separate processes; armed and driving, driver_node is killed with SIGKILL. The
virtual box, on its own clock, must stop by itself within its configured timeout: its watchdog, whose
drives hold the arm for the box's hold time (plant.hold_timeout_s, short here), then torque off, the arm
falling to rest under gravity and buoyancy. A driver_node restarted then finds the drives not holding:
it comes up disarmed (the usual start): zero torque while commands flow, until it is armed.

The CiA 402 drives hold without a timeout of their own, so a driver restarted after their trip always
finds them holding and adopts the hold: tests/test_hil_adopt.py kills the driver over both transports
while the drives can still hold, and checks the trip (consumer time, 0x6007) there.

Everything is judged from the hardware's side, from the lines virtual_hw_node logs, and every wait is
for a line or a state, never a guessed sleep.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml
from support import call_trigger, dds_env
from uwarm_core.engagement import ARM_RECOVER_SERVICE, ARM_SERVICE

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "paper_nominal"
COMMAND = [1.5, -1.0]          # N m: what the test commands; any torque that moves the arm will do
# The driver's command deadline for this test: 1 s, not 3 periods, so a stall of this (loaded) test
# process cannot disarm the driver before the kill; the deadline is not what is tested here.
DEADLINE_PERIODS = 20.0
BOX_HOLD_S = 2.0  # the box's hold after its watchdog (plant.hold_timeout_s of virtual_hw_node): short, to see it end
SLACK_S = 0.5  # beyond the configured timeout: a loaded machine's late wake-up, never a broken watchdog


class _Proc:
    """A node process and its output, read by a thread (a blocking readline must not outlive a timeout)."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                     stdin=subprocess.DEVNULL)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(iter(self.proc.stdout.readline, "")),
                                        daemon=True)
        self._reader.start()

    def find(self, pattern: str, after: int = 0) -> tuple[int, re.Match[str]] | None:
        for i, line in enumerate(list(self.lines)[after:], start=after):
            if m := re.search(pattern, line):
                return i, m
        return None

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=5)
        return "".join(self.lines)


class _Rig:
    """The test's side: its own ROS node (commands at 50 Hz, joint states, the arm call) and the processes."""

    def __init__(self, ros, tmp_path: Path, transport: str) -> None:
        from sensor_msgs.msg import JointState

        from uwarm_msgs.msg import JointTorqueCommand

        self.node, self.executor = ros
        self.transport = transport
        self.ws, self.env = _workspace(tmp_path)
        self.specs = _specs(self.ws, tmp_path, transport)
        self.procs: list[_Proc] = []
        self.states: list[JointState] = []
        self.node.create_subscription(JointState, "/joint_states", self.states.append, 100)
        self.pub = self.node.create_publisher(JointTorqueCommand, "/joint_command", 10)
        self.node.create_timer(0.02, lambda: self.pub.publish(
            JointTorqueCommand(name=["joint1", "joint2"], effort=COMMAND, controller="test")))

    def start(self, name: str) -> _Proc:
        from uwarm_tools.ament import resolve_executable

        spec = self.specs[name]
        overrides = spec.write_overrides(self.ws / f"{name}.params.yaml")
        cmd = [str(resolve_executable(spec.package, spec.executable)), *spec.ros_args(overrides)]
        p = _Proc(name, cmd, self.env)
        self.procs.append(p)
        return p

    def until(self, cond, timeout: float, what: str) -> None:
        t_end = time.monotonic() + timeout
        while not cond():
            for p in self.procs:
                if p.name == "virtual_hw_node" and p.proc.poll() is not None:
                    pytest.fail(f"virtual_hw_node died ({p.proc.returncode}) waiting for {what}\n{self.logs()}")
            if time.monotonic() > t_end:
                pytest.fail(f"no {what} within {timeout:g} s\n{self.logs()}")
            self.executor.spin_once(timeout_sec=0.01)

    def line(self, proc: _Proc, pattern: str, timeout: float, after: int = 0) -> tuple[int, re.Match[str]]:
        """The first line of ``proc`` from index ``after`` on that matches, waited for."""
        self.until(lambda: proc.find(pattern, after) is not None, timeout, f"line /{pattern}/ from {proc.name}")
        return proc.find(pattern, after)

    def arm(self, service: str = ARM_SERVICE) -> str:
        ok, msg = call_trigger(self.node, service, timeout=30.0, executor=self.executor)
        assert ok, msg
        return msg

    def logs(self) -> str:
        return "\n".join(f"--- {p.name} (pid {p.proc.pid})\n" + "".join(p.lines[-60:]) for p in self.procs)

    def close(self) -> None:
        for p in reversed(self.procs):
            p.stop()


def _workspace(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A copied config/ (the pty link and the CAN bus are the graph's own: the hil profile derives them from
    the test's ROS domain)."""
    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    # the `ros` fixture put the test's own domain in the environment
    return root, {**dds_env(int(os.environ["ROS_DOMAIN_ID"])), "UWARM_ROOT": str(root)}


def _specs(ws: Path, tmp_path: Path, transport: str) -> dict:
    """virtual_hw_node and driver_node exactly as the hil profile starts them (a pty link and a bus of the domain's)."""
    from uwarm_tools.profile import load_profile

    prof = load_profile("hil", {"transport": transport, "scenario": SCENARIO, "run": "kill",
                                "run_dir": str(tmp_path / "run")}, root=ws)
    specs = {n.name: n for n in prof.nodes if n.name in ("virtual_hw_node", "driver_node")}
    driver = specs["driver_node"]
    params = dict(driver.parameters)
    params["plant.deadline_periods"] = DEADLINE_PERIODS
    specs["driver_node"] = dataclasses.replace(driver, parameters=params)
    hw = specs["virtual_hw_node"]
    specs["virtual_hw_node"] = dataclasses.replace(hw, parameters={**hw.parameters, "plant.hold_timeout_s": BOX_HOLD_S})
    return specs


def _timeout_s(ws: Path, transport: str) -> float:
    """The hardware's configured timeout: the drives' consumer time (heartbeat_timeout_s), or the box's watchdog."""
    doc = yaml.safe_load((ws / "config" / "driver.yaml").read_text())
    if transport == "canopen":
        return float(doc["driver_node"]["ros__parameters"]["canopen"]["heartbeat_timeout_s"])
    return float(doc["/**"]["ros__parameters"]["rs232"]["watchdog_s"])


@pytest.mark.timeout(240)
def test_driver_killed_the_hardware_stops_by_itself(ros_workspace, ros, tmp_path):
    transport = "rs232"
    rig = _Rig(ros, tmp_path, transport)
    timeout = _timeout_s(rig.ws, transport)
    try:
        hw = rig.start("virtual_hw_node")
        rig.line(hw, r"virtual (RS232 box on|CiA 402 drives)", 90)
        drv = rig.start("driver_node")
        rig.line(drv, rf"{transport} driver at 20 Hz", 90)
        assert not drv.find("start-up failed"), rig.logs()

        # Armed and driving: the hardware applies the test's torque. The driver arms only once it has
        # read where the arm is (its first joint state), as `uwarm arm` waits for live states.
        rig.until(lambda: len(rig.states) > 0, 30, "a first joint state from the driver")
        rig.arm()
        on, _ = rig.line(hw, r"torque on: \[", 30)

        # kill -9: the driver has no say any more; the hardware takes the torque away on its own clock.
        killed_at = len(hw.lines)
        drv.proc.send_signal(signal.SIGKILL)
        drv.proc.wait(timeout=10)
        _, m = rig.line(hw, r"box watchdog tripped: no valid command frame for ([0-9.]+) s \(watchdog "
                                  r"([0-9.]+) s\): torque \[([^\]]*)\] N m -> its drives hold the arm for "
                                  rf"{BOX_HOLD_S:g} s, then torque off", 30, on)
        assert float(m.group(2)) == timeout
        ages, taken = [float(m.group(1))], [float(v) for v in m.group(3).split(",")]
        assert all(timeout <= a <= timeout + SLACK_S for a in ages), (ages, timeout)
        assert any(abs(t) > 0.1 for t in taken), taken  # it was driving when the driver died
        # The drives hold from the trip on (not before the kill), all on the hardware's clock with no driver.
        held, _ = rig.line(hw, r"drives holding: the arm held at q = \[", 10, on)
        assert held >= killed_at and not hw.find(r"torque on: \[", on + 1), rig.logs()
        # the box's hold ends: torque off, the arm falls and comes to rest
        rig.line(hw, rf"box hold ended: no command frame for {BOX_HOLD_S:g} s of holding: torque off", 10, held)
        off, _ = rig.line(hw, r"torque off: zero on every joint", 10, held)
        rig.line(hw, r"at rest with zero torque: q = \[", 60, off)

        # A restarted driver finds no hold: it comes up disarmed, the hardware at zero torque while commands flow ...
        restart = len(hw.lines)
        drv2 = rig.start("driver_node")
        rig.line(drv2, rf"{transport} driver at 20 Hz", 90)
        rig.line(drv2, r"start-up: the drives were not holding \(box not holding; joint1 SWITCHED ON", 30)
        rig.line(hw, r"box watchdog reset by a frame without enable", 30, restart)  # its first frame, a look
        rig.line(drv2, r"command ignored", 30)  # our commands reach it, and it will not pass them on
        n0 = len(rig.states)
        rig.until(lambda: len(rig.states) >= n0 + 20, 30, "20 joint states from the new driver")
        assert all(e == 0.0 for s in rig.states[n0:] for e in s.effort), [list(s.effort) for s in rig.states[n0:]]
        assert not hw.find(r"torque on: \[", restart), rig.logs()
        # ... until it is armed: with the recovery arming, as the arm may have fallen past limits.position_min
        # (a plain one is refused there: tests/test_hil_limits.py).
        assert "armed (epoch 1)" in rig.arm(ARM_RECOVER_SERVICE)
        rig.line(hw, r"torque on: \[", 30, restart)
        assert hw.proc.poll() is None
        print(f"\n{transport}: tripped {ages} s after the last heartbeat/frame (timeout {timeout:g} s), "
              f"taking {taken} N m")
    finally:
        rig.close()
