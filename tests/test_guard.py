"""The limit-cycle rule online and offline (uwarm_control.limit_cycle) and the loop's guard
(uwarm_control.guard, in ControlLoop), without ROS: the online counter agrees with the study's
classifier on the same torque series; the loop's reactions (fallback bumpless, hold, disarm,
escalation, release) on a cycling torque; invalid guard settings refused with key and range."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from uwarm_control.guard import FALLBACK_OMEGA_C, FALLBACK_OMEGA_O
from uwarm_control.limit_cycle import LC_REVERSALS, LC_STEP, LC_WINDOW_S, ReversalCounter, window_samples
from uwarm_control.loop_runner import ControlLoop
from uwarm_control.margins import controller_margins, holds, summary
from uwarm_core.config import ConfigError, load_params
from uwarm_core.engagement import ARMED, DISARMED
from uwarm_lab.offline import Run

from uwarm_lab import robustness

ROOT = Path(__file__).resolve().parents[1]
LIMIT = (28.0, 11.0)
DT = 0.05
P_NS = 50_000_000
J = ["joint1", "joint2"]


def _oracle(tau: np.ndarray, limit: Any) -> list[int]:
    """The study's rule written independently (numpy, the whole series as one window)."""
    out = []
    for j, lim in enumerate(limit):
        d = np.diff(tau[:, j])
        big = np.abs(d) >= LC_STEP * lim
        out.append(int(np.count_nonzero(big[:-1] & big[1:] & (np.sign(d[:-1]) != np.sign(d[1:])))))
    return out


def _series(seed: int, n: int = 400) -> np.ndarray:
    """Smooth tracking torque, with bursts of cycling (positive cases) or small chatter (negative)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    tau = np.stack((5 * np.sin(0.025 * k + seed), np.cos(0.04 * k)), axis=1)
    for _ in range(rng.integers(0, 4)):
        j, a, length = rng.integers(0, 2), rng.integers(0, n - 20), rng.integers(5, 120)
        amp = rng.choice([0.02, 0.3, 1.0]) * LIMIT[j]  # below, near and at the rule's step
        tau[a:a + length, j] += amp * np.where(np.arange(min(length, n - a)) % rng.integers(2, 5) == 0, 1.0, -1.0)
    return tau


@pytest.mark.parametrize("seed", range(40))
def test_online_counter_agrees_with_the_study_on_the_same_torque(seed: int) -> None:
    tau = _series(seed)
    n = tau.shape[0]
    run = Run(t=np.arange(n + 1) * DT, q=np.zeros((n + 1, 2)), qd=np.zeros((n + 1, 2)), tau=tau)
    window = window_samples(LC_WINDOW_S, DT)
    counter = ReversalCounter(LIMIT, LC_STEP, window)
    for k in range(n):
        counts = counter.push(tau[k])
        # At every sample: the online window equals the rule over the last `window` samples.
        np.testing.assert_array_equal(counts, _oracle(tau[max(0, k + 1 - window):k + 1], LIMIT))
    # At the run's end: the same counts as the study's classifier, and the same verdict.
    _, facts = robustness.classify(run, LIMIT)
    assert facts["torque_reversals"] == [int(c) for c in counts]
    assert (max(counts) >= LC_REVERSALS) == (robustness.classify(run, LIMIT)[0] == "limit-cycled")


def test_both_cases_occur_among_the_agreement_series() -> None:
    verdicts = {robustness.classify(Run(t=np.arange(401) * DT, q=np.zeros((401, 2)), qd=np.zeros((401, 2)),
                                        tau=_series(s)), LIMIT)[0] for s in range(40)}
    assert {None, "limit-cycled"} <= verdicts


def test_counter_forgets_samples_older_than_its_window() -> None:
    c = ReversalCounter(LIMIT, LC_STEP, 10)
    bang = [(28.0, 0.0), (-28.0, 0.0)]
    for k in range(10):
        c.push(bang[k % 2])
    assert c.counts.tolist() == [8, 0]  # 10 samples hold 8 reversals
    for _ in range(9):
        c.push((0.0, 0.0))
    assert c.counts.tolist() == [0, 0]
    with pytest.raises(ValueError, match="window = 2"):
        ReversalCounter(LIMIT, LC_STEP, 2)


# --------------------------------------------------------------------------- the loop's guard


@pytest.fixture(scope="module")
def params() -> dict[str, Any]:
    files = [ROOT / "config" / f"{f}.yaml" for f in ("arm", "adrc", "pd_fl", "csmc", "pid_fl", "pid")]
    return {**load_params(files, "adrc_node"), "reference_sync": "exact"}


class Loop:
    """A runner fed a state and its reference each period; ``bang`` drives the arm so that the law's
    torque alternates (a constructed cycle: the state jumps back and forth around the reference)."""

    def __init__(self, params: dict[str, Any], **overrides: Any) -> None:
        self.events: list[tuple[str, str]] = []
        self.r = ControlLoop({**params, **overrides}, on_event=lambda lvl, txt: self.events.append((lvl, txt)),
                             warm_up=False)
        self.r.on_engagement(ARMED, 1, "test")
        self.k = 0

    def step(self, q: list[float], qd: list[float] = (1.2, 0.3)) -> Any:
        stamp = self.k * P_NS
        self.k += 1
        self.r.on_reference(stamp, J, list(qd), [0.0, 0.0], [0.0, 0.0])
        return self.r.on_state(stamp, J, q, [0.0, 0.0], [0.0, 0.0], stamp)

    def bang(self, n: int, amp: float = 0.3) -> list[Any]:
        return [self.step([1.2 + (amp if self.k % 2 else -amp), 0.3]) for _ in range(n)]

    def bang_until_detected(self, most: int = 80) -> list[Any]:
        """The constructed cycle until the guard's first detection, then one sample more."""
        cmds = []
        while self.r.guard.detections == 0 and len(cmds) < most:
            cmds += self.bang(1)
        return cmds + self.bang(1)

    def texts(self, level: str) -> list[str]:
        return [t for lvl, t in self.events if lvl == level]


