"""The driver's transports behind one interface (uwarm_driver.transport): the registry, the one
cycle signature, the EDS's PDO mapping, and a driver_node that never asks which transport it has."""

from __future__ import annotations

import ast
import inspect
import uuid
from pathlib import Path

import can
import pytest
from support import make_test_plant, wait_until
from uwarm_core.catalog import ARM, CONTINUOUS_TORQUE_NM, COUNTS_PER_REV, PEAK_TORQUE_NM
from uwarm_core.config import ConfigError
from uwarm_driver.canopen_config import CanopenConfig, CanopenError
from uwarm_driver.canopen_drive import CanopenTransport
from uwarm_driver.serial_link import SerialLink
from uwarm_driver.transport import DriveLimits, Transport
from uwarm_virtual.can_drives import VirtualCanArm
from uwarm_virtual.inprocess import INJECT_FAULT, VirtualCanopenTransport

from uwarm_driver import transport, units

ROOT = Path(__file__).resolve().parents[1]
LIMITS = DriveLimits(0.05, CONTINUOUS_TORQUE_NM, PEAK_TORQUE_NM)


def test_the_registry_finds_the_builtins_and_the_virtual_package_by_its_entry_point():
    found = transport.available()
    assert found["canopen"].endswith(":CanopenTransport") and found["rs232"].endswith(":SerialLink")
    assert transport.transport_class("virtual_canopen") is VirtualCanopenTransport  # declared by uwarm_virtual
    for name in found:
        cls = transport.transport_class(name)
        assert issubclass(cls, Transport) and cls.name == name


def test_an_unknown_transport_is_refused_naming_the_key_and_the_choices():
    with pytest.raises(ConfigError, match=r"'transport' = 'ethercat' is invalid.*'canopen'.*'rs232'"):
        transport.make_transport({"transport": "ethercat"}, LIMITS)


def test_every_transport_has_the_one_cycle_signature():
    want = inspect.signature(Transport.cycle).parameters
    for name in transport.available():
        got = inspect.signature(transport.transport_class(name).cycle).parameters
        assert list(got) == list(want), (name, list(got))


def test_transports_are_built_from_the_drivers_params_with_their_checks():
    link = transport.make_transport({"transport": "rs232", "rs232.port": "/nonexistent/tty", "rs232.baudrate": 19200},
                                    LIMITS)
    assert isinstance(link, SerialLink) and link.cfg.baudrate == 19200 and link.mode == "rs232"
    with pytest.raises(ConfigError, match=r"'rs232.baudrate' = 50 is invalid; allowed: an integer in \[1200, 115200\]"):
        transport.make_transport({"transport": "rs232", "rs232.baudrate": 50}, LIMITS)
    can_t = transport.make_transport({"transport": "canopen", "canopen.mode": "tq", "canopen.interface": "virtual"},
                                     LIMITS)
    assert isinstance(can_t, CanopenTransport) and can_t.mode == "tq" and can_t.cfg.max_torque_nm == PEAK_TORQUE_NM
    with pytest.raises(ConfigError, match=r"canopen\.mode"):
        transport.make_transport({"transport": "canopen", "canopen.mode": "csp"}, LIMITS)


