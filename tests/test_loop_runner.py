"""The control loop as a pure runner (uwarm_control.loop_runner), without ROS: reference matching,
pending states, staleness, engagement, bumpless changes, new runs, resends and refused states.

Each expectation is computed independently: a fresh controller of the project's files, reset where
the runner should have reset it, must give the runner's command to the last bit."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from uwarm_control.controllers import make_controller
from uwarm_control.loop_runner import Command, ControlLoop
from uwarm_core.config import load_params
from uwarm_core.engagement import ARMED, DISARMED

ROOT = Path(__file__).resolve().parents[1]
J = ["joint1", "joint2"]
DT = 0.05
NS = 1_000_000_000
P_NS = 50_000_000  # one period in ns
Z = [0.0, 0.0]


@pytest.fixture(scope="module")
def params() -> dict[str, Any]:
    return load_params([ROOT / "config" / f"{f}.yaml" for f in ("arm", "adrc", "pd_fl", "csmc")], "adrc_node")


@pytest.fixture(scope="module")
def step(params: dict[str, Any]) -> np.ndarray:
    return np.asarray(params["arm.torque_rate_limit"]) * DT  # the slew limit per period, N m


class Loop:
    """A runner with a recorded event log and a steady clock of the test's own."""

    def __init__(self, params: dict[str, Any], armed: bool = True, **overrides: Any) -> None:
        self.events: list[tuple[str, str]] = []
        self.readies = 0
        self.t = 100.0
        self.r = ControlLoop({**params, **overrides}, on_event=lambda lvl, txt: self.events.append((lvl, txt)),
                             on_ready=self._ready, steady=lambda: self.t, warm_up=False)
        if armed:
            self.r.on_engagement(ARMED, 1, "test")

    def _ready(self) -> None:
        self.readies += 1

    def ref(self, stamp: int, qd: list[float], dqd: list[float] = Z, ddqd: list[float] = Z,
            names: list[str] = J) -> Command | None:
        return self.r.on_reference(stamp, names, qd, dqd, ddqd)

    def state(self, stamp: int, q: list[float], dq: list[float] = Z, effort: list[float] | None = None,
              names: list[str] = J, now: int | None = None) -> Command | None:
        return self.r.on_state(stamp, names, q, dq, Z if effort is None else effort,
                               stamp if now is None else now, received_s=stamp / NS)

    def texts(self, level: str | None = None) -> list[str]:
        return [t for lvl, t in self.events if level is None or lvl == level]


def fresh(params: dict[str, Any], q: Any, dq: Any, qd: Any, dqd: Any = Z, ddqd: Any = Z,
          name: str = "adrc") -> np.ndarray:
    """A new controller's first command at this state: one reset from here, nothing integrated."""
    law = make_controller(name, params, DT)
    law.reset(q)
    return law.update(q, dq, qd, dqd, ddqd, applied=np.zeros(2))


def test_exact_waits_for_the_reference_of_the_states_instant(params):
    lp = Loop(params, reference_sync="exact")
    assert lp.ref(0, [1.2, 0.3]) is None  # no state yet
    assert lp.state(P_NS, [1.15, 0.28]) is None  # a reference of another instant does not answer it
    assert lp.ref(2 * P_NS, [1.2, 0.3]) is None  # nor does a later one
    cmd = lp.ref(P_NS, [1.25, 0.31])  # its own instant: answered at once, stamped as the state
    assert cmd is not None and cmd.kind == "law" and cmd.stamp_ns == P_NS and cmd.seq == 1
    np.testing.assert_array_equal(cmd.effort, fresh(params, [1.15, 0.28], Z, [1.25, 0.31]))
    assert cmd.received_s == pytest.approx(P_NS / NS)


