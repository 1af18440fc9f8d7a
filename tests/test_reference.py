"""Eq. 17 reference: values and exact derivatives; make_reference refuses unknown kinds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from uwarm_control.reference import Eq17Reference, make_reference
from uwarm_core.config import ConfigError


def test_values_at_known_times() -> None:
    qd, _, _ = Eq17Reference().sample(0.0)
    np.testing.assert_allclose(qd, [math.pi / 4 + math.pi / 4 * math.sin(math.pi / 4),
                                    math.pi / 6 * math.sin(math.pi / 4)], rtol=1e-15)
    qd, dqd, ddqd = Eq17Reference().sample(math.pi / 2)  # 0.5 t + pi/4 = pi/2 for joint 1
    assert qd[0] == pytest.approx(math.pi / 2)
    assert dqd[0] == pytest.approx(0.0, abs=1e-15)
    assert ddqd[0] == pytest.approx(-math.pi / 4 * 0.25)


def test_derivatives_match_finite_differences() -> None:
    ref = Eq17Reference()
    h = 1e-5
    for t in np.linspace(0.0, 20.0, 41):
        qd, dqd, ddqd = ref.sample(t)
        qp, dqp, _ = ref.sample(t + h)
        qm, dqm, _ = ref.sample(t - h)
        # Central differences: error ~ h^2 |q'''| / 6 ~ 1e-11, plus rounding ~ 1e-16 / h.
        np.testing.assert_allclose(dqd, (qp - qm) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(ddqd, (dqp - dqm) / (2 * h), atol=1e-9)
        # Second difference with a larger step (its rounding error grows as eps / h^2).
        H = 1e-3
        q2p, q2m = ref.sample(t + H)[0], ref.sample(t - H)[0]
        np.testing.assert_allclose(ddqd, (q2p - 2 * qd + q2m) / H**2, atol=1e-7)
        assert qd.shape == dqd.shape == ddqd.shape == (2,)


def test_make_reference_kinds() -> None:
    assert isinstance(make_reference({}), Eq17Reference)
    assert isinstance(make_reference({"reference.kind": "eq17"}), Eq17Reference)
    with pytest.raises(ConfigError, match=r"reference\.kind.*eq17"):
        make_reference({"reference.kind": "rrt"})
