"""Driver pure cores: units, command limits, and the engagement contract (arming, faults, deadline)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "uwarm_driver"))

from uwarm_core.engagement import ARMED, DISARMED, FAULT, HOLD_TIMEOUT_REASON, HOLDING, CycleClock, Engagement
from uwarm_core.events import Throttle
from uwarm_driver.adoption import DRIVING, FREE, UNCONFIRMED, DriveLook, canopen_found, rs232_found
from uwarm_driver.cia402 import statusword_of
from uwarm_driver.cycle_timing import feedback_wait_s, late_warning, states_a_cycle_late
from uwarm_driver.limits import CommandFilter, Limits, inside_pose, limits_from_params, outside, predicted_stop

from uwarm_driver import rs232, units

PERIOD = 0.05


def _limits(**kw) -> Limits:
    args = dict(torque=(28.0, 11.0), rate=(200.0, 100.0), position_min=(-1.0, -2.0), position_max=(2.5, 2.0),
                period=PERIOD)
    args.update(kw)
    return Limits(**args)


def test_units_round_trip_and_scale():
    assert units.rad_to_counts(2 * math.pi) == 16384
    assert units.counts_to_rad(4096) == pytest.approx(math.pi / 2)
    for rad in (-3.0, -0.1234, 0.0, 1.0, 6.0):
        assert abs(units.counts_to_rad(units.rad_to_counts(rad)) - rad) <= math.pi / 16384
    # 60 r/min (the FHA-C maximum) is one revolution per second
    assert units.rad_s_to_velocity(2 * math.pi) == 16384
    assert units.velocity_to_rad_s(units.rad_s_to_velocity(1.5)) == pytest.approx(1.5, abs=1e-3)
    # per-mille of the rated (continuous) torque: 28 N m on the FHA-14C (6.8 N m rated) is 4118
    assert units.nm_to_permille(28.0, 6.8) == 4118
    assert units.nm_to_permille(-11.0, 4.2) == -2619
    assert units.permille_to_nm(1000, 4.2) == pytest.approx(4.2)
    assert units.rated_mnm(6.8) == 6800
    with pytest.raises(ValueError):
        units.nm_to_permille(float("nan"), 6.8)


def test_disarmed_or_no_command_gives_zero_and_a_rearming_needs_a_fresh_command():
    f = CommandFilter(_limits())
    assert f.step(armed=True).torque == [0.0, 0.0]
    f.submit([5.0, 1.0])
    assert f.step(armed=True).torque == [5.0, 1.0]
    assert f.step(armed=False).torque == [0.0, 0.0]
    assert f.step(armed=True).torque == [0.0, 0.0]  # the command from before the disarm is gone


def test_clip_and_rate_limit_make_a_ramp_not_a_jump():
    f = CommandFilter(_limits())
    f.submit([100.0, -100.0])
    outs = []
    for _ in range(10):
        r = f.step(armed=True)
        outs.append(r.torque)
    assert any("clipped" in e for e in r.events)
    # per period at most rate * period: 10 N m and 5 N m
    for a, b in zip([[0.0, 0.0], *outs], outs, strict=False):
        assert abs(b[0] - a[0]) <= 10.0 + 1e-12 and abs(b[1] - a[1]) <= 5.0 + 1e-12
    assert outs[-1] == [28.0, -11.0]


def test_nan_and_wrong_length_refused_and_output_held():
    f = CommandFilter(_limits())
    f.submit(f.check([4.0, 2.0])[0])
    held = f.step(armed=True).torque
    assert f.check([float("nan"), 1.0])[1] is not None
    assert f.check([1.0])[1] is not None
    assert f.check([float("inf"), 1.0])[1] is not None
    assert f.step(armed=True).torque == held
    assert f.refused == 3


def test_outside_the_position_limits_names_the_joint_and_recovers_a_margin_inside():
    lim = _limits(recover_margin=0.05)
    assert outside(lim, [0.0, 1.0], ("joint1", "joint2")) == []
    assert outside(lim, [-1.712, 2.3], ("joint1", "joint2")) == [
        "joint1 at -1.712 rad is below limits.position_min -1 rad",
        "joint2 at 2.300 rad is above limits.position_max 2 rad"]
    assert inside_pose(lim, [-1.712, 2.3]) == pytest.approx((-0.95, 1.95))
    assert inside_pose(lim, [-1.712, 0.3]) == pytest.approx((-0.95, 0.3))  # a joint inside stays
    narrow = _limits(position_min=(0.0, -2.0), position_max=(0.06, 2.0))
    assert inside_pose(narrow, [1.0, 0.0])[0] == pytest.approx(0.03)  # a narrow range: its middle


def test_a_repeating_warning_is_said_once_a_second_with_what_was_held_back():
    t = Throttle(1.0)
    assert t.say("joint 1: at position limit (-0.612 rad): outward torque removed", 0.0) is not None
    held = [t.say(f"joint 1: at position limit (-0.{600 + k} rad): outward torque removed", 0.05 * k)
            for k in range(1, 20)]
    assert held == [None] * 19  # the same message at other positions: held back
    assert t.say("joint 2: 5.000 N m clipped to 3.000 N m", 0.5) is not None  # another message: said
    again = t.say("joint 1: at position limit (-0.620 rad): outward torque removed", 1.0)
    assert again is not None and "and 19 more like it in the last 1.0 s" in again


def test_an_arming_to_recover_carries_its_pose_until_the_arming_ends():
    e = Engagement.for_period(PERIOD)
    ok, msg = e.arm(1.0, recover_to=(-0.55, 0.1))
    assert ok and e.recover_to == (-0.55, 0.1) and "returning inside the limits to [-0.55, 0.1]" in msg
    e.disarm()
    assert e.recover_to == ()
    assert e.arm(2.0)[0] and e.recover_to == ()
    e.arm(2.0, recover_to=(0.0, 0.0))  # already armed: this arming stands
    assert e.recover_to == ()


def test_command_deadline_stops_once_and_needs_a_fresh_arming():
    e = Engagement.for_period(PERIOD, hold_timeout=10.0)
    assert e.state == DISARMED and not e.command(0.0) and e.ignored == 1  # disarmed: ignored
    assert e.arm(1.0)[0] and e.epoch == 1
    assert e.check(1.0 + 3 * PERIOD) is None  # exactly at the deadline, counted from the arming: still fresh
    assert e.command(1.1) and e.check(1.1 + 3 * PERIOD) is None
    why = e.check(1.1 + 3 * PERIOD + 1e-6)
    assert why is not None and why.startswith("holding: command deadline") and "3 periods" in why
    assert e.state == HOLDING and e.deadline_trips == 1 and e.reason == why and e.disarmed_by_deadline
    assert e.check(5.0) is None and e.deadline_trips == 1  # reported once
    assert not e.command(5.0)  # a returning controller does not drive the arm
    assert e.arm(5.0)[0] and e.epoch == 2 and "taking over from the hold" in e.reason  # a fresh arming does
    assert e.arm(5.01) == (True, "already armed (epoch 2)") and e.epoch == 2 and not e.disarmed_by_deadline


def test_a_stop_holds_then_torque_goes_off_after_the_hold_timeout_unless_armed():
    e = Engagement.for_period(PERIOD, hold_timeout=10.0)
    assert e.disarm("requested", 0.0) and e.state == DISARMED and e.holds == 0  # never armed: nothing to hold
    e.arm(1.0)
    ok, why = e.disarm("requested", 2.0)
    assert ok and e.holding and e.holds == 1 and "torque off in 10 s" in why and e.hold_left(5.0) == 7.0
    assert e.hold_left(2.0) == 10.0 and e.hold_left(0.0) == 10.0  # never more than the timeout
    assert e.disarm("again", 3.0)[1].endswith("(already holding: again)") and e.hold_left(5.0) == 7.0
    assert e.check(11.99) is None and e.holding
    assert e.check(12.0).startswith(HOLD_TIMEOUT_REASON) and e.state == DISARMED and e.hold_left(12.0) == 0.0
    e.arm(20.0)
    assert e.disarm("requested", 21.0) and e.holding
    assert e.disarm("torque off requested", 22.0, off=True)[1].endswith(": torque off") and e.state == DISARMED
    e.arm(30.0)
    e.fault("joint1", 0x2310, "over-current")
    assert e.state == FAULT and e.hold_left(31.0) == 0.0  # a fault is torque off, never a hold
    no_hold = Engagement.for_period(PERIOD, hold_timeout=0.0)
    no_hold.arm(0.0)
    assert no_hold.check(1.0).startswith("disarmed: command deadline") and no_hold.state == DISARMED
    assert no_hold.disarmed_by_deadline
    with pytest.raises(ValueError, match="hold_timeout_s"):
        Engagement.for_period(PERIOD, hold_timeout=math.nan)


def test_a_hold_found_at_start_up_is_adopted_with_a_fresh_timeout_and_ends_as_any_hold():
    """A plant just started that finds the drives holding: HOLDING from now, the reason naming the adoption,
    its own hold timeout; then torque off at the timeout, or at once on request, or an arming takes over."""
    e = Engagement.for_period(PERIOD, hold_timeout=10.0)
    ok, why = e.adopt(100.0, "node 1 QUICK STOP ACTIVE with 0x605A = 6")
    assert ok and e.holding and e.holds == 1 and e.epoch == 0 and e.hold_left(100.0) == 10.0
    assert why == e.reason == ("holding: adopted from the drives at start-up (node 1 QUICK STOP ACTIVE with 0x605A = 6)"
                               ": the drives hold the arm where it is; torque off in 10 s unless armed again")
    assert e.command(100.5) is False  # commands are ignored while holding
    assert e.check(109.99) is None and e.check(110.0).startswith(HOLD_TIMEOUT_REASON) and e.state == DISARMED
    taken = Engagement.for_period(PERIOD, hold_timeout=10.0)
    taken.adopt(0.0, "found")
    assert taken.arm(3.0) == (True, "armed (epoch 1): taking over from the hold") and taken.armed
    off = Engagement.for_period(PERIOD, hold_timeout=10.0)
    off.adopt(0.0, "found")
    assert off.disarm("torque off requested", 1.0, off=True)[1].endswith(": torque off") and off.state == DISARMED
    # only a plant just started adopts; a plant with no hold configured lets go (torque off)
    assert taken.adopt(4.0, "found")[0] is False and taken.armed
    faulted = Engagement.for_period(PERIOD)
    faulted.fault("serial", 0, "port lost")
    ok, why = faulted.adopt(0.0, "found")
    assert not ok and "fault active: serial: port lost" in why and faulted.reason == "fault: serial: port lost"
    no_hold = Engagement.for_period(PERIOD, hold_timeout=0.0)
    ok, why = no_hold.adopt(0.0, "found")
    assert not ok and no_hold.state == DISARMED and "plant.hold_timeout_s is 0" in why and why.endswith("torque off")
    unsure = Engagement.for_period(PERIOD)
    assert unsure.not_adopted("node 2 would not be holding") == \
        "start-up: disarmed: the drives' hold not adopted: node 2 would not be holding: torque off"
    assert unsure.state == DISARMED and unsure.arm(0.0)[0]


QSA, OE = statusword_of("QUICK STOP ACTIVE"), statusword_of("OPERATION ENABLED")


def test_the_adoption_rule_over_canopen():
    """HOLDING only if every drive is in QUICK STOP ACTIVE with a 0x605A of 5-8 (CiA 402: stays there); none
    in QUICK STOP ACTIVE: nothing to adopt; anything between: not confirmed, with the reason."""
    held = canopen_found([DriveLook(1, QSA, 6), DriveLook(2, QSA, 5)])
    assert held.adopt
    assert held.text == "node 1 QUICK STOP ACTIVE with 0x605A = 6; node 2 QUICK STOP ACTIVE with 0x605A = 5"
    free = canopen_found([DriveLook(1, statusword_of("SWITCH ON DISABLED"), 6), DriveLook(2, None, heard=False)])
    assert free.verdict == FREE and not free.adopt
    assert free.text == "node 1 SWITCH ON DISABLED; node 2 not heard (no heartbeat)"
    for drives, says in [
        ([DriveLook(1, QSA, 6), DriveLook(2, QSA, 2)], "node 2 would not be holding (0x605A must be 5-8"),
        ([DriveLook(1, QSA, 6), DriveLook(2, QSA, None)], "node 2 QUICK STOP ACTIVE with 0x605A = unread"),
        ([DriveLook(1, QSA, 6), DriveLook(2, None)], "node 2 did not answer 0x6041: not every drive holds the arm"),
    ]:
        found = canopen_found(drives)
        assert found.verdict == UNCONFIRMED and not found.adopt and says in found.text, (found, says)
    # A drive still driving (a master gone within the drives' own timeout): told to quick stop, then looked at again.
    driving = canopen_found([DriveLook(1, QSA, 6), DriveLook(2, OE, 6)])
    assert driving.verdict == DRIVING and not driving.adopt
    assert driving.text.endswith("node 2 OPERATION ENABLED: node 2 still applying a gone master's torque")


def _box(holding: bool, *states: str, enabled: bool = False, can_ok: bool = True
         ) -> tuple[rs232.Feedback, rs232.Status]:
    """The box's first answer: its feedback frame and the status frame after it."""
    return (rs232.Feedback(tuple(rs232.JointFeedback(0, 0, 0) for _ in states), enabled=enabled, can_ok=can_ok,
                           holding=holding),
            rs232.Status(tuple(rs232.JointStatus(statusword_of(s)) for s in states)))


