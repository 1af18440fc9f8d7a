"""The independent Foxglove client of the live tests and the bench (tests/live_client: Node.js, npm's
@foxglove/ws-protocol and @foxglove/rosmsg2-serialization), driven from Python by JSON lines."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

CLIENT_DIR = Path(__file__).resolve().parent / "live_client"


def client_missing() -> str | None:
    """Why the Node client cannot run here (None: it can): no node, or its packages not installed."""
    if shutil.which("node") is None:
        return ("Node.js (node) is not on PATH: the live view is tested with the npm Foxglove client, run by "
                "Node.js >= 18 (Debian: apt-get install nodejs npm); then scripts/setup.sh installs its packages")
    if not (CLIENT_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        return (f"the Foxglove client's npm packages are not installed in {CLIENT_DIR}/node_modules: run "
                "scripts/setup.sh (its npm stage: npm ci in tests/live_client, from the committed package-lock.json)")
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LiveClient:
    """``node client.js URL``: commands in, events collected (a reader thread; ``wait_for`` polls them)."""

    def __init__(self, url: str, ca: Path | None = None) -> None:
        env = {**os.environ, **({"LIVE_CA": str(ca)} if ca else {})}  # wss://: the server's certificate to trust
        self.proc = subprocess.Popen(["node", str(CLIENT_DIR / "client.js"), url], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=CLIENT_DIR,
                                     env=env)
        self.events: list[dict[str, Any]] = []
        self.other: list[str] = []  # lines that are not events (a Node error's stack)
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in iter(self.proc.stdout.readline, ""):
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                self.other.append(line)
                continue
            with self._lock:
                self.events.append(event)

    def send(self, **cmd: Any) -> None:
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()

    def of(self, kind: str, **match: Any) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self.events if e["event"] == kind and all(e.get(k) == v for k, v in match.items())]

    def wait_for(self, cond: Any, timeout: float, what: str) -> Any:
        """Poll ``cond()`` (a value the reader thread's events make true) until it holds; fail with ``what``."""
        t_end = time.monotonic() + timeout
        while True:
            value = cond()
            if value:
                return value
            if self.proc.poll() is not None or time.monotonic() > t_end:
                state = "running" if self.proc.poll() is None else f"exited {self.proc.returncode}"
                raise AssertionError(f"live client: no {what} within {timeout:g} s (client {state}); last events: "
                                     f"{self.tail()}; other output: {''.join(self.other)[-2000:]}")
            time.sleep(0.02)

    def tail(self, n: int = 8) -> list[str]:
        with self._lock:
            return [json.dumps(e)[:300] for e in self.events[-n:]]

    def messages(self, topic: str) -> list[dict[str, Any]]:
        return self.of("message", topic=topic)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send(op="close")
                self.proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)


def connect(url: str, timeout: float = 30.0, ca: Path | None = None) -> LiveClient:
    """A client that got the server's info (a bridge still starting refuses the first tries)."""
    t_end = time.monotonic() + timeout
    while True:
        client = LiveClient(url, ca)
        try:
            client.wait_for(lambda c=client: c.of("serverInfo"), min(10.0, max(0.5, t_end - time.monotonic())),
                            "serverInfo")
            return client
        except AssertionError:
            client.close()
            if time.monotonic() > t_end:
                raise
            time.sleep(0.2)
