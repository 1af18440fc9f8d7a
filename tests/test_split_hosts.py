"""Issue 15 item 5: the hil graph split over a network, as at the pool. The topside host runs the
controller, the reference and the recorder; the rig computer runs the driver and the (virtual)
hardware. Two network namespaces that the test makes, joined by a veth pair with addresses of their
own, stand for the two hosts. DDS crosses between them on UDP, with the discovery settings that
docs/pool.md gives for two hosts. Tracking matches single-host HIL. A cut tether (veth down) ends in
zero torque and a disarmed plant on both sides, and relinking moves nothing until a fresh arming.

Where namespaces cannot be made (no privilege), the tests fail and say so: they do not skip."""

from __future__ import annotations

import contextlib
import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from support import RT_ENV, LaunchOutput
from test_hil import (
    JUDGED_MIN_S,
    SCENARIO,
    _launch_cmd,
    _messages,
    _workspace,
    band_of,
    eq17_analysis,
    link_timing_of,
    lone_sim_rmse,
    set_scenario,
)

RIG_NODES = "driver_node,virtual_hw_node"  # the rig computer's part of the hil profile; the rest is topside
# s of Eq. 17: the judged window (>= JUDGED_MIN_S) with room for a slow start-up on a loaded machine
SPLIT_SCENARIO_S = 12.0


@dataclass(frozen=True)
class Host:
    netns: str
    dev: str
    address: str

    def cmd(self, *argv: str) -> list[str]:
        return ["ip", "netns", "exec", self.netns, *argv]


def _ip(*argv: str) -> None:
    out = subprocess.run(["ip", *argv], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.fail(f"`ip {' '.join(argv)}` failed ({out.stderr.strip()}): the split-host tests make two network "
                    "namespaces and a veth pair, which needs root or CAP_NET_ADMIN")


def _link(host: Host, state: str) -> None:
    _ip("netns", "exec", host.netns, "ip", "link", "set", host.dev, state)
    if state == "up":  # a link taken down loses its routes: DDS's discovery multicast needs one
        _ip("netns", "exec", host.netns, "ip", "route", "replace", "224.0.0.0/4", "dev", host.dev)


@pytest.fixture
def hosts() -> Iterator[tuple[Host, Host]]:
    """Two namespaces, topside and rig, on a private /24 over a veth pair; removed afterwards."""
    tag = f"{os.getpid() % 10000}{random.randint(0, 99)}"
    net = f"10.{random.randint(100, 199)}.{random.randint(0, 255)}"
    top, rig = Host(f"uwtop{tag}", f"uwt{tag}", f"{net}.1"), Host(f"uwrig{tag}", f"uwr{tag}", f"{net}.2")
    made: list[str] = []
    try:
        for h in (top, rig):
            _ip("netns", "add", h.netns)
            made.append(h.netns)
            _ip("netns", "exec", h.netns, "ip", "link", "set", "lo", "up")
        _ip("link", "add", top.dev, "netns", top.netns, "type", "veth", "peer", "name", rig.dev, "netns", rig.netns)
        for h in (top, rig):
            _ip("netns", "exec", h.netns, "ip", "addr", "add", f"{h.address}/24", "dev", h.dev)
            _link(h, "up")
        yield top, rig
    finally:
        for name in made:  # nothing of a test may outlive it in its namespace; deleting one deletes the veth pair
            pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True).stdout.split()
            for pid in pids:
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            subprocess.run(["ip", "netns", "del", name], capture_output=True)


