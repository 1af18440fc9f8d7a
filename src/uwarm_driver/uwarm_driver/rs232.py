"""The RS232 link to the arm's electronics box (paper Sect. 6.2: 9600 bps): framing, no I/O.

The paper does not give the box's frame format, so this is ours, documented here and in
docs/pool.md. Every frame, both directions::

    offset  size  field
    0       2     sync      0xA5 0x5A
    2       1     length    payload length N (0..MAX_PAYLOAD)
    3       1     type      TYPE_COMMAND (host -> box) or TYPE_FEEDBACK (box -> host)
    4       1     seq       sequence number, +1 per frame and direction, mod 256
    5       N     payload   little-endian, layout by type (below)
    5+N     2     crc       CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection,
                            xorout 0), big-endian, over bytes 2 .. 5+N-1 (length..payload)

The CRC is ``binascii.crc_hqx(data, 0xFFFF)`` from the standard library (check value
0x29B1 for b"123456789", the CRC catalogue's CRC-16/IBM-3740 a.k.a. CCITT-FALSE): it
detects every error burst up to 16 bits, so any single corrupted byte.

Payloads (units are the drives' own: counts, per-mille of rated torque, see units.py):

- command (5 bytes): flags u8 (bit0 enable: drives may apply torque; bit1 quick stop: the
  drives hold the arm where it is; bit2 fault reset: the box resets faulted drives; bit3
  release: torque off, the drives leave a hold; bit4 status request: the box sends a status
  frame with its answer), then target torque per joint, i16 per-mille of rated torque.
- feedback (17 bytes), the answer to every command frame: flags u8 (bit0 drives enabled, bit1
  CAN ok, bit2 box watchdog tripped, bit3 holding: the drives hold the arm, a quick stop, the
  host's or the box watchdog's; bit4 fault: a drive is in FAULT or has an error code), then per
  joint: position i32 counts (14-bit output encoder, multi-turn), velocity i16 counts/s (60 r/min
  = 16384 counts/s fits with 2x headroom), torque i16 per-mille.
- status (8 bytes), per joint: statusword u16 (CiA 402 0x6041), error code u16 (CiA 402 0x603F /
  EMCY). The box sends it right after a feedback frame when a statusword or error code changed,
  when the command asked for it (a host starting up), and when its last status is
  ``STATUS_PERIOD_S`` old. It is the detail; what safety needs (enabled, holding, fault,
  watchdog) is in every feedback frame's flags.

A hold lasts until a frame asks to leave it: enable (driving again: an arming takes over) or
release (torque off). A frame with none of enable, quick stop and release keeps a hold under way
(and withdraws enable from drives that were driving): a driver starting up sends such frames
until the box's first answer (a feedback frame and its status) says whether its drives hold
(uwarm_driver.adoption).

Budget at 9600 bps 8N1 (10 bit times per byte): 960 B/s, 48 B per 50 ms cycle and
direction. Command frame 7 + 5 = 12 B (25 %), feedback frame 7 + 17 = 24 B (50 %), plus a
status frame 7 + 8 = 15 B at most every cycle (81 % with it) and at least every 0.5 s:
``cycle_budget`` computes it and the tests check it. The feedback frame is kept that short so the
box's answer (both frames: 12.5 + 25.0 = 37.5 ms at 9600 bps) comes inside the driver's wait
(uwarm_driver.cycle_timing) and the loop keeps one period of delay; with the statuswords in it
(32 B, 45.8 ms) it did not, and every state went out a cycle late (docs/decisions.md).
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field

from .cia402 import in_fault

SYNC = b"\xa5\x5a"
HEADER_SIZE = 5  # sync(2) + length + type + seq
CRC_SIZE = 2
OVERHEAD = HEADER_SIZE + CRC_SIZE
MAX_PAYLOAD = 64  # larger length bytes are corrupt by definition: resync at once

TYPE_COMMAND = 0x01
TYPE_FEEDBACK = 0x81
TYPE_STATUS = 0x82
STATUS_PERIOD_S = 0.5  # the longest a status frame waits when nothing changed: the host's detail is fresh

N_JOINTS = 2
_COMMAND = struct.Struct("<B" + "h" * N_JOINTS)
_JOINT_FEEDBACK = struct.Struct("<ihh")
_FEEDBACK_FLAGS = struct.Struct("<B")
_JOINT_STATUS = struct.Struct("<HH")
PAYLOAD_SIZE = {TYPE_COMMAND: _COMMAND.size,
                TYPE_FEEDBACK: _FEEDBACK_FLAGS.size + N_JOINTS * _JOINT_FEEDBACK.size,
                TYPE_STATUS: N_JOINTS * _JOINT_STATUS.size}

CMD_ENABLE = 0x01
CMD_QUICK_STOP = 0x02
CMD_FAULT_RESET = 0x04
CMD_RELEASE = 0x08
CMD_STATUS_REQUEST = 0x10
FB_ENABLED = 0x01
FB_CAN_OK = 0x02
FB_WATCHDOG = 0x04
FB_HOLDING = 0x08
FB_FAULT = 0x10


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF), the frame checksum."""
    return binascii.crc_hqx(data, 0xFFFF)


