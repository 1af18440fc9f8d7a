"""The sampled loop with a delay (uwarm_control.sampled), each controller's linearization and the
margins (uwarm_control.margins, `uwarm margins`)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from uwarm_control.controllers import make_controller
from uwarm_control.eso import LinearEso
from uwarm_control.sampled import LinearLaw, closed_loop, hold_split, prediction, radius

from uwarm_control import margins

DT = 0.05


def test_hold_split_is_the_delayed_zoh_integral() -> None:
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([0.0, 1.0])

    def integral(t0: float, t1: float) -> np.ndarray:
        # int_t0^t1 e^(A (T - t)) B dt = e^(A (T - t1)) Gamma(t1 - t0), Gamma by Van Loan's exponential
        aug = np.zeros((3, 3))
        aug[:2, :2], aug[:2, 2] = a, b
        return expm(a * (DT - t1)) @ expm(aug * (t1 - t0))[:2, 2]

    for delay, m in ((0.0, 0), (0.013, 0), (0.05, 1), (0.07, 1), (0.12, 2)):
        lag, g1, g0 = hold_split(2, DT, delay)
        d = delay - lag * DT
        assert lag == m
        np.testing.assert_allclose(g1, integral(0.0, d), atol=1e-9)
        np.testing.assert_allclose(g0, integral(d, DT), atol=1e-9)


def test_prediction_integrates_the_commands_in_flight() -> None:
    a = np.diag([1.0, 1.0], 1)  # the ESO's chain: z1' = z2, z2' = z3 + U, z3' = 0
    b = np.array([0.0, 1.0, 0.0])
    x0 = np.array([0.1, 0.2, 0.3])
    for delay, h in ((0.03, [1.5]), (0.07, [1.0, 2.0]), (0.11, [-1.0, 0.5, 2.0])):
        e, g = prediction(3, DT, delay)
        lag = len(h) - 1
        d = delay - lag * DT

        def f(t: float, x: np.ndarray, h: list[float] = h, d: float = d, lag: int = lag) -> np.ndarray:
            i = lag if t < d else lag - 1 - int((t - d) // DT)  # the oldest acts first (sampled doc)
            return a @ x + b * h[i]

        sol = solve_ivp(f, (0.0, delay), x0, max_step=1e-4, rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(e @ x0 + g @ np.array(h), sol.y[:, -1], atol=1e-8)


def test_delay_margin_of_an_integrator_loop_is_known_analytically() -> None:
    # q' = v, v_k = -K q_k, the command delay d < T: q_(k+1) = (1 - K (T - d)) q_k - K d q_(k-1), whose
    # roots leave the unit circle when K d = 1 (Jury, K T < 2): the delay margin is 1/K exactly.
    for gain_k in (25.0, 30.0, 35.0):
        law = LinearLaw.static(-gain_k)
        loop = margins.JointLoop(law, (1.0,))
        res = margins.joint_margins(loop, DT, 0.0)
        assert res.stable and res.delay_margin_s == pytest.approx(1.0 / gain_k, abs=2e-6)
        assert radius(law, DT, 1.0, 0.99 / gain_k) < 1.0 <= radius(law, DT, 1.0, 1.01 / gain_k)
        # the gain interval at zero delay: stable while K T g < 2
        assert res.rho_range[1] == pytest.approx(2.0 / (gain_k * DT), rel=1e-3)


def test_pd_margins_are_jurys() -> None:
    # q'' = g v, v = -kp q - kd q': Jury gives g kd T < 2 and kp T / 2 < kd (any g > 0)
    kp, kd = 100.0, 20.0
    res = margins.joint_margins(margins.JointLoop(LinearLaw.static(-kp, -kd), (1.0,)), DT, 0.0)
    assert res.rho_range[0] <= margins.GAIN_SPAN[0] * 1.0001
    assert res.rho_range[1] == pytest.approx(2.0 / (kd * DT), rel=1e-3)
    assert 0.0 < res.phase_margin_deg < 90.0 and res.crossover_hz > 0.0


class Unit:
    """The decoupled joints every law is designed for: M = I, no bias, no limits."""

    torque_limit = np.array([1e12, 1e12])
    torque_rate_limit = np.array([math.inf, math.inf])

    def mass_matrix(self, q: Any) -> np.ndarray:
        return np.eye(2)

    def bias(self, q: Any, dq: Any) -> np.ndarray:
        return np.zeros(2)

    def gravity(self, q: Any) -> np.ndarray:
        return np.zeros(2)


def _code_vs_linear(name: str, overrides: dict[str, Any], delay: float, steps: int = 40) -> float:
    """Max |q| difference between the controller's own code on an exact delayed ZOH double
    integrator and its ``linear_joints`` loop, from the same start (zero reference)."""
    ctrl = make_controller(name, None, DT, Unit(), overrides={"rho": 1.0, **overrides})
    lag, g1, g0 = hold_split(2, DT, delay)
    phi = np.array([[1.0, DT], [0.0, 1.0]])
    x0 = [np.array([0.1, -0.2]), np.array([0.05, 0.3])]
    x = [v.copy() for v in x0]
    sent: list[np.ndarray] = [np.zeros(2)] * (lag + 2)
    ctrl.reset(np.array([x[0][0], x[1][0]]))
    code = []
    for _ in range(steps):
        q = np.array([x[0][0], x[1][0]])
        code.append(q)
        sent = [ctrl.update(q, np.array([x[0][1], x[1][1]]), np.zeros(2), np.zeros(2), np.zeros(2)), *sent[:-1]]
        x = [phi @ x[j] + g1 * sent[lag + 1][j] + g0 * sent[lag][j] for j in range(2)]
    worst = 0.0
    for j, loop in enumerate(ctrl.linear_joints()):
        a = closed_loop(loop.law, DT, loop.gains[0], delay)
        s = np.zeros(a.shape[0])
        s[:2] = x0[j]
        nc = loop.law.a.shape[0]
        if nc >= 3 and name.startswith("adrc"):
            s[-nc] = x0[j][0]  # the observer starts at z1 = q0, at rest
        lin = []
        for _ in range(steps):
            lin.append(s[0])
            s = a @ s
        worst = max(worst, float(np.max(np.abs(np.array(lin) - np.array(code)[:, j]))))
    return worst


@pytest.mark.parametrize(("name", "overrides", "delay"), [
    ("adrc", {"loop.command_delay_s": 0.0}, 0.0),
    ("adrc", {"loop.command_delay_s": 0.0, "eso.omega_o": [40.0, 60.0], "law.omega_c": [8.0, 10.0]}, 0.02),
    ("adrc", {"loop.command_delay_s": 0.03, "eso.omega_o": [40.0, 60.0], "law.omega_c": [8.0, 10.0]}, 0.03),
    ("adrc", {"loop.command_delay_s": 0.06, "eso.omega_o": [40.0, 60.0], "law.omega_c": [8.0, 10.0]}, 0.06),
    ("adrc", {"loop.command_delay_s": 0.045, "eso.omega_o": [40.0, 60.0], "law.omega_c": [8.0, 10.0]}, 0.05),
    ("adrc", {"loop.command_delay_s": 0.01, "nlsef.velocity": "eso"}, 0.01),
    ("adrc", {"eso.order": 4, "loop.command_delay_s": 0.0, "eso.omega_o": [12.0, 20.0]}, 0.0),
    ("adrc", {"eso.order": 4, "loop.command_delay_s": 0.03, "eso.omega_o": [12.0, 20.0]}, 0.02),
    ("adrc", {"eso.order": 4, "loop.command_delay_s": 0.06, "eso.omega_o": [12.0, 20.0],
              "nlsef.velocity": "eso"}, 0.06),
    ("adrc_paper", {}, 0.0),
    ("pd_fl", {}, 0.01),
    ("csmc", {}, 0.0),
    ("pid_fl", {}, 0.02),
])
def test_the_linearization_is_the_code(name: str, overrides: dict[str, Any], delay: float) -> None:
    assert _code_vs_linear(name, overrides, delay) < 1e-9


@pytest.mark.parametrize("order", [3, 4])
def test_a_known_delay_keeps_the_design_poles(order: int) -> None:
    # The delay-aware ESO and predictor on the delay they model: the loop's poles are the undelayed
    # design's (exp(-w dt)) plus zeros, however long the delay.
    wo, wc = 40.0, 10.0
    from uwarm_control.adrc_loop import adrc_linear_law

    expected = sorted([math.exp(-wc * DT)] * 2 + [math.exp(-wo * DT)] * order)
    for delay in (0.0, 0.02, 0.05, 0.08):
        a = closed_loop(adrc_linear_law(wo, wc, DT, True, delay, order), DT, 1.0, delay)
        want = np.poly(expected + [0.0] * (a.shape[0] - len(expected)))
        np.testing.assert_allclose(np.poly(a), want, atol=1e-9)  # a triple root's eigenvalues split by ~1e-5


@pytest.mark.parametrize("order", [3, 4])
def test_leso_ahead_is_the_prediction(order: int) -> None:
    eso = LinearEso([30.0, 30.0], DT, 0.07, order)
    eso.reset([0.1, 0.2], [0.3, -0.1], [0.5, 0.2], held=[1.0, -1.0])
    eso.step([0.11, 0.19], [2.0, 0.5])
    eso.step([0.12, 0.185], [1.0, 0.7])  # z4 (order 4) away from zero
    q1, dq1, f1 = eso.ahead()
    e, g = prediction(order, DT, 0.07)
    for j in range(2):
        h = np.array([eso.history[i][j] for i in range(g.shape[1])])
        x = e @ eso.z[:, j] + g @ h
        assert (q1[j], dq1[j], f1[j]) == pytest.approx((x[0], x[1], x[2]), abs=1e-12)
    assert (order == 4) == bool(np.any(eso.z4 != 0.0))


def test_margins_of_every_controller_and_the_cli(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    names = ("adrc", "adrc_paper", "pid")  # an observer, the paper's, and one over the inertia range
    assert margins.main(["--controller", ",".join(names), "--delay", "0.005", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for name in names:
        assert f"| {name} | 1 |" in text and f"| {name} | 2 |" in text
    data = json.loads(out.read_text())
    assert set(data) == set(names)
    for rows in data.values():
        for r in rows:
            assert r["delay_s"] == 0.005
            if r["stable"]:  # the interval of delays held contains the plant's
                assert r["delay_range_s"][0] <= 0.005 <= r["delay_range_s"][1]
                assert r["rho_range"][0] < 1.0 < r["rho_range"][1]


def test_margins_refuses_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert margins.main(["--controller", "lqr"]) == 2
    assert "unknown controllers ['lqr']" in capsys.readouterr().err
    assert margins.main(["--delay", "-0.01"]) == 2
    assert "--delay -0.01: allowed range [0, 0.5] s" in capsys.readouterr().err


def test_ringing_counts_oscillatory_poles_only() -> None:
    from uwarm_control.sampled import ringing_radius

    z = [0.995, 0.9 * np.exp(0.5j), 0.9 * np.exp(-0.5j), 0.99 * np.exp(0.01j)]
    assert ringing_radius(z) == pytest.approx(0.9)  # the real pole and the near-real one are slow returns
    assert ringing_radius([0.5, 0.99]) == 0.0


def test_the_tuning_refuses_a_loop_that_only_just_holds_the_delays() -> None:
    """Stable over 0-30 ms at rho 0.68-1.333, but ringing at 0.994 at rho 1.333 / 30 ms: the ADRC
    gains that limit-cycled in the plant there (bench/results/delay.md) are no longer admissible."""
    from uwarm_lab import tuning

    edge = {"eso.omega_o": [32.44, 34.07], "law.omega_c": [8.843, 11.64]}
    objective = tuning.Objective("adrc", str(Path(__file__).resolve().parents[1] / "config"))
    assert not objective.admissible(edge)
    assert all(margins.holds(c, tuning.DELAY_GRID_S) for c in _adrcs(edge))  # merely stable: yes
    slower = {"eso.omega_o": [32.44, 34.07], "law.omega_c": [7.5, 9.5]}
    assert objective.admissible(slower)


def _adrcs(overrides: dict[str, Any]) -> list[Any]:
    from uwarm_control.controllers import controller_params
    from uwarm_core.config import period_s

    from uwarm_lab import tuning

    params = controller_params(Path(__file__).resolve().parents[1] / "config", None, overrides)
    return [make_controller("adrc", {**params, "rho": r}, period_s(tuning.RATE_HZ)) for r in tuning.RHO_ADMISSIBLE]