def test_the_adoption_rule_over_rs232():
    """HOLDING only if the box says it holds, every drive says QUICK STOP ACTIVE, CAN is up and nothing is
    enabled; the flag without the statuswords (or these without the flag) is a hold not confirmed."""
    held = rs232_found(*_box(True, "QUICK STOP ACTIVE", "QUICK STOP ACTIVE"))
    assert held.adopt and held.text == "box holding; joint1 QUICK STOP ACTIVE; joint2 QUICK STOP ACTIVE"
    assert rs232_found(*_box(False, "SWITCHED ON", "FAULT")).verdict == FREE
    for answer, says in [
        (_box(True, "QUICK STOP ACTIVE", "SWITCHED ON"), "not every drive is in QUICK STOP ACTIVE"),
        (_box(False, "QUICK STOP ACTIVE", "QUICK STOP ACTIVE"), "the box does not say it holds"),
        (_box(True, "QUICK STOP ACTIVE", "QUICK STOP ACTIVE", can_ok=False), "the box reports CAN down"),
        (_box(True, "QUICK STOP ACTIVE", "QUICK STOP ACTIVE", enabled=True), "the box says its drives are enabled"),
    ]:
        found = rs232_found(*answer)
        assert found.verdict == UNCONFIRMED and says in found.text, (found, says)