def _first_reaction(cmds: list[Any]) -> int:
    return next(i for i, c in enumerate(cmds) if c is None or c.kind != "law" or c.controller != cmds[0].controller)


def test_a_cycle_is_detected_within_the_window_and_the_fallback_takes_over_bumpless(params):
    lp = Loop(params, **{"guard.reaction": "fallback"})
    assert lp.r.status()["guard"] == "watching"
    cmds = lp.bang_until_detected()
    cmds += [lp.step([1.2, 0.3])]
    st = lp.r.status()
    assert st["guard"] == "fallback" and st["guard.detections"] == 1
    k = round(float(st["guard.last_stamp_s"]) / DT)
    assert k + 1 <= window_samples(2.0, DT)  # within guard.window_s (2 s) of the first reversal (sample 1)
    assert any("torque limit cycle on joint1" in t and "fallback gains take over (bumpless)" in t
               for t in lp.texts("error"))
    # The sample after the detection is the fallback's first: reset_bumpless makes it the last command.
    np.testing.assert_allclose(cmds[k + 1].effort, cmds[k].effort, rtol=0, atol=1e-9)
    assert cmds[k + 2].effort != cmds[k + 1].effort  # and from there the fallback law moves it
    assert lp.r.health()[0] == 1 and "torque limit cycle" in lp.r.health()[1]  # WARN
    assert list(lp.r.controller.config.eso_omega_o) == list(FALLBACK_OMEGA_O)
    assert list(lp.r.controller.config.law_omega_c) == list(FALLBACK_OMEGA_C)


def test_hold_keeps_the_reference_where_it_was_and_releases_at_the_next_arming(params):
    lp = Loop(params)  # the default reaction: hold
    assert lp.r.guard.config.reaction == "hold"
    lp.bang_until_detected()
    st = lp.r.status()
    assert st["guard"] == "hold"
    held = lp.r.reactions.held
    assert held is not None and held[0].tolist() == [1.2, 0.3] and not held[1].any() and not held[2].any()
    # References that move on are not followed while holding: the command is the held one's.
    a = lp.step([1.2, 0.3], qd=(2.0, 1.0))
    b = Loop(params)
    b.bang_until_detected()
    c = b.step([1.2, 0.3], qd=(1.2, 0.3))
    np.testing.assert_array_equal(a.effort, c.effort)
    # A new arming: the tuned gains again, the guard watching.
    lp.r.on_engagement(DISARMED, 1, "test")
    lp.r.on_engagement(ARMED, 2, "test")
    assert lp.r.status()["guard"] == "watching" and lp.r.reactions.held is None
    cmd = lp.step([1.2, 0.3])
    assert cmd is not None and list(lp.r.controller.config.law_omega_c) == params["law.omega_c"]
    assert any("armed again: the reaction 'hold' ends" in t for t in lp.texts("info"))


def test_disarm_commands_zero_once_then_nothing_until_armed_again(params):
    lp = Loop(params, **{"guard.reaction": "disarm"})
    cmds = lp.bang(60)
    i = _first_reaction(cmds)
    assert cmds[i].kind == "zero" and cmds[i].effort == (0.0, 0.0)
    assert all(c is None for c in cmds[i + 1:])  # silence: the plant's command deadline disarms it
    assert lp.r.health()[0] == 2 and lp.r.status()["guard"] == "disarm"
    assert any("stopped commanding; the plant's command deadline disarms it" in t for t in lp.texts("error"))
    ok, _ = lp.r.propose({"law.omega_c": [10.0, 10.0]})
    assert ok and lp.step([1.2, 0.3]) is None  # a parameter change does not bring the torque back
    lp.r.on_engagement(DISARMED, 1, "command deadline")
    lp.r.on_engagement(ARMED, 2, "test")
    assert lp.step([1.2, 0.3]) is not None and lp.r.status()["guard"] == "watching"


