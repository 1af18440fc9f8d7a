"""Start a profile's nodes as separate processes and supervise them, like ``ros2 launch``.

With the profile argument ``engage`` true (``uwarm launch --engage``), once every node is
started the launcher runs ``uwarm engage`` as a process of the graph: it waits until the graph
is ready, then arms the plant and starts the reference through their services, exactly as an
operator would. If the engagement fails, the graph stops and the launch exits 1.

A node's death: a finished ``exit_ends_graph`` node, or a dead ``required`` one, stops the graph
(exit 1 for the latter); a node with a ``restart`` policy (the recorder) is started again after its
backoff, told why (``resume_after``), while the loop goes on; once its budget is spent it stays
down, the graph goes on without it, and the launch exits 1. Others are reported and left down.

Shutdown is orderly (Ctrl-C, SIGTERM, ``--duration``, a scenario's end, a required node's death):
first the plant is disarmed through its own service, ``/plant/disarm``, by the stop helper
(``uwarm_tools.stopper``, started with the graph so that it already knows the plant's engagement and
has matched its service), bounded by ``stopper.DISARM_WAIT_S``; a failed or late disarm is said and
the stop goes on. Then the nodes stop in reverse start order, except that the plant stops after the
nodes in its ``stop_after`` (those commanding it): the recorder, started first, stops last and so sees
every message. Each gets SIGINT, then SIGKILL after its timeout. Children get PR_SET_PDEATHSIG so
that even a SIGKILLed launcher leaves no orphans.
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
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TextIO

from . import graph_claim, stopper
from .ament import resolve_executable
from .profile import RESUME_PARAMETER, NodeSpec, Profile

_PR_SET_PDEATHSIG = 1
ENGAGE_WAIT_S = 60.0  # s: how long ``uwarm engage`` waits for the graph (a loaded machine's start-up)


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
    restarts: int = 0  # how many times this node was started again before this process


def _ended(code: int) -> str:
    """A child's end, as a person reads it: ``exit code 2``, ``killed by SIGKILL``."""
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