def test_the_deadline_counts_the_plants_own_cycles_so_a_stalled_plant_blames_no_one():
    """Commands answer the plant's states: a plant that stalls publishes none, and its cycle clock
    stands still with it. Exactly 3 cycles (float products of the period) is still fresh; the 4th trips."""
    clock = CycleClock(PERIOD)
    e = Engagement.for_period(PERIOD)
    for _ in range(7):
        clock.tick()
    assert e.arm(clock())[0]
    for _ in range(3):
        clock.tick()
        assert e.check(clock()) is None, f"tripped after {clock.cycles - 7} cycles"
    assert e.command(clock())  # the answer to the third state
    # The plant itself stalls, for however long: its checks see no cycle go by, so no trip.
    assert e.check(clock()) is None and e.check(clock()) is None and e.armed
    for _ in range(3):
        clock.tick()
        assert e.check(clock()) is None
    clock.tick()
    why = e.check(clock())
    assert why is not None and "4 periods" in why and e.deadline_trips == 1
    # The controller returns: ignored, and said (it is not an answer in flight).
    assert not e.command(clock()) and e.ignored_note(clock()) == f"command ignored: the plant is HOLDING ({why})"


def test_commands_in_flight_at_a_disarm_are_ignored_without_a_word():
    clock = CycleClock(PERIOD)
    e = Engagement.for_period(PERIOD)
    assert e.arm(clock())[0] and e.command(clock())
    e.disarm("driver_node stopping")
    for _ in range(3):  # answers to states from before the disarm
        clock.tick()
        assert not e.command(clock()) and e.ignored_note(clock()) is None
    clock.tick()
    assert not e.command(clock()) and "driver_node stopping" in e.ignored_note(clock())
    assert e.ignored == 4