@dataclass(frozen=True)
class Command:
    torque_permille: tuple[int, ...]
    enable: bool = False
    quick_stop: bool = False
    fault_reset: bool = False
    release: bool = False  # torque off: the drives leave a hold (without it, a frame keeps one)
    status_request: bool = False  # the box answers with a status frame too


@dataclass(frozen=True)
class JointFeedback:
    position_counts: int
    velocity_counts_s: int
    torque_permille: int


@dataclass(frozen=True)
class Feedback:
    joints: tuple[JointFeedback, ...]
    enabled: bool = False
    can_ok: bool = True
    watchdog: bool = False
    holding: bool = False  # the box's drives hold the arm (a quick stop)
    fault: bool = False    # a drive is in FAULT or has an error code (which: the status frame)


@dataclass(frozen=True)
class JointStatus:
    statusword: int
    error_code: int = 0


@dataclass(frozen=True)
class Status:
    joints: tuple[JointStatus, ...]

    @property
    def fault(self) -> bool:
        """What a feedback frame's fault flag says of this status: a drive with an error code or in FAULT."""
        return any(j.error_code or in_fault(j.statusword) for j in self.joints)


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes


def encode_frame(frame_type: int, seq: int, payload: bytes) -> bytes:
    if not 0 <= len(payload) <= MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes; at most {MAX_PAYLOAD}")
    body = bytes((len(payload), frame_type & 0xFF, seq & 0xFF)) + payload
    return SYNC + body + crc16(body).to_bytes(2, "big")


def _clamp_i16(x: int) -> int:
    return max(-32768, min(32767, int(x)))


def encode_command(cmd: Command, seq: int) -> bytes:
    if len(cmd.torque_permille) != N_JOINTS:
        raise ValueError(f"command needs {N_JOINTS} torques, got {len(cmd.torque_permille)}")
    flags = (CMD_ENABLE if cmd.enable else 0) | (CMD_QUICK_STOP if cmd.quick_stop else 0) \
        | (CMD_FAULT_RESET if cmd.fault_reset else 0) | (CMD_RELEASE if cmd.release else 0) \
        | (CMD_STATUS_REQUEST if cmd.status_request else 0)
    return encode_frame(TYPE_COMMAND, seq, _COMMAND.pack(flags, *(_clamp_i16(t) for t in cmd.torque_permille)))


def decode_command(payload: bytes) -> Command:
    flags, *tau = _COMMAND.unpack(payload)
    return Command(tuple(tau), enable=bool(flags & CMD_ENABLE), quick_stop=bool(flags & CMD_QUICK_STOP),
                   fault_reset=bool(flags & CMD_FAULT_RESET), release=bool(flags & CMD_RELEASE),
                   status_request=bool(flags & CMD_STATUS_REQUEST))


def encode_feedback(fb: Feedback, seq: int) -> bytes:
    if len(fb.joints) != N_JOINTS:
        raise ValueError(f"feedback needs {N_JOINTS} joints, got {len(fb.joints)}")
    flags = (FB_ENABLED if fb.enabled else 0) | (FB_CAN_OK if fb.can_ok else 0) | (FB_WATCHDOG if fb.watchdog else 0) \
        | (FB_HOLDING if fb.holding else 0) | (FB_FAULT if fb.fault else 0)
    body = _FEEDBACK_FLAGS.pack(flags) + b"".join(
        _JOINT_FEEDBACK.pack(max(-2**31, min(2**31 - 1, j.position_counts)), _clamp_i16(j.velocity_counts_s),
                             _clamp_i16(j.torque_permille))
        for j in fb.joints)
    return encode_frame(TYPE_FEEDBACK, seq, body)


