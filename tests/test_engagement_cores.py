"""The engagement's pure cores: the reference that starts at engagement (uwarm_control.engaged_reference)
and a controller fed the torque the plant applied (Controller.update(..., applied=...))."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from uwarm_control.engaged_reference import ApproachLimits, EngagedReference, quintic_within
from uwarm_control.reference_sources import ReferenceMux
from uwarm_control.trajectory import JointTrajectory, TrajectoryPoint
from uwarm_core.config import load_params

CONFIG = Path(__file__).resolve().parents[1] / "config"
JOINTS = ("joint1", "joint2")
LIMITS = ApproachLimits(np.array([0.5, 0.5]), np.array([1.0, 1.0]))


def _gate(**kw) -> EngagedReference:
    p = load_params([CONFIG / "arm.yaml", CONFIG / "reference.yaml"], "reference_node")
    return EngagedReference(ReferenceMux(p, JOINTS), LIMITS, **kw)


def _samples(gate: EngagedReference, t0: float, t1: float, dt: float = 0.01) -> np.ndarray:
    return np.array([np.concatenate(gate.sample(t)) for t in np.arange(t0, t1, dt)])


def test_disengaged_follows_the_measured_pose_and_refuses_input():
    gate = _gate()
    assert gate.sample(0.0) is None  # no pose known: nothing to publish
    gate.on_measured([1.0, 0.2])
    q, dq, ddq = gate.sample(0.5)
    assert q.tolist() == [1.0, 0.2] and not dq.any() and not ddq.any()
    assert not gate.start(1.0).accepted and "not armed" in gate.start(1.0).reason
    assert not gate.hold(1.0).accepted
    traj = JointTrajectory(JOINTS, [TrajectoryPoint([0.5, 0.0], [], [], 1.0)])
    result = gate.submit_trajectory(traj, 1.0)
    assert not result.accepted and "not armed" in result.reason
    assert not gate.plan_to((0.3, 0.3), 1.0).accepted


def test_armed_holds_then_approaches_within_limits_and_runs_the_source_from_its_t0():
    gate = _gate()
    gate.on_measured([1.0, 0.2])
    gate.on_measured([1.01, 0.21])
    assert "holding" in gate.on_engagement(True, 1)
    gate.on_measured([0.9, 0.1])  # the arm may move; the held reference does not
    assert gate.sample(3.0)[0].tolist() == [1.01, 0.21]
    out = gate.start(5.0)
    assert out.accepted and "approach" in out.reason
    s = _samples(gate, 5.0, gate.offset)
    assert np.abs(s[:, 2:4]).max() <= 0.5 + 1e-9 and np.abs(s[:, 4:6]).max() <= 1.0 + 1e-9
    np.testing.assert_allclose(s[0, :2], [1.01, 0.21], atol=1e-12)  # from where it held, at rest
    assert np.abs(s[0, 2:]).max() < 1e-12
    # Continuous into the source at its t = 0: position, velocity and acceleration.
    first = gate.mux.analytic.sample(0.0)
    np.testing.assert_allclose(np.concatenate(gate.sample(gate.offset)), np.concatenate(first), atol=1e-9)
    for t in (1.0, 4.3):
        np.testing.assert_allclose(gate.sample(gate.offset + t)[0], gate.mux.analytic.sample(t)[0], atol=1e-12)
    assert gate.phase == "running"


def test_hold_comes_to_rest_within_limits_and_a_disarm_disengages():
    gate = _gate()
    gate.on_measured([1.34, 0.37])
    gate.on_engagement(True, 1)
    gate.start(0.0)
    t_hold = gate.offset + 2.0
    moving = gate.sample(t_hold)
    assert np.abs(moving[1]).max() > 0.05
    assert gate.hold(t_hold).accepted and gate.phase == "stopping"
    s = _samples(gate, t_hold, t_hold + 5.0)
    assert np.abs(s[:, 2:4]).max() <= max(0.5, np.abs(moving[1]).max()) + 1e-9
    assert np.abs(s[:, 4:6]).max() <= max(1.0, np.abs(moving[2]).max()) + 1e-9
    assert gate.phase == "holding" and not np.any(s[-1, 2:])
    assert np.abs(np.diff(s[:, :2], axis=0)).max() < 0.01  # no jump anywhere on the way
    gate.on_measured([0.5, 0.5])
    assert "not armed" in gate.on_engagement(False, 1)
    assert gate.sample(t_hold + 6.0)[0].tolist() == [0.5, 0.5]
    gate.on_engagement(True, 2)  # a new arming holds where the arm is now, not where it was
    assert gate.sample(t_hold + 7.0)[0].tolist() == [0.5, 0.5] and gate.phase == "holding"


def test_trajectory_while_holding_starts_from_the_held_pose():
    gate = _gate()
    gate.on_measured([1.0, 0.2])
    gate.on_engagement(True, 1)
    traj = JointTrajectory(JOINTS, [TrajectoryPoint([0.8, 0.0], [0.0, 0.0], [], 2.0)])
    assert gate.submit_trajectory(traj, 10.0).accepted and gate.phase == "running"
    np.testing.assert_allclose(gate.sample(10.0)[0], [1.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(gate.sample(12.5)[0], [0.8, 0.0], atol=1e-12)


def test_lockstep_runs_from_t0_without_a_start():
    gate = _gate(immediate=True)
    np.testing.assert_allclose(gate.sample(0.0)[0], gate.mux.analytic.sample(0.0)[0])
    assert gate.start(0.0).accepted


def test_quintic_within_meets_faster_end_states_and_rejects_nothing_finite():
    start = (np.zeros(2), np.zeros(2), np.zeros(2))
    goal = (np.array([0.0, 0.0]), np.array([0.9, 0.0]), np.zeros(2))  # faster than the 0.5 rad/s limit
    seg = quintic_within(start, goal, LIMITS, 0.0)
    v = np.array([seg.sample(t)[1] for t in np.linspace(0, seg.T, 50)])
    assert np.abs(v).max() <= 0.9 + 1e-9 and seg.T > 0
    np.testing.assert_allclose(seg.sample(seg.end)[1], [0.9, 0.0], atol=1e-9)
    still = quintic_within(start, start, LIMITS, 3.0)
    assert still.T == 0.0


@pytest.mark.parametrize("controller", ["adrc", "adrc_paper"])
def test_observer_fed_the_applied_torque_does_not_wind_up_under_a_stricter_drive(controller):
    """A drive clamping harder than the controller knows (driver.yaml limits.torque, stricter while
    commissioning): fed the torque the plant reports, the observer's total disturbance stays the
    plant's; fed its own command, it absorbs the clamped part (winds up)."""
    from uwarm_control.adrc import REPORT_TOLERANCE
    from uwarm_control.controllers import controller_params, make_controller
    from uwarm_control.reference_sources import make_analytic
    from uwarm_sim.plant import make_plant

    scen = CONFIG / "scenarios" / "paper_nominal.yaml"
    drive = np.array([4.0, 2.0])  # N m: below what Eq. 17 asks (up to ~10 / 4 N m)
    errors = {}
    for fed in (True, False):
        plant = make_plant(load_params([CONFIG / "arm.yaml", CONFIG / "sim.yaml", scen], "sim_node"))
        ref = make_analytic(load_params([CONFIG / "arm.yaml", CONFIG / "reference.yaml", scen], "reference_node"))
        ctrl = make_controller(controller, controller_params(CONFIG, scenario_file=scen), 0.05)
        ctrl.reset(plant.measure()[0])
        gap = []
        for k in range(200):  # 10 s
            q, dq = plant.measure()
            applied = plant.applied_torque.copy()
            tau = ctrl.update(q, dq, *ref.sample(0.05 * k), applied=applied if fed else None)
            if fed and k:  # what it took as applied, published on /adrc/state as tau_applied (a report within
                # REPORT_TOLERANCE of the command is the command: a drive's quantized report of it)
                np.testing.assert_allclose(ctrl.internals.tau_applied, applied, rtol=0,
                                           atol=REPORT_TOLERANCE * float(np.max(ctrl.torque_limit)))
            gap.append(np.abs(ctrl.internals.z3 - plant.total_disturbance))
            plant.step(np.clip(tau, -drive, drive), 0.05)
        errors[fed] = np.sqrt(np.mean(np.array(gap[40:]) ** 2, axis=0))
    # Measured: adrc 0.13 / 0.32 against 16 / 23 rad/s^2; adrc_paper 0.8 / 3.2 against 23 / 19.
    assert np.all(errors[True] * 5 < errors[False]), errors