def test_engagement_deadline_must_be_positive():
    with pytest.raises(ValueError, match="deadline_s"):
        Engagement(deadline_s=0.0)


def test_position_limit_removes_outward_torque_only():
    f = CommandFilter(_limits())
    f.submit([5.0, -3.0])
    r = f.step(armed=True, q=[2.6, -2.1])
    assert r.torque == [0.0, 0.0] and len(r.events) == 2
    f.submit([-5.0, 3.0])
    assert f.step(armed=True, q=[2.6, -2.1]).torque == [-5.0, 3.0]


def test_the_predictive_stop_names_a_joint_that_could_no_longer_stop_inside():
    lim = _limits(stop_deceleration=(25.0, 40.0), stop_lag_s=0.1)
    names = ["joint1", "joint2"]
    # joint1 0.5 rad below its 2.5 rad limit at 3 rad/s: 0.3 rad in the lag, 0.18 braking: inside, just.
    assert predicted_stop(lim, [2.0, 0.0], [3.0, 0.0], names) is None
    why = predicted_stop(lim, [2.0, 0.0], [3.5, 0.0], names)  # 0.35 + 0.245: past it
    assert why is not None and why.startswith("joint1 at 2.000 rad moving +3.50 rad/s would stop at 2.60 rad, "
                                              "past limits.position_max 2.5 rad")
    why = predicted_stop(lim, [0.0, -1.5], [0.0, -4.0], names)  # the lower limit, on joint2: 0.4 + 0.2 past
    assert why is not None and "joint2" in why and "limits.position_min -2 rad" in why
    assert predicted_stop(lim, [2.0, 0.0], [-6.0, 0.0], names) is None  # moving in, however fast
    assert predicted_stop(lim, [2.6, 0.0], [1.0, 0.0], names) is None  # outside: the outward-torque rule's
    assert predicted_stop(lim, [2.0, 0.0], [math.nan, 0.0], names) is None
    assert predicted_stop(_limits(), [2.0, 0.0], [6.0, 0.0], names) is None  # the rule off
    with pytest.raises(ValueError, match="stop_deceleration"):
        _limits(stop_deceleration=(25.0, 0.0))