def test_latest_extrapolates_the_newest_reference_not_after_the_state(params):
    lp = Loop(params, reference_sync="latest")
    q = [1.15, 0.28]
    assert lp.state(10 * P_NS, q) is None  # no reference yet: pending
    assert lp.ref(11 * P_NS, [9.0, 9.0]) is None  # after the state: not used
    qd, dqd, ddqd = np.array([1.2, 0.3]), np.array([0.4, -0.2]), np.array([1.0, 2.0])
    cmd = lp.ref(8 * P_NS, list(qd), list(dqd), list(ddqd))
    assert cmd is not None and cmd.stamp_ns == 10 * P_NS
    h = 2 * DT  # extrapolated over the 0.1 s from the reference to the state
    want = fresh(params, q, Z, qd + dqd * h + 0.5 * ddqd * h * h, dqd + ddqd * h, ddqd)
    np.testing.assert_array_equal(cmd.effort, want)
    assert not np.allclose(want, fresh(params, q, Z, qd, dqd, ddqd))  # the extrapolation matters here
    # The next state takes the newest reference not after it (11, not 8) and answers at once.
    cmd = lp.state(11 * P_NS, q)
    assert cmd is not None and cmd.stamp_ns == 11 * P_NS and cmd.seq == 2


def test_joints_are_matched_by_name(params):
    a, b = Loop(params), Loop(params)
    a.ref(0, [1.2, 0.3], [0.1, 0.2])
    b.ref(0, [0.3, 1.2], [0.2, 0.1], names=["joint2", "joint1"])
    ca = a.state(0, [1.1, 0.2], [0.05, 0.0], effort=[1.0, 0.5])
    cb = b.state(0, [0.2, 1.1], [0.0, 0.05], effort=[0.5, 1.0], names=["joint2", "joint1"])
    assert ca is not None and cb is not None and ca.effort == cb.effort
    assert b.ref(P_NS, [1.0, 1.0], names=["joint1", "joint3"]) is None
    assert any("ignored; expected ['joint1', 'joint2']" in t for t in b.texts("warning"))


def test_ready_once_a_state_and_a_reference_were_seen(params):
    lp = Loop(params, armed=False)
    lp.state(0, [1.0, 0.2])
    assert not lp.r.ready and lp.readies == 0
    lp.ref(0, [1.0, 0.2])
    lp.ref(P_NS, [1.0, 0.2])
    assert lp.r.ready and lp.readies == 1 and lp.r.status()["ready"] is True


