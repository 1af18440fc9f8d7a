"""Linear TD (Eq. 7, corrected): the exact ZOH discretization against the continuous solution."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from uwarm_control.td import Td, td_matrices


@pytest.mark.parametrize("r, dt", [(10.0, 0.05), (40.0, 0.05), (0.5, 0.01), (300.0, 0.001), (0.0, 0.05)])
def test_closed_form_matrices_equal_the_matrix_exponential(r: float, dt: float) -> None:
    # td_matrices is the double pole's closed form; scipy's expm of the augmented system checks it.
    from scipy.linalg import expm

    aug = np.array([[0.0, 1.0, 0.0], [-r * r, -2.0 * r, r * r], [0.0, 0.0, 0.0]])
    phi = expm(aug * dt)
    ad, bd = td_matrices(r, dt)
    np.testing.assert_allclose(ad, phi[:2, :2], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(bd, phi[:2, 2], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("dt", [0.05, 0.01])
def test_exact_discretization_matches_continuous_solution(dt: float) -> None:
    r = np.array([10.0, 4.0])
    td = Td(r, dt)
    td.reset([0.3, -0.2], [0.5, 0.0])
    x = np.array([0.3, 0.5, -0.2, 0.0])  # v1, v2 of joint 1, then joint 2
    for k in range(round(2.0 / dt)):
        qd = np.array([math.sin(1.3 * k * dt) + 1.0, 0.4 * (-1) ** (k // 7)])  # held over the step
        v1, v2 = td.step(qd)

        def rhs(_t: float, y: np.ndarray, qd: np.ndarray = qd) -> np.ndarray:
            out = np.empty(4)
            for j in range(2):
                a, b = y[2 * j], y[2 * j + 1]
                out[2 * j] = b
                out[2 * j + 1] = -r[j] ** 2 * (a - qd[j]) - 2 * r[j] * b  # corrected Eq. 7
            return out

        x = solve_ivp(rhs, (0.0, dt), x, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        np.testing.assert_allclose([v1[0], v2[0], v1[1], v2[1]], x, rtol=0, atol=1e-9)


def test_step_size_does_not_change_the_filter() -> None:
    # Exactness means two steps of dt equal one of 2 dt for a held input (Euler would not).
    a, b = Td([10.0], 0.025), Td([10.0], 0.05)
    for td in (a, b):
        td.reset([0.0])
    for _ in range(20):
        a.step([1.0])
        a.step([1.0])
        b.step([1.0])
        np.testing.assert_allclose(a.v1, b.v1, rtol=1e-12)
        np.testing.assert_allclose(a.v2, b.v2, rtol=1e-12)


def test_converges_to_held_reference_and_accel_is_fh() -> None:
    td = Td([10.0, 10.0], 0.05)
    td.reset([0.0, 1.0])
    for _ in range(100):
        td.step([0.7, -0.2])
    np.testing.assert_allclose(td.v1, [0.7, -0.2], atol=1e-9)
    np.testing.assert_allclose(td.v2, [0.0, 0.0], atol=1e-8)
    td.reset([0.1, 0.0], [0.3, -1.0])
    np.testing.assert_allclose(td.accel([0.5, 0.5]), [-100 * (0.1 - 0.5) - 20 * 0.3,
                                                      -100 * (0.0 - 0.5) + 20.0])
