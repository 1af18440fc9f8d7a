"""Actuators as they are: gear friction, the speed limit, the command transport delay, the
continuous-torque warning and the checks on their config."""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import numpy as np
import pytest
from uwarm_core.config import ConfigError, load_params
from uwarm_core.model import ArmModel, ArmParams
from uwarm_sim.actuators import Actuators
from uwarm_sim.plant import Plant

ROOT = Path(__file__).resolve().parents[1]
FREE = ArmModel(ArmParams(water_enabled=False, gravity=0.0))  # nothing but inertia and Coriolis
REAL = Actuators.from_params(load_params(ROOT / "config" / "arm.yaml", "sim_node"))


def test_config_is_the_catalog_and_the_stated_assumptions() -> None:
    assert REAL.models == ("FHA-14C-100", "FHA-11C-100")
    assert REAL.speed_limit == pytest.approx((2 * math.pi, 2 * math.pi), rel=1e-4)  # 60 r/min
    assert REAL.command_delay_s == 0.005
    assert all(c > 0 for c in REAL.coulomb_friction) and all(b > 0 for b in REAL.viscous_friction)
    ideal = Actuators()
    assert ideal.command_delay_s == 0.0 and ideal.coulomb_friction == (0.0, 0.0)
    assert math.isinf(ideal.speed_limit[0])


def test_friction_opposes_motion_and_dissipates_exactly_its_power() -> None:
    act = Actuators(coulomb_friction=(1.0, 0.6), viscous_friction=(0.3, 0.2), friction_velocity_scale=(0.02, 0.02))
    plant = Plant(FREE, actuators=act, dq0=(2.0, -1.5))
    for w in (-3.0, -0.5, -0.01, 0.01, 0.5, 3.0):
        p = Plant(FREE, actuators=act, dq0=(w, w))
        f = p.friction_torque
        assert np.all(np.sign(f) == np.sign(w))  # opposes: it is subtracted from the drive torque
    # Well outside the tanh zone it is Coulomb + viscous, at rest zero
    np.testing.assert_allclose(Plant(FREE, actuators=act, dq0=(1.0, -2.0)).friction_torque,
                               [1.0 + 0.3, -(0.6 + 0.4)], rtol=1e-12)
    np.testing.assert_array_equal(Plant(FREE, actuators=act).friction_torque, [0.0, 0.0])
    # No gravity, no water, no torque: the energy falls at exactly the friction power dq . F
    e_prev = FREE.energy(plant.q, plant.dq)
    for _ in range(300):
        power = float(plant.dq @ plant.friction_torque)
        assert power > 0.0
        plant.step((0.0, 0.0), 0.001)
        e = FREE.energy(plant.q, plant.dq)
        power = 0.5 * (power + float(plant.dq @ plant.friction_torque))
        assert e < e_prev
        assert (e_prev - e) / 0.001 == pytest.approx(power, rel=2e-3)
        e_prev = e
    # ... and it stops the arm (Coulomb), where the frictionless arm coasts on
    plant.step((0.0, 0.0), 5.0)
    assert np.all(np.abs(plant.dq) < 0.02)
    coasting = Plant(FREE, dq0=(2.0, -1.5))
    coasting.step((0.0, 0.0), 5.0)
    assert np.abs(coasting.dq).max() > 0.5


@pytest.mark.parametrize("joint", [0, 1])
def test_speed_limit_is_enforced(joint: int) -> None:
    """Full torque on one joint (the other locked by a huge rotor): it accelerates to the speed limit
    and stays inside it; without the limit it would run away."""
    rotors = [0.2, 0.067]
    rotors[1 - joint] = 1e7
    model = ArmModel(ArmParams(water_enabled=False, gravity=0.0, rotor_inertia=rotors))
    cmd = [0.0, 0.0]
    cmd[joint] = [28.0, -11.0][joint]
    limited = Plant(model, actuators=Actuators(speed_limit=(6.283, 6.283), speed_limit_band=(0.628, 0.628)))
    top = 0.0
    for _ in range(80):
        limited.step(cmd, 0.05)
        top = max(top, abs(limited.dq[joint]))
    assert top <= 6.283 + 1e-6  # the locked joint still couples a little
    assert abs(limited.dq[joint]) > 6.283 - 0.628  # it got into the derating band
    # At the limit the drive gives (almost) no torque in the direction of motion
    assert abs(limited.applied_torque[joint]) < 0.1 * abs(cmd[joint])
    free = Plant(model)
    free.step(cmd, 4.0)
    assert abs(free.dq[joint]) > 2 * 6.283
    # Braking is never derated: the reverse command gets the full torque at speed
    limited.step([-c for c in cmd], 0.001)
    assert abs(limited.applied_torque[joint]) == abs(cmd[joint])