def test_the_stops_lag_is_two_periods_and_the_lines_wire_time():
    from uwarm_core.config import load_params

    root = Path(__file__).resolve().parents[1] / "config"
    p = load_params([root / "arm.yaml", root / "driver.yaml"], "driver_node")
    lim, _ = limits_from_params(p, 2, 0.05)
    assert lim.lag_s == pytest.approx(0.1) and lim.stop_deceleration == (25.0, 40.0)
    assert lim.with_link(0.0).lag_s == pytest.approx(0.1)  # CAN: no wire time worth counting
    assert lim.with_link(rs232.answer_time(9600)).lag_s == pytest.approx(0.1 + (12 + 24) * 10 / 9600)
    given = limits_from_params({**p, "limits.stop_lag_s": 0.3}, 2, 0.05)[0]
    assert given.lag_s == 0.3 and given.with_link(rs232.answer_time(9600)).lag_s == 0.3  # a person's value stays
    assert limits_from_params({**p, "limits.predictive_stop": False}, 2, 0.05)[0].stop_deceleration is None
    with pytest.raises(Exception, match=r"limits\.stop_deceleration"):
        limits_from_params({**p, "limits.stop_deceleration": [25.0, -1.0]}, 2, 0.05)


@pytest.mark.parametrize(("predictive", "delay", "stale", "baud"), [
    (True, 0.005, 0, None), (True, 0.038, 0, 9600), (True, 0.05, 1, 7200), (False, 0.005, 0, None)])
