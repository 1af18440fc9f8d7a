"""Linear (Airy) waves in the model: kinematics against the textbook formulas, decay with depth,
Wheeler stretching, the Morison inertia force (Froude-Krylov + added mass) and its zero mean,
current and waves combined against an independent strip sum."""

from __future__ import annotations

import functools
import math
import re

import numpy as np
import pytest
from scipy.optimize import brentq
from uwarm_core.config import ConfigError
from uwarm_core.model import ArmModel, ArmParams, wave_number

G, RHO, D = 9.81, 1000.0, 0.06
AREA = math.pi * D**2 / 4.0
POOL = dict(waves_enabled=True, wave_height=0.1, wave_frequency=0.5, water_depth=1.5)
DOWN = -math.pi / 2  # default frame: gravity along -y, so q1 = -pi/2 hangs link 1 straight down


@functools.cache
def _k(omega: float, d: float) -> float:
    return brentq(lambda kk: omega**2 - G * kk * math.tanh(kk * d), 1e-6, 100.0, xtol=1e-15)


def airy(x: float, z: float, t: float, H: float = 0.1, f: float = 0.5, d: float = 1.5,
         phase: float = 0.0) -> tuple[float, float, float, float, float]:
    """Textbook linear wave (Dean & Dalrymple, Ch. 4), written out independently of the model:
    eta, horizontal/vertical velocity and local acceleration at horizontal x, elevation z."""
    omega = 2 * math.pi * f
    k = _k(omega, d)
    th = k * x - omega * t + phase
    a = H / 2
    u = a * omega * math.cosh(k * (z + d)) / math.sinh(k * d) * math.cos(th)
    w = a * omega * math.sinh(k * (z + d)) / math.sinh(k * d) * math.sin(th)
    du = a * omega**2 * math.cosh(k * (z + d)) / math.sinh(k * d) * math.sin(th)
    dw = -a * omega**2 * math.sinh(k * (z + d)) / math.sinh(k * d) * math.cos(th)
    return a * math.cos(th), u, w, du, dw


def test_dispersion_relation() -> None:
    for f, d in ((0.5, 1.5), (0.2, 1.5), (2.0, 0.5), (0.05, 10.0)):
        om = 2 * math.pi * f
        k = wave_number(om, d, G)
        assert om**2 == pytest.approx(G * k * math.tanh(k * d), rel=1e-13)
    # The pool wave: 0.5 Hz in 1.5 m of water is an intermediate-depth wave (kd = 1.62, L = 5.8 m)
    k = wave_number(math.pi, 1.5, G)
    assert k * 1.5 == pytest.approx(1.62, abs=0.01)


