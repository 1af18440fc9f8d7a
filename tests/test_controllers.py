"""The controller library: one contract, linear ADRC discretization, baselines, bad input, bumpless."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from uwarm_control.adrc import Adrc
from uwarm_control.adrc_config import AdrcConfig
from uwarm_control.adrc_loop import adrc_linear_law, check_linear_loop, linear_law_gains, linear_loop_radius
from uwarm_control.base import pid_law, sampled_pd_limit, sampled_pid_limit, sampled_pid_radius
from uwarm_control.controllers import make_controller
from uwarm_control.eso import LinearEso, leso_continuous_gains, leso_gains, leso_plant
from uwarm_control.integral_laws import Pid, PidFl, joint_inertia_range
from uwarm_control.model_based import Csmc, PdFl
from uwarm_control.registry import BUILTIN_NAMES as CONTROLLERS
from uwarm_control.sampled import closed_loop
from uwarm_core.config import ConfigError
from uwarm_core.model import ArmModel, ArmParams

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
LINEAR = {"eso.kind": "linear", "law.kind": "linear", "eso.omega_o": 40.0, "law.omega_c": 8.0,
          "loop.command_delay_s": 0.0}  # the delay-free design; a modelled delay: tests/test_margins.py
ARGS = (np.array([0.5, -0.2]), np.array([0.1, 0.0]), np.array([0.6, -0.1]), np.array([0.3, 0.2]),
        np.array([0.7, -0.4]))


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel(ArmParams())


# No slew limit to speak of: for tests of a law's arithmetic from a cold start (the rig's
# arm.torque_rate_limit would hold a first command to 14 / 5.5 N m).
FREE = ArmModel(ArmParams(torque_rate_limit=(1e9, 1e9)))


def each(model: ArmModel, **overrides: Any) -> list[Any]:
    return [make_controller(name, CONFIG / f"{'adrc' if name.startswith('adrc') else name}.yaml", 0.05,
                            model=model, overrides=overrides or None) for name in CONTROLLERS]


# ----------------------------------------------------------------------------- contract
def test_make_controller_by_name_path_and_mapping(model: ArmModel) -> None:
    for name in CONTROLLERS:
        ctrl = make_controller(name)  # the project's files, as adrc_node reads them
        assert ctrl.name == name and ctrl.dt == pytest.approx(0.05)
        ctrl.reset(ARGS[0])
        tau = ctrl.update(*ARGS)
        assert tau.shape == (2,) and np.all(np.isfinite(tau))
        assert set(ctrl.extras()) >= {"tau"}
    a = make_controller("adrc", CONFIG / "adrc.yaml", 0.05)
    b = make_controller("adrc", {"eso.kind": "linear", "law.kind": "linear", **_file_gains()}, 0.05)
    for c in (a, b):
        c.reset(ARGS[0])
    np.testing.assert_array_equal(a.update(*ARGS), b.update(*ARGS))
    assert make_controller("pd_fl", {"loop.rate_hz": 100.0}).dt == pytest.approx(0.01)


def _file_gains() -> dict[str, Any]:
    from uwarm_core.config import load_params

    p = load_params(CONFIG / "adrc.yaml", "adrc_node")
    return {k: p[k] for k in ("eso.omega_o", "law.omega_c", "nlsef.velocity", "rho")}


def test_unknown_controller_lists_the_names() -> None:
    with pytest.raises(ConfigError, match=r"unknown controller 'lqr'.*adrc.*pd_fl.*csmc.*pid_fl.*pid"):
        make_controller("lqr")


def test_adrc_paper_preset_is_table3_whatever_the_file_says() -> None:
    ctrl = make_controller("adrc_paper", {"eso.kind": "linear", "law.kind": "linear", "rho": 1.3})
    assert isinstance(ctrl, Adrc)
    assert ctrl.config == AdrcConfig(rho=1.3)
    assert (ctrl.config.eso_kind, ctrl.config.law_kind) == ("nonlinear", "fhan")


def test_rho_scales_the_nominal_inertia() -> None:
    model = FREE
    q, dq, qd, dqd, ddqd = ARGS
    for name in ("pd_fl", "csmc"):
        a, b = (make_controller(name, {}, 0.05, model=model, overrides={"rho": r}) for r in (1.0, 0.7))
        for c in (a, b):
            c.reset(q)
        ta, tb = a.update(q, dq, qd, dqd, ddqd), b.update(q, dq, qd, dqd, ddqd)
        bias = model.bias(q, dq)
        np.testing.assert_allclose(tb - bias, 0.7 * (ta - bias), rtol=1e-12)
    a, b = (make_controller("adrc", LINEAR, 0.05, model=model, overrides={"rho": r}) for r in (1.0, 1.3))
    for c in (a, b):
        c.reset(q)
    np.testing.assert_allclose(b.update(*ARGS), 1.3 * a.update(*ARGS), rtol=1e-12)


# ----------------------------------------------------------------------------- linear ESO
@pytest.mark.parametrize("dt", [0.05, 0.01, 0.001])
def test_leso_plant_is_the_matrix_exponential_of_the_chain(dt: float) -> None:
    from scipy.linalg import expm

    aug = np.zeros((4, 4))
    aug[0, 1] = aug[1, 2] = aug[1, 3] = 1.0
    phi = expm(aug * dt)
    mine, gamma = leso_plant(dt)
    np.testing.assert_allclose(mine, phi[:3, :3], rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(gamma, phi[:3, 3], rtol=1e-13, atol=1e-16)


def test_leso_gains_match_closed_form_and_place_the_sampled_poles() -> None:
    for w, dt in ((40.0, 0.05), (300.0, 0.05), (40.0, 0.001)):
        b = math.exp(-w * dt)
        herbst = [1 - b ** 3, 1.5 * (1 - b) ** 2 * (1 + b) / dt, (1 - b) ** 3 / dt ** 2]
        lc = leso_gains(w, dt)
        np.testing.assert_allclose(lc, herbst, rtol=1e-9)
        phi, _ = leso_plant(dt)
        err_map = (np.eye(3) - np.outer(lc, [1.0, 0.0, 0.0])) @ phi
        # A triple eigenvalue is ill-conditioned (perturbation ~ eps^(1/3)): compare the
        # characteristic polynomial instead.
        np.testing.assert_allclose(np.poly(err_map), np.poly([b, b, b]), atol=1e-9)
    # dt -> 0: the discrete gains per second tend to the continuous 3w, 3w^2, w^3.
    np.testing.assert_allclose(leso_gains(40.0, 1e-5) / 1e-5, leso_continuous_gains(40.0), rtol=1e-3)


def test_fourth_order_leso_places_four_poles_and_tends_to_the_continuous_gains() -> None:
    for w, dt in ((12.0, 0.05), (40.0, 0.05), (40.0, 0.001)):
        b = math.exp(-w * dt)
        lc = leso_gains(w, dt, 4)
        phi, gamma = leso_plant(dt, 4)
        np.testing.assert_allclose(phi[:3, :3], leso_plant(dt)[0], rtol=1e-15)  # the chain, one state longer
        assert phi[2, 3] == pytest.approx(dt) and gamma[3] == 0.0  # f ramps at f'; the input acts on q''
        err_map = (np.eye(4) - np.outer(lc, [1.0, 0.0, 0.0, 0.0])) @ phi
        np.testing.assert_allclose(np.poly(err_map), np.poly([b] * 4), atol=1e-9)
    # (s + w)^4: 4 w, 6 w^2, 4 w^3, w^4
    np.testing.assert_allclose(leso_gains(40.0, 1e-5, 4) / 1e-5, [160.0, 9600.0, 256000.0, 2560000.0], rtol=2e-3)
    with pytest.raises(ConfigError, match=r"'eso.order' = 5: allowed values \[3, 4\]"):
        LinearEso([30.0, 30.0], 0.05, 0.0, 5)


def test_fourth_order_leso_follows_a_ramp_disturbance_that_the_third_order_lags() -> None:
    # Open loop on the exact sampled double integrator q'' = f + U with f = a t: order 3's steady
    # lag is 3 a / omega_o (continuous theory, nearly so sampled); order 4 models the ramp: none.
    dt, w, a = 0.05, 20.0, 4.0
    lag = {}
    for order in (3, 4):
        eso = LinearEso([w], dt, 0.0, order)
        eso.reset([0.0])
        x = np.zeros(2)
        for k in range(200):  # 10 s
            f0 = a * k * dt  # f over the period: f0 + a s, so q gains a s^3 / 6
            x = np.array([x[0] + dt * x[1] + 0.5 * dt * dt * f0 + a * dt ** 3 / 6.0,
                          x[1] + dt * f0 + 0.5 * a * dt * dt])
            eso.step([x[0]], [0.0])
        lag[order] = a * 200 * dt - float(eso.z3[0])
    assert lag[3] == pytest.approx(3.0 * a / w, rel=0.15)
    assert abs(lag[4]) < 1e-6


def _disturbance(t: float) -> float:
    return (3.0 if t >= 0.5 else 0.0) + 2.0 * math.sin(1.5 * t)


def _compare_leso(omega_o: float, dt: float, horizon: float = 4.0) -> tuple[float, float]:
    """Max |z3_discrete - z3_continuous| at the samples: after 1.5 s, and over the run.

    Plant q'' = f(t) + U with U held per period; the continuous LESO (gains 3w, 3w^2, w^3)
    sees q(t) continuously and is integrated at a fine step (Radau-free RK45, 1 ms max)."""
    def u(t: float) -> float:
        return math.cos(0.7 * math.floor(t / dt + 1e-9) * dt)

    truth = solve_ivp(lambda t, x: [x[1], _disturbance(t) + u(t)], (0, horizon), [0.3, 0.0], max_step=1e-3,
                      rtol=1e-10, atol=1e-12, dense_output=True)
    l1, l2, l3 = leso_continuous_gains(omega_o)

    def observer(t: float, z: np.ndarray) -> list[float]:
        e = truth.sol(t)[0] - z[0]
        return [z[1] + l1 * e, z[2] + u(t) + l2 * e, l3 * e]

    cont = solve_ivp(observer, (0, horizon), [0.3, 0.0, 0.0], max_step=1e-3, rtol=1e-10, atol=1e-12,
                     dense_output=True)
    eso = LinearEso([omega_o], dt)
    eso.reset([0.3])
    late, worst = 0.0, 0.0
    for k in range(1, round(horizon / dt) + 1):
        t = k * dt
        z3 = eso.step([truth.sol(t)[0]], [u((k - 1) * dt)])[2][0]
        diff = abs(z3 - cont.sol(t)[2])
        worst = max(worst, diff)
        if t >= 1.5:
            late = max(late, diff)
    return late, worst


@pytest.mark.parametrize("dt", [0.05, 0.01, 0.001])
def test_linear_eso_follows_the_continuous_observer(dt: float) -> None:
    # Measured (w = 40 rad/s): after the step's transient 0.005 / 0.012 / 0.0015 rad/s^2 at
    # 20 Hz / 100 Hz / 1 kHz on a disturbance of amplitude 5 rad/s^2: the exact ZOH pole
    # mapping keeps the observer the continuous design at every rate, not only as dt -> 0.
    late, worst = _compare_leso(40.0, dt)
    assert late < 0.02, late
    if dt <= 0.001:
        assert worst < 0.03, worst  # measured 0.017: the fine step reproduces the transient too


# ----------------------------------------------------------------------------- linear law
def _sampled_response(omega_c: float, dt: float, horizon: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    kp, kd = linear_law_gains(omega_c, dt)
    x = np.array([1.0, 0.0])
    t, out = [], []
    for k in range(round(horizon / dt) + 1):
        t.append(k * dt)
        out.append(x[0])
        a = -kp * x[0] - kd * x[1]
        x = np.array([x[0] + dt * x[1] + 0.5 * dt * dt * a, x[1] + dt * a])
    return np.array(t), np.array(out)


def test_linear_law_matched_to_the_rate() -> None:
    for w, dt in ((10.0, 0.05), (30.0, 0.05), (10.0, 0.001)):
        kp, kd = linear_law_gains(w, dt)
        g = math.exp(-w * dt)
        poly = [1.0, -(2 - kd * dt - kp * dt * dt / 2), 1 - kd * dt + kp * dt * dt / 2]
        np.testing.assert_allclose(poly, np.poly([g, g]), atol=1e-12)
        assert sampled_pd_limit(kp, kd, dt) is None  # stable at any bandwidth
    kp, kd = linear_law_gains(10.0, 1e-5)
    assert (kp, kd) == pytest.approx((100.0, 20.0), rel=1e-3)


@pytest.mark.parametrize(("dt", "tol"), [(0.05, 0.06), (0.001, 0.002)])
def test_linear_law_follows_the_continuous_loop(dt: float, tol: float) -> None:
    # Continuous design: e = (1 + w t) exp(-w t) from a unit error at rest. The sampled loop
    # has exactly its poles; the residual is the ZOH's zero. Measured max difference
    # 0.046 (20 Hz, w dt = 0.5) and 0.001 (1 kHz) of the unit step.
    w = 10.0
    t, e = _sampled_response(w, dt)
    cont = (1 + w * t) * np.exp(-w * t)
    assert np.max(np.abs(e - cont)) < tol


def test_linear_loop_separates_at_the_nominal_gain() -> None:
    # rho = 1: eigenvalues are the law's two and the observer's three poles (and zeros: the input
    # history the loop carries twice, in the plant's delay line and the observer's).
    a = closed_loop(adrc_linear_law(40.0, 10.0, 0.05), 0.05, 1.0)
    expected = np.poly([math.exp(-0.5)] * 2 + [math.exp(-2.0)] * 3 + [0.0] * (a.shape[0] - 5))
    np.testing.assert_allclose(np.poly(a), expected, atol=1e-9)
    assert linear_loop_radius(40.0, 10.0, 0.05, 1.3) < 1.0


def test_unstable_linear_gains_refused_with_keys_and_a_stable_limit() -> None:
    wo, wc, rho = 400.0, 60.0, 2.0
    assert linear_loop_radius(wo, wc, 0.05, rho) >= 1.0
    pattern = r"'eso\.omega_o', 'law\.omega_c', 'rho'.*law\.omega_c\[0\] < ([0-9.]+)"
    with pytest.raises(ConfigError, match=pattern) as exc:
        make_controller("adrc", {**LINEAR, "eso.omega_o": wo, "law.omega_c": wc, "rho": rho}, 0.05)
    import re

    limit = float(re.search(r"law\.omega_c\[0\] < ([0-9.e+-]+)", str(exc.value)).group(1))
    assert 0.0 < limit < wc
    assert linear_loop_radius(wo, 0.98 * limit, 0.05, rho) < 1.0  # the suggestion is stable
    check_linear_loop((wo,), (0.98 * limit,), 0.05, rho, True)


# ----------------------------------------------------------------------------- baselines
def test_pd_fl_is_the_model_inverse(model: ArmModel) -> None:
    ctrl = PdFl(model, 0.05, kp=[30.0, 40.0], kd=[8.0, 9.0])
    q, dq, qd, dqd, ddqd = ARGS
    ctrl.reset(q)
    tau = ctrl.update(q, dq, qd, dqd, ddqd)
    v = ddqd + np.array([8.0, 9.0]) * (dqd - dq) + np.array([30.0, 40.0]) * (qd - q)
    np.testing.assert_allclose(tau, model.inverse_dynamics(q, dq, v), rtol=1e-12)


def test_csmc_is_a_pd_inside_the_layer_and_bounded_outside(model: ArmModel) -> None:
    lam, k, phi = np.array([4.0, 6.0]), np.array([10.0, 12.0]), np.array([0.5, 0.4])
    _, dq, qd, dqd, ddqd = ARGS
    ctrl = Csmc(model, 0.05, lam, k, phi)
    pd = PdFl(model, 0.05, kp=lam * k / phi, kd=lam + k / phi)
    small = qd + 1e-3  # |s| < phi
    for c in (ctrl, pd):
        c.reset(small)
    np.testing.assert_allclose(ctrl.update(small, dqd, qd, dqd, ddqd), pd.update(small, dqd, qd, dqd, ddqd),
                               rtol=1e-12)
    far = qd - 5.0  # s >> phi: the switching term saturates at k
    v = ddqd + lam * (dqd - dq) + k
    np.testing.assert_allclose(ctrl._compute(far, dq, qd, dqd, ddqd), model.inverse_dynamics(far, dq, v), rtol=1e-12)
    smooth = Csmc(model, 0.05, lam, k, phi, switching="tanh")
    smooth.reset(far)
    smooth.update(far, dq, qd, dqd, ddqd)
    np.testing.assert_allclose(smooth.internals["v"], v, rtol=1e-6)


@pytest.mark.parametrize(("name", "params", "pattern"), [
    ("pd_fl", {"pd_fl.kd": [50.0, 10.0]}, r"'pd_fl\.kp', 'pd_fl\.kd' \(joint 0\).*kd dt = 2\.5 >= 2.*need kd < 40"),
    ("pd_fl", {"pd_fl.kp": [1000.0, 100.0], "pd_fl.kd": [10.0, 10.0]}, r"joint 0.*need kp < 400"),
    ("pd_fl", {"pd_fl.kd": [30.0, 10.0], "rho": 1.5}, r"rho = 1\.5.*kd dt = 2\.25"),
    ("csmc", {"csmc.lambda": 10.0, "csmc.k": 20.0, "csmc.phi": 0.5}, r"'csmc\.lambda', 'csmc\.k', 'csmc\.phi'.*k/phi"),
    ("pid_fl", {"pid_fl.kd": [50.0, 10.0]}, r"'pid_fl\.kp', 'pid_fl\.ki', 'pid_fl\.kd' \(joint 0\).*kd dt = 2\.5 >= 2"),
    ("pid", {"pid.kd": [40.0, 2.0]}, r"'pid\.kp', 'pid\.ki', 'pid\.kd' \(joint 0\).*1 / \(nominal joint inertia\)"),
])
def test_baseline_gains_unstable_at_the_rate_refused(name: str, params: dict[str, Any], pattern: str,
                                                    model: ArmModel) -> None:
    with pytest.raises(ConfigError, match=pattern):
        make_controller(name, params, 0.05, model=model)
    make_controller(name, params, 0.005, model=model)  # the same gains are fine at 200 Hz


@pytest.mark.parametrize(("key", "value", "pattern"), [
    ("pd_fl.kp", -1.0, r"'pd_fl\.kp\[0\]' = -1\.0 is out of range; allowed range \(0, 1e\+06\]"),
    ("pd_fl.kd", ["fast", 1.0], r"'pd_fl\.kd\[0\]' = 'fast' is not a number; allowed range \(0, 1e\+06\]"),
    ("pd_fl.kd", "fast", r"'pd_fl\.kd' = 'fast' must be a list of 2 numbers"),
    ("pd_fl.kd", [1.0, 2.0, 3.0], r"'pd_fl\.kd' .* must be a list of 2 numbers"),
    ("pd_fl.kp", math.nan, r"'pd_fl\.kp\[0\]' = nan is out of range"),
    ("pd_fl.kpp", 1.0, r"unknown PD-FL config key\(s\) \['pd_fl\.kpp'\]"),
    ("csmc.phi", 0.0, r"'csmc\.phi\[0\]' = 0\.0 is out of range; allowed range \(0, 1e\+06\]"),
    ("csmc.switching", "sign", r"'csmc\.switching' = 'sign' is invalid; allowed: one of \['sat', 'tanh'\]"),
    ("csmc.gamma", 1.0, r"unknown CSMC config key\(s\) \['csmc\.gamma'\]"),
    ("pid_fl.ki", 0.0, r"'pid_fl\.ki\[0\]' = 0\.0 is out of range; allowed range \(0, 1e\+06\]"),
    ("pid_fl.kii", 1.0, r"unknown PID-FL config key\(s\) \['pid_fl\.kii'\]"),
    ("pid.kp", [1.0], r"'pid\.kp' .* must be a list of 2 numbers"),
    ("pid.i_clamp", 1.0, r"unknown PID config key\(s\) \['pid\.i_clamp'\]"),
    ("friction.coulomb", [-1.0, 0.0], r"'friction\.coulomb\[0\]' = -1\.0 is out of range; allowed range \[0, 1000\]"),
    ("friction.velocity_scale", [0.0, 0.02], r"'friction\.velocity_scale\[0\]' = 0\.0 is out of range; allowed "
                                             r"range \(0, 100\]"),
    ("friction.stiction", 1.0, r"unknown friction config key\(s\) \['friction\.stiction'\]"),
    ("rho", 0.0, r"'rho' = 0\.0 is out of range; allowed range \(0, 10\]"),
    ("bumpless.tau_s", -1.0, r"'bumpless\.tau_s' = -1\.0 is out of range; allowed range \(0, 10\]"),
])
def test_malformed_gains_name_the_key_and_range(key: str, value: Any, pattern: str, model: ArmModel) -> None:
    name = key.split(".")[0] if key.startswith(("pd_fl", "csmc", "pid")) else "pd_fl"
    with pytest.raises(ConfigError, match=pattern):
        make_controller(name, {key: value}, 0.05, model=model)


def test_bad_period_refused(model: ArmModel) -> None:
    for dt in (0.0, -0.05, math.inf):
        with pytest.raises(ConfigError, match="dt"):
            make_controller("pd_fl", {}, dt, model=model)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("which", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_holds_the_last_safe_command(which: int, bad: float, model: ArmModel) -> None:
    for ctrl in each(model):
        ctrl.reset(ARGS[0])
        np.testing.assert_array_equal(ctrl.update(*ARGS), ctrl.last_command)
        good = ctrl.last_command
        args = [a.copy() for a in ARGS]
        args[which][1] = bad
        tau = ctrl.update(*args)
        if which == 1 and ctrl.name.startswith("adrc"):
            # ADRC counts a non-finite dq as the baselines do, but computes on: the observer's z2
            # stands in for the missing velocity, so the command is not the held one.
            assert ctrl.rejected == 1 and ctrl.last_rejection.startswith("dq = "), ctrl.last_rejection
            assert np.all(np.isfinite(tau)) and not np.array_equal(tau, good)
            assert np.all(np.isfinite(ctrl.update(*ARGS))) and ctrl.rejected == 1
            continue
        assert ctrl.rejected == 1, ctrl.name
        np.testing.assert_array_equal(tau, good)
        name = ("q", "dq", "qd", "dqd", "ddqd")[which]
        assert ctrl.last_rejection.startswith(f"{name} = ")
        # The next good sample is computed again.
        assert np.all(np.isfinite(ctrl.update(*ARGS))) and ctrl.rejected == 1


def test_first_sample_refused_holds_zero_and_adrc_predicts_open_loop(model: ArmModel) -> None:
    for ctrl in each(model):
        ctrl.reset(ARGS[0])
        np.testing.assert_array_equal(ctrl.update([math.nan, 0.0], *ARGS[1:]), [0.0, 0.0])
    adrc = make_controller("adrc", LINEAR, 0.05, model=model)
    adrc.reset(ARGS[0])
    adrc.update(*ARGS)
    z1, z2 = adrc.eso.z1.copy(), adrc.eso.z2.copy()
    adrc.update(ARGS[0] + math.nan, *ARGS[1:])
    # Over the refused period the held input still drives the plant: the estimate follows it.
    acc = adrc.eso.z3 + adrc.internals.U_applied
    np.testing.assert_allclose(adrc.eso.z1, z1 + 0.05 * z2 + 0.5 * 0.05 ** 2 * acc, rtol=1e-12)


def test_wrong_shape_is_an_error_not_a_rejected_sample(model: ArmModel) -> None:
    for ctrl in each(model):
        ctrl.reset(ARGS[0])
        for which in range(5):  # every input, dq too (ADRC's fallback is for NaN, not for a bad call)
            args = list(ARGS)
            args[which] = np.zeros(3)
            name = ("q", "dq", "qd", "dqd", "ddqd")[which]
            with pytest.raises(ValueError, match=rf"{ctrl.name}: {name} has shape \(3,\), expected \(2,\)"):
                ctrl.update(*args)
        assert ctrl.rejected == 0
        with pytest.raises(ValueError, match=r"q0 has shape \(3,\)"):
            ctrl.reset(np.zeros(3))
        with pytest.raises(ValueError, match="dq has shape"):
            ctrl.reset_bumpless(ARGS[0], np.zeros(3), np.zeros(2), *ARGS[2:])


def test_update_before_reset_names_reset(model: ArmModel) -> None:
    for ctrl in [*each(model), PdFl(model, 0.05, kp=30.0, kd=8.0)]:
        with pytest.raises(RuntimeError, match=r"update\(\) before reset\(q0\)"):
            ctrl.update(*ARGS)
        ctrl.reset(ARGS[0])
        assert np.all(np.isfinite(ctrl.update(*ARGS)))
    # reset_bumpless starts a controller too (adrc_node's take-over and arming path).
    for ctrl in each(model):
        ctrl.reset_bumpless(ARGS[0], ARGS[1], np.zeros(2), *ARGS[2:])
        assert np.all(np.isfinite(ctrl.update(*ARGS)))


# ----------------------------------------------------------------------------- saturation
def test_every_controller_saturates(model: ArmModel) -> None:
    rng = np.random.default_rng(7)
    hits = 0
    for ctrl in each(model):
        ctrl.reset(np.zeros(2))
        for _ in range(200):
            tau = ctrl.update(rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2), rng.uniform(-3, 3, 2),
                              rng.uniform(-5, 5, 2), rng.uniform(-50, 50, 2))
            assert np.all(np.abs(tau) <= model.torque_limit)
            hits += bool(np.any(np.abs(tau) == model.torque_limit))
    assert hits > 100


class _WeakArm:
    """Constant M, small actuators: a reference step saturates for many periods."""

    torque_limit = np.array([4.0, 1.5])
    M = np.array([[1.2, 0.4], [0.4, 0.5]])

    def mass_matrix(self, q: Any) -> np.ndarray:
        return self.M


def test_linear_eso_does_not_wind_up_under_saturation() -> None:
    # As tests/test_adrc.py for the nonlinear ESO: M q'' = tau + w integrated exactly, a 1 rad
    # step saturates both joints; the ESO fed with the applied U keeps z3 on M^-1 w.
    dt, arm = 0.05, _WeakArm()
    ctrl = Adrc(AdrcConfig.from_params(LINEAR), arm, dt)
    w = np.array([1.0, -0.5])
    f = np.linalg.solve(arm.M, w)
    q, v = np.array([0.5, -0.2]), np.zeros(2)
    ctrl.reset(q)
    qd, sat, worst = q.copy(), 0, np.zeros(2)
    for k in range(round(10.0 / dt)):
        if k * dt >= 3.0:
            qd = np.array([1.5, 0.8])
        tau = ctrl.update(q, v, qd, [0.0, 0.0], [0.0, 0.0])
        if k * dt >= 3.0:
            sat += bool(np.all(np.abs(tau) >= arm.torque_limit))
            worst = np.maximum(worst, np.abs(ctrl.internals.z3 - f))
        acc = np.linalg.solve(arm.M, tau + w)
        q, v = q + dt * v + 0.5 * dt * dt * acc, v + dt * acc
    assert sat >= 10
    assert np.all(worst < 1.0), worst  # measured 0.4 / 0.3 rad/s^2 (the input jumps at the limits)
    np.testing.assert_allclose(q, qd, atol=1e-3)  # no overshoot-and-hunt from a wound-up z3


# ----------------------------------------------------------------------------- bumpless
def _closed_loop_switch(model: ArmModel, first: str, second: str, switch_k: int = 60, bumpless: bool = True,
                        steps: int = 100) -> np.ndarray:
    """Eq. 17-like tracking on the arm model (RK4 plant, 1 ms), switching at sample switch_k."""
    from uwarm_control.reference import Eq17Reference
    from uwarm_sim.plant import Plant

    ref = Eq17Reference()
    plant = Plant(model, physics_dt=1e-3, q0=ref.sample(0.0)[0])
    a = make_controller(first, {}, 0.05, model=model)
    b = make_controller(second, {}, 0.05, model=model)
    a.reset(plant.q)
    taus = []
    ctrl = a
    for k in range(steps):
        r = ref.sample(k * 0.05)
        if k == switch_k:
            if bumpless:
                b.reset_bumpless(plant.q, plant.dq, taus[-1], *r)
            else:
                b.reset(plant.q)
            ctrl = b
        taus.append(ctrl.update(plant.q, plant.dq, *r))
        plant.step(taus[-1], 0.05)
    return np.array(taus)


# Measured jumps (N m, joint1/joint2): first command minus the old last one: 0 (< 1e-15) for
# every pair. Largest torque step in the 40 periods after the switch, against the running
# loop's own largest step before it (normal) and a plain reset's first jump:
#   pd_fl -> adrc  0.157/0.071 (normal 0.123/0.054; plain 1.09/0.22)
#   adrc -> pd_fl  0.451/0.180 (normal 0.133/0.058; plain 2.13/0.95)
#   adrc -> csmc   0.325/0.132 (plain 1.24/0.54);  csmc -> adrc_paper 0.158/0.071 (plain 1.06/0.20)
#   adrc_paper -> adrc 0.228/0.100 (plain 0.33/0.46): the tuned observer (~200 rad/s) moves
#   z3 from the matched value to the true disturbance within a few periods.
# ADRC takes over within twice its running steps (observer initialized on the old torque);
# PD-FL and CSMC with their own transient plus the blend, well below a plain switch.
# PID-FL and PID match their integral instead (first step after the switch, N m):
#   pd_fl -> pid_fl 0.281/0.122, pid_fl -> pid 0.185, csmc -> pid 0.185/0.083, adrc -> pid 0.327/0.128
#   (the blend would give 0.284, 0.197, 0.202, 0.350). adrc -> pid_fl: 0.641/0.264 (blend 0.687): the
#   default PID-FL gains' own first reaction to ADRC's state, over the 2 % bound whatever the method.
@pytest.mark.parametrize(("first", "second"), [("pd_fl", "adrc"), ("adrc", "pd_fl"), ("adrc", "csmc"),
                                               ("csmc", "adrc_paper"), ("csmc", "pd_fl"), ("adrc_paper", "adrc"),
                                               ("pd_fl", "pid_fl"), ("pid_fl", "pid"), ("pid", "adrc"),
                                               ("csmc", "pid"), ("adrc", "pid")])
def test_bumpless_switch(first: str, second: str, model: ArmModel) -> None:
    taus = _closed_loop_switch(model, first, second)
    steps = np.abs(np.diff(taus, axis=0))
    normal = np.max(steps[20:59], axis=0)  # the torque steps of the running loop before the switch
    np.testing.assert_allclose(taus[60], taus[59], atol=1e-9)  # no jump at the switch
    after = np.max(steps[60:], axis=0)
    assert np.all(after <= 0.02 * model.torque_limit), (after, normal)  # 2 % of the limit per period
    if second.startswith("adrc"):
        assert np.all(after <= 2.0 * normal), (after, normal)


def test_plain_reset_would_jump(model: ArmModel) -> None:
    # The same switch with a plain reset (ADRC's z3 = 0): the torque jumps by the gravity load.
    taus = _closed_loop_switch(model, "pd_fl", "adrc", bumpless=False)
    assert np.max(np.abs(taus[60] - taus[59])) > 1.0


def test_blend_is_second_order() -> None:
    model = FREE
    ctrl = make_controller("pd_fl", {"bumpless.tau_s": 0.1}, 0.05, model=model)
    ctrl.reset_bumpless(*ARGS[:2], np.array([5.0, -2.0]), *ARGS[2:])
    law = PdFl(model, 0.05, ctrl.kp, ctrl.kd)
    law.reset(ARGS[0])
    offsets = [ctrl.update(*ARGS) - law.update(*ARGS) for _ in range(60)]
    for k in range(1, 6):
        np.testing.assert_allclose(offsets[k], offsets[0] * (1 + k * 0.5) * math.exp(-0.5 * k), rtol=1e-9)
    np.testing.assert_allclose(offsets[0] + law.update(*ARGS), [5.0, -2.0], rtol=1e-12)
    assert ctrl._offset is None and np.all(offsets[-1] == 0.0)  # the blend ends
    steps = np.abs(np.diff(offsets, axis=0))
    # Largest step added by the blend: |offset_0| dt / (e T) in continuous time, here sampled.
    assert np.all(np.max(steps, axis=0) <= np.abs(offsets[0]) * 0.5 / math.e * 1.1)


# ----------------------------------------------------------------------------- slew
@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_command_respects_the_rigs_slew_limit(model: ArmModel, name: str) -> None:
    """From rest, towards a far reference: each step at most arm.torque_rate_limit * dt."""
    ctrl = make_controller(name, CONFIG / f"{'adrc' if name.startswith('adrc') else name}.yaml", 0.05, model=model)
    ctrl.reset(np.zeros(2))
    step = model.torque_rate_limit * 0.05
    prev = np.zeros(2)
    for k in range(80):
        tau = ctrl.update(np.zeros(2), np.zeros(2), np.array([1.0, -1.0]) * (k > 3), np.zeros(2), np.zeros(2))
        assert np.all(np.abs(tau - prev) <= step + 1e-12), (k, tau, prev)
        prev = tau
    assert np.any(np.abs(tau) == model.torque_limit)  # and it does get to full torque


def test_adrc_observer_sees_the_slewed_torque(model: ArmModel) -> None:
    ctrl = make_controller("adrc", CONFIG / "adrc.yaml", 0.05, model=model)
    ctrl.reset(np.zeros(2))
    tau = ctrl.update(np.zeros(2), np.zeros(2), np.array([1.0, -1.0]), np.zeros(2), np.zeros(2))
    assert abs(tau[0]) == pytest.approx(model.torque_rate_limit[0] * 0.05)  # slewed from zero
    s = ctrl.internals
    np.testing.assert_allclose(model.mass_matrix(np.zeros(2)) @ s.U_applied, tau, rtol=1e-12)


def test_slew_aware_adrc_rides_out_late_commands_the_unaware_one_does_not() -> None:
    """The HIL failure of issue 8, in the pure loop: for 0.5 s (a DDS stall at start-up) every
    command reaches the arm two periods late, and the driver slews at its limit. An ADRC that
    does not know the slew feeds its observer torque the arm never got and falls into a limit
    cycle; the one that slews itself (the default) tracks as if nothing had happened.

    The drive here slews at half the rig's rate (140 / 55 N m/s: a slower drive, or Eq. 17 at
    twice the speed): with the disturbance-aware gains the rig's own limit no longer binds on
    Eq. 17 (aware and unaware agree to 1e-4 rad), while at half of it the unaware ADRC fails
    with or without the stall (0.26 / 0.40 rad) and the aware one still tracks."""
    from uwarm_control.controllers import controller_params
    from uwarm_control.reference_sources import make_analytic
    from uwarm_core.config import load_params
    from uwarm_sim.plant import make_plant

    scen = CONFIG / "scenarios" / "paper_nominal.yaml"
    p_sim = load_params([CONFIG / "arm.yaml", CONFIG / "sim.yaml", scen], "sim_node")
    p_ref = load_params([CONFIG / "arm.yaml", CONFIG / "reference.yaml", scen], "reference_node")
    slow_drive = [0.5 * r for r in ArmParams.from_params(p_sim).torque_rate_limit]
    p_sim = {**p_sim, "arm.torque_rate_limit": slow_drive}
    # Pinned: the fast gains of before issue 21 (a deadbeat observer, no delay model), which the
    # slew-unaware observer winds up with; the robust gains of today ask for gentler torque.
    fast = {"eso.omega_o": [171.5, 431.8], "law.omega_c": [13.66, 15.34], "loop.command_delay_s": 0.0}
    p_ctl = controller_params(CONFIG, None, {"arm.torque_rate_limit": slow_drive, **fast}, scen)
    dt, late, lag = 0.05, range(0, 10), 2
    rig_step = np.asarray(slow_drive) * dt

    def rmse(nominal: ArmModel | None, stall: bool = True) -> np.ndarray:
        plant, ref = make_plant(p_sim), make_analytic(p_ref)
        ctrl = make_controller("adrc", p_ctl, dt, model=nominal)
        ctrl.reset(plant.measure()[0])
        applied, sent, err = np.zeros(2), [], []
        for k in range(200):
            q, dq = plant.measure()
            r = ref.sample(k * dt)
            sent.append(ctrl.update(q, dq, *r))
            command = sent[-1 - lag] if stall and k in late and len(sent) > lag else sent[-1]
            applied = np.clip(command, applied - rig_step, applied + rig_step)  # the driver's slew
            plant.step(applied, dt)
            err.append(r[0] - q)
        return np.sqrt(np.mean(np.array(err)[60:] ** 2, axis=0))  # t >= 3 s

    unaware = ArmModel(ArmParams.from_params({**p_ctl, "arm.torque_rate_limit": [1e6, 1e6]}))
    aware = rmse(None)
    np.testing.assert_allclose(aware, rmse(None, stall=False), rtol=0.05)  # as without the stall
    assert np.any(rmse(unaware) > 3 * aware), "the test no longer reproduces the limit cycle"


# ----------------------------------------------------------------------------- PID-FL and PID
def test_sampled_pid_limit_is_the_loops_cubic() -> None:
    dt = 0.05
    for kp, ki, kd in ((140.0, 200.0, 22.0), (100.0, 1500.0, 10.0), (30.0, 5.0, 8.0)):
        a = closed_loop(pid_law(kp, ki, kd, dt), dt)  # state (q, q', v_(k-1), I)
        # A direct simulation of the sampled loop: the matrix is its one-period map (e = -q).
        q, dq, integral = 0.1, -0.2, 0.05
        acc = -kp * q - kd * dq + integral
        step = (q + dt * dq + 0.5 * dt * dt * acc, dq + dt * acc, acc, integral - ki * dt * q)
        np.testing.assert_allclose(a @ [q, dq, 0.0, integral], step, rtol=1e-12)
        stable = sampled_pid_radius(kp, ki, kd, dt) < 1.0
        assert (sampled_pid_limit(kp, ki, kd, dt) is None) == stable
    assert sampled_pid_limit(100.0, 1500.0, 10.0, dt) is not None  # Routh's ki < kp kd = 1000, sampled
    why = sampled_pid_limit(140.0, 5000.0, 22.0, dt)
    import re

    ki_max = float(re.search(r"need ki < ([0-9.e+-]+)", why).group(1))
    assert sampled_pid_radius(140.0, 0.99 * ki_max, 22.0, dt) < 1.0
    assert sampled_pid_radius(140.0, 1.01 * ki_max, 22.0, dt) >= 1.0
    assert sampled_pid_limit(140.0, 200.0, 50.0, dt).startswith("kd dt = 2.5")  # the PD part named first


def test_pid_fl_is_the_model_inverse_with_the_integral(model: ArmModel) -> None:
    kp, ki, kd = np.array([30.0, 40.0]), np.array([20.0, 25.0]), np.array([8.0, 9.0])
    ctrl = PidFl(FREE, 0.05, kp, ki, kd)
    q, dq, qd, dqd, ddqd = ARGS
    ctrl.reset(q)
    v = ddqd + kd * (dqd - dq) + kp * (qd - q)
    np.testing.assert_allclose(ctrl.update(q, dq, qd, dqd, ddqd), FREE.inverse_dynamics(q, dq, v), rtol=1e-12)
    np.testing.assert_allclose(ctrl.integral, ki * (qd - q) * 0.05, rtol=1e-12)  # after the command
    np.testing.assert_allclose(ctrl.update(q, dq, qd, dqd, ddqd),
                               FREE.inverse_dynamics(q, dq, v + ki * (qd - q) * 0.05), rtol=1e-12)
    light = PidFl(FREE, 0.05, kp, ki, kd, rho=0.7)  # rho scales M alone (Eq. 18)
    light.reset(q)
    np.testing.assert_allclose(light.update(q, dq, qd, dqd, ddqd), 0.7 * FREE.mass_matrix(q) @ v + FREE.bias(q, dq),
                               rtol=1e-12)


def test_pid_is_independent_joint_with_gravity_at_the_reference(model: ArmModel) -> None:
    kp, ki, kd = np.array([30.0, 8.0]), np.array([20.0, 5.0]), np.array([3.0, 1.0])
    ctrl = Pid(FREE, 0.05, kp, ki, kd)
    q, dq, qd, dqd, ddqd = ARGS
    ctrl.reset(q)
    tau = ctrl.update(q, dq, qd, dqd, ddqd)
    np.testing.assert_allclose(tau, kp * (qd - q) + kd * (dqd - dq) + FREE.gravity(qd), rtol=1e-12)
    # no inertia model: the reference's acceleration and the arm's velocity products do not enter
    ctrl.reset(q)
    np.testing.assert_allclose(ctrl.update(q, dq, qd, dqd, 10 * ddqd), tau, rtol=1e-12)
    assert make_controller("pid", {"rho": 0.5}, 0.05, model=FREE).rho == 1.0  # rho does not apply


def test_pid_gains_checked_over_the_inertia_range(model: ArmModel) -> None:
    (lo1, hi1), (lo2, hi2) = joint_inertia_range(model)
    assert 0.39 < lo1 < 0.40 and 0.99 < hi1 < 1.0 and 0.10 < lo2 < 0.11 and 0.16 < hi2 < 0.17
    # kd dt / m < 2 must hold at the smallest inertia: just below passes, just above is refused
    kd = 2.0 / 0.05 * lo1
    Pid(model, 0.05, [1.0, 16.0], [0.1, 16.0], [0.98 * kd, 2.0])
    with pytest.raises(ConfigError, match=r"\(joint 0\).*kd dt"):
        Pid(model, 0.05, [1.0, 16.0], [0.1, 16.0], [1.02 * kd, 2.0])
    # the integral's limit (Routh: ki < kp kd / m) binds at the largest inertia: ki = 150 is stable
    # on joint 2's smallest inertia (radius 0.95) and refused on its largest (1.02)
    assert sampled_pid_radius(16.0 / lo2, 150.0 / lo2, 2.0 / lo2, 0.05) < 1.0
    with pytest.raises(ConfigError, match=r"\(joint 1\).*inertia\) = [0-9.]+: spectral radius .*need ki <"):
        Pid(model, 0.05, [100.0, 16.0], [100.0, 150.0], [12.0, 2.0])
    # PID-FL: the PD part stable (kp dt / 2 = 3.5 < kd = 22), the integral too fast at any rate
    with pytest.raises(ConfigError, match=r"'pid_fl\.kp', 'pid_fl\.ki', 'pid_fl\.kd' \(joint 1\).*rho = 1: spectral "
                                          r"radius .* >= 1 at ki = 5000; need ki < [0-9.]+ for kp = 140"):
        make_controller("pid_fl", {"pid_fl.ki": [200.0, 5000.0]}, 0.05, model=model)


class _Naive:
    """The same law with its integral always integrating: what the anti-windup prevents."""

    def _applied(self, tau_sat: np.ndarray, tau: np.ndarray) -> None:
        self.integral = self.integral + self._step


class _NaivePidFl(_Naive, PidFl):
    pass


class _NaivePid(_Naive, Pid):
    pass


class _WeakRig(_WeakArm):
    """_WeakArm with a slew limit, a bias and gravity of zero (the laws' model calls)."""

    torque_rate_limit = np.array([40.0, 15.0])

    def bias(self, q: Any, dq: Any) -> np.ndarray:
        return np.zeros(2)

    def gravity(self, q: Any) -> np.ndarray:
        return np.zeros(2)


def _blocked_then_released(ctrl: Any, blocked_s: float = 3.0, horizon: float = 10.0) -> dict[str, np.ndarray]:
    """The arm is held (an obstacle) while the reference is 0.3 rad away, so the torque saturates;
    then released, with a constant disturbance w. Plant M q'' = tau + w, exact per period."""
    arm, dt = ctrl.model, ctrl.dt
    w = np.array([0.5, -0.3])
    q, v = np.array([0.5, -0.2]), np.zeros(2)
    qd = q + np.array([0.3, -0.3])
    ctrl.reset(q)
    e, integral, clipped = [], [], 0
    for k in range(round(horizon / dt)):
        tau = ctrl.update(q, v, qd, np.zeros(2), np.zeros(2))
        if k * dt < blocked_s:
            clipped += bool(np.any(np.abs(tau) >= arm.torque_limit))
        else:
            acc = np.linalg.solve(arm.M, tau + w)
            q, v = q + dt * v + 0.5 * dt * dt * acc, v + dt * acc
        e.append(q - qd)
        integral.append(ctrl.integral.copy())
    e_arr, i_arr = np.array(e), np.array(integral)
    k_rel = round(blocked_s / dt)
    return {"clipped": np.array(clipped), "integral": np.max(np.abs(i_arr[:k_rel]), axis=0),
            "overshoot": np.max(np.sign(qd - np.array([0.5, -0.2])) * e_arr[k_rel:], axis=0),
            "final": np.abs(e_arr[-1])}


@pytest.mark.parametrize(("law", "naive", "gains"), [
    (PidFl, _NaivePidFl, ([30.0, 30.0], [40.0, 40.0], [10.0, 10.0])),
    (Pid, _NaivePid, ([30.0, 12.0], [40.0, 16.0], [8.0, 3.0])),
])
def test_a_saturated_joints_integral_does_not_wind_up(law: Any, naive: Any, gains: Any) -> None:
    # Measured: with the anti-windup the integral stays at 0 while blocked (every command clipped
    # from the first, by the slew then the limit) and the released arm overshoots 0.087 / 0.094 rad
    # (PID-FL), 0.074 / 0.081 (PID) while its integral takes up w; integrating regardless winds the
    # integral to ki e t_blocked = 36 and overshoots by 4-10 rad.
    good = _blocked_then_released(law(_WeakRig(), 0.05, *gains))
    bad = _blocked_then_released(naive(_WeakRig(), 0.05, *gains))
    assert good["clipped"] >= 50 and bad["clipped"] >= 50  # the joints were saturated while blocked
    assert np.all(good["integral"] < 0.05), good
    assert np.all(bad["integral"] > 10.0), bad  # the test's blocked arm does wind a naive integral
    assert np.all(good["overshoot"] < 0.12), good
    assert np.all(bad["overshoot"] > 1.0), bad
    assert np.all(good["final"] < 1e-3), good  # the integral still rejects the constant w


def test_pid_bumpless_take_over_matches_the_integral(model: ArmModel) -> None:
    q, dq, qd, dqd, ddqd = ARGS
    tau_prev = np.array([3.0, -1.0])
    for name in ("pid_fl", "pid"):
        ctrl = make_controller(name, {}, 0.05, model=FREE)
        ctrl.reset_bumpless(q, dq, tau_prev, qd, dqd, ddqd)
        np.testing.assert_allclose(ctrl.update(q, dq, qd, dqd, ddqd), tau_prev, rtol=1e-12)
        assert ctrl._offset is None  # matched by the integral, no blend
        ctrl.reset(q)
        assert np.all(ctrl.integral == 0.0)  # a reset starts it from zero


# ----------------------------------------------------------------------------- friction feedforward
FRICTION = {"friction.coulomb": [1.0, 0.6], "friction.viscous": [0.32, 0.17], "friction.velocity_scale": [0.02, 0.02]}


def test_friction_feedforward_is_the_sims_friction_law_on_the_reference() -> None:
    from uwarm_core.friction import NominalFriction
    from uwarm_sim.actuators import Actuators

    from uwarm_core import kernel

    nominal = NominalFriction.from_params(FRICTION)
    act = Actuators(coulomb_friction=(1.0, 0.6), viscous_friction=(0.32, 0.17),
                    friction_velocity_scale=(0.02, 0.02)).kernel_params(FREE)
    # the same values: the same torque, from one function
    for w in (-1.0, -0.01, 0.0, 0.003, 0.7):
        np.testing.assert_allclose(nominal.torque([w, w]), [kernel.friction(act, j, w) for j in range(2)], rtol=1e-15)
    _, dq, qd, dqd, ddqd = ARGS
    q = qd - 0.01  # near the reference: no controller saturates
    ff = nominal.torque(dqd)
    for name in CONTROLLERS:
        with_ff, without = (make_controller(name, {**LINEAR, **p} if name == "adrc" else p, 0.05, model=FREE)
                            for p in (FRICTION, {}))
        for c in (with_ff, without):
            c.reset(q)
        # added before the limits, on the reference velocity (the measured one does not enter)
        np.testing.assert_allclose(with_ff.update(q, dq, qd, dqd, ddqd) - without.update(q, dq, qd, dqd, ddqd), ff,
                                   rtol=1e-9, err_msg=name)
        assert with_ff.extras()["tau_ff"] == pytest.approx(ff) if name != "pid" else True
    assert NominalFriction.from_params({}).zero  # nothing configured: no feedforward


class _FrictionArm(_WeakArm):
    torque_limit = np.array([50.0, 50.0])
    torque_rate_limit = np.array([1e9, 1e9])


def test_adrc_observer_is_told_the_feedforward() -> None:
    """M q'' = tau - F(q'), F the friction law: with the exact feedforward z3 learns only what it
    leaves over, and the loop is not compensated twice; without it z3 learns -M^-1 F."""
    from uwarm_core.friction import NominalFriction

    arm, dt = _FrictionArm(), 0.05
    friction = NominalFriction.from_params(FRICTION)
    fine = 50  # plant sub-steps per period: the friction is stiff near zero speed

    def run(params: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ctrl = make_controller("adrc", {**LINEAR, "eso.omega_o": 100.0, **params}, dt, model=arm)
        q, v = np.array([0.0, 0.0]), np.array([0.3, 0.6])
        ctrl.reset(q)
        ctrl.eso.reset(q, v)
        z3, f, err = [], [], []
        for k in range(200):
            t = k * dt
            qd, dqd, ddqd = (np.array([0.3, 0.3]) * np.sin(t), np.array([0.3, 0.3]) * np.cos(t),
                             -np.array([0.3, 0.3]) * np.sin(t))
            qd[1], dqd[1], ddqd[1] = 2 * qd[1], 2 * dqd[1], 2 * ddqd[1]
            tau = ctrl.update(q, v, qd, dqd, ddqd)
            if t >= 3.0:
                z3.append(ctrl.internals.z3.copy())
                f.append(-np.linalg.solve(arm.M, friction.torque(v)))
                err.append(qd - q)
            for _ in range(fine):
                acc = np.linalg.solve(arm.M, tau - friction.torque(v))
                q, v = q + dt / fine * v, v + dt / fine * acc
        return np.array(z3), np.array(f), np.sqrt(np.mean(np.array(err) ** 2, axis=0))

    z3_ff, f, rmse_ff = run(FRICTION)
    z3_plain, _, rmse_plain = run({})
    rms = np.sqrt(np.mean(f ** 2, axis=0))
    # without the feedforward the observer carries the friction; with it, only the residual
    assert np.all(np.sqrt(np.mean((z3_plain - f) ** 2, axis=0)) < 0.5 * rms)
    assert np.all(np.sqrt(np.mean(z3_ff ** 2, axis=0)) < 0.25 * rms), (z3_ff, rms)
    # no double compensation: the feedforward makes tracking better, not worse
    assert np.all(rmse_ff < rmse_plain), (rmse_ff, rmse_plain)


# ----------------------------------------------------------------------------- closed loop
def test_friction_feedforward_removes_adrcs_reversal_peaks() -> None:
    """paper_disturbance at 20 Hz, encoder on, as bench/controllers.py: with the simulator's own
    friction as the nominal one (a development check; the rig's comes from identification) the
    [3, 10] s peak after joint 2's velocity reversal falls. Measured with the robust gains (issue 21)
    0.0104 / 0.0329 rad without, 0.0057 / 0.0091 with the feedforward."""
    from uwarm_core.config import load_params
    from uwarm_lab.offline import run_scenario

    sim = load_params(CONFIG / "arm.yaml", "sim_node")
    friction = {"friction.coulomb": sim["actuators.coulomb_friction"],
                "friction.viscous": sim["actuators.viscous_friction"],
                "friction.velocity_scale": sim["actuators.friction_velocity_scale"]}

    def window_max(overrides: dict[str, Any]) -> np.ndarray:
        run = run_scenario(CONFIG, "paper_disturbance", overrides, controller="adrc",
                           sim_overrides={"sensors.enabled": True, "duration_s": 10.0})
        sel = run.t >= 3.0
        return np.max(np.abs(run.error[sel]), axis=0)

    plain, compensated = window_max({}), window_max(friction)
    assert plain[1] > 0.02, plain  # the reversal peak the feedforward is for
    assert compensated[1] < 0.4 * plain[1] and compensated[0] < plain[0], (plain, compensated)


@pytest.mark.parametrize("name", ["pid_fl", "pid"])
def test_the_integral_baselines_reject_eq19_where_pd_fl_cannot(name: str) -> None:
    """paper_disturbance at 20 Hz, encoder on, the committed (tuned) gains: Eq. 19's constant part
    is what an integral is for. RMSE after 3 s with the robust gains, measured: PD-FL 0.182 / 0.352
    rad, PID-FL 0.052 / 0.141, PID 0.084 / 0.136."""
    from uwarm_lab.offline import run_scenario

    def late_rmse(controller: str) -> np.ndarray:
        run = run_scenario(CONFIG, "paper_disturbance", controller=controller, sim_overrides={"sensors.enabled": True})
        assert run.rejected == 0
        return run.rmse(3.0)

    pd, ours = late_rmse("pd_fl"), late_rmse(name)
    assert np.all(ours < 0.5 * pd), (ours, pd)


@pytest.mark.parametrize("model_ms", [45.0, 50.0, 55.0])
def test_adrc_holds_one_period_of_delay_known_to_5_ms(model_ms: float) -> None:
    """A plant delay of exactly one period (50 ms, RS232 at 9600 bps is about 45), the controller's
    model 5 ms short, right or 5 ms long. The plant's torque report then lags a whole period behind
    the last command; a model under one period once took that lag for a saturation and fed the ESO
    the older command: limit-cycled at 0.12 / 0.27 rad (rho 1). Measured now: 0.041 / 0.081 at most."""
    from uwarm_core.config import load_params
    from uwarm_lab.offline import run_scenario
    from uwarm_lab.robustness import classify

    limit = load_params(CONFIG / "arm.yaml", "sim_node")["arm.torque_limit"]
    run = run_scenario(CONFIG, "paper_disturbance", {"loop.command_delay_s": model_ms / 1e3}, controller="adrc",
                       sim_overrides={"sensors.enabled": True, "actuators.command_delay_s": 0.05})
    assert classify(run, limit)[0] is None
    assert np.all(run.rmse() < [0.08, 0.12]), run.rmse()


def test_a_report_of_the_torque_in_effect_corrects_the_command_the_delay_says_it_is() -> None:
    """With whole periods of delay modelled (96 ms at 20 Hz: one), the ESO takes the plant's report as the input
    issued that many periods before the last, and leaves the last one's entry alone."""
    eso = LinearEso([10.0, 10.0], 0.05, 0.096)
    assert eso.lag == 1
    eso.reset([0.0, 0.0])
    eso.step([0.0, 0.0], [1.0, 2.0], in_effect=[0.5, 0.25])
    assert eso.history[0] == [1.0, 2.0] and eso.history[1] == [0.5, 0.25]


def test_a_clipped_report_near_an_older_command_is_a_clip_not_a_lag() -> None:
    """A drive's limit holds its report at ~8 N m while the commands pass through it (7.99, 8.2, then 8.768 in
    effect): the report 7.997 is 7 mN m from the older 7.99, inside the report's tolerance, but it is a clip of
    the command in effect, so it is news (HIL once fed the ESO the 8.768 for it). A report of an older command
    that no clip of the one in effect explains is a lag: no news. So is the command in effect itself, quantized."""
    from uwarm_control.adrc import report_is_news

    tol = [0.028, 0.011]
    older = [[8.768, 2.132], [8.2, 2.077], [7.99, 2.13]]
    assert report_is_news([7.997, 2.134], [8.768, 2.132], older, tol)
    assert not report_is_news([8.2, 2.077], [7.5, 2.132], [[7.5, 2.132], [8.2, 2.077]], tol)  # larger: a lag
    assert not report_is_news([8.766, 2.134], [8.768, 2.132], older, tol)
    assert report_is_news([0.0, 0.0], [8.768, 2.132], [*older, [0.0, 0.0]], tol)  # nothing applied: always news
    assert not report_is_news([7.99, 2.13], None, older, tol)  # nothing in effect yet: any of the last


def test_adrc_commissioned_for_96_ms_holds_with_a_drives_quantized_torque_report(monkeypatch) -> None:
    """A loop of 96 ms from sample to torque (a line's answer after the driver's wait, every state a cycle late:
    uwarm_driver.cycle_timing), the drives reporting their torque in per-mille of rated (uwarm_driver.units),
    never equal to a command. The ESO once
    matched a lagging report by equality, so it took every quantized report for the last period's input, a
    period early: 0.76 rad of limit cycle in the lockstep sim, the arm driven to its limit in HIL. Matched by the
    modelled delay, the loop tracks as with an exact report (measured 0.037 / 0.034 rad either way)."""
    import yaml
    from uwarm_core.config import load_params
    from uwarm_lab.offline import run_scenario
    from uwarm_lab.overrides import model_overrides
    from uwarm_lab.robustness import classify
    from uwarm_sim.plant import Plant

    from uwarm_driver import units

    rated = yaml.safe_load((CONFIG / "driver.yaml").read_text())["/**"]["ros__parameters"]["rated_torque"]
    exact = Plant.applied_torque.fget
    quantized = property(lambda plant: np.array([units.permille_to_nm(units.nm_to_permille(t, r), r)
                                                 for t, r in zip(exact(plant).tolist(), rated, strict=True)]))
    overlay = model_overrides(CONFIG / "commissioned" / "adrc_96ms.yaml")
    sim = {"actuators.command_delay_s": 0.096}
    reference = run_scenario(CONFIG, "paper_nominal", overlay, sim_overrides=sim).rmse()
    monkeypatch.setattr(Plant, "applied_torque", quantized)
    run = run_scenario(CONFIG, "paper_nominal", overlay, sim_overrides=sim)
    assert classify(run, load_params(CONFIG / "arm.yaml", "sim_node")["arm.torque_limit"])[0] is None
    np.testing.assert_allclose(run.rmse(), reference, rtol=0.05)
    assert np.all(run.rmse() < 0.06), run.rmse()


def test_a_repeated_state_is_held_not_taken_for_an_arm_that_stopped(monkeypatch) -> None:
    """A driver whose drives' answer missed its cycle publishes its last feedback again (a new stamp, the same
    position and velocity). Taken as a measurement, it tells ADRC's observer the arm stopped for a period: at the
    9600 bps line's 38 ms with its commissioned set, one state in 10 repeated took paper_nominal from 0.021 to
    0.067 rad (joint 1). Held (``repeated_state.repeats``: the last command, the observer predicting), it tracks
    as with none. At rest a repeat is a measurement: a still arm's encoder reads the same."""
    from pathlib import Path

    from uwarm_control.repeated_state import repeats
    from uwarm_lab.offline import run_scenario
    from uwarm_lab.overrides import model_overrides
    from uwarm_sim.plant import Plant

    assert repeats([1.0, 0.5], [0.4, 0.0], ([1.0, 0.5], [0.4, 0.0]), 0.05)
    assert not repeats([1.0, 0.5], [0.01, 0.0], ([1.0, 0.5], [0.01, 0.0]), 0.05)  # 0.5 mrad a period: too slow
    assert not repeats([1.0, 0.5], [0.4, 0.0], ([1.0, 0.5001], [0.4, 0.0]), 0.05)
    assert not repeats([1.0], [0.4], None, 0.05)
    overlay = model_overrides(Path(CONFIG) / "commissioned" / "adrc_38ms.yaml")
    sim = {"actuators.command_delay_s": 0.038}
    clean = run_scenario(CONFIG, "paper_nominal", overlay, sim_overrides=sim).rmse()
    measure, seen = Plant.measure, {"k": 0, "last": None}

    def every_tenth_repeated(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
        seen["k"] += 1
        if seen["last"] is not None and seen["k"] % 10 == 0:
            return seen["last"]
        seen["last"] = tuple(x.copy() for x in measure(plant))
        return seen["last"]

    monkeypatch.setattr(Plant, "measure", every_tenth_repeated)
    run = run_scenario(CONFIG, "paper_nominal", overlay, sim_overrides=sim)
    np.testing.assert_allclose(run.rmse(), clean, rtol=0.1)
