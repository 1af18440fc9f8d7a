"""The RS232 transport: frames of rs232.py over pyserial, with reconnect and backoff.

The port is opened exclusively (``serial_port.open_port``): one held by another process at
start-up is refused (``start`` raises, naming the port and its holder), so two drivers never share
a box. The port disappearing (USB adapter unplugged, cable pulled on a pty) shows as an
exception from pyserial or an open that fails: the link closes, reports it (what to check, in
``serial_port.explain``'s words), and retries the open with exponential backoff (``backoff_min``
doubling to ``backoff_max``). The clock is injected so tests can check the retry schedule without
sleeping.

A hold (the plant's stop) is the command frame's quick-stop flag with zero torque: the box's
drives hold the arm on their own loop until a frame asks them to leave it, enable (an arming) or
release (torque off, every frame of a disarmed or faulted driver).
At start-up the link looks before it commands: until the box's first answer, its frames carry
none of enable, quick stop and release, which leave a hold under way as it is (a previous driver
killed while the box held, its watchdog's hold), and ask for the box's status; that answer's
holding flag and statuswords are what it found (``found``, uwarm_driver.adoption's verdict):
adopted, its next frames hold. The statuswords and error codes come in their own frame
(rs232.py), after the feedback frame; a feedback frame's fault flag before the status that says
which drive is a fault of source ``drives`` until the flag is down.
The box has a watchdog of its own (``watchdog_s``, config/driver.yaml ``rs232.watchdog_s``):
no valid command frame for that long and it stops by itself: its drives hold the arm for the box's
hold time (``plant.hold_timeout_s``), then torque off. It says so in every feedback frame (flag
``FB_WATCHDOG``) and ignores enable until a frame without it. The link
reports that as a fault of source ``box`` for as long as the flag is up; the driver, disarmed
by it, sends enable low, which clears the flag, and a fresh arming enables the box again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import serial
from uwarm_core.engagement import deadline_periods

from . import cia402 as cia
from . import rs232, units
from .adoption import Found, rs232_found
from .cia402 import state_of
from .driver_params import RS232
from .serial_port import PortBusyError, explain, open_port
from .transport import DriveLimits, Event, JointReading, Transport


@dataclass
class SerialConfig:
    port: str
    rated_torque_nm: tuple[float, ...]
    baudrate: int = 9600
    period: float = 0.05
    backoff_min: float = 0.1
    backoff_max: float = 2.0
    feedback_timeout_periods: float = 3.0
    watchdog_s: float = 0.35       # the box's own watchdog (for the fault's text: the box keeps its time)


class SerialLink(Transport):
    """The RS232 transport. Over 200 lines because the port, its reconnection with backoff and the frames'
    sequence and answers are one link's state; the frames are uwarm_driver.rs232's."""

    name = "rs232"

    @classmethod
    def from_params(cls, p: Mapping[str, Any], limits: DriveLimits) -> SerialLink:
        """driver_node's ``rs232.*`` keys (config/driver.yaml), checked."""
        r = {q.name.removeprefix("rs232."): q.read(p) for q in RS232}
        return cls(SerialConfig(
            port=r["port"], rated_torque_nm=limits.rated_torque_nm, baudrate=r["baudrate"], period=limits.period,
            backoff_min=r["backoff_min_s"], backoff_max=r["backoff_max_s"],
            feedback_timeout_periods=deadline_periods(p), watchdog_s=r["watchdog_s"]))

    def __init__(self, config: SerialConfig, clock: Callable[[], float] = time.monotonic,
                 opener: Callable[..., Any] | None = None) -> None:
        self.cfg = config
        self.clock = clock
        self._open = opener or open_port
        self.port: Any = None
        self.decoder = rs232.StreamDecoder(expect=(rs232.TYPE_FEEDBACK, rs232.TYPE_STATUS))
        self.seq = 0
        self.holding = False  # the last frame asked the box to hold (its quick-stop flag)
        self._found: Found | None = None  # what the box's first answer said (None: none yet, still looking)
        self.feedback: rs232.Feedback | None = None
        self.feedback_count = 0  # feedback frames decoded (a status frame is not an answer of its own)
        self.status: rs232.Status | None = None  # the box's last status frame: statuswords, error codes
        self.feedback_time: float | None = None
        self.awaiting_since: float | None = None  # when the oldest unanswered command was sent
        self.backoff = config.backoff_min
        self.next_attempt = 0.0
        self.attempts = 0
        self.reconnects = 0
        self._events: list[Event] = []
        self._down_reported = False
        self._last_stats = (0, 0, 0, 0)
        self._reset_request = False

    @property
    def connected(self) -> bool:
        return self.port is not None

    def start(self) -> None:
        """Open the port; one that another process holds is refused (raises). A port not there yet
        (the adapter, or HIL's virtual box, still coming) is a fault, and is retried."""
        self._try_open(refuse_busy=True)

    def _try_open(self, refuse_busy: bool = False) -> bool:
        now = self.clock()
        if now < self.next_attempt:
            return False
        self.attempts += 1
        try:
            self.port = self._open(self.cfg.port, self.cfg.baudrate)
        except (serial.SerialException, OSError) as exc:
            err = explain(self.cfg.port, exc)
            if refuse_busy and isinstance(err, PortBusyError):
                raise err from None
            self.port = None
            self.next_attempt = now + self.backoff
            self.backoff = min(self.backoff * 2.0, self.cfg.backoff_max)
            if not self._down_reported:
                self._events.append(Event("fault", "serial", 0, str(err)))
                self._down_reported = True
            return False
        if self._down_reported:
            self.reconnects += 1
            self._events.append(Event("clear", "serial", 0, f"{self.cfg.port} reopened"))
        self._down_reported = False
        self.backoff = self.cfg.backoff_min
        self.decoder.reset_sequence()  # the box may have restarted its counter
        self.feedback_time = self.clock()  # grace for the first feedback
        self.awaiting_since = None
        return True

    def _lost(self, exc: Exception) -> None:
        try:
            if self.port is not None:
                self.port.close()
        except Exception:  # the port is already gone
            pass
        self.port = None
        self.awaiting_since = None
        self.next_attempt = self.clock() + self.backoff
        self._events.append(Event("fault", "serial", 0, f"{self.cfg.port} lost: {exc}"))
        self._down_reported = True

    def read(self) -> None:
        if self.port is None:
            self._try_open()
            return
        try:
            n = self.port.in_waiting
            data = self.port.read(n or 1)
        except (serial.SerialException, OSError, TypeError) as exc:
            self._lost(exc)
            return
        for frame in self.decoder.feed(data):
            if frame.type == rs232.TYPE_STATUS:
                self.status = rs232.decode_status(frame.payload)
            else:
                self.feedback = rs232.decode_feedback(frame.payload)
                self.feedback_count += 1
                self.feedback_time = self.clock()
                self.awaiting_since = None
            if self._found is None and self.feedback is not None and self.status is not None:
                # the first answer, to frames that changed nothing: what the box was doing
                self._found = rs232_found(self.feedback, self.status)

    @property
    def found(self) -> Found | None:
        return self._found

    def cycle(self, torque_nm: Sequence[float], enable: bool, hold: bool = False) -> None:
        """One command frame; ``hold``: the quick-stop flag, zero torque, the box's drives holding; neither
        ``enable`` nor ``hold``: the release flag, torque off. Until the box's first answer (``found``), a
        frame that changes nothing (none of the three flags): a hold under way is not ended unseen."""
        if self.port is None:
            self._try_open()
            if self.port is None:
                return
        looking = self._found is None
        enable, hold = enable and not looking, hold and not looking
        self.holding = hold
        permille = tuple(units.nm_to_permille(t if math.isfinite(t) and enable and not hold else 0.0, r)
                         for t, r in zip(torque_nm, self.cfg.rated_torque_nm, strict=True))
        frame = rs232.encode_command(rs232.Command(permille, enable=enable and not hold, quick_stop=hold,
                                                   fault_reset=self._reset_request,
                                                   release=not (enable or hold or looking),
                                                   status_request=looking), self.seq)
        self._reset_request = False
        self.seq = (self.seq + 1) & 0xFF
        try:
            self.port.write(frame)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return
        if self.awaiting_since is None:
            self.awaiting_since = self.clock()

    def await_feedback(self, timeout_s: float) -> None:
        """Until the box's answer to the frame just sent is decoded (or the line is gone); while the link looks,
        the status frame after it too (``found``)."""
        t_end = time.monotonic() + timeout_s
        before = self.feedback_count
        while time.monotonic() < t_end and self.connected:
            self.read()
            if self.feedback_count != before and self._found is not None:
                return
            time.sleep(0.001)

    @property
    def answer_s(self) -> float:
        return rs232.answer_time(self.cfg.baudrate)

    @property
    def has_feedback(self) -> bool:
        return self.feedback is not None

    def health(self) -> dict[str, Any]:
        s = self.decoder.stats
        return {"frames_ok": s.frames_ok, "bad_frames": s.bad_frames, "frames_lost": s.lost,
                "reconnects": self.reconnects}

    def readings(self) -> list[JointReading]:
        fb = self.feedback
        if fb is None:
            return [JointReading() for _ in self.cfg.rated_torque_nm]
        status = self.status.joints if self.status is not None else (None,) * len(fb.joints)
        return [JointReading(units.counts_to_rad(j.position_counts), units.velocity_to_rad_s(j.velocity_counts_s),
                             units.permille_to_nm(j.torque_permille, r),
                             *((st.statusword, state_of(st.statusword), st.error_code,
                                f"0x{st.error_code:04X}" if st.error_code else "") if st is not None else ()))
                for j, st, r in zip(fb.joints, status, self.cfg.rated_torque_nm, strict=True)]

    def poll(self) -> list[Event]:
        if self.port is not None:
            self.read()  # a reply already in the buffer is not a missing one (the host may have been late)
        events, self._events = self._events, []
        now = self.clock()
        # Silence is judged from the oldest unanswered command: the box answers commands, so a host
        # that stalled and sent nothing has not lost its box.
        if self.port is not None and self.awaiting_since is not None and \
                now - self.awaiting_since > self.cfg.feedback_timeout_periods * self.cfg.period:
            events.append(Event("fault", "serial", 0, f"no feedback for {now - self.awaiting_since:.3f} s "
                                "after a command"))
        s = self.decoder.stats
        stats = (s.bad_frames, s.garbage_runs, s.lost, s.duplicates + s.reordered)
        if stats != self._last_stats:
            bad = f"; {mismatch}" if (mismatch := rs232.protocol_mismatch(s)) else ""
            events.append(Event("warning", "serial", 0, f"line errors: {s.bad_frames} bad frames, {s.garbage_runs} "
                                f"resyncs, {s.lost} lost, {s.duplicates} dup, {s.reordered} reordered{bad}"))
            self._last_stats = stats
        fb = self.feedback
        faulted = [i for i, j in enumerate(self.status.joints) if cia.in_fault(j.statusword)] \
            if self.status is not None else []
        for i in faulted:
            code = self.status.joints[i].error_code
            events.append(Event("fault", f"joint{i + 1}", code, f"drive in FAULT (0x{code:04X})"))
        if fb is not None:
            if fb.fault and not faulted:
                events.append(Event("fault", "drives", 0, "box reports a drive fault; its status frame (which drive, "
                                    "which code) not in yet"))
            if not fb.can_ok:
                events.append(Event("fault", "can", 0x8140, "box reports CAN down"))
            if fb.watchdog:
                events.append(Event("fault", "box", cia.EMCY_HEARTBEAT,
                                    f"box watchdog tripped: no valid command frame for {self.cfg.watchdog_s:g} s, "
                                    "torque zeroed by the box; it drives again after a frame without enable, then a "
                                    "fresh enable"))
        return events

    def faults_gone(self, source: str) -> bool:
        if source == "serial":
            return self.port is not None and self.feedback_time is not None and \
                self.clock() - self.feedback_time <= self.cfg.feedback_timeout_periods * self.cfg.period
        fb = self.feedback
        if fb is None:
            return False
        if source == "can":
            return fb.can_ok
        if source == "box":
            return not fb.watchdog
        if source == "drives":
            return not fb.fault
        i = int(source.removeprefix("joint")) - 1
        # the rule poll() faults by (FAULT or FAULT REACTION ACTIVE): a drive still braking is not cleared
        return self.status is not None and not cia.in_fault(self.status.joints[i].statusword)

    def reset_faults(self) -> None:
        """The next command frame carries the fault-reset flag: the box resets its drives."""
        self._reset_request = True

    def close(self) -> None:
        if self.port is not None:
            try:
                # holding: the box goes on holding, then its watchdog's hold time, then torque off
                self.cycle([0.0] * len(self.cfg.rated_torque_nm), enable=False, hold=self.holding)
                self.port.close()
            except Exception:  # best effort on the way out
                pass
            self.port = None
