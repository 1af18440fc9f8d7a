"""A virtual electronics box on a pty pair: the paper's RS232 end of the rig. No ROS.

The box owns the pty master; the driver opens the slave through a stable symlink (as a
udev rule gives a USB adapter), so "cable pulled" is: close master and slave, remove the
link (open fails, the driver backs off); "restored" is: a new pty, the link re-pointed.

Per command frame (rs232 framing of uwarm_driver, imported: the box speaks the driver's
documented format): the torque is what the box holds from then on (if the frame enables the
drives and the joint is not faulted); the frame steps the period it opens on the plant's own
clock (``plant_clock.PlantClock``, as the CAN drives' SYNC does), and a feedback frame goes
back from the state after it, then a status frame (the statuswords and error codes) when one
changed, the command asked for it, or the last went out ``rs232.STATUS_PERIOD_S`` ago. Without
frames the clock steps the plant on with the torque held.

Hold: a frame with the quick-stop flag makes the box quick-stop its drives, which hold the arm
on their own loop (the plant's ``drive_hold``) until a frame asks them to leave it: enable (torque
again) or release (torque off). A frame with none of the three keeps the hold (a driver starting
up looks before it commands: rs232.py), and every feedback frame says whether the drives hold
(``holding``, their statuswords QUICK STOP ACTIVE).
Watchdog (``watchdog_s``): driving or holding, and no valid (CRC-good) command frame for that
long, the box trips by itself: its drives hold the arm for ``hold_s`` (then torque off; a host's
quick-stop frame makes it the host's hold again, with no end of the box's own),
``watchdog`` set in every feedback frame, and enable is ignored until a frame comes without it
(the host has seen the trip and withdrawn enable); the next enable then drives again. A frame
after a silence that long starts a new session: the host's sequence counter is taken afresh (a
restarted driver counts from 0 again).

Wire time (``timing``, link_timing.LinkTiming with a byte time; None: frames at once): the pty hands
the host's bytes over at once, so the box puts them on its own model of the line (``Line``, host to
box) from the instant it reads them, and handles a command frame only when its last byte is through;
its reply goes on the other line from its sampling instant and is written to the pty when its last
byte would be through (a status frame after it, on the same line, when its own last byte is). In
plant time the command's torque acts the command frame's wire time into the period it opens (the
plant's command delay) and the reply's state is the feedback frame's wire time old (the plant
clock's sample lead). ``timings`` keeps each frame's schedule for tests and logs.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from uwarm_core.engagement import DEFAULT_HOLD_TIMEOUT_S
from uwarm_driver.cia402 import statusword_of
from uwarm_sim.plant import Plant

from uwarm_driver import rs232, units

from .link_timing import Line, LinkTiming
from .plant_clock import EventSink, PlantClock, log_event

IDLE_WAIT_S = 0.02  # s: the box's thread looks at its stop flag at least this often
TIMINGS_KEPT = 2000  # frames whose schedule the box keeps (100 s at 20 Hz)


@dataclass(frozen=True)
class FrameTiming:
    """One command frame and its reply, on the box's clock (s): read off the pty, through the wire
    (``arrived``: scheduled), handled (its sample taken), the reply's last byte through (``due``:
    scheduled) and written to the pty (``written``: ``due`` or later)."""

    seq: int
    read: float
    arrived: float
    handled: float
    due: float
    written: float


@dataclass
class _Pending:
    """A command frame on the wire to the box (``at``: its last byte through), or, with ``reply``, the
    box's answer on the wire to the host (``at``: its last byte through)."""

    at: float
    read: float
    frame: rs232.Frame | None = None
    arrived: float = 0.0
    handled: float = 0.0
    reply: bytes = b""
    status: bool = False  # a status frame after the reply: no schedule of its own kept


SW_ENABLED, SW_SWITCHED_ON, SW_FAULT, SW_QUICK_STOP = (
    statusword_of(s) for s in ("OPERATION ENABLED", "SWITCHED ON", "FAULT", "QUICK STOP ACTIVE"))


