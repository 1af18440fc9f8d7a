"""RS232 framing core: round trip, CRC variant, resync, lost/dup/reordered, the 9600 bps budget, fuzz."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "uwarm_driver"))

from uwarm_driver.rs232 import (
    Command,
    Feedback,
    JointFeedback,
    JointStatus,
    Status,
    StreamDecoder,
    decode_command,
    decode_feedback,
    decode_status,
    encode_command,
    encode_feedback,
    encode_status,
)

from uwarm_driver import rs232


def _crc16_ccitt_false_bitwise(data: bytes) -> int:
    """Independent reference: the textbook MSB-first shift register (poly 0x1021, init 0xFFFF)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def _fb(k: int = 0) -> Feedback:
    return Feedback((JointFeedback(123456 + k, -1500, 250), JointFeedback(-9000 - k, 16384, -1000)), enabled=True)


STATUS = Status((JointStatus(0x0627, 0), JointStatus(0x0608, 0x2310)))


def _stream(n: int, seq0: int = 0) -> tuple[list[bytes], list[Feedback]]:
    fbs = [_fb(k) for k in range(n)]
    return [encode_feedback(f, seq0 + k) for k, f in enumerate(fbs)], fbs


def _accounted(dec: StreamDecoder) -> bool:
    s = dec.stats
    return s.bytes_in == s.frame_bytes + s.discarded_bytes + dec.pending


def test_crc_is_ccitt_false():
    assert rs232.crc16(b"123456789") == 0x29B1  # CRC catalogue check value, CRC-16/IBM-3740 (CCITT-FALSE)
    rnd = random.Random(1)
    for _ in range(200):
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(0, 40)))
        assert rs232.crc16(data) == _crc16_ccitt_false_bitwise(data)


def test_round_trip_both_types():
    cmd = Command((-1000, 732), enable=True, quick_stop=False)
    frame = encode_command(cmd, 7)
    dec = StreamDecoder(expect=(rs232.TYPE_COMMAND,))
    (got,) = dec.feed(frame)
    assert got.seq == 7 and decode_command(got.payload) == cmd
    dec = StreamDecoder()
    (got,) = dec.feed(encode_feedback(_fb(), 255))
    assert got.seq == 255 and decode_feedback(got.payload) == _fb()
    assert _accounted(dec)


def test_the_status_frame_follows_a_feedback_frame_in_the_one_sequence():
    """Statuswords and error codes in a frame of their own, after a feedback frame, the box's sequence counting both;
    the feedback frame's fault flag says a drive is faulted before its status is in. A host that expects only
    feedback frames refuses a status frame (its type), as any frame it does not take."""
    assert STATUS.fault and not Status((JointStatus(0x0627), JointStatus(0x0627))).fault
    faulted = Feedback(_fb().joints, enabled=False, fault=True)
    data = encode_feedback(faulted, 9) + encode_status(STATUS, 10) + encode_feedback(_fb(1), 11)
    dec = StreamDecoder(expect=(rs232.TYPE_FEEDBACK, rs232.TYPE_STATUS))
    got = dec.feed(data)
    assert [(f.type, f.seq) for f in got] == [(rs232.TYPE_FEEDBACK, 9), (rs232.TYPE_STATUS, 10),
                                              (rs232.TYPE_FEEDBACK, 11)]
    assert decode_feedback(got[0].payload) == faulted and got[0].payload[0] & rs232.FB_FAULT
    assert decode_status(got[1].payload) == STATUS and dec.stats.lost == 0 and _accounted(dec)
    only = StreamDecoder()
    assert [f.seq for f in only.feed(data)] == [9, 11] and only.stats.unknown_type == 1


