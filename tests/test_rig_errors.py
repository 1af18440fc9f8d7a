"""One driver per port, and rig errors that say what to check (no ROS): the RS232 port opened
exclusively and a second opener refused naming the port and its holder (another process, as a second
driver would be); the virtual hardware's claim on its endpoint; a missing serial adapter, a dangling
udev link, no permission; a missing CAN interface, one that is down, a kernel without SocketCAN."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import uuid

import pytest
import serial
from uwarm_core.host_locks import ResourceBusyError
from uwarm_driver.canbus import CanBusError, open_bus, socketcan_problem
from uwarm_driver.serial_link import SerialConfig, SerialLink
from uwarm_driver.serial_port import PortBusyError, explain
from uwarm_virtual.virtual_hw_node import claim_endpoint

from uwarm_driver import canbus

RATED = (6.8, 4.2)
HOLDER = """
import sys, serial
port = serial.Serial(sys.argv[1], 9600, exclusive=True)
print("held", flush=True)
sys.stdin.read()
"""


@pytest.fixture()
def pty_link(tmp_path):
    """A pty's slave behind a link, as the virtual box (or a udev rule) makes it."""
    master, slave = os.openpty()
    link = tmp_path / "ttyBOX"
    link.symlink_to(os.ttyname(slave))
    yield link
    os.close(master)
    os.close(slave)


def test_a_second_driver_on_the_port_is_refused_naming_the_port_and_its_holder(pty_link):
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(pty_link), "-r", "__node:=driver_node"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        second = SerialLink(SerialConfig(str(pty_link), RATED))
        with pytest.raises(PortBusyError, match=rf"serial port {pty_link} is in use \(held by pid {holder.pid} "
                                                r"\(driver_node\)\): one driver per port"):
            second.start()
        assert not second.connected
    finally:
        holder.stdin.close()
        holder.wait(timeout=10)
    # The holder gone (the kernel drops its lock): the port is free for the next driver.
    link = SerialLink(SerialConfig(str(pty_link), RATED))
    link.start()
    assert link.connected
    with pytest.raises(PortBusyError, match=rf"held by pid {os.getpid()}"):  # and now it is ours alone
        SerialLink(SerialConfig(str(pty_link), RATED)).start()
    link.close()


def test_the_virtual_hardware_claims_its_endpoint_on_this_host(tmp_path):
    link = str(tmp_path / "d7" / "ttyRIG")
    claim = claim_endpoint("rs232", link, "")
    with pytest.raises(ResourceBusyError, match=rf"the virtual RS232 box's link {link} is in use: .* held by pid "
                                                rf"{os.getpid()}"):
        claim_endpoint("rs232", link, "")
    key = f"uwarm-test:{uuid.uuid4().hex}"  # a key of this test's own (the lock is in this user's runtime dir)
    bus = claim_endpoint("canopen", "", key)
    with pytest.raises(ResourceBusyError, match=f"the virtual CAN bus '{key}' is in use"):
        claim_endpoint("canopen", "", key)
    other = claim_endpoint("canopen", "", key + "-other")  # another graph's key: its own
    claim.release()
    for c in (bus, other):
        c.release()
        c.lock.unlink()  # the test's keys' lock files (a graph's stay: unlinking a lock file races its next taker)
    claim_endpoint("rs232", link, "").release()  # released: the next graph takes it


def test_a_missing_serial_adapter_names_the_port_and_what_to_check(tmp_path):
    """At start-up a missing port is a fault (retried with backoff: the adapter, or HIL's box, may come),
    and it says what to look at; a dangling udev link says where it points."""
    missing = tmp_path / "uwarm-box"
    link = SerialLink(SerialConfig(str(missing), RATED))
    link.start()
    (fault,) = [e for e in link.poll() if e.kind == "fault"]
    assert fault.source == "serial" and fault.text.startswith(f"cannot open serial port {missing}: no such device")
    assert "adapter plugged in" in fault.text and "/dev/serial/by-id/" in fault.text and "rs232_port" in fault.text
    missing.symlink_to(tmp_path / "ttyUSB7")  # the udev link of an adapter since unplugged
    dangling = explain(str(missing), serial.SerialException(errno.ENOENT, "could not open port"))
    assert f"it links to {tmp_path / 'ttyUSB7'}, which does not exist" in str(dangling)
    assert "udevadm info" in str(dangling)
    denied = explain("/dev/ttyUSB0", serial.SerialException(errno.EACCES, "could not open port: Permission denied"))
    assert "permission denied" in str(denied) and "dialout" in str(denied)  # (root here: shown, not provoked)


def test_a_missing_can_interface_names_it_and_what_to_check(tmp_path):
    with pytest.raises(CanBusError, match=r"cannot open CAN bus socketcan 'uwarm-nocan0': no CAN interface "
                                          r"'uwarm-nocan0' on this host \(`ip link` lists"):
        open_bus("socketcan", "uwarm-nocan0")
    # A host whose can0 is there but down, and one with another CAN interface (a sysfs of the test's own).
    for name, kind, flags in (("can1", "280", "0x1003"), ("can0", "280", "0x1002"), ("eth0", "1", "0x1003")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "type").write_text(kind + "\n")
        (tmp_path / name / "flags").write_text(flags + "\n")
    down = socketcan_problem("can0", tmp_path)
    assert down is not None and "CAN interface 'can0' is down" in down and "sudo ip link set up can0" in down
    absent = socketcan_problem("can2", tmp_path)
    assert absent is not None and "no CAN interface 'can2'" in absent and "['can0', 'can1']" in absent
    assert socketcan_problem("can1", tmp_path) is None
    # python-can's own error on a kernel without SocketCAN is a bare errno 97: it gets a cause and a fix.
    bare = canbus.explain("socketcan", "can0", OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol"))
    assert "CAN bus socketcan 'can0'" in str(bare) and "no SocketCAN" in str(bare) and "modprobe can_raw" in str(bare)