def test_a_runaway_controller_is_held_inside_the_limits_by_the_predictive_stop(predictive, delay, stale, baud):
    """A controller stuck at full torque towards joint 1's limit, on the simulated arm in water (the sim's
    plant, its drives' own hold): the driver's rules as driver_node applies them each period, on a state
    ``stale`` periods old and a command taking ``delay`` to act, over RS232 at ``baud`` (9600: the paper's line;
    7200: one whose every state goes out a cycle late). Cutting the outward torque at the limit lets the arm
    coast past it by radians; the predictive stop holds it inside."""
    from uwarm_lab.offline import sim_params
    from uwarm_sim.plant import make_plant

    root = Path(__file__).resolve().parents[1] / "config"
    from uwarm_core.config import load_params

    p = load_params([root / "arm.yaml", root / "driver.yaml"], "driver_node")
    link = rs232.answer_time(baud) if baud else 0.0
    lim = limits_from_params({**p, "limits.predictive_stop": predictive}, 2, PERIOD)[0].with_link(link)
    plant = make_plant({**sim_params(root, "paper_nominal"), "actuators.command_delay_s": delay,
                        "initial_position": [1.2, 0.0]})
    f, eng = CommandFilter(lim), Engagement.for_period(PERIOD)
    assert eng.arm(0.0)[0]
    states, q1_max, stopped = [(list(plant.q), list(plant.dq))], -math.inf, None
    for k in range(80):
        q, dq = states[max(0, len(states) - 1 - stale)]
        if eng.armed and predicted_stop(lim, q, dq, ["joint1", "joint2"]) is not None:
            eng.disarm("position limit", k * PERIOD)
            stopped = k
        if eng.holding and not plant.drive_hold.any:  # the stop reaches the drives with the next frame
            for j in range(2):
                plant.drive_hold.engage(j, plant.q[j])
        f.submit([28.0, 0.0])
        plant.step(f.step(eng.armed, q).torque, PERIOD)
        states.append((list(plant.q), list(plant.dq)))
        q1_max = max(q1_max, plant.q[0])
    top = lim.position_max[0]
    if predictive:
        assert stopped is not None and eng.holding
        assert q1_max < top, (q1_max, top)  # inside: 1.91 rad (5 ms), 1.65 (9600 bps), 1.94 (7200, a state late)
    else:
        assert stopped is None and q1_max > top + 1.0, q1_max  # the outward-torque cut alone: coasting


def test_limits_validation():
    with pytest.raises(ValueError):
        _limits(torque=(28.0,))
    with pytest.raises(ValueError):
        _limits(position_min=(3.0, -2.0))
    with pytest.raises(ValueError):
        _limits(rate=(0.0, 1.0))


def test_arming_state_machine():
    a = Engagement.for_period(PERIOD)
    assert a.state == DISARMED and not a.armed
    assert a.arm(0.0, ready=False)[0] is False and a.state == DISARMED
    assert a.arm(0.0)[0] and a.state == ARMED
    assert a.fault("joint1", 0x2310, "over-current")
    assert a.state == FAULT and not a.armed
    ok, msg = a.arm(0.0)
    assert not ok and "0x2310" in msg and "over-current" in msg
    assert not a.fault("joint1", 0x2310, "again")  # idempotent
    a.fault("can", 0, "bus off")
    assert not a.clear_fault("joint1") and a.state == FAULT  # the bus fault is still there
    assert a.clear_fault("can") and a.state == DISARMED  # cleared, but not re-armed by itself
    assert a.arm(0.0)[0]
    a.disarm("requested")
    assert a.state == HOLDING  # a stop holds first (test_a_stop_holds_then_torque_goes_off_...)


def test_driver_limits_default_to_the_arms_and_stricter_ones_are_reported():
    from uwarm_core.config import load_params

    root = Path(__file__).resolve().parents[1] / "config"
    p = load_params([root / "arm.yaml", root / "driver.yaml"], "driver_node")
    limits, warnings = limits_from_params(p, 2, 0.05)
    assert limits.torque == tuple(p["arm.torque_limit"]) and limits.rate == tuple(p["arm.torque_rate_limit"])
    assert warnings == []
    # Stricter while commissioning: allowed, and said (naming both keys).
    limits, warnings = limits_from_params({**p, "limits.torque_rate": [100.0, 110.0]}, 2, 0.05)
    assert limits.rate == (100.0, 110.0)
    assert len(warnings) == 1 and "limits.torque_rate" in warnings[0] and "arm.torque_rate_limit" in warnings[0]
    # Looser than the arm is allowed too (the arm's limit still holds in every controller), silently.
    assert limits_from_params({**p, "limits.torque": [30.0, 12.0]}, 2, 0.05)[1] == []
    with pytest.raises(Exception, match=r"limits\.torque_rate\[1\]"):
        limits_from_params({**p, "limits.torque_rate": [100.0, -1.0]}, 2, 0.05)


