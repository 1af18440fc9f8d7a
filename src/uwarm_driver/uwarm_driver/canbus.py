"""Opening the CAN bus, for the driver and the virtual drives alike. No ROS.

Every interface is python-can's, opened with ``can.Bus(interface, channel, bitrate)``, except
that ``udp_multicast`` (python-can's CAN over UDP multicast between processes of one machine:
how the hil profile puts the virtual drives in a process of their own, SocketCAN vcan not
being available here) is kept on this host and private to one run:

- python-can's channel for it is a multicast group address (port and hop limit apart). A
  ``canopen.channel`` that is not an address is a *key*: it names a group in ``ff11::/16``
  (IPv6 interface-local scope, which the kernel never puts on a wire: RFC 4291) and a port,
  both derived from the key, so every process given the same key meets on the same bus and
  two runs with different keys never do. The hop limit is 0 as well.
- Linux delivers a multicast datagram to every socket bound to its port, whatever group that
  socket joined (IPV6_MULTICAST_ALL, default on), so the bus turns that off on its socket:
  two runs whose ports happen to match still never see each other's frames.
- The port sits above the first 110 participants' unicast ports of a Fast DDS domain block
  (7400 + 250 d + 10 + 2 p, d <= 100) and below the ephemeral range (32768), so it never
  shares a port with the graph's own DDS traffic.

A bus that does not open raises ``CanBusError`` naming the interface and channel and what to
check (SocketCAN: the device in ``ip link``, up, the kernel's CAN support; other adapters: plugged
in, their driver), not python-can's bare errno.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import ipaddress
import socket
from pathlib import Path

import can

UDP_MULTICAST = "udp_multicast"
SOCKETCAN = "socketcan"
SYS_NET = Path("/sys/class/net")
IFF_UP = 0x1  # linux/if.h
HINT_ARG = "canopen.interface / canopen.channel in config/driver.yaml, or --arg can_interface=... --arg can_channel=..."


class CanBusError(RuntimeError):
    """The CAN bus did not open; the message names the interface and channel, and what to check."""
IPV6_MULTICAST_ALL = getattr(socket, "IPV6_MULTICAST_ALL", 29)  # linux/in6.h; Python has no name for it


def udp_multicast_endpoint(key: str) -> tuple[str, int]:
    """(group, port) of a private udp_multicast bus on this host for ``key``."""
    h = hashlib.sha256(key.encode()).digest()
    group = "ff11::" + ":".join(f"{int.from_bytes(h[i:i + 2], 'big'):x}" for i in range(0, 8, 2))
    block, slot = h[8] % 101, h[9] % 20            # DDS domain block 0..100, offsets 230..249
    return group, 7400 + 250 * block + 230 + slot


def _is_address(channel: str) -> bool:
    try:
        ipaddress.ip_address(channel)
    except ValueError:
        return False
    return True


def socketcan_problem(channel: str, sys_net: Path = SYS_NET) -> str | None:
    """What is wrong with SocketCAN device ``channel`` before opening it (None: nothing seen)."""
    if not sys_net.is_dir():
        return None  # no sysfs (a container without it): let the open say
    dev = sys_net / channel
    if not dev.exists():
        present = sorted(p.name for p in sys_net.iterdir() if (p / "type").is_file()
                         and (p / "type").read_text().strip() == "280")  # ARPHRD_CAN
        return (f"no CAN interface {channel!r} on this host (`ip link` lists "
                + (f"CAN interfaces {present}" if present else "none") + "): is the CAN adapter plugged in and its "
                "driver loaded (`dmesg | tail`)? Then bring it up (docs/pool.md, SocketCAN bring-up)")
    with contextlib.suppress(OSError, ValueError):
        if not int((dev / "flags").read_text(), 16) & IFF_UP:
            return (f"CAN interface {channel!r} is down: `sudo ip link set {channel} type can bitrate 1000000` "
                    f"and `sudo ip link set up {channel}` (docs/pool.md), then `ip -details link show {channel}`")
    return None


def explain(interface: str, channel: str, exc: BaseException) -> CanBusError:
    where = f"CAN bus {interface} {channel!r}"
    code = getattr(exc, "errno", None)
    if interface == SOCKETCAN and code == errno.EAFNOSUPPORT:
        why = ("this kernel has no SocketCAN (address family AF_CAN not supported): load it "
               "(`sudo modprobe can_raw`), or in a container use the host's network namespace")
    elif interface == SOCKETCAN and code == errno.ENODEV:
        why = f"no such device: check `ip link show {channel}` (the adapter plugged in, its driver loaded)"
    elif interface == SOCKETCAN and code == errno.ENETDOWN:
        why = f"the interface is down: `sudo ip link set up {channel}` (docs/pool.md)"
    elif code in (errno.EACCES, errno.EPERM):
        why = "permission denied: check the adapter device's permissions (its udev rule) or run as its group"
    else:
        why = f"check the adapter is plugged in, its driver loaded and the channel right ({HINT_ARG})"
    return CanBusError(f"cannot open {where}: {exc}: {why}")


def open_bus(interface: str, channel: str, bitrate: int | None = None) -> can.BusABC:
    """The python-can bus for ``interface``/``channel`` (udp_multicast: see the module doc); a bus that
    does not open raises ``CanBusError``, saying what to check."""
    if interface != UDP_MULTICAST:
        if interface == SOCKETCAN and (problem := socketcan_problem(channel)) is not None:
            raise CanBusError(f"cannot open CAN bus {interface} {channel!r}: {problem} ({HINT_ARG})")
        try:
            return can.Bus(interface=interface, channel=channel, **({"bitrate": bitrate} if bitrate else {}))
        except (OSError, can.CanError, ValueError) as exc:
            raise explain(interface, channel, exc) from exc
    if _is_address(channel):  # python-can's own meaning: a group, its default port and hop limit
        return can.Bus(interface=interface, channel=channel)
    group, port = udp_multicast_endpoint(channel)
    bus = can.Bus(interface=interface, channel=group, port=port, hop_limit=0)
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)  # python-can 4.6's socket
    if sock is not None:
        with contextlib.suppress(OSError):  # kernels before 4.20: the derived port alone keeps runs apart
            sock.setsockopt(socket.IPPROTO_IPV6, IPV6_MULTICAST_ALL, 0)
    return bus
