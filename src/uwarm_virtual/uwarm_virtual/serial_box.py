"""A virtual electronics box on a pty pair: the paper's RS232 end of the rig. No ROS.

The box owns the pty master; the driver opens the slave through a stable symlink (as a
udev rule gives a USB adapter), so "cable pulled" is: close master and slave, remove the
link (open fails, the driver backs off); "restored" is: a new pty, the link re-pointed.

Per command frame (rs232 framing of uwarm_driver, imported: the box speaks the driver's
documented format): the torque is what the box holds from then on (if the frame enables the
drives and the joint is not faulted); the frame steps the period it opens on the plant's own
clock (``plant_clock.PlantClock``, as the CAN drives' SYNC does), and a feedback frame goes
back from the state after it. Without frames the clock steps the plant on with the torque held.

Watchdog (``watchdog_s``): enabled, and no valid (CRC-good) command frame for that long, the
box trips by itself: zero torque, ``watchdog`` set in every feedback frame, and enable is
ignored until a frame comes without it (the host has seen the trip and withdrawn enable);
the next enable then drives again. A frame after a silence that long starts a new session: the
host's sequence counter is taken afresh (a restarted driver counts from 0 again).
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections.abc import Callable, Sequence
from pathlib import Path

from uwarm_driver.cia402 import statusword_of
from uwarm_sim.plant import Plant

from uwarm_driver import rs232, units

from .plant_clock import EventSink, PlantClock, log_event

SW_ENABLED, SW_SWITCHED_ON, SW_FAULT = (statusword_of(s) for s in ("OPERATION ENABLED", "SWITCHED ON", "FAULT"))


class VirtualSerialBox:
    def __init__(self, plant: Plant, period: float, rated_nm: Sequence[float], link: str | Path,
                 hold_until_torque: bool = False, watchdog_s: float = 0.35, on_event: EventSink | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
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
        self.tripped = False
        self.watchdog_trips = 0
        self.last_trip_age: float | None = None  # s since the last valid frame, at the last trip
        self.reported: tuple[list[float], list[float], list[float]] | None = None  # q, dq, torque of the last reply
        self.garbage_out = b""  # test hook: bytes to send before the next reply
        self.on_event = on_event or log_event
        self._master: int | None = None
        self._slave: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # HIL: at rest on the stand until torque is first applied (can_drives)
        self.plant_clock = PlantClock(plant, period, self.held_torque, hold_until_torque, self.on_event, clock)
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
        master, slave = os.openpty()
        tty.setraw(slave)  # binary frames: no echo, no line discipline
        self._master, self._slave = master, slave
        tmp = self.link.with_name(self.link.name + ".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(self.link)
        self.decoder = self.rs232.StreamDecoder(expect=(self.rs232.TYPE_COMMAND,))

    def unplug(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    @property
    def plugged(self) -> bool:
        return self._master is not None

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
                ready, _, _ = select.select([fd], [], [], 0.02)
                if not ready:
                    continue
                data = os.read(fd, 4096)
            except OSError:
                # the slave side closed (driver gone) or we were unplugged: wait and go on
                self._stop.wait(0.01)
                continue
            with self.lock:  # silence longer than the watchdog: a new host (restarted), a new sequence count
                if self.last_frame is not None and self.plant_clock.clock() - self.last_frame > self.watchdog_s:
                    self.decoder.reset_sequence()
            for frame in self.decoder.feed(data):
                reply = self.handle(self.rs232.decode_command(frame.payload))
                with contextlib.suppress(OSError, TypeError):
                    os.write(fd, self.garbage_out + reply)
                    self.garbage_out = b""

    def handle(self, cmd: object) -> bytes:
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
            self.target = list(cmd.torque_permille)
            self.plant_clock.command(self.held_torque())
            held = self.held_torque()
            # a joint the box does not drive (disabled, faulted, tripped) reports no torque at once
            applied = [a if h else 0.0 for a, h in zip(self.plant.applied_torque.tolist(), held, strict=True)]
            q, dq = self.plant.q.tolist(), self.plant.dq.tolist()
            self.reported = (q, dq, applied)
            joints = []
            for i, r in enumerate(self.rated):
                sw = SW_FAULT if self.errors[i] else (SW_ENABLED if self.enabled else SW_SWITCHED_ON)
                joints.append(rs.JointFeedback(units.rad_to_counts(q[i]), units.rad_s_to_velocity(dq[i]),
                                               units.nm_to_permille(applied[i], r), sw, self.errors[i]))
            fb = rs.Feedback(tuple(joints), enabled=self.enabled, can_ok=True, watchdog=self.tripped)
            out = rs.encode_feedback(fb, self.seq)
            self.seq = (self.seq + 1) & 0xFF
            return out

    def _line_pending(self) -> bool:
        fd = self._master
        if fd is None:
            return False
        try:
            return bool(select.select([fd], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def _check_watchdog(self, now: float) -> float | None:
        """The box's watchdog, on its own clock (PlantClock's thread); returns when it next expires."""
        if not self.enabled or self.last_frame is None:
            return None  # nothing to stop: it runs while the box drives
        deadline = self.last_frame + self.watchdog_s
        if now < deadline:
            return deadline
        # bytes waiting on the line: the box's UART would have had them (this process stalled, not the
        # host); look again soon, for at most another watchdog time
        if now < deadline + self.watchdog_s and self._line_pending():
            return now + 0.005
        held = ", ".join(f"{t:.2f}" for t in self.held_torque())
        self.tripped, self.enabled = True, False
        self.watchdog_trips += 1
        self.last_trip_age = now - self.last_frame
        self.on_event("warning", f"box watchdog tripped: no valid command frame for {now - self.last_frame:.3f} s "
                                 f"(watchdog {self.watchdog_s:g} s): torque [{held}] -> 0 N m; enable ignored until a "
                                 "frame without it")
        return None

    def inject_fault(self, joint: int, code: int) -> None:
        with self.lock:
            self.errors[joint] = code
