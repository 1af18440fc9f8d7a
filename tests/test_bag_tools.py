"""`uwarm bag info` and `uwarm bag recover`: on a bag recorded by a real lockstep graph, on a bag
left by a recorder killed with SIGKILL mid-run, on good bags cut at chosen byte offsets, and on
bad input. The results are read back by the mcap package's own reader and by rosbags."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from support import assert_same, short_scenario_workspace, start_recorder, stop, wait_for_subscribers
from uwarm_tools.bag import BagDamageError, BagWriter, iter_raw
from uwarm_tools.bag.info import bag_info, format_qos, format_rate
from uwarm_tools.bag.reader import chunk_compressions
from uwarm_tools.bag.recover import default_output, recover_bag
from uwarm_tools.bag.writer import open_mcap_writer
from uwarm_tools.cli import main as uwarm

ROOT = Path(__file__).resolve().parents[1]


def mcap_messages(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    """(topic, log, publish, sequence, data) of every message, by the mcap package's reader; the
    summary must be there (the reader's index path)."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None, path
        return [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, ch, m in reader.iter_messages()]


def ours(path: Path) -> list[tuple[str, int, int, bytes]]:
    """(topic, log, publish, data) by our reader in recover mode: what a damaged bag holds."""
    return [(r.topic, r.log_time_ns, r.publish_time_ns, r.data) for r in iter_raw(path, recover=True)]


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = uwarm(["bag", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


# --------------------------------------------------------------------------- a real graph


@pytest.mark.timeout(300)
def test_info_on_a_bag_recorded_by_the_lockstep_graph(
        ros_workspace: Path, domain: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Counts equal what mcap's reader and ours read; rates are (count - 1) / duration; QoS as offered."""
    root = short_scenario_workspace(tmp_path, "bagtools", 3.0)
    run_dir = tmp_path / "bags" / "bt"
    # The launcher returns when sim_node ends the scenario and the recorder has closed the bag.
    out = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--engage",
                          "--arg", "scenario=bagtools", "--arg", "run=bt", "--arg", f"run_dir={run_dir}"],
                         capture_output=True, text=True, timeout=280, env={**os.environ, "UWARM_ROOT": str(root)})
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]

    info = bag_info(run_dir)
    assert not info.damaged and info.metadata_yaml is True
    assert [f.path.name for f in info.files] == ["bt.mcap"] and info.files[0].summarised
    assert info.ros_distro == "jazzy"
    assert info.files[0].compression and set(info.files[0].compression) == {"zstd"}  # config/recorder.yaml
    read = ours(run_dir)
    counts = Counter(t for t, *_ in read)
    # Every channel's count is the messages read on it; a channel the recorder opened may have none
    # (/parameter_events when every node declared its parameters before the recorder's reader matched).
    assert set(counts) <= set(info.topics)
    assert {t: i.count for t, i in info.topics.items()} == {t: counts.get(t, 0) for t in info.topics}
    assert Counter(t for t, *_ in mcap_messages(run_dir / "bt.mcap")) == counts
    times = [log for _, log, *_ in read]
    assert (info.start_ns, info.end_ns, info.message_count) == (min(times), max(times), len(read))
    steps = round(3.0 / 0.05) + 1
    assert counts["/joint_states"] >= steps and counts["/joint_command"] >= steps - 1
    for topic, n in counts.items():
        assert info.rate_hz(topic) == pytest.approx((n - 1) / (info.duration_ns * 1e-9), rel=1e-12)
    # Plausible: the recorder's clock is sim time, so the bag spans the scenario's 3 s (its clock
    # may trail the sim's last /clock by a period or two), in which the sim publishes a state each
    # 0.05 s period (more when it resends one to a slow controller): at least 20 Hz over the bag.
    assert 2_900_000_000 <= info.duration_ns <= 3_000_000_000
    assert info.rate_hz("/joint_states") >= 20.0

    code, text, err = run_cli(capsys, "info", str(run_dir))
    assert code == 0, err
    assert "Files:             bt.mcap" in text and "Storage id:        mcap" in text
    assert "State:             complete (summary and index)" in text
    seconds, frac = divmod(info.duration_ns, 10**9)
    assert f"Duration:          {seconds}.{frac:09d}s" in text
    assert f"({info.start_ns} ns)" in text and f"({info.end_ns} ns)" in text
    assert f"Messages:          {len(read)}" in text
    lines = text.splitlines()
    with open(run_dir / "bt.mcap", "rb") as fh:
        channels = {c.topic: c for c in make_reader(fh).get_summary().channels.values()}
    for topic, n in counts.items():
        at = next(i for i, line in enumerate(lines) if f"Topic: {topic} |" in line)
        assert f"| Count: {n} | Rate: {format_rate(info.rate_hz(topic))} Hz | Serialization Format: cdr" in lines[at]
        offered = yaml.safe_load(channels[topic].metadata["offered_qos_profiles"])  # what the recorder wrote
        assert offered, topic
        qos_lines = [line.split(": ", 1)[1] for line in lines[at + 1:at + 1 + len(offered)]]
        assert qos_lines == [format_qos(p) for p in offered], topic
    # The nodes publish with uwarm_ros.rosutil.PUBLISH_QOS; discovery reports no history, and
    # DDS's infinite deadline / lifespan / lease mean none, so they are not shown.
    js = lines[next(i for i, line in enumerate(lines) if "Topic: /joint_states |" in line) + 1]
    assert js.strip() == "QoS: reliable, transient_local, history unknown, liveliness automatic", js


# --------------------------------------------------------------------------- kill -9


def test_recover_after_the_recorder_is_killed(
        tmp_path: Path, domain: int, ros: tuple[Any, Any], capsys: pytest.CaptureFixture[str]) -> None:
    """A real recorder, SIGKILLed while messages still flow: mcap's reader refuses its file;
    after `uwarm bag recover` mcap's reader and rosbags read every message our reader saw, and
    the report gives those counts."""
    from uwarm_ros.rosutil import PUBLISH_QOS

    node, executor = ros
    run_dir = tmp_path / "killed"
    pub_js = node.create_publisher(JointState, "/joint_states", PUBLISH_QOS)
    pub_s = node.create_publisher(String, "/chatter", PUBLISH_QOS)
    proc = start_recorder(domain, f"output_dir:={run_dir}", "topics:=[/joint_states,/chatter]",
                          "flush_period_s:=0.1")
    sent: list[tuple[JointState, String]] = []
    try:
        wait_for_subscribers(executor, [pub_js, pub_s], proc)
        bag = run_dir / "killed.mcap"
        k = 0
        while True:  # 100 Hz until the recorder has flushed 30 of each to disk, then kill at once
            js = JointState(name=["joint1", "joint2"], position=[0.01 * k, -0.02 * k], velocity=[1.0, 2.0],
                            effort=[0.5, -0.5])
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(k * 10_000_000, 1_000_000_000)
            msg = String(data=f"chatter {k}")
            pub_js.publish(js)
            pub_s.publish(msg)
            sent.append((js, msg))
            k += 1
            if k % 10 == 0 and bag.is_file():
                seen = Counter(t for t, *_ in ours(bag))
                if min(seen["/joint_states"], seen["/chatter"]) >= 30:
                    break
            assert k < 3000 and proc.poll() is None, "the recorder never flushed 30 messages"
            time.sleep(0.01)  # pacing the publisher, not waiting for anything
        proc.send_signal(signal.SIGKILL)
    finally:
        code, out = stop(proc)
    assert code == -signal.SIGKILL, out
    assert not (run_dir / "metadata.yaml").exists()
    with open(bag, "rb") as fh, pytest.raises(McapError):  # RecordLengthLimitExceeded, today's failure
        list(make_reader(fh).iter_messages())
    damage: list[BagDamageError] = []
    before = list(iter_raw(bag, recover=True, damage=damage))
    assert damage and damage[0].kind == "truncated"
    expected = Counter(r.topic for r in before)
    digest = hashlib.sha256(bag.read_bytes()).hexdigest()

    code, text, err = run_cli(capsys, "info", str(run_dir))
    assert code == 1, err
    assert "damaged, no summary: read by a scan" in text and "no metadata.yaml" in text
    assert f"Count: {expected['/chatter']} |" in text

    code, text, err = run_cli(capsys, "recover", str(run_dir))
    assert code == 0, err
    out_dir = tmp_path / "killed-recovered"
    assert hashlib.sha256(bag.read_bytes()).hexdigest() == digest  # the input is never written
    assert f"Messages recovered: {sum(expected.values())}" in text
    for topic, n in expected.items():
        assert f"  {topic}: {n}\n" in text
    assert f"damage: {damage[0].detail}" in text

    got = mcap_messages(out_dir / "killed.mcap")
    assert [(t, log, pub, data) for t, log, pub, _seq, data in got] == \
        [(r.topic, r.log_time_ns, r.publish_time_ns, r.data) for r in before]
    with AnyReader([out_dir]) as reader:  # rosbags, through the repaired metadata.yaml
        assert {c.topic: c.msgcount for c in reader.connections} == dict(expected)
        decoded: dict[str, list[Any]] = {"/joint_states": [], "/chatter": []}
        for conn, _t, raw in reader.messages():
            decoded[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    # Field for field what was published, from the first message on (transient local: none missed).
    for i, (js, _) in enumerate(sent[:expected["/joint_states"]]):
        assert_same(js, decoded["/joint_states"][i], f"/joint_states[{i}]")
    assert [d.data for d in decoded["/chatter"]] == [m.data for _, m in sent[:expected["/chatter"]]]


# --------------------------------------------------------------------------- cut at chosen offsets


def _source_bag(path: Path, compression: str = "zstd") -> list[tuple[str, int, int, int, bytes]]:
    """A bag in the recorder's writer configuration, many small chunks, with an attachment and a
    metadata record in the middle of the data; its messages (strictly increasing log times)."""
    with open(path, "wb") as fh:
        w = open_mcap_writer(fh, compression, chunk_size=1500)
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        chans = {t: w.register_channel(t, "cdr", sid, {"offered_qos_profiles": "[]", "topic_type_hash": ""})
                 for t in ("/a", "/b")}
        written = []
        for k in range(300):
            topic = "/a" if k % 3 else "/b"
            data = serialize_message(String(data=f"message {k} " + "x" * (k % 17)))
            w.add_message(chans[topic], 1_000 + 10 * k, data, 5 + 10 * k, k)
            written.append((topic, 1_000 + 10 * k, 5 + 10 * k, k, data))
            if k == 100:
                w.add_attachment(7, 8, "notes.txt", "text/plain", b"an attachment")
                w.add_metadata("run", {"operator": "test"})
        w.finish()
    return written


def test_a_bag_cut_at_any_offset_recovers_every_message_before_the_cut(tmp_path: Path) -> None:
    good = tmp_path / "good.mcap"
    written = _source_bag(good)
    data = good.read_bytes()
    with open(good, "rb") as fh:
        summary = make_reader(fh).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 10
    summary_start = max(c.chunk_start_offset + c.chunk_length for c in chunks) + 64  # inside the summary section
    attachment, meta = summary.attachment_indexes[0], summary.metadata_indexes[0]
    cuts = {"in the magic": 5, "inside the header": 8 + 9 + 3, "inside chunk 3": chunks[3].chunk_start_offset + 40,
            "between chunks": chunks[6].chunk_start_offset, "inside the last chunk": chunks[-1].chunk_start_offset + 9,
            "inside the summary": summary_start, "in the closing magic": len(data) - 3}
    for where, cut in cuts.items():
        src = tmp_path / f"cut-{cut}.mcap"
        src.write_bytes(data[:cut])
        # Independently of our reader: the messages of the chunks that end before the cut.
        whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        last_time = max((c.message_end_time for c in whole), default=-1)
        before = [m for m in written if m[1] <= last_time]
        assert len(ours(src)) == len(before), where
        result = recover_bag(src)
        assert result.output == tmp_path / f"cut-{cut}-recovered.mcap"
        assert mcap_messages(result.output) == before, where
        assert {t: n for t, n in result.counts.items() if n} == dict(Counter(m[0] for m in before)), where
        assert result.message_count == len(before), where
        if where == "inside chunk 3":
            assert result.files[0].tail_lost == 40  # the cut chunk, from its first byte
        if where == "between chunks":
            assert result.files[0].tail_lost == 0
        with AnyReader([result.output]) as reader:
            assert sum(1 for _ in reader.messages()) == len(before), where
        with open(result.output, "rb") as fh:
            reader = make_reader(fh)
            attachments = list(reader.iter_attachments())
            metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        # What came whole before the cut is kept.
        kept = cut >= attachment.offset + attachment.length
        assert [(a.name, a.data) for a in attachments] == ([("notes.txt", b"an attachment")] if kept else []), where
        assert metadata.get("run") == ({"operator": "test"} if cut >= meta.offset + meta.length else None), where
        assert "rosbag2" in metadata  # the source had none: the recovered bag is described
        assert set(chunk_compressions(result.output)) == ({"zstd"} if before else set()), where


def test_a_corrupt_chunk_is_skipped_and_counted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.mcap"
    written = _source_bag(good, compression="lz4")
    with open(good, "rb") as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    bad = bytearray(good.read_bytes())
    hit = chunks[4]
    mid = hit.chunk_start_offset + hit.chunk_length - 20  # in the compressed records: the CRC fails
    bad[mid:mid + 8] = b"\xff" * 8
    src = tmp_path / "bad.mcap"
    src.write_bytes(bytes(bad))
    lost = {m[1] for m in written if hit.message_start_time <= m[1] <= hit.message_end_time}
    code, text, err = run_cli(capsys, "recover", str(src), "--out", str(tmp_path / "fixed.mcap"))
    assert code == 0, err
    got = mcap_messages(tmp_path / "fixed.mcap")
    assert got == [m for m in written if m[1] not in lost]
    assert f"{hit.chunk_length} bytes of corrupt records skipped" in text
    assert set(chunk_compressions(tmp_path / "fixed.mcap")) == {"lz4"}  # the source's compression kept


def test_a_split_bag_killed_in_its_last_file(tmp_path: Path) -> None:
    """Split files, the last one never closed: the recovered directory is one rosbag2 bag."""
    run = tmp_path / "split"
    w = BagWriter(run / "split.mcap", chunk_size=1024, metadata_yaml=True, split_size_bytes=4000)
    w.add_topic("/chatter", "std_msgs/msg/String", {"reliability": "best_effort"})
    for k in range(410):  # the last 10 never flushed: lost with the process
        w.write("/chatter", serialize_message(String(data=f"hello {k}")), 10**9 + k * 10**7)
        if k % 20 == 19:
            w.flush()
    assert len(w.files) >= 3
    w._file.fh.close()  # the process dies: the last file is never finished, no metadata.yaml is written
    assert not (run / "metadata.yaml").exists()
    expected = ours(run)
    assert len(expected) == 400
    result = recover_bag(run)
    assert result.output == default_output(run) == tmp_path / "split-recovered"
    assert [f.output.name for f in result.files] == [p.name for p in w.files]
    assert [bool(f.damage) for f in result.files] == [False] * (len(w.files) - 1) + [True]
    with Rosbag2Reader(result.output) as reader:
        assert reader.message_count == len(expected)
        assert [raw for _, _, raw in reader.messages()] == [d for *_, d in expected]
    info = bag_info(result.output)
    assert not info.damaged and info.message_count == len(expected) and len(info.files) == len(w.files)


# --------------------------------------------------------------------------- bad input


def test_bad_input_is_refused_and_the_input_never_overwritten(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for action in ("info", "recover"):
        code, _, err = run_cli(capsys, action, str(tmp_path / "nope"))
        assert code == 2 and "no such file or bag directory" in err, err
        (tmp_path / "notes.txt").write_text("not a bag\n")
        code, _, err = run_cli(capsys, action, str(tmp_path / "notes.txt"))
        assert code == 2 and "not an MCAP file" in err, err
        (tmp_path / "empty").mkdir(exist_ok=True)
        code, _, err = run_cli(capsys, action, str(tmp_path / "empty"))
        assert code == 2 and "no .mcap files" in err, err
    assert not (tmp_path / "notes-recovered.mcap").exists() and not (tmp_path / "empty-recovered").exists()

    src = tmp_path / "run.mcap"
    _source_bag(src)
    src.write_bytes(src.read_bytes()[:3000])
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    code, text, err = run_cli(capsys, "recover", str(src))
    assert code == 0, err
    assert "would read both; recover the directory instead" in text  # two bags in one directory now
    first = (tmp_path / "run-recovered.mcap").read_bytes()
    code, _, err = run_cli(capsys, "recover", str(src))  # the output exists now
    assert code == 2 and "already exists" in err and "--force" in err, err
    for out in (src, tmp_path / "." / "run.mcap"):  # never the input, even forced
        code, _, err = run_cli(capsys, "recover", str(src), "--out", str(out), "--force")
        assert code == 2 and "would overwrite" in err, err
    code, _, err = run_cli(capsys, "recover", str(src), "--force")
    assert code == 0, err
    assert (tmp_path / "run-recovered.mcap").read_bytes() == first  # the same bytes again
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest
    with pytest.raises(SystemExit) as exit_:
        run_cli(capsys, "recover", str(src), "--compression", "bz2")
    assert exit_.value.code == 2 and "invalid choice" in capsys.readouterr().err
