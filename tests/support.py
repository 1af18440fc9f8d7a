"""Helpers shared by several test modules (fixtures live in conftest.py)."""

from __future__ import annotations

import array
import collections
import fcntl
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np


def plain(value: Any) -> Any:
    """Sequences of any reader's flavour (numpy, array.array, tuple, bytes) as lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, array.array | bytes | bytearray | tuple):
        return list(value)
    return value


def assert_same(ros_msg: Any, other: Any, where: str = "msg") -> None:
    """Every field of an rclpy message equals the same field of a decoded message (any reader)."""
    for field in ros_msg.get_fields_and_field_types():
        a, b = getattr(ros_msg, field), getattr(other, field)
        if hasattr(a, "get_fields_and_field_types"):
            assert_same(a, b, f"{where}.{field}")
            continue
        a, b = plain(a), plain(b)
        if isinstance(a, list) and a and hasattr(a[0], "get_fields_and_field_types"):
            assert len(a) == len(b), f"{where}.{field}"
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                assert_same(x, y, f"{where}.{field}[{i}]")
        else:
            assert a == b, f"{where}.{field}: {a!r} != {b!r}"


# --------------------------------------------------------------------------- messages


def fill(msg: Any, k: int) -> Any:
    """Set every field of a flat rclpy message to a value that depends on ``k`` and the field.

    Works for any flat message (strings, numeric scalars and arrays, string arrays, nested
    Header/Time), so a test keeps covering a uwarm_msgs type when a field is added to it.
    """
    for i, (name, ftype) in enumerate(msg.get_fields_and_field_types().items()):
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            if ftype.endswith("Time") or {"sec", "nanosec"} <= set(current.get_fields_and_field_types()):
                current.sec, current.nanosec = 100 + k, (k * 1_000_003 + i) % 1_000_000_000
            else:
                fill(current, k)
        elif ftype.startswith("sequence<string") or ftype.startswith("string["):
            setattr(msg, name, [f"joint{j + 1}" for j in range(2)] if name == "name" else [f"{name}{k}", "b"])
        elif ftype.startswith("sequence<double") or ftype.startswith("double["):
            setattr(msg, name, [0.001 * k + i - 0.25 * j for j in range(2)])
        elif ftype.startswith("sequence<") or "[" in ftype:
            continue  # not in the project's flat types: leave the default
        elif ftype == "string":
            setattr(msg, name, f"{name}-{k}")
        elif ftype in ("double", "float"):
            setattr(msg, name, 0.5 * k + i)
        elif ftype == "boolean":
            setattr(msg, name, bool(k % 2))
        elif ftype in ("uint64", "uint32", "uint16", "uint8", "int64", "int32", "int16", "int8", "octet"):
            setattr(msg, name, k % 100)
    return msg


# --------------------------------------------------------------------------- DDS processes

ROOT = Path(__file__).resolve().parents[1]
# The workspace's packages, from the tree itself; the Python ones (a setup.py) are imported from src/.
PACKAGES = tuple(sorted(p.parent.name for p in (ROOT / "src").glob("*/package.xml")))
PYTHON_PACKAGES = tuple(p for p in PACKAGES if (ROOT / "src" / p / "setup.py").is_file())


# Domains held by this process (a lock file each): another test process on the host, another
# suite, a bench, picks around them, so two graphs never share a domain. A released domain stays
# held for the next RECENT_DOMAINS picks: a straggler of its graph must not meet the next test.
_DOMAIN_LOCKS: dict[int, int] = {}  # domain -> its lock file's descriptor
_RECENT: collections.deque[int] = collections.deque()
RECENT_DOMAINS = 30
# /tmp itself, not $TMPDIR: a suite run with a TMPDIR of its own (a bench, another user) must see the
# domains every other one holds. Sticky and world-writable, so every user's suite can add its locks.
DOMAIN_LOCK_DIR = Path("/tmp") / "uwarm-test-domains"


def pick_domain() -> int:
    """A ROS_DOMAIN_ID of a test's own (not even the session's: a straggler from another test
    stays unheard), within Fast DDS's safe port range 1..101 (see conftest), held host-wide
    (an flock) until ``release_domain`` and RECENT_DOMAINS picks more, or until this process ends."""
    session = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    if DOMAIN_LOCK_DIR.stat().st_uid == os.getuid():
        DOMAIN_LOCK_DIR.chmod(0o1777)
    candidates = [d for d in range(1, 102) if d != session and d not in _DOMAIN_LOCKS]
    random.shuffle(candidates)
    for d in candidates:
        try:  # read-only: flock needs no write access, so another user's lock file serves too
            fd = os.open(DOMAIN_LOCK_DIR / f"{d}.lock", os.O_RDONLY | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _DOMAIN_LOCKS[d] = fd
        return d
    raise RuntimeError(f"every ROS domain 1..101 is held by a test process on this host ({DOMAIN_LOCK_DIR})")


def release_domain(domain_id: int) -> None:
    """``domain_id``'s graph is gone: its lock goes back after RECENT_DOMAINS more picks."""
    if domain_id not in _DOMAIN_LOCKS or domain_id in _RECENT:
        return
    _RECENT.append(domain_id)
    while len(_RECENT) > RECENT_DOMAINS:
        os.close(_DOMAIN_LOCKS.pop(_RECENT.popleft()))


# The suite's DDS: one host, off the network, no shared memory (config/dds/localhost_udp.xml says
# why not ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). conftest sets it for the session.
LOCALHOST_DDS = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
                 "FASTRTPS_DEFAULT_PROFILES_FILE": str(ROOT / "config" / "dds" / "localhost_udp.xml")}