class Launcher:
    """Runs one profile; ``run()`` returns the exit code of the whole graph. Over 200 lines because a
    graph's processes, their restarts, the disarm before the stop and the stop order are one state (the
    children and their exits), changed from ``run``'s thread alone; the rules it acts on are
    uwarm_tools.profile's and uwarm_tools.stopper's."""

    def __init__(self, profile: Profile, log_dir: Path | None = None, out: TextIO = sys.stdout) -> None:
        self.profile = profile
        self.log_dir = log_dir
        self.out = out
        self.children: list[Child] = []
        self._stop_requested = False
        self._lock = threading.Lock()
        self._tmp = tempfile.TemporaryDirectory(prefix="uwarm-launch-")
        self.engage = str(profile.variables.get("engage", "false")).lower() == "true"
        self._restarts_due: list[tuple[float, Child, str]] = []  # (when, the dead child, why it ended)
        self._gave_up: list[str] = []  # nodes whose restart budget is spent
        self._stopper: subprocess.Popen[bytes] | None = None
        self._stopper_said: dict[str, object] | None = None
        self._stopper_answered = threading.Event()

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

    def _start(self, spec: NodeSpec, restarts: int = 0) -> Child:
        exe = resolve_executable(spec.package, spec.executable)
        overrides = spec.write_overrides(Path(self._tmp.name) / f"{spec.name}.{restarts}.params.yaml") \
            if spec.parameters else None
        cmd = [str(exe), *spec.args, *spec.ros_args(overrides)]
        log = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = (self.log_dir / f"{spec.name}.log").open("a" if restarts else "w")  # a restart adds to its log
            log.write("$ " + " ".join(cmd) + "\n")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, preexec_fn=functools.partial(_child_setup, spec.nice))
        pump = threading.Thread(target=self._pump, args=(spec.name, proc.stdout, log), daemon=True)
        pump.start()
        again = f" (restart {restarts} of {spec.restart.max})" if restarts and spec.restart is not None else ""
        self.say(f"started {spec.name} (pid {proc.pid}): {spec.package}/{spec.executable}{again}")
        return Child(spec, proc, pump, restarts=restarts)

    def _restart(self, dead: Child, why: str) -> None:
        """Start ``dead``'s node again in its place, told why the one before ended (RESUME_PARAMETER)."""
        spec = replace(dead.spec, parameters={**dead.spec.parameters, RESUME_PARAMETER: why})
        index = self.children.index(dead)
        dead.pump.join(timeout=2.0)
        self.children[index] = self._start(spec, dead.restarts + 1)

    def _start_stopper(self) -> None:
        """The stop helper (uwarm_tools.stopper): up with the graph, so the stop's disarm is one call."""
        cmd = [sys.executable, "-m", "uwarm_tools.stopper", "--wait", str(stopper.DISARM_WAIT_S)]
        # Niced: it starts while the nodes bring their hardware up, and must not take the CPU from them.
        self._stopper = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.PIPE,
                                         start_new_session=True,
                                         preexec_fn=functools.partial(_child_setup, stopper.NICE))
        threading.Thread(target=self._pump_stopper, args=(self._stopper.stdout,), daemon=True).start()

    def _pump_stopper(self, stream: TextIO | None) -> None:
        assert stream is not None
        for raw in iter(stream.readline, b""):
            line = raw.decode(errors="replace").rstrip("\n")
            said = stopper.parse_result(line)
            if said is not None:
                self._stopper_said = said
                self._stopper_answered.set()
                continue
            with self._lock:
                print(f"[stopper] {line}", file=self.out, flush=True)
        self._stopper_answered.set()  # it ended: nothing more will come

    def _disarm_first(self) -> None:
        """Before any node stops: the plant disarmed through its service (it holds), bounded; said either way."""
        plant, helper = self.profile.plant, self._stopper
        if plant is None or helper is None:
            return
        local = next((c for c in self.children if c.spec.name == plant), None)
        if local is not None and local.proc.poll() is not None:
            self.say(f"stopping: {plant} has already ended: nothing to disarm; then the nodes")
            return
        t0 = time.monotonic()
        try:
            assert helper.stdin is not None
            helper.stdin.write(b"disarm\n")
            helper.stdin.flush()
        except OSError:
            pass  # it is gone: said below
        # Its own bound, plus its start-up if the stop comes while it is still importing rclpy.
        self._stopper_answered.wait(stopper.DISARM_WAIT_S + stopper.STARTUP_MARGIN_S)
        said, dt = self._stopper_said, time.monotonic() - t0
        if said is None:
            code = helper.poll()
            why = f"the stop helper ended ({_ended(code)})" if code is not None else \
                f"no answer within {dt:.1f} s"
            self.say(f"stopping: the plant was NOT disarmed ({why}): stopping the nodes anyway")
        elif said["outcome"] == stopper.DISARMED:
            self.say(f"stopping: disarmed the plant ({str(said['state']).lower()}) in {said['seconds']:.2f} s, "
                     "then the nodes")
        elif said["outcome"] == stopper.NOT_ARMED:
            self.say(f"stopping: the plant is not armed ({said['state']}): the nodes")
        else:
            self.say(f"stopping: the plant's disarm failed ({said['detail']}): stopping the nodes anyway")
        self._end_stopper(grace_s=stopper.EXIT_WAIT_S)

    def _end_stopper(self, grace_s: float = 0.0) -> None:
        """``grace_s``: let it leave the graph itself. A killed helper leaves its reliable reader of the
        engagement matched at the plant, whose clean stop then waits for that reader's acknowledgements
        (rosutil.flush_publishers, up to 1 s), long enough for CANopen drives to miss the master's heartbeat."""
        helper = self._stopper
        if helper is None:
            return
        with contextlib.suppress(subprocess.TimeoutExpired):
            helper.wait(timeout=grace_s)
        if helper.poll() is None:
            helper.kill()
        helper.wait()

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

    def _stop_order(self) -> list[Child]:
        """Reverse start order, but a node after the nodes in its ``stop_after`` (the plant after its commanders)."""
        pending, order = list(reversed(self.children)), []
        while pending:
            left = {c.spec.name for c in pending}
            child = next((c for c in pending if not set(c.spec.stop_after) & left), pending[0])
            pending.remove(child)
            order.append(child)
        return order

    def _stop_all(self) -> None:
        self._restarts_due.clear()
        self._disarm_first()
        for child in self._stop_order():
            if child.proc.poll() is None:
                self.say(f"stopping {child.spec.name}")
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
        """Start every node, supervise until done, stop the rest; 0 unless a required node failed.
        ResourceBusyError, nothing started, if another graph holds a node name or the plant of this
        domain (uwarm_tools.graph_claim)."""
        claims = graph_claim.claim_domain(self.profile)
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
            if self.profile.plant is not None and not self._stop_requested:
                self._start_stopper()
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
                self._restart_due()
                time.sleep(0.05)
            if engaging is not None and engaging.poll() is None:
                # SIGINT first, so it leaves the graph itself (see _end_stopper): then SIGKILL.
                engaging.send_signal(signal.SIGINT)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    engaging.wait(timeout=stopper.EXIT_WAIT_S)
                if engaging.poll() is None:
                    engaging.kill()
                engaging.wait()
            self.say(f"stopping ({reason})")
        finally:
            self._stop_all()
            self._end_stopper()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
            self._tmp.cleanup()
            graph_claim.release(claims)  # the nodes are down: the domain is free for the next graph
        self._check_children(failed, stopping=True)
        for name in self._gave_up:
            self.say(f"{name} stayed down after its last restart: the launch fails")
            failed.append(name)
        if failed:
            self.say(f"failed: {', '.join(failed)}")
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
                if code not in (0, -signal.SIGINT, 128 + signal.SIGINT) and (
                        child.spec.required or child.spec.restart is not None):
                    self.say(f"{name} exited with code {code} while stopping")
                    failed.append(name)
                continue
            if code == 0 and child.spec.exit_ends_graph:
                self.say(f"{name} finished: stopping the graph")
                verdict = verdict or f"{name} finished"
            elif child.spec.restart is not None:
                self._restart_or_give_up(child, code)
            else:
                self.say(f"{name} died (exit code {code})" + (" - required node" if child.spec.required else ""))
                if child.spec.required:
                    failed.append(name)
                    verdict = verdict or f"required node {name} died"
        return verdict

    def _restart_or_give_up(self, child: Child, code: int) -> None:
        policy, name = child.spec.restart, child.spec.name
        assert policy is not None
        why = f"the previous {name} died ({_ended(code)})"
        if child.restarts >= policy.max:
            self._gave_up.append(name)
            self.say(f"{name} died ({_ended(code)}) and was restarted {policy.max} time(s) already: NOT RESTARTED; "
                     f"the graph goes on without {name}; the launch will exit 1")
            return
        delay = policy.delay_s(child.restarts + 1)
        self.say(f"{name} died ({_ended(code)}): restarting it in {delay:g} s (restart {child.restarts + 1} of "
                 f"{policy.max}); the loop goes on")
        self._restarts_due.append((time.monotonic() + delay, child, why))

    def _restart_due(self) -> None:
        now = time.monotonic()
        for due in [d for d in self._restarts_due if d[0] <= now]:
            self._restarts_due.remove(due)
            self._restart(due[1], due[2])