@pytest.mark.parametrize("stretching", ["none", "wheeler"])
def test_kinematics_match_airy_at_points(stretching: str) -> None:
    arm = ArmModel(ArmParams(**POOL, joint1_depth=0.8, wave_stretching=stretching, wave_phase=0.3))
    rng = np.random.default_rng(3)
    for _ in range(20):
        # Base frame = joint 1 at 0.8 m depth; x horizontal, y up (default gravity)
        px, py, t = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(0.0, 4.0)
        eta, u, w, du, dw = airy(px, py - 0.8, t, phase=0.3)
        if stretching == "wheeler":  # z_s = d (z - eta) / (d + eta)
            eta, u, w, du, dw = airy(px, 1.5 * (py - 0.8 - eta) / (1.5 + eta), t, phase=0.3)
        vel, acc, wet = arm.water_flow((px, py), t)
        assert wet
        np.testing.assert_allclose(vel, [u, w], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(acc, [du, dw], rtol=1e-12, atol=1e-15)


def test_velocity_decays_with_depth_as_cosh() -> None:
    arm = ArmModel(ArmParams(**POOL, joint1_depth=0.7, wave_stretching="none"))
    k = arm.wave_number
    depths = np.linspace(0.05, 1.3, 12)
    # At t = 0, x = 0: u is at its crest value A omega cosh(k(d - depth)) / sinh(kd)
    u = np.array([arm.water_flow((0.0, 0.7 - z), 0.0)[0][0] for z in depths])
    assert np.all(np.diff(u) < 0.0)  # monotone decay downwards
    np.testing.assert_allclose(u / u[0], np.cosh(k * (1.5 - depths)) / math.cosh(k * (1.5 - depths[0])),
                               rtol=1e-12)
    assert u[0] == pytest.approx(0.05 * math.pi * math.cosh(k * 1.45) / math.sinh(k * 1.5), rel=1e-12)


def test_free_surface_wheeler_and_no_flow_above() -> None:
    arm = ArmModel(ArmParams(**POOL, joint1_depth=0.0, wave_stretching="wheeler"))
    k, om = arm.wave_number, math.pi
    # Under the crest (t = 0, x = 0, eta = +0.05 m): at the surface the stretched kinematics are
    # linear theory's at the still-water level z = 0; just above it, dry.
    vel, _, wet = arm.water_flow((0.0, 0.05 - 1e-9), 0.0)
    assert wet
    assert vel[0] == pytest.approx(0.05 * om * math.cosh(k * 1.5) / math.sinh(k * 1.5), rel=1e-6)
    assert arm.water_flow((0.0, 0.05 + 1e-9), 0.0)[2] is False
    # Under the trough (half a period later) the water ends at -0.05 m.
    assert not arm.water_flow((0.0, -0.04), 1.0)[2]
    assert arm.water_flow((0.0, -0.06), 1.0)[2]
    linear = ArmModel(ArmParams(**POOL, joint1_depth=0.0, wave_stretching="none"))
    assert not linear.water_flow((0.0, 0.01), 0.0)[2]  # linear theory: nothing above still water


def _rod_cosh_moment(k: float, s: float, length: float) -> float:
    """int_0^L r cosh(k (s - r)) dr, by its antiderivative -r sinh(k(s-r))/k - cosh(k(s-r))/k^2."""
    def prim(r: float) -> float:
        return -r * math.sinh(k * (s - r)) / k - math.cosh(k * (s - r)) / k**2
    return prim(length) - prim(0.0)


def test_inertia_force_is_froude_krylov_plus_added_mass_on_a_hanging_arm() -> None:
    """Straight arm hanging below joint 1 (x = 0 along it), held still, no drag: each strip feels
    rho A Cm du/dt with Cm = 1 + Ca; joint 1 gets int r f dr, in closed form."""
    d1 = 0.3
    for ca in (1.0, 0.0, 2.0):
        arm = ArmModel(ArmParams(**POOL, joint1_depth=d1, wave_stretching="none", drag_coefficient=0.0,
                                 added_mass_coefficient=ca))
        k, om = arm.wave_number, math.pi
        for t in (0.1, 0.7, 1.3):
            f = arm.hydro_force((DOWN, 0.0), (0.0, 0.0), t=t)
            # du/dt at x = 0 = A om^2 cosh(k(z + d))/sinh(kd) sin(-om t); normal of link 1 at q1 = -pi/2 is +x
            amp = RHO * AREA * (1.0 + ca) * 0.05 * om**2 / math.sinh(k * 1.5) * math.sin(-om * t)
            q1 = amp * _rod_cosh_moment(k, 1.5 - d1, 0.64)
            assert f[0] == pytest.approx(-q1, rel=1e-9)  # hydro_force is on the left of Eq. 1


def test_inertia_force_has_zero_mean_over_a_period() -> None:
    arm = ArmModel(ArmParams(**{**POOL, "wave_frequency": 0.4}, joint1_depth=0.3, wave_stretching="none",
                             drag_coefficient=0.0))
    period = 1.0 / 0.4
    for q in ((DOWN, 0.0), (DOWN + 0.6, -0.9), (DOWN - 0.4, 0.7)):
        ts = (np.arange(4000) + 0.5) * period / 4000  # midpoint rule: exact for trig polynomials
        forces = np.array([arm.hydro_force(q, (0.0, 0.0), t=t) for t in ts])
        amplitude = np.abs(forces).max(axis=0)
        assert np.all(amplitude > 0.05)  # N m: the wave really pushes
        np.testing.assert_allclose(forces.mean(axis=0), 0.0, atol=1e-12 * amplitude.max())


def _unit(v: tuple[float, float]) -> np.ndarray:
    a = np.array(v, dtype=float)
    return a / np.linalg.norm(a)


def test_current_plus_waves_match_an_independent_strip_sum() -> None:
    """Pool mounting (gravity at +45 deg in the base frame), drag and inertia on, a current, the arm
    moving: the model's 16 Gauss-Legendre strips against 4000 midpoint strips built here from the
    textbook kinematics."""
    gdir = (math.sqrt(0.5), math.sqrt(0.5))
    current = np.array([0.08, -0.03])
    arm = ArmModel(ArmParams(**POOL, gravity_direction=gdir, joint1_depth=0.1, wave_stretching="none",
                             current_velocity=current, strips=64))
    up = -_unit(gdir)
    horiz = np.array([up[1], -up[0]])  # in-plane horizontal (x axis of the default frame turned)
    kd, ki = 0.5 * RHO * 1.1 * D, RHO * AREA * 2.0
    n = 4000
    r = (np.arange(n) + 0.5) * 0.32 / n
    dr = 0.32 / n
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = np.array([math.pi / 4, 0.0]) + rng.uniform(-0.7, 0.7, 2)  # around hanging straight down
        dq = rng.normal(0.0, 0.5, 2)
        t = rng.uniform(0.0, 2.0)
        th1, th12 = q[0], q[0] + q[1]
        e1, e12 = np.array([math.cos(th1), math.sin(th1)]), np.array([math.cos(th12), math.sin(th12)])
        n1, n12 = np.array([-e1[1], e1[0]]), np.array([-e12[1], e12[0]])
        gen = np.zeros(2)
        for link in (0, 1):
            if link == 0:
                pts, vel, nrm = np.outer(r, e1), np.outer(r * dq[0], n1), n1
            else:
                pts = 0.32 * e1 + np.outer(r, e12)
                vel = 0.32 * dq[0] * n1 + np.outer(r * (dq[0] + dq[1]), n12)
                nrm = n12
            for j in range(n):
                p = pts[j]
                _, u, w, du, dw = airy(float(p @ horiz), float(p @ up) - 0.1, t)
                water = current + u * horiz + w * up
                acc = du * horiz + dw * up
                v = nrm @ (water - vel[j])
                f = kd * abs(v) * v + ki * (nrm @ acc)
                # virtual work: the strip's normal velocity per unit q' is its Jacobian
                jac = np.array([r[j], 0.0]) if link == 0 else np.array([0.32 * math.cos(q[1]) + r[j], r[j]])
                gen += jac * f * dr
        # hydro_force = added-mass velocity product - strip forces; take the product out with Cd = Ca = 0 terms
        no_flow = ArmModel(ArmParams(drag_coefficient=0.0, strips=64))
        product = no_flow.hydro_force(q, dq, t=t)
        np.testing.assert_allclose(arm.hydro_force(q, dq, t=t) - product, -gen, rtol=2e-4,
                                   atol=1e-5 * np.abs(gen).max())


def test_waves_off_or_vacuum_change_nothing() -> None:
    still = ArmModel(ArmParams())
    calm = ArmModel(ArmParams(**{**POOL, "wave_height": 0.0}, joint1_depth=0.7))
    vac = ArmModel(ArmParams(**POOL, water_enabled=False))
    rng = np.random.default_rng(5)
    for _ in range(10):
        q, dq, t = rng.uniform(-3, 3, 2), rng.normal(0, 1, 2), rng.uniform(0, 10)
        np.testing.assert_allclose(calm.hydro_force(q, dq, t=t), still.hydro_force(q, dq), rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(vac.hydro_force(q, dq, t=t), 0.0)
        np.testing.assert_array_equal(still.hydro_force(q, dq, t=t), still.hydro_force(q, dq, t=0.0))


@pytest.mark.parametrize(("change", "needle"), [
    (dict(water_depth=0.5), "water.depth"),                      # the arm would reach the bottom
    (dict(wave_height=0.9), "water.waves.height"),               # breaking wave
    (dict(wave_stretching="vertical"), "water.waves.stretching"),
    (dict(wave_frequency=0.0), "water.waves.frequency_hz"),
    (dict(joint1_depth=-0.1), "water.joint1_depth"),
    (dict(gravity=0.0), "arm.gravity"),
])
def test_bad_wave_parameters_name_the_key(change: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(needle)):
        ArmParams(**{**POOL, **change})
