"""Plant: saturation, refusals, RK4 accuracy, energy, disturbance timing."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from uwarm_core.config import ConfigError, load_params
from uwarm_core.model import ArmModel, ArmParams
from uwarm_sim.disturbance import ConstantDisturbance, Eq19Disturbance, NoisyDisturbance
from uwarm_sim.plant import Plant, make_plant, warm_up

WATER = ArmModel(ArmParams())


def test_torque_saturates_at_actuator_limits() -> None:
    plant = Plant(WATER, q0=(0.2, 0.1))
    plant.step((100.0, -100.0), 0.01)
    np.testing.assert_array_equal(plant.applied_torque, [28.0, -11.0])
    saturated = Plant(WATER, q0=(0.2, 0.1))
    saturated.step((28.0, -11.0), 0.01)
    np.testing.assert_array_equal(plant.q, saturated.q)
    np.testing.assert_array_equal(plant.dq, saturated.dq)
    plant.step((-30.0, 11.5), 0.001)
    np.testing.assert_array_equal(plant.applied_torque, [-28.0, 11.0])
    plant.step((3.0, -2.0), 0.001)
    np.testing.assert_array_equal(plant.applied_torque, [3.0, -2.0])


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (1.0,), "ab", None])
def test_bad_command_is_refused_and_state_untouched(bad: object) -> None:
    plant = Plant(WATER, q0=(0.2, 0.1))
    plant.step((1.0, 1.0), 0.005)
    q, dq, t, tau = plant.q, plant.dq, plant.t, plant.applied_torque
    with pytest.raises(ValueError):
        plant.step(bad, 0.005)
    np.testing.assert_array_equal(plant.q, q)
    np.testing.assert_array_equal(plant.dq, dq)
    np.testing.assert_array_equal(plant.applied_torque, tau)
    assert plant.t == t


def test_duration_must_be_whole_physics_steps() -> None:
    plant = Plant(WATER, physics_dt=1e-3, t0=2.0)
    plant.step((0.0, 0.0), 0.05)  # 0.05 / 0.001 is not exactly 50 in floating point
    assert plant.t == pytest.approx(2.05, abs=1e-12)
    for bad in (0.0015, -0.001, math.nan):
        with pytest.raises(ValueError):
            plant.step((0.0, 0.0), bad)
    t = plant.t
    plant.step((0.0, 0.0), 0.0)
    assert plant.t == t
    for _ in range(400):  # time is t0 + n dt: no accumulated drift
        plant.step((0.0, 0.0), 0.05)
    assert plant.t == pytest.approx(22.05, abs=1e-12)


def test_disturbance_is_evaluated_at_rk4_stage_times() -> None:
    times: list[float] = []

    def record(t: float) -> np.ndarray:
        times.append(t)
        return np.zeros(2)

    plant = Plant(WATER, disturbance=record, t0=1.0)
    times.clear()
    plant.step((0.0, 0.0), 0.002)
    np.testing.assert_allclose(sorted(set(times)), [1.0, 1.0005, 1.001, 1.0015, 1.002], atol=1e-12)


def test_external_torque_reports_eq19_and_is_added_to_the_command() -> None:
    plant = Plant(WATER, disturbance=Eq19Disturbance(), q0=(0.5, 0.2))
    plant.step((0.0, 0.0), 9.0)
    np.testing.assert_array_equal(plant.external_torque, [0.0, 0.0])
    plant.step((0.0, 0.0), 3.0)
    np.testing.assert_allclose(plant.external_torque, Eq19Disturbance()(12.0), rtol=1e-12)
    # The disturbance adds to the saturated command (it is not a drive torque, so not limited).
    pushed = Plant(WATER, disturbance=ConstantDisturbance((4.0, -3.0)), q0=(0.5, 0.2))
    strong = Plant(ArmModel(ArmParams(torque_limit=(40.0, 20.0))), q0=(0.5, 0.2))
    pushed.step((28.0, 1.0), 0.2)
    strong.step((32.0, -2.0), 0.2)
    np.testing.assert_array_equal(pushed.applied_torque, [28.0, 1.0])
    np.testing.assert_array_equal(pushed.q, strong.q)
    np.testing.assert_array_equal(pushed.dq, strong.dq)


def test_rk4_matches_tight_reference_integration() -> None:
    """Water, drag, a smooth disturbance and a command: RK4 at 1 ms against DOP853."""
    model = ArmModel(ArmParams(current_velocity=(0.05, -0.1)))
    dist = Eq19Disturbance(start_s=-1.0)  # active throughout, so smooth
    tau = np.array([6.0, -1.5])
    q0, dq0 = np.array([0.4, -0.3]), np.array([0.5, 1.0])
    plant = Plant(model, disturbance=dist, q0=q0, dq0=dq0)
    plant.step(tau, 2.0)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[2:], model.forward_dynamics(x[:2], x[2:], tau + dist(t))])

    ref = solve_ivp(rhs, (0.0, 2.0), np.concatenate([q0, dq0]), method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plant.q, ref.y[:2, -1], atol=1e-9)
    np.testing.assert_allclose(plant.dq, ref.y[2:, -1], atol=1e-8)


@pytest.mark.parametrize("params", [ArmParams(water_enabled=False), ArmParams(drag_coefficient=0.0)],
                         ids=["vacuum", "water-no-drag"])
def test_energy_conserved_without_torque_or_drag(params: ArmParams) -> None:
    """10 s at 1 kHz RK4 from rest at q = (0.3, 0.5): the arm swings through large angles.
    In water with drag off the added-mass energy is exact, so this checks its velocity term."""
    model = ArmModel(params)
    plant = Plant(model, q0=(0.3, 0.5))
    e0 = model.energy(plant.q, plant.dq)
    energies, kinetic = [], []
    for _ in range(200):
        plant.step((0.0, 0.0), 0.05)
        energies.append(model.energy(plant.q, plant.dq))
        kinetic.append(model.energy(plant.q, plant.dq) - model.energy(plant.q, (0.0, 0.0)))
    assert plant.t == pytest.approx(10.0)
    scale = max(abs(e0), max(kinetic))
    assert max(kinetic) > 1.0  # it really moved (J)
    drift = max(abs(e - e0) for e in energies) / scale
    assert drift < 1e-6


def test_drag_dissipates_energy() -> None:
    model = ArmModel(ArmParams())
    plant = Plant(model, q0=(0.3, 0.5))
    energies = [model.energy(plant.q, plant.dq)]
    for _ in range(100):
        plant.step((0.0, 0.0), 0.05)
        energies.append(model.energy(plant.q, plant.dq))
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(energies))
    assert energies[-1] < energies[0] - 0.1


def test_blow_up_raises_and_keeps_last_finite_state() -> None:
    def poison(t: float) -> np.ndarray:
        return np.array([math.nan if t >= 0.002 - 1e-12 else 0.0, 0.0])

    plant = Plant(WATER, disturbance=poison, q0=(0.2, 0.1))
    with pytest.raises(FloatingPointError):
        plant.step((0.0, 0.0), 0.01)
    assert plant.t == pytest.approx(0.001)
    assert np.all(np.isfinite(plant.q)) and np.all(np.isfinite(plant.dq))
    huge = Plant(WATER, disturbance=ConstantDisturbance((1e308, 0.0)), q0=(0.2, 0.1))
    with pytest.raises(FloatingPointError):
        huge.step((0.0, 0.0), 0.01)
    assert np.all(np.isfinite(huge.q))


def test_reset_and_copies() -> None:
    plant = Plant(WATER, q0=(0.2, 0.1))
    plant.step((1.0, 1.0), 0.01)
    q = plant.q
    q[0] = 99.0
    assert plant.q[0] != 99.0
    plant.reset((0.5, -0.5), (0.1, 0.2), t0=3.0)
    np.testing.assert_array_equal(plant.q, [0.5, -0.5])
    np.testing.assert_array_equal(plant.dq, [0.1, 0.2])
    assert plant.t == 3.0
    with pytest.raises(ValueError):
        plant.reset((math.nan, 0.0))
    with pytest.raises(ValueError):
        Plant(WATER, physics_dt=0.0)


# ---------------------------------------------------------------- make_plant, ground truth, seeds
ROOT = Path(__file__).resolve().parents[1]


def scenario_params(name: str, **overrides: object) -> dict:
    files = [ROOT / "config" / "arm.yaml", ROOT / "config" / "sim.yaml", ROOT / "config" / "scenarios" / f"{name}.yaml"]
    return {**load_params(files, "sim_node"), **overrides}


def test_make_plant_builds_the_scenario() -> None:
    plant = make_plant(scenario_params("paper_disturbance"))
    assert isinstance(plant.disturbance, Eq19Disturbance)
    assert plant.actuators.command_delay_s == 0.005 and plant.actuators.coulomb_friction[0] > 0
    assert not plant.sensors.config.enabled and not plant.model.waves_enabled
    np.testing.assert_array_equal(plant.q, [1.240759, 0.270240])
    pool = make_plant(scenario_params("pool_waves"))
    assert pool.model.waves_enabled and pool.sensors.config.enabled
    noisy = make_plant(scenario_params("paper_disturbance_noise"))
    assert isinstance(noisy.disturbance, NoisyDisturbance)
    for key, value, needle in (("arm.link_mass", [-2.38, 1.96], "arm.link_mass[0]"),
                               ("arm.link_izz", [0.0198, 0.0], "arm.link_izz[1]"),
                               ("arm.link_length", [0.32, -0.32], "arm.link_length[1]"),
                               ("actuators.delay", 0.005, "actuators.delay"),
                               ("seed", -1, "seed"), ("seed", 1.5, "seed"),
                               ("physics_dt", 0.0, "physics_dt"),
                               ("initial_position", [math.nan, 0.0], "initial_position[0]")):
        with pytest.raises(ConfigError, match=re.escape(needle)):
            make_plant(scenario_params("paper_nominal", **{key: value}))


def _run(params: dict, seconds: float = 2.0) -> np.ndarray:
    plant = make_plant(params)
    rows = []
    for k in range(round(seconds / 0.05)):
        q, dq = plant.measure()
        rows.append(np.concatenate((q, dq, plant.q, plant.dq, plant.external_torque)))
        plant.step((3.0 * math.sin(0.5 * k), 1.0), 0.05)
    return np.array(rows)


def test_same_seed_same_run_different_seed_different_noise() -> None:
    base = scenario_params("paper_disturbance_noise", **{"disturbance.start_s": 0.0, "disturbance.noise.start_s": 0.0,
                                                          "sensors.enabled": True,
                                                          "sensors.position_noise_std": 0.001})
    a = _run({**base, "seed": 1})
    np.testing.assert_array_equal(a, _run({**base, "seed": 1}))
    b = _run({**base, "seed": 2})
    assert not np.array_equal(a[:, 8:], b[:, 8:])  # the disturbance noise differs
    assert not np.array_equal(a[:, :2], b[:, :2])  # and so do the measurements


def test_ground_truth_acceleration_and_total_disturbance() -> None:
    params = scenario_params("paper_disturbance", **{"disturbance.start_s": 0.0,
                                                     "water.current_velocity": [0.1, -0.05]})
    plant = make_plant(params)
    model = plant.model
    plant.step((4.0, -1.0), 0.5)
    for _ in range(3):
        plant.step((4.0, -1.0), 0.05)  # the command is settled (delay long past)
        ddq, f = plant.acceleration, plant.total_disturbance
        q, dq, t = plant.q, plant.dq, plant.t
        tau = plant.applied_torque
        # Definition: f = q'' - M^-1 tau_applied, i.e. M f = w - C q' - D q' - G - friction
        M = model.mass_matrix(q)
        rhs = (plant.external_torque - model.coriolis_matrix(q, dq) @ dq - model.hydro_force(q, dq, t=t)
               - model.gravity(q) - plant.friction_torque)
        np.testing.assert_allclose(M @ f, rhs, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(M @ ddq, tau + rhs, rtol=1e-10, atol=1e-10)
        # q'' is the true one: the velocity's slope over a 10 us step of the same plant
        probe = make_plant({**params, "physics_dt": 1e-5, "actuators.command_delay_s": 0.0})
        probe.reset(q, dq, t0=t)
        probe.step(plant.commanded_torque, 1e-5)
        np.testing.assert_allclose((probe.dq - dq) / 1e-5, ddq, rtol=1e-3, atol=1e-3)


def test_compiled_kernel_equals_the_pure_python_reference() -> None:
    """The same kernel source run as plain Python (UWARM_SIM_JIT=0, in a subprocess) and compiled:
    a pool_waves second (waves, friction, delay, sensors) and a noisy Eq. 19 second agree to 1e-12."""
    import subprocess
    import sys

    from uwarm_core import kernel

    assert kernel.JIT, "numba missing: the plant runs as pure Python"
    code = (
        "import json, math, sys\n"
        f"sys.path[:0] = [{str(ROOT / 'src' / 'uwarm_sim')!r}]\n"
        f"sys.path[:0] = [{str(Path(__file__).resolve().parent)!r}]\n"
        "from test_plant import _run, scenario_params\n"
        "from uwarm_core import kernel\n"
        "assert not kernel.JIT\n"
        "out = [_run(scenario_params(s, **{'disturbance.start_s': 0.0}), 1.0).tolist()\n"
        "       for s in ('pool_waves', 'paper_disturbance_noise')]\n"
        "print(json.dumps(out))\n")
    env = {**os.environ, "UWARM_SIM_JIT": "0"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pure = json.loads(proc.stdout)
    for ref, name in zip(pure, ("pool_waves", "paper_disturbance_noise"), strict=True):
        compiled = _run(scenario_params(name, **{"disturbance.start_s": 0.0}), 1.0)
        np.testing.assert_allclose(compiled, np.array(ref), rtol=0, atol=1e-12)


def test_the_warm_up_compiles_what_the_plants_first_period_calls():
    """numba specializes on an array's read-only flag: a warm-up on a copy with writable coefficient
    arrays compiled other code than the plant's, which then compiled again at its first step (in a
    node: at the arming, or beside the drives' boot-up)."""
    from uwarm_core import kernel as kn

    if not kn.JIT:
        pytest.fail("the kernel is not compiled here (UWARM_SIM_JIT=0?): this test checks the compiled path")
    cfg = Path(__file__).resolve().parents[1] / "config"
    plant = make_plant(load_params([cfg / "arm.yaml", cfg / "sim.yaml"], "sim_node"))
    w = warm_up(plant)
    w.start()
    w.join()

    def signatures() -> dict[str, int]:
        return {n: len(getattr(kn, n).signatures) for n in kn._KERNELS if hasattr(getattr(kn, n), "signatures")}

    before = signatures()
    plant.step(np.array([1.0, -0.5]), plant.physics_dt)
    _ = plant.applied_torque
    assert signatures() == before