def test_a_detection_under_the_reaction_escalates(params):
    lp = Loop(params, **{"guard.reaction": "fallback"})
    lp.bang_until_detected()
    assert lp.r.status()["guard"] == "fallback"
    # The take-over's transient is the new law's: a window of grace, not counted.
    lp.bang(window_samples(2.0, DT) - 1, amp=0.6)
    assert lp.r.status()["guard"] == "fallback" and lp.r.status()["guard.reversals"] == [0, 0]
    lp.bang(200, amp=0.6)  # the constructed cycle goes on under the fallback too
    assert lp.r.status()["guard"] in ("hold", "disarm")
    assert lp.r.status()["guard.detections"] >= 2
    assert any("again under 'fallback'" in t for t in lp.texts("error"))


def test_a_parameter_change_releases_fallback_and_hold(params):
    lp = Loop(params, **{"guard.reaction": "hold"})
    lp.bang_until_detected()
    assert lp.r.status()["guard"] == "hold"
    ok, why = lp.r.propose({"law.omega_c": [10.0, 10.0]})
    assert ok, why
    assert lp.r.status()["guard"] == "watching" and lp.r.reactions.held is None
    lp.step([1.2, 0.3])
    assert list(lp.r.controller.config.law_omega_c) == [10.0, 10.0]  # the person's gains, not the fallback


def test_no_detection_while_tracking_smoothly_or_when_off(params):
    lp = Loop(params)
    for k in range(200):
        lp.step([1.2 + 0.01 * np.sin(0.1 * k), 0.3])
    assert lp.r.status()["guard"] == "watching" and lp.r.status()["guard.detections"] == 0
    off = Loop(params, **{"guard.enabled": False})
    off.bang(100)
    assert off.r.status()["guard"] == "off" and off.r.status()["guard.detections"] == 0


@pytest.mark.parametrize(("key", "value", "match"), [
    ("guard.reaction", "drop", "guard.reaction"),
    ("guard.window_s", 0.0, r"guard.window_s.*allowed range \[0.2, 30\]"),
    ("guard.reversals", 50, r"'guard.reversals' = 50 is out of range; allowed range \[2, 38\]"),
    ("guard.fallback.law.omega_c", [-1.0, 5.0], "guard.fallback.law.omega_c"),
])
def test_invalid_guard_settings_are_refused_with_the_key(params, key, value, match):
    with pytest.raises(ConfigError, match=match):
        ControlLoop({**params, key: value}, warm_up=False)
    lp = Loop(params)
    ok, why = lp.r.propose({key: value})
    assert not ok and key in why


def test_the_fallback_holds_the_loops_delay_plus_a_period_or_is_refused(params):
    """A safety net must hold where the running gains may not: the default fallback's linear loop holds
    every delay from none to the loop's model plus a period, the 46 ms commissioning's too (96 ms: as a line
    whose every state goes out a cycle late gives); a faster set that holds less is refused, with its keys."""
    for delay in (0.015, 0.046):
        p = {**params, "loop.command_delay_s": delay}
        law = ControlLoop(p, warm_up=False).laws.fallback(p)
        assert holds(law, np.arange(0.0, delay + DT + 1e-4, 1e-3))
    assert summary(controller_margins(law, 0.0))["delay_range_ms"][1] > 1e3 * (0.046 + DT)
    fast = {"guard.fallback.eso.omega_o": [80.0, 80.0], "guard.fallback.law.omega_c": [5.0, 5.0]}
    with pytest.raises(ConfigError, match=r"guard.fallback.eso.omega_o.*must hold every command delay of 0-65 ms "
                                          r"\(loop.command_delay_s plus one period\), its linear loop holds 0-37"):
        ControlLoop({**params, **fast}, warm_up=False)
    ok, why = Loop(params).r.propose(fast)  # at run time too: refused, the running set kept
    assert not ok and "must hold every command delay" in why
    p = {**params, "loop.command_delay_s": 0.1}  # a delay the default fallback cannot cover
    with pytest.raises(ConfigError, match=r"0-150 ms .* holds 0-109.9"):
        ControlLoop(p, warm_up=False)


def test_the_running_sets_observer_order_never_reaches_the_fallback(params):
    lp = Loop(params, **{"guard.reaction": "fallback", "eso.order": 4, "loop.command_delay_s": 0.046})
    assert lp.r.controller.config.eso_order == 4
    lp.bang_until_detected()
    assert lp.r.status()["guard"] == "fallback" and lp.r.controller.config.eso_order == 3


def test_uwarm_status_says_the_guard_in_one_line(params):
    from uwarm_core.loop_stats import render_values
    from uwarm_tools.status import guard_line

    lp = Loop(params)
    seen = {"adrc_node": {"values": dict(render_values(lp.r.status()))}, "sim_node": {"values": {"rate_hz": "20"}}}
    assert guard_line(seen) == ("guard (adrc_node): watching, 0 detection(s); rule 8 reversals in 2 s, now [0, 0]; "
                                "reaction hold")
    lp.bang_until_detected()
    seen["adrc_node"]["values"] = dict(render_values(lp.r.status()))
    line = guard_line(seen)
    assert line.startswith("guard (adrc_node): hold, 1 detection(s)") and "; last: guard: torque limit cycle" in line
    assert "\n" not in line
    assert guard_line({"sim_node": {"values": {}}}) is None