def decode_feedback(payload: bytes) -> Feedback:
    (flags,) = _FEEDBACK_FLAGS.unpack_from(payload)
    joints = tuple(JointFeedback(*_JOINT_FEEDBACK.unpack_from(payload, _FEEDBACK_FLAGS.size + i * _JOINT_FEEDBACK.size))
                   for i in range(N_JOINTS))
    return Feedback(joints, enabled=bool(flags & FB_ENABLED), can_ok=bool(flags & FB_CAN_OK),
                    watchdog=bool(flags & FB_WATCHDOG), holding=bool(flags & FB_HOLDING), fault=bool(flags & FB_FAULT))


def encode_status(status: Status, seq: int) -> bytes:
    if len(status.joints) != N_JOINTS:
        raise ValueError(f"status needs {N_JOINTS} joints, got {len(status.joints)}")
    return encode_frame(TYPE_STATUS, seq, b"".join(_JOINT_STATUS.pack(j.statusword & 0xFFFF, j.error_code & 0xFFFF)
                                                   for j in status.joints))


def decode_status(payload: bytes) -> Status:
    return Status(tuple(JointStatus(*_JOINT_STATUS.unpack_from(payload, i * _JOINT_STATUS.size))
                        for i in range(N_JOINTS)))


@dataclass
class DecoderStats:
    """What the decoder saw. Every byte fed ends up in exactly one of: an accepted frame
    (``frame_bytes``), ``discarded_bytes``, or the decoder's pending buffer."""

    bytes_in: int = 0
    frames_ok: int = 0          # CRC-good frames delivered in order (or after a gap)
    frame_bytes: int = 0        # bytes of every CRC-good frame, delivered or dropped as dup/old
    discarded_bytes: int = 0    # bytes skipped while hunting for a sync
    garbage_runs: int = 0       # separate runs of skipped bytes (one per resync)
    crc_errors: int = 0
    length_errors: int = 0      # length byte above MAX_PAYLOAD or wrong for the frame type
    unknown_type: int = 0
    lost: int = 0               # frames missing from the sequence (gaps)
    duplicates: int = 0         # same seq as the last accepted frame: dropped
    reordered: int = 0          # seq behind the last accepted one: dropped (stale)
    last_bad_length: tuple[int, int] | None = None  # (type, length byte) of the last length error
    same_bad_length: int = 0    # length errors in a row with that (type, length), no frame accepted between

    @property
    def bad_frames(self) -> int:
        return self.crc_errors + self.length_errors + self.unknown_type


PROTOCOL_MISMATCH_AFTER = 3  # the same wrong length this many times in a row, nothing accepted: not line noise


def protocol_mismatch(stats: DecoderStats) -> str | None:
    """What a run of frames refused for one and the same wrong length says, or None: a box and a driver
    built for different versions of this format (the feedback frame was 32 B before the status frame)."""
    if stats.same_bad_length < PROTOCOL_MISMATCH_AFTER or stats.last_bad_length is None:
        return None
    ftype, length = stats.last_bad_length
    ours = PAYLOAD_SIZE.get(ftype)
    return (f"{stats.same_bad_length} frames in a row of type 0x{ftype:02X} with a {length}-byte payload, where this "
            f"driver's protocol has {ours}: box firmware and driver from different versions of uwarm_driver/rs232.py")


