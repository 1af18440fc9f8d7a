"""Disturbances: the paper's Eq. 19 and the factory's config handling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from uwarm_core.config import ConfigError
from uwarm_sim.disturbance import (
    ConstantDisturbance,
    Eq19Disturbance,
    NoDisturbance,
    NoisyDisturbance,
    make_disturbance,
)


def test_eq19_zero_before_start_and_paper_values_after() -> None:
    w = Eq19Disturbance()
    for t in (0.0, 5.0, 9.999, 10.0 - 1e-12):
        np.testing.assert_array_equal(w(t), [0.0, 0.0])
    # Eq. 19 with the absolute time t: w1 = 5 + 15 sin(0.5 t - pi/4), w2 = 5 + 2 sin(0.5 t + pi/6)
    for t in (10.0, 12.5, 20.0):
        expected = [5 + 15 * math.sin(t / 2 - math.pi / 4), 5 + 2 * math.sin(t / 2 + math.pi / 6)]
        np.testing.assert_allclose(w(t), expected, rtol=1e-15)
    # Spot values, worked by hand: at t = 10, 0.5 t - pi/4 = 4.2146 rad, sin = -0.8786
    np.testing.assert_allclose(w(10.0), [-8.1796, 3.6228], atol=1e-4)
    # The peak of w1 (20 N m) is reached at 0.5 t - pi/4 = 5 pi/2
    assert w(2 * (5 * math.pi / 2 + math.pi / 4))[0] == pytest.approx(20.0)


def test_eq19_custom_start_and_constant() -> None:
    w = Eq19Disturbance(start_s=2.0)
    assert w(1.99)[0] == 0.0
    assert w(2.0)[0] == pytest.approx(5 + 15 * math.sin(1.0 - math.pi / 4))
    c = ConstantDisturbance((1.5, -2.0), start_s=1.0)
    np.testing.assert_array_equal(c(0.5), [0.0, 0.0])
    np.testing.assert_array_equal(c(1.0), [1.5, -2.0])
    np.testing.assert_array_equal(ConstantDisturbance((1.5, -2.0))(0.0), [1.5, -2.0])
    with pytest.raises(ValueError):
        ConstantDisturbance((1.0, math.nan))
    with pytest.raises(ValueError):
        ConstantDisturbance((1.0, 2.0, 3.0))


def test_returned_arrays_cannot_corrupt_the_source() -> None:
    for dist in (NoDisturbance(), Eq19Disturbance(), ConstantDisturbance((1.0, 2.0))):
        w = dist(0.0)
        with pytest.raises(ValueError):
            w[0] = 99.0
        assert w.shape == (2,)


def test_make_disturbance_from_params() -> None:
    assert isinstance(make_disturbance({}), NoDisturbance)
    assert isinstance(make_disturbance({"disturbance.kind": "none"}), NoDisturbance)
    w = make_disturbance({"disturbance.kind": "eq19"})
    assert isinstance(w, Eq19Disturbance) and w.start_s == 10.0
    assert make_disturbance({"disturbance.kind": "eq19", "disturbance.start_s": 3.0}).start_s == 3.0
    c = make_disturbance({"disturbance.kind": "constant", "disturbance.torque": [1.0, 2.0]})
    np.testing.assert_array_equal(c(0.0), [1.0, 2.0])
    with pytest.raises(ConfigError, match=r"disturbance\.kind"):
        make_disturbance({"disturbance.kind": "eq20"})
    with pytest.raises(ConfigError, match=r"disturbance\.torque"):
        make_disturbance({"disturbance.kind": "constant"})
    with pytest.raises(ConfigError, match=r"disturbance\.start_s"):
        make_disturbance({"disturbance.kind": "eq19", "disturbance.start_s": "ten"})
    with pytest.raises(ConfigError, match=r"disturbance\.noise\.powr"):
        make_disturbance({"disturbance.kind": "eq19", "disturbance.noise.powr": [0.5, 0.1]})


def test_vectorized_sample_equals_the_scalar_call() -> None:
    times = np.linspace(8.0, 12.0, 4001)
    for dist in (NoDisturbance(), Eq19Disturbance(), ConstantDisturbance((1.0, -2.0), start_s=9.5),
                 NoisyDisturbance(Eq19Disturbance(), (0.5, 0.1), 0.1, np.random.default_rng(4), start_s=10.0)):
        np.testing.assert_allclose(dist.sample(times), [dist(t) for t in times], rtol=1e-14, atol=1e-14)


def _noise(seed: int, times: np.ndarray) -> np.ndarray:
    noisy = NoisyDisturbance(NoDisturbance(), (0.5, 0.1), 0.1, np.random.default_rng(seed), start_s=10.0)
    return noisy.sample(times)


def test_band_limited_noise_has_simulink_variance_and_is_held() -> None:
    """Noise power P with sample time t_c: N(0, P / t_c) held for t_c (Simulink semantics)."""
    t = 10.0 + (np.arange(200_000) + 0.5) * 0.1  # one time inside each sample interval
    w = _noise(1, t)
    np.testing.assert_allclose(w.var(axis=0), [0.5 / 0.1, 0.1 / 0.1], rtol=0.02)
    np.testing.assert_allclose(w.mean(axis=0), 0.0, atol=0.02)
    assert abs(np.corrcoef(w[:-1, 0], w[1:, 0])[0, 1]) < 0.01  # independent samples
    # Held within an interval, new at the boundary, zero before start
    within = _noise(1, np.array([10.0, 10.03, 10.0999]))
    assert np.all(within == within[0])
    assert not np.array_equal(_noise(1, np.array([10.1]))[0], within[0])
    np.testing.assert_array_equal(_noise(1, np.array([0.0, 9.999])), 0.0)
    # The intensity is what a continuous system sees: sum of w dt over 1 s has variance P * 1 s
    sums = w[:200_000 // 10 * 10, 0].reshape(-1, 10).sum(axis=1) * 0.1
    assert sums.var() == pytest.approx(0.5, rel=0.05)


def test_noise_seeded_and_independent_of_query_order() -> None:
    t = np.linspace(10.0, 30.0, 3001)
    a = _noise(7, t)
    np.testing.assert_array_equal(a, _noise(7, t))
    assert not np.array_equal(a, _noise(8, t))
    # Asking late times first, or one at a time, gives the same noise
    noisy = NoisyDisturbance(NoDisturbance(), (0.5, 0.1), 0.1, np.random.default_rng(7), start_s=10.0)
    late = noisy.sample(t[::-1])[::-1]
    np.testing.assert_array_equal(late, a)
    np.testing.assert_array_equal(np.array([noisy(x) for x in t[:50]]), a[:50])


def test_make_disturbance_noise_from_params() -> None:
    w = make_disturbance({"disturbance.kind": "eq19", "disturbance.noise.power": [0.5, 0.1]},
                         np.random.default_rng(0))
    assert isinstance(w, NoisyDisturbance)
    assert w.start_s == 10.0 and w.sample_time_s == 0.1  # defaults: the disturbance's start, 0.1 s
    np.testing.assert_allclose(w.std, [math.sqrt(5.0), 1.0])
    assert isinstance(make_disturbance({"disturbance.kind": "eq19", "disturbance.noise.power": [0.0, 0.0]}),
                      Eq19Disturbance)
    with pytest.raises(ConfigError, match=r"disturbance\.noise\.power\[1\]"):
        make_disturbance({"disturbance.noise.power": [0.5, -0.1]})
    with pytest.raises(ConfigError, match=r"disturbance\.noise\.sample_time_s"):
        make_disturbance({"disturbance.noise.power": [0.5, 0.1], "disturbance.noise.sample_time_s": 0.0})