def test_setup_precompiles_every_kernel_a_node_calls(tmp_path: Path) -> None:
    """`make setup` runs uwarm_sim.precompile: afterwards a new process (a node's) finds every kernel its
    first periods call in numba's cache, on sim_node's plants and virtual_hw_node's, and compiles none
    (on a fresh clone the first virtual box compiled them for seconds, past the driver's start-up grace)."""
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}  # this test's own, empty cache
    pre = subprocess.run([sys.executable, "-m", "uwarm_sim.precompile"], capture_output=True, text=True, env=env,
                         timeout=300)
    assert pre.returncode == 0 and "compiled or loaded" in pre.stdout, pre.stdout + pre.stderr[-3000:]
    code = (
        "import json, sys\n"
        f"sys.path[:0] = [{str(Path(__file__).resolve().parent)!r}]\n"
        "import numpy as np\n"
        "from test_plant import scenario_params\n"
        "from uwarm_core import kernel as kn\n"
        "from uwarm_sim.plant import make_plant\n"
        "from uwarm_virtual.plant_clock import virtual_plant\n"
        "plants = [make_plant(scenario_params(s)) for s in ('paper_nominal', 'paper_disturbance', 'pool_waves')]\n"
        "plants += [virtual_plant(scenario_params('paper_nominal'), t)[0] for t in ('rs232', 'canopen')]\n"
        "for p in plants:\n"
        "    for _ in range(3):  # what sim_node and virtual_hw_node call each period\n"
        "        p.step(np.array([1.0, -0.5]), 0.05)\n"
        "        _ = (p.measure(), p.applied_torque, p.acceleration, p.total_disturbance)\n"
        "misses = {n: len(getattr(kn, n).stats.cache_misses) for n in kn._KERNELS\n"
        "          if hasattr(getattr(kn, n), 'stats')}\n"
        "print(json.dumps(misses))\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    misses = json.loads(run.stdout.strip().splitlines()[-1])
    assert "rk4" in misses
    assert {n: k for n, k in misses.items() if k} == {}  # the kernels the second process had to compile
