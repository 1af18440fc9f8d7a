"""The virtual plant's own clock (uwarm_virtual.plant_clock.PlantClock), on a clock the test turns:
commands step the period they open, the clock steps the periods no command did, so time goes on
without a master; the torque and rest events the hardware logs. Pure: no bus, no thread."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "uwarm_driver"))

from support import make_test_plant
from uwarm_virtual.plant_clock import PlantClock

PERIOD = 0.05


def _clock(**kw) -> tuple[PlantClock, list[float], list[tuple[str, str]]]:
    now = [100.0]
    events: list[tuple[str, str]] = []
    held = kw.pop("held", [0.0, 0.0])
    pc = PlantClock(make_test_plant((1.2, 0.3)), PERIOD, lambda: held, clock=lambda: now[0],
                    on_event=lambda level, text: events.append((level, text)), **kw)
    return pc, now, events


def test_a_master_on_time_steps_every_period_and_the_clock_never():
    pc, now, _ = _clock()
    t0 = now[0]
    for k in range(40):
        now[0] = t0 + k * PERIOD + 0.004 * (k % 3)  # a driver's jitter
        assert pc.command([1.0, -0.5])
        pc.advance(now[0] + 0.002)  # the clock thread wakes in between: nothing is due
    assert (pc.command_steps, pc.free_steps) == (40, 0)
    assert pc.plant.t == pytest.approx(40 * PERIOD)
    now[0] += 0.01
    assert not pc.command([1.0, -0.5])  # a second command in the same period is answered, not stepped


def test_without_a_master_the_clock_keeps_the_pace():
    pc, now, _ = _clock()
    t0 = now[0]
    pc.command([1.0, -0.5])
    for k in range(1, 41):  # the master is gone: 2 s on the steady clock
        pc.advance(t0 + k * PERIOD)
    assert pc.command_steps == 1 and pc.free_steps in (39, 40)  # one period per period, half a period late
    assert pc.plant.t == pytest.approx(pc.steps * PERIOD)
    while pc.advance(t0 + 60.0) <= t0 + 60.0:  # a long stall of the process: caught up (in bounded bites)
        pass
    assert pc.steps == pytest.approx(60.0 / PERIOD, abs=2)


def test_a_pause_of_the_plants_own_process_is_not_time_for_the_arm():
    """The clock's thread woke 0.14 s late (the host paused the VM): the virtual world waited; the
    same gap without a pause of its own (a dead master) is stepped with the held torque."""
    pc, now, _ = _clock()
    t0 = now[0]
    pc.command([1.0, -0.5])
    pc.advance(t0 + 0.14, paused_s=0.14)
    assert (pc.free_steps, pc.pauses) == (0, 1) and pc.paused_s == pytest.approx(0.14)
    now[0] = t0 + 0.15
    assert pc.command([1.0, -0.5])  # the master, resumed with it, steps the next period
    # the world resumed at 0.14 s: the last torque ran on 10 ms until the command came, then its period
    assert pc.steps == 2 and pc.plant.t == pytest.approx(2 * PERIOD + 0.01)
    other, now2, _ = _clock()
    other.command([1.0, -0.5])
    other.advance(now2[0] + 0.14)  # on time, but no master: that is time for the arm
    assert other.free_steps == 2 and other.pauses == 0


def test_a_late_master_does_not_run_the_plant_ahead():
    """A tick late by more than half a period: the clock steps that period with the held torque, the late
    command steps the next, the master's next one (back on its schedule) is only answered; the plant stays
    within a period of the wall clock."""
    pc, now, _ = _clock()
    t0 = now[0]
    for k in range(5):
        now[0] = t0 + k * PERIOD
        pc.command([1.0, 0.0])
    pc.advance(t0 + 5.5 * PERIOD)                     # tick 5 is late: the clock steps it
    now[0] = t0 + 5.8 * PERIOD
    assert pc.command([1.0, 0.0])                     # the late tick
    now[0] = t0 + 6.0 * PERIOD
    assert not pc.command([1.0, 0.0])                 # tick 6 on schedule: already covered
    for k in range(7, 12):
        now[0] = t0 + k * PERIOD
        assert pc.command([1.0, 0.0])
    assert pc.steps == 12 and pc.free_steps == 1      # 12 periods stepped by the 12th, once each


def test_hold_until_torque_then_zero_torque_falls_and_comes_to_rest():
    pc, now, events = _clock(hold_until_torque=True)
    t0 = now[0]
    for k in range(1, 21):
        pc.advance(t0 + k * PERIOD)
    assert pc.plant.t == 0.0 and pc.plant.q.tolist() == [1.2, 0.3]  # on its stand, time standing
    now[0] = t0 + 21 * PERIOD
    pc.command([1.0, 0.0])                             # first torque: off the stand
    assert pc.plant.t == pytest.approx(PERIOD) and events[-1] == ("info", "torque on: [1.00, 0.00] N m")
    for k in range(22, 22 + 400):                      # then no master: 20 s with the held torque, zero
        pc.advance(t0 + k * PERIOD)
    texts = [t for _, t in events]
    assert "torque off: zero on every joint" in texts
    rest = [t for t in texts if t.startswith("at rest with zero torque")]
    assert len(rest) == 1, texts
    assert pc.plant.q[0] < 0.0  # it fell from 1.2 rad under gravity and buoyancy before it came to rest


def test_watchdogs_run_on_the_clock_and_say_when_to_come_back():
    calls: list[float] = []

    def watchdog(now: float) -> float | None:
        calls.append(now)
        return now + 0.013

    pc, now, _ = _clock()
    pc.watchdogs.append(watchdog)
    wake = pc.advance(now[0])
    assert calls == [now[0]] and wake == pytest.approx(now[0] + 0.013)  # earlier than the next period


@pytest.mark.parametrize("spacing", [0.6, 1.6])
def test_no_master_runs_the_plants_time_ahead_of_the_wall(spacing: float):
    """A master commanding faster than the period (0.6: a loop catching up after a stall) or shifting
    its phase later by more than half a period every time (1.6): the plant's time stays the wall clock's
    plus the period the last command opened (it once gained up to half a period on each such command)."""
    pc, now, _ = _clock()
    t0 = now[0]
    for k in range(200):
        now[0] = t0 + k * spacing * PERIOD
        pc.advance(now[0])  # the clock thread, when it is due
        pc.command([1.0, 0.0])
        assert pc.plant.t - (now[0] - t0) <= PERIOD + 1e-9, k
    assert pc.plant.t >= (now[0] - t0) - 0.5 * PERIOD  # nor behind it
