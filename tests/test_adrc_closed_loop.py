"""ADRC closing the loop on the simulated arm at 20 Hz: Eq. 17 reference, Eq. 19 disturbance.

Real physics (uwarm_sim Plant, RK4 at 1 ms), no mocks. Run this file directly for the
study behind the defaults in config/adrc.yaml:

    .venv/bin/python tests/test_adrc_closed_loop.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if __name__ == "__main__":  # pytest gets these paths from conftest.py
    sys.path[:0] = [str(ROOT / "src" / p) for p in ("uwarm_core", "uwarm_sim", "uwarm_control")]

from uwarm_control.adrc import Adrc  # noqa: E402
from uwarm_control.adrc_config import AdrcConfig  # noqa: E402
from uwarm_control.reference import Eq17Reference  # noqa: E402
from uwarm_core.model import ArmModel, ArmParams  # noqa: E402
from uwarm_sim.disturbance import Eq19Disturbance  # noqa: E402
from uwarm_sim.plant import Plant  # noqa: E402

ARM_YAML = ROOT / "config" / "arm.yaml"


def arm_model() -> ArmModel:
    # The committed arm file when present; ArmParams' defaults are kept in step with it.
    return ArmModel(ArmParams.from_file(ARM_YAML) if ARM_YAML.is_file() else ArmParams())


def run_closed_loop(params: dict[str, Any], dt: float = 0.05, duration: float = 20.0,
                    model: ArmModel | None = None) -> dict[str, np.ndarray]:
    """20 s of Eq. 17 tracking with Eq. 19 from 10 s; start 0.1 rad below qd(0), at rest.

    The error is sampled at the control instants, where the controller sees it.
    """
    model = model or arm_model()
    ref = Eq17Reference()
    q0 = ref.sample(0.0)[0] - 0.1
    plant = Plant(model, physics_dt=1e-3, disturbance=Eq19Disturbance(start_s=10.0), q0=q0)
    ctrl = Adrc(AdrcConfig.from_params(params), model, dt)
    ctrl.reset(plant.q)
    steps = round(duration / dt)
    t = np.arange(steps) * dt
    err = np.zeros((steps, 2))
    tau = np.zeros((steps, 2))
    for k in range(steps):
        qd, dqd, ddqd = ref.sample(t[k])
        q = plant.q
        err[k] = qd - q
        tau[k] = ctrl.update(q, plant.dq, qd, dqd, ddqd)
        plant.step(tau[k], dt)
    return {"t": t, "error": err, "tau": tau, "limit": model.torque_limit}


def rmse(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x * x, axis=0))


def test_adrc_tracks_at_20hz_with_eq19_disturbance() -> None:
    run = run_closed_loop({})  # the defaults of config/adrc.yaml
    err, tau, t = run["error"], run["tau"], run["t"]
    assert np.all(np.isfinite(err)) and np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= run["limit"] + 1e-12)
    late = rmse(err[t >= 3.0])
    # Measured 0.188 / 0.210 rad (defaults, 20 Hz); ~40 % margin for model/arm.yaml drift.
    assert np.all(late < 0.3), f"RMSE after 3 s {late} rad"
    # Before the disturbance the error is small: measured 0.046 / 0.030 rad over 3-10 s.
    calm = rmse(err[(t >= 3.0) & (t < 10.0)])
    assert np.all(calm < 0.065), f"RMSE over 3-10 s {calm} rad"
    # No bang-bang limit cycle: the torque moves smoothly between periods (measured
    # RMS increment 0.6 / 0.3 N m; Table 3's h1, which chatters, gives 9.9 / 3.5 N m).
    assert np.all(rmse(np.diff(tau, axis=0)) < 3.0)


def _study() -> None:
    """Print the closed-loop table behind the defaults (takes about a minute)."""
    cases: list[tuple[str, dict[str, Any]]] = [
        ("defaults", {}),
        ("paper velocity (z2)", {"nlsef.velocity": "eso"}),
        ("paper: z2 and Table 3 h1", {"nlsef.velocity": "eso", "nlsef.kd_dt_max": math.inf}),
        ("td mode", {"reference.mode": "td"}),
        ("td mode, no ff", {"reference.mode": "td", "reference.feedforward": False}),
        ("direct, no ff", {"reference.feedforward": False}),
        ("h1 = Table 3 (kd_dt_max inf)", {"nlsef.kd_dt_max": math.inf}),
        ("kd_dt_max 1.2", {"nlsef.kd_dt_max": 1.2}),
        ("kd_dt_max 1.2, rho 1.3", {"nlsef.kd_dt_max": 1.2, "rho": 1.3}),
        ("kd_dt_max 1.6", {"nlsef.kd_dt_max": 1.6}),
        ("kd_dt_max 1.6, rho 1.3", {"nlsef.kd_dt_max": 1.6, "rho": 1.3}),
        ("rho 0.7", {"rho": 0.7}),
        ("rho 1.3", {"rho": 1.3}),
        ("substeps 1", {"eso.substeps": 1}),
        ("substeps 3", {"eso.substeps": 3}),
        ("substeps 50", {"eso.substeps": 50}),
        # Not Table 3: linear-zone observer poles all at -20 rad/s (l = 3w, 3w^2, w^3).
        ("ESO poles at -20 (retuned)", {"eso.b1": 60.0, "eso.b2": 1200.0 * 0.03 ** 0.5,
                                        "eso.b3": 8000.0 * 0.03 ** 0.75}),
    ]
    for dt in ((0.05,) if "--20hz" in sys.argv else (0.05, 0.001)):
        print(f"\ncontrol at {1 / dt:g} Hz; RMSE of qd - q [rad] joint1/joint2; RMS torque step [N m]")
        for name, params in cases:
            if dt < 0.01 and name.startswith(("substeps", "kd_dt_max 1.6,", "kd_dt_max 1.2")):
                continue
            if dt < 0.01:
                params = {**params, "eso.substeps": 1}
            try:
                run = run_closed_loop(params, dt)
            except FloatingPointError as exc:
                print(f"  {name:30s} diverged: {exc}")
                continue
            e, t, tau = run["error"], run["t"], run["tau"]
            a, b, c = rmse(e), rmse(e[t >= 3.0]), rmse(e[(t >= 3.0) & (t < 10.0)])
            d = rmse(np.diff(tau, axis=0))
            print(f"  {name:30s} all {a[0]:.4f}/{a[1]:.4f}  t>=3s {b[0]:.4f}/{b[1]:.4f}  "
                  f"3-10s {c[0]:.4f}/{c[1]:.4f}  dtau {d[0]:.2f}/{d[1]:.2f}", flush=True)


if __name__ == "__main__":
    _study()
