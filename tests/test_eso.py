"""ESO (Eq. 11): stable at the paper's gains and our rates, close to the continuous observer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from uwarm_control.eso import Eso, check_eso, linear_gains, spectral_radius
from uwarm_control.nonlinear import fal
from uwarm_core.config import ConfigError

# Table 3, joint 1 and joint 2.
B1, B2, B3 = [2000.0, 2000.0], [1290.0, 1936.0], [1200.0, 780.0]
ALPHA, DELTA = (1.0, 0.5, 0.25), [0.03, 0.03]


def table3(dt: float, substeps: int = 10) -> Eso:
    return Eso(B1, B2, B3, ALPHA, DELTA, dt, substeps)


def test_explicit_euler_diverges_at_the_paper_gains() -> None:
    # Why the observer is implicit: explicit Euler needs h b1 < 2; at h = 0.01 s it is 20.
    h = 0.01
    z, q = np.array([0.01, 0.0, 0.0]), 0.0
    for _ in range(50):
        e = z[0] - q
        z = z + h * np.array([z[1] - B1[0] * fal(e, 1.0, 0.03), z[2] - B2[0] * fal(e, 0.5, 0.03),
                              -B3[0] * fal(e, 0.25, 0.03)])
    assert not np.all(np.abs(z) < 1e6)


@pytest.mark.parametrize("dt", [0.05, 0.01])
def test_bounded_and_z3_converges_to_constant_disturbance(dt: float) -> None:
    # Double integrator q'' = f + U per joint, integrated exactly (U held), f constant,
    # closed by a slow PD on the estimates; the ESO starts 0.2 rad off (fal's nonlinear zone).
    f = np.array([-3.0, 5.0])
    eso = table3(dt)
    q, v = np.array([0.5, -0.4]), np.zeros(2)
    eso.reset(q + 0.2)
    U = np.zeros(2)
    peak = 0.0
    for _ in range(round(15.0 / dt)):
        acc = f + U
        q, v = q + dt * v + 0.5 * dt * dt * acc, v + dt * acc
        z1, z2, z3 = eso.step(q, U)
        peak = max(peak, float(np.max(np.abs(np.concatenate([z1, z2, z3])))))
        U = -z3 - 4.0 * z1 - 4.0 * z2
    assert peak < 50.0  # bounded
    np.testing.assert_allclose(eso.z3, f, atol=1e-3)
    np.testing.assert_allclose(eso.z1, q, atol=1e-6)
    np.testing.assert_allclose(eso.z2, v, atol=1e-4)


def _signals(t: float) -> tuple[np.ndarray, np.ndarray]:
    q = np.array([0.8 + 0.6 * math.sin(0.5 * t + 0.7), 0.5 * math.sin(0.8 * t + 0.7)])
    return q, np.array([1.0 + 0.5 * math.sin(t), -2.0])


def _run(dt: float, duration: float, substeps: int) -> np.ndarray:
    eso = table3(dt, substeps)
    eso.reset(_signals(0.0)[0] + [0.05, -0.05])
    out = []
    for k in range(1, round(duration / dt) + 1):
        q, _ = _signals(k * dt)
        eso.step(q, _signals((k - 1) * dt)[1])  # measurement at the end, input applied over it
        out.append(np.concatenate([eso.z1, eso.z2, eso.z3]))
    return np.array(out)


def _reference(dt: float, duration: float) -> np.ndarray:
    """Eq. 11 solved by Radau with tight tolerances, the same q and U held over each period."""
    b1, b2, b3, d = (np.array(x) for x in (B1, B2, B3, DELTA))
    z = np.concatenate([_signals(0.0)[0] + [0.05, -0.05], np.zeros(4)])
    out = []
    for k in range(1, round(duration / dt) + 1):
        q, U = _signals(k * dt)[0], _signals((k - 1) * dt)[1]

        def rhs(_t: float, y: np.ndarray, q: np.ndarray = q, U: np.ndarray = U) -> np.ndarray:
            e = y[0:2] - q
            return np.concatenate([y[2:4] - b1 * fal(e, 1.0, d), y[4:6] - b2 * fal(e, 0.5, d) + U,
                                   -b3 * fal(e, 0.25, d)])

        def jac(_t: float, y: np.ndarray, q: np.ndarray = q) -> np.ndarray:
            # d fal / d e: delta^(a-1) inside the linear segment, a |e|^(a-1) outside.
            ae = np.abs(y[0:2] - q)
            g = [np.where(ae <= d, d ** (a - 1.0), a * np.maximum(ae, d) ** (a - 1.0)) for a in ALPHA]
            J = np.zeros((6, 6))
            for j in range(2):
                J[j, j], J[j, 2 + j] = -b1[j] * g[0][j], 1.0
                J[2 + j, j], J[2 + j, 4 + j] = -b2[j] * g[1][j], 1.0
                J[4 + j, j] = -b3[j] * g[2][j]
            return J

        z = solve_ivp(rhs, (0.0, dt), z, method="Radau", jac=jac, rtol=1e-8, atol=1e-11).y[:, -1]
        out.append(z.copy())
    return np.array(out)


def test_substepped_solution_matches_continuous_observer(dt: float = 0.05) -> None:
    duration = 3.0  # 1 s of steady comparison after the 2 s start-up; Radau is the slow part
    ref = _reference(dt, duration)
    late = slice(round(2.0 / dt), None)  # after the start-up transient
    err10 = np.abs(_run(dt, duration, 10) - ref)
    err20 = np.abs(_run(dt, duration, 20) - ref)
    # Tolerance: backward Euler is first order in the sub-step h = dt/n, error ~ h |s| x with
    # the slow observer poles |s| ~ 3 rad/s. Measured at 20 Hz, 10 sub-steps: 3e-6 rad,
    # 0.006 rad/s, 0.007 rad/s^2 (z3 spans 2.2 rad/s^2); bounds are twice that. (At 100 Hz the
    # error scales with h, as the n = 10 / 20 ratio below shows; its Radau reference took 20-40 s.)
    tol = np.repeat([1e-5, 0.012, 0.014], 2)
    assert np.all(err10[late].max(axis=0) < tol), err10[late].max(axis=0)
    # First-order convergence to the continuous observer: doubling n halves the error.
    ratio = err20[late].max(axis=0)[2:] / err10[late].max(axis=0)[2:]
    assert np.all((ratio > 0.3) & (ratio < 0.7)), ratio  # 0.47..0.61 measured
    # Start-up, in fal's nonlinear zone where gains are frozen per sub-step: looser.
    assert np.all(err10.max(axis=0)[4:] < 0.1), err10.max(axis=0)


def test_spectral_radius_matches_matrix_and_is_below_one() -> None:
    l1, l2, l3 = (float(x[0]) for x in linear_gains(B1, B2, B3, ALPHA, DELTA))
    A = np.array([[-l1, 1.0, 0.0], [-l2, 0.0, 1.0], [-l3, 0.0, 0.0]])
    for dt, n in ((0.05, 10), (0.05, 1), (0.01, 3), (0.001, 1)):
        h = dt / n
        step = np.linalg.inv(np.eye(3) - h * A)
        direct = np.max(np.abs(np.linalg.eigvals(np.linalg.matrix_power(step, n))))
        rho = spectral_radius(l1, l2, l3, dt, n)
        assert rho == pytest.approx(direct, rel=1e-9)
        assert rho < 1.0
    check_eso(B1, B2, B3, ALPHA, DELTA, 0.05, 10)  # Table 3 passes


def test_unstable_gains_refused_with_keys_and_limit() -> None:
    # l1 l2 > l3 fails: b1 = 10, b2 = 10 -> l1 l2 = 577, l3 = 1e4 / 0.03^0.75 = 1.4e5.
    with pytest.raises(ConfigError, match=r"eso\.b3.*Hurwitz.*eso\.b3\[1\] <"):
        check_eso([2000.0, 10.0], [1290.0, 10.0], [1200.0, 1e4], ALPHA, DELTA)
    with pytest.raises(ConfigError, match=r"eso\.b1"):
        Eso([2000.0, 10.0], [1290.0, 10.0], [1200.0, 1e4], ALPHA, DELTA, 0.05, 10)
    # Just below and above the Routh limit b3 < b1 b2 delta^(a1 + a2 - a3 - 1).
    limit = 2000.0 * 1290.0 * 0.03 ** 0.25
    check_eso([2000.0], [1290.0], [0.999 * limit], ALPHA, [0.03])
    with pytest.raises(ConfigError, match="not Hurwitz"):
        check_eso([2000.0], [1290.0], [1.001 * limit], ALPHA, [0.03])


def test_invalid_substeps_and_alpha_refused() -> None:
    with pytest.raises(ConfigError, match=r"eso\.substeps"):
        Eso(B1, B2, B3, ALPHA, DELTA, 0.05, 0)
    with pytest.raises(ConfigError, match=r"eso\.alpha"):
        Eso(B1, B2, B3, (1.0, 0.5, 1.5), DELTA, 0.05, 1)


def _observer_track(rows: int | None) -> list[list[float]]:
    """The paper's observer over 200 periods of a noisy, saturating input: its z3, flattened per period."""
    eso = table3(0.05)
    rng = np.random.default_rng(3)
    shape = (2,) if rows is None else (rows, 2)
    eso.reset(np.zeros(shape))
    out = []
    for k in range(200):
        q = np.sin(0.1 * k) + 0.01 * rng.standard_normal(shape)
        eso.step(q, np.clip(rng.normal(0.0, 30.0, shape), -20.0, 20.0))
        out.append(np.ravel(eso.z3).tolist())
    return out