def test_the_hold_flags_round_trip_each_on_a_bit_of_its_own():
    """The release (torque off: leave a hold) command flag and the holding feedback flag, bit 3 each, beside
    the others; a command with none of enable, quick stop, release changes nothing at the box (rs232.py)."""
    cmd_flags = (rs232.CMD_ENABLE, rs232.CMD_QUICK_STOP, rs232.CMD_FAULT_RESET, rs232.CMD_RELEASE,
                 rs232.CMD_STATUS_REQUEST)
    fb_flags = (rs232.FB_ENABLED, rs232.FB_CAN_OK, rs232.FB_WATCHDOG, rs232.FB_HOLDING, rs232.FB_FAULT)
    for flags in (cmd_flags, fb_flags):
        assert sorted(flags) == [1, 2, 4, 8, 16]
    dec = StreamDecoder(expect=(rs232.TYPE_COMMAND,))
    for k, cmd in enumerate([Command((0, 0), release=True), Command((0, 0), quick_stop=True, fault_reset=True),
                             Command((0, 0), status_request=True), Command((5, -5), enable=True)]):
        (got,) = dec.feed(encode_command(cmd, k))
        assert decode_command(got.payload) == cmd
        assert got.payload[0] == (rs232.CMD_RELEASE, rs232.CMD_QUICK_STOP | rs232.CMD_FAULT_RESET,
                                  rs232.CMD_STATUS_REQUEST, rs232.CMD_ENABLE)[k]
    held = Feedback(_fb().joints, can_ok=True, holding=True)
    payload = encode_feedback(held, 0)[rs232.HEADER_SIZE:-rs232.CRC_SIZE]
    assert payload[0] == rs232.FB_CAN_OK | rs232.FB_HOLDING and decode_feedback(payload) == held
    assert len(payload) == rs232.PAYLOAD_SIZE[rs232.TYPE_FEEDBACK]  # no new bytes: the 9600 bps budget stands


def test_byte_by_byte_and_split_reads():
    frames, fbs = _stream(20)
    data = b"".join(frames)
    dec = StreamDecoder()
    got = [f for b in data for f in dec.feed(bytes([b]))]
    assert [decode_feedback(f.payload) for f in got] == fbs
    assert dec.stats.discarded_bytes == 0 and dec.stats.bad_frames == 0


def test_resync_after_garbage_and_truncated_frame():
    frames, fbs = _stream(4)
    garbage = bytes([0x00, 0xA5, 0x5A, 0xFF, 0x13, 0xA5]) + bytes(range(40))
    # frame 1 cut short: its tail is missing, frame 2 follows directly
    data = garbage + frames[0] + frames[1][:10] + frames[2] + b"\xa5" + frames[3]
    dec = StreamDecoder()
    got = dec.feed(data)
    assert [decode_feedback(f.payload) for f in got] == [fbs[0], fbs[2], fbs[3]]
    assert dec.stats.lost == 1  # seq 1 never arrived whole
    assert dec.stats.garbage_runs >= 2 and dec.stats.bad_frames >= 1
    assert _accounted(dec)


def test_corrupted_byte_is_counted_and_next_frame_survives():
    frames, fbs = _stream(3)
    bad = bytearray(frames[1])
    bad[12] ^= 0x40
    dec = StreamDecoder()
    got = dec.feed(frames[0] + bytes(bad) + frames[2])
    assert [decode_feedback(f.payload) for f in got] == [fbs[0], fbs[2]]
    assert dec.stats.crc_errors == 1 and dec.stats.lost == 1


def test_lost_duplicate_reordered_detection():
    frames, _ = _stream(8)
    order = [0, 1, 1, 3, 2, 4, 7, 7, 5]
    dec = StreamDecoder()
    got = [f.seq for i in order for f in dec.feed(frames[i])]
    assert got == [0, 1, 3, 4, 7]  # never goes back in time
    s = dec.stats
    assert (s.duplicates, s.reordered, s.lost) == (2, 2, 1 + 2)  # gaps: 2 (1->3), 5 and 6 (4->7)
    # wrap-around of the 8-bit counter is in order, not reordering
    dec = StreamDecoder()
    wrapped, _ = _stream(4, seq0=254)
    assert [f.seq for w in wrapped for f in dec.feed(w)] == [254, 255, 0, 1]
    assert dec.stats.reordered == 0 and dec.stats.lost == 0


def test_wrong_length_for_type_and_unexpected_type_refused():
    frames, _ = _stream(1)
    dec = StreamDecoder()
    assert dec.feed(rs232.encode_frame(rs232.TYPE_FEEDBACK, 0, b"\x00" * 3)) == []
    assert dec.feed(encode_command(Command((0, 0)), 1)) == []  # a host does not accept commands
    assert dec.stats.length_errors == 1 and dec.stats.unknown_type == 1
    assert len(dec.feed(frames[0])) == 1


def test_a_box_speaking_another_version_of_the_format_is_named_not_taken_for_line_noise():
    """The feedback frame was 32 B (statuswords in it) before the status frame: a box still sending those is
    refused frame by frame for its length, and after three in a row with nothing accepted the decoder says
    so, with both lengths; one odd length (noise) says nothing, and a good frame ends the run."""
    old = [rs232.encode_frame(rs232.TYPE_FEEDBACK, k, bytes(25)) for k in range(3)]
    dec = StreamDecoder(expect=(rs232.TYPE_FEEDBACK, rs232.TYPE_STATUS))
    assert dec.feed(old[0] + old[1]) == [] and rs232.protocol_mismatch(dec.stats) is None
    assert dec.feed(old[2]) == []
    said = rs232.protocol_mismatch(dec.stats)
    assert said is not None and "type 0x81 with a 25-byte payload" in said and "protocol has 17" in said
    assert len(dec.feed(encode_feedback(_fb(), 3))) == 1 and rs232.protocol_mismatch(dec.stats) is None