def test_a_far_start_still_approaches_within_limits():
    """An arm far from Eq. 17's first point, which starts at speed (a case that once raised in the
    node and killed it): a staging point behind the first point, then a ramp into its motion."""
    gate = _gate()
    gate.on_measured([4.7514, -0.101])
    gate.on_engagement(True, 1)
    out = gate.start(0.0)
    assert out.accepted, out.reason
    assert len(gate.segments) == 2
    s = _samples(gate, 0.0, gate.offset + 1.0, dt=0.005)
    assert np.abs(s[:, 2:4]).max() <= 0.5 + 1e-9 and np.abs(s[:, 4:6]).max() <= 1.0 + 1e-9
    assert np.abs(np.diff(s[:, :2], axis=0)).max() < 0.5 * 0.005 + 1e-9  # continuous: no jump
    np.testing.assert_allclose(np.concatenate(gate.sample(gate.offset)),
                               np.concatenate(gate.mux.analytic.sample(0.0)), atol=1e-9)


def test_the_analytic_time_counts_from_the_first_point_after_the_approach():
    gate = _gate()
    gate.on_measured([1.2, 0.3])
    assert gate.analytic_time(0.0) is None  # not armed, not started
    gate.on_engagement(True, 1)
    assert gate.analytic_time(0.0) is None  # holding
    out = gate.start(1.0)
    assert out.accepted, out.reason
    assert gate.offset > 1.0 and gate.analytic_time(1.0) == pytest.approx(1.0 - gate.offset)  # approaching
    assert gate.analytic_time(gate.offset + 2.5) == pytest.approx(2.5)
    gate.hold(gate.offset + 3.0)
    assert gate.analytic_time(gate.offset + 3.0) is None  # stopping: not the scenario's time any more