@dataclass
class StreamDecoder:
    """Bytes in, frames out; resynchronizes after garbage, never raises on input.

    ``expect`` lists the frame types this end accepts (a host: feedback and status), so a
    frame whose length does not match its type is refused before its CRC is even checked.
    Sequence tracking: a seq one ahead of the last accepted is in order; further ahead
    means frames were lost (accepted, gap counted); equal is a duplicate and older (up to
    half the seq space behind) is reordered: both dropped, so the consumer never goes back
    in time.
    """

    expect: tuple[int, ...] = (TYPE_FEEDBACK,)
    stats: DecoderStats = field(default_factory=DecoderStats)
    _buf: bytearray = field(default_factory=bytearray)
    _last_seq: int | None = None
    _in_garbage: bool = False

    @property
    def pending(self) -> int:
        return len(self._buf)

    def reset_sequence(self) -> None:
        """After a reconnect the peer may restart its counter: do not count that as loss."""
        self._last_seq = None

    def _discard(self, n: int) -> None:
        if n <= 0:
            return
        del self._buf[:n]
        self.stats.discarded_bytes += n
        if not self._in_garbage:
            self.stats.garbage_runs += 1
            self._in_garbage = True

    def feed(self, data: bytes | bytearray) -> list[Frame]:
        self.stats.bytes_in += len(data)
        self._buf += data
        out: list[Frame] = []
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                # keep a trailing first sync byte: its partner may come in the next read
                keep = 1 if buf and buf[-1] == SYNC[0] else 0
                self._discard(len(buf) - keep)
                return out
            self._discard(start)
            if len(buf) < HEADER_SIZE:
                return out
            length, ftype = buf[2], buf[3]
            if ftype not in self.expect:
                self.stats.unknown_type += 1
                self._discard(1)
                continue
            if length > MAX_PAYLOAD or length != PAYLOAD_SIZE.get(ftype, length):
                self.stats.length_errors += 1
                same = self.stats.last_bad_length == (ftype, length)
                self.stats.same_bad_length = self.stats.same_bad_length + 1 if same else 1
                self.stats.last_bad_length = (ftype, length)
                self._discard(1)
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                return out
            body = bytes(buf[2:HEADER_SIZE + length])
            if crc16(body) != int.from_bytes(buf[HEADER_SIZE + length:total], "big"):
                self.stats.crc_errors += 1
                self._discard(1)  # only the sync byte: a real frame may start inside this one
                continue
            seq = buf[4]
            del buf[:total]
            self._in_garbage = False
            self.stats.frame_bytes += total
            frame = Frame(ftype, seq, body[3:])
            self.stats.same_bad_length = 0
            if self._accept_seq(seq):
                self.stats.frames_ok += 1
                out.append(frame)

    def _accept_seq(self, seq: int) -> bool:
        if self._last_seq is None:
            self._last_seq = seq
            return True
        diff = (seq - self._last_seq) & 0xFF
        if diff == 0:
            self.stats.duplicates += 1
            return False
        if diff >= 128:
            self.stats.reordered += 1
            return False
        self.stats.lost += diff - 1
        self._last_seq = seq
        return True


COMMAND_FRAME_BYTES = OVERHEAD + PAYLOAD_SIZE[TYPE_COMMAND]    # 12
FEEDBACK_FRAME_BYTES = OVERHEAD + PAYLOAD_SIZE[TYPE_FEEDBACK]  # 24
STATUS_FRAME_BYTES = OVERHEAD + PAYLOAD_SIZE[TYPE_STATUS]      # 15


def bits_per_byte(data_bits: int = 8, parity: bool = False, stop_bits: int = 1) -> int:
    """Bit times one byte takes on an asynchronous serial line: start bit + data + parity + stop (8N1: 10)."""
    return 1 + data_bits + (1 if parity else 0) + stop_bits


def line_bytes_per_second(baud: int, data_bits: int = 8, parity: bool = False, stop_bits: int = 1) -> float:
    """Payload bytes per second of an asynchronous serial line (start bit + data + parity + stop)."""
    return baud / bits_per_byte(data_bits, parity, stop_bits)


def wire_time(n_bytes: int, baud: int) -> float:
    """Seconds ``n_bytes`` take on the line at ``baud``, 8N1, back to back: from the first start bit to
    the last stop bit (a 12-byte command frame at 9600 bps: 12.5 ms; a 24-byte feedback frame: 25.0 ms)."""
    return n_bytes * bits_per_byte() / baud


def answer_time(baud: int) -> float:
    """Seconds from writing a command frame to the box's answer being in, when the box answers at once:
    both frames' wire time (37.5 ms at 9600 bps, 9.4 ms at 38400). A status frame comes after the feedback
    frame and does not delay it."""
    return wire_time(COMMAND_FRAME_BYTES, baud) + wire_time(FEEDBACK_FRAME_BYTES, baud)


@dataclass(frozen=True)
class Budget:
    bytes_per_cycle: float      # what the line carries per control period, one direction
    command_bytes: int
    feedback_bytes: int         # box to host in a cycle with a status frame, the most it sends

    @property
    def command_use(self) -> float:
        return self.command_bytes / self.bytes_per_cycle

    @property
    def feedback_use(self) -> float:
        return self.feedback_bytes / self.bytes_per_cycle


def cycle_budget(baud: int = 9600, rate_hz: float = 20.0) -> Budget:
    """One control cycle's traffic per direction against what the line can carry (8N1)."""
    return Budget(line_bytes_per_second(baud) / rate_hz, COMMAND_FRAME_BYTES, FEEDBACK_FRAME_BYTES + STATUS_FRAME_BYTES)