def test_delay_shifts_the_applied_torque_by_exactly_the_delay() -> None:
    """A 5 ms command delay is the undelayed plant fed the previous command for 5 ms first."""
    model = ArmModel(ArmParams())
    delayed = Plant(model, actuators=Actuators(command_delay_s=0.005), q0=(0.3, 0.2))
    shifted = Plant(model, q0=(0.3, 0.2))
    prev = (0.0, 0.0)
    rng = np.random.default_rng(2)
    for _ in range(20):
        cmd = tuple(rng.uniform(-8.0, 8.0, 2))
        delayed.step(cmd, 0.05)
        shifted.step(prev, 0.005)
        shifted.step(cmd, 0.045)
        prev = cmd
        np.testing.assert_array_equal(delayed.q, shifted.q)  # bit for bit: the same RK4 sequence
        np.testing.assert_array_equal(delayed.dq, shifted.dq)
        np.testing.assert_array_equal(delayed.applied_torque, cmd)
        np.testing.assert_array_equal(delayed.commanded_torque, cmd)
    # Longer than a control period: commands queue, each acts 80 ms after it was issued
    slow = Plant(model, actuators=Actuators(command_delay_s=0.08), q0=(0.3, 0.2))
    slow.step((3.0, 1.0), 0.05)
    np.testing.assert_array_equal(slow.applied_torque, [0.0, 0.0])
    slow.step((-2.0, 0.5), 0.05)
    np.testing.assert_array_equal(slow.applied_torque, [3.0, 1.0])
    slow.step((0.0, 0.0), 0.05)
    np.testing.assert_array_equal(slow.applied_torque, [-2.0, 0.5])


def test_continuous_torque_overrun_is_logged_once_never_refused(caplog: pytest.LogCaptureFixture) -> None:
    model = ArmModel(ArmParams())  # continuous 6.8 / 4.2 N m
    plant = Plant(model, actuators=Actuators(continuous_warn_s=1.0), q0=(0.5, 0.0))
    with caplog.at_level(logging.WARNING, logger="uwarm_sim.plant"):
        for _ in range(15):
            plant.step((6.0, 5.0), 0.05)  # joint 2 above its rating for 0.75 s: not yet
        assert plant.overload_warnings == []
        for _ in range(40):
            plant.step((6.0, 5.0), 0.05)
    assert len(plant.overload_warnings) == 1
    assert "joint2" in plant.overload_warnings[0] and "4.2 N m" in plant.overload_warnings[0]
    assert sum("allowable continuous" in r.message for r in caplog.records) == 1
    np.testing.assert_array_equal(plant.applied_torque, [6.0, 5.0])  # applied all the same


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("actuators.speed_limit", [0.0, 6.3], "actuators.speed_limit[0]"),
    ("actuators.coulomb_friction", [1.0, -0.1], "actuators.coulomb_friction[1]"),
    ("actuators.viscous_friction", [math.nan, 0.1], "actuators.viscous_friction[0]"),
    ("actuators.friction_velocity_scale", [0.0, 0.02], "actuators.friction_velocity_scale[0]"),
    ("actuators.command_delay_s", -0.001, "actuators.command_delay_s"),
    ("actuators.models", ["FHA-14C-100"], "actuators.models"),
    ("actuators.coulomb_frction", [1.0, 1.0], "actuators.coulomb_frction"),  # typo: unknown key
])
def test_bad_actuator_config_names_the_key(key: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(needle)):
        Actuators.from_params({key: value})


def test_plant_refuses_a_friction_too_stiff_for_rk4_and_a_fractional_delay() -> None:
    model = ArmModel(ArmParams())
    with pytest.raises(ConfigError, match=re.escape("actuators.friction_velocity_scale[0]")):
        Plant(model, actuators=Actuators(coulomb_friction=(1.0, 0.6), friction_velocity_scale=(0.001, 0.02)))
    with pytest.raises(ConfigError, match=re.escape("actuators.command_delay_s")):
        Plant(model, actuators=Actuators(command_delay_s=0.0052))
    Plant(model, actuators=REAL)  # the committed values pass
