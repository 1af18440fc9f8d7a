"""Commissioning: the Fourier excitation, the linear-in-parameters model, identification on the sim
(sensor model on) against the sim's true parameters, the identified model as a controller's nominal
model, and `uwarm identify` on a bag of a lockstep graph run.

Tolerances are the measured errors of bench/results/identification.md with a margin: the errors
are systematic (differentiation, filtering and the 20 Hz hold), not noise: the 14-bit
quantization is deterministic, so every seed gives the same numbers.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from uwarm_control.controllers import controller_params, make_controller
from uwarm_control.excitation import FOURIER, FourierReference, Limits, condition, fourier_reference
from uwarm_control.identification import (
    Segment,
    estimate_delay,
    identify,
    overlay_params,
    overlay_text,
    prepare,
    segment_of_run,
    whole_periods,
    write_overlay,
)
from uwarm_control.reference_sources import make_analytic
from uwarm_core.config import ConfigError, load_params
from uwarm_core.identified import DRAG, NAMES, IdentifiedModel, nominal_model, regressor, true_parameters
from uwarm_core.model import ArmModel, ArmParams
from uwarm_lab.offline import run_scenario

ROOT = Path(__file__).resolve().parents[1]
CFG = ROOT / "config"
SCEN = CFG / "scenarios" / "commissioning.yaml"
# |identified - true| / |true| allowed (measured on the commissioning run in brackets); for the
# parameters whose true value is 0 (no centre of mass off the link axis) an absolute bound [N m].
REL_TOL = {"m11": 0.025,     # [1.8 %]
           "m12": 0.07,      # [4.9 %]
           "m22": 0.13,      # [10.4 %]: the commissioning run's excitation is the ADRC's, and moves with its gains
           "h_rigid": 0.15,  # [10.1 %]: a coupling term; the robust ADRC's smoother commissioning run excites it less
           "h_added": 0.3,   # [3.1 %]: weakly excited, its columns differ from h_rigid's by a velocity product
           "m11_cc": 0.65,   # [40 %]: the same
           "g1_cos": 0.005, "g2_cos": 0.01,  # [0.1 %, 0.4 %]
           "cd1": 0.5,       # [38 %]: link 1's drag torque is small
           "cd2": 0.1,       # [7.4 %]
           "fc1": 0.03, "fc2": 0.03,  # [0.3 %, 1.7 %]
           "fv1": 0.15, "fv2": 0.15}  # [5.6 %, 11.1 %]
ABS_TOL = {"g1_sin": 0.045, "g2_sin": 0.01}  # N m [0.026, 0.001]
DELAY_TOL_S = 0.012  # the closed loop biases the estimate: +1 to +10 ms (bench/results/identification.md)


def _sim_params() -> dict:
    return load_params([CFG / "arm.yaml", CFG / "sim.yaml", SCEN], "sim_node")


def _arm(p: dict) -> ArmParams:
    return ArmParams.from_params({k: v for k, v in p.items() if k.startswith(("arm.", "water."))})


@pytest.fixture(scope="module")
def sim() -> dict:
    p = _sim_params()
    arm = _arm(p)
    return {"p": p, "arm": arm, "ws": p["actuators.friction_velocity_scale"], "delay": p["actuators.command_delay_s"],
            "true": true_parameters(arm, p["actuators.coulomb_friction"], p["actuators.viscous_friction"])}


@pytest.fixture(scope="module")
def identified(sim: dict):
    run = run_scenario(CFG, "commissioning")
    return identify([segment_of_run(run, "commissioning")], sim["arm"], sim["ws"], sim["delay"])


# ------------------------------------------------------------------ the model
def test_regressor_times_true_parameters_is_the_plants_torque(sim: dict) -> None:
    """Y theta_true = ArmModel's inverse dynamics + the actuators' friction, at random states."""
    model = ArmModel(sim["arm"])
    p = sim["p"]
    theta = np.array([sim["true"][n] for n in NAMES])
    rng = np.random.default_rng(1)
    q, dq, ddq = rng.uniform(-3, 3, (40, 2)), rng.uniform(-2, 2, (40, 2)), rng.uniform(-4, 4, (40, 2))
    Y = regressor(q, dq, ddq, sim["arm"], sim["ws"])
    fc, fv, ws = (np.array(p[k]) for k in ("actuators.coulomb_friction", "actuators.viscous_friction",
                                           "actuators.friction_velocity_scale"))
    for i in range(40):
        tau = model.inverse_dynamics(q[i], dq[i], ddq[i]) + fc * np.tanh(dq[i] / ws) + fv * dq[i]
        np.testing.assert_allclose(Y[i] @ theta, tau, atol=1e-12)


def test_identified_model_of_the_true_parameters_is_the_arm(sim: dict) -> None:
    model, ident = ArmModel(sim["arm"]), IdentifiedModel(sim["true"], sim["arm"])
    rng = np.random.default_rng(2)
    for q, dq, ddq in rng.uniform(-2, 2, (10, 3, 2)):
        np.testing.assert_allclose(ident.mass_matrix(q), model.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(ident.bias(q, dq), model.bias(q, dq), atol=1e-12)
        np.testing.assert_allclose(ident.inverse_dynamics(q, dq, ddq), model.inverse_dynamics(q, dq, ddq), atol=1e-12)
        np.testing.assert_allclose(ident.gravity(q), model.gravity(q), atol=1e-12)
    np.testing.assert_array_equal(ident.torque_limit, model.torque_limit)


def test_nominal_model_takes_the_overlay_when_its_keys_are_there(sim: dict) -> None:
    base = load_params(CFG / "arm.yaml", "adrc_node")
    assert isinstance(nominal_model(base), ArmModel)
    keys = {f"identified.{n}": v for n, v in sim["true"].items()}
    assert isinstance(nominal_model({**base, **keys}), IdentifiedModel)
    partial = dict(keys)
    del partial["identified.m22"]
    with pytest.raises(ConfigError, match=r"identified\.m22"):
        nominal_model({**base, **partial})
    with pytest.raises(ConfigError, match=r"identified\.m33"):
        nominal_model({**base, **keys, "identified.m33": 1.0})
    bad = {**keys, "identified.m22": -1.0}  # M no longer positive definite
    with pytest.raises(ConfigError, match="positive definite"):
        nominal_model({**base, **bad})


# ------------------------------------------------------------------ the excitation
def test_commissioning_scenario_is_a_whole_number_of_periods_from_rest() -> None:
    p_sim = _sim_params()
    p_ref = load_params([CFG / "arm.yaml", CFG / "reference.yaml", SCEN], "reference_node")
    ref = make_analytic(p_ref)
    assert isinstance(ref, FourierReference) and ref.to_params() == fourier_reference(p_ref).to_params()
    periods = p_sim["duration_s"] / ref.period
    assert periods >= 2 and periods == pytest.approx(round(periods))
    assert p_sim["sensors.enabled"] is True and p_sim["disturbance.kind"] == "none"
    q0, dq0, ddq0 = ref.sample(0.0)
    # the committed coefficients have 6 decimals
    np.testing.assert_allclose(q0, p_sim["initial_position"], atol=1e-5)  # starts where the sim starts
    np.testing.assert_allclose(dq0, 0.0, atol=1e-5)                      # at rest
    np.testing.assert_allclose(ddq0, 0.0, atol=1e-4)
    np.testing.assert_allclose(ref.sample(ref.period)[0], q0, atol=1e-12)  # periodic
    t = np.linspace(0.0, ref.period, 2001)
    q, dq, ddq = ref.sample_many(t)
    # Analytic derivatives: the finite differences of the positions agree.
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[5:-5], dq[5:-5], atol=2e-4)
    np.testing.assert_allclose(np.gradient(dq, t, axis=0)[5:-5], ddq[5:-5], atol=2e-3)
    lim = Limits.from_params(p_ref)
    assert np.all(q >= lim.lower - 1e-6) and np.all(q <= lim.upper + 1e-6)
    assert np.all(np.abs(dq) <= lim.velocity + 1e-6) and np.all(np.abs(ddq) <= lim.acceleration + 1e-6)
    # The optimized excitation conditions the regressor far better than Eq. 17 does.
    arm = _arm(p_sim)
    eq17 = condition(_Eq17Periodic(), arm, p_sim["actuators.friction_velocity_scale"])
    assert condition(ref, arm, p_sim["actuators.friction_velocity_scale"]) < 12.0 < eq17


class _Eq17Periodic:
    """Eq. 17 over its common period (2 pi / 0.1 s), for the condition number only."""

    period = 20 * np.pi

    def sample_many(self, t: np.ndarray):
        from uwarm_control.reference import Eq17Reference

        out = [Eq17Reference().sample(float(x)) for x in t]
        return tuple(np.array([o[k] for o in out]) for k in range(3))


def test_the_excitation_starts_at_engagement_from_where_the_arm_is() -> None:
    """On the rig (and in realtime/HIL) the excitation starts like Eq. 17: armed, started, an approach
    from the current pose within the approach limits, then the series from its t = 0."""
    from uwarm_control.engaged_reference import ApproachLimits, EngagedReference
    from uwarm_control.reference_sources import ReferenceMux

    p_ref = load_params([CFG / "arm.yaml", CFG / "reference.yaml", SCEN], "reference_node")
    limits = ApproachLimits.from_params(p_ref)
    gate = EngagedReference(ReferenceMux(p_ref, ("joint1", "joint2")), limits)
    gate.on_measured([1.2, 0.3])  # somewhere else than q(0)
    gate.on_engagement(True, 1)
    out = gate.start(2.0)
    assert out.accepted and "approach" in out.reason, out.reason
    ts = np.arange(2.0, gate.offset, 0.01)
    s = np.array([np.concatenate(gate.sample(t)) for t in ts])
    np.testing.assert_allclose(s[0, :2], [1.2, 0.3], atol=1e-12)
    assert np.all(np.abs(s[:, 2:4]) <= limits.velocity + 1e-9)
    ref = fourier_reference(p_ref)
    for t in (0.0, 3.7, 10.0):
        np.testing.assert_allclose(np.concatenate(gate.sample(gate.offset + t)), np.concatenate(ref.sample(t)),
                                   atol=1e-9)


def test_fourier_keys_are_checked() -> None:
    p_ref = load_params([CFG / "arm.yaml", CFG / "reference.yaml", SCEN], "reference_node")
    with pytest.raises(ConfigError, match=r"reference\.fourier\.a1"):
        fourier_reference({**p_ref, "reference.fourier.a1": [0.1, 0.2]})  # not `harmonics` long
    with pytest.raises(ConfigError, match=r"reference\.fourier\.typo"):
        fourier_reference({**p_ref, "reference.fourier.typo": 1.0})
    assert {p.name for p in FOURIER} >= {"reference.fourier.period_s", "reference.fourier.b2"}


# ------------------------------------------------------------------ identification on the sim
def test_identification_recovers_the_sims_parameters(sim: dict, identified) -> None:
    true = sim["true"]
    assert set(identified.held) == set()  # drag is identified on this excitation
    for n in NAMES:
        err = identified.theta[n] - true[n]
        if n in ABS_TOL:
            assert abs(err) <= ABS_TOL[n], (n, identified.theta[n], true[n])
        else:
            assert abs(err) <= REL_TOL[n] * abs(true[n]), (n, identified.theta[n], true[n])
        assert identified.std[n] > 0.0
    assert np.all(identified.rms < 0.02)  # N m [0.0092, 0.0155]
    assert identified.condition < 20.0


def test_identified_model_predicts_another_scenarios_torques(sim: dict, identified) -> None:
    run = run_scenario(CFG, "paper_nominal")
    seg = prepare(segment_of_run(run, "paper_nominal"), sim["arm"], sim["ws"], sim["delay"])
    rms = np.sqrt(np.mean((seg.tau - identified.predict(seg)) ** 2, axis=0))
    # [0.0133, 0.0151] N m against RMS torques of 4.8 / 1.3 N m
    assert np.all(rms < (0.03, 0.022)), rms
    # ... where a model off by 10 % in its inertias and friction would not.
    off = {n: v * (1.1 if n in ("m11", "m22", "fc1", "fc2") else 1.0) for n, v in identified.theta.items()}
    wrong = np.sqrt(np.mean((seg.tau - seg.Y @ np.array([off[n] for n in NAMES])) ** 2, axis=0))
    assert np.all(wrong > 2 * rms)


def test_holding_drag_and_unexcited_directions(sim: dict) -> None:
    run = run_scenario(CFG, "commissioning")
    seg = segment_of_run(run)
    held = identify([seg], sim["arm"], sim["ws"], sim["delay"], hold={n: 1.1 for n in DRAG})
    assert held.theta["cd1"] == 1.1 and held.std["cd2"] == 0.0
    with pytest.raises(ConfigError, match="not base parameters"):
        identify([seg], sim["arm"], sim["ws"], hold={"cd3": 1.0})
    # At rest nothing but gravity is excited: refused, naming parameters it cannot separate.
    still = segment_of_run(run)
    still.q = np.tile(still.q[:1], (len(still.q), 1))
    with pytest.raises(ConfigError, match=r"no excitation|do not separate"):
        identify([still], sim["arm"], sim["ws"])


def test_whole_periods_of_delay_are_the_commands_lag() -> None:
    rng = np.random.default_rng(3)
    cmd = rng.normal(0.0, 2.0, (200, 2))
    for m in (0, 1, 2):
        effort = np.vstack((np.zeros((1 + m, 2)), cmd[:len(cmd) - 1 - m]))  # effort_k = cmd_(k-1-m)
        effort = np.clip(effort, -3.0, 3.0)  # a stricter drive clips some: the match is by the median
        assert whole_periods(effort, cmd) == m
    assert whole_periods(cmd, np.full_like(cmd, np.nan)) is None


@pytest.mark.parametrize("delay", [0.005, 0.03])
def test_the_command_delay_is_estimated_from_a_commissioning_run(sim: dict, delay: float) -> None:
    # The plant's delay changed, the controller's model of it too; the estimate comes from the data.
    run = run_scenario(CFG, "commissioning", {"loop.command_delay_s": delay},
                       sim_overrides={"actuators.command_delay_s": delay, "sensors.enabled": True})
    result = estimate_delay([segment_of_run(run, "commissioning")], sim["arm"], sim["ws"])
    est = result.delay
    assert abs(est.delay_s - delay) <= DELAY_TOL_S, est
    assert est.low_s <= est.delay_s <= est.high_s
    assert len(est.grid_s) == len(est.cost) == 50  # 1 ms over the period
    text = overlay_text(result)
    assert f"command_delay_s: {est.delay_s:.4g}" in text
    assert overlay_params(result)["loop.command_delay_s"] == pytest.approx(est.delay_s, rel=1e-3)


def test_overlay_loads_as_every_controllers_nominal_model(sim: dict, identified, tmp_path: Path) -> None:
    path = write_overlay(identified, tmp_path / "identified.yaml", "test")
    loaded = load_params([CFG / "arm.yaml", path], "adrc_node")
    for key, value in overlay_params(identified).items():
        np.testing.assert_allclose(loaded[key], value, rtol=1e-5)
    for name in ("adrc", "pd_fl", "csmc", "pid_fl", "pid"):
        params = {**load_params([CFG / "arm.yaml", CFG / "adrc.yaml", CFG / "pd_fl.yaml", CFG / "csmc.yaml",
                                 CFG / "pid_fl.yaml", CFG / "pid.yaml", path], "adrc_node")}
        ctrl = make_controller(name, params)
        assert isinstance(ctrl.model, IdentifiedModel)
    # The offline loop too: PD-FL on the identified model tracks paper_nominal as on the config's arm.
    overlay = {k: v for k, v in loaded.items() if k.startswith("identified.")}
    ident = run_scenario(CFG, "paper_nominal", overlay, controller="pd_fl")
    nominal = run_scenario(CFG, "paper_nominal", controller="pd_fl")
    assert isinstance(make_controller("pd_fl", controller_params(CFG, overrides=overlay)).model, IdentifiedModel)
    np.testing.assert_allclose(ident.rmse(3.0), nominal.rmse(3.0), rtol=0.2, atol=2e-3)


# ------------------------------------------------------------------ the CLI on a real bag
@pytest.mark.timeout(400)
def test_uwarm_identify_on_a_lockstep_bag(ros_workspace, domain, tmp_path: Path, sim: dict, identified) -> None:
    root = tmp_path / "ws"
    shutil.copytree(CFG, root / "config")
    run_dir = tmp_path / "bags" / "commissioning"
    env = {**os.environ, "UWARM_ROOT": str(root)}
    out = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--engage",
                          "--arg", "scenario=commissioning", "--arg", "run=comm", "--arg", f"run_dir={run_dir}"],
                         capture_output=True, text=True, timeout=380, env=env)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    bag = run_dir / "comm.mcap"
    overlay = tmp_path / "out" / "arm_identified.yaml"
    cli = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "identify", str(bag), "--out", str(overlay)],
                         capture_output=True, text=True, timeout=120, env=env)
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert "JointState.effort" in cli.stdout  # the plant's applied torque, not the command
    assert overlay.with_suffix(".png").stat().st_size > 10_000
    params = load_params([root / "config" / "arm.yaml", overlay], "adrc_node")
    model = nominal_model(params)
    assert isinstance(model, IdentifiedModel)
    # The lockstep bag holds the offline loop's run: the same identification, to the overlay's digits,
    # once the bag's first sample (zero torque before the first command: not armed yet) is left out.
    run = run_scenario(root / "config", "commissioning")
    armed = Segment(run.t[1:] - run.t[1], run.q[1:], run.tau, "armed")
    expected = estimate_delay([armed], sim["arm"], sim["ws"])  # the delay is estimated by default
    assert "command delay" in cli.stdout and "(estimated;" in cli.stdout and "from the commands" in cli.stdout
    assert params["loop.command_delay_s"] == pytest.approx(expected.delay.delay_s, abs=1e-6)
    assert abs(params["loop.command_delay_s"] - sim["delay"]) <= DELAY_TOL_S
    for n in NAMES:
        assert model.theta[n] == pytest.approx(expected.theta[n], rel=1e-4, abs=1e-5), n
        tol = ABS_TOL[n] if n in ABS_TOL else REL_TOL[n] * abs(sim["true"][n])
        assert abs(model.theta[n] - sim["true"][n]) <= tol, n  # and within the stated tolerances
    assert params["friction.coulomb"] == pytest.approx([expected.theta["fc1"], expected.theta["fc2"]], rel=1e-4)
    bad = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "identify", str(tmp_path / "missing.mcap")],
                         capture_output=True, text=True, timeout=60, env=env)
    assert bad.returncode == 2 and "missing.mcap" in bad.stderr and "Traceback" not in bad.stderr


# ------------------------------------------------------------------ the driver and the composed loop
def test_the_composed_loop_takes_the_overlay_as_its_model(sim: dict, identified, tmp_path: Path) -> None:
    """The loop of adrc_node and of the composed driver (ControlLoop) builds its nominal model with
    nominal_model: the identified one when the overlay is loaded after the files."""
    from uwarm_control.loop_runner import ControlLoop

    path = write_overlay(identified, tmp_path / "identified.yaml")
    files = [CFG / "arm.yaml", CFG / "adrc.yaml", CFG / "pd_fl.yaml", CFG / "csmc.yaml"]
    runner = ControlLoop(load_params([*files, path], "adrc_node"), warm_up=False)
    assert isinstance(runner.model, IdentifiedModel) and runner.controller.model is runner.model
    assert isinstance(ControlLoop(load_params(files, "adrc_node"), warm_up=False).model, ArmModel)


@pytest.mark.timeout(90)
def test_driver_node_accepts_the_overlay(ros_workspace, domain, rclpy_context, sim: dict, identified,
                                         tmp_path: Path) -> None:
    """driver_node loads the overlay beside arm.yaml and driver.yaml (the rig profile's `model` arg):
    its unknown keys break nothing, it comes up and publishes joint states. Its limits are arm.*'s."""
    from sensor_msgs.msg import JointState
    from support import stop
    from uwarm_ros.rosutil import spin_until

    path = write_overlay(identified, tmp_path / "identified.yaml")
    override = tmp_path / "driver_override.yaml"
    override.write_text("driver_node:\n  ros__parameters:\n    transport: virtual_canopen\n")
    cmd = [sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_driver", "driver_node", "--ros-args",
           *(x for f in (CFG / "arm.yaml", CFG / "driver.yaml", path, override) for x in ("--params-file", str(f)))]
    node = rclpy_context.create_node("overlay_driver_peer")
    states: list[JointState] = []
    node.create_subscription(JointState, "/joint_states", states.append, 10)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert spin_until(node, lambda: len(states) >= 3 or proc.poll() is not None, 40, step_s=0.01)
        assert proc.poll() is None and len(states) >= 3
    finally:
        _code, out = stop(proc)
        node.destroy_node()
    assert "Traceback" not in out, out[-3000:]
