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
"""

from __future__ import annotations

import contextlib
import hashlib
import ipaddress
import socket

import can

UDP_MULTICAST = "udp_multicast"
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


def open_bus(interface: str, channel: str, bitrate: int | None = None) -> can.BusABC:
    """The python-can bus for ``interface``/``channel`` (udp_multicast: see the module doc)."""
    if interface != UDP_MULTICAST:
        return can.Bus(interface=interface, channel=channel, **({"bitrate": bitrate} if bitrate else {}))
    if _is_address(channel):  # python-can's own meaning: a group, its default port and hop limit
        return can.Bus(interface=interface, channel=channel)
    group, port = udp_multicast_endpoint(channel)
    bus = can.Bus(interface=interface, channel=group, port=port, hop_limit=0)
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)  # python-can 4.6's socket
    if sock is not None:
        with contextlib.suppress(OSError):  # kernels before 4.20: the derived port alone keeps runs apart
            sock.setsockopt(socket.IPPROTO_IPV6, IPV6_MULTICAST_ALL, 0)
    return bus