def test_driver_node_never_asks_which_transport_it_has():
    """No transport's name, and no transport's internals, in driver_node: it speaks the interface only."""
    source = (ROOT / "src/uwarm_driver/uwarm_driver/driver_node.py").read_text()
    names = set(transport.available())
    literals = {n.value for n in ast.walk(ast.parse(source))
                if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert not literals & names, literals & names
    for internal in ("decoder", "tpdo_time", ".drives", "self.kind", "VirtualCan", "uwarm_virtual."):
        assert internal not in source, internal


def test_the_catalog_is_what_the_drives_units_use():
    assert units.COUNTS_PER_REV == COUNTS_PER_REV == 16384
    assert [a.model for a in ARM] == ["FHA-14C-100", "FHA-11C-100"]
    assert all(a.encoder_counts_per_rev == COUNTS_PER_REV for a in ARM)  # one resolution: one conversion
    assert CONTINUOUS_TORQUE_NM == (6.8, 4.2) and PEAK_TORQUE_NM == (28.0, 11.0)


def _eds_without_velocity(tmp_path: Path) -> str:
    """The package's EDS with TPDO2 mapping one object, not two: velocity actual (0x606C) unmapped."""
    head, tail = (ROOT / "src/uwarm_driver/config/fha_c.eds").read_text().split("[1A01sub0]", 1)
    path = tmp_path / "partial.eds"
    path.write_text(head + "[1A01sub0]" + tail.replace("DefaultValue=2", "DefaultValue=1", 1))
    return str(path)


def _pair(eds: str | None = None) -> tuple[VirtualCanArm, CanopenTransport]:
    channel = "uwarm-" + uuid.uuid4().hex
    arm = VirtualCanArm(make_test_plant(), 0.05, (1, 2), CONTINUOUS_TORQUE_NM,
                        bus=can.Bus(interface="virtual", channel=channel)).start()
    cfg = CanopenConfig(node_ids=(1, 2), rated_torque_nm=CONTINUOUS_TORQUE_NM, max_torque_nm=PEAK_TORQUE_NM,
                        channel=channel, heartbeat_ms=50, heartbeat_timeout=0.2, **({"eds": eds} if eds else {}))
    return arm, CanopenTransport(cfg, bus=can.Bus(interface="virtual", channel=channel))


@pytest.mark.wallclock  # a CANopen master and its virtual drives in this process: SDO answers within canopen's 0.3 s
def test_the_pdo_mapping_is_the_eds_s_and_a_mapping_without_an_object_is_refused(tmp_path):
    """A transport is a context manager as well: ``with`` starts it and closes it (the drives disabled,
    NMT PRE-OPERATIONAL); a start that is refused releases the bus before its error goes on."""
    arm, t = _pair()
    try:
        with t:
            for d in t.drives:  # what the EDS lays out, as the drive now holds it (read back over SDO)
                d.node.tpdo.read()
                assert [[hex(v.index) for v in d.node.tpdo[n]] for n in (1, 2)] == [["0x6041", "0x6077"],
                                                                                     ["0x6064", "0x606c"]]
            k = arm.syncs
            t.cycle([3.4, -2.1], enable=True)
            assert wait_until(lambda: arm.syncs > k, 2.0)
            t.await_feedback(0.5)
            assert t.has_feedback
            assert [r.state for r in t.readings()] == ["OPERATION ENABLED"] * 2
            t.cycle([3.4, -2.1], enable=False)  # not enabled: the drives hold nothing
            assert wait_until(lambda: arm.held_torque() == [0.0, 0.0], 2.0)
        assert t.network.bus is None  # closed
        assert wait_until(lambda: all(d.node.nmt.state == "PRE-OPERATIONAL" for d in arm.drives), 2.0)
    finally:
        arm.stop()
    arm, t = _pair(_eds_without_velocity(tmp_path))
    try:
        with pytest.raises(CanopenError, match=r"lacks TPDO object\(s\) \['0x606C'\]"), t:
            pytest.fail("a refused start runs no body")
        assert t.network.bus is None  # released
    finally:
        arm.stop()


@pytest.mark.wallclock  # a CANopen master and its virtual drives in this process: SDO answers within canopen's 0.3 s
def test_the_in_process_virtual_transport_offers_its_fault_and_clears_up():
    params = {"transport": "virtual_canopen", "canopen.heartbeat_timeout_s": 0.35}
    t = transport.make_transport(params, LIMITS)
    assert isinstance(t, VirtualCanopenTransport) and t.cfg.interface == "virtual"
    events: list[str] = []
    t.arm.on_event = lambda level, text: events.append(text)
    try:
        t.start()
        t.cycle([0.0, 0.0], enable=True)
        t.await_feedback(0.5)
        ok, text = t.services()[INJECT_FAULT]()
        assert ok and "EMCY 0x2310" in text
        assert wait_until(lambda: any(e.kind == "fault" and e.source == "joint2" for e in t.poll()), 2.0)
    finally:
        t.close()
    assert not t.arm.plant_clock._thread.is_alive()  # the virtual drives' clock stopped with the transport