def test_the_compiled_observer_is_its_python_source_to_the_bit_and_rows_are_runs() -> None:
    """kernel.fal_eso compiled (the offline runs) and as Python (a node: kernel.interpret(); here
    UWARM_SIM_JIT=0 in a subprocess) give the same bits; an observer of rows gives each row's own."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from uwarm_core import kernel

    assert kernel.JIT, "numba missing: the observer runs as Python only"
    code = ("import json, sys\n"
            f"sys.path[:0] = [{str(Path(__file__).resolve().parent)!r}]\n"
            "from uwarm_core import kernel\nassert not kernel.JIT\n"
            "from test_eso import _observer_track\nprint(json.dumps(_observer_track(None)))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "UWARM_SIM_JIT": "0"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout) == _observer_track(None)
    # rows: row b of a 3-row observer fed row b's inputs is the observer fed those alone
    eso, single = table3(0.05), [table3(0.05) for _ in range(3)]
    rng = np.random.default_rng(5)
    eso.reset(np.zeros((3, 2)))
    for s in single:
        s.reset(np.zeros(2))
    for k in range(100):
        q, U = rng.normal(0.0, 0.5, (3, 2)), rng.normal(0.0, 20.0, (3, 2))
        z = eso.step(q, U)
        for b, s in enumerate(single):
            assert [x[b].tolist() for x in z] == [v.tolist() for v in s.step(q[b], U[b])], (k, b)