def test_an_arming_to_recover_returns_inside_as_a_stop_does_then_holds():
    """The plant armed outside its limits with a pose to recover to: the reference goes there from the
    arm's pose at rest, within the approach limits, then holds there; an ordinary arming holds."""
    gate = _gate()
    gate.on_measured([-0.8, 0.1])
    assert "returning to [-0.55, 0.1]" in gate.on_engagement(True, 1, (-0.55, 0.1))
    s = _samples(gate, 2.0, 4.0)
    np.testing.assert_allclose(s[0, :2], [-0.8, 0.1], atol=1e-12)  # from where it was, at rest
    assert np.abs(s[:, 2:4]).max() <= 0.5 + 1e-9 and np.abs(s[:, 4:6]).max() <= 1.0 + 1e-9
    assert np.all(np.diff(s[:, 0]) >= -1e-12)  # straight back in, never further out
    assert gate.phase == "holding"
    np.testing.assert_allclose(gate.sample(9.0)[0], [-0.55, 0.1], atol=1e-12)
    assert gate.start(10.0).accepted  # and from there, as from any hold
    gate.on_engagement(False, 1)
    gate.on_measured([-0.8, 0.1])
    assert "holding the arm's pose" in gate.on_engagement(True, 2)
    assert gate.sample(12.0)[0].tolist() == [-0.8, 0.1]


def test_a_plant_that_applies_nothing_yet_is_what_the_observer_is_fed():
    """Around the arming the plant may still hold (it reports zero torque) while the controller,
    whose first command from rest was exactly zero, already asks for torque: the observer takes
    the zero report every period, not its own command (an old zero command is no excuse)."""
    from uwarm_control.controllers import controller_params, make_controller

    ctrl = make_controller("adrc", controller_params(CONFIG), 0.05)
    q0 = np.array([1.2, 0.3])
    ctrl.reset(q0)
    first = ctrl.update(q0, np.zeros(2), q0, np.zeros(2), np.zeros(2), applied=np.zeros(2))
    for k in range(1, 8):  # the reference moves off; the plant holds, reporting zero
        qd = q0 + 0.01 * k
        ctrl.update(q0, np.zeros(2), qd, np.full(2, 0.2), np.zeros(2), applied=np.zeros(2))
        np.testing.assert_array_equal(ctrl.internals.tau_applied, np.zeros(2), err_msg=f"period {k}")
    assert np.any(ctrl.internals.tau != 0.0) and np.allclose(first, 0.0)
