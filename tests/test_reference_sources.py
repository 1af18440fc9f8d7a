"""The reference mux: three sources, switched without a jump; refusals leave the reference running."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from uwarm_control.reference import Eq17Reference
from uwarm_control.reference_sources import ReferenceMux
from uwarm_control.trajectory import JointTrajectory, TrajectoryPoint
from uwarm_core.config import load_params

ROOT = Path(__file__).resolve().parents[1]
JOINTS = ("joint1", "joint2")


def _params(scenario: str = "paper_disturbance") -> dict:
    return load_params([ROOT / "config" / "arm.yaml", ROOT / "config" / "reference.yaml",
                        ROOT / "config" / "scenarios" / f"{scenario}.yaml"], "reference_node")


def test_analytic_is_eq17_by_default():
    mux = ReferenceMux(_params(), JOINTS)
    for t in (0.0, 3.3, 17.0):
        for a, b in zip(mux.sample(t), Eq17Reference().sample(t), strict=True):
            np.testing.assert_array_equal(a, b)


def test_trajectory_takes_over_from_the_current_reference_without_a_jump():
    mux = ReferenceMux(_params(), JOINTS)
    now = 5.0
    q_now = mux.sample(now)[0]
    goal = q_now + np.array([0.2, -0.1])
    res = mux.submit_trajectory(JointTrajectory(JOINTS, [TrajectoryPoint(goal.tolist(), [0.0, 0.0], [0.0, 0.0],
                                                                        2.0)]), now)
    assert res.accepted and mux.source == "trajectory"
    np.testing.assert_allclose(mux.sample(now)[0], q_now, atol=1e-12)  # no jump at take-over
    np.testing.assert_allclose(mux.sample(now + 2.0)[0], goal, atol=1e-9)
    np.testing.assert_allclose(mux.sample(now + 10.0)[0], goal, atol=1e-9)  # holds at the end


def test_rejected_trajectory_changes_nothing():
    mux = ReferenceMux(_params(), JOINTS)
    before = [mux.sample(t)[0] for t in (1.0, 2.0)]
    bad = JointTrajectory(("joint1", "elbow"), [TrajectoryPoint([0.0, 0.0], time_from_start=1.0)])
    res = mux.submit_trajectory(bad, 1.0)
    assert not res.accepted and "joint" in res.reason
    nan = JointTrajectory(JOINTS, [TrajectoryPoint([float("nan"), 0.0], time_from_start=1.0)])
    assert not mux.submit_trajectory(nan, 1.0).accepted
    assert mux.source == "analytic"
    for t, q in zip((1.0, 2.0), before, strict=True):
        np.testing.assert_array_equal(mux.sample(t)[0], q)


def test_goal_is_planned_from_the_current_reference_and_bad_goals_are_refused():
    mux = ReferenceMux(_params(), JOINTS)
    now = 4.0
    q_now = mux.sample(now)[0]
    far = mux.plan_to((2.0, 0.0), now)  # outside the 0.64 m reach
    assert not far.accepted and "unreachable" in far.reason and mux.source == "analytic"
    ok = mux.plan_to((0.3, 0.4), now)
    assert ok.accepted, ok.reason
    assert mux.source == "planned"
    np.testing.assert_allclose(mux.sample(now)[0], q_now, atol=1e-9)
    end = mux.plan.end_time
    _elbow, tip = mux.plan.kinematics.forward(mux.sample(end + 1.0)[0])
    np.testing.assert_allclose(tip, [0.3, 0.4], atol=1e-6)


def test_select_switches_back_and_refuses_unknown():
    mux = ReferenceMux(_params(), JOINTS)
    assert not mux.select("planned", 0.0).accepted  # no plan yet
    assert not mux.select("magic", 0.0).accepted
    assert mux.select("trajectory", 2.0).accepted
    np.testing.assert_allclose(mux.sample(3.0)[0], Eq17Reference().sample(2.0)[0])  # holds where it was
    assert mux.select("analytic", 3.0).accepted
    np.testing.assert_array_equal(mux.sample(3.0)[0], Eq17Reference().sample(3.0)[0])


@pytest.mark.parametrize("scenario", ["paper_rrt"])
def test_planned_scenario_reference(scenario):
    mux = ReferenceMux(_params(scenario), JOINTS)
    p = load_params([ROOT / "config" / "scenarios" / f"{scenario}.yaml"], "sim_node")
    np.testing.assert_allclose(mux.sample(0.0)[0], p["initial_position"], atol=1e-12)