def test_middleware_defaults_apply_before_init_and_yield_to_the_environment(monkeypatch):
    from uwarm_ros import rosutil

    monkeypatch.delenv("RMW_FASTRTPS_PUBLICATION_MODE", raising=False)
    monkeypatch.delenv("FASTDDS_BUILTIN_TRANSPORTS", raising=False)
    rosutil.middleware_env()
    import os

    assert os.environ["RMW_FASTRTPS_PUBLICATION_MODE"] == "ASYNCHRONOUS"
    assert os.environ["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    monkeypatch.setenv("RMW_FASTRTPS_PUBLICATION_MODE", "SYNCHRONOUS")
    monkeypatch.setenv("FASTDDS_BUILTIN_TRANSPORTS", "DEFAULT")
    rosutil.middleware_env()
    assert os.environ["RMW_FASTRTPS_PUBLICATION_MODE"] == "SYNCHRONOUS"  # the user's choice wins
    assert os.environ["FASTDDS_BUILTIN_TRANSPORTS"] == "DEFAULT"


_SHM_PROBE = """
import sys, time
from uwarm_ros.rosutil import init_rclpy
import rclpy
from std_msgs.msg import String
init_rclpy()
node = rclpy.create_node("shm_probe")
pub = node.create_publisher(String, "/shm_probe", 10)
for _ in range(20):
    pub.publish(String(data="x"))
    time.sleep(0.02)
print("ready", flush=True)
sys.stdin.readline()
"""


@pytest.mark.parametrize("discovery, transports, uses_shm", [
    ("SUBNET", None, False),  # the default range: init_rclpy's UDPv4 applies
    ("SUBNET", "DEFAULT", True),  # the control case: Fast DDS's own default has shared memory
    ("LOCALHOST", None, True),  # rmw_fastrtps builds its own transports for LOCALHOST, SHM included
    ("suite", None, False),  # what the tests run: support.LOCALHOST_DDS (config/dds/localhost_udp.xml)
])
def test_a_uwarm_process_talks_without_fast_dds_shared_memory(discovery, transports, uses_shm, tmp_path):
    """init_rclpy's UDPv4-only default reaches Fast DDS: the process maps no Fast DDS shared-memory
    segment, unless the environment says otherwise (a transport choice, or the LOCALHOST range)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from support import LOCALHOST_DDS

    env = {k: v for k, v in os.environ.items() if k not in ("FASTDDS_BUILTIN_TRANSPORTS", *LOCALHOST_DDS)}
    env.update(LOCALHOST_DDS if discovery == "suite" else {"ROS_AUTOMATIC_DISCOVERY_RANGE": discovery})
    if transports:
        env["FASTDDS_BUILTIN_TRANSPORTS"] = transports
    proc = subprocess.Popen([sys.executable, "-c", _SHM_PROBE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        maps = Path(f"/proc/{proc.pid}/maps").read_text()
    finally:
        _, err = proc.communicate("\n", timeout=20)
    segments = {ln.split()[-1] for ln in maps.splitlines() if "/dev/shm/fastrtps_" in ln}
    assert bool(segments) is uses_shm, segments
    assert "XMLPARSER" not in err, err[-2000:]  # the discovery profile (ours or the suite's) loaded as written


def test_every_process_loads_the_discovery_profile_and_the_suites_profile_agrees(monkeypatch):
    """init_rclpy names uwarm_ros/fastdds_discovery.xml as Fast DDS's default profile (unless the
    environment names one), and the tests' localhost profile has the same <discovery_config>:
    announcements every 0.5 s, not Fast DDS's 3 s (docs/decisions.md, "Discovery timing")."""
    import os
    import xml.etree.ElementTree as ET
    from pathlib import Path

    from support import LOCALHOST_DDS

    from uwarm_ros import rosutil

    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    rosutil.middleware_env()
    ours = Path(os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert ours == rosutil.FASTDDS_PROFILE and ours.is_file()
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/elsewhere.xml")
    rosutil.middleware_env()
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/elsewhere.xml"  # the user's choice wins

    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}

    def discovery(path: Path) -> ET.Element:
        found = ET.parse(path).getroot().findall(".//d:participant[@is_default_profile='true']//d:discovery_config", ns)
        assert len(found) == 1, path
        return found[0]

    def canonical(el: ET.Element) -> list[tuple[str, str]]:
        return [(e.tag, (e.text or "").strip()) for e in el.iter()]

    mine, suite = discovery(ours), discovery(Path(LOCALHOST_DDS["FASTRTPS_DEFAULT_PROFILES_FILE"]))
    assert canonical(mine) == canonical(suite)
    period = mine.find("d:leaseAnnouncement", ns)
    assert period is not None
    seconds = int(period.findtext("d:sec", "0", ns)) + int(period.findtext("d:nanosec", "0", ns)) / 1e9
    assert 0 < seconds < 3.0, seconds


