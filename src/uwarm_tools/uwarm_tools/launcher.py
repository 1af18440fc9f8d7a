"""Start a profile's nodes as separate processes and supervise them, like ``ros2 launch``.

With the profile argument ``engage`` true (``uwarm launch --engage``), once every node is
started the launcher runs ``uwarm engage`` as a process of the graph: it waits until the graph
is ready, then arms the plant and starts the reference through their services, exactly as an
operator would. If the engagement fails, the graph stops and the launch exits 1.

Shutdown is orderly: nodes stop in reverse start order (the recorder, started first, stops
last and so sees every message), each with SIGINT, then SIGKILL after its timeout. Children
get PR_SET_PDEATHSIG so that even a SIGKILLed launcher leaves no orphans.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from .ament import resolve_executable
from .profile import NodeSpec, Profile

_PR_SET_PDEATHSIG = 1
ENGAGE_WAIT_S = 60.0  # s: how long ``uwarm engage`` waits for the graph (a loaded CI machine's start-up)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(OSError):  # not Linux: no PDEATHSIG, orderly stops still work
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _child_setup(nice: int) -> None:  # a node's child, between fork and exec
    _die_with_parent()
    if nice:
        os.nice(nice)


@dataclass
class Child:
    spec: NodeSpec
    proc: subprocess.Popen[bytes]
    pump: threading.Thread
    reported: bool = False


class Launcher:
    """Runs one profile; ``run()`` returns the exit code of the whole graph."""

    def __init__(self, profile: Profile, log_dir: Path | None = None, out: TextIO = sys.stdout) -> None:
        self.profile = profile
        self.log_dir = log_dir
        self.out = out
        self.children: list[Child] = []
        self._stop_requested = False
        self._lock = threading.Lock()
        self._tmp = tempfile.TemporaryDirectory(prefix="uwarm-launch-")
        self.engage = str(profile.variables.get("engage", "false")).lower() == "true"

    def say(self, text: str) -> None:
        with self._lock:
            print(f"[uwarm launch] {text}", file=self.out, flush=True)

    def _pump(self, name: str, stream: TextIO | None, log: TextIO | None) -> None:
        assert stream is not None
        for raw in iter(stream.readline, b""):
            line = raw.decode(errors="replace").rstrip("\n")
            with self._lock:
                print(f"[{name}] {line}", file=self.out, flush=True)
                if log is not None:
                    log.write(line + "\n")
                    log.flush()
        if log is not None:
            log.close()

    def _start(self, spec: NodeSpec) -> Child:
        exe = resolve_executable(spec.package, spec.executable)
        overrides = spec.write_overrides(Path(self._tmp.name) / f"{spec.name}.params.yaml") if spec.parameters else None
        cmd = [str(exe), *spec.args, *spec.ros_args(overrides)]
        log = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = (self.log_dir / f"{spec.name}.log").open("w")
            log.write("$ " + " ".join(cmd) + "\n")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, preexec_fn=functools.partial(_child_setup, spec.nice))
        pump = threading.Thread(target=self._pump, args=(spec.name, proc.stdout, log), daemon=True)
        pump.start()
        self.say(f"started {spec.name} (pid {proc.pid}): {spec.package}/{spec.executable}")
        return Child(spec, proc, pump)

    def _start_engage(self) -> subprocess.Popen[bytes]:
        cmd = [sys.executable, "-m", "uwarm_tools.cli", "engage", "--wait", str(ENGAGE_WAIT_S),
               "--nodes", ",".join(self.profile.engage_nodes)]
        log = (self.log_dir / "engage.log").open("w") if self.log_dir is not None else None
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, preexec_fn=_die_with_parent)
        self._engage_pump = threading.Thread(target=self._pump, args=("engage", proc.stdout, log), daemon=True)
        self._engage_pump.start()
        self.say("engage: waiting for the graph, then arm and start (uwarm engage)")
        return proc

    def request_stop(self, *_: object) -> None:
        self._stop_requested = True

    def _stop_all(self) -> None:
        for child in reversed(self.children):
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGINT)
                try:
                    child.proc.wait(timeout=child.spec.stop_timeout_s)
                except subprocess.TimeoutExpired:
                    self.say(f"{child.spec.name} did not stop within {child.spec.stop_timeout_s:g} s "
                             "of SIGINT: SIGKILL")
                    child.proc.kill()
                    child.proc.wait()
        for child in self.children:
            child.pump.join(timeout=2.0)

    def run(self, duration_s: float | None = None) -> int:
        """Start every node, supervise until done, stop the rest; 0 unless a required node failed."""
        old_int = signal.signal(signal.SIGINT, self.request_stop)
        old_term = signal.signal(signal.SIGTERM, self.request_stop)
        failed: list[str] = []
        try:
            for spec in self.profile.nodes:
                if spec.start_delay_s > 0:
                    time.sleep(spec.start_delay_s)
                if self._stop_requested:
                    break
                self.children.append(self._start(spec))
            t_end = None if duration_s is None else time.monotonic() + duration_s
            reason = "interrupted"
            engaging = self._start_engage() if self.engage and not self._stop_requested else None
            while not self._stop_requested:
                if t_end is not None and time.monotonic() >= t_end:
                    reason = f"duration {duration_s:g} s reached"
                    break
                done = self._check_children(failed)
                if done is not None:
                    reason = done
                    break
                if engaging is not None and engaging.poll() is not None:
                    code, engaging = engaging.returncode, None
                    if code != 0:
                        failed.append("engage")
                        reason = f"engagement failed (exit code {code})"
                        break
                    self.say("engaged: plant armed, reference started")
                time.sleep(0.05)
            if engaging is not None and engaging.poll() is None:
                engaging.kill()
                engaging.wait()
            self.say(f"stopping ({reason})")
        finally:
            self._stop_all()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
            self._tmp.cleanup()
        self._check_children(failed, stopping=True)
        if failed:
            self.say(f"required node(s) failed: {', '.join(failed)}")
            return 1
        return 0

    def _check_children(self, failed: list[str], stopping: bool = False) -> str | None:
        """Report children that exited; return why the graph should stop, if it should."""
        verdict = None
        for child in self.children:
            code = child.proc.poll()
            if code is None or child.reported:
                continue
            child.reported = True
            name = child.spec.name
            if stopping:
                # Stopped by us: SIGINT-ed nodes exit 0 (or -2/130 if they did not catch it).
                if code not in (0, -signal.SIGINT, 128 + signal.SIGINT) and child.spec.required:
                    self.say(f"{name} exited with code {code} while stopping")
                    failed.append(name)
                continue
            if code == 0 and child.spec.exit_ends_graph:
                self.say(f"{name} finished: stopping the graph")
                verdict = verdict or f"{name} finished"
            else:
                self.say(f"{name} died (exit code {code})" + (" - required node" if child.spec.required else ""))
                if child.spec.required:
                    failed.append(name)
                    verdict = verdict or f"required node {name} died"
        return verdict