# The rig profile's real-time options (config/profiles/rig.yaml realtime.*), as environment for
# a loop node a test starts: a wall-clock loop is judged on the graph, not on the machine's other jobs.
RT_ENV = {"UWARM_RT_GC": "idle", "UWARM_RT_FIFO": "50"}


def dds_env(domain_id: int) -> dict[str, str]:
    """The environment for a node subprocess: the domain, localhost discovery, the sources under test."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.update(LOCALHOST_DDS)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src" / "uwarm_tools"), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_module(domain_id: int, module: str, *args: str) -> subprocess.Popen[str]:
    """``python -m module args...`` on the domain, output (both streams) captured."""
    return subprocess.Popen([sys.executable, "-m", module, *args], env=dds_env(domain_id),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)


def start_recorder(domain_id: int, *params: str) -> subprocess.Popen[str]:
    """recorder_node with ``-p`` parameters."""
    args = ["--ros-args"]
    for p in params:
        args += ["-p", p]
    return start_module(domain_id, "uwarm_tools.recorder_node", *args)


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 30.0) -> tuple[int, str]:
    """Signal the process (if still running), wait; (exit code, output)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def wait_for_subscribers(executor: Any, pubs: list[Any], proc: subprocess.Popen[str], timeout: float = 30.0) -> None:
    """Spin until every publisher has a reader (the recorder subscribed); fail if it died or never did."""
    import pytest

    deadline = time.monotonic() + timeout
    while any(p.get_subscription_count() == 0 for p in pubs):
        if proc.poll() is not None:
            pytest.fail(f"process exited early ({proc.returncode}):\n{proc.communicate()[0]}")
        if time.monotonic() > deadline:
            missing = [p.topic_name for p in pubs if p.get_subscription_count() == 0]
            stop(proc)
            pytest.fail(f"no reader ever matched {missing}")
        executor.spin_once(timeout_sec=0.05)



def wait_until(cond: Any, timeout: float, poll_s: float = 0.005) -> bool:
    """Poll ``cond()`` (a state another thread changes) until it holds (True) or ``timeout`` s pass (False)."""
    t_end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > t_end:
            return False
        time.sleep(poll_s)
    return True


def make_test_plant(q0: tuple[float, float] = (0.5, 0.2)) -> Any:
    """The simulator's plant for the arm of config/arm.yaml, at rest at ``q0`` (virtual hardware tests),
    its kernel compiled (or loaded) already: in-process virtual drives step it in their clock thread,
    and a first compile there would share the CPU with the boot-up and heartbeats a test times."""
    from uwarm_core.config import load_params
    from uwarm_sim.plant import make_plant, warm_up

    p = load_params(Path(__file__).resolve().parents[1] / "config" / "arm.yaml", "sim_node")
    p["initial_position"] = list(q0)
    plant = make_plant(p)
    compiled = warm_up(plant)
    compiled.start()
    compiled.join()
    return plant


# --------------------------------------------------------------------------- engagement


def fake_plant_engagement(node: Any, state: str = "ARMED", epoch: int = 1) -> Any:
    """Publish a plant's latched /plant/engagement from the test (for a controller or reference
    tested without a plant); returns the publisher, to publish later states with ``engagement_msg``."""
    from uwarm_core.engagement import ENGAGEMENT_TOPIC
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS

    from uwarm_msgs.msg import Engagement

    pub = node.create_publisher(Engagement, ENGAGEMENT_TOPIC, ENGAGEMENT_QOS)
    pub.publish(engagement_msg(state, epoch))
    return pub


def engagement_msg(state: str, epoch: int, reason: str = "test") -> Any:
    from uwarm_msgs.msg import Engagement

    return Engagement(state=state, epoch=epoch, reason=reason, plant="test", deadline_s=0.15)


def call_trigger(node: Any, service: str, timeout: float = 30.0, executor: Any = None) -> tuple[bool, str]:
    """Call a std_srvs/Trigger service, waiting for it; (success, message). Fails the test if none answers."""
    import pytest
    import rclpy
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, service)
    spin = executor.spin_once if executor is not None else \
        (lambda timeout_sec: rclpy.spin_once(node, timeout_sec=timeout_sec))
    try:
        t_end = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > t_end:
                pytest.fail(f"{service}: no service within {timeout:g} s")
            spin(timeout_sec=0.05)
        future = client.call_async(Trigger.Request())
        while not future.done():
            if time.monotonic() > t_end:
                pytest.fail(f"{service}: no answer within {timeout:g} s")
            spin(timeout_sec=0.05)
        res = future.result()
        return bool(res.success), str(res.message)
    finally:
        node.destroy_client(client)


def short_scenario_workspace(tmp_path: Path, name: str, duration_s: float, base: str = "paper_nominal") -> Path:
    """A copy of config/ under ``tmp_path/ws`` with scenario ``name``: ``base`` cut to ``duration_s``
    (the workspace root, for ``UWARM_ROOT``)."""
    import shutil

    import yaml

    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((ROOT / "config" / "scenarios" / f"{base}.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["duration_s"] = duration_s
    (root / "config" / "scenarios" / f"{name}.yaml").write_text(yaml.safe_dump(scen))
    return root


class LaunchOutput:
    """A launcher's (or a node's) output, read by a thread (a blocking readline must not outlive a timeout)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=lambda: self.lines.extend(iter(proc.stdout.readline, "")), daemon=True)
        self._thread.start()

    def find(self, pattern: str) -> re.Match[str] | None:
        for line in list(self.lines):
            if m := re.search(pattern, line):
                return m
        return None

    def wait(self, pattern: str, timeout: float) -> re.Match[str] | None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if m := self.find(pattern):
                return m
            time.sleep(0.02)
        return None

    def text(self) -> str:
        self._thread.join(timeout=10)
        return "".join(self.lines)