# ----------------------------------------------------------------------------- the driver's lifecycle
def test_the_driver_lifecycle_names_ros2_controls_states_and_refuses_a_wrong_step():
    from uwarm_driver.lifecycle import ACTIVE, FINALIZED, INACTIVE, NOT_UP, UNCONFIGURED, Lifecycle, LifecycleError

    life = Lifecycle(grace_s=10.0, now=100.0)
    assert life.state == UNCONFIGURED and not life.up and life.ready() == (False, NOT_UP)
    assert life.in_grace and not life.starting  # the grace runs from construction; starting needs the transport
    with pytest.raises(LifecycleError, match="unconfigured -> active"):
        life.activate()
    life.configured()
    assert life.state == INACTIVE and life.up and life.ready()[0] and life.starting
    assert life.activate() and life.state == ACTIVE
    assert not life.grace_over(109.9) and life.grace_over(110.0) and not life.grace_over(111.0)  # said once
    assert not life.in_grace and not life.starting
    life.deactivate()
    assert life.state == INACTIVE and life.up
    life.finalized()
    assert life.state == FINALIZED and not life.up
    with pytest.raises(LifecycleError):
        life.configured()


def test_a_transport_that_did_not_come_up_is_a_fault_that_names_why_and_never_starting():
    from uwarm_driver.lifecycle import FAULT, Lifecycle

    life = Lifecycle(grace_s=10.0, now=0.0)
    life.failed("CAN bus socketcan 'can0' is in use by another master")
    assert life.state == FAULT and not life.up
    assert life.ready() == (False, "CAN bus socketcan 'can0' is in use by another master")
    assert not life.activate() and life.state == FAULT  # the cycle runs on, without a transport
    assert life.in_grace and not life.starting  # a failed start-up does not clear by itself
    life.deactivate()
    assert life.state == FAULT
    assert not Lifecycle(grace_s=0.0, now=0.0).in_grace  # no grace asked: none


def test_the_papers_line_answers_within_the_cycles_wait_and_a_slower_one_is_said():
    """9600 bps: both frames take 37.5 ms, inside the 42.5 ms the cycle waits: each state goes out in its own cycle;
    so do 38400 bps and CAN (no wire time counted). 7200 bps (50 ms) answers after the wait: every state a cycle
    late, and the driver says so, with what to do."""
    period = 0.05
    assert feedback_wait_s(period) == pytest.approx(0.0425)
    assert rs232.answer_time(9600) == pytest.approx(0.0375)
    for answer in (rs232.answer_time(9600), rs232.answer_time(38400), 0.0):
        assert not states_a_cycle_late(period, answer) and late_warning("rs232", period, answer) is None
    assert states_a_cycle_late(period, rs232.answer_time(7200))
    text = late_warning("rs232", period, rs232.answer_time(7200))
    assert text is not None and "50.0 ms" in text and "cycle late" in text and "--delay-known" in text


def test_uwarm_status_says_a_late_link_in_one_line():
    from uwarm_tools.status import link_line

    text = late_warning("rs232", 0.05, rs232.answer_time(7200))
    seen = {"driver_node": {"values": {"link": text, "link.late": "True"}}, "adrc_node": {"values": {}}}
    assert link_line(seen) == f"LINK (driver_node): {text}"
    assert link_line({"driver_node": {"values": {"link": "answers within the cycle", "link.late": "False"}}}) is None
    assert link_line({"sim_node": {"values": {}}}) is None
