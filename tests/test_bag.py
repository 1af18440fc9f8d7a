"""BagWriter/readers round trip, no ROS processes: CDR from rclpy.serialization, read back by
mcap_ros2 (our read_messages) and by rosbags, field for field; the rosbag2 layout; damage."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from support import assert_same
from uwarm_tools.bag import (
    BagDamageError,
    BagError,
    BagWriter,
    bag_files,
    bag_summary,
    bag_topics,
    iter_raw,
    normalize_qos,
    qos_yaml,
    read_messages,
)

from uwarm_msgs.msg import JointTorqueCommand

ROOT = Path(__file__).resolve().parents[1]
# std_msgs/msg/String's type hash as a live Jazzy graph reports it; rosbags recomputes the hash
# from the stored definition and refuses a mismatch, so this checks the definition text too.
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


pytestmark = pytest.mark.usefixtures("src_msg_prefix")


def sample_messages() -> list[tuple[str, str, Any]]:
    out: list[tuple[str, str, Any]] = []
    for k in range(12):
        js = JointState()
        js.header.stamp.sec, js.header.stamp.nanosec = 100 + k // 20, (k % 20) * 50_000_000
        js.header.frame_id = "base"
        js.name = ["joint1", "joint2"]
        js.position = [0.1 * k, -0.25 * k]
        js.velocity = [1.0 + k, 2.0]
        js.effort = [3.5, -4.0 * k]
        out.append(("/joint_states", "sensor_msgs/msg/JointState", js))
        cmd = JointTorqueCommand()
        cmd.header.stamp = js.header.stamp
        cmd.name = ["joint1", "joint2"]
        cmd.effort = [0.5 * k, -0.5]
        cmd.controller = "adrc"
        cmd.seq = k
        out.append(("/joint_command", "uwarm_msgs/msg/JointTorqueCommand", cmd))
        if k % 3 == 0:
            pose = PoseStamped()
            pose.header.frame_id = "world"
            pose.pose.position.x, pose.pose.orientation.w = float(k), 1.0
            out.append(("/pose", "geometry_msgs/msg/PoseStamped", pose))
            imu = Imu()
            imu.orientation_covariance = [float(i) for i in range(9)]
            imu.linear_acceleration.z = -9.81
            out.append(("/imu", "sensor_msgs/msg/Imu", imu))
            out.append(("/chatter", "std_msgs/msg/String", String(data=f"hello {k} ✓")))
    return out


def write_sample(path: Path, compression: str = "zstd", **kwargs: Any) -> list[tuple[str, str, Any, int]]:
    written = []
    with BagWriter(path, compression=compression, chunk_size=4096, **kwargs) as w:  # small: many chunks
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState", {"reliability": "reliable", "depth": 10})
        w.add_topic("/joint_command", "uwarm_msgs/JointTorqueCommand",
                    [{"reliability": 2, "durability": 2}, {"reliability": "best_effort"}])
        w.add_topic("/pose", "geometry_msgs/msg/PoseStamped", {"durability": "transient_local"})
        w.add_topic("/imu", "sensor_msgs/msg/Imu", None)
        w.add_topic("/chatter", "std_msgs/msg/String", None, type_hash=STRING_HASH)
        t = 1_700_000_000_000_000_000
        for i, (topic, type_name, msg) in enumerate(sample_messages()):
            w.write(topic, serialize_message(msg), t + i * 1_000_000, t + i)
            written.append((topic, type_name, msg, t + i * 1_000_000))
        assert sum(w.counts.values()) == len(written)
    return written


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_mcap_ros2(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run.mcap"
    written = write_sample(path, compression)
    got = list(read_messages(path))
    assert len(got) == len(written)
    for (topic, type_name, msg, log_time), m in zip(written, got, strict=True):
        assert (m.topic, m.type_name, m.log_time_ns) == (topic, type_name, log_time)
        assert_same(msg, m.message, topic)
    times = [m.log_time_ns for m in got]
    assert times == sorted(times)
    only = list(read_messages(path, topics=["/pose"]))
    assert [m.topic for m in only] == ["/pose"] * 4
    raws = list(iter_raw(path, ["/joint_states"]))
    t0 = 1_700_000_000_000_000_000  # write_sample: log = t0 + i ms, publish = t0 + i ns
    assert raws and all(r.publish_time_ns == t0 + (r.log_time_ns - t0) // 1_000_000 for r in raws)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_rosbags(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run" / "run.mcap"
    written = write_sample(path, compression, metadata_yaml=True)
    for source in (path, path.parent):  # the bare file, and the directory via metadata.yaml
        with AnyReader([source]) as reader:
            conns = {c.topic: c for c in reader.connections}
            assert conns["/joint_states"].msgtype == "sensor_msgs/msg/JointState"
            assert conns["/joint_states"].msgcount == 12
            qos = conns["/joint_command"].ext.offered_qos_profiles
            assert [q.reliability.name for q in qos] == ["BEST_EFFORT", "BEST_EFFORT"]
            got = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
        assert len(got) == len(written)
        for (topic, _, msg, log_time), (gtopic, gtime, gmsg) in zip(written, got, strict=True):
            assert (gtopic, gtime) == (topic, log_time)
            assert_same(msg, gmsg, topic)


def test_rosbag2_layout(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_sample(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {s.name for s in summary.schemas.values()} == {
            "sensor_msgs/msg/JointState", "uwarm_msgs/msg/JointTorqueCommand",
            "geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/Imu", "std_msgs/msg/String",
        }
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        channels = {c.topic: c for c in summary.channels.values()}
        meta = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert len(meta) == 1 and set(meta[0].metadata) == {"serialized_metadata"}
    info = yaml.safe_load(meta[0].metadata["serialized_metadata"])
    assert info["version"] == 9 and info["ros_distro"] == "jazzy" and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run.mcap"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {"/joint_states": 12, "/joint_command": 12, "/pose": 4, "/imu": 4, "/chatter": 4}
    assert info["message_count"] == 36
    # Channel QoS: the YAML string rosbag2 writes (v9 names, a sequence of complete profiles).
    assert channels["/joint_states"].metadata["offered_qos_profiles"] == (
        "- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n"
        "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
        "  liveliness: system_default\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
        "  avoid_ros_namespace_conventions: false"
    )
    assert channels["/imu"].metadata["offered_qos_profiles"] == "[]"
    assert channels["/chatter"].metadata["topic_type_hash"] == STRING_HASH
    pose_qos = yaml.safe_load(channels["/pose"].metadata["offered_qos_profiles"])
    assert pose_qos[0]["durability"] == "transient_local"
    summary2 = bag_summary(path)
    assert summary2["profile"] == "ros2" and summary2["topics"]["/pose"]["count"] == 4


def test_qos_normalization() -> None:
    infinite = 9_223_372_036_854_775_807
    q = normalize_qos({"history": 3, "depth": 0, "reliability": "RELIABLE", "durability": 1,
                              "deadline": infinite, "lifespan": {"sec": 1, "nsec": 5},
                              "liveliness": 1, "liveliness_lease_duration": 0.25})
    assert (q["history"], q["reliability"], q["durability"]) == ("unknown", "reliable", "transient_local")
    assert q["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert q["lifespan"] == {"sec": 1, "nsec": 5}
    assert q["liveliness"] == "automatic"
    assert q["liveliness_lease_duration"] == {"sec": 0, "nsec": 250_000_000}
    assert list(q) == ["history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                       "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
    with pytest.raises(BagError, match="unknown QoS keys"):
        normalize_qos({"reliabilty": "reliable"})
    with pytest.raises(BagError, match="reliability"):
        normalize_qos({"reliability": "sometimes"})
    assert qos_yaml([]) == "[]"


def test_writer_misuse(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "x.mcap")
    with pytest.raises(BagError, match="add_topic"):
        w.write("/nope", b"\x00\x01\x00\x00", 1)
    w.add_topic("/a", "std_msgs/msg/String")
    assert w.add_topic("/a", "std_msgs/String") == w.add_topic("/a", "std_msgs/msg/String")
    with pytest.raises(BagError, match="already added"):
        w.add_topic("/a", "std_msgs/msg/Header")
    with pytest.raises(BagError, match="compression"):
        BagWriter(tmp_path / "y.mcap", compression="gzip")
    w.close()
    w.close()  # idempotent
    with pytest.raises(BagError, match="closed"):
        w.write("/a", serialize_message(String(data="late")), 2)
    assert list(read_messages(tmp_path / "x.mcap")) == []


def test_type_without_definition(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with BagWriter(path) as w:
        w.add_topic("/mystery", "ghost_msgs/msg/Ghost")
        w.add_topic("/chatter", "std_msgs/msg/String")
        w.write("/mystery", b"\x00\x01\x00\x00\x01\x00\x00\x00", 1)
        w.write("/chatter", serialize_message(String(data="hi")), 2)
    assert bag_summary(path)["topics"]["/mystery"]["schema_encoding"] == ""
    assert [m.message.data for m in read_messages(path, ["/chatter"])] == ["hi"]
    with pytest.raises(BagError, match=r"cannot decode /mystery \(ghost_msgs/msg/Ghost\)"):
        list(read_messages(path))
    with AnyReader([path]) as reader:  # rosbags still opens it (no definition = format NONE)
        assert {c.topic for c in reader.connections} == {"/mystery", "/chatter"}


def test_fastrtps_padded_serialization_decodes(tmp_path: Path) -> None:
    """rclpy's serialize_message (rmw_fastrtps) sizes the buffer by its estimate: a JointState with
    empty float64[] gains up to 8 stray bytes. mcap_ros2 ignores them; DDS-received data is exact."""
    js = JointState(name=["joint1"], position=[1.0])
    data = serialize_message(js)
    path = tmp_path / "x.mcap"
    with BagWriter(path) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.write("/joint_states", data, 5)
    (m,) = read_messages(path)
    assert_same(js, m.message)


def test_truncated_file_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    written = write_sample(path)
    blob = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for keep in (len(blob) // 2, len(blob) - 5, len(blob) - 40):
        cut.write_bytes(blob[:keep])
        got: list[Any] = []
        with pytest.raises(BagError, match=r"truncated.*byte offset \d+") as info:
            got.extend(read_messages(cut))
        assert str(cut) in str(info.value)
        assert len(got) <= len(written)  # what came before the damage was still read
    cut.write_bytes(blob[:3])  # killed before the first flush: a prefix of the magic
    with pytest.raises(BagDamageError, match="inside the MCAP magic"):
        list(read_messages(cut))
    cut.write_bytes(b"PK\x03\x04 not a bag at all")
    with pytest.raises(BagError, match="not an MCAP file"):
        list(read_messages(cut))
    with pytest.raises(BagError, match="no such file"):
        list(read_messages(tmp_path / "absent.mcap"))


def test_corrupt_chunk_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    write_sample(path, compression="none")
    with open(path, "rb") as f:
        first_chunk = make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset
    blob = bytearray(path.read_bytes())
    blob[first_chunk + 9 + 8 * 3 + 4 + 4 + 8 + 40] ^= 0xFF  # a byte inside the chunk's records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(blob))
    with pytest.raises(BagError, match=rf"corrupt Chunk record at byte offset {first_chunk}"):
        list(read_messages(bad))


def test_recover_reads_up_to_truncation(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    written = write_sample(path)
    blob = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: len(blob) // 2])
    before: list[Any] = []
    with pytest.raises(BagDamageError) as info:
        before.extend(read_messages(cut))
    damage: list[BagDamageError] = []
    got = list(read_messages(cut, recover=True, damage=damage))
    assert [d.offset for d in damage] == [info.value.offset] and damage[0].kind == "truncated"
    assert len(got) == len(before) > 0
    for (topic, _, msg, log_time), m in zip(written, got, strict=False):  # the prefix, field for field
        assert (m.topic, m.log_time_ns) == (topic, log_time)
        assert_same(msg, m.message, topic)


def test_recover_skips_a_corrupt_chunk(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    written = write_sample(path, compression="none")
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    second = chunks[1]
    blob = bytearray(path.read_bytes())
    blob[second.chunk_start_offset + 9 + 8 * 3 + 4 + 4 + 8 + 40] ^= 0xFF  # inside the chunk: CRC fails
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(blob))
    damage: list[BagDamageError] = []
    got = list(iter_raw(bad, recover=True, damage=damage))
    assert [(d.kind, d.offset) for d in damage] == [("corrupt", second.chunk_start_offset)]
    assert "CRC" in damage[0].detail
    all_times = [t for *_, t in written]
    lost = {t for t in all_times if second.message_start_time <= t <= second.message_end_time}
    assert [r.log_time_ns for r in got] == [t for t in all_times if t not in lost]  # the rest is read


def test_flushed_data_survives_without_close(tmp_path: Path) -> None:
    """What a kill -9 leaves: the file as it is after flush(), with no summary or footer."""
    path = tmp_path / "open.mcap"
    w = BagWriter(path, chunk_size=1 << 30)  # never closes a chunk by size: only flush() does
    w.add_topic("/chatter", "std_msgs/msg/String")
    for k in range(5):
        w.write("/chatter", serialize_message(String(data=f"m{k}")), k + 1)
    w.flush()
    w.write("/chatter", serialize_message(String(data="unflushed")), 10)
    snapshot = tmp_path / "snapshot.mcap"
    snapshot.write_bytes(path.read_bytes())
    damage: list[BagDamageError] = []
    assert [m.message.data for m in read_messages(snapshot, recover=True, damage=damage)] == \
        [f"m{k}" for k in range(5)]
    assert len(damage) == 1 and damage[0].kind == "truncated"
    w.close()
    assert [m.message.data for m in read_messages(path)][-1] == "unflushed"


def test_split_by_size(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run).mkdir()
    (run / "metadata.yaml").write_text("stale: true\n")
    w = BagWriter(run / "run.mcap", compression="none", chunk_size=2048, metadata_yaml=True,
                  split_size_bytes=8192)
    assert not (run / "metadata.yaml").exists()  # a stale one would describe another run if killed
    w.add_topic("/chatter", "std_msgs/msg/String", {"reliability": "best_effort"})
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    texts = [f"message {k} " + "x" * 200 for k in range(200)]
    for k, text in enumerate(texts):
        w.write("/chatter", serialize_message(String(data=text)), 1_000 + k)
    w.close()
    files = sorted(run.glob("*.mcap"), key=lambda p: int(p.stem.split("_")[1]))
    assert len(files) >= 4 and files[0].name == "run_0.mcap"
    # A file is closed once its data reaches the size; it may exceed it by one chunk plus the
    # summary section (schemas repeated, indexes, the rosbag2 record).
    assert all(8192 <= f.stat().st_size < 8192 + 2048 + 8192 for f in files[:-1])
    info = yaml.safe_load((run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f.name for f in files]
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 200
    for f in files:  # each file on its own: both topics, the QoS, its own rosbag2 record
        s = bag_summary(f)
        assert set(s["topics"]) == {"/chatter", "/joint_states"}
        assert "best_effort" in s["topics"]["/chatter"]["metadata"]["offered_qos_profiles"]
        assert s["rosbag2"]["relative_file_paths"][-1] == f.name
    assert bag_files(run) == files
    assert [m.message.data for m in read_messages(run)] == texts
    assert bag_topics(run)["/chatter"].count == 200
    with AnyReader([run]) as reader:
        assert [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()] == texts
    (run / "metadata.yaml").unlink()  # a killed recorder's directory: files in index order
    assert bag_files(run) == files


def test_split_by_duration_and_errors(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "d.mcap", split_duration_ns=1_000_000_000)
    w.add_topic("/chatter", "std_msgs/msg/String")
    for k in range(25):  # 0 .. 2.4 s of log time
        w.write("/chatter", serialize_message(String(data=str(k))), k * 100_000_000)
    w.close()
    assert [p.name for p in w.files] == ["d_0.mcap", "d_1.mcap", "d_2.mcap"]
    assert [bag_summary(p)["topics"]["/chatter"]["count"] for p in w.files] == [10, 10, 5]
    with pytest.raises(BagError, match=">= 0"):
        BagWriter(tmp_path / "e.mcap", split_size_bytes=-1)
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"no \.mcap files"):
        bag_files(tmp_path / "empty_dir")
    with pytest.raises(BagError, match="no such file"):
        bag_files(tmp_path / "nothing")


def _index_memory(path: Path, flushes: int, **kwargs: Any) -> float:
    """Bytes the writer still holds after ``flushes`` flushed chunks of two 20 Hz topics (tracemalloc)."""
    import tracemalloc

    from sensor_msgs.msg import JointState

    data = serialize_message(JointState(name=["a", "b"], position=[1.0, 2.0]))
    w = BagWriter(path, **kwargs)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState", None)
    w.add_topic("/joint_command", "sensor_msgs/msg/JointState", None)
    tracemalloc.start()
    try:
        base = tracemalloc.take_snapshot()
        for k in range(flushes):  # one flush per 0.5 s of log time, as the recorder's default
            for j in range(10):
                t = (k * 10 + j) * 50_000_000
                w.write("/joint_states", data, t)
                w.write("/joint_command", data, t)
            w.flush(fsync=False)
        grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(base, "filename"))
    finally:
        tracemalloc.stop()
        w.close()
    return float(grown)


def test_split_files_bound_the_writers_index_memory(tmp_path: Path) -> None:
    """An unsplit file keeps one chunk index per flush until it is closed; a split frees them.

    The reason the rig profile splits a pool session (config/recorder.yaml has the figures)."""
    unsplit = _index_memory(tmp_path / "a" / "run.mcap", 2000)
    split = _index_memory(tmp_path / "b" / "run.mcap", 2000, split_duration_ns=60_000_000_000)  # 120 flushes a file
    assert unsplit > 400_000, f"expected the chunk indexes to add up, got {unsplit:.0f} B over 2000 chunks"
    assert split < unsplit / 5, f"split writer holds {split:.0f} B, unsplit {unsplit:.0f} B"
    assert len(list((tmp_path / "b").glob("run_*.mcap"))) == 17
