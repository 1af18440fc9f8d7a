"""Scenario files: names, versions, what each turns on, and the pool's geometry."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from uwarm_core.config import ConfigError, load_params
from uwarm_sim.plant import make_plant
from uwarm_sim.scenarios import available, scenario_path

CONFIG = Path(__file__).resolve().parents[1] / "config"
OURS = ("paper_nominal", "paper_disturbance", "paper_disturbance_noise", "pool_waves")


def sim_params(name: str) -> dict:
    return load_params([CONFIG / "arm.yaml", CONFIG / "sim.yaml", scenario_path(CONFIG, name)], "sim_node")


def test_named_scenarios_exist_and_are_versioned() -> None:
    names = available(CONFIG)
    assert set(OURS) <= set(names)
    for name in OURS:
        p = sim_params(name)
        assert p["scenario"] == name
        assert isinstance(p["scenario_version"], int) and p["scenario_version"] >= 1
        ref = load_params(scenario_path(CONFIG, name), "reference_node")
        assert ref["reference.kind"] == "eq17"


@pytest.mark.parametrize("name", available(CONFIG))
def test_every_scenario_builds_a_plant(name: str) -> None:
    plant = make_plant(sim_params(name))
    assert np.all(np.isfinite(plant.q))


def test_unknown_scenario_names_the_available_ones() -> None:
    with pytest.raises(ConfigError, match=re.escape("unknown scenario 'paper_nominl'")) as err:
        scenario_path(CONFIG, "paper_nominl")
    for name in OURS:
        assert name in str(err.value)
    with pytest.raises(ConfigError, match="invalid"):
        scenario_path(CONFIG, "../arm")


def test_what_each_scenario_turns_on() -> None:
    nominal, dist, noise, pool = (make_plant(sim_params(n)) for n in OURS)
    for plant in (nominal, dist, noise):  # the paper's simulations: exact sensors, no waves
        assert not plant.sensors.config.enabled and not plant.model.waves_enabled
    assert type(nominal.disturbance).__name__ == "NoDisturbance"
    assert type(dist.disturbance).__name__ == "Eq19Disturbance"
    assert type(noise.disturbance).__name__ == "NoisyDisturbance"
    np.testing.assert_allclose(noise.disturbance.power, [0.5, 0.1])  # paper Sect. 5.2
    assert pool.sensors.config.enabled and pool.sensors.config.counts_per_rev == 16384
    assert pool.model.waves_enabled
    assert pool.model.params.wave_height == 0.1 and pool.model.params.wave_frequency == 0.5
    assert sim_params("pool_waves")["duration_s"] == 43.0
    for plant in (nominal, dist, noise, pool):  # actuators as they are everywhere
        assert plant.actuators.command_delay_s > 0 and plant.actuators.coulomb_friction[0] > 0


def test_pool_arm_stays_under_water_along_the_reference() -> None:
    """Joint 1 flush with the surface and Eq. 17's q1 in [0, pi/2]: with the pool mounting every
    strip is below still water, all of link 2 below the wave troughs; only link 1's first few cm can
    be uncovered by a trough."""
    arm = make_plant(sim_params("pool_waves")).model
    up = -np.asarray(arm.params.gravity_direction) / np.linalg.norm(arm.params.gravity_direction)
    for t in np.linspace(0.0, 43.0, 861):
        q1 = math.pi / 4 + math.pi / 4 * math.sin(0.5 * t + math.pi / 4)
        q2 = math.pi / 6 * math.sin(0.8 * t + math.pi / 4)
        e1 = np.array([math.cos(q1), math.sin(q1)])
        e12 = np.array([math.cos(q1 + q2), math.sin(q1 + q2)])
        r = arm.strip_r
        z1 = np.outer(r[0], e1) @ up
        z2 = (0.32 * e1 + np.outer(r[1], e12)) @ up
        assert np.all(z1 < 0.0)
        assert np.all(z2 < -0.05)  # below the trough (H/2 = 0.05 m)
        assert np.all(z1[r[0] > 0.075] < -0.05)
