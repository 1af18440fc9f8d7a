"""The report's hand-written CDR fast path (uwarm_tools.bag.cdr) against mcap_ros2's decoder, field for
field, on bytes serialized by rclpy (rmw_fastrtps), one by one and as columns."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from mcap_ros2._dynamic import generate_dynamic
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from support import fill
from uwarm_tools.bag import msgdefs
from uwarm_tools.bag.cdr import compile_codec, compile_decoder

from uwarm_msgs.msg import AdrcState, JointReference, JointTorqueCommand, SimGroundTruth

# The built workspace: rclpy classes and .msg definitions from the same build (install/), so a
# field being added to a .msg in src/ cannot make the two disagree.
pytestmark = [pytest.mark.usefixtures("ros_workspace"), pytest.mark.untimed]  # the install, no graph

FLAT = {
    "sensor_msgs/msg/JointState": JointState,
    "uwarm_msgs/msg/JointReference": JointReference,
    "uwarm_msgs/msg/JointTorqueCommand": JointTorqueCommand,
    "uwarm_msgs/msg/AdrcState": AdrcState,
    "uwarm_msgs/msg/SimGroundTruth": SimGroundTruth,
    "rosgraph_msgs/msg/Clock": Clock,
    "std_msgs/msg/String": String,
    "builtin_interfaces/msg/Duration": Duration,
}


def reference_flat(obj: Any, prefix: str = "") -> dict[str, Any]:
    """mcap_ros2's decoded message in the fast path's flat form."""
    out: dict[str, Any] = {}
    for name in obj.__slots__:
        value = getattr(obj, name)
        slots = set(getattr(value, "__slots__", ()))
        if slots == {"sec", "nanosec"}:
            out[prefix + name] = value.sec * 1_000_000_000 + value.nanosec
        elif slots == {"stamp", "frame_id"}:
            out[f"{prefix}{name}.stamp"] = value.stamp.sec * 1_000_000_000 + value.stamp.nanosec
            out[f"{prefix}{name}.frame_id"] = value.frame_id
        elif isinstance(value, str | int | float | bool):
            out[prefix + name] = value
        else:
            out[prefix + name] = list(value)
    return out


def _randomize(msg: Any, rng: random.Random, k: int) -> Any:
    fill(msg, k)
    for name, ftype in msg.get_fields_and_field_types().items():
        if ftype.startswith("sequence<double"):
            setattr(msg, name, [rng.uniform(-1e3, 1e3) for _ in range(rng.choice([0, 1, 2, 2, 3]))])
        elif name == "name":
            setattr(msg, name, [f"joint{j}" for j in range(rng.choice([1, 2, 2, 3]))])
        elif ftype == "string":
            setattr(msg, name, "é" * rng.randrange(0, 5) + "x" * rng.randrange(0, 9))
    if hasattr(msg, "header"):
        msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randrange(0, 2**31), rng.randrange(0, 10**9)
        msg.header.frame_id = "f" * rng.randrange(0, 7)
    return msg


@pytest.mark.parametrize("type_name", sorted(FLAT))
def test_matches_mcap_ros2(type_name: str) -> None:
    text = msgdefs.full_text(type_name)
    fast = compile_decoder(text)
    assert fast is not None, f"{type_name} should be flat"
    slow = generate_dynamic(type_name, text)[type_name]
    rng = random.Random(type_name)
    for k in range(200):
        msg = _randomize(FLAT[type_name](), rng, k)
        data = serialize_message(msg)
        got = {key: list(v) if isinstance(v, tuple) else v for key, v in fast(data).items()}
        assert got == reference_flat(slow(data)), f"{type_name} #{k}"


@pytest.mark.parametrize("type_name", ["uwarm_msgs/msg/AdrcState", "sensor_msgs/msg/JointState",
                                       "uwarm_msgs/msg/JointTorqueCommand"])
def test_columns_equal_one_by_one(type_name: str) -> None:
    """decode_many takes the uniform-layout shortcut for most rows; odd rows (other joint names,
    other lengths, a longer string) go one by one; either way the values are the same."""
    codec = compile_codec(msgdefs.full_text(type_name))
    assert codec is not None
    datas = []
    for k in range(300):
        msg = fill(FLAT[type_name](), k)
        msg.header.stamp.sec, msg.header.stamp.nanosec = k, 5 * k
        if k % 37 == 5:
            msg.name = ["joint2", "joint1", "joint3"]  # another layout
        if k % 53 == 7 and hasattr(msg, "controller"):
            msg.controller = "a longer controller name"
        datas.append(serialize_message(msg))
    datas[11] = datas[11] + b"\x00" * 8  # a Fast DDS padded buffer: same values, other length
    cols = codec.decode_many(datas)
    rows = [codec.decode(d) for d in datas]
    for key in codec.keys:
        col = cols[key]
        assert len(col) == len(rows), key
        for i, row in enumerate(rows):
            value = col[i]
            expected = row[key]
            if isinstance(value, np.ndarray) or isinstance(expected, tuple):
                assert list(np.atleast_1d(value)) == list(expected), (key, i)
            else:
                assert value == expected, (key, i)
    assert isinstance(cols["header.stamp"], np.ndarray) and cols["header.stamp"][3] == 3_000_000_015


def test_uniform_columns_are_matrices() -> None:
    codec = compile_codec(msgdefs.full_text("sensor_msgs/msg/JointState"))
    assert codec is not None
    datas = []
    for k in range(50):
        js = JointState(name=["joint1", "joint2"], position=[k * 0.1, -k * 0.1], velocity=[1.0, 2.0],
                        effort=[math.pi, -math.e])
        js.header.stamp.sec = k
        datas.append(serialize_message(js))
    cols = codec.decode_many(datas)
    assert cols["position"].shape == (50, 2) and cols["position"][7, 1] == pytest.approx(-0.7)
    assert cols["effort"].dtype == np.float64 and cols["effort"][0, 0] == math.pi
    assert cols["name"][49] == ["joint1", "joint2"]
    assert cols["header.stamp"].tolist() == [k * 1_000_000_000 for k in range(50)]


def test_not_flat_and_bad_bytes() -> None:
    for cls in (PoseStamped, Imu):  # nested types: mcap_ros2's job
        name = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
        assert compile_decoder(msgdefs.full_text(name)) is None
    decode = compile_decoder(msgdefs.full_text("sensor_msgs/msg/JointState"))
    assert decode is not None
    data = serialize_message(JointState(name=["joint1"], position=[1.0]))
    with pytest.raises(ValueError, match=r"overruns|too short"):
        decode(data[:20])
    with pytest.raises(ValueError, match="not plain CDR"):
        decode(b"\x00\x07\x00\x00" + data[4:])  # XCDR2 encapsulation: not what Jazzy's rmw writes
