"""Opening the RS232 box's serial port: exclusively, and with errors that say what to check. No ROS.

One driver per port: the port is opened with pyserial's ``exclusive=True`` (a ``flock`` on the
device, dropped by the kernel when the holder dies), so a second driver, from any graph or ROS
domain, is refused with the port and its holder named (``uwarm_core.host_locks``) instead of
interleaving its frames with the first one's. A port that does not open says why in the rig's
terms: the adapter missing, its udev link dangling, the permissions.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import serial
from uwarm_core.host_locks import holders_text

HINT_ARG = "rs232.port in config/driver.yaml, or --arg rs232_port=PATH at launch"


class PortError(serial.SerialException):
    """A port that did not open, explained (``explain``)."""


class PortBusyError(PortError):
    """The port is held by another process (another driver): refused, not retried."""


def open_port(port: str, baudrate: int) -> serial.Serial:
    """The port at ``baudrate``, non-blocking, held exclusively; a failure explained (``explain``)."""
    try:
        return serial.Serial(port, baudrate, timeout=0, write_timeout=0.2, exclusive=True)
    except serial.SerialException as exc:
        raise explain(port, exc) from exc


def explain(port: str, exc: BaseException) -> PortError:
    """The error of an open of ``port`` that failed, as the operator needs it."""
    if isinstance(exc, PortError):
        return exc
    code = getattr(exc, "errno", None)
    path = Path(port)
    if code in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY):
        return PortBusyError(f"serial port {port} is in use ({holders_text(port)}): one driver per port; stop "
                             "the other driver first")
    if code == errno.ENOENT or (code is None and not os.path.exists(port)):
        if path.is_symlink():
            return PortError(
                f"cannot open serial port {port}: it links to {os.readlink(port)}, which does not exist: the "
                "USB-serial adapter is unplugged, or its udev rule did not run (`ls -l /dev/serial/by-id/`, "
                f"`udevadm info {port}`)")
        return PortError(
            f"cannot open serial port {port}: no such device: is the USB-serial adapter plugged in "
            f"(`ls -l /dev/serial/by-id/`, `dmesg | tail`) and does its udev link exist? ({HINT_ARG})")
    if code in (errno.EACCES, errno.EPERM):
        return PortError(
            f"cannot open serial port {port}: permission denied: `ls -l {port}` shows its group (usually dialout); "
            "add this user to it (`sudo usermod -aG dialout $USER`, then log in again) or set the udev rule's MODE")
    if code in (errno.ENXIO, errno.ENODEV, errno.EIO):
        return PortError(
            f"cannot open serial port {port}: no device behind it ({exc}): the adapter was unplugged or has failed "
            "(`dmesg | tail`)")
    return PortError(f"cannot open serial port {port}: {exc}")