class VirtualSerialBox:
    """The RS232 box on a pty. Over 200 lines because the pty, the line's timing, the frames and the box's
    own state (enable, hold, watchdog, faults) are one device's, run by its one thread; the frame format is
    uwarm_driver.rs232's."""

    def __init__(self, plant: Plant, period: float, rated_nm: Sequence[float], link: str | Path,
                 hold_until_torque: bool = False, watchdog_s: float = 0.35, on_event: EventSink | None = None,
                 clock: Callable[[], float] = time.monotonic, timing: LinkTiming | None = None,
                 hold_s: float = DEFAULT_HOLD_TIMEOUT_S) -> None:
        self.rs232 = rs232  # the driver's documented frame format, pure
        self.plant = plant
        self.period = period
        self.rated = list(rated_nm)
        self.link = Path(link)
        self.decoder = rs232.StreamDecoder(expect=(rs232.TYPE_COMMAND,))
        self.seq = 0
        self.errors = [0] * len(self.rated)
        self.enabled = False
        self.target = [0] * len(self.rated)  # per-mille, the last frame's
        self.commands = 0
        self.last_command: object = None
        self.last_frame: float | None = None  # steady time of the last valid command frame
        self.watchdog_s = watchdog_s
        self.hold_s = hold_s
        self.drives_hold = False  # the box's drives hold the arm (a quick stop: the host's, or its watchdog's)
        self.hold_end: float | None = None  # the watchdog's hold: torque off then
        self.tripped = False
        self.watchdog_trips = 0
        self.last_trip_age: float | None = None  # s since the last valid frame, at the last trip
        self.reported: tuple[list[float], list[float], list[float]] | None = None  # q, dq, torque of the last reply
        self.status: rs232.Status | None = None  # the last status frame sent
        self.status_at: float | None = None        # plant-clock time it was sent
        self.status_frames = 0
        self.garbage_out = b""  # test hook: bytes to send before the next reply
        self.on_event = on_event or log_event
        self._master: int | None = None
        self._slave: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.timing = timing
        wired = timing is not None and timing.byte_s > 0.0
        self._to_box = Line(timing.byte_s) if wired else None
        self._to_host = Line(timing.byte_s) if wired else None
        self._arriving: deque[_Pending] = deque()  # command frames on the wire, in order
        self._leaving: deque[_Pending] = deque()   # replies on the wire, in order
        self.timings: deque[FrameTiming] = deque(maxlen=TIMINGS_KEPT)
        # HIL: at rest on the stand until torque is first applied (can_drives)
        self.plant_clock = PlantClock(plant, period, self.held_torque, hold_until_torque, self.on_event, clock,
                                      sample_lead_s=timing.sample_lead_s if timing is not None else 0.0,
                                      held=lambda: [self.drives_hold and not e for e in self.errors])
        self.plant_clock.watchdogs.append(self._check_watchdog)
        self.lock = self.plant_clock.lock

    @property
    def holding(self) -> bool:
        return self.plant_clock.holding

    def held_torque(self) -> list[float]:
        """What the box applies now: the last frame's torque, enabled and not faulted, else zero."""
        return [p * r / 1000.0 if self.enabled and not e else 0.0
                for p, r, e in zip(self.target, self.rated, self.errors, strict=True)]

    # ---- the cable ------------------------------------------------------------------------------
    def plug(self) -> None:
        self._clear_wire()
        master, slave = os.openpty()
        tty.setraw(slave)  # binary frames: no echo, no line discipline
        self._master, self._slave = master, slave
        self.link.parent.mkdir(mode=0o700, parents=True, exist_ok=True)  # a graph's own directory (hil profiles)
        tmp = self.link.with_name(self.link.name + ".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(self.link)
        self.decoder = self.rs232.StreamDecoder(expect=(self.rs232.TYPE_COMMAND,))

    def _clear_wire(self) -> None:
        """A new cable: nothing on it, either way."""
        with self.lock:
            self._arriving.clear()
            self._leaving.clear()
            for line in (self._to_box, self._to_host):
                if line is not None:
                    line.clear()

    def unplug(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        self._clear_wire()

    # ---- running ---------------------------------------------------------------------------------
    def start(self) -> VirtualSerialBox:
        self.plug()
        self._thread = threading.Thread(target=self._run, name="virtual-serial-box", daemon=True)
        self._thread.start()
        self.plant_clock.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.plant_clock.stop()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.unplug()

    def _run(self) -> None:
        while not self._stop.is_set():
            fd = self._master
            if fd is None:
                self._stop.wait(0.01)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], self._wait_s())
                data = os.read(fd, 4096) if ready else b""
            except OSError:
                # the slave side closed (driver gone) or we were unplugged: wait and go on
                self._stop.wait(0.01)
                continue
            now = self.plant_clock.clock()
            if data:
                self._receive(data, now)
            self._deliver(fd, self.plant_clock.clock())

    def _wait_s(self) -> float:
        """How long the thread may wait for bytes: until the next frame or reply on the wire is due."""
        with self.lock:
            due = [q[0].at for q in (self._arriving, self._leaving) if q]
        if not due:
            return IDLE_WAIT_S
        return min(IDLE_WAIT_S, max(0.0, min(due) - self.plant_clock.clock()))

    def _receive(self, data: bytes, now: float) -> None:
        """Bytes the host wrote, read at ``now``: each command frame to the wire (or handled at once)."""
        with self.lock:  # silence longer than the watchdog: a new host (restarted), a new sequence count
            if self.last_frame is not None and now - self.last_frame > self.watchdog_s:
                self.decoder.reset_sequence()
            if self._to_box is None:
                self._arriving.extend(_Pending(now, now, f) for f in self.decoder.feed(data))
                return
            # byte by byte: a frame is through the wire with its last byte (a dozen bytes a period)
            for i in range(len(data)):
                through = self._to_box.send(1, now)
                self._arriving.extend(_Pending(through, now, f) for f in self.decoder.feed(data[i:i + 1]))

    def _deliver(self, fd: int, now: float) -> None:
        """Command frames whose last byte is through are handled; replies whose is are written."""
        while True:
            with self.lock:
                if not self._arriving or self._arriving[0].at > now:
                    break
                cmd = self._arriving.popleft()
                reply, status = self.handle(self.rs232.decode_command(cmd.frame.payload))
                out = self.garbage_out + reply
                self.garbage_out = b""
                due = self._to_host.send(len(out), now) if self._to_host is not None else now
                self._leaving.append(_Pending(due, cmd.read, cmd.frame, arrived=cmd.at, handled=now, reply=out))
                if status:
                    due = self._to_host.send(len(status), now) if self._to_host is not None else now
                    self._leaving.append(_Pending(due, cmd.read, reply=status, status=True))
        while True:
            with self.lock:
                if not self._leaving or self._leaving[0].at > now:
                    return
                rep = self._leaving.popleft()
            # kept before the write: whoever reads the reply finds its schedule already there
            if not rep.status:
                self.timings.append(FrameTiming(rep.frame.seq, rep.read, rep.arrived, rep.handled, rep.at,
                                                self.plant_clock.clock()))
            with contextlib.suppress(OSError, TypeError):
                os.write(fd, rep.reply)

    def handle(self, cmd: object) -> tuple[bytes, bytes]:
        """One command frame: the feedback frame answering it, and a status frame to follow (or b"")."""
        rs = self.rs232
        with self.lock:
            self.commands += 1
            self.last_command = cmd
            self.last_frame = self.plant_clock.clock()
            if cmd.fault_reset:
                self.errors = [0] * len(self.rated)
            if self.tripped and not cmd.enable:
                self.tripped = False
                self.on_event("info", "box watchdog reset by a frame without enable: the next enable drives again")
            self.enabled = cmd.enable and not cmd.quick_stop and not self.tripped  # tripped: a fresh enable only
            # the host's hold, or the watchdog's, kept until a frame asks to leave it: enable, or release
            self.drives_hold = cmd.quick_stop or (self.drives_hold and not self.enabled and not cmd.release)
            if cmd.quick_stop or not self.drives_hold:
                self.hold_end = None
            self.target = list(cmd.torque_permille)
            self.plant_clock.command(self.held_torque())
            held = self.held_torque()
            q, dq, applied = self.plant_clock.sampled
            # a joint the box neither drives nor holds (disabled, faulted, tripped) reports no torque at once
            applied = [a if h or (self.drives_hold and not e) else 0.0
                       for a, h, e in zip(applied, held, self.errors, strict=True)]
            self.reported = (q, dq, applied)
            status = rs.Status(tuple(
                rs.JointStatus(SW_FAULT if e else SW_ENABLED if self.enabled else
                               SW_QUICK_STOP if self.drives_hold else SW_SWITCHED_ON, e) for e in self.errors))
            joints = tuple(rs.JointFeedback(units.rad_to_counts(q[i]), units.rad_s_to_velocity(dq[i]),
                                            units.nm_to_permille(applied[i], r)) for i, r in enumerate(self.rated))
            fb = rs.Feedback(joints, enabled=self.enabled, can_ok=True, watchdog=self.tripped,
                             holding=self.drives_hold, fault=status.fault)
            out = rs.encode_feedback(fb, self.seq)
            self.seq = (self.seq + 1) & 0xFF
            now = self.last_frame
            if not (cmd.status_request or status != self.status or now - self.status_at >= rs.STATUS_PERIOD_S):
                return out, b""
            self.status, self.status_at = status, now
            self.status_frames += 1
            detail = rs.encode_status(status, self.seq)
            self.seq = (self.seq + 1) & 0xFF
            return out, detail

    def _line_pending(self) -> bool:
        """Bytes the box's UART would have had by now: unread on the pty, or a frame through the wire."""
        fd = self._master
        if fd is None:
            return False
        if self._arriving and self._arriving[0].at <= self.plant_clock.clock():
            return True
        try:
            return bool(select.select([fd], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def _check_watchdog(self, now: float) -> float | None:
        """The box's watchdog, on its own clock (PlantClock's thread); returns when it next expires."""
        if self.hold_end is not None:  # the watchdog's hold: torque off at its end
            if now < self.hold_end:
                return self.hold_end
            self.drives_hold, self.hold_end = False, None
            self.on_event("warning", f"box hold ended: no command frame for {self.hold_s:g} s of holding: torque off")
            return None
        if not (self.enabled or self.drives_hold) or self.last_frame is None:
            return None  # nothing to stop: it runs while the box drives or holds
        deadline = self.last_frame + self.watchdog_s
        if now < deadline:
            return deadline
        # bytes waiting on the line: the box's UART would have had them (this process stalled, not the
        # host); look again soon, for at most another watchdog time
        if now < deadline + self.watchdog_s and self._line_pending():
            return now + 0.005
        held = ", ".join(f"{t:.2f}" for t in self.held_torque())
        self.tripped, self.enabled = True, False
        self.drives_hold = self.hold_s > 0
        self.hold_end = now + self.hold_s if self.drives_hold else None
        self.watchdog_trips += 1
        self.last_trip_age = now - self.last_frame
        then = f"its drives hold the arm for {self.hold_s:g} s, then torque off" if self.drives_hold else "torque off"
        self.on_event("warning", f"box watchdog tripped: no valid command frame for {now - self.last_frame:.3f} s "
                                 f"(watchdog {self.watchdog_s:g} s): torque [{held}] N m -> {then}; enable ignored "
                                 "until a frame without it")
        return self.hold_end

    def inject_fault(self, joint: int, code: int) -> None:
        with self.lock:
            self.errors[joint] = code