def _env(base: dict[str, str], peer: Host) -> dict[str, str]:
    """docs/pool.md's two-host discovery: the same domain, the subnet, the other host as a static peer,
    DDS over UDP only (shared memory would bypass the tether: both namespaces share /dev/shm)."""
    env = {**base, **RT_ENV, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": peer.address,
           "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # the suite's one-host profile binds 127.0.0.1 only
    return env


def _wait(out: LaunchOutput, pattern: str, timeout: float, proc: subprocess.Popen[str], what: str) -> re.Match[str]:
    m = out.wait(pattern, timeout)
    if m is None:
        pytest.fail(f"{what}: no '{pattern}' within {timeout:g} s (exit {proc.poll()}):\n" + "".join(out.lines[-40:]))
    return m


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def _split_run(top: Host, rig: Host, root_env: dict[str, str], run_dir: Path,
               duration: float | None) -> Iterator[tuple[subprocess.Popen[str], LaunchOutput, LaunchOutput]]:
    """The rig's part, then the topside's (engaging once the whole graph is up); both stopped at the end."""
    rig_cmd = [c for c in _launch_cmd("rs232", run_dir.with_name(run_dir.name + "-rig"), duration=None)
               if c != "--engage"] + ["--only", RIG_NODES]
    rig_proc = subprocess.Popen(rig.cmd(*rig_cmd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=_env(root_env, top))
    rig_out = LaunchOutput(rig_proc)
    top_proc = None
    try:
        _wait(rig_out, r"rs232 driver at 20 Hz", 60, rig_proc, "rig computer")
        top_cmd = [*_launch_cmd("rs232", run_dir, duration=duration), "--without", RIG_NODES]
        top_proc = subprocess.Popen(top.cmd(*top_cmd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    env=_env(root_env, rig))
        top_out = LaunchOutput(top_proc)
        yield top_proc, top_out, rig_out
    finally:
        if top_proc is not None:
            _stop(top_proc)
        _stop(rig_proc)


def _log_times(out: LaunchOutput, text: str) -> list[float]:
    """The ROS log stamps (this machine's clock, shared by both namespaces) of the lines saying ``text``."""
    stamps = [re.search(r"\] \[(\d+\.\d+)\] \[", ln) for ln in out.lines if text in ln]
    return [float(m.group(1)) for m in stamps if m]


def _rmse(root: Path, bag: Path) -> tuple[np.ndarray, float]:
    """RMSE over Eq. 17 from a second after its own t = 0 (as the lone sim is judged), and the window."""
    got = eq17_analysis(root, bag)[1]
    return np.asarray(got.rmse), got.window_s


@pytest.mark.timeout(240)
def test_split_graph_tracks_like_single_host_hil(ros_workspace, domain, tmp_path, hosts):
    """Judged by single-host HIL's own bar (tests/test_hil.py, which holds a lone RS232 HIL run to it): 1.2x the
    lockstep sim of the same stretch of Eq. 17, given the same link delay, plus an encoder count."""
    top, rig = hosts
    root, env = _workspace(tmp_path)
    set_scenario(root, duration_s=SPLIT_SCENARIO_S)
    split = tmp_path / "split"
    with _split_run(top, rig, env, split, duration=None) as (top_proc, top_out, rig_out):
        _wait(top_out, r"engaged: plant armed, reference started", 90, top_proc, "topside")
        top_proc.wait(timeout=120)  # the run ends with its scenario (reference_node, end_after_s)
    text = "".join(top_out.lines)
    assert top_proc.returncode == 0 and "run complete" in text, text[-4000:]
    # Armed throughout: no deadline trip before the run's end (the topside's stop disarms the plant over DDS
    # first; the deadline would trip only if that call failed).
    trips = _log_times(rig_out, "holding: command deadline")
    assert all(t > _log_times(top_out, "run complete")[0] for t in trips), "".join(rig_out.lines)[-4000:]

    rmse_split, window = _rmse(root, split / f"{split.name}.mcap")
    assert window >= JUDGED_MIN_S, window
    rmse_sim = lone_sim_rmse(root, window, link_timing_of(root, "rs232"))
    print(f"\nRMSE split {rmse_split.tolist()}, lockstep sim {rmse_sim.tolist()} over {window:.2f} s")
    assert np.all(rmse_split <= band_of(rmse_sim)), (rmse_split, rmse_sim)


@pytest.mark.timeout(240)
def test_a_cut_tether_stops_the_arm_and_relinking_moves_nothing_until_armed(ros_workspace, domain, tmp_path, hosts):
    top, rig = hosts
    root, env = _workspace(tmp_path)
    scen = root / "config" / "scenarios" / f"{SCENARIO}.yaml"
    scen.write_text(scen.read_text().replace("duration_s: 20.0", "duration_s: 120.0"))  # no end while cut
    run_dir = tmp_path / "cut"
    with _split_run(top, rig, env, run_dir, duration=None) as (top_proc, top_out, rig_out):
        _wait(top_out, r"engaged: plant armed, reference started", 90, top_proc, "topside")
        _wait(rig_out, r"torque on", 30, top_proc, "rig computer")
        time.sleep(2.0)  # the scenario: cut mid-run, 2 s into the controlled motion (not a synchronisation)
        t_cut = time.time()  # both "hosts" share this machine's clock, which stamps the states
        _link(top, "down")
        # The rig side: its deadline trips, a stop; and the hardware's drives hold the arm.
        _wait(rig_out, r"holding: command deadline", 10, top_proc, "rig computer")
        _wait(rig_out, r"drives holding: the arm held", 10, top_proc, "rig computer")
        # The topside: its controller hears no more states and stops commanding.
        _wait(top_out, r"no joint state", 10, top_proc, "topside")
        n_rig = len(rig_out.lines)
        t_relink = time.time()
        _link(top, "up")
        # Relinked: the topside hears the rig again, and the plant it hears is held after the deadline.
        status = subprocess.run(top.cmd(sys.executable, "-m", "uwarm_tools.cli", "status", "--wait", "6"),
                                capture_output=True, text=True, timeout=60, env=_env(env, rig))
        assert "holding: command deadline" in status.stdout.splitlines()[0], status.stdout + status.stderr
        assert "driver_node" in status.stdout, status.stdout
    rig_text = "".join(rig_out.lines[n_rig:])
    assert "torque on" not in rig_text and "armed (epoch 2)" not in rig_text, rig_text
    # The recorder (topside) saw the states again after the relink, the arm held where it stopped; so were
    # those of the cut that reliable delivery brought over late. Before the cut the arm was under control.
    states = _messages(run_dir / f"{run_dir.name}.mcap", "/joint_states")
    stamp = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in states])
    effort = np.array([list(m.effort) for m in states])
    assert np.any(np.abs(effort[stamp < t_cut]) > 0.1)
    held = stamp > t_cut + 0.5  # the deadline (3 periods) and the drives' stop are long over
    assert np.any(stamp > t_relink + 1.0), stamp.max() - t_relink
    q = np.array([list(m.position) for m in states])[held]
    assert np.ptp(q, axis=0).max() < 0.05, np.ptp(q, axis=0)