def test_9600_bps_budget_at_20_hz_has_margin():
    b = rs232.cycle_budget(9600, 20.0)
    assert b.bytes_per_cycle == pytest.approx(48.0)  # 9600 / 10 bit per byte / 20 Hz
    # the frames actually produced, not only the declared sizes: a cycle's feedback and, at most, a status
    assert len(encode_command(Command((1000, -1000), enable=True), 0)) == b.command_bytes == 12
    assert len(encode_feedback(_fb(), 0)) == rs232.FEEDBACK_FRAME_BYTES == 24
    assert len(encode_status(STATUS, 0)) == rs232.STATUS_FRAME_BYTES == 15
    assert b.feedback_bytes == 24 + 15
    # margin: at most 85 % of the line per direction, so a retransmit-free link has slack for jitter
    assert b.command_use <= 0.85 and b.feedback_use <= 0.85
    # the answer (command and feedback frames) fits the driver's wait, so a state goes out in its own cycle
    assert rs232.answer_time(9600) == pytest.approx(0.0375)
    # doubling the rate would not fit: the check is not vacuous
    assert rs232.cycle_budget(9600, 40.0).feedback_use > 1.0


# ---- fuzz: >= 100k random and mutated inputs, no exception, every bad frame counted ------------

FUZZ = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def test_fuzz_random_bytes_never_raise_and_account_for_every_byte():
    inputs = [0]

    @FUZZ
    @given(st.binary(min_size=0, max_size=2048), st.integers(1, 64), st.integers(0, 2**32 - 1))
    def run(blob: bytes, chunk: int, seed: int) -> None:
        rnd = random.Random(seed)
        for _ in range(100):  # 400 examples x 100 inputs: hypothesis's blob, then random ones
            data = bytearray(blob if inputs[0] % 100 == 0 else rnd.randbytes(rnd.randrange(1, 300)))
            # sync pairs sprinkled in, with plausible length/type bytes, so header and CRC paths run
            for _ in range(len(data) // 16):
                i = rnd.randrange(len(data) + 1)
                data[i:i] = rs232.SYNC + bytes([rnd.choice((17, 8, 5, rnd.randrange(256))),
                                                rnd.choice((0x81, 0x82, 0x01, 0x55))])
            dec = StreamDecoder(expect=(rs232.TYPE_FEEDBACK, rs232.TYPE_STATUS))  # the host's
            for i in range(0, len(data), chunk):
                dec.feed(bytes(data[i:i + chunk]))
            inputs[0] += 1
            assert _accounted(dec)
            assert dec.pending < rs232.HEADER_SIZE + rs232.MAX_PAYLOAD + rs232.CRC_SIZE

    run()
    assert inputs[0] >= 40_000, inputs[0]


def test_fuzz_mutated_streams_every_bad_frame_counted():
    inputs = [0]
    frames, fbs = _stream(3)

    @FUZZ
    @given(st.integers(0, 2**32 - 1))
    def run(seed: int) -> None:
        rnd = random.Random(seed)
        for _ in range(250):  # 400 examples x 250 mutated streams = 100k inputs
            # mutate the middle frame only: flip bits in 1..3 bytes, or drop/insert a byte
            bad = bytearray(frames[1])
            kind = rnd.randrange(3)
            if kind == 0:
                for i in rnd.sample(range(len(bad)), rnd.randint(1, 3)):
                    bad[i] ^= rnd.randrange(1, 256)
            elif kind == 1:
                del bad[rnd.randrange(len(bad))]
            else:
                bad.insert(rnd.randrange(len(bad) + 1), rnd.randrange(256))
            dec = StreamDecoder()
            got = dec.feed(frames[0] + bytes(bad) + frames[2])
            inputs[0] += 1
            s = dec.stats
            good = [decode_feedback(f.payload) for f in got]
            assert good[0] == fbs[0] and good[-1] == fbs[2]
            if bytes(bad) != frames[1] and len(got) == 2:
                # the mutated frame was refused: it shows in the counters, and as a gap in seq
                assert s.bad_frames + s.garbage_runs >= 1 and s.lost == 1
            assert _accounted(dec)

    run()
    assert inputs[0] >= 100_000, inputs[0]
