"""ArmModel: rigid terms against Pinocchio reading the generated URDF, hydrodynamics against brute-force strip sums."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from uwarm_core.config import ConfigError, load_params
from uwarm_core.model import ArmModel, ArmParams

from uwarm_core import urdf

ROOT = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(20230711)
VACUUM = ArmParams(water_enabled=False)
# COM off mid-link so a swapped com/half-length shows up in the rigid-body checks.
VACUUM_OFFSET = ArmParams(water_enabled=False, link_com=(0.12, 0.2))
# Base frame turned against gravity (the pool mounting is the same idea at 45 deg).
VACUUM_TILTED = ArmParams(water_enabled=False, link_com=(0.12, 0.2), gravity_direction=(0.6, 0.8))


def random_states(n: int = 20) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(RNG.uniform(-math.pi, math.pi, 2), RNG.normal(0.0, 1.5, 2)) for _ in range(n)]


# ---------------------------------------------------------------- parameters
def test_defaults_are_the_paper_arm_and_equal_arm_yaml() -> None:
    p = ArmParams()
    assert p.joint_names == ("joint1", "joint2")
    np.testing.assert_array_equal(p.link_mass, [2.38, 1.96])
    np.testing.assert_array_equal(p.link_izz, [0.0198, 0.0168])
    np.testing.assert_array_equal(p.link_com, [0.16, 0.16])
    f = ArmParams.from_file(ROOT / "config" / "arm.yaml")
    for field in dataclasses.fields(ArmParams):
        assert np.array_equal(getattr(f, field.name), getattr(p, field.name)), field.name
    assert not p.link_mass.flags.writeable


@pytest.mark.parametrize(("key", "value", "needle"), [
    ("arm.link_mass", [-1.0, 1.96], "arm.link_mass[0]"),
    ("arm.link_length", [0.32, 0.0], "arm.link_length[1]"),
    ("arm.link_izz", [0.0, 0.0168], "arm.link_izz[0]"),
    ("arm.rotor_inertia", [0.2, -0.1], "arm.rotor_inertia[1]"),
    ("arm.link_com", [0.16, 0.4], "arm.link_com[1]"),
    ("arm.torque_limit", [28.0, 0.0], "arm.torque_limit[1]"),
    ("arm.gravity", -9.81, "arm.gravity"),
    ("arm.joint_names", ["joint1", "joint1"], "arm.joint_names"),
    ("water.enabled", "yes", "water.enabled"),
    ("water.link_diameter", [0.06], "water.link_diameter"),
    ("water.drag_coefficient", [1.1, math.nan], "water.drag_coefficient[1]"),
    ("water.strips", 0, "water.strips"),
    ("water.strips", 16.0, "water.strips"),
    ("water.drag_coeficient", 1.0, "water.drag_coeficient"),  # typo: unknown key
    ("arm.gravity_direction", [0.0, 0.0], "arm.gravity_direction"),
    ("arm.gravity_direction", [0.0, math.inf], "arm.gravity_direction[1]"),
    ("water.depth", 0.0, "water.depth"),
    ("water.waves.enabled", 1, "water.waves.enabled"),
    ("water.waves.heading_deg", 200.0, "water.waves.heading_deg"),
    ("water.waves.hieght", 0.1, "water.waves.hieght"),  # typo: unknown key
])
def test_bad_parameters_name_the_key(key: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(needle)):
        ArmParams.from_params({key: value})


def test_params_scalar_broadcast_prefix_and_replace_validation() -> None:
    p = ArmParams.from_params({"nominal.water.drag_coefficient": 0.9, "water.strips": 3}, prefix="nominal.")
    np.testing.assert_array_equal(p.drag_coefficient, [0.9, 0.9])
    assert p.strips == 16  # unprefixed keys belong to someone else
    with pytest.raises(ConfigError, match=re.escape("nominal.arm.link_mass[1]")):
        ArmParams.from_params({"nominal.arm.link_mass": [1.0, -2.0]}, prefix="nominal.")
    with pytest.raises(ConfigError, match=re.escape("arm.link_izz[1]")):
        dataclasses.replace(ArmParams(), link_izz=(0.01, -0.01))
    files = [ROOT / "config" / "arm.yaml", ROOT / "config" / "scenarios" / "paper_disturbance.yaml"]
    sim = load_params(files, "sim_node")
    assert ArmParams.from_params(sim).water_enabled  # the node's other keys are not the arm's business


# ---------------------------------------------------------------- rigid body vs Pinocchio, from the URDF
def pinocchio_model(p: ArmParams) -> tuple:
    """The arm as Pinocchio reads its generated URDF (what a ROS user loads from /robot_description)."""
    import pinocchio as pin

    # Revolute joints (a driver's, with position limits): one configuration entry per joint (a
    # continuous joint is cos/sin in Pinocchio).
    limits = urdf.JointLimits(effort=tuple(p.torque_limit.tolist()), lower=(-math.pi,) * 2, upper=(math.pi,) * 2)
    xml = urdf.to_xml(urdf.describe(p, limits))
    model = pin.buildModelFromXML(xml)
    # The URDF's world is z-up: its base_mount turns gravity_direction onto -z, so gravity of
    # magnitude arm.gravity along -z checks that mounting (the tilted case most).
    model.gravity.linear = np.array([0.0, 0.0, -p.gravity])
    return pin, model, model.createData()


@pytest.mark.parametrize("params", [VACUUM, VACUUM_OFFSET, VACUUM_TILTED],
                         ids=["mid-link", "offset-com", "tilted-gravity"])
def test_the_urdf_in_pinocchio_is_the_models_rigid_arm(params: ArmParams) -> None:
    pin, model, data = pinocchio_model(params)
    assert list(model.names)[1:] == list(params.joint_names)
    arm = ArmModel(params)
    zero = np.zeros(2)
    rotors = np.diag(params.rotor_inertia)  # no URDF field: the model adds it to M's diagonal
    for q, _ in random_states():
        M_urdf = pin.crba(model, data, q)
        M_urdf = np.triu(M_urdf) + np.triu(M_urdf, 1).T
        np.testing.assert_allclose(arm.mass_matrix(q), M_urdf + rotors, rtol=0, atol=1e-9)
        np.testing.assert_allclose(arm.gravity(q), pin.rnea(model, data, q, zero, zero), rtol=0, atol=1e-9)
    # The rest of the rigid dynamics with the rotors as Pinocchio's armature (on M's diagonal there too).
    model.armature = np.array(params.rotor_inertia, dtype=float)
    for q, dq in random_states():
        g_pin = pin.rnea(model, data, q, zero, zero)
        cdq_pin = pin.rnea(model, data, q, dq, zero) - g_pin
        np.testing.assert_allclose(arm.coriolis_matrix(q, dq) @ dq, cdq_pin, rtol=0, atol=1e-9)
        np.testing.assert_allclose(arm.bias(q, dq), g_pin + cdq_pin, rtol=0, atol=1e-9)
        ddq = RNG.normal(size=2)
        np.testing.assert_allclose(arm.inverse_dynamics(q, dq, ddq), pin.rnea(model, data, q, dq, ddq),
                                   rtol=0, atol=1e-9)
        tau = RNG.normal(0.0, 5.0, 2)
        np.testing.assert_allclose(arm.forward_dynamics(q, dq, tau), pin.aba(model, data, q, dq, tau),
                                   rtol=0, atol=1e-8)


def test_mass_matrix_symmetric_positive_definite() -> None:
    for params in (ArmParams(), VACUUM, ArmParams(rotor_inertia=(0.0, 0.0), added_mass_coefficient=3.0)):
        arm = ArmModel(params)
        for q, _ in random_states(50):
            M = arm.mass_matrix(q)
            np.testing.assert_array_equal(M, M.T)
            assert np.linalg.eigvalsh(M).min() > 1e-4


def test_coriolis_is_christoffel_of_mass_matrix() -> None:
    """C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k, and M' - 2C is skew."""
    arm = ArmModel(VACUUM_OFFSET)
    eps = 1e-6
    for q, dq in random_states():
        dM = np.stack([(arm.mass_matrix(q + eps * e) - arm.mass_matrix(q - eps * e)) / (2 * eps)
                       for e in np.eye(2)])  # dM[k] = dM/dq_k
        christoffel = 0.5 * (dM.transpose(1, 2, 0) + dM.transpose(1, 0, 2) - dM.transpose(0, 1, 2))
        C_ref = christoffel @ dq  # christoffel[i, j, k] dq_k
        C = arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(C, C_ref, atol=1e-8)
        N = np.tensordot(dq, dM, axes=1) - 2.0 * C
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-8)