def _run(lp: Loop, k0: int, n: int, q: list[float], qd: list[float]) -> list[Command]:
    out = []
    for k in range(k0, k0 + n):
        lp.ref(k * P_NS, qd)
        cmd = lp.state(k * P_NS, q)
        assert cmd is not None
        out.append(cmd)
        lp.t += DT
        assert lp.r.check_stale(k * P_NS + P_NS // 2, lp.t) is None
    return out


def test_stale_one_zero_command_then_none_until_states_return_then_a_fresh_start(params, step):
    lp = Loop(params)
    q, qd = [1.15, 0.28], [1.2, 0.33]
    _run(lp, 0, 20, q, qd)
    last = 19 * P_NS
    zeros = []
    for i in range(1, 12):  # the states stop; the check keeps running every period
        lp.t += DT
        if (cmd := lp.r.check_stale(last + i * P_NS, lp.t)) is not None:
            zeros.append((i, cmd))
    assert len(zeros) == 1, zeros
    i, zero = zeros[0]
    assert i == 4  # 0.2 s > 3 periods (0.15 s): not at 0.15 s itself
    assert zero.kind == "zero" and zero.effort == (0.0, 0.0) and zero.stamp_ns == last + 4 * P_NS
    assert lp.r.stale and lp.r.health() == (2, "no joint state: not commanding")
    assert any("no joint state for 0.200 s (> 3 periods): commanded zero torque" in t for t in lp.texts("error"))
    # A reference alone does not restart it; a state does, from the new pose and zero torque.
    q2 = [0.9, 0.5]
    assert lp.ref(40 * P_NS, qd) is None
    cmd = lp.state(40 * P_NS, q2)
    assert cmd is not None and not lp.r.stale and "joint states are back: resuming control" in lp.texts("info")
    np.testing.assert_array_equal(cmd.effort, fresh(params, q2, Z, qd))
    assert np.all(np.abs(cmd.effort) <= step + 1e-12)


def test_a_gap_of_the_loops_own_is_not_the_plants(params):
    lp = Loop(params)
    _run(lp, 0, 5, [1.0, 0.2], [1.0, 0.2])
    lp.t += 1.0  # this process was stopped for 1 s: the first check after it only rearms
    assert lp.r.check_stale(4 * P_NS + NS, lp.t) is None
    lp.t += DT
    assert lp.r.check_stale(4 * P_NS + NS + P_NS, lp.t) is not None  # still no state: now it is the plant's


def test_disarmed_no_command_no_windup_and_arming_answers_the_latest_state_at_once(params, step):
    lp = Loop(params, armed=False)
    q, qd = [1.15, 0.28], [1.2, 0.33]  # 0.05 rad off its reference, still, for 1 s
    for k in range(20):
        assert lp.ref(k * P_NS, qd) is None
        qk = [q[0] + 0.001 * k, q[1]]  # drifting a little: each state re-initializes the observer there
        assert lp.state(k * P_NS, qk if k < 19 else q) is None
        s = lp.r.internals()
        assert s is not None and s.z1.tolist() == (qk if k < 19 else q) and not s.z3.any()
        lp.t += DT
        assert lp.r.check_stale(k * P_NS + P_NS // 2, lp.t) is None  # never stale while disarmed
    assert lp.r.health() == (0, "plant unknown: not commanding")
    cmd = lp.r.on_engagement(ARMED, 1, "requested")  # no state needed: the latest is answered now
    assert cmd is not None and cmd.stamp_ns == 19 * P_NS and cmd.seq == 1
    np.testing.assert_array_equal(cmd.effort, fresh(params, q, Z, qd))  # nothing integrated while disarmed
    assert np.all(np.abs(cmd.effort) <= step + 1e-12) and any(cmd.effort)
    assert "plant armed (epoch 1): taking over from zero torque where the arm is" in lp.texts("info")
    efforts = [cmd.effort] + [c.effort for c in _run(lp, 20, 10, q, qd)]
    assert np.all(np.abs(np.diff(np.array([Z, *efforts]), axis=0)) <= step + 1e-9)
    # Disarmed again: silence, and the next state is followed, not answered.
    assert lp.r.on_engagement(DISARMED, 1, "requested") is None
    assert "plant DISARMED (requested): not commanding; following the measured state" in lp.texts("info")
    for k in range(30, 40):  # 0.5 s of disarmed states: the plant is alive, nothing is stale
        lp.ref(k * P_NS, qd)
        assert lp.state(k * P_NS, q) is None
    assert lp.r.on_engagement(ARMED, 2) is not None
    lp.t += DT
    assert lp.r.check_stale(39 * P_NS + P_NS // 2, lp.t) is None  # the armed states of epoch 1 are not its age


def test_a_new_epoch_while_armed_starts_again_from_zero_torque(params, step):
    lp = Loop(params)
    q, qd = [1.15, 0.28], [1.2, 0.33]
    _run(lp, 0, 10, q, qd)
    assert lp.r.on_engagement(ARMED, 1) is None  # the same epoch again (latched, resent): nothing
    cmd = lp.r.on_engagement(ARMED, 2)  # re-armed in between: a fresh start at the latest state
    assert cmd is not None and cmd.stamp_ns == 9 * P_NS
    np.testing.assert_array_equal(cmd.effort, fresh(params, q, Z, qd))


def test_bumpless_switch_continues_from_the_last_command(params):
    lp = Loop(params)
    qd = lambda k: [1.2 + 0.1 * k * DT, 0.3]  # noqa: E731
    q = lambda k: [1.19 + 0.1 * k * DT, 0.29]  # noqa: E731
    before = None
    for k in range(40):
        lp.ref(k * P_NS, qd(k), [0.1, 0.0])
        before = lp.state(k * P_NS, q(k), [0.1, 0.0])
    assert before is not None and before.controller == "adrc"
    assert lp.r.propose({"controller": "pd_fl"}) == (True, "")
    assert lp.r.controller.name == "adrc"  # it takes over at the next sample, not before
    lp.ref(40 * P_NS, qd(40), [0.1, 0.0])
    first = lp.state(40 * P_NS, q(40), [0.1, 0.0])
    assert first is not None and first.controller == "pd_fl"
    np.testing.assert_allclose(first.effort, before.effort, atol=1e-9)  # no jump
    plain = fresh(params, q(40), [0.1, 0.0], qd(40), [0.1, 0.0], name="pd_fl")
    assert np.max(np.abs(plain - before.effort)) > 0.05  # a plain start would have jumped
    assert any("'pd_fl' takes over at the next sample" in t for t in lp.texts("info"))


def test_a_refused_change_names_the_key_and_leaves_the_running_controller_alone(params):
    lp, twin = Loop(params), Loop(params)
    for loop in (lp, twin):
        _run(loop, 0, 10, [1.1, 0.2], [1.2, 0.3])
    running = lp.r.controller
    ok, reason = lp.r.propose({"pd_fl.kp": [-1.0, 100.0]})  # not the active law's key: still checked
    assert not ok and "pd_fl.kp" in reason
    assert any("refused" in t and "pd_fl.kp" in t for t in lp.texts("warning"))
    ok, reason = lp.r.propose({"controller": "magic"})
    assert not ok and "controller" in reason
    ok, reason = lp.r.propose({"loop.rate_hz": 50.0})
    assert not ok and "loop.rate_hz" in reason and "cannot change at run time" in reason
    assert lp.r.controller is running and lp.r.next_controller is None and lp.r.param_changes == 0
    assert lp.r.params["pd_fl.kp"] == params["pd_fl.kp"]
    a, b = _run(lp, 10, 5, [1.1, 0.2], [1.2, 0.3]), _run(twin, 10, 5, [1.1, 0.2], [1.2, 0.3])
    assert [c.effort for c in a] == [c.effort for c in b]  # not even the observer noticed


def test_an_accepted_gain_change_takes_over_bumpless_at_the_next_sample(params):
    lp, twin = Loop(params), Loop(params)
    q, qd = [1.1, 0.2], [1.2, 0.3]
    last = _run(lp, 0, 10, q, qd)[-1]
    _run(twin, 0, 10, q, qd)
    assert lp.r.propose({"rho": 1.3}) == (True, "")
    assert lp.r.params["rho"] == 1.3 and lp.r.param_changes == 1 and lp.r.status()["parameter_changes"] == 1
    law = make_controller("adrc", {**params, "rho": 1.3}, DT)
    law.reset_bumpless(q, Z, np.asarray(last.effort), qd, Z, Z)
    want = law.update(q, Z, qd, Z, Z, applied=np.zeros(2))
    got, unchanged = _run(lp, 10, 1, q, qd)[0], _run(twin, 10, 1, q, qd)[0]
    np.testing.assert_array_equal(got.effort, want)
    assert got.effort != unchanged.effort


def test_accepted_lines_are_throttled_to_one_per_second(params):
    lp = Loop(params)
    for _ in range(5):
        assert lp.r.propose({"rho": 1.1})[0]
        lp.t += 0.1
    lp.t += 1.0
    assert lp.r.propose({"rho": 1.2})[0]
    lines = [t for t in lp.texts("info") if "accepted" in t]
    assert len(lines) == 2 and "(4 more accepted since the last such line)" in lines[1]
    assert lp.r.param_changes == 6


def test_stamp_back_is_a_new_run_references_dropped_controller_reinitialized(params, step):
    lp = Loop(params, reference_sync="latest")
    q, qd = [1.1, 0.2], [1.2, 0.3]
    _run(lp, 0, 20, q, qd)
    errors = lp.r.stats.errors
    q2 = [0.7, 0.6]
    # With the old references kept, the one at 5 periods would answer this state at once.
    assert lp.state(5 * P_NS, q2) is None
    assert any("stamp went back from 0.950 s to 0.250 s: a new run" in t for t in lp.texts("warning"))
    assert lp.r.stats.errors == errors + 1 and not lp.r.refs
    cmd = lp.ref(5 * P_NS, qd)
    assert cmd is not None and cmd.stamp_ns == 5 * P_NS
    np.testing.assert_array_equal(cmd.effort, fresh(params, q2, Z, qd))  # from where the arm is, zero torque
    assert np.all(np.abs(cmd.effort) <= step + 1e-12)


def test_a_resent_stamp_gets_the_same_command_and_steps_the_law_once(params):
    lp, twin = Loop(params), Loop(params)
    calls = 0
    update = lp.r.controller.update

    def counted(*args: Any, **kwargs: Any) -> np.ndarray:
        nonlocal calls
        calls += 1
        return update(*args, **kwargs)

    lp.r.controller.update = counted  # type: ignore[method-assign]
    for loop in (lp, twin):
        loop.ref(0, [1.2, 0.3])
        loop.ref(P_NS, [1.2, 0.3])
    first = lp.state(0, [1.1, 0.2])
    again = lp.state(0, [1.1, 0.2])
    assert first is not None and again is not None and calls == 1
    assert again.kind == "resend" and (again.stamp_ns, again.effort, again.seq) == (first.stamp_ns, first.effort,
                                                                                      first.seq)
    twin.state(0, [1.1, 0.2])
    nxt, want = lp.state(P_NS, [1.11, 0.2]), twin.state(P_NS, [1.11, 0.2])
    assert nxt is not None and want is not None and nxt.effort == want.effort and calls == 2


def test_non_finite_or_incomplete_states_are_refused_and_counted(params):
    lp = Loop(params)
    lp.ref(0, [1.2, 0.3])
    good = lp.state(0, [1.1, 0.2])
    assert good is not None
    assert lp.state(P_NS, [math.nan, 0.2]) is None
    assert lp.state(2 * P_NS, [1.1, 0.2], names=["joint1", "joint9"]) is None
    assert lp.state(3 * P_NS, [1.1], names=J) is None  # fewer positions than names
    assert lp.r.refused == 3 and lp.r.stats.errors == 3 and lp.r.stats.last_error == "joint state refused (#3)"
    assert lp.r.status()["refused_states"] == 3
    warnings = [t for t in lp.texts("warning") if "joint state refused" in t]
    assert len(warnings) == 1 and "(#1)" in warnings[0] and "holding the last command" in warnings[0]
    lp.t += 1.0  # the line again after a second
    assert lp.state(4 * P_NS, [math.inf, 0.2]) is None
    assert [t for t in lp.texts("warning") if "joint state refused" in t][-1].startswith("joint state refused (#4)")
    assert lp.r.last_command == good  # held, nothing computed from them


def test_internals_only_for_adrc(params):
    lp = Loop(params)
    _run(lp, 0, 2, [1.1, 0.2], [1.2, 0.3])
    s = lp.r.internals()
    assert s is not None and s.tau.tolist() == list(lp.r.last_command.effort)
    lp.r.propose({"controller": "csmc"})
    _run(lp, 2, 1, [1.1, 0.2], [1.2, 0.3])
    assert lp.r.controller.name == "csmc" and lp.r.internals() is None


def test_the_offline_run_is_the_loop_a_node_feeds_with_messages():
    """run_scenario drives ControlLoop with the plant's values in the loop's joint order
    (take_state / take_reference); adrc_node feeds it messages (on_state / on_reference: joints by
    name, here listed backwards, every controller hosted). The same plant under the message-fed
    loop gets the offline run's torques to the bit, the encoders and PID-FL's integral included."""
    from uwarm_control.controllers import controller_params
    from uwarm_control.reference_sources import make_analytic
    from uwarm_lab.offline import run_scenario, sim_params
    from uwarm_sim.plant import make_plant

    cfg = ROOT / "config"
    scen = cfg / "scenarios" / "paper_disturbance.yaml"
    sim = {"sensors.enabled": True, "duration_s": 3.0}
    run = run_scenario(cfg, "paper_disturbance", controller="pid_fl", sim_overrides=sim)
    plant = make_plant({**sim_params(cfg, "paper_disturbance"), **sim})
    reference = make_analytic(load_params([cfg / "arm.yaml", cfg / "reference.yaml", scen], "reference_node"))
    loop = ControlLoop({**controller_params(cfg, scenario_file=scen), "controller": "pid_fl",
                        "reference_sync": "exact", "guard.enabled": False}, warm_up=False, on_event=lambda *a: None)
    assert len(loop.available) > 1  # the node's set, not the offline run's one law
    loop.on_engagement(ARMED, 1, "test")
    back = J[::-1]
    tau = []
    for k in range(run.tau.shape[0]):
        q, dq = plant.measure()
        ref = reference.sample(k * P_NS / NS)
        loop.on_reference(k * P_NS, back, *(v[::-1].tolist() for v in ref))
        cmd = loop.on_state(k * P_NS, back, q[::-1].tolist(), dq[::-1].tolist(), plant.applied_torque[::-1].tolist(),
                            k * P_NS)
        tau.append(cmd.effort)
        plant.step(np.array(cmd.effort), P_NS / NS)
    np.testing.assert_array_equal(np.array(tau), run.tau)
