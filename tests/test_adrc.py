"""AdrcConfig validation and Adrc behaviour on a stand-in arm (no uwarm_sim model needed)."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from uwarm_control.adrc import Adrc
from uwarm_control.adrc_config import TABLE3, AdrcConfig
from uwarm_control.eso import Eso
from uwarm_control.td import Td
from uwarm_core.config import ConfigError, load_params

ROOT = Path(__file__).resolve().parents[1]
ADRC_YAML = ROOT / "config" / "adrc.yaml"
LIMIT = np.array([28.0, 11.0])


class StandInArm:
    """mass_matrix(q) and torque_limit, like uwarm_core.model.ArmModel; SPD for all q."""

    torque_limit = LIMIT

    def __init__(self, constant: bool = False) -> None:
        self.constant = constant

    def mass_matrix(self, q: Any) -> np.ndarray:
        c2 = 1.0 if self.constant else math.cos(float(q[1]))
        return np.array([[1.0 + 0.2 * c2, 0.3 + 0.1 * c2], [0.3 + 0.1 * c2, 0.5]])


def make(params: dict[str, Any] | None = None, dt: float = 0.05, constant: bool = False) -> Adrc:
    ctrl = Adrc(AdrcConfig.from_params(params or {}), StandInArm(constant), dt)
    ctrl.reset([0.5, -0.2])
    return ctrl


# ----------------------------------------------------------------------------- config
def test_defaults_are_table3_and_match_the_params_file() -> None:
    cfg = AdrcConfig.from_params({})
    assert cfg == AdrcConfig()
    assert (cfg.td_r, cfg.eso_b1, cfg.eso_b2, cfg.eso_b3) == (
        TABLE3["td.r"], (2000.0, 2000.0), (1290.0, 1936.0), (1200.0, 780.0))
    assert (cfg.nlsef_r1, cfg.nlsef_h1, cfg.nlsef_c) == ((100.0, 100.0), (0.01, 0.01), (2.7, 1.3))
    assert cfg.eso_delta == (0.03, 0.03) and cfg.eso_alpha == (1.0, 0.5, 0.25) and cfg.td_h == 0.01
    # The file runs the tuned linear variant; its Table 3 keys and 20 Hz choices equal the
    # code's defaults (the adrc_paper preset), so switching the kinds back gives the paper.
    from_file = AdrcConfig.from_params(load_params(ADRC_YAML, "adrc_node"))
    assert (from_file.eso_kind, from_file.law_kind) == ("linear", "linear")
    assert dataclasses.replace(from_file, eso_kind="nonlinear", law_kind="fhan",
                               eso_omega_o=cfg.eso_omega_o, eso_order=cfg.eso_order, law_omega_c=cfg.law_omega_c) == cfg
    assert (cfg.eso_kind, cfg.law_kind) == ("nonlinear", "fhan")


def test_rclpy_array_values_accepted() -> None:
    import array

    cfg = AdrcConfig.from_params({"eso.b2": array.array("d", [1000.0, 1500.0]),
                                  "nlsef.c": np.array([2.0, 1.0])})
    assert cfg.eso_b2 == (1000.0, 1500.0) and cfg.nlsef_c == (2.0, 1.0)


def test_node_keys_are_ignored_and_scalars_broadcast() -> None:
    cfg = AdrcConfig.from_params({"loop.rate_hz": 20.0, "arm.link_mass": [1.0, 2.0], "reference.kind": "eq17",
                                  "eso.delta": 0.05, "rho": 1.3})
    assert cfg.eso_delta == (0.05, 0.05) and cfg.rho == 1.3


@pytest.mark.parametrize(("key", "value"), [
    ("td.r", 0.0), ("td.r", [10.0, -1.0]), ("td.h", 0.0), ("eso.b1", -2000.0), ("eso.b2", 0.0),
    ("eso.b3", [1200.0, 0.0]), ("eso.delta", 0.0), ("eso.alpha", [1.0, 0.5, 0.0]),
    ("eso.alpha", [1.0, 0.5]), ("eso.substeps", 0), ("eso.substeps", 2.5), ("eso.substeps", True),
    ("nlsef.r1", 0.0), ("nlsef.h1", -0.01), ("nlsef.c", 0.0), ("nlsef.kd_dt_max", 0.0),
    ("nlsef.velocity", "encoder"), ("rho", 0.0), ("rho", "1"), ("reference.mode", "eso"),
    ("reference.feedforward", "yes"), ("eso.beta1", 2000.0), ("eso.kind", "lin"), ("law.kind", "pid"),
    ("eso.omega_o", 0.0), ("eso.omega_o", [40.0, -1.0]), ("eso.omega_o", "fast"), ("law.omega_c", 0.0),
    ("law.omega_c", [10.0, math.inf]), ("law.gain", 1.0),
])
def test_invalid_values_refused_naming_the_key(key: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        AdrcConfig.from_params({key: value})


def test_unstable_observer_refused_with_gains_and_limit() -> None:
    with pytest.raises(ConfigError, match=r"eso\.b1.*eso\.b3.*l1 = .*Routh.*eso\.b3\[0\] < "):
        AdrcConfig.from_params({"eso.b3": [1e7, 780.0]})


def test_effective_h1_rule() -> None:
    cfg = AdrcConfig()
    np.testing.assert_allclose(cfg.effective_h1(0.05), [2 * 2.7 * 0.05 / 1.0, 2 * 1.3 * 0.05 / 1.0])
    np.testing.assert_allclose(cfg.effective_h1(0.001), [0.01, 0.01])  # Table 3 where it fits
    table3 = AdrcConfig.from_params({"nlsef.kd_dt_max": math.inf})
    np.testing.assert_allclose(table3.effective_h1(0.05), [0.01, 0.01])


def test_bad_period_refused() -> None:
    for dt in (0.0, -0.05, math.nan):
        with pytest.raises(ConfigError, match="dt"):
            Adrc(AdrcConfig(), StandInArm(), dt)


# ----------------------------------------------------------------------------- behaviour
def test_reset_starts_at_q0_at_rest() -> None:
    ctrl = make()
    np.testing.assert_array_equal(ctrl.eso.z1, [0.5, -0.2])
    np.testing.assert_array_equal(ctrl.eso.z2, 0.0)
    np.testing.assert_array_equal(ctrl.eso.z3, 0.0)
    np.testing.assert_array_equal(ctrl.td.v1, [0.5, -0.2])
    np.testing.assert_array_equal(ctrl.td.v2, 0.0)
    # At rest on the reference with no disturbance yet: no torque.
    tau = ctrl.update([0.5, -0.2], [0.0, 0.0], [0.5, -0.2], [0.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)


def test_direct_mode_and_feedforward() -> None:
    args = ([0.5, -0.2], [0.1, 0.0], [0.6, -0.1], [0.3, 0.2], [0.7, -0.4])
    a, b = make({"reference.feedforward": True}), make({"reference.feedforward": False})
    a.update(*args)
    b.update(*args)
    np.testing.assert_array_equal(a.internals.v1, args[2])
    np.testing.assert_array_equal(a.internals.v2, args[3])
    np.testing.assert_allclose(a.internals.u - b.internals.u, args[4], rtol=1e-12)
    np.testing.assert_allclose(a.internals.error, np.subtract(args[2], args[0]))


def test_td_mode_runs_the_td_on_qd() -> None:
    ctrl = make({"reference.mode": "td", "reference.feedforward": False})
    td = Td(ctrl.config.td_r, 0.05)
    td.reset([0.5, -0.2])
    for k in range(5):
        qd = [0.5 + 0.1 * k, -0.2]
        ctrl.update([0.5, -0.2], [0.0, 0.0], qd, [9.0, 9.0], [9.0, 9.0])  # dqd, ddqd unused
        v1, v2 = td.step(qd)
        np.testing.assert_allclose(ctrl.internals.v1, v1, rtol=1e-15)
        np.testing.assert_allclose(ctrl.internals.v2, v2, rtol=1e-15)


def test_velocity_source() -> None:
    args = ([0.5, -0.2], [0.6, -0.1], [0.3, 0.2], [0.0, 0.0])
    eso_a, eso_b = make({"nlsef.velocity": "eso"}), make({"nlsef.velocity": "eso"})
    # The paper's variant ignores dq entirely.
    np.testing.assert_array_equal(eso_a.update(args[0], [5.0, 5.0], *args[1:]),
                                  eso_b.update(args[0], [-5.0, 0.0], *args[1:]))
    meas, meas_nan = make({"nlsef.velocity": "measured"}), make({"nlsef.velocity": "measured"})
    tau_meas = meas.update(args[0], [0.3, 0.2], *args[1:])  # dq = dqd: no derivative error
    assert not np.allclose(tau_meas, eso_a.internals.tau)
    # Missing velocity (NaN from the node) falls back to z2 per joint, never NaN torque.
    tau_nan = meas_nan.update(args[0], [math.nan, math.nan], *args[1:])
    np.testing.assert_array_equal(tau_nan, eso_a.internals.tau)


def test_torque_never_exceeds_limits_and_applied_u_is_consistent() -> None:
    rng = np.random.default_rng(3)
    ctrl = make()
    model = StandInArm()
    saturated = 0
    for _ in range(500):
        q = rng.uniform(-3, 3, 2)
        tau = ctrl.update(q, rng.uniform(-5, 5, 2), rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2),
                          rng.uniform(-50, 50, 2))
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= LIMIT)
        s = ctrl.internals
        np.testing.assert_allclose(model.mass_matrix(q) @ s.U_applied, tau, rtol=1e-9, atol=1e-9)
        saturated += bool(np.any(np.abs(s.tau) == LIMIT))
        if not np.any(np.abs(s.tau) == LIMIT):
            np.testing.assert_array_equal(s.U_applied, s.U)
    assert saturated > 50  # the random cases do exercise the limits


class WeakArm(StandInArm):
    """Constant M with small actuators, so a reference step saturates for many periods."""

    torque_limit = np.array([4.0, 1.5])

    def __init__(self) -> None:
        super().__init__(constant=True)


def test_no_observer_windup_under_saturation() -> None:
    # Plant M q'' = tau + w with constant M and w, integrated exactly over each period, so
    # the true total disturbance is f = M^-1 w. A 1 rad reference step saturates both
    # joints for ~0.75 s. The ESO fed with the applied U must keep z3 on f; a twin ESO fed
    # with the commanded U (what a naive implementation does) winds up.
    dt = 0.05
    arm = WeakArm()
    # The paper's ADRC with a stiffer linear zone than the default's, so the step saturates long enough.
    ctrl = Adrc(AdrcConfig(nlsef_kd_dt_max=1.2), arm, dt)
    M = arm.mass_matrix([0.0, 0.0])
    w = np.array([1.0, -0.5])
    f = np.linalg.solve(M, w)
    q, v = np.array([0.5, -0.2]), np.zeros(2)
    ctrl.reset(q)
    naive = Eso(ctrl.config.eso_b1, ctrl.config.eso_b2, ctrl.config.eso_b3, ctrl.config.eso_alpha,
                ctrl.config.eso_delta, dt, ctrl.config.eso_substeps)
    naive.reset(q)
    U_cmd = np.zeros(2)
    qd = q.copy()
    sat_steps, err_applied, err_naive = 0, [], []
    for k in range(round(10.0 / dt)):
        if k * dt >= 3.0:
            qd = np.array([1.5, 0.8])  # the step, once z3 has settled on f
        tau = ctrl.update(q, v, qd, [0.0, 0.0], [0.0, 0.0])
        naive.step(q, U_cmd)
        U_cmd = ctrl.internals.U
        if k * dt >= 3.0:
            sat_steps += bool(np.all(np.abs(tau) >= arm.torque_limit))
            err_applied.append(np.abs(ctrl.internals.z3 - f))
            err_naive.append(np.abs(naive.z3 - f))
        acc = np.linalg.solve(M, tau + w)
        q, v = q + dt * v + 0.5 * dt * dt * acc, v + dt * acc
    assert sat_steps >= 10  # measured 15
    worst_applied, worst_naive = np.max(err_applied, axis=0), np.max(err_naive, axis=0)
    # Measured: 1.6 / 1.4 rad/s^2 with the applied U (the 20 Hz sampling transient of the
    # observer when the input jumps; 0.07 at 100 Hz), 25 / 59 with the commanded U.
    assert np.all(worst_applied < 3.0), worst_applied
    assert np.all(worst_naive > 8.0 * worst_applied), (worst_naive, worst_applied)
    np.testing.assert_allclose(ctrl.internals.z3, f, atol=0.05)  # settled again at the end
    np.testing.assert_allclose(q, qd, atol=0.01)


def test_update_is_cheap() -> None:
    # Budget: well under 1 ms per period for both joints (measured ~50 us).
    ctrl = make()
    args = (np.array([0.5, -0.2]), np.zeros(2), np.array([0.6, -0.1]), np.zeros(2), np.zeros(2))
    ctrl.update(*args)
    n = 2000
    start = time.perf_counter()
    for _ in range(n):
        ctrl.update(*args)
    assert (time.perf_counter() - start) / n < 1e-3