def test_gravity_is_gradient_of_potential_energy() -> None:
    for params in (ArmParams(), VACUUM_OFFSET, ArmParams(gravity_direction=(-0.3, 0.2))):
        arm = ArmModel(params)
        eps = 1e-6
        for q, _ in random_states():
            grad = [(arm.energy(q + eps * e, (0, 0)) - arm.energy(q - eps * e, (0, 0))) / (2 * eps)
                    for e in np.eye(2)]
            np.testing.assert_allclose(arm.gravity(q), grad, atol=1e-7)


def test_forward_kinematics() -> None:
    arm = ArmModel(ArmParams())
    elbow, tip = arm.forward_kinematics((math.pi / 2, -math.pi / 2))
    np.testing.assert_allclose(elbow, [0.0, 0.32], atol=1e-15)
    np.testing.assert_allclose(tip, [0.32, 0.32], atol=1e-15)


# ---------------------------------------------------------------- buoyancy
def test_buoyancy_reduces_holding_torque_by_displaced_weight() -> None:
    # Arm horizontal: each link displaces rho pi D^2/4 l, acting at mid-link whatever the COM.
    displaced = 1000.0 * math.pi * 0.06**2 / 4.0 * 0.32 * 9.81  # N per link
    expected = np.array([displaced * 0.16 + displaced * (0.32 + 0.16), displaced * 0.16])
    for com in ((0.16, 0.16), (0.12, 0.2)):
        water = ArmModel(ArmParams(drag_coefficient=0.0, link_com=com))
        vac = ArmModel(ArmParams(water_enabled=False, link_com=com))
        np.testing.assert_allclose(vac.gravity((0, 0)) - water.gravity((0, 0)), expected, rtol=1e-12)
        np.testing.assert_allclose(vac.mass_matrix((0.3, 0.2)), ArmModel(dataclasses.replace(
            water.params, water_density=0.0)).mass_matrix((0.3, 0.2)), rtol=1e-15)
    vac = ArmModel(VACUUM)
    water = ArmModel(ArmParams(drag_coefficient=0.0))
    # Vacuum holding torque = plain weight moments.
    np.testing.assert_allclose(vac.gravity((0, 0)), [9.81 * (2.38 * 0.16 + 1.96 * 0.48), 9.81 * 1.96 * 0.16])
    # Pointing straight up, neither weight nor buoyancy needs a torque.
    np.testing.assert_allclose(water.gravity((math.pi / 2, 0)), 0.0, atol=1e-12)


