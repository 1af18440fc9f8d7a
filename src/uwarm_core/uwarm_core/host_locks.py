"""Exclusive use of a host resource (a serial port, a virtual bus), and who holds it. No ROS.

A resource is held with ``flock`` (advisory, as pyserial's ``exclusive=True`` takes it on a port):
the kernel drops it when the holder dies, so a crashed process never leaves a stale claim. Who holds
a lock is read from ``/proc/locks`` (the holder's pid by the file's device and inode), then named
from ``/proc/<pid>/cmdline``: only on a refusal, so it costs nothing on the way up.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path


class ResourceBusyError(RuntimeError):
    """Another process holds the resource; the message names it and the holder."""


def flock_holders(path: str | Path) -> list[int]:
    """The pids holding a flock on ``path`` (the file it resolves to); empty where /proc says nothing."""
    try:
        st = os.stat(path)
        text = Path("/proc/locks").read_text()
    except OSError:
        return []
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    pids = []
    for line in text.splitlines():
        fields = line.split()
        # "1: FLOCK  ADVISORY  WRITE 14629 00:1e:3 0 EOF" (a blocked waiter's line has "->" after the id)
        if "FLOCK" in fields and "->" not in fields and len(fields) >= 6 and fields[5] == dev:
            with contextlib.suppress(ValueError):
                pids.append(int(fields[4]))
    return sorted(set(pids))


def describe_pid(pid: int) -> str:
    """``pid 123 (driver_node)``: the ROS node name the launcher gave it, else its program's name."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return f"pid {pid}"
    for arg in argv:
        if arg.startswith("__node:="):
            return f"pid {pid} ({arg.removeprefix('__node:=')})"
    names = [Path(a).name for a in argv if a]
    return f"pid {pid} ({' '.join(names[:3])})" if names else f"pid {pid}"


def holders_text(path: str | Path) -> str:
    """``held by pid 123 (driver_node)``, or that the holder could not be found."""
    pids = flock_holders(path)
    return "held by " + ", ".join(describe_pid(p) for p in pids) if pids else "holder not found in /proc/locks"


def _note(lock: Path) -> str:
    """What the holder wrote into the lock file about itself (``Claim``'s ``note``), in brackets."""
    try:
        text = lock.read_text(errors="replace").strip()
    except OSError:
        return ""
    return f" [{text}]" if text else ""


class Claim:
    """An exclusive claim on a lock file, for as long as this process lives or until ``release``;
    ``note``: what the holder is, written into the file for a refused claimant to read."""

    def __init__(self, lock: Path, what: str, note: str = "") -> None:
        self.lock, self.what = lock, what
        lock.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        owner = lock.parent.stat().st_uid
        if owner != os.getuid():  # a directory another user made in a shared /tmp: not a place for our endpoints
            raise ResourceBusyError(f"{what}: its directory {lock.parent} belongs to uid {owner}, not to this user")
        self._fd: int | None = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(self._fd)
            self._fd = None
            if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                raise
            raise ResourceBusyError(f"{what} is in use: {lock} {holders_text(lock)}{_note(lock)}") from None
        if note:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, note.encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing drops the flock
            self._fd = None
