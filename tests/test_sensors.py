"""Sensors: 14-bit quantization, the differenced velocity, noise, seeding, idempotence."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from uwarm_core.config import ConfigError
from uwarm_core.model import ArmModel, ArmParams
from uwarm_sim.plant import Plant
from uwarm_sim.sensors import NOISE_BLOCK, SensorConfig, Sensors

STEP = 2 * math.pi / 16384
MODEL = ArmModel(ArmParams())


def test_quantization_step_is_one_count_of_16384() -> None:
    cfg = SensorConfig(enabled=True)
    assert cfg.step == STEP
    plant = Plant(MODEL, q0=(0.3, -0.2), sensors=Sensors(cfg))
    levels = set()
    for _ in range(40):
        plant.step((2.0, -1.0), 0.05)
        q_meas, _ = plant.measure()
        counts = q_meas / STEP
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)  # whole counts
        assert np.all(np.abs(q_meas - plant.q) <= STEP / 2 + 1e-15)
        levels.update(np.round(counts[0:1]).astype(int).tolist())
    assert len(levels) > 10  # it moved through many counts
    # A slow ramp through one count boundary: the measurement jumps by exactly one step
    sensors = Sensors(cfg)
    a = sensors.measure(0, 0.05, np.array([10.49 * STEP, 0.0]), np.zeros(2))[0]
    b = sensors.measure(1, 0.05, np.array([10.51 * STEP, 0.0]), np.zeros(2))[0]
    assert b[0] - a[0] == pytest.approx(STEP, rel=1e-12)


def test_velocity_is_the_backward_difference_of_measured_positions() -> None:
    plant = Plant(MODEL, q0=(0.3, -0.2), sensors=Sensors(SensorConfig(enabled=True)))
    q_prev, dq0 = plant.measure()
    np.testing.assert_array_equal(dq0, plant.dq)  # first sample: no predecessor, the true velocity
    for _ in range(20):
        plant.step((4.0, -2.0), 0.05)
        q_meas, dq_meas = plant.measure()
        np.testing.assert_allclose(dq_meas, (q_meas - q_prev) / 0.05, rtol=1e-12)
        q_prev = q_meas
    # Idempotent at one plant time (a resent state is the same state)
    again = plant.measure()
    np.testing.assert_array_equal(again[0], q_meas)
    np.testing.assert_array_equal(again[1], dq_meas)


def test_disabled_sensors_report_the_true_state_exactly() -> None:
    plant = Plant(MODEL, q0=(0.3, -0.2), dq0=(0.1, 0.2))
    plant.step((1.0, 1.0), 0.05)
    q, dq = plant.measure()
    np.testing.assert_array_equal(q, plant.q)
    np.testing.assert_array_equal(dq, plant.dq)
    q[0] = 99.0
    assert plant.q[0] != 99.0


def _measurements(seed: int) -> np.ndarray:
    cfg = SensorConfig(enabled=True, position_noise_std=3 * STEP, velocity_noise_std=0.01)
    plant = Plant(MODEL, q0=(0.3, -0.2), sensors=Sensors(cfg, np.random.default_rng(seed)))
    out = []
    for _ in range(50):
        plant.step((1.0, 0.5), 0.05)
        out.append(np.concatenate(plant.measure()))
    return np.array(out)


def test_noise_is_seeded_and_has_the_configured_size() -> None:
    a, b, c = _measurements(1), _measurements(1), _measurements(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # Position noise of 3 counts before quantization: the error spreads over several counts
    cfg = SensorConfig(enabled=True, position_noise_std=3 * STEP)
    sensors = Sensors(cfg, np.random.default_rng(0))
    err = np.array([sensors.measure(k, 0.05, np.array([0.1, 0.2]), np.zeros(2))[0] - (0.1, 0.2)
                    for k in range(4000)])
    assert err.std() == pytest.approx(3 * STEP, rel=0.05)


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("sensors.counts_per_rev", 16384.0, "sensors.counts_per_rev"),
    ("sensors.counts_per_rev", 1, "sensors.counts_per_rev"),
    ("sensors.position_noise_std", -1e-4, "sensors.position_noise_std"),
    ("sensors.enabled", "on", "sensors.enabled"),
    ("sensors.nosie", 0.1, "sensors.nosie"),
])
def test_bad_sensor_config_names_the_key(key: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(needle)):
        SensorConfig.from_params({key: value})


def test_the_noise_is_the_seeded_stream_two_at_a_time_position_then_velocity() -> None:
    # The sensors draw a block of measurements' noise at once: the values must be those drawn two at a
    # time in a measurement's order (numpy's Generator gives the same normals however many a call draws).
    cfg = SensorConfig(enabled=True, quantize=False, position_noise_std=0.01, velocity_noise_std=0.1)
    sensors = Sensors(cfg, np.random.default_rng(7))
    ref = np.random.default_rng(7)
    q_true, dq_true = np.array([0.3, -0.2]), np.array([0.5, 0.1])
    last = None
    for k in range(3 * NOISE_BLOCK + 5):  # past several blocks
        q, dq = sensors.measure(k, 0.05, q_true, dq_true)
        want_q = q_true + 0.01 * ref.standard_normal(2)
        want_dq = (dq_true if last is None else (want_q - last) / 0.05) + 0.1 * ref.standard_normal(2)
        assert q.tolist() == want_q.tolist() and dq.tolist() == want_dq.tolist(), k
        last = want_q
        assert sensors.measure(k, 0.05, q_true, dq_true)[0].tolist() == q.tolist()  # a resent state: no draw