# ---------------------------------------------------------------- hydrodynamics vs brute force
def _frame(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    th1, th12 = q[0], q[0] + q[1]
    return np.array([-math.sin(th1), math.cos(th1)]), np.array([-math.sin(th12), math.cos(th12)])


def vn_still(q: np.ndarray, dq: np.ndarray, link: int, r: np.ndarray) -> np.ndarray:
    """Normal velocity of strips at r on a link in still water, from the textbook point
    velocity (independent of the model's code): link 1 r q1' n1; link 2 a1 q1' n1 + r (q1'+q2') n2."""
    perp1, perp12 = _frame(q)
    if link == 0:
        return np.outer(r * dq[0], perp1) @ perp1
    vel = 0.32 * dq[0] * perp1 + np.outer(r * (dq[0] + dq[1]), perp12)
    return vel @ perp12


def strip_kinematics(q: np.ndarray, dq: np.ndarray, link: int, r: np.ndarray,
                     water_velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative normal velocity of the strips and its Jacobian wrt dq (affine in dq)."""
    normal = _frame(q)[link]
    vn = vn_still(q, dq, link, r) - normal @ water_velocity
    jac = np.stack([vn_still(q, e, link, r) for e in np.eye(2)], axis=1)
    return vn, jac


def midpoint(n: int, length: float = 0.32) -> tuple[np.ndarray, np.ndarray]:
    r = (np.arange(n) + 0.5) * length / n
    return r, np.full(n, length / n)


def test_added_mass_matrix_matches_strip_sum() -> None:
    ca, d, rho = 1.0, 0.06, 1000.0
    ma = ca * rho * math.pi * d**2 / 4.0
    water = ArmModel(ArmParams(drag_coefficient=0.0))
    vac = ArmModel(VACUUM)
    r, w = midpoint(4000)
    for q, _ in random_states():
        MA = np.zeros((2, 2))
        for link in (0, 1):
            _, jac = strip_kinematics(q, np.zeros(2), link, r, np.zeros(2))
            MA += ma * (jac * w[:, None]).T @ jac
        np.testing.assert_allclose(water.mass_matrix(q) - vac.mass_matrix(q), MA, rtol=1e-6, atol=1e-9)
    # Straight arm spun about joint 1: one rod of length L = 0.64, added inertia m_a L^3 / 3.
    dM = water.mass_matrix((0.4, 0.0)) - vac.mass_matrix((0.4, 0.0))
    assert dM[0, 0] == pytest.approx(ma * 0.64**3 / 3.0, rel=1e-12)


def test_added_mass_velocity_product_is_rate_of_normal_momentum() -> None:
    """hydro_force with drag off = sum J_n^T m_a dv_n/dt at q'' = 0."""
    ma = 1000.0 * math.pi * 0.06**2 / 4.0
    water = ArmModel(ArmParams(drag_coefficient=0.0))
    r, w = midpoint(4000)
    eps = 1e-5
    for q, dq in random_states():
        ref = np.zeros(2)
        for link in (0, 1):
            _, jac = strip_kinematics(q, dq, link, r, np.zeros(2))
            dvn = (vn_still(q + eps * dq, dq, link, r) - vn_still(q - eps * dq, dq, link, r)) / (2 * eps)
            ref += ma * (jac * w[:, None]).T @ dvn
        np.testing.assert_allclose(water.hydro_force(q, dq), ref, rtol=1e-5, atol=1e-8)


def test_drag_matches_strip_sum_with_current() -> None:
    kd = 0.5 * 1000.0 * 1.1 * 0.06
    arm = ArmModel(ArmParams(added_mass_coefficient=0.0, strips=400))
    r, w = midpoint(4000)
    for q, dq in random_states():
        current = RNG.normal(0.0, 0.3, 2)
        ref = np.zeros(2)
        for link in (0, 1):
            vn, jac = strip_kinematics(q, dq, link, r, current)
            ref += (jac * w[:, None]).T @ (kd * np.abs(vn) * vn)
        np.testing.assert_allclose(arm.hydro_force(q, dq, current), ref, rtol=1e-4,
                                   atol=1e-6 * np.abs(ref).max())


def test_drag_opposes_motion_and_scales_with_speed_squared() -> None:
    kd = 0.5 * 1000.0 * 1.1 * 0.06
    arm = ArmModel(ArmParams(added_mass_coefficient=0.0))
    for q, dq in random_states(50):
        f = arm.hydro_force(q, dq)
        assert dq @ f > 0.0  # dissipates power
        np.testing.assert_allclose(arm.hydro_force(q, 2.0 * dq), 4.0 * f, rtol=1e-12)
        np.testing.assert_allclose(arm.hydro_force(q, -dq), -f, rtol=1e-12)
    # Straight arm spinning about joint 1: a rod of L = 0.64, torque kd w|w| L^4/4 on joint 1,
    # kd w|w| int_0^l r (a1 + r)^2 dr = kd w|w| (a1^2 l^2/2 + 2 a1 l^3/3 + l^4/4) on joint 2.
    om = 0.7
    f = arm.hydro_force((1.0, 0.0), (om, 0.0))
    a1 = ln = 0.32
    assert f[0] == pytest.approx(kd * om * om * 0.64**4 / 4.0, rel=1e-12)
    joint2 = a1**2 * ln**2 / 2 + 2 * a1 * ln**3 / 3 + ln**4 / 4
    assert f[1] == pytest.approx(kd * om * om * joint2, rel=1e-12)
    # Arm at rest, horizontal, water flowing up at u: the current pushes it up (negative resisting force).
    u = 0.4
    f = arm.hydro_force((0.0, 0.0), (0.0, 0.0), (0.0, u))
    np.testing.assert_allclose(f, [-kd * u * u * 0.64**2 / 2.0, -kd * u * u * 0.32**2 / 2.0], rtol=1e-12)
    # The configured current is the default water velocity.
    flowing = ArmModel(ArmParams(added_mass_coefficient=0.0, current_velocity=(0.0, u)))
    np.testing.assert_allclose(flowing.hydro_force((0.0, 0.0), (0.0, 0.0)), f, rtol=1e-12)
    np.testing.assert_allclose(flowing.bias((0.0, 0.0), (0.0, 0.0)), f + flowing.gravity((0, 0)), rtol=1e-12)


def test_added_mass_lowers_acceleration_under_torque() -> None:
    still = dict(gravity=0.0, drag_coefficient=0.0)
    water = ArmModel(ArmParams(**still))
    no_added = ArmModel(ArmParams(added_mass_coefficient=0.0, **still))
    vac = ArmModel(ArmParams(water_enabled=False, gravity=0.0))
    for q, _ in random_states():
        tau = RNG.normal(0.0, 5.0, 2)
        a_water = water.forward_dynamics(q, (0, 0), tau)
        a_vac = vac.forward_dynamics(q, (0, 0), tau)
        # tau . M^-1 tau falls when M grows by the (PSD) added mass
        assert tau @ a_water < tau @ a_vac
        np.testing.assert_allclose(no_added.forward_dynamics(q, (0, 0), tau), a_vac, rtol=1e-12)
    a_w = water.forward_dynamics((0.0, 0.0), (0.0, 0.0), (1.0, 0.0))
    a_v = vac.forward_dynamics((0.0, 0.0), (0.0, 0.0), (1.0, 0.0))
    assert 0.0 < a_w[0] < a_v[0]


def test_vacuum_switch_removes_all_water_terms() -> None:
    arm = ArmModel(VACUUM)
    for q, dq in random_states(5):
        np.testing.assert_array_equal(arm.hydro_force(q, dq, (0.5, -0.5)), 0.0)


def test_array_api_agrees_with_itself() -> None:
    arm = ArmModel(ArmParams(current_velocity=(0.1, -0.2)))
    for q, dq in random_states():
        tau = RNG.normal(0.0, 5.0, 2)
        ddq = arm.forward_dynamics(q, dq, tau)
        np.testing.assert_allclose(arm.mass_matrix(q) @ ddq + arm.bias(q, dq), tau, atol=1e-10)
        np.testing.assert_allclose(arm.inverse_dynamics(q, dq, ddq), tau, atol=1e-10)
    with pytest.raises(ValueError, match="q must be 2 numbers"):
        arm.mass_matrix((1.0, 2.0, 3.0))


def test_current_produces_a_steady_holding_torque() -> None:
    """Arm straight up, at rest, a horizontal current u: the water pushes it downstream (q1 falls),
    and exactly the drag moment kd u^2 L^2/2 holds it. Checked on the plant, which then stays put."""
    from uwarm_sim.plant import Plant

    kd = 0.5 * 1000.0 * 1.1 * 0.06
    q = (math.pi / 2, 0.0)
    for u in (0.3, -0.5):
        arm = ArmModel(ArmParams(current_velocity=(u, 0.0)))
        hold = arm.inverse_dynamics(q, (0.0, 0.0), (0.0, 0.0))
        expected = np.sign(u) * kd * u * u * np.array([0.64**2 / 2.0, 0.32**2 / 2.0])
        np.testing.assert_allclose(hold, expected, rtol=1e-12, atol=1e-12)  # G = 0 pointing up
        held = Plant(arm, q0=q)
        held.step(hold, 2.0)
        np.testing.assert_allclose(held.q, q, atol=1e-10)
        free = Plant(arm, q0=q)
        free.step((0.0, 0.0), 0.2)
        assert np.sign(free.q[0] - q[0]) == -np.sign(u)  # pushed downstream


def test_pendulum_period_in_water_includes_the_added_inertia() -> None:
    """The straight arm (joint 2 locked by a huge rotor) swinging about joint 1 below it, no drag:
    T = 2 pi sqrt(I / k) with I = rigid + rotor + added inertia m_a L^3/3 of the 0.64 m rod and
    k = g (weight moment - buoyancy moment), all written out here from Tables 1-2."""
    from uwarm_sim.plant import Plant

    m1, m2, l1, c1, c2, i1, i2, rotor = 2.38, 1.96, 0.32, 0.16, 0.16, 0.0198, 0.0168, 0.20
    rho_a = 1000.0 * math.pi * 0.06**2 / 4.0
    inertia = i1 + m1 * c1**2 + i2 + m2 * (l1 + c2) ** 2 + rotor + 1.0 * rho_a * 0.64**3 / 3.0
    stiffness = 9.81 * (m1 * c1 + m2 * (l1 + c2) - rho_a * (0.32 * 0.16 + 0.32 * 0.48))
    period = 2.0 * math.pi * math.sqrt(inertia / stiffness)
    arm = ArmModel(ArmParams(drag_coefficient=0.0, rotor_inertia=(rotor, 1e7)))
    hang = -math.pi / 2
    plant = Plant(arm, q0=(hang + 0.01, 0.0))  # 0.01 rad: the amplitude correction is 6e-6
    t, x = [0.0], [0.01]
    for _ in range(10000):
        plant.step((0.0, 0.0), 0.001)
        t.append(plant.t)
        x.append(plant.q[0] - hang)
    t_arr, x_arr = np.array(t), np.array(x)
    i = np.nonzero((x_arr[:-1] > 0) & (x_arr[1:] <= 0))[0]  # downward zero crossings
    crossings = t_arr[i] + x_arr[i] / (x_arr[i] - x_arr[i + 1]) * (t_arr[i + 1] - t_arr[i])
    measured = np.diff(crossings).mean()
    assert measured == pytest.approx(period, rel=2e-5), (measured, period)
    without_added = 2.0 * math.pi * math.sqrt((inertia - rho_a * 0.64**3 / 3.0) / stiffness)
    assert abs(measured - without_added) > 0.05 * period  # the added inertia is a 12 % effect
